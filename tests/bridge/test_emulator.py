"""Tests of the emulated Spheros: spherov2's stock client and the bridge's stack against the
in-process server, the robot model byte for byte, and the injected faults."""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Callable, Iterator

import pytest
from spherov2.adapter.tcp_adapter import get_tcp_adapter
from spherov2.listeners.core import PowerStates
from spherov2.scanner import find_toy
from spherov2.toy.sprk2 import Sprk2

from swarm.bridge.emulator import (
    EmulatedSphero,
    EmulatorServer,
    Faults,
    Roll,
    emulated_fleet,
)
from swarm.bridge.inventory import Calibration, RobotEntry
from swarm.bridge.link import (
    ANTI_DOS_KEY,
    ANTI_DOS_UUID,
    COMMAND_UUID,
    TX_POWER_UUID,
    LinkError,
    LinkStats,
    tcp_adapter,
)
from swarm.bridge.packets import (
    Command,
    CoreCid,
    Did,
    Mrsp,
    Response,
    RollMode,
    SpheroCid,
    parse_response,
)
from swarm.bridge.sphero import RobotNotFound, SpheroRobot

pytestmark = pytest.mark.timeout(30)

GAIN = 127.5


def wait_until(pred: Callable[[], object], timeout: float = 2.0) -> float:
    """Poll ``pred`` until it is true; return how long that took [s]; fail after ``timeout``."""
    t0 = time.monotonic()
    while not pred():
        if time.monotonic() - t0 > timeout:
            pytest.fail(f"condition not met within {timeout} s")
        time.sleep(0.005)
    return time.monotonic() - t0


def roll_packet(seq: int, speed: int, heading: int, mode: int = RollMode.GO) -> bytes:
    data = bytes([speed, heading >> 8, heading & 0xFF, mode, 0])
    return Command(Did.SPHERO, SpheroCid.ROLL, seq, data).build()


def answer(packets: list[bytes]) -> Response:
    """The one response in ``packets`` (what a robot answered to one command)."""
    assert len(packets) == 1
    return parse_response(packets[0])


class Fleet:
    """An in-process server over emulated ``f1`` and ``f2``; closes what the test opened."""

    def __init__(self, faults: Faults | None = None, heading_spread: float = 0.0) -> None:
        self.robots = emulated_fleet(("f1", "f2"), GAIN, heading_spread=heading_spread, seed=3)
        self.server = EmulatorServer(self.robots, host="127.0.0.1", port=0, faults=faults)
        self.server.__enter__()
        self._open: list[SpheroRobot] = []

    def robot(self, rid: str) -> EmulatedSphero:
        return next(r for r in self.robots if r.robot == rid)

    def adapter(self, stats: LinkStats, op_timeout: float = 1.0) -> type:
        return tcp_adapter("127.0.0.1", self.server.port, stats=stats, op_timeout=op_timeout)

    def connect(
        self, rid: str = "f1", stats: LinkStats | None = None, **kw: float
    ) -> tuple[SpheroRobot, LinkStats]:
        """The bridge's stack: our adapter and SpheroRobot, found by name."""
        stats = stats if stats is not None else LinkStats()
        robot = SpheroRobot(RobotEntry(rid, name=f"SK-{rid}"), self.adapter(stats), stats, **kw)
        self._open.append(robot)
        return robot, stats

    def close(self) -> None:
        for r in self._open:
            r.close()
        self.server.close()


@pytest.fixture
def fleet() -> Iterator[Fleet]:
    f = Fleet(heading_spread=90.0)
    try:
        yield f
    finally:
        f.close()


@pytest.fixture
def faulty() -> Iterator[Callable[[Faults], Fleet]]:
    made: list[Fleet] = []

    def make(faults: Faults) -> Fleet:
        made.append(Fleet(faults))
        return made[-1]

    yield make
    for f in made:
        f.close()


