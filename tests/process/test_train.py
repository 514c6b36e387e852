"""Real ``swarm train`` runs: a learner and 2 actors as processes, a model out, and resume."""

from __future__ import annotations

import json
import os
import pickle
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from swarm.learn.checkpoint import CHECKPOINT, read_checkpoint
from swarm.policy.base import build_observation
from swarm.policy.dqn import DQNPolicy, mlp_forward
from swarm.policy.modelio import load_model

pytestmark = pytest.mark.slow

SMALL = [
    "--model",
    "reach",
    "--actors",
    "2",
    "--n-envs",
    "32",
    "--learning-starts",
    "2000",
    "--eval-every-s",
    "3",
    "--eval-episodes",
    "20",
    "--checkpoint-every-s",
    "2",
    "--replay-capacity",
    "20000",
]


def train(out: Path, endpoint: str, *args: str) -> subprocess.Popen[bytes]:
    cmd = [sys.executable, "-m", "swarm", "train", *SMALL, "--out", str(out), "--listen", endpoint]
    return subprocess.Popen(
        [*cmd, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True
    )


def test_tiny_training_run_gives_a_loadable_model(tmp_path: Path, endpoint: str) -> None:
    out = tmp_path / "run"
    proc = train(out, endpoint, "--steps", "60000")
    _, err = proc.communicate(timeout=240)
    assert proc.returncode == 0, err.decode()[-3000:]
    params, card = load_model(out / "model.safetensors")
    assert card["model"] == "reach" and card["state"] == "paper"
    assert card["encoding"] == "unit" and card["shield"]  # the measured defaults
    assert card["train"]["actors"] == 2 and card["env_steps"] >= 2000
    assert "validation" in card and 0.0 <= card["validation"]["success_rate"] <= 1.0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["env_steps"] >= 60000 and summary["updates"] > 0
    # every transition is one env step's; the learner's channel counts what it overwrote
    assert 0 < summary["received"] <= summary["env_steps"]
    assert isinstance(summary["overwritten"], int) and summary["overwritten"] >= 0
    # A follower can use it with numpy alone.
    width = 12 + 8  # unit-encoded paper state, then the shield's mask
    assert mlp_forward(params, np.zeros((3, width), dtype=np.float32)).shape == (3, 8)
    obs = build_observation((0.5, 0.0), (0.0, -0.3), np.zeros((0, 2)), np.zeros(0))
    assert 0 <= DQNPolicy(out / "model.safetensors").act(obs) < 8


def test_resume_after_the_learner_is_killed(tmp_path: Path, endpoint: str) -> None:
    out = tmp_path / "run"
    proc = train(out, endpoint, "--minutes", "5")
    checkpoint = out / CHECKPOINT
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not (
        checkpoint.exists() and (out / "processes.json").exists() and _updates(out) > 0
    ):
        time.sleep(0.5)
    assert checkpoint.exists(), "no checkpoint"
    before = _updates(out)
    pids = json.loads((out / "processes.json").read_text())
    os.killpg(pids["learner/train"], signal.SIGKILL)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 1 and "learner died" in err.decode()
    # The learner died before its summary: swarm train writes one that says so.
    dead = json.loads((out / "summary.json").read_text())
    assert not dead["ok"] and not dead["complete"] and "exit status -9" in dead["message"]
    assert dead["processes"]["learner/train"]["unexpected"] and dead["checkpoint"]
    proc = train(out, endpoint, "--resume", "--steps", "1")  # any step count: stops at once
    _, err = proc.communicate(timeout=180)
    assert proc.returncode == 0, err.decode()[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["updates"] >= before > 0  # continued from the checkpoint, not from zero
    assert load_model(out / "model.safetensors")[1]["updates"] >= before


def _updates(out: Path) -> int:
    try:
        return int(read_checkpoint(out / CHECKPOINT)["core"]["updates"])
    except (OSError, EOFError, KeyError, pickle.UnpicklingError):
        return 0


def test_training_writes_tensorboard_scalars(tmp_path: Path) -> None:
    from swarm.learn.config import TrainConfig
    from swarm.learn.trainer import TrainingSession

    session = TrainingSession(TrainConfig(out=str(tmp_path), eval_episodes=10))
    session.validate()
    session.close()
    assert (tmp_path / "scalars.csv").read_text().startswith("time_s,")
    events = list((tmp_path / "tb").glob("events.out.tfevents.*"))
    assert events and events[0].stat().st_size > 0
