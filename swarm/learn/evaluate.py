"""Evaluation on scenario sets fixed by a seed: ``swarm eval`` and the learner's validation.

The learner validates on :data:`VALIDATION_SEED` to pick the model it exports; ``swarm eval``
defaults to other seeds (the test set), so the exported model is never chosen on its test.

- reach: each of N episodes starts a follower 0.3-1.5 m from its target among moving robots
  and static obstacles; success = within 0.05 m of the target within the step limit without a
  collision. Figures: ``success_rate``, ``collision_rate``, ``timeout_rate``,
  ``mean_steps_to_reach`` (over successes).
- keep: each run starts the follower at its target and follows the leader for 60 s (1 200
  steps at 20 Hz) on a circle, a square or a random path. Figures: ``keep_error_mean_m``,
  ``keep_error_p95_m`` (distance to the target over every step of every run),
  ``collision_rate``, and the error per path kind (``keep_error_mean_m_circle``, ...).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm.config import ConfigError
from swarm.learn.config import TrainConfig
from swarm.learn.env import KEEP_PATHS, FormationEnv, baseline_actions, heading_to_target_actions
from swarm.learn.setup import make_env
from swarm.policy.dqn import mlp_forward

VALIDATION_SEED = 987_654
"""Seed of the validation scenarios (never the default test seed of ``swarm eval``)."""

KEEP_STEPS = 1200
"""Length of a keeping evaluation run: 60 s at 20 Hz."""

ActFn = Callable[[FormationEnv, NDArray[np.float32]], NDArray[np.int64]]


def greedy(params: dict[str, NDArray[Any]]) -> ActFn:
    """Acting function of a Q-network: argmax of its Q-values (numpy inference)."""

    def act(env: FormationEnv, obs: NDArray[np.float32]) -> NDArray[np.int64]:
        return np.argmax(mlp_forward(params, obs), axis=-1)

    return act


def run_reach(env: FormationEnv, act: ActFn, seed: int) -> dict[str, Any]:
    """Run the first episode of every env of a reach env; its outcome figures."""
    n = env.cfg.n_envs
    obs, _ = env.reset(seed=seed)
    outcome = np.zeros(n, dtype=np.int8)  # 0 running, 1 success, 2 collision, 3 timeout
    steps = np.zeros(n, dtype=np.int64)
    for _ in range(env.cfg.max_steps + 1):
        obs, _, terminated, truncated, info = env.step(act(env, obs))
        ended = (terminated | truncated) & (outcome == 0)
        if ended.any():
            kind = np.where(info["success"], 1, np.where(info["collision"], 2, 3))
            outcome[ended] = kind[ended]
            steps[ended] = info["episode_steps"][ended]
        if (outcome != 0).all():
            break
    outcome[outcome == 0] = 3
    success = outcome == 1
    return {
        "episodes": n,
        "success_rate": float(success.mean()),
        "collision_rate": float((outcome == 2).mean()),
        "timeout_rate": float((outcome == 3).mean()),
        "mean_steps_to_reach": float(steps[success].mean()) if success.any() else None,
    }


def run_keep(env: FormationEnv, act: ActFn, seed: int) -> dict[str, Any]:
    """Run one episode of every env of a keep env; its error figures."""
    n = env.cfg.n_envs
    obs, _ = env.reset(seed=seed)
    alive = np.ones(n, dtype=bool)
    collided = np.zeros(n, dtype=bool)
    errors: list[NDArray[np.float64]] = []
    for _ in range(env.cfg.max_steps):
        obs, _, terminated, truncated, info = env.step(act(env, obs))
        errors.append(np.asarray(info["target_distance"], dtype=np.float64)[alive])
        collided |= alive & np.asarray(info["collision"], dtype=bool)
        alive &= ~(terminated | truncated)
        if not alive.any():
            break
    e = np.concatenate(errors) if errors else np.zeros(0)
    return {
        "runs": n,
        "keep_error_mean_m": float(e.mean()) if len(e) else None,
        "keep_error_p95_m": float(np.percentile(e, 95)) if len(e) else None,
        "collision_rate": float(collided.mean()),
    }


def evaluate(
    cfg: TrainConfig, params: dict[str, NDArray[Any]], episodes: int, seed: int
) -> dict[str, Any]:
    """Figures of a Q-network on the task of ``cfg`` over a seeded scenario set."""
    return evaluate_act(cfg, greedy(params), episodes, seed)


def evaluate_act(cfg: TrainConfig, act: ActFn, episodes: int, seed: int) -> dict[str, Any]:
    """Figures of any acting function on the task of ``cfg``."""
    if cfg.model == "reach":
        return run_reach(make_env(cfg, episodes, seed), act, seed)
    out = run_keep(make_env(cfg, episodes, seed, max_steps=KEEP_STEPS), act, seed)
    for path in KEEP_PATHS:
        env = make_env(
            cfg, max(1, episodes // len(KEEP_PATHS)), seed, max_steps=KEEP_STEPS, keep_paths=(path,)
        )
        figures = run_keep(env, act, seed)
        out[f"keep_error_mean_m_{path}"] = figures["keep_error_mean_m"]
        out[f"keep_error_p95_m_{path}"] = figures["keep_error_p95_m"]
    return out


def run_eval(ns: argparse.Namespace) -> int:
    """``swarm eval``: a model (with its card) or a named policy on a suite."""
    from swarm.learn.modelio import ModelError, load_model

    if ns.suite not in ("reach", "keep"):
        raise ConfigError(f"--suite must be reach or keep, got {ns.suite!r}")
    if ns.episodes < 1:
        raise ConfigError(f"--episodes must be >= 1, got {ns.episodes}")
    if ns.env != "numpy":
        raise ConfigError("--env: only numpy is implemented so far")
    if bool(ns.model) == bool(ns.policy):
        raise ConfigError("give exactly one of --model PATH or --policy baseline|heading")
    act: ActFn
    if ns.model:
        try:
            params, card = load_model(Path(ns.model))
        except (ModelError, OSError) as exc:
            raise ConfigError(f"--model: {exc}") from None
        cfg = TrainConfig(model=ns.suite, state=card["state"], encoding=card["encoding"])
        act = greedy(params)
        name = ns.model
    else:
        policies: dict[str, ActFn] = {
            "baseline": lambda env, obs: baseline_actions(env),
            "heading": lambda env, obs: heading_to_target_actions(env),
        }
        if ns.policy not in policies:
            raise ConfigError(f"--policy must be baseline or heading, got {ns.policy!r}")
        cfg = TrainConfig(model=ns.suite)
        act = policies[ns.policy]
        name = ns.policy
    figures = {
        "policy": name,
        "suite": ns.suite,
        "seed": ns.seed,
        **evaluate_act(cfg, act, ns.episodes, ns.seed),
    }
    if ns.json:
        print(json.dumps(figures, indent=2))
    else:
        print(
            " ".join(
                f"{k}={v:.4f}" if isinstance(v, float) else f"{k}={v}" for k, v in figures.items()
            )
        )
    return 0
