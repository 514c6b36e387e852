"""The tracker: each robot's pose and local measurements out, from truth or from a camera.

Truth mode (``--camera truth``) reads the simulator's ``truth/*`` and adds modelled errors.
Camera mode (``--camera synthetic|FILE|DEVICE``) runs the paper's pipeline on camera frames
(:class:`~swarm.tracking.pipeline.CameraTracker`) and drives the robots' LEDs on ``led/<id>``
to identify them.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections import deque
from collections.abc import Iterable

import numpy as np

from swarm.bus import Bus, Publisher
from swarm.camera.frames import FrameError
from swarm.config import (
    ArenaConfig,
    BusConfig,
    ConfigError,
    DetectorConfig,
    IdentifyConfig,
    RobotFilterConfig,
    SortConfig,
    TrackerConfig,
    parse_obstacles,
)
from swarm.launch.roles import run_role
from swarm.messages import Led, Pose, Sense, Truth
from swarm.robot import RobotSpec
from swarm.runtime.loop import RateLoop
from swarm.runtime.shutdown import install_stop_flag
from swarm.runtime.status import StatusReporter
from swarm.tracking.calibration import load_option
from swarm.tracking.debug import DebugRecorder
from swarm.tracking.gate import SenseGate
from swarm.tracking.identify import LedState
from swarm.tracking.pipeline import CameraSettings, CameraTracker, detection_cap
from swarm.tracking.sources import BusSource, CaptureSource, FrameSource
from swarm.tracking.truth import BodyState, DelayLine, Measurement, TruthSensor

LED_REFRESH_S = 0.5
"""Every robot's LED state is sent again this often [s], so a lost LED message heals."""

READ_TIMEOUT_S = 0.05
"""Longest wait for a frame before the loop checks its stop flag [s]."""


def main(
    bus_cfg: BusConfig,
    *,
    arena: ArenaConfig,
    robot: RobotSpec,
    tracker: TrackerConfig,
    detect: DetectorConfig | None = None,
    sort: SortConfig | None = None,
    kf: RobotFilterConfig | None = None,
    identify: IdentifyConfig | None = None,
    stop: threading.Event | None = None,
) -> int:
    """Publish ``pose/<id>`` and ``sense/<id>`` of every robot seen (truth or camera mode).

    Every robot has ``robot.radius``; camera mode runs the pipeline stages ``detect``, ``sort``,
    ``kf`` and ``identify`` (defaults where None).
    """
    cfg = tracker
    settings = CameraSettings(
        detect or DetectorConfig(),
        sort or SortConfig(),
        kf or RobotFilterConfig(),
        identify or IdentifyConfig(),
    )
    stop = stop if stop is not None else install_stop_flag()
    sensor = TruthSensor(
        cfg,
        parse_obstacles(arena.obstacles),
        robot.radius,
        np.random.default_rng(cfg.seed),
        arena=(arena.arena_width, arena.arena_height),
    )
    gate = sense_gate(cfg, robot)
    if cfg.camera_mode:
        return _run_camera(bus_cfg, cfg, sensor, settings, gate, stop)
    with Bus(bus_cfg, "tracker", "tracker") as bus:
        truths = bus.subscribe(bus.keys.truth(), Truth, capacity=4096)
        poses: dict[str, Publisher[Pose]] = {}
        senses: dict[str, Publisher[Sense]] = {}
        latest: dict[str, tuple[Truth, float]] = {}
        known = set(cfg.robots)
        delay = DelayLine(cfg.delay)
        status = StatusReporter(bus)
        loop = RateLoop(cfg.rate_hz, stop)
        measured = -math.inf  # the world time of the last frame measured
        unchanged = 0
        while loop.wait():
            now = time.time()
            for key, msg in truths.drain():
                if known and msg.robot not in known:
                    bus.stats.count_dropped("truth", f"{key}: no such robot in this run")
                    continue
                latest[msg.robot] = (msg, now)
            fresh = [(r, m) for r, (m, seen) in latest.items() if now - seen <= cfg.truth_timeout]
            world = frame_time(m for _, m in fresh)
            if world is not None and world <= measured:  # no new truth since the last frame
                unchanged += 1
            elif world is not None:
                measured = world
                states = {r: BodyState(m.x, m.y, m.vx, m.vy) for r, m in fresh}
                delay.push(sensor.measure(states), min(world, now))
            for stamp, m in delay.pop_due(now):
                _publish(bus, m, stamp, poses, senses, gate)
            if status.due():
                status.maybe_publish(counters=_truth_counters(loop, len(fresh), gate, unchanged))
        status.final(_truth_counters(loop, len(latest), gate, unchanged))
    return 0


def sense_gate(cfg: TrackerConfig, robot: RobotSpec) -> SenseGate:
    """The gate of ``--sense-hz``: the robots' control rate for 0, none at or above the
    frame rate (``--rate-hz``; a camera's frames come at most that fast)."""
    rate = cfg.sense_hz or robot.control_hz
    return SenseGate(0.0 if rate >= cfg.rate_hz else rate)


def frame_time(truths: Iterable[Truth]) -> float | None:
    """When the world was as a frame of ``truths`` shows it [s, Unix epoch, the simulator's
    clock]: the newest truth's send time (the simulator sends every robot's truth of a step at
    once; a robot whose truth lags is as stale as it was before). None without truth.

    A frame's measurements are stamped with it, not with the tracker's own clock: a simulator
    that stalled for 150 ms then gives sense messages 150 ms old, which a follower predicts
    forward by that age, and a frame with no newer truth is not sent again as a new one, so a
    follower whose world stopped brakes (``--brake-after``) as one whose sensing stopped."""
    return max((m.t for m in truths), default=None)


