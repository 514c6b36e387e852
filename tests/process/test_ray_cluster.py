"""``swarm train --cluster ray``: on a local multi-node Ray cluster (Ray's own test utility), an
actor whose process is killed and one whose Ray worker is killed are restarted by Ray and send
experience again, nothing is orphaned, and Ctrl-C stops the run with a model out and nothing left
running; on a local Ray instance, the run ends with its learner."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from swarm.bus import Bus
from swarm.config import BusConfig
from swarm.messages import Experience

pytestmark = pytest.mark.slow

TINY = [
    "--model",
    "reach",
    "--actors",
    "2",
    "--n-envs",
    "16",
    "--learning-starts",
    "500",
    "--eval-every-s",
    "5",
    "--eval-episodes",
    "10",
    "--checkpoint-every-s",
    "5",
    "--replay-capacity",
    "5000",
]


def train(out: Path, endpoint: str, cluster: str, *args: str) -> subprocess.Popen[bytes]:
    cmd = [sys.executable, "-m", "swarm", "train", "--cluster", cluster, *TINY]
    return subprocess.Popen(
        [*cmd, "--out", str(out), "--listen", endpoint, *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )


def wait_for(path: Path, key: str, proc: subprocess.Popen[bytes], timeout: float) -> int:
    """The pid of process ``key`` in ``path`` (processes.json), once written."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()[1].decode()[-3000:]
        try:
            return int(json.loads(path.read_text())[key])
        except (OSError, ValueError, KeyError):
            time.sleep(0.2)
    raise AssertionError(f"no {key} in {path}")


def alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie does not)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def assert_all_gone(pids: set[int], timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and any(alive(p) for p in pids):
        time.sleep(0.2)
    assert not [p for p in pids if alive(p)], "processes left after the run"


@pytest.mark.timeout(480)
def test_ray_restarts_a_killed_actor_on_a_multi_node_cluster(tmp_path: Path, endpoint: str) -> None:
    from ray.cluster_utils import Cluster

    # A head for the learner (and the launcher) and one node per actor: 1 CPU each, on this
    # host's own address (where Ray's test utility puts them). The deadlines are generous: on a
    # loaded 2-core machine Ray's workers, the learner's torch import and the actors' wait for
    # its first parameters take a minute or more.
    cluster = Cluster(
        initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False}
    )
    try:
        for _ in range(2):
            cluster.add_node(num_cpus=1)
        out = tmp_path / "run"
        proc = train(out, endpoint, f"ray:{cluster.address}", "--minutes", "10")
        for name in ("actor/actor0", "actor/actor1"):
            wait_for(out / "processes.json", name, proc, 120)
        before = json.loads((out / "ray.json").read_text())["actors"]
        first: dict[str, str] = {}  # each actor's instance before the kills
        again: dict[str, str] = {}  # and a new one after Ray restarted it
        with Bus(BusConfig(mode="client", connect=(endpoint,)), "test", "watch") as bus:
            batches = bus.subscribe(bus.keys.experience("train"), Experience, capacity=8)
            deadline = time.monotonic() + 150  # for both to stream, then as long for the restarts
            while time.monotonic() < deadline and len(again) < 2:
                assert proc.poll() is None, proc.communicate()[1].decode()[-3000:]
                for _, msg in batches.drain():
                    if len(first) < 2:
                        first.setdefault(msg.actor, msg.instance)
                        if len(first) == 2:  # both stream: kill actor1's process, actor0's worker
                            os.kill(before["actor/actor1"]["pid"], signal.SIGKILL)
                            os.kill(before["actor/actor0"]["worker_pid"], signal.SIGKILL)
                            deadline = time.monotonic() + 150
                    elif msg.instance != first[msg.actor]:
                        again.setdefault(msg.actor, msg.instance)
                time.sleep(0.05)
        assert len(first) == 2, f"not both actors streamed before the kills: {first}"
        assert len(again) == 2, f"no experience from a restarted actor: {first}, {again}"
        os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == 0, err.decode()[-3000:]
        assert "Ray restarted actor/actor1" in err.decode()
        report = json.loads((out / "ray.json").read_text())["actors"]
        for name in ("actor/actor0", "actor/actor1"):
            assert report[name]["restarts"] == 1 and report[name]["pid"] != before[name]["pid"]
        learner = report["learner/train"]  # Ctrl-C: the learner left on SIGINT, no harder
        assert learner["restarts"] == 0 and learner["returncode"] == 0
        assert learner["signal_sent"] == "SIGINT"
        # An actor leaves on SIGINT, or on SIGTERM after its 5 s grace on a loaded machine; never
        # does the launcher need SIGKILL.
        assert {a["signal_sent"] for a in report.values()} <= {"SIGINT", "SIGTERM"}
        assert len({a["node_id"] for a in report.values()}) >= 2  # placed on several nodes
        summary = json.loads((out / "summary.json").read_text())
        assert summary["restarts"] == {"actor/actor0": 1, "actor/actor1": 1}
        assert summary["updates"] > 0 and (out / "model.safetensors").exists()
        left = {a[k] for a in [*before.values(), *report.values()] for k in ("pid", "worker_pid")}
        assert_all_gone(left | set(json.loads((out / "processes.json").read_text()).values()))
    finally:
        cluster.shutdown()


def test_a_local_ray_run_ends_with_its_learner(tmp_path: Path, endpoint: str) -> None:
    out = tmp_path / "run"
    proc = train(out, endpoint, "ray", "--steps", "15000")
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err.decode()[-3000:]
    assert (out / "model.safetensors").exists()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["env_steps"] >= 15000 and summary["updates"] > 0 and "restarts" not in summary
    report = json.loads((out / "ray.json").read_text())
    assert report["cluster"] == "local"
    assert {a["state"] for a in report["actors"].values()} == {"exited"}
    actors = report["actors"].values()
    pids = {*(a["pid"] for a in actors), *(a["worker_pid"] for a in actors)}
    assert_all_gone(pids | set(json.loads((out / "processes.json").read_text()).values()))