def expected_velocity(robot: EmulatedSphero, speed: int, heading: int) -> tuple[float, float]:
    """(speed / gain) m/s towards the world angle offset - heading."""
    a = math.radians(robot.truth.heading_offset_deg - heading)
    v = speed / robot.truth.speed_per_mps
    return v * math.cos(a), v * math.sin(a)


# ---- (a) spherov2's stock client ----


def test_spherov2_stock_client_drives_an_emulated_robot(fleet: Fleet) -> None:
    f1 = fleet.robot("f1")
    assert f1.truth.heading_offset_deg != 0.0  # so the offset is really tested
    adapter = get_tcp_adapter("127.0.0.1", fleet.server.port)
    toy = find_toy(toy_name="SK-f1", adapter=adapter, toy_types=[Sprk2], timeout=1.0)
    assert type(toy) is Sprk2 and toy.name == "SK-f1" and toy.address == f1.address
    with toy:
        toy.roll(60, 90, 1, 0)
        toy.set_main_led(255, 0, 0)
        power = toy.get_power_state()
        assert f1.connected
    last = f1.last_roll()
    assert last is not None
    assert (last.speed, last.heading, last.mode) == (60, 90, RollMode.GO)
    assert f1.led == (255, 0, 0)
    assert power.voltage == pytest.approx(7.9)
    assert power.state == PowerStates.OK
    assert f1.velocity() == pytest.approx(expected_velocity(f1, 60, 90))
    assert math.hypot(*f1.velocity()) == pytest.approx(60 / GAIN)
    assert fleet.robot("f2").last_roll() is None
    wait_until(lambda: not f1.connected)  # the link is gone once the toy is closed


def test_spherov2_stock_scan_lists_the_fleet(fleet: Fleet) -> None:
    found = get_tcp_adapter("127.0.0.1", fleet.server.port).scan_toys(0.05)
    assert sorted(d.name for d in found) == ["SK-f1", "SK-f2"]
    assert {d.address for d in found} == {r.address for r in fleet.robots}


# ---- (b) the bridge's stack ----


def test_sphero_robot_connects_and_sets_the_robot_up(fleet: Fleet) -> None:
    robot, stats = fleet.connect("f1")
    f1 = fleet.robot("f1")
    assert robot.healthy() == "" and f1.connected
    assert f1.motion_timeout_armed and f1.stabilized and f1.back_led == 0
    setup_stop = f1.last_roll()  # the set-up ends with a stop
    assert setup_stop is not None and setup_stop.speed == 0
    robot.roll(60, 90)
    robot.led(0, 40, 200)
    assert robot.battery() == (pytest.approx(7.9), "ok")
    last = f1.last_roll()
    assert last is not None and (last.speed, last.heading, last.mode) == (60, 90, RollMode.GO)
    assert f1.led == (0, 40, 200)
    assert f1.velocity() == pytest.approx(expected_velocity(f1, 60, 90))
    assert stats.corrupt_packets == 0 and stats.callback_errors == 0
    assert stats.writes > 0 and stats.last_ack > 0
    robot.roll(0, 90)
    assert f1.velocity() == (0.0, 0.0)
    assert fleet.robot("f2").last_roll() is None


def test_the_armed_motion_timeout_stops_the_robot_by_itself(fleet: Fleet) -> None:
    robot, _ = fleet.connect("f1", motion_timeout=1.0)
    f1 = fleet.robot("f1")
    robot.roll(50, 0)
    last = f1.last_roll()
    assert last is not None and last.speed == 50
    assert f1.velocity() != (0.0, 0.0)
    wait_until(lambda: f1.velocity() == (0.0, 0.0), timeout=3.0)
    stopped_after = time.time() - last.t
    assert 0.95 <= stopped_after <= 1.5
    assert f1.counters.motion_timeouts == 1
    assert f1.last_roll() == last  # it stopped by itself: no roll was sent


