"""infra/device-train-scale.sh, the one call prepared for a lent many-core machine, end to end
(here without wheels, on this environment's packages): what comes back, and the figures of
`swarm bench train-scale` from a real one-actor run."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import free_port

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]


def test_the_device_scale_script_leaves_the_table_and_each_run(tmp_path: Path) -> None:
    out = tmp_path / "out"
    env = {
        **os.environ,
        "OUT": str(out),
        "PYTHON": sys.executable,
        "ACTORS": "1",
        "MINUTES": "0.1",
        "WHEELS": str(tmp_path / "no-wheels"),
        "RUNS": str(tmp_path / "runs"),
    }
    cmd = ["bash", str(ROOT / "infra" / "device-train-scale.sh"), "--port", str(free_port())]
    cmd += ["--n-envs", "32", "--eval-every-s", "2", "--eval-episodes", "20"]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert sorted(p.name for p in out.iterdir()) == [
        "console.txt",
        "scalars-local-1.csv",
        "train-scale.json",
    ]
    (run,) = json.loads((out / "train-scale.json").read_text())["runs"]
    assert run["actors"] == 1 and run["exit_code"] == 0 and run["ok"], run
    assert run["env_steps_per_s"] > 0 and run["updates"] > 0 and run["efficiency"] == 1.0
    assert run["validations"] >= 1
    assert 0.5 < run["taken_in"] <= 1.0, run  # a learner of one actor takes its batches in
    assert isinstance(run["overwritten"], int)  # from the learner's summary.json
    assert (tmp_path / "runs" / "train-scale" / "local-1" / "model.safetensors").exists()
    console = (out / "console.txt").read_text()
    assert "cores: " in console and "| local | 1 |" in console
    rows = (out / "scalars-local-1.csv").read_text().splitlines()
    assert rows[0].startswith("time_s,env_steps,updates,") and len(rows) >= 2  # validated
