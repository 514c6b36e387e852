"""The leader's reference path, parametrised by arc length and run at constant speed.

Every trajectory is a closed curve in the world frame (x right, y up, metres). ``sample(s)``
gives the point and unit tangent at arc length ``s`` [m] from the start, wrapping modulo the
length; ``reference(t, speed)`` gives the reference position [m] and velocity [m/s] at time
``t`` [s] for a constant ``speed`` [m/s]. Curves run counter-clockwise where the shape has a
natural direction; a negative speed runs them backwards.
"""

from __future__ import annotations

import csv
import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm.config import ConfigError

_BOUNDS_SAMPLES = 4096


class Trajectory(ABC):
    """A closed path parametrised by arc length [m], world frame."""

    @property
    @abstractmethod
    def length(self) -> float:
        """Total arc length [m] of one lap."""

    @abstractmethod
    def sample(self, s: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(position [m], unit tangent) at arc length ``s`` [m], wrapped modulo :attr:`length`.

        Both arrays have shape (2,), world frame.
        """

    def reference(self, t: float, speed: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(position [m], velocity [m/s]) at ``t`` [s] after the start at ``speed`` [m/s].

        The reference is at arc length ``s = speed * t``; its velocity is ``speed`` times the
        unit tangent there. World frame, shape (2,) each.
        """
        position, tangent = self.sample(speed * t)
        return position, speed * tangent

    def nearest(self, point: Sequence[float], resolution: float = 0.002) -> float:
        """Arc length [m] in ``[0, length)`` of the path's point nearest to ``point`` [m, world
        frame], to within ``resolution`` [m] (a dense search: call it once, not per tick)."""
        n = max(math.ceil(self.length / resolution), 8)
        s = np.arange(n) * (self.length / n)
        pts = np.array([self.sample(float(x))[0] for x in s])
        d = np.hypot(pts[:, 0] - point[0], pts[:, 1] - point[1])
        return float(s[int(np.argmin(d))])


def _finite_point(p: Sequence[float], what: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in p)
    except (TypeError, ValueError):
        raise ConfigError(f"{what} must be a pair of numbers x,y, got {p!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise ConfigError(f"{what} must be finite, got ({x}, {y})")
    return x, y


@dataclass(frozen=True)
class Circle(Trajectory):
    """A circle run counter-clockwise, starting at (cx + r, cy)."""

    center: tuple[float, float]
    """Centre (cx, cy) [m, world frame]."""
    radius: float
    """Radius r [m], positive."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _finite_point(self.center, "circle centre"))
        if not (math.isfinite(self.radius) and self.radius > 0):
            raise ConfigError(f"circle radius must be a positive number [m], got {self.radius}")

    @property
    def length(self) -> float:
        """Circumference 2 pi r [m]."""
        return 2.0 * math.pi * self.radius

    def sample(self, s: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Point and unit tangent at arc length ``s`` [m] (angle s / r from +x, CCW)."""
        theta = (s % self.length) / self.radius
        c, si = math.cos(theta), math.sin(theta)
        cx, cy = self.center
        return (
            np.array([cx + self.radius * c, cy + self.radius * si]),
            np.array([-si, c]),
        )


class Polyline(Trajectory):
    """A closed polyline through ``points`` [m, world frame], closing from the last to the first.

    Repeated consecutive points (and a last point equal to the first) are dropped; at least 3
    distinct points must remain. Points run in the given order; the tangent is constant along
    each segment and jumps at the vertices.
    """

    def __init__(self, points: ArrayLike) -> None:
        try:
            pts = np.array(points, dtype=np.float64)
        except (TypeError, ValueError):
            raise ConfigError("polyline points must be numbers, shape (n, 2)") from None
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise ConfigError(f"polyline points must have shape (n, 2), got {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise ConfigError("polyline points must be finite")
        if len(pts):
            keep = np.ones(len(pts), dtype=bool)
            keep[1:] = np.any(pts[1:] != pts[:-1], axis=1)
            pts = pts[keep]
            while len(pts) > 1 and np.array_equal(pts[-1], pts[0]):
                pts = pts[:-1]
        if len(pts) < 3:
            raise ConfigError(
                f"a polyline needs at least 3 distinct consecutive points, got {len(pts)}"
            )
        seg = np.roll(pts, -1, axis=0) - pts
        seg_len = np.linalg.norm(seg, axis=1)
        if not np.all(seg_len > 0):  # pragma: no cover - duplicates were removed above
            raise ConfigError("polyline has a zero-length segment")
        pts.setflags(write=False)
        self._points = pts
        self._seg = seg
        self._seg_len = seg_len
        self._dirs = seg / seg_len[:, None]
        self._cum = np.concatenate(([0.0], np.cumsum(seg_len)))
        self._length = float(self._cum[-1])

    @property
    def points(self) -> NDArray[np.float64]:
        """The distinct vertices [m, world frame], shape (m, 2), read-only."""
        return self._points

    @property
    def length(self) -> float:
        """Perimeter [m], the closing segment included."""
        return self._length

    def sample(self, s: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Point and unit tangent at arc length ``s`` [m] from the first vertex."""
        s = s % self._length
        if self._length - s <= 1e-12 * self._length:
            s = 0.0  # a whole number of laps, up to rounding: the start, not the last segment
        i = int(np.searchsorted(self._cum, s, side="right")) - 1
        i = min(max(i, 0), len(self._points) - 1)
        frac = (s - self._cum[i]) / self._seg_len[i]
        position = self._points[i] + min(max(frac, 0.0), 1.0) * self._seg[i]
        return position, self._dirs[i].copy()

    def __repr__(self) -> str:
        return f"Polyline({self._points.tolist()!r})"


class PolylineBatch:
    """The vectorised twin of :meth:`Polyline.sample`: a closed polyline sampled at many arc
    lengths at once (the training environment's leaders).

    The same curve as ``Polyline(points)`` (the same checks, the same cleaned vertices, from the
    first vertex, wrapping, the closing segment last). Points and tangents agree with
    :meth:`Polyline.sample` to rounding (the arithmetic differs in the last bits), except that
    at a vertex, up to rounding, the two may take the tangent of different segments there (at
    a whole number of laps :meth:`Polyline.sample` snaps to the start).
    """

    def __init__(self, points: ArrayLike) -> None:
        pts = Polyline(points).points
        self._points = pts
        seg = np.roll(pts, -1, axis=0) - pts
        self._seg_len = np.hypot(seg[:, 0], seg[:, 1])
        self._dirs = seg / np.maximum(self._seg_len, 1e-12)[:, None]
        self._cum = np.concatenate(([0.0], np.cumsum(self._seg_len)))
        self._length = float(self._cum[-1])

    @property
    def points(self) -> NDArray[np.float64]:
        """The distinct vertices [m, world frame], shape (m, 2), read-only."""
        return self._points

    @property
    def length(self) -> float:
        """Perimeter [m], the closing segment included."""
        return self._length

    def sample(self, s: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Points (n, 2) [m] and unit tangents (n, 2) at arc lengths ``s`` (n,) [m] from the
        first vertex, wrapped modulo :attr:`length` (world frame)."""
        u = np.mod(np.asarray(s, dtype=np.float64), self._length)
        last = len(self._points) - 1
        i = np.clip(np.searchsorted(self._cum, u, side="right") - 1, 0, last)
        along = np.clip(u - self._cum[i], 0.0, self._seg_len[i])
        return self._points[i] + along[:, None] * self._dirs[i], self._dirs[i].copy()

    def __repr__(self) -> str:
        return f"PolylineBatch({self._points.tolist()!r})"


def square(center: tuple[float, float], half_side: float) -> Polyline:
    """An axis-aligned square of side 2 h around ``center`` [m, world frame], counter-clockwise.

    It starts at the middle of the right side, (cx + h, cy), like :class:`Circle`; that point is
    the first vertex, followed by the corners (cx+h, cy+h), (cx-h, cy+h), (cx-h, cy-h),
    (cx+h, cy-h). Its length is 8 h.
    """
    cx, cy = _finite_point(center, "square centre")
    h = half_side
    if not (math.isfinite(h) and h > 0):
        raise ConfigError(f"square half side must be a positive number [m], got {h}")
    return Polyline(
        [(cx + h, cy), (cx + h, cy + h), (cx - h, cy + h), (cx - h, cy - h), (cx + h, cy - h)]
    )


def load_csv(path: str | Path) -> Polyline:
    """A closed :class:`Polyline` from a CSV file with header ``x,y`` [m, world frame].

    One waypoint per row; blank lines are skipped. Errors name the file and line.
    """
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ConfigError(f"cannot read {p}: {exc.strerror}") from None
    rows = [(i, row) for i, row in enumerate(csv.reader(text.splitlines()), 1) if row]
    rows = [(i, row) for i, row in rows if any(cell.strip() for cell in row)]
    if not rows:
        raise ConfigError(f"{p}: empty file, expected a header line 'x,y'")
    line, header = rows[0]
    if [cell.strip().lower() for cell in header] != ["x", "y"]:
        raise ConfigError(f"{p}:{line}: expected the header 'x,y', got {','.join(header)!r}")
    points: list[tuple[float, float]] = []
    for line, row in rows[1:]:
        if len(row) != 2:
            raise ConfigError(f"{p}:{line}: expected 2 values x,y, got {len(row)}")
        try:
            x, y = float(row[0]), float(row[1])
        except ValueError:
            raise ConfigError(f"{p}:{line}: not a number in {','.join(row)!r}") from None
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ConfigError(f"{p}:{line}: values must be finite, got {','.join(row)!r}")
        points.append((x, y))
    try:
        return Polyline(points)
    except ConfigError as exc:
        raise ConfigError(f"{p}: {exc}") from None


def make(spec: str, size: float, center: tuple[float, float]) -> Trajectory:
    """A trajectory from its name: ``circle`` (radius ``size``), ``square`` (half side ``size``),
    both around ``center`` [m, world frame], or the path of a CSV file (see :func:`load_csv`),
    whose waypoints are used as they are (``size`` and ``center`` do not apply).
    """
    if spec == "circle":
        return Circle(center, size)
    if spec == "square":
        return square(center, size)
    if spec.lower().endswith(".csv") or Path(spec).is_file():
        return load_csv(spec)
    raise ConfigError(f"unknown trajectory {spec!r}: expected circle, square or a CSV file")


def bounds(traj: Trajectory) -> tuple[float, float, float, float]:
    """Axis-aligned bounding box (xmin, ymin, xmax, ymax) [m, world frame] of a trajectory.

    Exact for :class:`Circle` and :class:`Polyline`; other trajectories are sampled densely.
    """
    if isinstance(traj, Circle):
        (cx, cy), r = traj.center, traj.radius
        return cx - r, cy - r, cx + r, cy + r
    if isinstance(traj, Polyline):
        pts = traj.points
    else:
        s = np.linspace(0.0, traj.length, _BOUNDS_SAMPLES, endpoint=False)
        pts = np.array([traj.sample(float(v))[0] for v in s])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])