def test_a_closed_sphero_robot_stops_and_frees_the_link(fleet: Fleet) -> None:
    robot, _ = fleet.connect("f1")
    f1 = fleet.robot("f1")
    robot.roll(80, 10)
    robot.close()
    robot.close()  # twice is harmless
    last = f1.last_roll()
    assert last is not None and last.speed == 0
    wait_until(lambda: not f1.connected)
    again, _ = fleet.connect("f1")  # the robot can be connected again
    assert again.healthy() == ""


def test_a_server_that_never_started_closes() -> None:
    server = EmulatorServer(emulated_fleet(("f1",), GAIN))
    server.close()


# ---- (c) the robot model, byte for byte ----


def unlocked_robot(clock: Callable[[], float] = time.time) -> EmulatedSphero:
    robot = EmulatedSphero("r", "SK-r", "EE:00:00:00:00:09", Calibration(0.0, GAIN), clock=clock)
    robot.link_up()
    assert robot.write(ANTI_DOS_UUID, ANTI_DOS_KEY) == []
    return robot


def test_commands_before_the_anti_dos_key_are_ignored() -> None:
    robot = EmulatedSphero("r", "SK-r", "EE:00:00:00:00:09", Calibration())
    robot.link_up()
    packet = roll_packet(1, 100, 0)
    assert robot.write(COMMAND_UUID, packet) == []
    assert robot.counters.ignored == len(packet) and robot.counters.packets == 0
    assert robot.write(ANTI_DOS_UUID, b"wrong") == []
    assert robot.write(COMMAND_UUID, packet) == []
    assert robot.last_roll() is None and robot.velocity() == (0.0, 0.0)
    assert robot.write(ANTI_DOS_UUID, ANTI_DOS_KEY) == []
    assert robot.write(TX_POWER_UUID, b"\x07") == []  # accepted, no answer
    assert answer(robot.write(COMMAND_UUID, packet)) == Response(Mrsp.OK, 1)
    assert robot.counters.packets == 1
    # A new link must unlock the robot again.
    robot.link_down()
    robot.link_up()
    assert robot.write(COMMAND_UUID, roll_packet(2, 10, 0)) == []
    assert robot.counters.packets == 1


def test_a_bad_checksum_is_counted_and_gets_no_answer() -> None:
    robot = unlocked_robot()
    bad = bytearray(roll_packet(3, 100, 45))
    bad[-1] ^= 0x10
    assert robot.write(COMMAND_UUID, bytes(bad)) == []
    assert robot.counters.corrupt == 1 and robot.counters.packets == 0
    assert robot.last_roll() is None
    # The next good packet is executed and answered.
    assert answer(robot.write(COMMAND_UUID, roll_packet(4, 100, 45))) == Response(Mrsp.OK, 4)


def test_bad_parameters_and_formats_get_error_codes() -> None:
    robot = unlocked_robot()
    assert answer(robot.write(COMMAND_UUID, roll_packet(5, 50, 400))).mrsp == Mrsp.BAD_PARAMETER
    assert answer(robot.write(COMMAND_UUID, roll_packet(6, 50, 10, mode=3))) == Response(
        Mrsp.BAD_PARAMETER, 6
    )
    assert robot.last_roll() is None
    short = Command(Did.SPHERO, SpheroCid.ROLL, 7, b"\x10\x00").build()
    assert answer(robot.write(COMMAND_UUID, short)) == Response(Mrsp.BAD_FORMAT, 7)
    unknown = Command(0x13, 0x01, 8).build()
    assert answer(robot.write(COMMAND_UUID, unknown)) == Response(Mrsp.UNKNOWN_COMMAND, 8)


