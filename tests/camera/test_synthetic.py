"""Tests of the synthetic overhead camera (real OpenCV)."""

from __future__ import annotations

import math
import time

import cv2
import numpy as np
import pytest

from swarm.camera.model import CameraModel
from swarm.camera.synthetic import LedBlob, RenderConfig, SyntheticCamera
from swarm.config import ConfigError

MODEL = CameraModel()
# A quarter-size camera over the same arena, for the tests that need no detail (fast).
SMALL = CameraModel(width=320, height=240, px_per_m=110.0)


def _window(model: CameraModel, x: float, y: float, half: int = 30) -> tuple[slice, slice]:
    u, v = (round(c) for c in model.project(np.array([x, y])))
    return slice(max(v - half, 0), v + half + 1), slice(max(u - half, 0), u + half + 1)


def _centroid(image: np.ndarray, rows: slice, cols: slice, threshold: float) -> np.ndarray:
    """Intensity-weighted centroid (u, v) [px] of the pixels above ``threshold`` in a window."""
    patch = image[rows, cols].astype(np.float64)
    weight = np.where(patch > threshold, patch - threshold, 0.0)
    vv, uu = np.mgrid[
        rows.start : rows.start + patch.shape[0], cols.start : cols.start + patch.shape[1]
    ]
    return np.array([np.sum(weight * uu), np.sum(weight * vv)]) / np.sum(weight)


def _bright_blobs(image: np.ndarray, threshold: float) -> int:
    mono = image if image.ndim == 2 else image.max(axis=2)
    count, _ = cv2.connectedComponents((mono > threshold).astype(np.uint8))
    return count - 1


def test_mono_and_colour_frames() -> None:
    blobs = [LedBlob(1.0, 1.0, 255, 0, 0)]
    mono = SyntheticCamera(SMALL, RenderConfig()).render(blobs)
    assert mono.shape == (240, 320) and mono.dtype == np.uint8
    colour = SyntheticCamera(SMALL, RenderConfig(colour=True)).render(blobs)
    assert colour.shape == (240, 320, 3) and colour.dtype == np.uint8
    rows, cols = _window(SMALL, 1.0, 1.0, 2)
    b, g, r = (colour[rows, cols, c].mean() for c in range(3))
    assert r > 200 and b < 80 and g < 80  # BGR order: red is the last channel


@pytest.mark.parametrize(
    ("model", "xy"),
    [
        (MODEL, (1.25, 1.0)),
        (MODEL, (0.3137, 1.7071)),
        (MODEL, (2.3, 0.21)),
        (CameraModel(yaw=0.4, tilt=(0.03, -0.02), k1=-0.1), (0.61, 0.43)),
    ],
)
def test_a_lit_ball_is_centred_on_its_projection(
    model: CameraModel, xy: tuple[float, float]
) -> None:
    cam = SyntheticCamera(model, RenderConfig(seed=3))
    frame = cam.render([LedBlob(*xy)])
    rows, cols = _window(model, *xy)
    centre = _centroid(frame, rows, cols, 150)
    assert np.linalg.norm(centre - model.project(np.array(xy))) < 0.5
    # The disc has about the projected robot radius.
    area = np.count_nonzero(frame[rows, cols] > 150)
    radius = model.metres_to_px(0.0365)
    assert 0.8 * math.pi * radius**2 < area < 1.6 * math.pi * radius**2
    assert cam.last_visible == (True,)


@pytest.mark.parametrize("colour", [False, True])
@pytest.mark.parametrize(
    "blob", [LedBlob(1.0, 1.0, brightness=0.0), LedBlob(1.0, 1.0, 0, 0, 0, brightness=1.0)]
)
def test_a_dark_led_is_barely_above_the_floor(colour: bool, blob: LedBlob) -> None:
    cam = SyntheticCamera(SMALL, RenderConfig(colour=colour))
    frame = cam.render([blob])
    rows, cols = _window(SMALL, 1.0, 1.0, 10)
    assert frame[rows, cols].max() < 150
    assert frame[rows, cols].mean() > frame[:40, :40].mean()  # the shell is still there
    assert cam.last_visible == (False,)


def test_brightness_and_luminance_scale_the_mono_level() -> None:
    cfg = RenderConfig(noise_std=0.0, led_gain=150.0)
    cam = SyntheticCamera(SMALL, cfg)
    rows, cols = _window(SMALL, 1.0, 1.0, 1)

    def peak(blob: LedBlob) -> float:
        return float(cam.render([blob])[rows, cols].max())

    full, half = peak(LedBlob(1.0, 1.0)), peak(LedBlob(1.0, 1.0, brightness=0.5))
    floor = peak(LedBlob(1.0, 1.0, brightness=0.0))
    assert half - floor == pytest.approx((full - floor) / 2, abs=2)
    assert peak(LedBlob(1.0, 1.0, 0, 255, 0)) > peak(LedBlob(1.0, 1.0, 255, 0, 0))
    assert peak(LedBlob(1.0, 1.0, 255, 0, 0)) > peak(LedBlob(1.0, 1.0, 0, 0, 255))


