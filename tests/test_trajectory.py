"""Tests of swarm.trajectory: arc-length parametrisation, constant speed, files."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from swarm.config import ConfigError
from swarm.trajectory import (
    Circle,
    Polyline,
    PolylineBatch,
    Trajectory,
    bounds,
    load_csv,
    make,
    square,
)

SPEED = 0.08


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    t = np.clip(np.dot(p - a, ab) / np.dot(ab, ab), 0.0, 1.0)
    return float(np.linalg.norm(p - (a + t * ab)))


def _distance_to_polyline(p: np.ndarray, pts: np.ndarray) -> float:
    return min(_point_segment_distance(p, pts[i], pts[(i + 1) % len(pts)]) for i in range(len(pts)))


def _signed_area(pts: np.ndarray) -> float:
    x, y = pts[:, 0], pts[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def test_circle_start_direction_and_length() -> None:
    c = Circle((1.25, 1.0), 0.5)
    assert c.length == pytest.approx(math.pi)
    p, tangent = c.sample(0.0)
    assert p == pytest.approx([1.75, 1.0])
    assert tangent == pytest.approx([0.0, 1.0])  # counter-clockwise
    p, tangent = c.sample(c.length / 4)
    assert p == pytest.approx([1.25, 1.5])
    assert tangent == pytest.approx([-1.0, 0.0])


def test_circle_points_on_path_and_unit_tangents() -> None:
    c = Circle((0.3, -0.2), 0.7)
    for s in np.linspace(-3.0, 10.0, 97):
        p, tangent = c.sample(float(s))
        assert math.hypot(p[0] - 0.3, p[1] + 0.2) == pytest.approx(0.7)
        assert np.linalg.norm(tangent) == pytest.approx(1.0)
        assert np.dot(tangent, p - np.array([0.3, -0.2])) == pytest.approx(0.0, abs=1e-12)


def test_circle_tangent_is_continuous() -> None:
    c = Circle((0.0, 0.0), 0.5)
    ds = 1e-3
    s = np.arange(0.0, 2 * c.length, ds)
    tangents = np.array([c.sample(float(v))[1] for v in s])
    turn = np.arccos(np.clip(np.sum(tangents[1:] * tangents[:-1], axis=1), -1, 1))
    assert turn.max() == pytest.approx(ds / 0.5, rel=1e-3)  # curvature 1/r, no jump at the wrap


def test_square_vertices_direction_and_length() -> None:
    sq = square((1.0, 2.0), 0.5)
    assert sq.length == pytest.approx(4.0)
    assert sq.points.tolist() == [[1.5, 2.0], [1.5, 2.5], [0.5, 2.5], [0.5, 1.5], [1.5, 1.5]]
    assert _signed_area(sq.points) == pytest.approx(1.0)  # positive: counter-clockwise
    p, tangent = sq.sample(0.0)
    assert p == pytest.approx([1.5, 2.0])
    assert tangent == pytest.approx([0.0, 1.0])
    assert sq.sample(0.25)[0] == pytest.approx([1.5, 2.25])
    assert sq.sample(1.0)[0] == pytest.approx([1.0, 2.5])
    assert sq.sample(1.0)[1] == pytest.approx([-1.0, 0.0])
    assert sq.sample(3.75)[0] == pytest.approx([1.5, 1.75])
    for s in np.linspace(0.0, 4.0, 81):
        x, y = sq.sample(float(s))[0]
        assert max(abs(x - 1.0), abs(y - 2.0)) == pytest.approx(0.5)


def test_polyline_points_on_path_and_arc_length() -> None:
    pts = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 4.0]])
    line = Polyline(pts)
    assert line.length == pytest.approx(12.0)
    assert line.sample(1.5)[0] == pytest.approx([1.5, 0.0])
    assert line.sample(5.0)[0] == pytest.approx([3.0, 2.0])
    assert line.sample(10.0)[0] == pytest.approx([1.2, 1.6])  # 2 m back along the hypotenuse
    assert line.sample(10.0)[1] == pytest.approx([-0.6, -0.8])
    for s in np.linspace(0.0, 12.0, 121):
        p, tangent = line.sample(float(s))
        assert _distance_to_polyline(p, pts) < 1e-12
        assert np.linalg.norm(tangent) == pytest.approx(1.0)


@pytest.mark.parametrize(
    "traj",
    [Circle((1.0, 1.0), 0.5), square((1.0, 1.0), 0.4), Polyline([(0, 0), (1, 0.2), (0.4, 0.9)])],
    ids=["circle", "square", "polyline"],
)
def test_wrap_around(traj: Trajectory) -> None:
    for s in (0.0, 0.13, 0.77, 1.9):
        p, tangent = traj.sample(s)
        for lap in (-2, -1, 1, 3):
            q, u = traj.sample(s + lap * traj.length)
            assert q == pytest.approx(p, abs=1e-9)
            assert u == pytest.approx(tangent, abs=1e-9)
    assert traj.sample(-0.1)[0] == pytest.approx(traj.sample(traj.length - 0.1)[0])


@pytest.mark.parametrize(
    "traj",
    [Circle((1.0, 1.0), 0.5), square((1.0, 1.0), 0.4), Polyline([(0, 0), (1, 0.2), (0.4, 0.9)])],
    ids=["circle", "square", "polyline"],
)
def test_reference_moves_at_constant_speed(traj: Trajectory) -> None:
    dt = 0.01
    t = np.arange(0.0, 1.5 * traj.length / SPEED, dt)
    ref = [traj.reference(float(v), SPEED) for v in t]
    p = np.array([r[0] for r in ref])
    v = np.array([r[1] for r in ref])
    assert np.allclose(np.linalg.norm(v, axis=1), SPEED)
    chord_velocity = np.diff(p, axis=0) / dt
    mean_velocity = 0.5 * (v[1:] + v[:-1])
    if isinstance(traj, Polyline):
        # Away from the corners the chord is the path: keep the steps within one segment.
        seg = np.roll(traj.points, -1, axis=0) - traj.points
        vertex_s = np.concatenate(([0.0], np.cumsum(np.linalg.norm(seg, axis=1))))
        s = (t * SPEED) % traj.length
        segment = np.searchsorted(vertex_s, s, side="right")
        same = (segment[1:] == segment[:-1]) & (s[1:] > s[:-1])
        assert same.mean() > 0.99
        chord_velocity, mean_velocity = chord_velocity[same], mean_velocity[same]
    speed = np.linalg.norm(chord_velocity, axis=1)
    assert speed == pytest.approx(np.full_like(speed, SPEED), rel=1e-3)
    # The velocity is the derivative of the position in direction too (circle: to O(dt)).
    assert np.allclose(chord_velocity, mean_velocity, atol=1e-4)


def test_reference_at_time_is_sample_at_arc_length() -> None:
    c = Circle((0.0, 0.0), 1.0)
    p, v = c.reference(10.0, 0.1)  # s = 1 m = 1 rad
    assert p == pytest.approx([math.cos(1.0), math.sin(1.0)])
    assert v == pytest.approx([-0.1 * math.sin(1.0), 0.1 * math.cos(1.0)])
    p, v = c.reference(10.0, -0.1)  # backwards: clockwise
    assert p == pytest.approx([math.cos(1.0), -math.sin(1.0)])
    assert v[1] < 0


def test_polyline_drops_duplicate_points() -> None:
    line = Polyline([(0, 0), (0, 0), (1, 0), (1, 1), (1, 1), (0, 0)])
    assert line.points.tolist() == [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]
    assert line.length == pytest.approx(2 + math.sqrt(2))
    with pytest.raises(ValueError):
        line.points[0, 0] = 5.0  # read-only


@pytest.mark.parametrize(
    ("points", "match"),
    [
        ([(0, 0), (1, 0)], "at least 3"),
        ([(0, 0), (1, 0), (1, 0), (0, 0)], "at least 3"),
        ([(2, 2)] * 5, "at least 3"),
        ([(0, 0), (1, 0), (math.nan, 1)], "finite"),
        ([(0, 0, 0), (1, 0, 0), (1, 1, 0)], "shape"),
        ([], "shape"),
    ],
)
def test_polyline_rejects_bad_points(points: list, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        Polyline(points)


def test_circle_and_square_reject_bad_sizes() -> None:
    with pytest.raises(ConfigError, match="radius"):
        Circle((0.0, 0.0), 0.0)
    with pytest.raises(ConfigError, match="centre"):
        Circle((0.0, math.inf), 1.0)
    with pytest.raises(ConfigError, match="half side"):
        square((0.0, 0.0), -1.0)


def test_load_csv(tmp_path: Path) -> None:
    p = tmp_path / "path.csv"
    p.write_text("x, y\n0.5,0.5\n\n2.0,0.5\n2.0,1.5\n0.5,1.5\n")
    line = load_csv(p)
    assert line.points.tolist() == [[0.5, 0.5], [2.0, 0.5], [2.0, 1.5], [0.5, 1.5]]
    assert line.length == pytest.approx(5.0)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", "empty file"),
        ("0,0\n1,0\n1,1\n", r"path\.csv:1: expected the header 'x,y'"),
        ("x,y\n0,0\n1,zero\n1,1\n", r"path\.csv:3: not a number"),
        ("x,y\n0,0\n1,0\n\n1,1,2\n", r"path\.csv:5: expected 2 values"),
        ("x,y\n0,0\ninf,0\n1,1\n", r"path\.csv:3: values must be finite"),
        ("x,y\n0,0\n1,1\n", r"path\.csv: a polyline needs at least 3"),
    ],
)
def test_load_csv_errors_name_file_and_line(tmp_path: Path, text: str, match: str) -> None:
    p = tmp_path / "path.csv"
    p.write_text(text)
    with pytest.raises(ConfigError, match=match):
        load_csv(p)


def test_load_csv_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        load_csv(tmp_path / "nope.csv")


def test_make(tmp_path: Path) -> None:
    c = make("circle", 0.5, (1.25, 1.0))
    assert c == Circle((1.25, 1.0), 0.5)
    sq = make("square", 0.5, (1.25, 1.0))
    assert isinstance(sq, Polyline)
    assert sq.length == pytest.approx(4.0)
    p = tmp_path / "tri.csv"
    p.write_text("x,y\n0,0\n1,0\n0,1\n")
    tri = make(str(p), 0.5, (1.25, 1.0))
    assert isinstance(tri, Polyline)
    assert tri.length == pytest.approx(2 + math.sqrt(2))
    with pytest.raises(ConfigError, match="expected circle, square or a CSV file"):
        make("figure-eight", 0.5, (1.25, 1.0))
    with pytest.raises(ConfigError, match="cannot read"):
        make(str(tmp_path / "missing.csv"), 0.5, (0.0, 0.0))


class _Ellipse(Trajectory):
    """An ellipse (not exactly arc-length parametrised), for the generic bounds path."""

    @property
    def length(self) -> float:
        return 2 * math.pi

    def sample(self, s: float) -> tuple[np.ndarray, np.ndarray]:
        return np.array([2.0 * math.cos(s), math.sin(s)]), np.array([0.0, 1.0])


def test_bounds() -> None:
    assert bounds(Circle((1.25, 1.0), 0.5)) == pytest.approx((0.75, 0.5, 1.75, 1.5))
    assert bounds(square((1.0, 2.0), 0.5)) == pytest.approx((0.5, 1.5, 1.5, 2.5))
    assert bounds(Polyline([(0, 0), (3, -1), (1, 2)])) == pytest.approx((0, -1, 3, 2))
    assert bounds(_Ellipse()) == pytest.approx((-2.0, -1.0, 2.0, 1.0), abs=1e-5)


# ---------------------------------------------------------------------------------------------
# PolylineBatch: the vectorised twin of Polyline.sample
# ---------------------------------------------------------------------------------------------


def _random_polygon(rng: np.random.Generator) -> np.ndarray:
    """A random star-shaped polygon of 3..9 vertices [m] (either direction)."""
    n = int(rng.integers(3, 10))
    angles = np.sort(rng.uniform(0.0, 2 * math.pi, n)) * rng.choice([-1.0, 1.0])
    radii = rng.uniform(0.2, 1.0, n)
    centre = rng.uniform(-1.0, 1.0, 2)
    return centre + radii[:, None] * np.stack([np.cos(angles), np.sin(angles)], axis=1)


@pytest.mark.parametrize("seed", range(8))
def test_polyline_batch_equals_polyline_row_by_row(seed: int) -> None:
    rng = np.random.default_rng(seed)
    pts = _random_polygon(rng)
    scalar, batch = Polyline(pts), PolylineBatch(pts)
    assert batch.length == pytest.approx(scalar.length, rel=1e-12)
    np.testing.assert_array_equal(batch.points, scalar.points)
    # Arc lengths over several laps, backwards too.
    s = rng.uniform(-2.0, 3.0, 300) * scalar.length
    pos, tangent = batch.sample(s)
    assert pos.shape == tangent.shape == (len(s), 2)
    for i, si in enumerate(s):
        p, t = scalar.sample(float(si))
        np.testing.assert_allclose(pos[i], p, rtol=0, atol=1e-12)
        np.testing.assert_allclose(tangent[i], t, rtol=0, atol=1e-12)
    # At the vertices the points agree; the tangent is that of one of the two segments there.
    vertex_s = np.r_[0.0, np.cumsum([np.linalg.norm(b - a) for a, b in _pairs(pts)])]
    pos, tangent = batch.sample(vertex_s)
    dirs = [(b - a) / np.linalg.norm(b - a) for a, b in _pairs(pts)]
    for i, si in enumerate(vertex_s):
        np.testing.assert_allclose(pos[i], scalar.sample(float(si))[0], rtol=0, atol=1e-12)
        assert min(np.abs(tangent[i] - d).max() for d in dirs) < 1e-12


def _pairs(pts: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    return [(pts[i], pts[(i + 1) % len(pts)]) for i in range(len(pts))]


def test_polyline_batch_validates_like_polyline() -> None:
    with pytest.raises(ConfigError):
        PolylineBatch([(0.0, 0.0), (1.0, 0.0)])
    with pytest.raises(ConfigError):
        PolylineBatch([(0.0, 0.0), (1.0, math.nan), (1.0, 1.0)])
    # Repeated vertices are dropped as Polyline drops them.
    pts = [(0.0, 0.0), (1.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 0.0)]
    np.testing.assert_array_equal(PolylineBatch(pts).points, Polyline(pts).points)
    assert PolylineBatch(pts).length == pytest.approx(2 + math.sqrt(2))
