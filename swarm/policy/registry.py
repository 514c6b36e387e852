"""Policies by name: what ``--policy`` of a follower selects."""

from __future__ import annotations

from swarm.config import ConfigError, FollowerConfig
from swarm.policy.base import Policy
from swarm.policy.baseline import BaselinePolicy

POLICIES = ("baseline",)
"""Names accepted by ``--policy``."""


def make_policies(cfg: FollowerConfig) -> tuple[Policy, Policy]:
    """The (reaching, keeping) policies of a follower."""
    if cfg.policy == "baseline":
        policy = BaselinePolicy()
        return policy, policy
    raise ConfigError(f"--policy must be one of {', '.join(POLICIES)}, got {cfg.policy!r}")
