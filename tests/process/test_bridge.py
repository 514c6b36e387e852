"""The bridge against emulated Spheros, as real processes: router, emulator, bridge, and this
test on the bus in place of the followers (and, for calibration, the simulator and tracker)."""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from swarm.bridge import inventory as inv
from swarm.bridge.config import emulated_name
from swarm.bridge.emulator import emulated_fleet
from swarm.bus import Bus
from swarm.config import BusConfig
from swarm.messages import Cmd, Led, Status, Truth

pytestmark = pytest.mark.slow

ROBOTS = ("f1", "f2")


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_for(cond: Callable[[], bool], timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.02)
    return False


def spawn(*argv: str, log: Path) -> subprocess.Popen[bytes]:
    with log.open("ab") as f:
        return subprocess.Popen(
            [sys.executable, "-m", *argv],
            stdout=f,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )


def emulator(endpoint: str, port: int, log: Path, *extra: str) -> subprocess.Popen[bytes]:
    return spawn(
        "agents.sphero_emulator",
        "--connect", endpoint, "--serve", f"127.0.0.1:{port}",
        "--robots", ",".join(ROBOTS), *extra, log=log,
    )  # fmt: skip


def stop(proc: subprocess.Popen[bytes], sig: int = signal.SIGINT) -> int:
    if proc.poll() is None:
        os.killpg(proc.pid, sig)
    try:
        return proc.wait(timeout=15)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        raise AssertionError("process did not exit") from None


class Rig:
    """Router (the test's fixture), emulator and bridge; the test publishes cmd and led."""

    def __init__(self, tmp: Path, endpoint: str, cal: inv.Calibration) -> None:
        self.tmp, self.endpoint, self.cal = tmp, endpoint, cal
        self.port = free_port()
        self.inventory = tmp / "inventory.yaml"
        inv.Inventory(
            tuple(inv.RobotEntry(r, name=emulated_name(r), calibration=cal) for r in ROBOTS),
            adapter=f"tcp://127.0.0.1:{self.port}",
        ).save(self.inventory)
        self.report = tmp / "bridge.json"
        self.emu = emulator(endpoint, self.port, tmp / "emulator.log")
        self.bridge = spawn(
            "agents.bridge",
            "--connect", endpoint, "--inventory", str(self.inventory),
            "--report", str(self.report), "--stagger", "0.05",
            log=tmp / "bridge.log",
        )  # fmt: skip

    def close(self) -> None:
        for p in (self.bridge, self.emu):
            if p.poll() is None:
                stop(p)


@pytest.fixture
def rig(tmp_path: Path, router: str) -> Iterator[tuple[Rig, Bus]]:
    r = Rig(tmp_path, router, inv.Calibration(30.0, 150.0))
    with Bus(BusConfig(connect=(router,)), "test", "probe") as bus:
        try:
            yield r, bus
        finally:
            r.close()


def links(bus: Bus) -> Callable[[], dict[str, Status]]:
    sub = bus.subscribe(bus.keys.status("bridge", "*"), Status)
    seen: dict[str, Status] = {}

    def poll() -> dict[str, Status]:
        for key, st in sub.drain():
            seen[key.rsplit("/", 1)[1]] = st
        return seen

    return poll


def connected(poll: Callable[[], dict[str, Status]], robot: str) -> bool:
    st = poll().get(robot)
    return st is not None and st.counters.get("connected") == 1.0


