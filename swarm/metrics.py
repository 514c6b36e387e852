"""Run metrics from a ground-truth recording: formation error, reach times, separation.

All functions are pure. A :class:`Recording` is the ground truth of every robot on the
simulator's time axis (one row per truth tick); the formation error of a follower is the
distance from its true position to its target point (true position of its reference robot plus
its offset), in metres.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm.formations import Formation


@dataclass(frozen=True)
class Recording:
    """Ground truth on the simulator's clock.

    ``times`` (T,) [s, simulation time]; ``positions`` (T, R, 2) [m, world frame], NaN where a
    robot's truth is missing at a tick; ``robots`` the R ids in column order.
    """

    times: NDArray[np.float64]
    positions: NDArray[np.float64]
    robots: tuple[str, ...]

    @staticmethod
    def from_rows(
        rows: Iterable[tuple[float, str, float, float]], robots: Sequence[str]
    ) -> Recording:
        """Build from ``(sim_time, robot, x, y)`` rows in any order (unknown robots ignored)."""
        index = {r: i for i, r in enumerate(robots)}
        by_time: dict[float, NDArray[np.float64]] = {}
        for t, robot, x, y in rows:
            i = index.get(robot)
            if i is None:
                continue
            row = by_time.get(t)
            if row is None:
                row = by_time[t] = np.full((len(robots), 2), np.nan)
            row[i] = (x, y)
        times = np.array(sorted(by_time), dtype=float)
        positions = (
            np.stack([by_time[t] for t in times]) if len(times) else np.zeros((0, len(robots), 2))
        )
        return Recording(times, positions, tuple(robots))

    def track(self, robot: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``robot``'s recorded samples: times (k,) [s] and positions (k, 2) [m, world frame],
        only where it was seen (finite)."""
        p = self.positions[:, self.robots.index(robot)]
        ok = np.all(np.isfinite(p), axis=1)
        return self.times[ok], p[ok]

    def save(self, path: Path) -> None:
        """Write as ``.npz`` (arrays ``times``, ``positions``, ``robots``)."""
        with open(path, "wb") as f:  # a file object: numpy adds no ".npz" to the name
            np.savez_compressed(
                f, times=self.times, positions=self.positions, robots=np.array(self.robots)
            )

    @staticmethod
    def load(path: Path) -> Recording:
        """Read a recording written by :meth:`save`."""
        with np.load(path) as data:
            return Recording(
                data["times"], data["positions"], tuple(str(r) for r in data["robots"])
            )


def follower_errors(rec: Recording, formation: Formation) -> NDArray[np.float64]:
    """Formation error [m] of each follower at each tick, shape (T, F); NaN where unknown."""
    col = {r: i for i, r in enumerate(rec.robots)}
    errors = np.full((len(rec.times), len(formation.ids)), np.nan)
    for j, (fid, ref, off) in enumerate(
        zip(formation.ids, formation.follow, formation.offsets, strict=True)
    ):
        if fid not in col or ref not in col:
            continue
        target = rec.positions[:, col[ref]] + np.asarray(off)
        errors[:, j] = np.linalg.norm(rec.positions[:, col[fid]] - target, axis=-1)
    return errors


def min_separation(rec: Recording) -> float:
    """Smallest centre-to-centre distance [m] between any two robots over the recording."""
    best = math.inf
    n = rec.positions.shape[1]
    for a in range(n):
        for b in range(a + 1, n):
            d = np.linalg.norm(rec.positions[:, a] - rec.positions[:, b], axis=-1)
            d = d[np.isfinite(d)]
            if len(d):
                best = min(best, float(d.min()))
    return best


def _summary(values: NDArray[np.float64]) -> dict[str, float] | None:
    values = values[np.isfinite(values)]
    if not len(values):
        return None
    return {
        "mean": float(values.mean()),
        "p95": float(np.percentile(values, 95)),
        "max": float(values.max()),
    }


def formation_metrics(
    rec: Recording,
    formation: Formation,
    t_start: float,
    reach_tolerance: float = 0.05,
) -> dict[str, Any]:
    """``formation_error_m``, ``per_follower``, ``reach_time_s`` and ``min_separation_m``.

    A follower has reached its target at the first tick after ``t_start`` [s, sim time] where
    its error is below ``reach_tolerance`` [m]; ``reach_time_s`` counts from ``t_start`` (None
    if never). ``formation_error_m`` (mean, p95, max over followers and ticks) covers the ticks
    after every follower has reached (None if one never did); ``per_follower`` covers each
    follower's ticks after its own reach.
    """
    errors = follower_errors(rec, formation)
    after = rec.times >= t_start
    reach: dict[str, float | None] = {}
    per: dict[str, Any] = {}
    for j, fid in enumerate(formation.ids):
        hit = np.nonzero(after & (errors[:, j] < reach_tolerance))[0]
        if len(hit):
            k = int(hit[0])
            reach[fid] = float(rec.times[k] - t_start)
            per[fid] = {"reach_time_s": reach[fid], "error_m": _summary(errors[k:, j])}
        else:
            reach[fid] = None
            per[fid] = {"reach_time_s": None, "error_m": None}
    overall = None
    if formation.ids and all(v is not None for v in reach.values()):
        t_all = t_start + max(v for v in reach.values() if v is not None)
        overall = _summary(errors[rec.times >= t_all].ravel())
    separation = min_separation(rec)
    return {
        "formation_error_m": overall,
        "per_follower": per,
        "reach_time_s": reach,
        "min_separation_m": separation if math.isfinite(separation) else None,
    }


def latency_summary(samples_ms: Sequence[float]) -> dict[str, float | int | None]:
    """p50 and p99 [ms] of latency samples, with their count."""
    if not samples_ms:
        return {"p50": None, "p99": None, "samples": 0}
    a = np.asarray(samples_ms, dtype=float)
    return {
        "p50": float(np.percentile(a, 50)),
        "p99": float(np.percentile(a, 99)),
        "samples": len(a),
    }


def sum_counter(
    statuses: Mapping[str, Mapping[str, float]], name: str, roles: Sequence[str] | None = None
) -> int:
    """Sum of one counter over processes ``"<role>/<id>"`` (optionally only some roles)."""
    total = 0.0
    for proc, counters in statuses.items():
        if roles is not None and proc.split("/", 1)[0] not in roles:
            continue
        total += counters.get(name, 0.0)
    return int(total)
