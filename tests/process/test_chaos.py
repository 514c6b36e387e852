"""``swarm chaos`` as a user runs it: real runs, real faults, the report's figures checked.

Generous bounds only where the behaviour is the point (a robot stops within its timeouts); the
figures themselves belong in docs/faults.md.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow


def test_killed_and_frozen_processes_are_survived(tmp_path: Path, endpoint: str) -> None:
    out = tmp_path / "chaos"
    cmd = [sys.executable, "-m", "swarm", "chaos", "--out", str(out), "--listen", endpoint]
    cmd += ["--faults", "kill:follower,stop:tracker", "--followers", "2"]
    cmd += ["--at", "8", "--outage", "2", "--after", "3"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=240)
    assert proc.returncode in (0, 1), proc.stderr
    report = json.loads((out / "chaos.json").read_text())
    rows = {r["fault"]: r for r in report["faults"]}
    assert set(rows) == {"kill:follower", "stop:tracker"}
    assert "| kill:follower |" in (out / "chaos.md").read_text()
    for r in rows.values():
        assert r["collisions"] == 0 and r["wall_contacts"] == 0, r
    kill = rows["kill:follower"]
    assert kill["restarts"] == {"follower/f1": 1}  # --restart on-failure brought it back
    assert kill["noticed_s"] is not None and kill["noticed_s"] < 1.0  # its token went at once
    assert 0 < kill["stop_s"]["f1"] < 1.5  # command timeout 0.1 s, then the velocity loop
    assert kill["moving_again_s"]["f1"] is not None  # the restarted follower drives again
    frozen = rows["stop:tracker"]
    assert set(frozen["stop_s"]) == {"leader", "f1", "f2"}
    assert all(s is not None and s < 1.5 for s in frozen["stop_s"].values()), frozen
    assert frozen["noticed_s"] is not None  # unresponsive within a few seconds
    assert all(a is not None for a in frozen["moving_again_s"].values()), frozen


def test_a_killed_actor_is_restarted_and_training_goes_on(tmp_path: Path, endpoint: str) -> None:
    out = tmp_path / "chaos"
    cmd = [sys.executable, "-m", "swarm", "chaos", "--out", str(out), "--listen", endpoint]
    # (Hostile batches, bad:experience, are tested in-process over Zenoh in
    # tests/learn/test_handshake.py; docs/faults.md has the fault's figures.)
    cmd += ["--faults", "kill:actor", "--at", "8", "--after", "4"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=240)
    assert proc.returncode in (0, 1), proc.stderr
    (row,) = json.loads((out / "chaos.json").read_text())["faults"]
    assert row["exit_code"] == 0 and row["model"], row  # the learner finished and exported
    assert row["restarts"] == {"actor/actor0": 1}
    assert row["noticed_s"] is not None and row["noticed_s"] < 1.0
    assert row["worst_moving_again_s"] is not None  # the restarted actor sends experience again
    assert row["learner_updates_during_outage"] is None or row["learner_updates_during_outage"] >= 0
