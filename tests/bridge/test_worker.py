"""Tests of one robot's bridge worker against a fake robot: drive, watchdog, LED, reconnect."""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import pytest

from agents import bridge
from swarm.bridge.config import BridgeConfig
from swarm.bridge.inventory import MAX_SPEED_UNITS, Calibration
from swarm.bridge.link import LinkStats
from swarm.bridge.worker import LINK_STATES, Robot, RobotWorker, WorkerSettings, backoff
from swarm.messages import Status, decode, encode

pytestmark = pytest.mark.timeout(30)

FAST = WorkerSettings(
    cmd_timeout=0.2,
    max_speed=1.0,
    retry_initial=0.02,
    retry_max=0.1,
    battery_every=10.0,
    keepalive=10.0,
    max_timeouts=3,
)
CAL = Calibration(heading_offset_deg=30.0, speed_per_mps=100.0)


@dataclass(frozen=True)
class Call:
    t: float
    """When [s, monotonic]."""
    name: str
    args: tuple[int, ...] = ()


@dataclass
class FakeRobot:
    """A Robot that records every call; ``error`` makes healthy() report a failed link."""

    battery_level: tuple[float, str] = (7.9, "ok")
    error: str = ""
    fail_with: type[Exception] | None = None
    """Every roll, led and battery call raises this (after it is recorded)."""
    calls: list[Call] = field(default_factory=list)

    def _note(self, name: str, *args: int) -> None:
        self.calls.append(Call(time.monotonic(), name, args))
        if self.fail_with is not None:
            raise self.fail_with("no answer")

    def roll(self, speed: int, heading: int) -> None:
        self._note("roll", speed, heading)

    def led(self, r: int, g: int, b: int) -> None:
        self._note("led", r, g, b)

    def battery(self) -> tuple[float, str]:
        self._note("battery")
        return self.battery_level

    def last_ack(self) -> float:
        return time.time()

    def healthy(self) -> str:
        return self.error

    def close(self) -> None:
        self.calls.append(Call(time.monotonic(), "close"))

    def rolls(self) -> list[Call]:
        return [c for c in list(self.calls) if c.name == "roll"]

    def moving(self) -> list[Call]:
        return [c for c in self.rolls() if c.args[0] > 0]

    @property
    def closed(self) -> bool:
        return any(c.name == "close" for c in list(self.calls))


def wait_until(pred: Callable[[], object], timeout: float = 2.0) -> None:
    """Poll ``pred`` until it is true; fail the test after ``timeout`` [s]."""
    end = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > end:
            pytest.fail(f"condition not met within {timeout} s")
        time.sleep(0.005)


class Connector:
    """A connect callable: raises ``failures`` times, then hands out ``robots`` in turn."""

    def __init__(self, robots: list[FakeRobot], failures: int = 0) -> None:
        self.robots = list(robots)
        self.failures = failures
        self.times: list[float] = []
        self.lock = threading.Lock()

    def __call__(self) -> Robot:
        with self.lock:
            self.times.append(time.monotonic())
            if self.failures > 0:
                self.failures -= 1
                raise ConnectionError("SK-f1 not found by a 0.1 s scan")
            if not self.robots:
                raise ConnectionError("no more robots")
            return self.robots.pop(0)


@pytest.fixture
def start() -> Iterator[Callable[..., RobotWorker]]:
    """Start workers; every one is stopped and joined at the end of the test."""
    workers: list[RobotWorker] = []

    def make(
        connect: Callable[[], Robot],
        settings: WorkerSettings = FAST,
        calibration: Calibration = CAL,
    ) -> RobotWorker:
        w = RobotWorker("f1", calibration, connect, settings)
        workers.append(w)
        w.start()
        return w

    yield make
    for w in workers:
        w.stop()
    for w in workers:
        w.join(timeout=2.0)
        assert not w.is_alive()


def connected(fake: FakeRobot, start: Callable[..., RobotWorker], **kw: object) -> RobotWorker:
    w = start(Connector([fake]), **kw)
    wait_until(lambda: w.state == "connected" and fake.rolls())
    return w


# ---- backoff ----


def test_backoff_doubles_and_caps() -> None:
    assert [backoff(n, 0.5, 8.0) for n in range(1, 8)] == [0.5, 1.0, 2.0, 4.0, 8.0, 8.0, 8.0]
    assert backoff(0, 0.5, 8.0) == 0.5
    assert backoff(3, 0.25, 0.6) == 0.6


# ---- driving ----


