"""The formation task as Gymnasium environments, for any Gymnasium-compatible agent.

- :class:`FormationVectorEnv`: a :class:`gymnasium.vector.VectorEnv` over
  :class:`~swarm.learn.env.FormationEnv` (same-step auto-reset: where an episode ends, ``obs``
  is the next episode's first observation and ``info["final_obs"]`` the last one).
- :class:`FormationSingleEnv`: one episode at a time, a :class:`gymnasium.Env`, registered as
  ``swarm/FormationReach-v0`` and ``swarm/FormationKeep-v0`` when this module is imported, as
  Gymnasium's own environments are (registry entries only; nothing starts):
  ``gymnasium.make("swarm.learn.gym:swarm/FormationReach-v0")`` imports it and makes one.

Both build the environment exactly as ``swarm train`` does for the same task (its preset, the
shield, the 300-step limit, the runtime's robot spec: :func:`swarm.learn.setup.env_config`), so an
agent trained here is scored on the task our DDQN models are. Observations are float32 vectors of
``FormationEnv.observation_size`` (20 for the default unit-encoded state with the shield's mask);
actions are the 8 headings ``a * pi/4`` at the robot's speed.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numpy.typing import NDArray

from swarm.geometry import N_ACTIONS
from swarm.learn.config import TrainConfig, with_preset
from swarm.learn.env import FormationEnv
from swarm.learn.setup import env_config
from swarm.robot import RobotSpec

ENV_IDS = {"reach": "swarm/FormationReach-v0", "keep": "swarm/FormationKeep-v0"}
"""Gymnasium ids of the single-episode environments, by task."""

RESET_OPTIONS: frozenset[str] = frozenset()
"""Keys ``reset(options=...)`` accepts: none yet (the scenario is the config's); any other key is
an error rather than silently ignored."""


def make_formation_env(
    task: str = "reach", n_envs: int = 1, seed: int = 0, robot: RobotSpec | None = None
) -> FormationEnv:
    """The vector env ``swarm train --model TASK`` trains on (its preset's settings)."""
    if task not in ENV_IDS:
        raise ValueError(f"task must be one of {', '.join(ENV_IDS)}, got {task!r}")
    cfg = with_preset(TrainConfig(model=task))
    return FormationEnv(env_config(cfg, n_envs, seed, robot))


def _observation_space(env: FormationEnv) -> spaces.Box:
    """[-1, 1] per entry in the ``unit`` and ``polar`` encodings (directions, distances over
    2 m clipped, velocities clipped, the shield's 0/1 mask); unbounded in ``cartesian``."""
    bound = 1.0 if env.cfg.encoding in ("unit", "polar") else np.inf
    return spaces.Box(-bound, bound, shape=(env.observation_size,), dtype=np.float32)


def _check_options(options: dict[str, Any] | None) -> None:
    unknown = set(options or {}) - RESET_OPTIONS
    if unknown:
        raise ValueError(f"reset options not supported: {', '.join(sorted(unknown))}")


class FormationVectorEnv(VectorEnv):
    """``num_envs`` formation episodes stepped together (Gymnasium's vector API)."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}  # noqa: RUF012 - Gymnasium's own

    def __init__(
        self, task: str = "reach", num_envs: int = 16, seed: int = 0, robot: RobotSpec | None = None
    ) -> None:
        self.env = make_formation_env(task, num_envs, seed, robot)
        self.num_envs = num_envs
        self.single_observation_space = _observation_space(self.env)
        self.single_action_space = spaces.Discrete(N_ACTIONS)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """New episodes everywhere; ``seed`` reseeds the generators (None: continue them)."""
        _check_options(options)
        if seed is not None:
            self.single_observation_space.seed(seed)
            self.observation_space.seed(seed)
            self.action_space.seed(seed)
        return self.env.reset(seed)

    def step(
        self, actions: Any
    ) -> tuple[NDArray[np.float32], NDArray[np.float32], Any, Any, dict[str, Any]]:
        """One control period for every episode (``actions``: (num_envs,) ints 0..7)."""
        return self.env.step(np.asarray(actions, dtype=np.int64))

    def close_extras(self, **kwargs: Any) -> None:
        self.env.close()


class FormationSingleEnv(gymnasium.Env):
    """One formation episode at a time (``gymnasium.make("swarm/FormationReach-v0")``).

    ``info`` holds ``success``, ``collision``, ``wall_collision``, ``target_distance`` [m],
    ``episode_steps`` and ``episode_return``.
    """

    metadata = {"render_modes": []}  # noqa: RUF012 - Gymnasium's own

    def __init__(self, task: str = "reach", robot: RobotSpec | None = None) -> None:
        self.env = make_formation_env(task, 1, 0, robot)
        self.observation_space = _observation_space(self.env)
        self.action_space = spaces.Discrete(N_ACTIONS)
        self._next: tuple[NDArray[np.float32], dict[str, Any]] | None = None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """A new episode; ``seed`` makes it reproducible (None: the next of the stream)."""
        super().reset(seed=seed)
        _check_options(options)
        if seed is None and self._next is not None:
            obs, info = self._next  # the underlying env already began it when the last ended
        else:
            obs, info = self.env.reset(seed)
        self._next = None
        return obs[0], _first(info)

    def step(self, action: Any) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        if not self.action_space.contains(action):
            raise ValueError(f"action must be an integer in 0..{N_ACTIONS - 1}, got {action!r}")
        obs, reward, terminated, truncated, info = self.env.step(np.array([action], np.int64))
        done = bool(terminated[0] or truncated[0])
        out = _first({k: v for k, v in info.items() if not k.startswith("_") and k != "final_obs"})
        if done:  # keep the next episode's start for reset(), return this one's last state
            self._next = (
                obs,
                {
                    "target_distance": self.env.target_distance,
                    "episode_steps": np.zeros(1, dtype=np.int64),
                },
            )
            obs = info["final_obs"]
        return obs[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), out


def _first(info: dict[str, Any]) -> dict[str, Any]:
    """Element 0 of every array of a vector env's ``info``."""
    return {
        k: (v[0].item() if isinstance(v, np.ndarray) and v.ndim == 1 else v)
        for k, v in info.items()
    }


def register_envs() -> None:
    """Register :data:`ENV_IDS` with Gymnasium (idempotent; done when this module is imported)."""
    for task, env_id in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(
                id=env_id,
                entry_point="swarm.learn.gym:FormationSingleEnv",
                kwargs={"task": task},
                max_episode_steps=None,  # the env truncates at its own 300-step limit
            )


register_envs()
