"""Policies by name: what ``--policy`` of a follower selects."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from swarm.config import ConfigError, FollowerConfig
from swarm.policy.base import Policy
from swarm.policy.baseline import BaselineParams, BaselinePolicy
from swarm.robot import RobotSpec, SpecError, check_model_spec

POLICIES = ("baseline", "dqn")
"""Names accepted by ``--policy``."""

MODELS_PACKAGE = "swarm.models"
"""The package of the shipped models: the repository's ``models/``, mapped by ``pyproject.toml``
(an editable install reads it in place, a wheel carries a copy)."""


def models_dir() -> Path:
    """The folder of the shipped models (``reach``, ``keep``: weights with their cards).

    Raises:
        ConfigError: the package is not files on disk (e.g. a zipped install); safetensors
            opens files by path.
    """
    root = resources.files(MODELS_PACKAGE)
    if not isinstance(root, Path):
        raise ConfigError(f"the shipped models are not files on disk ({root}): pass model paths")
    return root


def model_path(spec: str, name: str) -> Path:
    """``spec`` if given, else the shipped ``models/<name>.safetensors``."""
    return Path(spec) if spec else models_dir() / f"{name}.safetensors"


def make_policies(cfg: FollowerConfig, robot: RobotSpec | None = None) -> tuple[Policy, Policy]:
    """The (reaching, keeping) policies of a follower of robot ``robot``.

    ``dqn`` loads the two trained models (numpy inference; no torch) and refuses a model whose
    card's robot spec (control rate, speed, ...) is not ``robot``; ``baseline`` predicts with
    ``robot``'s velocity loop.

    Raises:
        ConfigError: an unknown policy, a model that cannot be loaded, or one trained for
            another robot spec (one line naming the option and both values).
    """
    spec = robot if robot is not None else RobotSpec()
    if cfg.policy == "baseline":
        policy = BaselinePolicy(BaselineParams(tau=spec.velocity_tau))
        return policy, policy
    if cfg.policy == "dqn":
        from swarm.policy.dqn import DQNPolicy
        from swarm.policy.modelio import ModelError

        paths = (model_path(cfg.reach_model, "reach"), model_path(cfg.keep_model, "keep"))
        try:
            models = DQNPolicy(paths[0]), DQNPolicy(paths[1])
            for path, model in zip(paths, models, strict=True):
                check_model_spec(spec, model.card, str(path))
        except (ModelError, SpecError, OSError) as exc:
            raise ConfigError(f"--policy dqn: {exc}") from None
        return models
    raise ConfigError(f"--policy must be one of {', '.join(POLICIES)}, got {cfg.policy!r}")
