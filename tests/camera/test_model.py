"""Tests of the overhead pinhole camera model."""

from __future__ import annotations

import argparse
import math

import cv2
import numpy as np
import pytest

from swarm.camera.model import CameraModel
from swarm.config import ConfigError, add_arguments, from_args

TILTED = CameraModel(yaw=0.3, tilt=(0.04, -0.03), center=(1.2, 0.9))
DISTORTED = CameraModel(yaw=-0.2, tilt=(0.02, 0.01), k1=-0.15, k2=0.04)


def _arena_points() -> np.ndarray:
    x, y = np.meshgrid(np.linspace(0, 2.5, 11), np.linspace(0, 2.0, 9))
    return np.column_stack([x.ravel(), y.ravel()])


@pytest.mark.parametrize("model", [CameraModel(), TILTED, DISTORTED])
def test_center_maps_to_the_image_centre(model: CameraModel) -> None:
    np.testing.assert_allclose(
        model.project(np.array(model.resolved_center)), [639.5, 479.5], atol=1e-9
    )
    assert model.camera_position()[2] == pytest.approx(model.mount_height)


def test_axes_and_scale_without_yaw() -> None:
    m = CameraModel()
    c = np.array(m.resolved_center)
    uv = m.project(np.array([c, c + np.array([0.1, 0.0]), c + np.array([0.0, 0.1])]))
    np.testing.assert_allclose(uv[1] - uv[0], [44.0, 0.0], atol=1e-9)  # +x -> +u
    np.testing.assert_allclose(uv[2] - uv[0], [0.0, -44.0], atol=1e-9)  # +y -> -v
    assert m.metres_to_px(0.1) == pytest.approx(44.0)


def test_yaw_turns_the_u_axis_toward_world_y() -> None:
    m = CameraModel(yaw=math.pi / 2)
    c = np.array(m.resolved_center)
    uv = m.project(np.array([c, c + np.array([0.0, 0.1]), c + np.array([0.1, 0.0])]))
    np.testing.assert_allclose(uv[1] - uv[0], [44.0, 0.0], atol=1e-9)  # +y -> +u
    np.testing.assert_allclose(uv[2] - uv[0], [0.0, 44.0], atol=1e-9)  # +x -> +v


def test_the_image_is_not_mirrored() -> None:
    # Counter-clockwise in the world (y up) is clockwise in the image (v down).
    m = CameraModel(yaw=0.7)
    a, b, c = m.project(np.array([[1.0, 1.0], [1.2, 1.0], [1.0, 1.2]]))
    cross = (b - a)[0] * (c - a)[1] - (b - a)[1] * (c - a)[0]
    assert cross < 0


def test_points_below_the_camera_are_larger_when_higher() -> None:
    m = CameraModel()
    floor = m.project(np.array([[2.0, 1.0]]), z=0.0)
    high = m.project(np.array([[2.0, 1.0]]), z=0.2)
    assert high[0, 0] > floor[0, 0] > 639.5


def test_the_default_arena_fits_in_the_image_with_margin() -> None:
    m = CameraModel()
    for z in (0.0, m.plane_z, 2 * m.plane_z):
        uv = m.project(_arena_points(), z=z)
        assert uv[:, 0].min() > 40 and uv[:, 0].max() < m.width - 1 - 40
        assert uv[:, 1].min() > 20 and uv[:, 1].max() < m.height - 1 - 20


@pytest.mark.parametrize("model", [CameraModel(), TILTED, DISTORTED])
def test_project_agrees_with_opencv(model: CameraModel) -> None:
    xy = _arena_points()
    rot = model.rotation()
    rvec, _ = cv2.Rodrigues(rot)
    tvec = -rot @ model.camera_position()
    obj = np.column_stack([xy, np.full(len(xy), 0.05)])
    ref, _ = cv2.projectPoints(obj, rvec, tvec, model.camera_matrix(), model.dist_coeffs())
    np.testing.assert_allclose(model.project(xy, z=0.05), ref.reshape(-1, 2), atol=1e-8)


def test_intrinsics() -> None:
    m = CameraModel(k1=0.1, k2=-0.01)
    k = m.camera_matrix()
    f = 440.0 * (2.5 - 0.0365)
    np.testing.assert_allclose(k, np.array([[f, 0, 639.5], [0, f, 479.5], [0, 0, 1]]))
    np.testing.assert_allclose(m.dist_coeffs(), [0.1, -0.01, 0, 0, 0])
    np.testing.assert_allclose(m.rotation() @ m.rotation().T, np.eye(3), atol=1e-12)
    assert np.linalg.det(m.rotation()) == pytest.approx(1.0)


