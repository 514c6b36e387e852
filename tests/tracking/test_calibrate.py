"""Calibration procedures: the synthetic camera, and a camera (here a video file) with a person."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from swarm.camera.model import CameraModel
from swarm.camera.synthetic import LedBlob, RenderConfig, SyntheticCamera
from swarm.config import ArenaConfig
from swarm.tracking.calibrate import calibrate_source, calibrate_synthetic, grid_points
from swarm.tracking.calibration import CalibrationError
from swarm.tracking.detect import DetectorConfig
from swarm.tracking.sources import CaptureSource

ARENA = ArenaConfig()


def _check(calib, model: CameraModel, tol_m: float) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(5)
    world = np.column_stack([rng.uniform(0.1, 2.4, 50), rng.uniform(0.1, 1.9, 50)])
    back = calib.pixel_to_world(model.project(world))
    assert np.abs(back - world).max() < tol_m


@pytest.mark.parametrize(
    "render",
    [RenderConfig(seed=1), RenderConfig(seed=2, reflections=4, flicker=1.0, led_dropout=0.3)],
)
def test_synthetic_calibration_maps_pixels_to_the_world(render: RenderConfig) -> None:
    model = CameraModel(yaw=0.05, tilt=(0.02, -0.01))
    calib = calibrate_synthetic(model, render, DetectorConfig(), ARENA)
    assert calib.points == 20
    assert calib.rms_error_m < 0.002
    _check(calib, model, 0.003)


def test_synthetic_calibration_with_lens_distortion() -> None:
    model = CameraModel(k1=-0.15, k2=0.03)
    calib = calibrate_synthetic(model, RenderConfig(seed=1), DetectorConfig(), ARENA)
    _check(calib, model, 0.003)


def test_too_few_points_found_is_a_clear_error() -> None:
    # No lit robot is as large as the smallest blob this detector keeps.
    with pytest.raises(CalibrationError, match="at least 4"):
        calibrate_synthetic(CameraModel(), RenderConfig(), DetectorConfig(min_area=3000.0), ARENA)


def test_calibration_from_a_recording_with_confirmed_points(tmp_path: Path) -> None:
    model = CameraModel()
    camera = SyntheticCamera(model, RenderConfig(seed=4))
    points = grid_points(ARENA, 3, 3)
    path = tmp_path / "calib.avi"
    writer = cv2.VideoWriter(
        str(path), cv2.VideoWriter.fourcc(*"MJPG"), 30.0, (model.width, model.height)
    )
    for x, y in points:  # the person holds the robot still on each point for 5 frames
        for _ in range(5):
            writer.write(cv2.cvtColor(camera.render([LedBlob(x, y)]), cv2.COLOR_GRAY2BGR))
    writer.release()
    asked: list[int] = []

    def confirm(i: int, point: tuple[float, float]) -> bool:
        asked.append(i)
        return True

    source = CaptureSource(str(path), (model.width, model.height), pace=False)
    calib = calibrate_source(
        source, [tuple(p) for p in points], DetectorConfig(), model, confirm, frames=5
    )
    source.close()
    assert asked == list(range(9))
    assert calib.points == 9
    _check(calib, model, 0.004)
