"""The whole camera pipeline on rendered frames: identification by LED, then tracking."""

from __future__ import annotations

import numpy as np
import pytest

from swarm.camera.frames import FrameError
from swarm.camera.model import CameraModel
from swarm.camera.synthetic import LedBlob, RenderConfig, SyntheticCamera
from swarm.config import ArenaConfig
from swarm.tracking.calibrate import calibrate_synthetic
from swarm.tracking.detect import DetectorConfig
from swarm.tracking.identify import LedState
from swarm.tracking.pipeline import CameraSettings, CameraTracker, TrackerStep, detection_cap

ARENA = ArenaConfig()
FPS = 30.0


class Scene:
    """Robots on circles of their own, the LEDs switched as the tracker asks (one frame late)."""

    def __init__(self, n: int, render: RenderConfig | None = None) -> None:
        self.render = render or RenderConfig(seed=1)
        self.model = CameraModel()
        self.camera = SyntheticCamera(self.model, self.render)
        self.ids = [f"r{i}" for i in range(n)]
        self.centres = np.array([(0.5 + 0.5 * i, 0.6 + 0.35 * (i % 2)) for i in range(n)])
        self.leds = dict.fromkeys(self.ids, LedState(255, 255, 255, 1.0))
        self.pending: dict[str, LedState] = {}

    def positions(self, t: float) -> np.ndarray:
        phase = np.arange(len(self.ids)) * 1.3
        return self.centres + 0.15 * np.column_stack(
            [np.cos(0.8 * t + phase), np.sin(0.8 * t + phase)]
        )

    def frame(self, t: float) -> np.ndarray:
        self.leds.update(self.pending)
        self.pending = {}
        pos = self.positions(t)
        return self.camera.render(
            [
                LedBlob(float(x), float(y), s.r, s.g, s.b, s.brightness)
                for (x, y), s in zip(pos, self.leds.values(), strict=True)
            ]
        )

    def run(self, tracker: CameraTracker, seconds: float, t0: float = 0.0) -> list[TrackerStep]:
        steps = []
        for k in range(round(seconds * FPS)):
            t = t0 + k / FPS
            step = tracker.process(self.frame(t), t)
            self.pending.update(step.leds)
            steps.append(step)
        return steps

    def tracker(self) -> CameraTracker:
        calib = calibrate_synthetic(self.model, self.render, CameraSettings().detector, ARENA)
        return CameraTracker(self.ids, calib, CameraSettings())


def _errors(scene: Scene, step: TrackerStep) -> list[float]:
    truth = scene.positions(step.t)
    return [
        float(np.hypot(est.x - truth[i][0], est.y - truth[i][1]))
        for i, r in enumerate(scene.ids)
        if (est := step.estimates.get(r)) is not None
    ]


def test_robots_are_identified_by_their_leds_then_tracked_in_world_coordinates() -> None:
    scene = Scene(4)
    tracker = scene.tracker()
    steps = scene.run(tracker, 6.0)
    first = next(i for i, s in enumerate(steps) if len(s.bindings) == 4)
    assert first / FPS < 3.0, "identification took too long"
    # Every LED is back on once identified.
    assert all(s.brightness == 1.0 for s in scene.leds.values())
    for step in steps[first + 15 :]:
        assert set(step.estimates) == set(scene.ids)
        errors = _errors(scene, step)
        assert max(errors) < 0.01, errors  # right robot, within a centimetre
    late = steps[-1]
    assert tracker.identifier.phase == "tracking"
    speed = [np.hypot(e.vx, e.vy) for e in late.estimates.values()]
    assert all(0.08 < s < 0.16 for s in speed), speed  # truth: 0.15 m x 0.8 rad/s = 0.12 m/s


def test_each_robot_is_predicted_through_led_dropouts() -> None:
    scene = Scene(3, RenderConfig(seed=2, led_dropout=0.2))
    tracker = scene.tracker()
    steps = scene.run(tracker, 8.0)
    tracked = [s for s in steps[-120:] if len(s.estimates) == 3]
    assert len(tracked) >= 110
    predicted = [s for s in tracked if len(s.measured) < 3]
    assert predicted, "no frame had a missed LED"
    errors = [e for s in tracked for e in _errors(scene, s)]
    assert float(np.percentile(errors, 95)) < 0.015


def test_false_blobs_do_not_become_robots() -> None:
    scene = Scene(3, RenderConfig(seed=3, reflections=3, flicker=0.5))
    tracker = scene.tracker()
    steps = scene.run(tracker, 8.0)
    assert len(steps[-1].bindings) == 3
    errors = [e for s in steps[-90:] for e in _errors(scene, s)]
    assert max(errors) < 0.02


def test_a_bad_frame_is_refused_and_changes_nothing() -> None:
    scene = Scene(2)
    tracker = scene.tracker()
    scene.run(tracker, 3.0)
    frames = tracker.frames
    with pytest.raises(FrameError):
        tracker.process(np.zeros((960, 1279), dtype=np.uint8), 3.0)
    with pytest.raises(FrameError):
        tracker.process(np.zeros((0, 0), dtype=np.uint8), 3.0)
    assert tracker.frames == frames
    steps = scene.run(tracker, 0.5, t0=3.0)
    assert set(steps[-1].estimates) == set(scene.ids)


def test_the_detection_cap_follows_the_robot_count() -> None:
    scene = Scene(2)
    calib = calibrate_synthetic(scene.model, scene.render, CameraSettings().detector, ARENA)
    tracker = CameraTracker([f"r{i}" for i in range(50)], calib)
    assert tracker.settings.detector.max_detections == 2 * 50 + 12
    assert detection_cap(CameraSettings(), 4).detector.max_detections == 20
    capped = CameraSettings(detector=DetectorConfig(max_detections=60))
    assert detection_cap(capped, 50) is capped
    with pytest.raises(
        ValueError, match=r"^--detect-max-detections \(8\) is below the number of robots"
    ):
        CameraTracker(
            [f"r{i}" for i in range(10)], calib, CameraSettings(DetectorConfig(max_detections=8))
        )