def test_a_new_link_starts_with_a_stop(start: Callable[..., RobotWorker]) -> None:
    fake = FakeRobot()
    w = connected(fake, start)
    assert fake.rolls()[0].args == (0, 0)
    assert w.ever_connected and w.connects == 1 and w.attempts == 1
    snap = w.snapshot()
    assert snap["link"] == LINK_STATES.index("connected") and snap["connected"] == 1.0
    assert "cmd_age_s" not in snap and math.isinf(w.command_age())


def test_a_command_becomes_a_calibrated_roll(start: Callable[..., RobotWorker]) -> None:
    fake = FakeRobot()
    w = connected(fake, start)
    w.command(0.12, 0.0, time.time())
    wait_until(fake.moving)
    assert fake.moving()[0].args == (12, 30)  # 0.12 m/s * 100 units, offset 30 deg
    w.command(0.0, 0.5, time.time())
    wait_until(lambda: len(fake.moving()) == 2)
    assert fake.moving()[1].args == (50, 300)  # world +y: 30 - 90 deg
    w.command(3.0, 0.0, time.time())  # clamped to max_speed
    wait_until(lambda: len(fake.moving()) == 3)
    assert fake.moving()[2].args == (100, 30)
    assert w.rolls == 3
    assert len(w.take_latencies()) == 3 and w.take_latencies() == []


def test_a_zero_command_stops_and_keeps_the_heading(start: Callable[..., RobotWorker]) -> None:
    fake = FakeRobot()
    w = connected(fake, start)
    w.command(0.0, -0.2, time.time())
    wait_until(fake.moving)
    assert fake.moving()[0].args == (20, 120)
    w.command(0.0, 0.0, time.time())
    wait_until(lambda: fake.rolls()[-1].args == (0, 120))
    assert w.watchdog_stops == 0


def test_the_watchdog_stops_a_robot_whose_commands_stop(
    start: Callable[..., RobotWorker],
) -> None:
    fake = FakeRobot()
    w = connected(fake, start)
    sent = time.monotonic()
    w.command(0.2, 0.0, time.time())
    wait_until(lambda: w.watchdog_stops == 1, timeout=1.0)
    go = fake.moving()[-1]
    stop = fake.rolls()[-1]
    assert go.args == (20, 30)
    assert stop.args == (0, 30) and stop.t > go.t
    assert stop.t - sent <= FAST.cmd_timeout + 0.1
    assert stop.t - sent >= FAST.cmd_timeout - 0.01  # not before the command is stale
    assert w.snapshot()["watchdog_stops"] == 1.0
    time.sleep(0.1)
    assert w.watchdog_stops == 1 and fake.rolls()[-1] == stop  # one stop, not one per loop


def test_a_stopped_robot_is_sent_its_stop_again(start: Callable[..., RobotWorker]) -> None:
    fake = FakeRobot()
    settings = WorkerSettings(cmd_timeout=0.2, keepalive=0.05, retry_initial=0.02)
    connected(fake, start, settings=settings)
    time.sleep(0.3)
    stops = fake.rolls()
    assert 3 <= len(stops) <= 10
    assert all(c.args[0] == 0 for c in stops)


def test_emergency_stop_latches_until_released(start: Callable[..., RobotWorker]) -> None:
    fake = FakeRobot()
    w = connected(fake, start)
    w.command(0.2, 0.0, time.time())
    wait_until(fake.moving)
    w.emergency_stop(True)
    wait_until(lambda: fake.rolls()[-1].args[0] == 0)
    engaged = time.monotonic()
    for _ in range(5):  # fresh commands while engaged: ignored
        w.command(0.3, 0.0, time.time())
        time.sleep(0.02)
    assert [c for c in fake.moving() if c.t > engaged] == []
    assert w.watchdog_stops == 0  # an emergency stop is not the watchdog's
    w.emergency_stop(False)
    w.command(0.0, 0.4, time.time())
    wait_until(lambda: fake.moving()[-1].args == (40, 300))


def test_set_led_reaches_the_robot(start: Callable[..., RobotWorker]) -> None:
    fake = FakeRobot()
    w = connected(fake, start)
    w.set_led(255, 10, 0)
    wait_until(lambda: any(c.name == "led" for c in list(fake.calls)))
    assert [c.args for c in fake.calls if c.name == "led"] == [(255, 10, 0)]
    assert w.led_writes == 1


def test_the_battery_is_read(start: Callable[..., RobotWorker]) -> None:
    fake = FakeRobot(battery_level=(6.8, "low"))
    w = connected(fake, start)
    wait_until(lambda: w.battery_state == "low")
    assert w.battery_v == 6.8 and w.snapshot()["battery_v"] == 6.8


