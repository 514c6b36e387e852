"""SORT (Simple Online and Realtime Tracking) for point detections, in the pixel frame.

Each track is a constant-velocity Kalman filter (filterpy) on the state (u, v, vu, vv) [px, px/s];
its transition F and process noise Q are rebuilt from the actual time step of every update, with
the discrete white-noise acceleration model (:func:`constant_velocity`). Detections are associated
to the predicted track positions by an optimal assignment on Euclidean distance, gated
(:func:`associate`). Unmatched detections start tentative tracks; a track is confirmed after
``min_hits`` matched frames and deleted after ``max_misses`` consecutive missed frames.

Track ids come from an iterator passed in (default ``itertools.count(1)``): no module-level
counter, so two trackers, or two tests, never share ids.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import KalmanFilter
from scipy.optimize import linear_sum_assignment

from swarm.config import SortConfig


@dataclass(frozen=True)
class Track:
    """A snapshot of one SORT track after an update (pixel frame)."""

    id: int
    """track id, unique within one :class:`Sort`"""
    u: float
    """position, right [px]"""
    v: float
    """position, down [px]"""
    vu: float
    """velocity along u [px/s]"""
    vv: float
    """velocity along v [px/s]"""
    hits: int
    """matched frames since birth (birth included)"""
    misses: int
    """consecutive frames without a match (0 when matched in this update)"""
    confirmed: bool
    """reached ``min_hits`` (stays confirmed)"""
    detection: int | None
    """index of the detection matched in this update; None while coasting"""


def constant_velocity(dt: float, accel_std: float) -> tuple[np.ndarray, np.ndarray]:
    """Transition F and process noise Q of a 2-D constant-velocity model over ``dt`` [s].

    State order (p1, p2, v1, v2). Q is the discrete white-noise acceleration model: per axis,
    ``accel_std**2 * [[dt^4/4, dt^3/2], [dt^3/2, dt^2]]``.
    """
    f = np.eye(4)
    f[0, 2] = f[1, 3] = dt
    q_pp, q_pv, q_vv = dt**4 / 4, dt**3 / 2, dt**2
    q = np.zeros((4, 4))
    q[0, 0] = q[1, 1] = q_pp
    q[0, 2] = q[2, 0] = q[1, 3] = q[3, 1] = q_pv
    q[2, 2] = q[3, 3] = q_vv
    return f, q * accel_std**2


def _points(a: np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.size == 0:
        return arr.reshape(0, 2)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must have shape (N, 2), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite")
    return arr


def associate(
    predicted: np.ndarray, detections: np.ndarray, gate: float
) -> tuple[list[tuple[int, int]], list[int], list[int]]:
    """Match predicted track positions (T, 2) to detections (D, 2), both [px].

    Optimal assignment (Hungarian, ``linear_sum_assignment``) on Euclidean distance, with every
    pair farther than ``gate`` forbidden: among the assignments with the most pairs inside the
    gate, the one with the smallest total distance. Returns ``(matches, unmatched_tracks,
    unmatched_detections)``; matches are ``(track_index, detection_index)`` in track order, the
    unmatched lists ascending.
    """
    if not (math.isfinite(gate) and gate > 0):
        raise ValueError(f"gate must be a positive number, got {gate}")
    p = _points(predicted, "predicted")
    d = _points(detections, "detections")
    n_t, n_d = len(p), len(d)
    if n_t == 0 or n_d == 0:
        return [], list(range(n_t)), list(range(n_d))
    dist = np.linalg.norm(p[:, None, :] - d[None, :, :], axis=2)
    # A forbidden pair costs more than any set of allowed pairs, so the solver first maximises
    # the number of pairs inside the gate, then minimises their total distance.
    forbidden = gate * (min(n_t, n_d) + 1) + 1.0
    cost = np.where(dist <= gate, dist, forbidden)
    rows, cols = linear_sum_assignment(cost)
    matches = [(int(r), int(c)) for r, c in zip(rows, cols, strict=True) if dist[r, c] <= gate]
    matched_t = {r for r, _ in matches}
    matched_d = {c for _, c in matches}
    return (
        matches,
        [i for i in range(n_t) if i not in matched_t],
        [j for j in range(n_d) if j not in matched_d],
    )


class _Live:
    """The mutable state of one track: its filter and counters."""

    def __init__(self, track_id: int, z: np.ndarray, cfg: SortConfig) -> None:
        self.id = track_id
        kf = KalmanFilter(dim_x=4, dim_z=2)
        kf.x = np.array([z[0], z[1], 0.0, 0.0])
        pos_var = cfg.measurement_noise**2
        vel_var = cfg.velocity_std**2
        kf.P = np.diag([pos_var, pos_var, vel_var, vel_var])
        kf.H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
        kf.R = np.eye(2) * pos_var
        self.kf = kf
        self.hits = 1
        self.misses = 0
        self.confirmed = cfg.min_hits <= 1
        self.detection: int | None = None

    def snapshot(self) -> Track:
        x = self.kf.x
        return Track(
            id=self.id,
            u=float(x[0]),
            v=float(x[1]),
            vu=float(x[2]),
            vv=float(x[3]),
            hits=self.hits,
            misses=self.misses,
            confirmed=self.confirmed,
            detection=self.detection,
        )


class Sort:
    """Multi-target tracker of point detections (see the module docstring)."""

    def __init__(self, cfg: SortConfig, ids: Iterator[int] | None = None) -> None:
        self.cfg = cfg
        self._ids = ids if ids is not None else itertools.count(1)
        self._live: list[_Live] = []
        self._tracks: list[Track] = []
        self._t: float | None = None

    @property
    def tracks(self) -> list[Track]:
        """Every live track as of the last :meth:`update`, by ascending id."""
        return list(self._tracks)

    def update(self, centers: np.ndarray, t: float) -> list[Track]:
        """Advance to time ``t`` [s] with this frame's detections ``centers`` (N, 2) [px].

        Predicts every track to ``t``, associates, updates the matched tracks, starts a tentative
        track per unmatched detection and deletes tracks missed ``max_misses`` frames in a row.
        Returns every live track (coasting ones included), by ascending id. ``t`` must not go
        backwards; an equal ``t`` skips the prediction.
        """
        cfg = self.cfg
        z = _points(centers, "centers")
        if not math.isfinite(t):
            raise ValueError(f"t must be finite, got {t}")
        if self._t is not None and t < self._t:
            raise ValueError(f"time went backwards: {t} < {self._t}")
        dt = 0.0 if self._t is None else t - self._t
        self._t = t

        if dt > 0 and self._live:
            f, q = constant_velocity(dt, cfg.accel_noise)
            for live in self._live:
                live.kf.predict(F=f, Q=q)
        predicted = np.array([live.kf.x[:2] for live in self._live]).reshape(-1, 2)
        matches, missed, unmatched = associate(predicted, z, cfg.gate_px)

        for i, j in matches:
            live = self._live[i]
            live.kf.update(z[j])
            live.hits += 1
            live.misses = 0
            live.detection = j
            live.confirmed = live.confirmed or live.hits >= cfg.min_hits
        for i in missed:
            live = self._live[i]
            live.misses += 1
            live.detection = None
        self._live = [live for live in self._live if live.misses < cfg.max_misses]
        for j in unmatched:
            live = _Live(next(self._ids), z[j], cfg)
            live.detection = j
            self._live.append(live)
        self._live.sort(key=lambda live: live.id)
        self._tracks = [live.snapshot() for live in self._live]
        return list(self._tracks)
