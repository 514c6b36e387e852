"""``infra/slurm-train.sbatch`` run as Slurm would run it, with stand-ins for ``srun`` and
``scontrol`` on one machine (loopback): the router and the learner in the batch shell, one actor
per srun task with its rank as its index, every process gone at the end, and Slurm's SIGINT
before the time limit ending the run with a model."""

from __future__ import annotations

import json
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from swarm.bus import Bus
from swarm.config import BusConfig
from swarm.keys import process_of
from swarm.messages import Status
from swarm.policy.modelio import load_model
from tests.conftest import finish, free_port, wait_for_port

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[2]
SCRIPT = REPO / "infra" / "slurm-train.sbatch"
SMALL = ["--n-envs", "32", "--learning-starts", "2000", "--eval-every-s", "3"]
SMALL += ["--eval-episodes", "20", "--checkpoint-every-s", "2", "--replay-capacity", "20000"]

# srun: N copies of the command here, SLURM_PROCID 0..N-1; SIGTERM and SIGINT go on to them as
# a SIGTERM (srun forwards signals to its tasks), and srun ends when they all have.
SRUN = """#!/bin/bash
n=1
while [[ $1 == -* ]]; do
  case $1 in --ntasks=*) n=${1#*=} ;; -n) n=$2; shift ;; esac
  shift
done
pids=()
for ((i = 0; i < n; i++)); do SLURM_PROCID=$i "$@" & pids+=($!); done
echo "${pids[@]}" > "$SRUN_PIDS"
trap 'kill -TERM "${pids[@]}" 2>/dev/null' TERM INT
for p in "${pids[@]}"; do while kill -0 "$p" 2>/dev/null; do wait "$p"; done; done
"""
# scontrol show hostnames LIST: the first node is this machine, then a long list (a reader
# that stops after the first line would break scontrol's pipe).
SCONTROL = "#!/bin/bash\necho 127.0.0.1\nfor i in $(seq 5000); do echo node$i; done\n"


def start(tmp_path: Path, *args: str, tasks: int = 3) -> tuple[subprocess.Popen[str], Path, str]:
    """The batch script with ``tasks`` tasks (1 learner + actors) and the stand-ins first on
    PATH; returns the process, its --out and the router's endpoint."""
    shims = tmp_path / "bin"
    shims.mkdir()
    for name, text in (("srun", SRUN), ("scontrol", SCONTROL)):
        (shims / name).write_text(text)
        (shims / name).chmod(stat.S_IRWXU)
    port = free_port()
    out = tmp_path / "out"
    env = {
        **os.environ,
        "PATH": f"{shims}:{Path(sys.executable).parent}:{os.environ['PATH']}",
        "SLURM_NTASKS": str(tasks),
        "SLURM_JOB_ID": "42",
        "SLURM_JOB_NODELIST": "node[1-2]",
        "SWARM_PORT": str(port),
        "SWARM_LISTEN": f"tcp/127.0.0.1:{port}",
        "SWARM_OUT": str(out),
        "SRUN_PIDS": str(tmp_path / "srun-pids"),
    }
    proc = subprocess.Popen(
        ["bash", str(SCRIPT), *SMALL, *args],
        env=env,
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    return proc, out, f"tcp/127.0.0.1:{port}"


def watch(proc: subprocess.Popen[str], endpoint: str, until: float) -> dict[str, float]:
    """Each actor's last env_steps from its status, while the script runs (at most ``until``
    seconds)."""
    steps: dict[str, float] = {}
    deadline = time.monotonic() + until
    wait_for_port(endpoint, proc, timeout=until)  # the router listens once it has started
    with Bus(BusConfig(connect=(endpoint,)), "test", "probe") as bus:
        statuses = bus.subscribe(bus.keys.status("actor"), Status, capacity=256)
        while proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.2)
            for key, st in statuses.drain():
                steps[process_of(key)] = st.counters.get("env_steps", 0.0)
    return steps


def left_over(out: Path, within: float = 0.0) -> list[str]:
    """The command lines of processes running with ``out`` in them, once none is or
    ``within`` seconds have passed."""
    deadline = time.monotonic() + within
    while True:
        found = []
        for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
            try:
                text = cmdline.read_bytes().replace(b"\0", b" ").decode()
            except OSError:
                continue
            if str(out) in text:
                found.append(text)
        if not found or time.monotonic() >= deadline:
            return found
        time.sleep(0.2)


def test_the_slurm_script_trains_one_actor_per_task_and_leaves_no_process(
    tmp_path: Path,
) -> None:
    proc, out, endpoint = start(tmp_path, "--steps", "40000")
    try:
        steps = watch(proc, endpoint, until=180)
        rc, _, err = finish(proc, 60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert rc == 0, err[-3000:]
    # Two srun tasks, indexes 0 and 1 from their ranks, both streaming to the learner.
    assert set(steps) == {"actor/actor0", "actor/actor1"} and min(steps.values()) > 0, steps
    summary = json.loads((out / "summary.json").read_text())
    assert summary["env_steps"] >= 40000 and summary["updates"] > 0
    _, card = load_model(out / "model.safetensors")
    assert card["train"]["actors"] == 2
    assert left_over(out, within=10.0) == []


def test_slurms_sigint_before_the_time_limit_ends_the_run_with_a_model(tmp_path: Path) -> None:
    proc, out, _ = start(tmp_path, "--steps", "100000000")  # only the signal ends it
    try:
        deadline = time.monotonic() + 120
        while not (out / "model.safetensors").exists():  # a first validation exported one
            assert proc.poll() is None, proc.communicate()[1][-3000:]
            assert time.monotonic() < deadline, "no model in 120 s"
            time.sleep(0.2)
        sent = time.monotonic()
        proc.send_signal(signal.SIGINT)  # what --signal=B:INT@120 sends to the batch shell
        rc, _, err = finish(proc, 90)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert rc == 0, err[-3000:]
    assert time.monotonic() - sent < 60  # within the 120 s that Slurm leaves
    summary = json.loads((out / "summary.json").read_text())
    assert summary["updates"] > 0 and summary["env_steps"] < 100000000
    assert (out / "model.safetensors").exists()
    srun_pids = [int(p) for p in (tmp_path / "srun-pids").read_text().split()]
    assert len(srun_pids) == 2
    assert left_over(out, within=10.0) == []


def test_an_allocation_of_one_task_is_a_one_line_error(tmp_path: Path) -> None:
    proc, out, _ = start(tmp_path, tasks=1)
    rc, _, err = finish(proc, 30)
    assert rc == 2 and err.count("\n") == 1 and "--ntasks must be at least 2" in err, err
    assert not out.exists() and left_over(out) == []


def test_a_bad_training_option_ends_the_job_with_the_learners_error(tmp_path: Path) -> None:
    proc, out, _ = start(tmp_path, "--n-envs", "0")
    rc, _, err = finish(proc, 60)
    assert rc == 2, err[-3000:]  # the learner's exit status, as the job's
    assert "swarm agent learner: error: --n-envs must be >= 1" in err.splitlines()
    assert left_over(out, within=10.0) == []
