"""SORT (Simple Online and Realtime Tracking) for point detections, in the pixel frame.

Each track is a constant-velocity Kalman filter on the state (u, v, vu, vv) [px, px/s], all tracks
stepped at once (:mod:`swarm.tracking.kalman`, filterpy's equations); its transition F and process
noise Q are rebuilt from the actual time step of every update, with the discrete white-noise
acceleration model (:func:`~swarm.tracking.kalman.constant_velocity`). Detections are associated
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
from scipy.optimize import linear_sum_assignment

from swarm.config import SortConfig
from swarm.tracking import kalman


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
    predicted: np.ndarray,
    detections: np.ndarray,
    gate: float,
    allowed: np.ndarray | None = None,
) -> tuple[list[tuple[int, int]], list[int], list[int]]:
    """Match predicted track positions (T, 2) to detections (D, 2), both [px].

    Optimal assignment (Hungarian, ``linear_sum_assignment``) on Euclidean distance, with every
    pair farther than ``gate`` forbidden: among the assignments with the most pairs inside the
    gate, the one with the smallest total distance. Returns ``(matches, unmatched_tracks,
    unmatched_detections)``; matches are ``(track_index, detection_index)`` in track order, the
    unmatched lists ascending. ``allowed`` (T, D), when given, forbids the pairs it marks False
    as the gate does.
    """
    if not (math.isfinite(gate) and gate > 0):
        raise ValueError(f"gate must be a positive number, got {gate}")
    p = _points(predicted, "predicted")
    d = _points(detections, "detections")
    n_t, n_d = len(p), len(d)
    if n_t == 0 or n_d == 0:
        return [], list(range(n_t)), list(range(n_d))
    dist = np.linalg.norm(p[:, None, :] - d[None, :, :], axis=2)
    inside = dist <= gate
    if allowed is not None:
        inside &= allowed
    # A forbidden pair costs more than any set of allowed pairs, so the solver first maximises
    # the number of pairs inside the gate, then minimises their total distance.
    forbidden = gate * (min(n_t, n_d) + 1) + 1.0
    cost = np.where(inside, dist, forbidden)
    rows, cols = linear_sum_assignment(cost)
    matches = [(int(r), int(c)) for r, c in zip(rows, cols, strict=True) if inside[r, c]]
    matched_t = {r for r, _ in matches}
    matched_d = {c for _, c in matches}
    return (
        matches,
        [i for i in range(n_t) if i not in matched_t],
        [j for j in range(n_d) if j not in matched_d],
    )


class Sort:
    """Multi-target tracker of point detections (see the module docstring)."""

    def __init__(self, cfg: SortConfig, ids: Iterator[int] | None = None) -> None:
        self.cfg = cfg
        self._ids = ids if ids is not None else itertools.count(1)
        # one row per live track, by ascending id (new ids are larger than every live one)
        self._id: list[int] = []
        self._x = np.zeros((0, 4))
        self._p = np.zeros((0, 4, 4))
        self._hits: list[int] = []
        self._misses: list[int] = []
        self._confirmed: list[bool] = []
        self._area: list[float] = []  # mean blob area of each track's detections [px^2]
        self._tracks: list[Track] = []
        self._t: float | None = None

    @property
    def tracks(self) -> list[Track]:
        """Every live track as of the last :meth:`update`, by ascending id."""
        return list(self._tracks)

    def update(self, centers: np.ndarray, t: float, areas: np.ndarray | None = None) -> list[Track]:
        """Advance to time ``t`` [s] with this frame's detections ``centers`` (N, 2) [px] and
        their blob ``areas`` (N,) [px^2] (not given: no area gate).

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

        if dt > 0:
            kalman.predict(self._x, self._p, dt, cfg.accel_noise)
        area = np.full(len(z), np.nan) if areas is None else np.asarray(areas, dtype=np.float64)
        if area.shape != (len(z),):
            raise ValueError(f"areas must have shape ({len(z)},), got {area.shape}")
        allowed = None
        if cfg.area_ratio > 0 and areas is not None and self._id:
            ratio = area[None, :] / np.array(self._area)[:, None]
            allowed = (ratio <= cfg.area_ratio) & (ratio >= 1 / cfg.area_ratio)
        matches, missed, unmatched = associate(self._x[:, :2], z, cfg.gate_px, allowed)

        detection: list[int | None] = [None] * len(self._id)
        if matches:
            rows = np.array([i for i, _ in matches])
            x, p = self._x[rows], self._p[rows]
            kalman.update(x, p, z[[j for _, j in matches]], cfg.measurement_noise**2)
            self._x[rows], self._p[rows] = x, p
        for i, j in matches:
            self._hits[i] += 1
            self._misses[i] = 0
            detection[i] = j
            if math.isfinite(area[j]):  # a running mean that follows a slow change of size
                self._area[i] = (
                    area[j] if math.isnan(self._area[i]) else (0.8 * self._area[i] + 0.2 * area[j])
                )
            self._confirmed[i] = self._confirmed[i] or self._hits[i] >= cfg.min_hits
        for i in missed:
            self._misses[i] += 1
        keep = [i for i, m in enumerate(self._misses) if m < cfg.max_misses]
        if len(keep) < len(self._id):
            self._x, self._p = self._x[keep], self._p[keep]
            self._id = [self._id[i] for i in keep]
            self._hits = [self._hits[i] for i in keep]
            self._misses = [self._misses[i] for i in keep]
            self._confirmed = [self._confirmed[i] for i in keep]
            self._area = [self._area[i] for i in keep]
            detection = [detection[i] for i in keep]
        if unmatched:
            x, p = kalman.initial_state(z[unmatched], cfg.measurement_noise**2, cfg.velocity_std**2)
            self._x = np.concatenate([self._x, x])
            self._p = np.concatenate([self._p, p])
            for j in unmatched:
                self._id.append(next(self._ids))
                self._hits.append(1)
                self._misses.append(0)
                self._confirmed.append(cfg.min_hits <= 1)
                self._area.append(float(area[j]))
                detection.append(j)
        xs = self._x.tolist()
        self._tracks = [
            Track(
                id=tid,
                u=x[0],
                v=x[1],
                vu=x[2],
                vv=x[3],
                hits=hits,
                misses=misses,
                confirmed=confirmed,
                detection=det,
            )
            for tid, x, hits, misses, confirmed, det in zip(
                self._id, xs, self._hits, self._misses, self._confirmed, detection, strict=True
            )
        ]
        return list(self._tracks)