def test_commands_arrive_in_ble_pieces_and_silent_ones_get_no_answer() -> None:
    robot = unlocked_robot()
    led = Command(Did.SPHERO, SpheroCid.SET_MAIN_LED, 9, b"\x01\x02\x03").build()
    power = Command(Did.CORE, CoreCid.GET_POWER_STATE, 10).build()
    silent = Command(Did.SPHERO, SpheroCid.SET_BACK_LED, 11, b"\x80", answer=False).build()
    stream = led + power + silent
    replies: list[bytes] = []
    for i in range(0, len(stream), 4):
        replies += robot.write(COMMAND_UUID, stream[i : i + 4])
    assert robot.led == (1, 2, 3) and robot.back_led == 0x80
    assert len(replies) == 2
    assert parse_response(replies[0]) == Response(Mrsp.OK, 9)
    state = parse_response(replies[1])
    assert state.seq == 10
    version, level, centivolts, _, _ = struct.unpack(">2B3H", state.data)
    assert (version, level, centivolts) == (1, 2, 790)
    assert robot.counters.by_command == {"set_main_led": 1, "get_power_state": 1, "set_back_led": 1}


def test_the_motion_timeout_on_a_fake_clock() -> None:
    now = [100.0]
    robot = unlocked_robot(clock=lambda: now[0])
    robot.write(COMMAND_UUID, roll_packet(1, 51, 0))
    assert robot.velocity() == pytest.approx((0.4, 0.0))
    assert robot.last_roll() == Roll(51, 0, RollMode.GO, 100.0)
    now[0] += 5.0  # not armed: the robot keeps rolling
    assert robot.velocity() == pytest.approx((0.4, 0.0))
    timeout = Command(Did.SPHERO, SpheroCid.SET_MOTION_TIMEOUT, 2, b"\x01\xf4").build()  # 500 ms
    options = Command(Did.SPHERO, SpheroCid.SET_TEMPORARY_OPTIONS, 3, b"\x00\x00\x00\x10").build()
    robot.write(COMMAND_UUID, timeout + options)
    assert robot.motion_timeout_armed
    robot.write(COMMAND_UUID, roll_packet(4, 51, 0))
    now[0] += 0.45
    assert robot.velocity() != (0.0, 0.0)
    now[0] += 0.1
    assert robot.velocity() == (0.0, 0.0)
    assert robot.velocity() == (0.0, 0.0)
    assert robot.counters.motion_timeouts == 1
    # Not armed, a robot whose link drops keeps rolling (as a real one does).
    robot.write(
        COMMAND_UUID, Command(Did.SPHERO, SpheroCid.SET_TEMPORARY_OPTIONS, 5, bytes(4)).build()
    )
    assert not robot.motion_timeout_armed
    robot.write(COMMAND_UUID, roll_packet(6, 51, 180))
    robot.link_down()
    now[0] += 60.0
    assert robot.velocity() == pytest.approx((-0.4, 0.0))


def test_set_heading_makes_the_current_direction_heading_zero() -> None:
    robot = unlocked_robot()
    robot.write(COMMAND_UUID, roll_packet(1, 0, 90, RollMode.CALIBRATE))  # aim to heading 90
    robot.write(COMMAND_UUID, Command(Did.SPHERO, SpheroCid.SET_HEADING, 2, b"\x00\x00").build())
    robot.write(COMMAND_UUID, roll_packet(3, 51, 0))
    # Heading 0 now points where heading 90 pointed: world angle 0 - 90 deg.
    assert robot.velocity() == pytest.approx((0.0, -0.4))
    assert robot.truth.heading_offset_deg == pytest.approx(270.0)


# ---- (d) injected faults ----


@pytest.mark.parametrize("faults", [Faults(corrupt=1.0), Faults(bad_checksum=1.0)])
def test_corrupt_answers_time_out_without_crashing(
    faulty: Callable[[Faults], Fleet], faults: Faults
) -> None:
    fleet = faulty(Faults())
    robot, stats = fleet.connect("f1", response_timeout=0.2)
    fleet.server.faults = faults  # from here on, every answer is damaged
    f1 = fleet.robot("f1")
    t0 = time.monotonic()
    with pytest.raises(TimeoutError):
        robot.roll(40, 0)
    with pytest.raises(TimeoutError):
        robot.led(9, 9, 9)
    with pytest.raises(TimeoutError):
        robot.battery()
    assert time.monotonic() - t0 < 2.0
    # The robot got every command; only the answers were lost, and the gate counted them.
    last = f1.last_roll()
    assert last is not None and last.speed == 40 and f1.led == (9, 9, 9)
    assert stats.corrupt_packets >= 1
    assert fleet.server.counters.corrupted + fleet.server.counters.bad_checksums >= 3
    assert stats.callback_errors == 0
    assert robot.healthy() == ""  # the link itself is up
    fleet.server.faults = Faults()
    assert recovers(robot)  # and works again once answers are clean


