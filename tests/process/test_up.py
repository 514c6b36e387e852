"""Real formation runs: every role its own process, talking over Zenoh on loopback."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from swarm.bus import Bus
from swarm.config import BusConfig
from swarm.messages import Sense, Truth
from swarm.runtime.introspect import subscriptions
from tests.conftest import finish

pytestmark = pytest.mark.slow


def start_up(out: Path, endpoint: str, *args: str) -> subprocess.Popen[bytes]:
    cmd = [sys.executable, "-m", "swarm", "up", "--out", str(out), "--listen", endpoint, "--quiet"]
    return subprocess.Popen(
        [*cmd, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True
    )


def wait_for(cond: Callable[[], bool], timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.05)
    return False


def wait_processes(out: Path, proc: subprocess.Popen[bytes]) -> dict[str, int]:
    path = out / "processes.json"
    assert wait_for(lambda: path.exists() or proc.poll() is not None, 60), "run never started"
    assert proc.poll() is None, proc.communicate()
    return dict(json.loads(path.read_text()))


def test_formation_run_is_clean_decentralised_and_robust(tmp_path: Path, endpoint: str) -> None:
    out = tmp_path / "run"
    proc = start_up(out, endpoint, "--followers", "3", "--duration", "120", "--seed", "1")
    pids = wait_processes(out, proc)
    roles = {"router/router", "simulator/sim", "tracker/tracker", "leader/leader"}
    assert set(pids) == roles | {"follower/f1", "follower/f2", "follower/f3"}
    # The learned policies (the default --policy dqn) run on numpy alone: no follower loads torch.
    for fid in ("f1", "f2", "f3"):
        maps = Path(f"/proc/{pids[f'follower/{fid}']}/maps").read_text()
        assert "libtorch" not in maps, f"follower/{fid} loaded torch"
    with Bus(BusConfig(connect=(endpoint,)), "test", "probe") as bus:
        # Decentralisation: a follower's only subscription is its own sense key. A process is
        # listed once its session and subscriptions are declared, which a loaded machine may
        # take a while to do after the process has started.
        wanted = {"leader/leader": 2, "follower/f1": 1, "follower/f2": 1, "follower/f3": 1}
        deadline = time.monotonic() + 60.0
        subs = subscriptions(bus.session, bus.keys)
        while time.monotonic() < deadline and any(
            len(subs.get(p, ())) < n for p, n in wanted.items()
        ):
            time.sleep(0.5)
            subs = subscriptions(bus.session, bus.keys)
        for fid in ("f1", "f2", "f3"):
            assert subs[f"follower/{fid}"] == {bus.keys.sense(fid)}, subs
        # The leader reads its own pose and its own local view (the safety filter).
        assert subs["leader/leader"] == {bus.keys.pose("leader"), bus.keys.sense("leader")}
        # Malformed messages on the robots' keys: dropped and counted, without harm.
        garbage = [b"", b"\x00\x01not msgpack", json.dumps({"vx": 1e9}).encode()]
        bad = {
            bus.keys.cmd("f1"): "simulator/sim",
            bus.keys.sense("f2"): "follower/f2",
            bus.keys.pose("leader"): "leader/leader",
        }
        for key in bad:
            for payload in garbage:
                bus.session.put(key, payload)
        # The tracker tells f1 the arena's four walls (2.5 x 2 m, all within its 3 m range).
        senses = bus.subscribe(bus.keys.sense("f1"), Sense, capacity=64)
        time.sleep(20.0)
        seen = [msg for _, msg in senses.drain()]
        assert seen, "no sense message for f1"
        for msg in seen:
            assert sorted(e.id for e in msg.entries if e.wall) == [
                "wall-east",
                "wall-north",
                "wall-south",
                "wall-west",
            ]
    proc.send_signal(signal.SIGINT)  # Ctrl-C: a clean stop, reports written
    rc, stdout, stderr = finish(proc)
    assert rc == 0, stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["ok"], m["message"]
    for name, e in m["processes"].items():
        assert e["returncode"] == 0 and e["signal_sent"] == "SIGINT", (name, e)
    for key, proc_name in bad.items():
        assert m["dropped_by_process"][proc_name] == len(garbage), (key, m["dropped_by_process"])
    assert m["dropped_messages"] == len(garbage) * len(bad)
    assert m["collisions"] == 0
    assert all(m["reach_time_s"][f] is not None for f in ("f1", "f2", "f3")), m["reach_time_s"]
    assert m["formation_error_m"]["mean"] < 0.05  # generous: measured ~0.007 m
    assert m["min_separation_m"] > 2 * 0.0365
    assert m["ticks"] > 0 and m["latency_ms"]["samples"] > 0
    assert isinstance(m["escape_ticks"], int)  # the followers' stall-escape ticks, summed
    assert (out / "run.png").stat().st_size > 10_000
    assert "formation error" in stdout


def test_robot_stops_when_its_follower_is_killed(tmp_path: Path, endpoint: str) -> None:
    out = tmp_path / "run"
    proc = start_up(out, endpoint, "--followers", "2", "--duration", "16", "--seed", "2")
    pids = wait_processes(out, proc)
    with Bus(BusConfig(connect=(endpoint,)), "test", "probe") as bus:
        truth = bus.latest(bus.keys.truth("f1"), Truth)

        def speed() -> float:
            msg = truth.poll()
            return math.inf if msg is None else math.hypot(msg.vx, msg.vy)

        assert wait_for(lambda: speed() > 0.05, 20), "f1 never moved"
        time.sleep(2.0)
        os.killpg(pids["follower/f1"], signal.SIGKILL)
        killed = time.monotonic()
        # Command timeout 0.1 s, then the velocity loop (tau 0.15 s) brings it to rest.
        assert wait_for(lambda: speed() < 0.005, 3.0), "f1 kept moving after its follower died"
        stopped_after = time.monotonic() - killed
        time.sleep(1.0)
        assert speed() < 0.005
    proc.send_signal(signal.SIGINT)  # no need to wait out the run: the death is on record
    rc, _, stderr = finish(proc)
    assert rc == 1
    assert "follower/f1 died" in stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["processes"]["follower/f1"]["unexpected"]
    # The others ran on until the Ctrl-C and stopped cleanly.
    for name in ("follower/f2", "leader/leader", "simulator/sim", "tracker/tracker"):
        assert m["processes"][name]["returncode"] == 0, m["processes"][name]
    assert stopped_after < 3.0
