"""Tests of swarm.tracking.detect: LED blobs on frames drawn here with real OpenCV."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import cv2
import numpy as np
import pytest

from swarm.camera.frames import FrameError
from swarm.config import ConfigError
from swarm.tracking.detect import Detections, DetectorConfig, detect

SHIFT = 4  # cv2.circle fixed-point bits: centres and radii in 1/16 px


def render(
    discs: Sequence[tuple[float, float, float]],
    size: tuple[int, int] = (480, 640),
    background: float = 40.0,
    noise: float = 3.0,
    blur: float = 1.5,
    seed: int = 0,
) -> np.ndarray:
    """A mono frame (H, W) with white discs (u, v, radius) [px], blurred, plus Gaussian noise."""
    img: np.ndarray = np.zeros(size, dtype=np.uint8)
    scale = 1 << SHIFT
    for u, v, r in discs:
        centre = (round(u * scale), round(v * scale))
        cv2.circle(img, centre, round(r * scale), 255, -1, cv2.LINE_AA, SHIFT)
    if blur > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur)
    rng = np.random.default_rng(seed)
    out = img.astype(np.float64) + background + rng.normal(0.0, noise, size)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def nearest(found: Detections, u: float, v: float) -> float:
    return float(np.min(np.hypot(found.centers[:, 0] - u, found.centers[:, 1] - v)))


def test_subpixel_centres_of_blurred_discs() -> None:
    rng = np.random.default_rng(1)
    truth = [(float(u), float(v), 8.0) for u, v in rng.uniform(40, [600, 440], size=(6, 2))]
    found = detect(render(truth), DetectorConfig())
    assert len(found) == 6
    assert found.centers.shape == (6, 2) and found.centers.dtype == np.float64
    for u, v, _ in truth:
        assert nearest(found, u, v) < 0.3
    # a disc of radius 8 thresholded near its edge: area close to pi * 8^2
    assert np.all(np.abs(found.areas - math.pi * 64) < 0.25 * math.pi * 64)
    assert np.all(found.brightness > 180) and np.all(found.brightness <= 255)
    assert np.all(np.diff(found.areas) <= 0)  # largest first
    assert found.mask.shape == (480, 640) and found.mask.dtype == np.uint8
    assert set(np.unique(found.mask)) <= {0, 255}


def test_dim_edge_weighting_is_subpixel_too() -> None:
    # an unsaturated blob: peak below 255, so the grey-level weights matter
    truth = [(100.3, 200.7, 6.0), (300.55, 100.25, 10.0)]
    frame = render(truth, background=0.0, noise=0.0, blur=3.0)
    found = detect(frame, DetectorConfig(threshold=100, min_area=10))
    assert len(found) == 2
    for u, v, _ in truth:
        assert nearest(found, u, v) < 0.3


def test_specks_removed_by_erosion() -> None:
    frame = render([(320.0, 240.0, 9.0)])
    rng = np.random.default_rng(2)
    for u, v in rng.integers(10, [630, 470], size=(40, 2)):
        frame[v, u] = 255  # single hot pixels
        frame[v, u + 1] = 255  # and two-pixel streaks
    kept = detect(frame, DetectorConfig(min_area=0.0, min_circularity=0.0))
    assert len(kept) == 1 and nearest(kept, 320.0, 240.0) < 0.3
    raw = detect(frame, DetectorConfig(erode=0, dilate=0, min_area=0.0, min_circularity=0.0))
    assert len(raw) > 1  # without the opening the specks survive as contours


def test_area_limits() -> None:
    frame = render([(100.0, 100.0, 3.0), (300.0, 200.0, 9.0), (500.0, 300.0, 40.0)])
    found = detect(frame, DetectorConfig())
    assert len(found) == 1 and nearest(found, 300.0, 200.0) < 0.3
    wide = detect(frame, DetectorConfig(min_area=5.0, max_area=10000.0))
    assert len(wide) == 3
    assert nearest(wide, 500.0, 300.0) < 0.3  # largest first
    assert np.hypot(*(wide.centers[0] - (500.0, 300.0))) < 0.3


def test_circularity_limit() -> None:
    frame = render([(200.0, 200.0, 9.0)])
    cv2.rectangle(frame, (350, 100), (550, 106), 255, -1)  # a long thin bar, area ~1400 px^2
    found = detect(frame, DetectorConfig())
    assert len(found) == 1 and nearest(found, 200.0, 200.0) < 0.3
    assert len(detect(frame, DetectorConfig(min_circularity=0.0))) == 2


def test_max_detections_keeps_the_largest() -> None:
    discs = [(60.0 + 70 * i, 240.0, 5.0 + i) for i in range(8)]
    found = detect(render(discs), DetectorConfig(max_detections=3))
    assert len(found) == 3
    for u, v, _ in discs[-3:]:
        assert nearest(found, u, v) < 0.3


def test_colour_input_uses_the_channel_maximum() -> None:
    mono = render([(150.0, 120.0, 8.0), (400.0, 300.0, 8.0)])
    white = cv2.cvtColor(mono, cv2.COLOR_GRAY2BGR)
    a = detect(mono, DetectorConfig())
    b = detect(white, DetectorConfig())
    np.testing.assert_allclose(a.centers, b.centers)
    # a blue LED: only one channel bright; a luminance conversion would lose it
    blue = np.zeros((*mono.shape, 3), dtype=np.uint8)
    blue[..., 0] = mono
    c = detect(blue, DetectorConfig())
    np.testing.assert_allclose(c.centers, a.centers)


def test_empty_frame_gives_empty_detections() -> None:
    found = detect(render([]), DetectorConfig())
    assert len(found) == 0
    assert found.centers.shape == (0, 2) and found.areas.shape == (0,)
    assert found.brightness.shape == (0,)


@pytest.mark.parametrize(
    ("frame", "message"),
    [
        (np.zeros((0, 10), dtype=np.uint8), "empty"),
        (np.zeros((10, 10), dtype=np.float32), "uint8"),
        (np.zeros((10, 10), dtype=np.uint16), "uint8"),
        (np.zeros(10, dtype=np.uint8), "dimensions"),
        (np.zeros((2, 10, 10, 3), dtype=np.uint8), "dimensions"),
        (np.zeros((10, 10, 4), dtype=np.uint8), "3 channels"),
        (np.zeros((10, 10, 1), dtype=np.uint8), "3 channels"),
        ([[0, 1], [2, 3]], "numpy array"),
    ],
)
def test_frame_errors(frame: np.ndarray, message: str) -> None:
    with pytest.raises(FrameError, match=message):
        detect(frame, DetectorConfig())


@pytest.mark.parametrize(
    ("kwargs", "option"),
    [
        ({"threshold": 255}, "--threshold"),
        ({"threshold": -1}, "--threshold"),
        ({"erode": -1}, "--erode"),
        ({"dilate": 1.5}, "--dilate"),
        ({"min_area": -1.0}, "--min-area"),
        ({"max_area": 10.0, "min_area": 20.0}, "--max-area"),
        ({"max_area": math.inf}, "--max-area"),
        ({"min_circularity": 1.5}, "--min-circularity"),
        ({"max_detections": 0}, "--max-detections"),
    ],
)
def test_config_errors_name_the_option(kwargs: dict[str, float], option: str) -> None:
    with pytest.raises(ConfigError, match=option):
        DetectorConfig(**kwargs)  # type: ignore[arg-type]


def test_non_contiguous_frame() -> None:
    frame = render([(200.0, 150.0, 8.0)], size=(480, 1280))[:, ::2]  # a strided view
    found = detect(frame, DetectorConfig(min_area=10.0))
    assert len(found) == 1 and nearest(found, 100.0, 150.0) < 0.6


def test_fast_enough_for_a_camera_frame() -> None:
    # the budget is ~1 ms on one core (see the report of `detect`); 10 ms leaves room for a
    # loaded CI machine while still catching per-contour full-frame work
    rng = np.random.default_rng(3)
    discs = [(float(u), float(v), 8.0) for u, v in rng.uniform(40, [1240, 920], size=(10, 2))]
    frame = render(discs, size=(960, 1280))
    cfg = DetectorConfig()
    assert len(detect(frame, cfg)) == 10
    times = []
    for _ in range(10):
        start = time.perf_counter()
        detect(frame, cfg)
        times.append(time.perf_counter() - start)
    assert float(np.median(times)) < 0.010


@pytest.mark.parametrize("gap", [14.5, 15.5, 16.0])
def test_touching_leds_are_split_into_one_detection_each(gap: float) -> None:
    # Two balls of radius 16 px, 2 x gap apart: their blurred images overlap, then touch.
    a, b = (300.0 - gap, 200.0), (300.0 + gap, 200.0)
    frame = render([(*a, 16.0), (*b, 16.0)], blur=1.2)
    found = detect(frame, DetectorConfig())
    assert len(found) == 2
    assert nearest(found, *a) < 1.5 and nearest(found, *b) < 1.5
    whole = detect(frame, DetectorConfig(split=False, min_circularity=0.0))
    assert len(whole) == 1 and np.hypot(*(whole.centers[0] - (300.0, 200.0))) < 1.0


def test_one_disc_and_an_elongated_blob_are_not_split() -> None:
    frame = render([(200.0, 200.0, 12.0)])
    cv2.ellipse(frame, (420, 240), (30, 10), 20.0, 0.0, 360.0, 255, -1)  # a smear, one core
    found = detect(frame, DetectorConfig(min_circularity=0.0))
    assert len(found) == 2
    assert nearest(found, 200.0, 200.0) < 0.3 and nearest(found, 420.0, 240.0) < 1.0