def _truth_counters(
    loop: RateLoop, robots: int, gate: SenseGate, unchanged: int
) -> dict[str, float]:
    return {
        "ticks": loop.ticks,
        "missed_ticks": loop.missed,
        "robots": robots,
        "sense_sent": gate.sent,
        "sense_held_back": gate.held_back,
        "frames_without_new_truth": unchanged,
    }


def _publish(
    bus: Bus,
    m: Measurement,
    stamp: float,
    poses: dict[str, Publisher[Pose]],
    senses: dict[str, Publisher[Sense]],
    gate: SenseGate,
) -> None:
    if m.pose is not None:
        if m.robot not in poses:
            # Every robot's pose and sense leave at once each frame: batched, as one burst.
            poses[m.robot] = bus.publisher(bus.keys.pose(m.robot), Pose, express=False)
        p = m.pose
        poses[m.robot].send(robot=m.robot, x=p.x, y=p.y, vx=p.vx, vy=p.vy, stamp=stamp)
    if m.entries is not None and gate.due(m.robot, stamp):
        if m.robot not in senses:
            senses[m.robot] = bus.publisher(bus.keys.sense(m.robot), Sense, express=False)
        senses[m.robot].send(robot=m.robot, stamp=stamp, entries=m.entries)


def _run_camera(
    bus_cfg: BusConfig,
    cfg: TrackerConfig,
    sensor: TruthSensor,
    settings: CameraSettings,
    gate: SenseGate,
    stop: threading.Event,
) -> int:
    """Camera mode: frames in, LEDs driven for identification, pose and sense out (each
    robot's sense through ``gate``)."""
    try:
        settings = detection_cap(settings, len(cfg.robots))
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    calibration = load_option(cfg.calibration, "--calibration")
    if calibration is None:
        raise ConfigError("--calibration must name the camera's calibration file in camera mode")
    recorder = DebugRecorder(cfg.debug_dir, cfg.debug_every, cfg.debug_video)
    with Bus(bus_cfg, "tracker", "tracker") as bus:
        source: FrameSource
        if cfg.camera == "synthetic":
            source = BusSource(bus, cfg.cam, calibration.image_size)
        else:
            try:
                source = CaptureSource(cfg.camera, calibration.image_size)
            except FrameError as exc:
                raise ConfigError(f"--camera: {exc}") from None
        tracker = CameraTracker(cfg.robots, calibration, settings, leds=source.live)
        led_pubs = {r: bus.publisher(bus.keys.led(r), Led) for r in cfg.robots}
        leds: dict[str, LedState] = {}
        poses: dict[str, Publisher[Pose]] = {}
        senses: dict[str, Publisher[Sense]] = {}
        status = StatusReporter(bus)
        health = _Health()
        next_refresh = time.monotonic() + LED_REFRESH_S
        try:
            while not stop.is_set() and not source.finished:
                cap = source.read(READ_TIMEOUT_S)
                if cap is not None:
                    try:
                        step = tracker.process(cap.image, cap.stamp)
                    except FrameError:
                        health.bad_frames += 1
                    else:
                        health.frame(step.process_ms)
                        for robot, led in step.leds.items():
                            leds[robot] = led
                            _send_led(led_pubs[robot], robot, led)
                        for m in sensor.measure(step.estimates):
                            _publish(bus, m, cap.stamp, poses, senses, gate)
                        recorder.record(cap.image, step, cap.index)
                if time.monotonic() >= next_refresh:
                    next_refresh += LED_REFRESH_S
                    for robot, led in leds.items():
                        _send_led(led_pubs[robot], robot, led)
                if status.due():
                    status.maybe_publish(counters=health.counters(tracker, source, gate))
            status.final(health.counters(tracker, source, gate))
        finally:
            recorder.close()
            source.close()
    return 0


def _send_led(pub: Publisher[Led], robot: str, led: LedState) -> None:
    pub.send(robot=robot, r=led.r, g=led.g, b=led.b, brightness=led.brightness)


class _Health:
    """Frame rate and processing times of the camera loop, for the tracker's status."""

    def __init__(self) -> None:
        self.bad_frames = 0
        self._stamps: deque[float] = deque(maxlen=61)
        self._ms: deque[float] = deque(maxlen=300)

    def frame(self, ms: float) -> None:
        self._stamps.append(time.monotonic())
        self._ms.append(ms)

    def counters(
        self, tracker: CameraTracker, source: FrameSource, gate: SenseGate
    ) -> dict[str, float]:
        out = tracker.counters()
        out["bad_frames"] = self.bad_frames + source.bad_frames
        out["sense_sent"], out["sense_held_back"] = gate.sent, gate.held_back
        if len(self._stamps) >= 2:
            span = self._stamps[-1] - self._stamps[0]
            out["frame_rate_hz"] = round((len(self._stamps) - 1) / span, 2) if span > 0 else 0.0
        if self._ms:
            ms = np.asarray(self._ms)
            out["process_ms_p50"] = round(float(np.median(ms)), 3)
            out["process_ms_max"] = round(float(ms.max()), 3)
        return out


if __name__ == "__main__":
    sys.exit(run_role("tracker", main))