@pytest.mark.parametrize("model", [CameraModel(), TILTED])
def test_homography_matches_project_without_distortion(model: CameraModel) -> None:
    xy = _arena_points()
    hom = np.column_stack([xy, np.ones(len(xy))]) @ model.homography().T
    np.testing.assert_allclose(hom[:, :2] / hom[:, 2:], model.project(xy), atol=1e-8)
    assert model.homography()[2, 2] == pytest.approx(1.0)


@pytest.mark.parametrize(("k1", "k2"), [(0.2, 0.0), (-0.2, 0.05)])
def test_distortion_moves_points_radially(k1: float, k2: float) -> None:
    plain = CameraModel()
    bent = CameraModel(k1=k1, k2=k2)
    xy = _arena_points()
    centre = np.array(plain.principal_point)
    ideal = plain.project(xy) - centre
    seen = bent.project(xy) - centre
    cross = ideal[:, 0] * seen[:, 1] - ideal[:, 1] * seen[:, 0]
    np.testing.assert_allclose(cross, 0.0, atol=1e-6)
    r2 = np.sum(ideal**2, axis=1) / plain.focal**2
    ratio = np.linalg.norm(seen, axis=1)[r2 > 0] / np.linalg.norm(ideal, axis=1)[r2 > 0]
    np.testing.assert_allclose(ratio, (1 + k1 * r2 + k2 * r2**2)[r2 > 0], rtol=1e-9)
    corner = np.argmax(r2)
    moved = np.linalg.norm(seen[corner]) - np.linalg.norm(ideal[corner])
    assert moved > 1.0 if k1 > 0 else moved < -1.0


def test_project_shapes() -> None:
    m = CameraModel()
    assert m.project(np.zeros(2)).shape == (2,)
    assert m.project(np.zeros((3, 2))).shape == (3, 2)
    assert m.project(np.zeros((4, 3, 2))).shape == (4, 3, 2)
    assert m.project(np.zeros((0, 2))).shape == (0, 2)
    with pytest.raises(ValueError, match="shape"):
        m.project(np.zeros((3, 3)))
    assert np.all(np.isnan(m.project(np.array([1.25, 1.0]), z=3.0)))


@pytest.mark.parametrize(
    ("kwargs", "option"),
    [
        ({"width": 0}, "--width"),
        ({"height": 8}, "--height"),
        ({"px_per_m": 0.0}, "--px-per-m"),
        ({"px_per_m": math.inf}, "--px-per-m"),
        ({"center": (1.0,)}, "--center"),
        ({"center": (1.0, math.nan)}, "--center"),
        ({"mount_height": 0.03}, "--mount-height"),
        ({"plane_z": -0.1}, "--plane-z"),
        ({"yaw": math.nan}, "--yaw"),
        ({"tilt": (0.0,)}, "--tilt"),
        ({"tilt": (0.0, 0.9)}, "--tilt"),
        ({"k1": math.inf}, "--k1"),
        ({"k1": -1.5}, "--k1"),
    ],
)
def test_bad_values_name_the_option(kwargs: dict[str, object], option: str) -> None:
    with pytest.raises(ConfigError, match=option):
        CameraModel(**kwargs)  # type: ignore[arg-type]


def test_fields_work_as_cli_options() -> None:
    parser = argparse.ArgumentParser()
    add_arguments(parser, CameraModel, prefix="camera-")
    ns = parser.parse_args(["--camera-px-per-m", "500", "--camera-center", "1,0.5"])
    m = from_args(CameraModel, ns, prefix="camera-")
    assert m.px_per_m == 500.0 and m.center == (1.0, 0.5)
    with pytest.raises(ConfigError, match="--camera-px-per-m"):
        from_args(CameraModel, parser.parse_args(["--camera-px-per-m", "-1"]), prefix="camera-")


def test_a_centre_not_set_is_the_arena_centre() -> None:
    from swarm.config import ArenaConfig

    m = CameraModel()
    assert m.center is None and m.resolved_center == (1.25, 1.0)  # the default arena's
    placed = m.over_arena(ArenaConfig(arena_width=3.0, arena_height=1.5))
    assert placed == CameraModel(center=(1.5, 0.75))
    np.testing.assert_allclose(placed.project([1.5, 0.75]), [639.5, 479.5], atol=1e-9)
    # Same picture as a centre set to the default arena's, as before the centre could be unset.
    explicit = CameraModel(center=(1.25, 1.0))
    np.testing.assert_array_equal(m.homography(), explicit.homography())
    set_already = CameraModel(center=(0.5, 0.5))
    assert set_already.over_arena(ArenaConfig(arena_width=3.0)) is set_already
