"""The environment's numbers against those of the code before the split into swarm.learn.env.*.

The expected figures were computed with the single-module ``swarm/learn/env.py`` (before issue
8's refactor) from the same configurations, seeds and actions: a change of any random draw, its
order or the arithmetic of a step shows here. Counts must match exactly, sums to 1e-9. The env
draws each reset's starts as that code did (``start_pool=False``); the pool's own test is in
tests/learn/test_env.py.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from swarm.learn.env import EnvConfig, FormationEnv, heading_to_target_actions
from swarm.learn.rewards import ShapedReward
from swarm.robot import RobotSpec

P50 = ShapedReward(collision_penalty=50.0)
POLYLINE = ((0.6, 0.5), (1.9, 0.6), (1.8, 1.5), (0.7, 1.4))

CASES: dict[str, dict[str, Any]] = {
    "reach": dict(n_envs=32, seed=101, max_steps=60, shaped=P50),
    "keep": dict(
        n_envs=32,
        seed=102,
        max_steps=50,
        task="keep",
        keep_paths=("circle", "square", "random", "polyline"),
        keep_polyline=POLYLINE,
        shaped=P50,
    ),
    "reach_sensing_shield": dict(
        n_envs=32,
        seed=103,
        reward="paper",
        state="extended",
        bearing_noise=0.03,
        distance_noise=0.01,
        dropout=0.2,
        delay_steps=2,
        randomize_sensing=True,
        shield=True,
        shield_walls=False,  # that code's shield: the bodies only
    ),
    "robot_spec": dict(
        n_envs=32,
        seed=104,
        robot=RobotSpec(
            control_hz=10.0, speed=0.1, radius=0.04, accel_limit=2.0, safety_distance=0.12
        ),
        wall_margin=0.16,
        shield=True,
        shield_walls=False,
        shaped=P50,
    ),
    "robot_lag": dict(
        n_envs=32,
        seed=105,
        robot=RobotSpec(velocity_tau=0.3, accel_limit=1.0, speed=0.15),
        shaped=P50,
    ),
}

EXPECTED: dict[str, dict[str, float]] = {
    "reach": {
        "obs0": 40.589610734954476,
        "reward": 10.680756748456133,
        "obs": 3728.4121299514663,
        "follower": 60.47410533736695,
        "leader": 70.83388302071415,
        "terminated": 6,
        "truncated": 26,
        "success": 0,
        "collision": 6,
    },
    "keep": {
        "obs0": 59.475827069953084,
        "reward": -164.93308478827203,
        "obs": 3063.0684389082435,
        "follower": 70.5372389267334,
        "leader": 75.6827624320502,
        "terminated": 0,
        "truncated": 32,
        "success": 32,
        "collision": 0,
    },
    "reach_sensing_shield": {
        "obs0": 299.9148266520351,
        "reward": -2150.0927123038928,
        "obs": 23441.307682740837,
        "follower": 63.42115174031368,
        "leader": 72.09088637840563,
        "terminated": 8,
        "truncated": 0,
        "success": 1,
        "collision": 7,
    },
    "robot_spec": {
        "obs0": 313.4950733981095,
        "reward": 42.75039655412547,
        "obs": 22614.340633075743,
        "follower": 67.5006700132521,
        "leader": 71.04159554465872,
        "terminated": 14,
        "truncated": 0,
        "success": 3,
        "collision": 11,
    },
    "robot_lag": {
        "obs0": 59.18423630297184,
        "reward": 12.330642083858947,
        "obs": 4408.914475009551,
        "follower": 73.0212570001926,
        "leader": 69.94613570279657,
        "terminated": 9,
        "truncated": 0,
        "success": 0,
        "collision": 9,
    },
}

COUNTS = ("terminated", "truncated", "success", "collision")


def rollout(kw: dict[str, Any]) -> dict[str, float]:
    """80 steps alternating random actions (their own seed) and heading straight for the
    target; sums of what the env returned, the final positions and the episode counts."""
    env = FormationEnv(EnvConfig(**({"start_pool": False} | kw)))  # each reset draws, as then
    obs0, _ = env.reset()
    rng = np.random.default_rng(7)
    out: dict[str, float] = {"obs0": float(np.sum(obs0, dtype=np.float64)), "reward": 0.0}
    out["obs"] = 0.0
    out.update(dict.fromkeys(COUNTS, 0))
    for t in range(80):
        act = heading_to_target_actions(env) if t % 2 else rng.integers(0, 8, env.n_envs)
        obs, reward, terminated, truncated, info = env.step(act)
        out["reward"] += float(np.sum(reward, dtype=np.float64))
        out["obs"] += float(np.sum(obs, dtype=np.float64))
        out["terminated"] += int(terminated.sum())
        out["truncated"] += int(truncated.sum())
        out["success"] += int(info["success"].sum())
        out["collision"] += int(info["collision"].sum())
    out["follower"] = float(env.follower_position.sum())
    out["leader"] = float(env.leader_position.sum())
    return out


@pytest.mark.parametrize("case", sorted(CASES))
def test_rollout_matches_the_code_before_the_split(case: str) -> None:
    got, expected = rollout(CASES[case]), EXPECTED[case]
    assert {k: got[k] for k in COUNTS} == {k: expected[k] for k in COUNTS}
    for key in ("obs0", "reward", "obs", "follower", "leader"):
        assert got[key] == pytest.approx(expected[key], rel=1e-9, abs=1e-9), key


def test_default_collision_penalty_is_the_training_default() -> None:
    """Issue 8 made ShapedReward's default penalty TrainConfig's (50, was 10): an
    ``EnvConfig()`` now rewards as the "reach" case above."""
    assert EnvConfig().shaped == P50
    kw = dict(CASES["reach"])
    del kw["shaped"]
    assert rollout(kw)["reward"] == pytest.approx(EXPECTED["reach"]["reward"], rel=1e-9)
