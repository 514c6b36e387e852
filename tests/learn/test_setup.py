"""Tests of building a training run's pieces from its TrainConfig."""

from __future__ import annotations

from swarm.learn.config import TrainConfig
from swarm.learn.env import EnvConfig
from swarm.learn.rewards import ShapedReward
from swarm.learn.setup import env_config, make_env, model_card_base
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
