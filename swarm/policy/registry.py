"""Policies by name: what ``--policy`` of a follower selects."""

from __future__ import annotations

from pathlib import Path

from swarm.config import ConfigError, FollowerConfig
from swarm.policy.base import Policy
from swarm.policy.baseline import BaselinePolicy

POLICIES = ("baseline", "dqn")
"""Names accepted by ``--policy``."""

MODELS_DIR = Path(__file__).resolve().parents[2] / "models"
"""The repository's ``models/`` (trained weights, committed)."""


def model_path(spec: str, name: str) -> Path:
    """``spec`` if given, else ``models/<name>.safetensors`` of the repository."""
    return Path(spec) if spec else MODELS_DIR / f"{name}.safetensors"


def make_policies(cfg: FollowerConfig) -> tuple[Policy, Policy]:
    """The (reaching, keeping) policies of a follower.

    ``dqn`` loads the two trained models (numpy inference; no torch).
    """
    if cfg.policy == "baseline":
        policy = BaselinePolicy()
        return policy, policy
    if cfg.policy == "dqn":
        from swarm.policy.dqn import DQNPolicy
        from swarm.policy.modelio import ModelError

        paths = (model_path(cfg.reach_model, "reach"), model_path(cfg.keep_model, "keep"))
        try:
            return DQNPolicy(paths[0]), DQNPolicy(paths[1])
        except (ModelError, OSError) as exc:
            raise ConfigError(f"--policy dqn: {exc}") from None
    raise ConfigError(f"--policy must be one of {', '.join(POLICIES)}, got {cfg.policy!r}")
