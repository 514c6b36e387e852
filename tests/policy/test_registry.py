"""Policies by name: the learned models refuse a follower whose robot spec is not theirs."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from swarm.config import ConfigError, FollowerConfig
from swarm.policy.baseline import BaselinePolicy
from swarm.policy.dqn import DQNPolicy
from swarm.policy.registry import make_policies, model_path
from swarm.robot import RobotSpec


def test_dqn_at_the_models_spec_loads_both_models() -> None:
    reach, keep = make_policies(FollowerConfig(), RobotSpec())
    assert isinstance(reach, DQNPolicy) and isinstance(keep, DQNPolicy)
    assert reach.card["model"] == "reach" and keep.card["model"] == "keep"


def test_dqn_at_another_rate_is_a_one_line_error_naming_both_values() -> None:
    with pytest.raises(ConfigError) as exc:
        make_policies(FollowerConfig(), RobotSpec(control_hz=10.0))
    text = str(exc.value)
    assert "\n" not in text and "--robot-control-hz 10" in text and "model's 20" in text


def test_an_old_card_without_a_spec_loads_as_the_defaults(tmp_path: Path) -> None:
    for name in ("reach", "keep"):
        src = model_path("", name)
        shutil.copy(src, tmp_path / src.name)
        card = json.loads(src.with_suffix(".json").read_text())
        del card["robot"]
        (tmp_path / f"{name}.json").write_text(json.dumps(card))
    cfg = FollowerConfig(
        reach_model=str(tmp_path / "reach.safetensors"),
        keep_model=str(tmp_path / "keep.safetensors"),
    )
    make_policies(cfg, RobotSpec())
    with pytest.raises(ConfigError, match=r"--robot-speed 0\.2"):
        make_policies(cfg, RobotSpec(speed=0.2))


def test_baseline_predicts_with_the_robots_velocity_loop() -> None:
    reach, keep = make_policies(FollowerConfig(policy="baseline"), RobotSpec(velocity_tau=0.3))
    assert isinstance(reach, BaselinePolicy) and reach is keep
    assert reach.params.tau == 0.3
