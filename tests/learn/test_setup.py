"""Tests of building a training run's pieces from its TrainConfig."""

from __future__ import annotations

import numpy as np
import pytest

from swarm.config import ConfigError
from swarm.learn.config import REACH_STARTS_M, TrainConfig
from swarm.learn.env import EnvConfig
from swarm.learn.rewards import ShapedReward
from swarm.learn.setup import env_config, make_env, model_card_base, train_env
from swarm.policy.shield import ShieldParams
from swarm.robot import RobotSpec


def test_env_config_takes_the_run_and_the_robot() -> None:
    cfg = TrainConfig(model="keep", collision_penalty=20.0, max_steps=90)
    env = env_config(cfg, 8, seed=3)
    assert (env.n_envs, env.task, env.seed, env.max_steps) == (8, "keep", 3, 90)
    assert env.robot == RobotSpec()
    assert env.shaped == ShapedReward(collision_penalty=20.0)
    spec = RobotSpec(speed=0.1, control_hz=10.0)
    assert env_config(cfg, 8, 3, spec).robot == spec
    assert env_config(cfg, 8, 3, robot=spec, reach_tolerance=0.02).reach_tolerance == 0.02
    assert make_env(cfg, 2, 0, spec).cfg.robot == spec


def test_defaults_match_an_env_config_of_the_same_run() -> None:
    """A run's env differs from EnvConfig()'s only where TrainConfig says so."""
    cfg = TrainConfig(shield=False, encoding="polar")
    assert env_config(cfg, 256, 0) == EnvConfig()


def test_model_card_shield_follows_the_robot() -> None:
    assert model_card_base(TrainConfig())["shield"] == ShieldParams().card()
    slow = RobotSpec(velocity_tau=0.3)
    assert model_card_base(TrainConfig(), slow)["shield"]["tau"] == 0.3
    assert model_card_base(TrainConfig(shield=False))["shield"] is False


def test_train_env_starts_in_the_run_range_and_the_suites_keep_theirs() -> None:
    """--reach-starts moves the actors' episode starts; validation and swarm eval build their
    env with make_env, which keeps the suite's range."""
    assert REACH_STARTS_M == EnvConfig().reach_distance == TrainConfig().reach_starts
    cfg = TrainConfig(reach_starts=(1.0, 1.2))
    _, info = train_env(cfg, 256, seed=3).reset()
    far = info["target_distance"]
    assert far.min() >= 1.0 - 1e-9 and far.max() <= 1.2 + 1e-9
    _, info = make_env(cfg, 256, seed=3).reset()
    suite = info["target_distance"]
    lo, hi = REACH_STARTS_M
    assert suite.min() >= lo - 1e-9 and suite.max() <= hi + 1e-9
    assert np.mean(suite < 1.0) > 0.3  # the suite's near starts are still drawn there
    assert train_env(TrainConfig(), 4, seed=3).cfg == make_env(TrainConfig(), 4, seed=3).cfg


@pytest.mark.parametrize(
    "bad", [(0.6,), (0.0, 1.5), (1.5, 0.6), (0.3, float("nan")), (0.3, 1.0, 2.0)]
)
def test_a_bad_reach_starts_is_a_one_line_error(bad: tuple[float, ...]) -> None:
    with pytest.raises(ConfigError, match=r"^--reach-starts must be lo,hi"):
        TrainConfig(reach_starts=bad)