def recovers(robot: SpheroRobot, tries: int = 3) -> bool:
    """Whether the robot answers a battery read within ``tries`` (a damaged length byte may
    still hold the framer back for an answer or two: see test_packets)."""
    for _ in range(tries):
        try:
            return robot.battery()[1] == "ok"
        except TimeoutError:
            continue
    return False


@pytest.mark.parametrize("faults", [Faults(corrupt=1.0), Faults(bad_checksum=1.0)])
def test_connecting_through_corrupt_answers_fails_in_bounded_time(
    faulty: Callable[[Faults], Fleet], faults: Faults
) -> None:
    fleet = faulty(faults)
    stats = LinkStats()
    t0 = time.monotonic()
    with pytest.raises(TimeoutError):
        fleet.connect("f1", stats=stats, response_timeout=0.2)
    assert time.monotonic() - t0 < 3.0
    assert stats.corrupt_packets >= 1
    wait_until(lambda: not fleet.robot("f1").connected)  # the failed attempt closed its link


def test_a_robot_that_is_not_found(faulty: Callable[[Faults], Fleet]) -> None:
    fleet = faulty(Faults(not_found=frozenset({"f2"})))
    t0 = time.monotonic()
    with pytest.raises(RobotNotFound, match="SK-f2"):
        fleet.connect("f2", scan_timeout=0.2)
    assert time.monotonic() - t0 < 1.5
    # Given by address, the connection itself is refused.
    stats = LinkStats()
    f2 = RobotEntry("f2", address=fleet.robot("f2").address)
    with pytest.raises(LinkError, match="not found"):
        SpheroRobot(f2, fleet.adapter(stats), stats)
    robot, _ = fleet.connect("f1", scan_timeout=0.2)  # the others are there
    assert robot.healthy() == ""


def test_a_dropped_link_is_reported(faulty: Callable[[Faults], Fleet]) -> None:
    fleet = faulty(Faults(drop_after=0.3))
    robot, stats = fleet.connect("f1", write_interval=0.005)
    up = time.monotonic()
    assert robot.healthy() == ""
    waited = wait_until(lambda: robot.healthy() != "", timeout=2.0)
    assert waited < 1.0 and time.monotonic() - up < 1.0
    assert stats.error.startswith("link lost")
    assert fleet.server.counters.dropped_links == 1
    wait_until(lambda: not fleet.robot("f1").connected)
    t0 = time.monotonic()
    robot.close()
    assert time.monotonic() - t0 < 2.0


def test_a_second_connection_to_a_connected_robot_is_refused(fleet: Fleet) -> None:
    first, _ = fleet.connect("f1")
    with pytest.raises(LinkError, match="already connected"):
        fleet.connect("f1")
    assert fleet.server.counters.refused == 1
    assert first.healthy() == ""
    first.roll(30, 0)
    last = fleet.robot("f1").last_roll()
    assert last is not None and last.speed == 30


def test_closing_the_server_fails_the_link_quickly(fleet: Fleet) -> None:
    robot, stats = fleet.connect("f1", response_timeout=0.2)
    t0 = time.monotonic()
    fleet.server.close()
    wait_until(lambda: robot.healthy() != "", timeout=1.0)
    assert "link lost" in stats.error
    with pytest.raises(TimeoutError):  # a command to a gone link is not answered, nor hangs
        robot.roll(10, 0)
    robot.close()
    assert time.monotonic() - t0 < 2.0
    with pytest.raises(LinkError, match="cannot reach"):
        fleet.connect("f1", scan_timeout=0.2)
