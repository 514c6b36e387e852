"""Calibration: the pure fits, a camera calibration on a simulated track, and aiming by hand
against an emulated Sphero whose true heading offset is unknown to the bridge."""

from __future__ import annotations

import math

import pytest

from swarm.bridge.calibrate import (
    CalibrationFailed,
    CalibrationRun,
    aim,
    calibrate_robot,
    heading_offset,
    speed_gain,
    steady_speed,
)
from swarm.bridge.emulator import EmulatorServer, emulated_fleet
from swarm.bridge.inventory import Calibration, RobotEntry, roll_to_velocity
from swarm.bridge.link import LinkStats, tcp_adapter
from swarm.bridge.sphero import SpheroRobot


def test_heading_offset_is_the_world_direction_plus_the_robot_heading() -> None:
    assert heading_offset((0.0, 0.0), (1.0, 0.0), 0) == pytest.approx(0.0)
    assert heading_offset((0.0, 0.0), (0.0, 1.0), 0) == pytest.approx(90.0)
    # Driving at its heading 30 it went along world -y (-90 deg): offset = -90 + 30 = 300.
    assert heading_offset((1.0, 1.0), (1.0, 0.5), 30) == pytest.approx(300.0)


def test_steady_speed_leaves_the_acceleration_out() -> None:
    samples = [(t / 30, 0.2 * max(0.0, t / 30 - 0.2), 0.0) for t in range(60)]
    assert steady_speed(samples, settle=0.4) == pytest.approx(0.2, rel=1e-6)
    with pytest.raises(CalibrationFailed):
        steady_speed(samples[:2], settle=0.4)


def test_speed_gain_is_the_least_squares_slope_through_the_origin() -> None:
    assert speed_gain([25, 50], [0.2, 0.4]) == pytest.approx(125.0)
    with pytest.raises(CalibrationFailed):
        speed_gain([25], [0.0])


class _Track:
    """A robot with a hidden calibration that moves at once at its roll's velocity, and stops
    by itself 0.5 s after its last roll (the motion timeout the bridge arms)."""

    def __init__(self, truth: Calibration, start: tuple[float, float]) -> None:
        self.truth, self.t, self.x, self.y = truth, 0.0, start[0], start[1]
        self.v = (0.0, 0.0)
        self.last_roll = 0.0
        self.pending: list[tuple[float, float, float]] = []

    def roll(self, speed: int, heading: int) -> None:
        self.v = roll_to_velocity(speed, heading, self.truth) if speed else (0.0, 0.0)
        self.last_roll = self.t

    def sleep(self, dt: float) -> None:
        for _ in range(round(dt * 30)):
            self.t += 1 / 30
            if self.t - self.last_roll > 0.5:
                self.v = (0.0, 0.0)
            self.x += self.v[0] / 30
            self.y += self.v[1] / 30
            self.pending.append((self.t, self.x, self.y))

    def poses(self) -> list[tuple[float, float, float]]:
        out, self.pending = self.pending, []
        return out


def test_camera_calibration_finds_the_hidden_offset_and_gain_and_heads_inwards() -> None:
    robot = _Track(Calibration(217.0, 141.0), (0.4, 0.4))
    robot.sleep(0.2)
    cal, info = calibrate_robot(robot, robot.poses, CalibrationRun(), sleep=robot.sleep)
    assert cal.heading_offset_deg == pytest.approx(217.0, abs=0.5)
    assert cal.speed_per_mps == pytest.approx(141.0, rel=0.02)
    assert info["units"] == [25, 45]
    # The second drive headed towards the arena's centre, not away from it.
    assert math.hypot(robot.x - 1.25, robot.y - 1.0) < math.hypot(0.4 - 1.25, 0.4 - 1.0) + 0.3


def test_a_robot_that_does_not_move_fails_calibration_clearly() -> None:
    robot = _Track(Calibration(0.0, 2550.0), (1.0, 1.0))  # 1 cm/s at 25 units: too slow
    robot.sleep(0.2)
    with pytest.raises(CalibrationFailed, match=r"moved 1\d mm: is it driving"):
        calibrate_robot(robot, robot.poses, CalibrationRun(), sleep=robot.sleep)


@pytest.mark.timeout(30)
def test_aiming_with_the_back_led_makes_world_x_heading_zero() -> None:
    fleet = emulated_fleet(("f1",), 127.5, heading_spread=120.0, seed=5)
    truth = fleet[0].truth.heading_offset_deg
    with EmulatorServer(fleet) as server:
        stats = LinkStats()
        robot = SpheroRobot(
            RobotEntry("f1", name="SK-f1"),
            tcp_adapter("127.0.0.1", server.port, stats=stats),
            stats,
        )
        try:
            answers = iter([f"{truth / 2:.1f}", "junk", f"{truth - round(truth / 2):.1f}", ""])
            lit: list[int] = []

            def ask(heading: int) -> str:
                lit.append(fleet[0].back_led)
                return next(answers)

            cal = aim(robot, ask)
        finally:
            robot.close()
    assert cal == Calibration(0.0)
    assert all(b == 255 for b in lit)  # the back LED was lit while aiming
    assert fleet[0].back_led == 0
    # The robot's heading 0 now points along world +x.
    offset = fleet[0].truth.heading_offset_deg
    assert min(offset, 360.0 - offset) < 1.0, offset
