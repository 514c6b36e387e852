"""Fuzzing live runs: ``swarm fuzz`` on every key some process subscribes to, while a simulated
formation, a formation through the bridge and emulated Spheros, and a training run go on.

Nothing may crash, each process must count exactly the payloads it got as dropped, the formation
must hold its error bound, and no process may grow by more than a bounded amount of memory.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zenoh

from swarm.bench_security import SecurityBenchConfig, fuzz_run
from swarm.bus import Bus
from swarm.config import BusConfig
from swarm.keys import Keys
from swarm.launch.supervisor import rss_mib
from swarm.messages import MAX_MESSAGE_BYTES, Status
from tests.conftest import free_port

pytestmark = pytest.mark.slow

RSS_GROWTH_LIMIT_MIB = 32.0
"""Largest growth of a process's resident memory over the fuzzing (measured 3-8 MiB: buffers
that 1 MiB payloads once needed)."""

RSS_SECOND_HALF_LIMIT_MIB = 8.0
"""Largest growth over the second half of the fuzzing: memory that stopped growing (measured
under 2 MiB)."""


def wait_file(path: Path, proc: subprocess.Popen[bytes], timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while not path.exists():
        assert proc.poll() is None, proc.communicate()[1].decode()[-3000:]
        assert time.monotonic() < deadline, f"{path} never appeared"
        time.sleep(0.1)


def run_fuzz(endpoint: str, report: Path, duration: float, seed: int) -> dict:
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "swarm",
            "fuzz",
            "--connect",
            endpoint,
            "--duration",
            str(duration),
            "--rate-hz",
            "150",
            "--seed",
            str(seed),
            "--report",
            str(report),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    data: dict = json.loads(report.read_text())
    return data


def fuzz_formation(tmp_path: Path, kind: str) -> dict:
    """``swarm bench security``'s fuzzed run of ``kind`` (2 followers, 2 x 4 s of fuzzing)."""
    cfg = SecurityBenchConfig(followers=2, fuzz_seconds=8.0, fuzz_rate_hz=150.0, seed=0)
    result: dict = fuzz_run(cfg, kind, tmp_path, free_port(), serve_port=free_port())
    assert "error" not in result, result["error"]
    return result


def check_run(r: dict) -> None:
    assert r["returncode"] == 0 and r["ok"], r["problems"]
    assert r["crashed"] == []  # every process exited 0, none by an unexpected signal
    assert r["collisions"] == 0
    assert r["formation_error_m"]["mean"] < 0.05  # the unfuzzed run's bound
    expected = r["expected_drops"]
    assert r["sent_total"] > 500 and expected
    assert r["counted_drops"] == expected, "a process dropped a fuzzed payload uncounted"
    assert r["cmd_refused"] == 0  # no fuzzed command ever reached the world
    for name, total in r["rss_growth_mib"].items():
        second = r["rss_growth_second_half_mib"][name]
        assert total < RSS_GROWTH_LIMIT_MIB, f"{name} grew by {total:.0f} MiB under fuzzing"
        assert second < RSS_SECOND_HALF_LIMIT_MIB, f"{name} still grows: {second:.0f} MiB"


def test_a_fuzzed_formation_run_counts_every_drop_and_holds(tmp_path: Path) -> None:
    report = fuzz_formation(tmp_path, "sim")
    check_run(report)
    keys = set(report["sent"])
    for role_key in ("cmd/f1", "cmd/fuzz-unknown", "sense/f1", "pose/leader", "truth/f2"):
        assert f"swarm/default/{role_key}" in keys, sorted(keys)
    assert {"simulator/sim", "tracker/tracker", "leader/leader", "supervisor/up"} <= set(
        report["expected_drops"]
    )


def test_a_fuzzed_run_through_the_bridge_counts_every_drop_and_holds(tmp_path: Path) -> None:
    report = fuzz_formation(tmp_path, "emulated")
    check_run(report)
    keys = set(report["sent"])
    for role_key in ("cmd/f1", "led/f2", "stop", "hw/cmd/f1", "hw/cmd/fuzz-unknown"):
        assert f"swarm/default/{role_key}" in keys, sorted(keys)
    assert "bridge/bridge" in report["expected_drops"]