# ---- bounds: the robot's maximum speed, non-finite commands ----

BOUNDED = dataclasses.replace(FAST, max_speed=0.5)


def test_the_workers_speed_limit_is_the_bridges_option() -> None:
    assert WorkerSettings().max_speed == BridgeConfig().max_speed == 0.5


def test_a_5_m_s_command_is_driven_at_max_speed_in_its_direction_and_counted(
    start: Callable[..., RobotWorker],
) -> None:
    fake = FakeRobot()
    w = connected(fake, start, settings=BOUNDED)
    w.command(3.0, 4.0, time.time())  # 5 m/s at atan2(4, 3) = 53.13 deg
    wait_until(fake.moving)
    assert fake.moving()[0].args == (50, round(30.0 - math.degrees(math.atan2(4.0, 3.0))) % 360)
    w.command(0.0, -5.0, time.time())
    wait_until(lambda: len(fake.moving()) == 2)
    assert fake.moving()[1].args == (50, 120)  # 0.5 m/s * 100 units, world -y: 30 + 90 deg
    w.command(0.5, 0.0, time.time())  # at the bound: not clamped
    wait_until(lambda: len(fake.moving()) == 3)
    assert fake.moving()[2].args == (50, 30)
    assert w.cmd_clamped == 2 and w.cmd_refused == 0
    snap = w.snapshot()
    assert snap["cmd_clamped"] == 2.0 and snap["cmd_refused"] == 0.0


def test_the_roll_is_still_clamped_to_255_units(start: Callable[..., RobotWorker]) -> None:
    fake = FakeRobot()
    w = connected(fake, start, settings=BOUNDED, calibration=Calibration(0.0, 600.0))
    w.command(0.45, 0.0, time.time())  # within max_speed, but 270 units
    wait_until(fake.moving)
    assert fake.moving()[0].args == (MAX_SPEED_UNITS, 0)
    assert w.cmd_clamped == 0


def test_a_non_finite_command_is_refused_counted_and_the_watchdog_stops_the_robot(
    start: Callable[..., RobotWorker],
) -> None:
    fake = FakeRobot()
    w = connected(fake, start, settings=BOUNDED)
    sent = time.monotonic()
    w.command(0.2, 0.0, time.time())
    wait_until(fake.moving)
    bad = ((math.nan, 0.0), (0.0, math.inf), (-math.inf, math.nan))
    refused = 0
    end = sent + 2 * BOUNDED.cmd_timeout
    while time.monotonic() < end:  # non-finite commands keep coming: none counts as one
        w.command(*bad[refused % 3], time.time())
        refused += 1
        time.sleep(0.01)
    assert w.watchdog_stops == 1
    assert [c.args for c in fake.moving()] == [(20, 30)]  # nothing new was sent for them
    stop = fake.rolls()[-1]
    assert stop.args == (0, 30)
    assert stop.t - sent <= BOUNDED.cmd_timeout + 0.1  # timed from the last valid command
    assert w.command_age() >= 2 * BOUNDED.cmd_timeout - 0.05
    assert w.cmd_refused == refused and w.cmd_clamped == 0
    assert w.snapshot()["cmd_refused"] == float(refused)


def test_refused_commands_never_move_a_robot(start: Callable[..., RobotWorker]) -> None:
    fake = FakeRobot()
    w = connected(fake, start, settings=BOUNDED)
    for _ in range(10):
        w.command(math.inf, math.inf, time.time())
        time.sleep(0.01)
    assert fake.moving() == [] and w.cmd_refused == 10
    assert math.isinf(w.command_age()) and "cmd_age_s" not in w.snapshot()


@dataclass
class FakePublisher:
    sent: list[dict[str, Any]] = field(default_factory=list)

    def send(self, **fields: Any) -> None:
        self.sent.append(fields)


def test_clamped_and_refused_counts_reach_the_bridges_status(
    start: Callable[..., RobotWorker],
) -> None:
    fake = FakeRobot()
    w = connected(fake, start, settings=BOUNDED)
    w.command(5.0, 0.0, time.time())
    w.command(math.nan, 0.0, time.time())
    w.command(math.nan, 1.0, time.time())
    pub = FakePublisher()
    bridge._send_link(pub, w, LinkStats(), "running")  # type: ignore[arg-type]
    (link,) = pub.sent
    assert link["id"] == "f1"
    assert decode(Status, encode(Status(seq=0, t=time.time(), **link))).counters == link["counters"]
    assert link["counters"]["cmd_clamped"] == 1.0 and link["counters"]["cmd_refused"] == 2.0
    totals = bridge._counters({"f1": w}, 0)
    assert totals["cmd_clamped"] == 1.0 and totals["cmd_refused"] == 2.0
    report = bridge.exit_report({"f1": w}, {"f1": LinkStats()})
    assert report["robots"]["f1"]["cmd_clamped"] == 1 and report["robots"]["f1"]["cmd_refused"] == 2


