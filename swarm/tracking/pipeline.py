"""The camera pipeline of the paper, frame in, robot states out (no I/O, no clocks).

One call of :meth:`CameraTracker.process` per frame:

1. :func:`~swarm.tracking.detect.detect`: brightness threshold, erosion, dilation, contours
   with area and shape limits -> LED detections [px];
2. :class:`~swarm.tracking.sort.Sort`: a constant-velocity Kalman filter per track and optimal
   assignment -> track ids;
3. :class:`~swarm.tracking.identify.Identifier`: which track is which robot, found by lighting
   the robots' LEDs one at a time (the LED changes to send are returned);
4. the calibration maps each identified robot's detection to the world [m], where a per-robot
   Kalman filter (:class:`~swarm.tracking.robot_filter.RobotFilterBank`) smooths it and
   predicts it through missed detections.

The process wrapper (``agents/tracker.py``) turns the states into ``pose``/``sense`` messages.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from swarm.camera.frames import check_image
from swarm.tracking.calibration import Calibration
from swarm.tracking.detect import Detections, DetectorConfig, detect
from swarm.tracking.identify import Identifier, IdentifyConfig, LedState, OrderIdentifier
from swarm.tracking.robot_filter import RobotFilterBank, RobotFilterConfig
from swarm.tracking.sort import Sort, SortConfig, Track
from swarm.tracking.truth import BodyState


@dataclass(frozen=True)
class CameraSettings:
    """Every setting of the camera pipeline, one frozen config per stage."""

    detector: DetectorConfig = field(default_factory=DetectorConfig)
    sort: SortConfig = field(default_factory=SortConfig)
    robot_filter: RobotFilterConfig = field(default_factory=RobotFilterConfig)
    identify: IdentifyConfig = field(default_factory=IdentifyConfig)


@dataclass(frozen=True)
class TrackerStep:
    """What one frame gave."""

    t: float
    """Capture time of the frame [s]."""
    detections: Detections
    tracks: tuple[Track, ...]
    bindings: dict[str, int]
    """Robot id -> track id of every identified robot."""
    estimates: dict[str, BodyState]
    """Filtered position [m] and velocity [m/s] (world frame) at ``t`` of every robot seen."""
    measured: frozenset[str]
    """Robots whose estimate was updated by a detection in this frame (others are predicted)."""
    leds: dict[str, LedState]
    """LED changes the identifier asks for (robot -> state), to publish on ``led/<robot>``."""
    process_ms: float
    """Processing time of this frame [ms, wall clock]."""
    cpu_ms: float
    """CPU time of this thread spent on this frame [ms] (unaffected by other processes)."""


def detection_cap(settings: CameraSettings, robots: int) -> CameraSettings:
    """``settings`` with the detector's ``max_detections`` set for ``robots`` robots: 2 x robots
    + 12 when not set (room for reflections and glints). Raises ValueError when a set cap is
    below the number of robots: some robots could never be detected."""
    cap = settings.detector.max_detections
    if cap is None:
        detector = dataclasses.replace(settings.detector, max_detections=2 * robots + 12)
        return dataclasses.replace(settings, detector=detector)
    if cap < robots:
        raise ValueError(
            f"--detect-max-detections ({cap}) is below the number of robots ({robots}): "
            "raise it or leave it unset"
        )
    return settings


class CameraTracker:
    """Frames in, identified and filtered robot states out."""

    def __init__(
        self,
        robots: Sequence[str],
        calibration: Calibration,
        settings: CameraSettings | None = None,
        leds: bool = True,
    ) -> None:
        """``leds``: whether the robots' LEDs can be switched to identify them (False for a
        recording: tracks are then bound in order of appearance, see
        :class:`~swarm.tracking.identify.OrderIdentifier`)."""
        if not robots:
            raise ValueError("robots must name at least one robot")
        self.robots = tuple(robots)
        self.calibration = calibration
        self.settings = detection_cap(
            settings if settings is not None else CameraSettings(), len(self.robots)
        )
        self.sort = Sort(self.settings.sort)
        self.identifier: Identifier | OrderIdentifier = (
            Identifier(self.robots, self.settings.identify)
            if leds
            else OrderIdentifier(self.robots)
        )
        self._filters = RobotFilterBank(self.robots, self.settings.robot_filter)
        self._bound_before: dict[str, int] = {}
        self.frames = 0
        self.lost_tracks = 0
        """Times an identified robot's track was lost (the robot then needs identifying)."""

    def process(self, image: NDArray[np.uint8], t: float) -> TrackerStep:
        """Run the pipeline on one frame captured at ``t`` [s].

        Raises :class:`~swarm.camera.frames.FrameError` for an image that is not a uint8 image
        of the calibration's size; the tracker's state is then unchanged.
        """
        started = time.perf_counter()
        cpu_started = time.thread_time()
        check_image(image, self.calibration.image_size)
        det = detect(image, self.settings.detector)
        tracks = tuple(self.sort.update(det.centers, t, det.areas))
        leds = self.identifier.step(tracks)
        bindings = dict(self.identifier.bindings)
        self.lost_tracks += sum(
            1 for robot, tid in self._bound_before.items() if bindings.get(robot) != tid
        )
        self._bound_before = bindings
        self.frames += 1
        by_id = {tr.id: tr for tr in tracks}
        world = (
            self.calibration.pixel_to_world(det.centers) if len(det.centers) else np.zeros((0, 2))
        )
        measured: list[str] = []
        rows: list[int] = []
        for robot, tid in bindings.items():
            tr = by_id.get(tid)
            if tr is not None and tr.detection is not None:
                measured.append(robot)
                rows.append(tr.detection)
        self._filters.update(measured, world[rows].reshape(-1, 2), t)
        # an unidentified robot is left out: its follower gets nothing and stops
        estimates = {
            robot: BodyState(*state)
            for robot, state in self._filters.predict(t).items()
            if robot in bindings
        }
        return TrackerStep(
            t=t,
            detections=det,
            tracks=tracks,
            bindings=bindings,
            estimates=estimates,
            measured=frozenset(measured),
            leds=leds,
            process_ms=(time.perf_counter() - started) * 1e3,
            cpu_ms=(time.thread_time() - cpu_started) * 1e3,
        )

    def counters(self) -> dict[str, float]:
        """Health figures for the tracker's status: frames, identified robots, lost tracks, ..."""
        out: dict[str, float] = {
            "frames": self.frames,
            "identified": len(self.identifier.bindings),
            "lost_tracks": self.lost_tracks,
            "tracks": len(self.sort.tracks),
        }
        out.update({f"identify.{k}": float(v) for k, v in self.identifier.counters.items()})
        return out