@pytest.mark.timeout(120)
def test_commands_and_leds_reach_the_emulated_robot_as_sphero_packets(rig: tuple[Rig, Bus]) -> None:
    r, bus = rig
    poll = links(bus)
    assert wait_for(lambda: all(connected(poll, x) for x in ROBOTS), 20), poll()
    motion = bus.latest(bus.keys.hw_cmd("f1"), Cmd)
    leds = bus.latest(bus.keys.hw_led("f1"), Led)
    cmd = bus.publisher(bus.keys.cmd("f1"), Cmd)
    truth = emulated_fleet(ROBOTS, 127.5)[0].truth  # the emulator's defaults
    for vx, vy in ((0.12, 0.0), (0.0, -0.1), (-0.08, 0.06)):
        units, heading = inv.velocity_to_roll(vx, vy, r.cal, 1.0)
        want = inv.roll_to_velocity(units, heading, truth)
        got: list[Cmd] = []

        def matches(
            want: tuple[float, float] = want, got: list[Cmd] = got, vx: float = vx, vy: float = vy
        ) -> bool:
            cmd.send(robot="f1", vx=vx, vy=vy, source_stamp=None)
            m = motion.poll()
            if m is not None:
                got.append(m)
            return m is not None and math.hypot(m.vx - want[0], m.vy - want[1]) < 1e-9

        assert wait_for(matches, 5), (vx, vy, want, got[-3:])
    # LED: colour times brightness reaches the robot; the emulator shows it to the simulator.
    led = bus.publisher(bus.keys.led("f1"), Led)
    led.send(robot="f1", r=0, g=200, b=100, brightness=0.5)
    assert wait_for(lambda: (m := leds.poll()) is not None and (m.r, m.g, m.b) == (0, 255, 128), 5)
    # Commands stop (a follower that dies): the watchdog stops the robot within its timeout.
    cmd.send(robot="f1", vx=0.12, vy=0.0, source_stamp=None)
    assert wait_for(lambda: (m := motion.poll()) is not None and m.vx != 0.0, 2)
    last = time.monotonic()
    assert wait_for(lambda: (m := motion.poll()) is not None and m.vx == 0.0 and m.vy == 0.0, 2)
    stopped_after = time.monotonic() - last
    assert stopped_after < 0.5 + 0.25, f"stopped {stopped_after:.2f} s after the last command"
    # An emergency stop holds the robot whatever commands say, until released.
    estop = [sys.executable, "-m", "swarm", "stop", "--connect", r.endpoint]
    done = subprocess.run(estop, capture_output=True, text=True, timeout=30)
    assert done.returncode == 0, done.stderr
    assert "bridges listening: bridge" in done.stdout
    for _ in range(20):
        cmd.send(robot="f1", vx=0.12, vy=0.0, source_stamp=None)
        time.sleep(0.05)
    assert (m := motion.poll()) is not None and m.vx == 0.0, m
    subprocess.run([*estop, "--release"], capture_output=True, timeout=30, check=True)

    def moving() -> bool:
        cmd.send(robot="f1", vx=0.12, vy=0.0, source_stamp=None)
        m = motion.poll()
        return m is not None and m.vx != 0.0

    assert wait_for(moving, 5), "commands did not drive the robot after the release"
    # SIGTERM: every robot stopped, links closed, report written, exit 0.
    assert stop(r.bridge, signal.SIGTERM) == 0
    report = json.loads(r.report.read_text())
    assert report["never_connected"] == []
    assert report["robots"]["f1"]["watchdog_stops"] >= 1


@pytest.mark.timeout(120)
def test_bridge_reconnects_after_the_emulator_is_killed_and_restarted(
    rig: tuple[Rig, Bus],
) -> None:
    r, bus = rig
    poll = links(bus)
    assert wait_for(lambda: all(connected(poll, x) for x in ROBOTS), 20), poll()
    stop(r.emu, signal.SIGKILL)
    assert wait_for(lambda: not connected(poll, "f1"), 10), "the bridge did not notice"
    assert r.bridge.poll() is None
    r.emu = emulator(r.endpoint, r.port, r.tmp / "emulator2.log")
    assert wait_for(lambda: all(connected(poll, x) for x in ROBOTS), 30), poll()
    assert poll()["f1"].counters["connects"] == 2.0
    motion = bus.latest(bus.keys.hw_cmd("f2"), Cmd)
    cmd = bus.publisher(bus.keys.cmd("f2"), Cmd)

    def moving() -> bool:
        cmd.send(robot="f2", vx=0.0, vy=0.1, source_stamp=None)
        m = motion.poll()
        return m is not None and m.vy != 0.0

    assert wait_for(moving, 5), "commands did not flow after the reconnection"


