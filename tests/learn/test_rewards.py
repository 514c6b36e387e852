"""Rewards against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm.learn.config import TrainConfig
from swarm.learn.rewards import (
    COLLISION_PENALTY,
    ShapedReward,
    action_angle,
    paper_keeping_reward,
    paper_obstacle_reward,
    paper_reaching_reward,
    paper_target_reward,
    shaped_keeping_reward,
    shaped_reward,
)


def test_action_angle() -> None:
    assert action_angle((1.0, 0.0), 0) == pytest.approx(0.0)
    assert action_angle((1.0, 0.0), 4) == pytest.approx(math.pi)
    assert action_angle((0.0, 2.0), 1) == pytest.approx(math.pi / 4)
    assert action_angle((0.0, -2.0), 1) == pytest.approx(3 * math.pi / 4)
    assert action_angle((0.0, 0.0), 5) == pytest.approx(0.0)
    with pytest.raises(ValueError):
        action_angle((1.0, 0.0), 8)
    with pytest.raises(TypeError):
        action_angle((1.0, 0.0), 1.0)


@pytest.mark.parametrize(
    ("target", "action", "expected"),
    [
        ((1.0, 0.0), 0, 2 * 3 / 8),  # straight ahead at 1 m: 2^1 * (1 - 0 - 5/8)
        ((1.0, 0.0), 4, 2 * -5 / 8),  # behind: 2 * (1 - 1 - 5/8)
        ((1.0, 0.0), 2, 2 * (1 - 0.5 - 5 / 8)),  # sideways: -0.25
        ((1.0, 0.0), 1, 2 * (1 - 0.25 - 5 / 8)),  # 45 degrees off: +0.25
        ((0.0, 2.0), 2, 4 * 3 / 8),  # 2 m straight ahead: 2^2 * 3/8
        ((0.0, 0.0), 5, 3 / 8),  # at the target: 2^0 * 3/8 for every heading
    ],
)
def test_paper_target_reward(target: tuple[float, float], action: int, expected: float) -> None:
    assert paper_target_reward(target, action) == pytest.approx(expected)
    assert paper_keeping_reward(target, action) == pytest.approx(expected)


def test_paper_obstacle_reward() -> None:
    # |o| = 0.4 m: 2^(1 / 0.5) = 4.
    assert paper_obstacle_reward((0.4, 0.0), 0) == pytest.approx(4 * 3 / 8)
    assert paper_obstacle_reward((0.4, 0.0), 4) == pytest.approx(4 * -5 / 8)
    # |o| = 0.9 m: 2^(1 / 1.0) = 2, at 90 degrees.
    assert paper_obstacle_reward((0.0, -0.9), 0) == pytest.approx(2 * (1 - 0.5 - 5 / 8))


def test_paper_reaching_reward() -> None:
    target = (1.0, 0.0)  # r_t = 0.75 for action 0
    obstacles = np.array([(0.4, 0.0), (-0.9, 0.0)])  # r_o = 1.5 and 2 * -5/8 = -1.25
    assert paper_reaching_reward(target, obstacles, 0) == pytest.approx(0.75 - 1.5)
    valid = np.array([False, True])
    assert paper_reaching_reward(target, obstacles, 0, valid) == pytest.approx(0.75 + 1.25)
    none = np.array([False, False])
    assert paper_reaching_reward(target, obstacles, 0, none) == pytest.approx(0.75)


def test_paper_rewards_vectorised() -> None:
    rng = np.random.default_rng(0)
    targets = rng.normal(0.0, 1.0, (5, 3, 2))
    obstacles = rng.normal(0.0, 1.0, (5, 3, 2, 2))
    actions = rng.integers(0, 8, (5, 3))
    valid = rng.random((5, 3, 2)) < 0.7
    out = paper_reaching_reward(targets, obstacles, actions, valid)
    assert out.shape == (5, 3)
    for i in range(5):
        for j in range(3):
            a = int(actions[i, j])
            r_o = [paper_obstacle_reward(obstacles[i, j, k], a) for k in range(2) if valid[i, j, k]]
            expected = paper_target_reward(targets[i, j], a) - (max(r_o) if r_o else 0.0)
            assert out[i, j] == pytest.approx(float(expected))


def test_shaped_reward_by_hand() -> None:
    # One full step straight at the target (6 mm): 0.1 * (100 * 0.006 - 0.1) = 0.05.
    assert shaped_reward(1.0, 0.994, False, False) == pytest.approx(0.05)
    assert shaped_reward(1.0, 1.0, False, False) == pytest.approx(-0.01)
    assert shaped_reward(0.053, 0.047, False, True) == pytest.approx(0.05 + 1.0)
    assert shaped_reward(0.5, 0.494, True, False) == pytest.approx(0.05 - 5.0)  # penalty 50
    out = shaped_reward(np.array([1.0, 1.0]), np.array([1.006, 0.994]), [False, False], [0, 0])
    np.testing.assert_allclose(out, [-0.07, 0.05])
    custom = ShapedReward(progress_scale=10.0, step_cost=0.0, reach_bonus=1.0, scale=1.0)
    assert shaped_reward(1.0, 0.9, False, True, custom) == pytest.approx(2.0)


def test_shaped_keeping_reward_by_hand() -> None:
    # Holding 1 cm off: 0.1 * (0 - 20 * 0.01) = -0.02; closing 2 mm of it: +0.02 more.
    assert shaped_keeping_reward(0.01, 0.01, False) == pytest.approx(-0.02)
    assert shaped_keeping_reward(0.012, 0.01, False) == pytest.approx(0.0)
    assert shaped_keeping_reward(0.0, 0.0, True) == pytest.approx(-5.0)
    ten = ShapedReward(collision_penalty=10.0)
    assert shaped_keeping_reward(0.0, 0.0, True, ten) == pytest.approx(-1.0)


def test_shaped_reward_validates() -> None:
    with pytest.raises(ValueError):
        ShapedReward(step_cost=-1.0)
    with pytest.raises(ValueError):
        ShapedReward(scale=math.nan)


def test_one_collision_penalty() -> None:
    """The shaped reward's default is the training default (issue 8: it was 10 against 50)."""
    assert COLLISION_PENALTY == 50.0
    assert ShapedReward().collision_penalty == COLLISION_PENALTY
    assert TrainConfig().collision_penalty == COLLISION_PENALTY
