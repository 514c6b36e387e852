"""The learner's checkpoint: written as a pickle, read back to the same state, legacy files too."""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest
import torch

from swarm.learn.checkpoint import (
    CHECKPOINT,
    LEGACY_CHECKPOINT,
    checkpoint_file,
    read_checkpoint,
    write_checkpoint,
)
from swarm.learn.config import TrainConfig
from swarm.learn.trainer import TrainingSession


def _session(out: Path, resume: bool = False) -> TrainingSession:
    return TrainingSession(
        TrainConfig(
            out=str(out), replay_capacity=4096, learning_starts=1000, batch_size=32, resume=resume
        )
    )


def _trained(out: Path) -> TrainingSession:
    session = _session(out)
    rng, n, width = np.random.default_rng(3), 4096, session.obs_size
    batch = {
        "obs": rng.random((n, width), dtype=np.float32),
        "action": rng.integers(0, 8, n),
        "reward": rng.normal(size=n).astype(np.float32),
        "next_obs": rng.random((n, width), dtype=np.float32),
        "discount": np.full(n, 0.97, dtype=np.float32),
        "priority": rng.random(n),
    }
    session.ingest("actor0", batch, env_steps=n, success_rate=0.5)
    session.train_for(0.3)
    assert session.core.updates > 0
    return session


def _same_state(a: TrainingSession, b: TrainingSession) -> None:
    sa, sb = a.core.state_dict(), b.core.state_dict()
    assert sa["updates"] == sb["updates"] and sa["received"] == sb["received"]
    for key, value in sa["replay"].items():
        np.testing.assert_array_equal(value, sb["replay"][key], err_msg=key)
    for key in ("online", "target", "adam_m", "adam_v"):
        for name, value in sa["learner"][key].items():
            np.testing.assert_array_equal(value, sb["learner"][key][name], err_msg=name)
    assert b.actor_steps == a.actor_steps and b.history == a.history


def test_a_resumed_session_has_the_state_that_was_saved(tmp_path: Path) -> None:
    saved = _trained(tmp_path)
    path = saved.save_checkpoint()
    assert path == tmp_path / CHECKPOINT and checkpoint_file(tmp_path) == path
    assert not list(tmp_path.glob("*.tmp"))  # written to a temporary file, then renamed
    _same_state(saved, _session(tmp_path, resume=True))


def test_a_legacy_torch_checkpoint_still_resumes(tmp_path: Path) -> None:
    # Runs before the pickle format left checkpoint.pt, written by torch.save.
    saved = _trained(tmp_path)
    saved.save_checkpoint()
    state = read_checkpoint(tmp_path / CHECKPOINT)
    (tmp_path / CHECKPOINT).unlink()
    torch.save(state, tmp_path / LEGACY_CHECKPOINT)
    assert checkpoint_file(tmp_path) == tmp_path / LEGACY_CHECKPOINT
    _same_state(saved, _session(tmp_path, resume=True))


def test_the_current_checkpoint_wins_over_a_legacy_one(tmp_path: Path) -> None:
    assert checkpoint_file(tmp_path) is None
    (tmp_path / LEGACY_CHECKPOINT).write_bytes(b"old")
    write_checkpoint(tmp_path / CHECKPOINT, {"a": 1})
    assert checkpoint_file(tmp_path) == tmp_path / CHECKPOINT
    assert read_checkpoint(tmp_path / CHECKPOINT) == {"a": 1}


def test_a_file_that_is_not_a_checkpoint_is_refused(tmp_path: Path) -> None:
    path = tmp_path / CHECKPOINT
    path.write_bytes(pickle.dumps([1, 2, 3]))
    with pytest.raises(ValueError, match="not a checkpoint"):
        read_checkpoint(path)
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        _session(tmp_path / "empty").load_checkpoint()
