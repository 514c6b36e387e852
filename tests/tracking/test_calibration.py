"""Tests of the pixel <-> world calibration (real OpenCV)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from swarm.camera.model import CameraModel
from swarm.tracking.calibration import (
    Calibration,
    CalibrationError,
    fit_homography,
    from_camera_model,
    read_pairs,
)

PLAIN = CameraModel(yaw=0.2, tilt=(0.03, -0.02))
LENS = CameraModel(yaw=-0.1, tilt=(0.01, 0.02), k1=-0.18, k2=0.05)
SIZE = (1280, 960)


def _world(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform((0.0, 0.0), (2.5, 2.0), (n, 2))


@pytest.mark.parametrize("model", [CameraModel(), PLAIN, LENS])
def test_model_calibration_round_trips(model: CameraModel) -> None:
    cal = from_camera_model(model)
    assert cal.points == 25 and cal.image_size == SIZE
    assert cal.rms_error_m < 1e-6
    xy = _world(200)
    uv = model.project(xy)
    np.testing.assert_allclose(cal.pixel_to_world(uv), xy, atol=1e-6)
    back = cal.world_to_pixel(cal.pixel_to_world(uv))
    assert np.abs(back - uv).max() < 1e-6
    np.testing.assert_allclose(cal.world_to_pixel(xy), uv, atol=1e-4)


def test_shapes_are_kept() -> None:
    cal = from_camera_model(CameraModel())
    assert cal.pixel_to_world(np.array([639.5, 479.5])).shape == (2,)
    np.testing.assert_allclose(cal.pixel_to_world(np.array([639.5, 479.5])), (1.25, 1.0))
    assert cal.pixel_to_world(np.zeros((0, 2))).shape == (0, 2)
    assert cal.world_to_pixel(np.zeros((3, 4, 2))).shape == (3, 4, 2)
    with pytest.raises(CalibrationError, match="shape"):
        cal.pixel_to_world(np.zeros((3, 3)))


def test_fit_from_noisy_points_is_accurate() -> None:
    rng = np.random.default_rng(1)
    xy = _world(40, seed=2)
    uv = PLAIN.project(xy) + rng.normal(0.0, 0.5, (40, 2))
    cal = fit_homography(uv, xy, SIZE)
    # 0.5 px per coordinate is about 1.1 mm in the world per coordinate.
    assert 0.5e-3 < cal.rms_error_m < 3e-3
    test = _world(200, seed=3)
    err = np.linalg.norm(cal.pixel_to_world(PLAIN.project(test)) - test, axis=1)
    assert err.max() < 2e-3


def test_ransac_drops_outliers() -> None:
    xy = _world(30, seed=4)
    uv = PLAIN.project(xy)
    uv[:3] += (40.0, -25.0)  # three wrong clicks, 10 cm off
    cal = fit_homography(uv, xy, SIZE)
    assert cal.points == 27
    assert cal.rms_error_m < 1e-6


def test_least_squares_up_to_eight_points_keeps_every_point() -> None:
    xy = _world(8, seed=5)
    uv = PLAIN.project(xy)
    uv[0] += 20.0
    cal = fit_homography(uv, xy, SIZE)
    assert cal.points == 8
    assert cal.rms_error_m > 1e-3


def test_lens_distortion_is_handled() -> None:
    xy = _world(60, seed=6)
    uv = LENS.project(xy)
    k, d = LENS.camera_matrix(), LENS.dist_coeffs()
    cal = fit_homography(uv, xy, SIZE, camera_matrix=k, dist_coeffs=d)
    test = _world(300, seed=7)
    err = np.linalg.norm(cal.pixel_to_world(LENS.project(test)) - test, axis=1)
    assert err.max() < 1e-3
    # Without the lens model a homography cannot absorb this distortion.
    flat = fit_homography(uv, xy, SIZE, ransac_threshold_m=1.0)
    flat_err = np.linalg.norm(flat.pixel_to_world(LENS.project(test)) - test, axis=1)
    assert flat_err.max() > 10e-3


def test_camera_matrix_alone_means_no_distortion() -> None:
    xy = _world(10, seed=8)
    cal = fit_homography(PLAIN.project(xy), xy, SIZE, camera_matrix=PLAIN.camera_matrix())
    assert cal.dist_coeffs is None
    np.testing.assert_allclose(cal.pixel_to_world(PLAIN.project(xy)), xy, atol=1e-6)


@pytest.mark.parametrize(
    ("pixels", "world", "match"),
    [
        (np.zeros((3, 2)), np.zeros((3, 2)), "at least 4"),
        (np.zeros((5, 2)), np.zeros((4, 2)), "5 pixels but 4"),
        (
            np.column_stack([np.arange(6.0), 2 * np.arange(6.0)]),
            np.column_stack([np.arange(6.0), np.ones(6)]),
            "collinear",
        ),
        (np.ones((4, 2)), np.ones((4, 2)), "collinear or coincide"),
        (np.full((4, 2), np.nan), np.zeros((4, 2)), "non-finite"),
        (np.zeros((4, 3)), np.zeros((4, 2)), "shape"),
    ],
)
def test_fit_errors(pixels: np.ndarray, world: np.ndarray, match: str) -> None:
    with pytest.raises(CalibrationError, match=match):
        fit_homography(pixels, world, SIZE)


def test_fit_rejects_a_lens_without_camera_matrix() -> None:
    xy = _world(6)
    with pytest.raises(CalibrationError, match="camera_matrix"):
        fit_homography(PLAIN.project(xy), xy, SIZE, dist_coeffs=np.zeros(5))


def test_from_camera_model_checks_the_grid() -> None:
    with pytest.raises(CalibrationError, match="grid"):
        from_camera_model(CameraModel(), grid=1)


@pytest.mark.parametrize("model", [PLAIN, LENS])
def test_save_load_round_trip(tmp_path: Path, model: CameraModel) -> None:
    cal = from_camera_model(model)
    path = tmp_path / "cal.json"
    cal.save(path)
    data = json.loads(path.read_text())
    assert data["version"] == 1
    back = Calibration.load(path)
    np.testing.assert_array_equal(back.homography, cal.homography)
    np.testing.assert_array_equal(back.camera_matrix, cal.camera_matrix)
    np.testing.assert_array_equal(back.dist_coeffs, cal.dist_coeffs)
    assert (back.image_size, back.rms_error_m, back.points) == (SIZE, cal.rms_error_m, 25)
    uv = model.project(_world(20))
    np.testing.assert_array_equal(back.pixel_to_world(uv), cal.pixel_to_world(uv))


def test_save_load_without_lens(tmp_path: Path) -> None:
    xy = _world(6)
    cal = fit_homography(PLAIN.project(xy), xy, SIZE)
    cal.save(tmp_path / "c.json")
    back = Calibration.load(tmp_path / "c.json")
    assert back.camera_matrix is None and back.dist_coeffs is None
    np.testing.assert_array_equal(back.homography, cal.homography)


def _good() -> dict[str, object]:
    return from_camera_model(LENS).to_dict()


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"version": 2}, "version"),
        ({"version": None}, "version"),
        ({"homography": None}, "missing key 'homography'"),
        ({"homography": [[1, 0], [0, 1]]}, r"homography: expected shape \(3, 3\)"),
        ({"homography": [[1, 0, 0], [0, 1, 0], [0, 0, float("nan")]]}, "non-finite"),
        ({"homography": [[1, 2, 3], [2, 4, 6], [0, 0, 1]]}, "singular"),
        ({"homography": "identity"}, "not an array"),
        ({"camera_matrix": [[0, 0, 0], [0, 0, 0], [0, 0, 1]]}, "camera_matrix is singular"),
        ({"camera_matrix": [1, 2, 3]}, "camera_matrix: expected shape"),
        ({"camera_matrix": None}, "dist_coeffs need a camera_matrix"),
        ({"dist_coeffs": [0.1, 0.2, 0.3]}, "dist_coeffs: expected 4, 5"),
        ({"dist_coeffs": [0.1, 0.0, 0.0, float("inf"), 0.0]}, "non-finite"),
        ({"image_size": [1280]}, "image_size"),
        ({"image_size": [1280.5, 960]}, "image_size"),
        ({"rms_error_m": -1.0}, "rms_error_m"),
        ({"points": "many"}, "points"),
        ({"colour": True}, "unknown keys"),
    ],
)
def test_load_errors(tmp_path: Path, change: dict[str, object], match: str) -> None:
    data = _good()
    data.update(change)
    if change == {"homography": None}:
        del data["homography"]
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(CalibrationError, match=match) as info:
        Calibration.load(path)
    assert str(path) in str(info.value)


def test_load_file_errors(tmp_path: Path) -> None:
    with pytest.raises(CalibrationError, match="no such calibration file"):
        Calibration.load(tmp_path / "missing.json")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(CalibrationError, match="not valid JSON"):
        Calibration.load(tmp_path / "bad.json")
    (tmp_path / "list.json").write_text("[1, 2]")
    with pytest.raises(CalibrationError, match="JSON object"):
        Calibration.load(tmp_path / "list.json")
    (tmp_path / "bin.json").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(CalibrationError, match="not a text file"):
        Calibration.load(tmp_path / "bin.json")


def test_calibration_arrays_are_read_only() -> None:
    cal = from_camera_model(CameraModel())
    with pytest.raises(ValueError):
        cal.homography[0, 0] = 2.0


def test_read_pairs(tmp_path: Path) -> None:
    path = tmp_path / "pairs.csv"
    path.write_text("# clicked markers\nx, y, u, v\n0.5,0.5,100,800\n\n2.0,1.5,1000,200.5\n")
    pixels, world = read_pairs(path)
    np.testing.assert_array_equal(pixels, [[100, 800], [1000, 200.5]])
    np.testing.assert_array_equal(world, [[0.5, 0.5], [2.0, 1.5]])


def test_read_pairs_feeds_the_fit(tmp_path: Path) -> None:
    xy = _world(12, seed=9)
    uv = PLAIN.project(xy)
    rows = "\n".join(",".join(repr(float(c)) for c in row) for row in np.hstack([uv, xy]))
    path = tmp_path / "pairs.csv"
    path.write_text("u,v,x,y\n" + rows + "\n")
    cal = fit_homography(*read_pairs(path), SIZE)
    assert cal.rms_error_m < 1e-6


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", "empty file"),
        ("u,v,x,y\n", "no correspondences"),
        ("a,b,c,d\n1,2,3,4\n", ":1: expected the header"),
        ("u,v,x,y\n1,2,3,4\n1,2,3\n", ":3: expected 4 values"),
        ("u,v,x,y\n1,2,3,4\n\n1,2,three,4\n", ":4: not a number"),
        ("u,v,x,y\n1,2,nan,4\n", ":2: non-finite"),
    ],
)
def test_read_pairs_errors(tmp_path: Path, text: str, match: str) -> None:
    path = tmp_path / "p.csv"
    path.write_text(text)
    with pytest.raises(CalibrationError, match=match):
        read_pairs(path)


def test_read_pairs_missing_file(tmp_path: Path) -> None:
    with pytest.raises(CalibrationError, match="no such file"):
        read_pairs(tmp_path / "nope.csv")
