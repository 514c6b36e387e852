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


def test_training_figures_are_logged_every_few_seconds(tmp_path: Path) -> None:
    import csv

    import numpy as np

    from swarm.learn.actor import Actor, ActorConfig
    from swarm.learn.setup import make_env

    clock = Clock()
    cfg = TrainConfig(model="reach", out=str(tmp_path), n_envs=32, learning_starts=64)
    session = trainer.TrainingSession(cfg, clock=clock)
    assert session.log_training() is None  # not due yet
    env = make_env(cfg, 32, seed=3)
    actor = Actor(env, ActorConfig(index=0, n_actors=1, batch_transitions=256), seed=3)
    while True:
        actor.step()
        batch = actor.collect()
        if batch is not None:
            break
    session.ingest("a0", batch, env_steps=256, success_rate=0.0)
    losses = [session.core.update() for _ in range(3)]
    clock.now += trainer.TRAIN_LOG_S
    row = session.log_training()
    assert row is not None and session.log_training() is None  # the next one 5 s later
    assert row["updates"] == 3 and row["window_updates"] == 3 and row["replay_size"] == 256
    assert row["loss"] == pytest.approx(np.mean(losses))
    assert np.isfinite(row["q_mean"])
    assert row["env_steps_per_s"] == pytest.approx(256 / trainer.TRAIN_LOG_S)
    assert row["updates_per_s"] == pytest.approx(3 / trainer.TRAIN_LOG_S)
    clock.now += 1.0
    again = session.log_training(force=True)
    assert again is not None and again["window_updates"] == 0 and np.isnan(again["loss"])
    with open(tmp_path / "train.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [float(r["updates"]) for r in rows] == [3.0, 3.0]


def test_the_warm_up_runs_the_validation_once_and_leaves_no_trace(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # The learner warms its validation before it subscribes to experience: one episode of the
    # same code, whose figures go nowhere (no row, no best, no export, the next one still due).
    calls: list[int] = []
    real = trainer.evaluate

    def counting(cfg: TrainConfig, params: Any, episodes: int, *a: Any, **k: Any) -> Any:
        calls.append(episodes)
        return real(cfg, params, episodes, *a, **k)

    monkeypatch.setattr(trainer, "evaluate", counting)
    clock = Clock()
    cfg = TrainConfig(model="reach", out=str(tmp_path), eval_every_s=20.0, eval_episodes=4)
    session = trainer.TrainingSession(cfg, clock=clock)
    session.warm_up()
    assert calls == [1]
    assert session.history == [] and session.best is None
    assert not (tmp_path / "scalars.csv").exists() and not (tmp_path / "model.safetensors").exists()
    clock.now += 20.0
    assert session.due()[0]
