"""Tests of the training run's configuration: the Polyak factor's name, old model cards."""

from __future__ import annotations

from typing import Any

import pytest

from swarm.config import ConfigError, from_mapping
from swarm.learn.config import TrainConfig, upgrade_train_section
from swarm.learn.ddqn import DDQNConfig
from swarm.learn.setup import ddqn_config

LEGACY_TRAIN: dict[str, Any] = {
    "model": "reach",
    "seed": 1,
    "collision_penalty": 50.0,
    "target_update": "soft",
    "target_period": 1000,
    "tau": 0.005,
    "replay_capacity": 200000,
    "velocity_lag": True,
}
"""Part of the ``train`` section of a model card written before issue 8 (``tau``, now
``polyak``)."""


def test_upgrade_renames_tau_to_polyak_and_keeps_the_rest() -> None:
    before = dict(LEGACY_TRAIN)
    out = upgrade_train_section(LEGACY_TRAIN)
    assert before == LEGACY_TRAIN  # not modified
    assert "tau" not in out and out["polyak"] == 0.005
    assert list(out) == [("polyak" if k == "tau" else k) for k in LEGACY_TRAIN]  # same places
    assert {k: v for k, v in out.items() if k != "polyak"} == {
        k: v for k, v in LEGACY_TRAIN.items() if k != "tau"
    }
    cfg = from_mapping(TrainConfig, out, "card")
    assert cfg.polyak == 0.005 and cfg.seed == 1


def test_upgrade_leaves_a_current_section_alone() -> None:
    current = upgrade_train_section(LEGACY_TRAIN)
    assert upgrade_train_section(current) == current
    assert upgrade_train_section({}) == {}
    both = {**current, "tau": 0.005}
    assert upgrade_train_section(both) == current
    with pytest.raises(ConfigError, match="polyak"):
        upgrade_train_section({**current, "tau": 0.01})


def test_a_legacy_section_is_refused_without_the_upgrade() -> None:
    with pytest.raises(ConfigError, match="tau"):
        from_mapping(TrainConfig, dict(LEGACY_TRAIN), "card")


def test_polyak_reaches_the_ddqn_config() -> None:
    assert TrainConfig().polyak == 0.005 == DDQNConfig(obs_size=8).polyak
    assert ddqn_config(TrainConfig(polyak=0.02), obs_size=12).polyak == 0.02
    with pytest.raises(ValueError, match="polyak"):
        DDQNConfig(obs_size=8, polyak=0.0)


def test_epsilon_takes_apex_apex_env_or_paper_and_names_a_bad_one() -> None:
    for ok in ("apex", "apex-env", "paper"):
        assert TrainConfig(epsilon=ok).epsilon == ok
    with pytest.raises(
        ConfigError, match=r"^--epsilon must be one of \('apex', 'apex-env', 'paper'\)"
    ):
        TrainConfig(epsilon="greedy")


def test_advantage_reaches_the_ddqn_config_and_a_bad_one_is_a_one_line_error() -> None:
    assert TrainConfig().advantage == 0.0 == DDQNConfig(obs_size=8).advantage
    assert ddqn_config(TrainConfig(advantage=0.9), obs_size=20).advantage == 0.9
    for bad in (-0.5, 1.0, 2.0):
        with pytest.raises(ConfigError, match=r"^--advantage must be in \[0, 1\), got"):
            TrainConfig(advantage=bad)


def test_hidden_reaches_the_ddqn_config_and_a_bad_one_is_a_one_line_error() -> None:
    assert TrainConfig().hidden == (64, 64) == DDQNConfig(obs_size=8).hidden
    assert ddqn_config(TrainConfig(hidden=(128, 128)), obs_size=20).hidden == (128, 128)
    for bad in ((), (64, 0)):
        with pytest.raises(ConfigError, match=r"^--hidden must be one or more widths >= 1"):
            TrainConfig(hidden=bad)