@pytest.mark.timeout(120)
def test_corrupt_answers_are_counted_and_a_missing_robot_leaves_the_others_running(
    tmp_path: Path, router: str
) -> None:
    port = free_port()
    inventory = tmp_path / "inventory.yaml"
    inv.Inventory(
        tuple(inv.RobotEntry(x, name=emulated_name(x)) for x in ROBOTS),
        adapter=f"tcp://127.0.0.1:{port}",
    ).save(inventory)
    emu = emulator(router, port, tmp_path / "emulator.log", "--corrupt", "0.2", "--not-found", "f2")
    report = tmp_path / "bridge.json"
    bridge = spawn(
        "agents.bridge",
        "--connect", router, "--inventory", str(inventory), "--report", str(report),
        "--scan-timeout", "0.3", "--retry-max", "1",
        log=tmp_path / "bridge.log",
    )  # fmt: skip
    try:
        with Bus(BusConfig(connect=(router,)), "test", "probe") as bus:
            poll = links(bus)
            cmd = bus.publisher(bus.keys.cmd("f1"), Cmd)
            motion = bus.latest(bus.keys.hw_cmd("f1"), Cmd)
            assert wait_for(lambda: connected(poll, "f1"), 20), poll()
            t_end = time.monotonic() + 4.0
            moved = 0
            while time.monotonic() < t_end:
                cmd.send(robot="f1", vx=0.1, vy=0.0, source_stamp=None)
                m = motion.poll()
                moved += m is not None and m.vx != 0.0
                time.sleep(0.05)
            assert moved > 10, "f1 did not drive through the corrupt link"
            f1, f2 = poll()["f1"].counters, poll()["f2"].counters
            assert f1["corrupt_packets"] > 0, f1
            assert f2["connected"] == 0.0 and f2["attempts"] >= 2, f2
            assert bridge.poll() is None
        assert stop(bridge) == 0
    finally:
        stop(emu)
        if bridge.poll() is None:
            stop(bridge, signal.SIGKILL)
    out = json.loads(report.read_text())
    assert out["never_connected"] == ["f2"]
    assert "not found" in out["robots"]["f2"]["last_error"]
    assert "f2 never connected" in (tmp_path / "bridge.log").read_text()


@pytest.mark.parametrize(
    ("text", "args", "needle"),
    [
        ("robots:\n  f1: SK-f1\n  f1: SK-f2\n", (), "given twice"),
        ("robots:\n  f1: {name: SK-f1, colour: red}\n", (), "unknown key 'colour'"),
        ("robots:\n  f1: SK-f1\n", ("--robots", "f1,f9"), "no robot 'f9'"),
        ("robots:\n  f1: SK-f1\nadapter: usb\n", (), "adapter must be ble or tcp"),
    ],
)
def test_a_bad_inventory_is_one_line_naming_the_problem(
    tmp_path: Path, text: str, args: tuple[str, ...], needle: str
) -> None:
    path = tmp_path / "inventory.yaml"
    path.write_text(text)
    argv = ["swarm", "agent", "bridge", "--inventory", str(path), *args]
    argv += ["--connect", f"tcp/127.0.0.1:{free_port()}"]
    done = subprocess.run([sys.executable, "-m", *argv], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], done.stderr