# ---- connecting and reconnecting ----


def test_failed_connects_are_retried_with_backoff(start: Callable[..., RobotWorker]) -> None:
    fake = FakeRobot()
    connector = Connector([fake], failures=2)
    settings = WorkerSettings(cmd_timeout=0.2, retry_initial=0.08, retry_max=1.0)
    w = start(connector, settings=settings)
    states: list[str] = []
    end = time.monotonic() + 3.0
    while time.monotonic() < end and w.state != "connected":
        if not states or states[-1] != w.state:
            states.append(w.state)
        time.sleep(0.002)
    states.append(w.state)
    assert "retrying" in states and states[-1] == "connected"
    assert states.index("retrying") < states.index("connected")
    assert w.attempts == 3 and w.connects == 1 and w.ever_connected
    assert w.detail == ""
    gaps = [b - a for a, b in zip(connector.times, connector.times[1:], strict=False)]
    assert gaps[0] >= 0.08 * 0.9 and gaps[1] >= 0.16 * 0.9  # the backoff doubled


def test_a_retrying_worker_says_why(start: Callable[..., RobotWorker]) -> None:
    settings = WorkerSettings(retry_initial=5.0, retry_max=5.0)
    w = start(Connector([], failures=1), settings=settings)
    wait_until(lambda: w.state == "retrying")
    assert w.detail == "ConnectionError: SK-f1 not found by a 0.1 s scan"
    assert not w.ever_connected
    w.stop()  # a stop cuts the backoff short
    w.join(timeout=1.0)
    assert not w.is_alive() and w.state == "closed"


def test_max_attempts_gives_up(start: Callable[..., RobotWorker]) -> None:
    connector = Connector([], failures=100)
    w = start(connector, settings=WorkerSettings(retry_initial=0.01, max_attempts=3))
    w.join(timeout=2.0)
    assert not w.is_alive()
    assert w.state == "failed" and not w.ever_connected
    assert w.attempts == 3 and len(connector.times) == 3 and w.connects == 0
    assert "not found" in w.detail


def test_an_unhealthy_link_is_closed_and_connected_again(
    start: Callable[..., RobotWorker],
) -> None:
    first, second = FakeRobot(), FakeRobot()
    w = start(Connector([first, second]))
    wait_until(lambda: w.state == "connected")
    w.set_led(0, 0, 255)
    w.command(0.1, 0.0, time.time())
    wait_until(first.moving)
    first.error = "link lost: connection reset"
    wait_until(lambda: w.connects == 2 and second.rolls())
    assert w.drops == 1 and first.closed and not second.closed
    assert w.state == "connected"
    # The new link gets the current LED colour again.
    wait_until(lambda: any(c.name == "led" for c in list(second.calls)))
    assert [c.args for c in second.calls if c.name == "led"] == [(0, 0, 255)]


def test_unanswered_commands_fail_the_link(start: Callable[..., RobotWorker]) -> None:
    first, second = FakeRobot(fail_with=TimeoutError), FakeRobot()
    settings = WorkerSettings(cmd_timeout=0.2, keepalive=0.02, retry_initial=0.02, max_timeouts=3)
    w = start(Connector([first, second]), settings=settings)
    wait_until(lambda: w.connects == 2)
    # The first stop, the first battery read, then a keepalive stop: three in a row.
    assert w.timeouts == 3 and w.drops == 1
    assert [c.name for c in first.calls] == ["roll", "battery", "roll", "close"]


def test_stop_ends_the_thread_with_a_stop(start: Callable[..., RobotWorker]) -> None:
    fake = FakeRobot()
    w = connected(fake, start)
    w.command(0.3, 0.0, time.time())
    wait_until(fake.moving)
    w.stop()
    w.join(timeout=1.0)
    assert not w.is_alive() and w.state == "closed"
    assert fake.rolls()[-1].args == (0, 30)
    assert fake.calls[-1].name == "close"


def test_stop_before_the_start_delay_never_connects(start: Callable[..., RobotWorker]) -> None:
    connector = Connector([FakeRobot()])
    w = start(connector, settings=WorkerSettings(start_delay=5.0))
    w.stop()
    w.join(timeout=1.0)
    assert not w.is_alive() and w.state == "closed" and connector.times == []
