"""Calibrating a Sphero: its heading offset and its speed gain, measured with the camera.

A Sphero knows only its own frame: heading 0 is wherever it was aimed, and its speed units are
not m/s. Two ways to find the heading offset (``heading_offset_deg``: the world direction of
heading 0):

- **from the camera** (:func:`calibrate_robot`): drive a short straight line at a known heading
  and measure its direction in the tracker's poses; then, for the speed gain
  (``speed_per_mps``), drive a few speed steps and fit units = gain * measured speed;
- **by aiming** (:func:`aim`), as the Sphero apps do: the back LED lights, the robot turns in
  place until the person sees the back LED point to the world's -x (so the robot faces +x),
  and that direction becomes heading 0, so the offset is 0.

Each drive heads towards the arena's centre, so calibration never drives a robot into a wall.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from swarm.bridge.inventory import Calibration

REFRESH_S = 0.1
"""A drive's roll is sent again this often [s] (well inside any motion timeout)."""

PoseSample = tuple[float, float, float]
"""(stamp [s], x [m], y [m], world frame) of one pose of the calibrated robot."""


class CalibrationFailed(RuntimeError):
    """The robot did not move as needed to measure it (no poses, or too short a path)."""


def heading_offset(start: tuple[float, float], end: tuple[float, float], heading: int) -> float:
    """The heading offset [deg, 0..360) of a robot that drove from ``start`` to ``end`` [m,
    world frame] at its own ``heading`` [deg]: world direction = offset - heading."""
    dx, dy = end[0] - start[0], end[1] - start[1]
    return (math.degrees(math.atan2(dy, dx)) + heading) % 360.0


def steady_speed(samples: Sequence[PoseSample], settle: float) -> float:
    """Ground speed [m/s] of a straight drive: a line fitted to the positions at least
    ``settle`` [s] after the first sample (the robot's own acceleration left out)."""
    if len(samples) < 2:
        raise CalibrationFailed("too few poses during a drive")
    t0 = samples[0][0]
    kept = [s for s in samples if s[0] - t0 >= settle]
    if len(kept) < 3:
        raise CalibrationFailed(f"too few poses after {settle:g} s of a drive")
    t = np.array([s[0] for s in kept])
    vx = float(np.polyfit(t, [s[1] for s in kept], 1)[0])
    vy = float(np.polyfit(t, [s[2] for s in kept], 1)[0])
    return math.hypot(vx, vy)


def speed_gain(units: Sequence[int], speeds: Sequence[float]) -> float:
    """Speed units per m/s [1/(m/s)]: the least-squares line through the origin of units
    against measured speeds."""
    u, v = np.asarray(units, float), np.asarray(speeds, float)
    if len(u) == 0 or float(np.dot(v, v)) <= 0:
        raise CalibrationFailed("no measured speed")
    return float(np.dot(u, v) / np.dot(v, v))


@dataclass(frozen=True)
class CalibrationRun:
    """How to drive a robot to calibrate it."""

    units: tuple[int, ...] = (25, 45)
    """Speed steps [speed units]; the first also measures the heading."""
    drive_s: float = 1.5
    """Length of each drive [s]."""
    settle_s: float = 0.5
    """Leave this much of each drive out of the speed fit (acceleration) [s]."""
    rest_s: float = 0.7
    """Pause after each drive, so the robot is at rest [s]."""
    center: tuple[float, float] = (1.25, 1.0)
    """The arena's centre [m, world frame]: every drive heads towards it."""


class Driven(Protocol):
    """What :func:`calibrate_robot` needs of a connected robot (a SpheroRobot has it)."""

    def roll(self, speed: int, heading: int) -> None:
        """Drive at ``speed`` units towards the robot's ``heading`` [deg] (0: stop)."""


def calibrate_robot(
    robot: Driven,
    poses: Callable[[], list[PoseSample]],
    run: CalibrationRun | None = None,
    sleep: Callable[[float], None] = time.sleep,
) -> tuple[Calibration, dict[str, object]]:
    """Measure a robot's calibration with the camera; return it and what was measured.

    ``poses()`` returns the robot's poses received since the previous call (from
    ``pose/<robot>``). First drive: at the first speed step and heading 0 for the heading
    offset; then each speed step towards the arena's centre.
    """
    run = run if run is not None else CalibrationRun()
    poses()  # forget anything older

    def drive(units: int, heading: int) -> list[PoseSample]:
        sleep(run.rest_s)
        before = poses()
        if not before:
            raise CalibrationFailed("no pose of the robot: is the tracker running and seeing it?")
        # The roll is repeated while driving, as a controller's would be: the robot's own
        # motion timeout (armed by the bridge) stops it otherwise.
        driven = 0.0
        while driven < run.drive_s:
            robot.roll(units, heading)
            step = min(REFRESH_S, run.drive_s - driven)
            sleep(step)
            driven += step
        robot.roll(0, heading)
        during = poses()
        sleep(run.rest_s)
        return [before[-1], *during, *poses()]

    first = drive(run.units[0], 0)
    start, end = first[0], first[-1]
    moved = math.hypot(end[1] - start[1], end[2] - start[2])
    if moved < 0.05:
        raise CalibrationFailed(f"the robot moved {moved * 1000:.0f} mm: is it driving?")
    offset = heading_offset((start[1], start[2]), (end[1], end[2]), 0)
    speeds: list[float] = [steady_speed(_during(first, run), run.settle_s)]
    here = first[-1]
    for units in run.units[1:]:
        toward = math.degrees(math.atan2(run.center[1] - here[2], run.center[0] - here[1]))
        heading = round(offset - toward) % 360
        samples = drive(units, heading)
        speeds.append(steady_speed(_during(samples, run), run.settle_s))
        here = samples[-1]
    gain = speed_gain(run.units, speeds)
    cal = Calibration(offset, gain)
    return cal, {"units": list(run.units), "speeds_mps": speeds, "heading_path_m": moved}


def _during(samples: list[PoseSample], run: CalibrationRun) -> list[PoseSample]:
    t0 = samples[0][0]
    return [s for s in samples if s[0] - t0 <= run.drive_s]


class Aimable(Protocol):
    """What :func:`aim` needs of a connected robot (a SpheroRobot has it)."""

    def aim(self, heading: int, back_led: int = 255) -> None:
        """Turn in place to ``heading`` [deg] with the back LED lit."""

    def set_heading_zero(self) -> None:
        """Make the direction the robot faces now its heading 0."""


def aim(robot: Aimable, ask: Callable[[int], str]) -> Calibration:
    """Aim a robot by hand with its back LED, as the Sphero apps do; return its calibration.

    ``ask(heading)`` shows the robot turned to ``heading`` [deg] and returns the person's answer:
    a number of degrees to turn further (clockwise positive), or '' when the back LED points to
    the world's -x. That heading becomes the robot's heading 0, so its offset is 0.
    """
    heading = 0
    robot.aim(heading)
    while True:
        answer = ask(heading).strip()
        if not answer:
            break
        try:
            turn = float(answer)
        except ValueError:
            continue
        heading = round(heading + turn) % 360
        robot.aim(heading)
    robot.set_heading_zero()
    return Calibration(0.0)