@pytest.mark.timeout(180)
def test_calibrate_bridge_measures_heading_offset_and_speed_gain(
    tmp_path: Path, router: str
) -> None:
    port, seed = free_port(), 3
    robots = ("leader", "f1")
    truth = {r.robot: r.truth for r in emulated_fleet(robots, 127.5, 90.0, 0.2, seed=seed)}
    inventory = tmp_path / "inventory.yaml"
    inv.Inventory(
        tuple(inv.RobotEntry(x, name=emulated_name(x)) for x in robots),
        adapter=f"tcp://127.0.0.1:{port}",
    ).save(inventory)
    procs = [
        spawn(
            "agents.sphero_emulator",
            "--connect", router, "--serve", f"127.0.0.1:{port}", "--robots", "leader,f1",
            "--heading-spread", "90", "--gain-spread", "0.2", "--seed", str(seed),
            log=tmp_path / "emulator.log",
        ),
        spawn(
            "agents.simulator",
            "--connect", router, "--robots", "leader,f1", "--hardware", "true",
            "--seed", str(seed), log=tmp_path / "sim.log",
        ),
        spawn("agents.tracker", "--connect", router, log=tmp_path / "tracker.log"),
    ]  # fmt: skip
    try:
        time.sleep(3.0)
        cmd = [sys.executable, "-m", "swarm", "calibrate", "bridge", "--inventory"]
        cmd += [str(inventory), "--robot", "f1", "--connect", router, "--drive", "1.2"]
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        assert done.returncode == 0, done.stderr
    finally:
        for p in procs:
            stop(p)
    cal = inv.load(inventory).entry("f1").calibration
    want = truth["f1"]
    err = (cal.heading_offset_deg - want.heading_offset_deg + 180.0) % 360.0 - 180.0
    assert abs(err) < 4.0, (cal, want, done.stdout)
    assert abs(cal.speed_per_mps / want.speed_per_mps - 1.0) < 0.08, (cal, want, done.stdout)


@pytest.mark.timeout(240)
def test_formation_through_emulated_hardware_and_a_killed_follower_stops(
    tmp_path: Path, endpoint: str
) -> None:
    """followers -> bridge -> emulated Spheros (spherov2's bytes) -> simulator -> camera ->
    tracker, which identifies each robot by lighting its LED through the bridge."""
    out = tmp_path / "run"
    port = free_port()
    argv = [sys.executable, "-m", "swarm", "up", "--robots", "emulated", "--out", str(out)]
    argv += ["--listen", endpoint, "--emulator-serve", f"127.0.0.1:{port}", "--quiet"]
    argv += ["--duration", "28", "--seed", "1", "--camera", "synthetic"]  # LEDs via the bridge
    proc = subprocess.Popen(
        argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True
    )
    try:
        assert wait_for(lambda: (out / "processes.json").exists() or proc.poll() is not None, 90)
        pids = json.loads((out / "processes.json").read_text())
        assert {"bridge/bridge", "sphero-emulator/emulator", "simulator/sim"} <= set(pids)
        with Bus(BusConfig(connect=(endpoint,)), "test", "probe") as bus:
            truth = bus.latest(bus.keys.truth("f1"), Truth)
            time.sleep(22.0)
            os.kill(pids["follower/f1"], signal.SIGKILL)
            killed = time.monotonic()

            def still() -> bool:
                t = truth.poll()
                return t is not None and math.hypot(t.vx, t.vy) < 0.005

            assert wait_for(still, 3.0), "f1 kept moving after its follower died"
            stopped = time.monotonic() - killed
        proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    m = json.loads((out / "metrics.json").read_text())
    assert stopped < 0.5 + 0.6, f"f1 stopped {stopped:.2f} s after its follower died"
    assert m["collisions"] == 0
    assert all(m["reach_time_s"][f] is not None for f in ("f1", "f2", "f3")), m["reach_time_s"]
    for f in ("f2", "f3"):  # the same generous bound as the simulator's own run
        assert m["per_follower"][f]["error_m"]["mean"] < 0.05, m["per_follower"]
    assert set(m["bridge"]) == {"leader", "f1", "f2", "f3"}
    assert all(link["connects"] == 1 for link in m["bridge"].values()), m["bridge"]
    # The tracker identified the robots by their LEDs, lit through the bridge.
    assert all(link["led_writes"] >= 2 for link in m["bridge"].values()), m["bridge"]
    assert m["bridge_latency_ms"]["p99"] is not None
    assert "follower/f1" in m["message"]  # a dead process fails the run


def test_the_example_inventory_loads() -> None:
    example = inv.load(Path(__file__).parents[2] / "infra" / "inventory.example.yaml")
    assert example.ids == ("leader", "f1", "f2", "f3")
    assert example.entry("f2").address == "C4:7E:11:22:33:44"
