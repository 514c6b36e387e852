"""Planar geometry in the world frame.

Conventions: x to the right, y up (metres), angles in radians measured counter-clockwise from
+x, bearings wrapped to [-pi, pi). All functions are pure and accept numpy arrays where noted.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

N_ACTIONS = 8
"""Number of discrete headings a follower can choose (j * pi/4, j = 0..7)."""

HEADINGS = np.array(
    [[math.cos(j * math.pi / 4), math.sin(j * math.pi / 4)] for j in range(N_ACTIONS)]
)
"""Unit vectors of the 8 action headings, shape (8, 2), world frame."""

HEADING_VECTORS: tuple[tuple[float, float], ...] = tuple((float(x), float(y)) for x, y in HEADINGS)
""":data:`HEADINGS` as plain floats (the same numbers), for code that runs every tick."""


def as_vector2(value: ArrayLike, name: str) -> NDArray[np.float64]:
    """``value`` as a new float64 array of shape (2,); ValueError naming ``name`` unless finite."""
    v = np.array(value, dtype=np.float64)
    if v.shape != (2,):
        raise ValueError(f"{name}: expected shape (2,), got {v.shape}")
    if not (math.isfinite(v[0]) and math.isfinite(v[1])):  # not np.isfinite: 2 numbers, per tick
        raise ValueError(f"{name}: not finite: {v}")
    return v


def wrap_angle(a: float) -> float:
    """Wrap an angle [rad] to [-pi, pi)."""
    r = (a + math.pi) % (2.0 * math.pi) - math.pi
    # Rounding can land exactly on +pi for inputs just below -pi.
    return -math.pi if r >= math.pi else r


def bearing_distance(dx: float, dy: float) -> tuple[float, float]:
    """Return (bearing [rad, world frame, in [-pi, pi)], distance [m]) of the vector (dx, dy)."""
    return wrap_angle(math.atan2(dy, dx)), math.hypot(dx, dy)


def from_polar(bearing: float, distance: float) -> tuple[float, float]:
    """Inverse of :func:`bearing_distance`: the vector (dx, dy) [m] of a bearing and distance."""
    return distance * math.cos(bearing), distance * math.sin(bearing)


def action_velocity(action: int, speed: float) -> tuple[float, float]:
    """Velocity (vx, vy) [m/s, world frame] of discrete action ``action`` at ``speed`` [m/s]."""
    if not 0 <= action < N_ACTIONS:
        raise ValueError(f"action must be in 0..{N_ACTIONS - 1}, got {action}")
    hx, hy = HEADING_VECTORS[action]
    return hx * speed, hy * speed


def angle_between(u: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float64]:
    """Unsigned angle [rad, in [0, pi]] between vectors u and v, shape (..., 2) each.

    A zero vector has angle 0 to everything.
    """
    cross = u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]
    dot = u[..., 0] * v[..., 0] + u[..., 1] * v[..., 1]
    # + 0.0 turns -0.0 into +0.0: arctan2(0, -0.0) would be pi for a zero vector.
    return np.abs(np.arctan2(cross + 0.0, dot + 0.0))


def pairwise_min_distance(points: NDArray[np.float64]) -> float:
    """Smallest centre-to-centre distance [m] among points of shape (n, 2); inf if n < 2."""
    n = len(points)
    if n < 2:
        return math.inf
    d = np.linalg.norm(points[:, None, :] - points[None, :, :], axis=-1)
    d[np.arange(n), np.arange(n)] = np.inf
    return float(d.min())


MIN_WALL_DISTANCE_M = 1e-3
"""A robot on or beyond a wall is taken to be this far inside it [m] (the tracker's wall
entries, the follower's prediction of them), so that the vector to the wall keeps its
direction: a zero vector would leave the shield no side to back off to."""
