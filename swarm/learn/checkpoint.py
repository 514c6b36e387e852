"""The learner's checkpoint file: where it lies in a run's directory, written and read.

A checkpoint holds numpy arrays and plain Python values only (the learner's networks, Adam
moments, replay and counters; :meth:`~swarm.learn.trainer.TrainingSession.save_checkpoint`), so
it is a pickle (protocol 5, the arrays' buffers written as they are): with a full replay of
200 000 transitions (37 MB) it is written in 41-67 ms, where ``torch.save`` of the same dict
took 0.41 s (54 MB), and 5.8 s with a replay of 2 000 000, while the learner's experience
channel filled (``swarm bench learner``; docs/learning.md, "Checkpoints"). Runs written before this
format kept a ``torch.save`` file, ``checkpoint.pt``; :func:`checkpoint_file` still finds it
and :func:`read_checkpoint` still reads it (with torch), so such a run resumes.

This module needs no torch (the launchers ask it where a run's checkpoint is).
"""

from __future__ import annotations

import os
import pickle
import zipfile
from pathlib import Path
from typing import Any

CHECKPOINT = "checkpoint.pkl"
"""The checkpoint's file name in a run's directory."""
LEGACY_CHECKPOINT = "checkpoint.pt"
"""The file name of a checkpoint written by ``torch.save`` (runs before 2026-12-25)."""


def checkpoint_file(out: Path) -> Path | None:
    """The checkpoint of the run in directory ``out``, or None where it has none (the current
    format first, then the legacy one)."""
    for name in (CHECKPOINT, LEGACY_CHECKPOINT):
        if (out / name).is_file():
            return out / name
    return None


def write_checkpoint(path: Path, state: dict[str, Any]) -> None:
    """``state`` to ``path`` atomically: a reader finds the old file or the whole new one."""
    tmp = path.with_suffix(".tmp")
    with open(tmp, "wb") as f:
        pickle.dump(state, f, protocol=5)
    os.replace(tmp, path)


def read_checkpoint(path: Path) -> dict[str, Any]:
    """The state that :func:`write_checkpoint` wrote to ``path`` (or a legacy ``torch.save``
    file, a zip archive, read with torch).

    A checkpoint is code as well as data (pickle): read only the checkpoints of your own runs.
    """
    if zipfile.is_zipfile(path):
        import torch

        state = torch.load(path, weights_only=False)
    else:
        with open(path, "rb") as f:
            state = pickle.load(f)
    if not isinstance(state, dict):
        raise ValueError(f"{path}: not a checkpoint (a {type(state).__name__}, not a dict)")
    return state