def test_a_fuzzed_training_run_counts_every_drop_and_finishes(tmp_path: Path) -> None:
    """The run lasts until Ctrl-C after the counters are read: a step budget that ran out during
    the fuzzing (faster actors) left payloads with no process to count them."""
    out = tmp_path / "train"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    small = ["--model", "reach", "--actors", "2", "--n-envs", "32", "--learning-starts", "2000"]
    small += ["--eval-every-s", "3", "--eval-episodes", "20", "--replay-capacity", "20000"]
    train = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "swarm",
            "train",
            *small,
            "--minutes",
            "10",
            "--out",
            str(out),
            "--listen",
            endpoint,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )
    try:
        wait_file(out / "processes.json", train, 90)
        pids = json.loads((out / "processes.json").read_text())
        for name in ("actor/actor0", "actor/actor1"):  # lean actors: numpy inference only
            assert "libtorch" not in Path(f"/proc/{pids[name]}/maps").read_text(), name
        with Bus(BusConfig(connect=(endpoint,)), "inspect", "observer") as bus:
            statuses = bus.subscribe(bus.keys.status(), Status)
            time.sleep(3.0)  # the actors are streaming
            report = run_fuzz(endpoint, tmp_path / "fuzz.json", 6.0, seed=2)
            expected = {
                p: n
                for p, n in report["expected_drops"].items()
                if p.split("/")[0] in ("learner", "actor")
            }
            newest: dict[str, float] = {}
            deadline = time.monotonic() + 40  # a loaded learner may decode a backlog for seconds
            while time.monotonic() < deadline and any(
                newest.get(p) != n for p, n in expected.items()
            ):
                for _, st in statuses.drain():
                    newest[f"{st.role}/{st.id}"] = st.counters.get("dropped", 0.0)
                time.sleep(0.2)
        assert train.poll() is None, "the run ended before its drops were counted"
        os.killpg(train.pid, signal.SIGINT)  # Ctrl-C: the learner exports and leaves
        _, err = train.communicate(timeout=120)
    finally:
        if train.poll() is None:
            os.killpg(train.pid, signal.SIGKILL)
    assert train.returncode == 0, err.decode()[-3000:]
    assert any(p.startswith("learner/") for p in expected)
    assert {"actor/actor0", "actor/actor1"} <= set(expected)
    keys = set(report["sent"])
    assert any(k.endswith("/params") for k in keys) and any("/experience/" in k for k in keys)
    assert {p: newest.get(p) for p in expected} == {p: float(n) for p, n in expected.items()}
    summary = json.loads((out / "summary.json").read_text())
    assert summary["env_steps"] > 0 and summary["updates"] > 0
    assert (out / "model.safetensors").exists()


def test_senders_that_come_and_go_do_not_grow_a_robot_process(router: str) -> None:
    """Each session that sends a large payload once cost every receiver 16 MiB for good while
    Zenoh's shared-memory transport was on (eclipse-zenoh/zenoh#2787): now off by default."""
    follower = subprocess.Popen(
        [sys.executable, "-m", "agents.follower", "--connect", router, "--id", "f1"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )
    try:
        keys = Keys("default")
        with Bus(BusConfig(connect=(router,)), "test", "probe") as probe:
            deadline = time.monotonic() + 30
            while "f1" not in probe.live_ids("follower", timeout=0.5):
                assert follower.poll() is None and time.monotonic() < deadline
        rss = []
        for session in range(6):
            with Bus(BusConfig(connect=(router,)), "fuzz", f"s{session}") as bus:
                pub = bus.session.declare_publisher(
                    keys.sense("f1"), congestion_control=zenoh.CongestionControl.BLOCK
                )
                time.sleep(0.3)
                for _ in range(5):
                    pub.put(b"\x00" * (MAX_MESSAGE_BYTES + 1024))
                time.sleep(0.3)
                pub.undeclare()
            mib = rss_mib(follower.pid)
            assert mib is not None, "the follower is gone"
            rss.append(mib)
        assert follower.poll() is None
        assert rss[-1] - rss[1] < 8.0, f"the follower grew with each sender: {rss} MiB"
    finally:
        follower.send_signal(signal.SIGINT)
        follower.communicate(timeout=30)