def test_uneven_lighting_and_noise() -> None:
    flat = SyntheticCamera(SMALL, RenderConfig(lighting=0.0, noise_std=0.0)).render([])
    assert np.all(flat == 35)
    cam = SyntheticCamera(SMALL, RenderConfig(lighting=0.5, noise_std=4.0))
    frame = cam.render([]).astype(np.float64)
    assert frame.mean() == pytest.approx(35.0, abs=1.0)
    corners = [frame[:20, :20], frame[:20, -20:], frame[-20:, :20], frame[-20:, -20:]]
    centre = frame[110:130, 150:170]
    assert max(c.mean() for c in corners) < centre.mean() - 3
    assert centre.std() == pytest.approx(4.0, rel=0.25)
    assert not np.array_equal(cam.render([]), cam.render([]))  # fresh noise every frame


def test_reflections_are_static_smaller_and_deterministic() -> None:
    cfg = RenderConfig(reflections=6, noise_std=0.0, seed=7)
    cam = SyntheticCamera(MODEL, cfg)
    empty = cam.render([])
    assert _bright_blobs(empty, 120) == 6 == len(cam.reflection_pixels)
    np.testing.assert_array_equal(empty, cam.render([]))  # static
    np.testing.assert_array_equal(empty, SyntheticCamera(MODEL, cfg).render([]))
    other = SyntheticCamera(MODEL, RenderConfig(reflections=6, noise_std=0.0, seed=8))
    assert not np.array_equal(empty, other.render([]))
    # Each reflection is smaller than a lit robot.
    lit = cam.render([LedBlob(1.25, 1.0)])
    robot = np.count_nonzero(lit > 150) - np.count_nonzero(empty > 150)
    _, _, stats, _ = cv2.connectedComponentsWithStats((empty > 150).astype(np.uint8))
    assert stats[1:, cv2.CC_STAT_AREA].max() < robot / 2


def test_flicker_is_transient_and_deterministic() -> None:
    cfg = RenderConfig(flicker=3.0, noise_std=0.0, seed=11)
    a, b = SyntheticCamera(SMALL, cfg), SyntheticCamera(SMALL, cfg)
    counts = []
    for _ in range(20):
        frame = a.render([])
        np.testing.assert_array_equal(frame, b.render([]))
        np.testing.assert_array_equal(a.last_flicker, b.last_flicker)
        for u, v in a.last_flicker:
            assert frame[round(v), round(u)] > 120
        counts.append(len(a.last_flicker))
    assert 30 < sum(counts) < 90  # Poisson with mean 3 per frame
    assert len(set(counts)) > 1
    quiet = SyntheticCamera(SMALL, RenderConfig(noise_std=0.0, seed=11)).render([])
    assert _bright_blobs(quiet, 120) == 0


def test_led_dropout_hides_lit_leds() -> None:
    blobs = [LedBlob(0.5, 0.5), LedBlob(2.0, 1.5, 0, 255, 0)]
    cam = SyntheticCamera(SMALL, RenderConfig(led_dropout=0.999))
    for _ in range(5):
        assert cam.render(blobs).max() < 150
        assert cam.last_visible == (False, False)
    shown = SyntheticCamera(SMALL, RenderConfig())
    assert _bright_blobs(shown.render(blobs), 150) == 2
    assert shown.last_visible == (True, True)


def test_off_image_balls_and_frame_index() -> None:
    cam = SyntheticCamera(SMALL, RenderConfig())
    assert cam.frame_index == -1 and cam.last_visible == ()
    frame = cam.render([LedBlob(-1.0, 1.0), LedBlob(1.25, 2.2), LedBlob(-0.218, 1.0)])
    assert frame[118:122, 0].min() > 150  # the last one is cut by the left edge
    assert cam.frame_index == 0
    assert cam.last_visible == (False, False, False)
    cam.render([])
    assert cam.frame_index == 1 and cam.last_visible == ()


def test_render_is_fast() -> None:
    # The simulator renders at 30 fps; one frame with 10 robots must cost well under 15 ms.
    cam = SyntheticCamera(MODEL, RenderConfig(reflections=5, flicker=1.0))
    rng = np.random.default_rng(0)
    blobs = [LedBlob(float(x), float(y)) for x, y in rng.uniform(0.1, 1.9, (10, 2))]
    cam.render(blobs)
    times = []
    for _ in range(10):
        # CPU time of this thread: other processes on a shared machine do not count.
        start = time.thread_time()
        cam.render(blobs)
        times.append(time.thread_time() - start)
    assert float(np.median(times)) < 0.015


@pytest.mark.parametrize(
    ("kwargs", "option"),
    [
        ({"floor_level": 300.0}, "--floor-level"),
        ({"lighting": 1.0}, "--lighting"),
        ({"lighting": -0.1}, "--lighting"),
        ({"noise_std": -1.0}, "--noise-std"),
        ({"noise_std": math.nan}, "--noise-std"),
        ({"blur_px": -0.5}, "--blur-px"),
        ({"led_gain": 0.0}, "--led-gain"),
        ({"glow_px": math.inf}, "--glow-px"),
        ({"reflections": -1}, "--reflections"),
        ({"flicker": -0.1}, "--flicker"),
        ({"led_dropout": 1.5}, "--led-dropout"),
        ({"seed": -3}, "--seed"),
    ],
)
def test_bad_config_names_the_option(kwargs: dict[str, object], option: str) -> None:
    with pytest.raises(ConfigError, match=option):
        RenderConfig(**kwargs)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "kwargs",
    [{"x": math.nan, "y": 0.0}, {"x": 0.0, "y": 0.0, "r": 256}, {"x": 0, "y": 0, "brightness": 2}],
)
def test_bad_blobs(kwargs: dict[str, float]) -> None:
    with pytest.raises(ValueError):
        LedBlob(**kwargs)  # type: ignore[arg-type]
