"""The learner's session: when validation runs."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from swarm.learn import trainer
from swarm.learn.config import TrainConfig


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_a_slow_validation_never_takes_most_of_the_learner_time(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    clock = Clock()

    def slow_evaluate(*args: Any, **kwargs: Any) -> dict[str, Any]:
        clock.now += 30.0  # a keeping suite longer than the 20 s interval
        return {"keep_error_mean_m": 0.01, "keep_error_p95_m": 0.02, "collision_rate": 0.0}

    monkeypatch.setattr(trainer, "evaluate", slow_evaluate)
    cfg = TrainConfig(model="keep", out=str(tmp_path), eval_every_s=20.0, eval_episodes=2)
    session = trainer.TrainingSession(cfg, clock=clock)
    clock.now += 20.0
    assert session.due()[0]
    session.validate()
    assert not session.due()[0]  # not due again at once, although it took 30 s > 20 s
    clock.now += 29.0
    assert not session.due()[0]
    clock.now += 1.0
    assert session.due()[0]


def test_the_exported_card_records_the_robot_it_was_trained_for(tmp_path: Path) -> None:
    from swarm.policy.modelio import load_card
    from swarm.robot import RobotSpec

    robot = RobotSpec(speed=0.15, control_hz=10.0, velocity_tau=0.2)
    cfg = TrainConfig(model="reach", out=str(tmp_path), eval_episodes=4, learning_starts=1)
    session = trainer.TrainingSession(cfg, robot)
    session.validate()  # exports the first model: the best so far
    card = load_card(tmp_path / "model.json")
    assert RobotSpec.from_card(card["robot"]) == robot
    assert card["shield"]["tau"] == 0.2  # the shield predicts with this robot's velocity loop
