"""The per-robot Kalman filters in world coordinates (x, y [m], world frame).

One constant-velocity filter per identified robot smooths its camera positions and predicts it to
the publish time, through missing detections for at most ``max_coast`` seconds.
:class:`RobotFilterBank` holds every robot's filter as one stack (:mod:`swarm.tracking.kalman`,
filterpy's equations), so that a frame costs a few numpy calls whatever the number of robots;
:class:`RobotFilter` is the same for one robot. The transition and process noise are rebuilt from
each filter's actual time step.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from swarm.config import RobotFilterConfig
from swarm.tracking import kalman

State = tuple[float, float, float, float]
"""(x, y, vx, vy) [m, m/s, world frame]."""


class RobotFilterBank:
    """Constant-velocity Kalman filters of several robots' positions (x, y) [m, world frame].

    A robot's first update initialises its state at the measurement with zero velocity and a
    large velocity variance (``velocity_std``); an update after more than ``max_coast`` without
    one re-initialises it the same way, since the old velocity says nothing any more.
    """

    def __init__(self, robots: Sequence[str], cfg: RobotFilterConfig) -> None:
        if len(set(robots)) != len(robots):
            raise ValueError(f"robots has duplicate ids: {','.join(robots)}")
        self.cfg = cfg
        self.robots = tuple(robots)
        self._row = {r: i for i, r in enumerate(self.robots)}
        self._x = np.zeros((len(robots), 4))
        self._p = np.zeros((len(robots), 4, 4))
        self._t = np.full(len(robots), math.nan)  # last update [s]; nan: never

    def last_update(self, robot: str) -> float | None:
        """Time of ``robot``'s last measurement [s]; None before the first."""
        t = float(self._t[self._row[robot]])
        return None if math.isnan(t) else t

    def update(self, robots: Sequence[str], xy: ArrayLike, t: float) -> None:
        """Fuse one position measurement per robot, ``xy`` (M, 2) [m, world frame], all taken at
        time ``t`` [s].

        ``t`` must not be earlier than any of these robots' previous update (ValueError, nothing
        changed); an equal ``t`` fuses the measurement without a prediction.
        """
        z = np.asarray(xy, dtype=np.float64)
        if z.shape != (len(robots), 2) or not np.isfinite(z).all():
            raise ValueError(f"xy must be two finite numbers per robot, got {xy!r}")
        if not math.isfinite(t):
            raise ValueError(f"t must be finite, got {t}")
        if not robots:
            return
        rows = np.array([self._row[r] for r in robots])
        since = t - self._t[rows]  # nan for a robot never updated
        if (since < 0).any():
            older = float(self._t[rows][since < 0].max())
            raise ValueError(f"measurement older than the last update: {t} < {older}")
        fresh = ~(since <= self.cfg.max_coast)  # never updated, or lost for too long
        if fresh.any():
            x, p = kalman.initial_state(
                z[fresh], self.cfg.measurement_noise**2, self.cfg.velocity_std**2
            )
            self._x[rows[fresh]], self._p[rows[fresh]] = x, p
        kept = ~fresh
        if kept.any():
            r = rows[kept]
            x, p = self._x[r], self._p[r]
            kalman.predict(x, p, since[kept], self.cfg.accel_noise)
            kalman.update(x, p, z[kept], self.cfg.measurement_noise**2)
            self._x[r], self._p[r] = x, p
        self._t[rows] = t

    def predict(self, t: float) -> dict[str, State]:
        """Every robot's state extrapolated to time ``t`` [s], leaving out robots never updated
        and those more than ``max_coast`` past their last update. The filters are not changed:
        the prediction is ``F(t - last_update) @ x``."""
        dt = t - self._t
        live = np.flatnonzero(dt <= self.cfg.max_coast)
        if len(live) == 0:
            return {}
        x = self._x[live]
        pos = x[:, :2] + dt[live, None] * x[:, 2:]
        return {
            self.robots[i]: (px, py, vx, vy)
            for i, (px, py), (vx, vy) in zip(
                live.tolist(), pos.tolist(), x[:, 2:].tolist(), strict=True
            )
        }


class RobotFilter:
    """The filter of one robot: a :class:`RobotFilterBank` of one."""

    def __init__(self, cfg: RobotFilterConfig) -> None:
        self.cfg = cfg
        self._bank = RobotFilterBank(("robot",), cfg)

    @property
    def last_update(self) -> float | None:
        """Time of the last measurement [s]; None before the first."""
        return self._bank.last_update("robot")

    def coasting(self, t: float) -> float:
        """Time since the last measurement at time ``t`` [s]; ``inf`` before the first."""
        last = self.last_update
        return math.inf if last is None else t - last

    def update(self, xy: tuple[float, float] | np.ndarray, t: float) -> None:
        """Fuse one position measurement ``xy`` [m, world frame] taken at time ``t`` [s].

        ``t`` must not be earlier than the previous update (ValueError); an equal ``t`` fuses
        the measurement without a prediction.
        """
        z = np.asarray(xy, dtype=np.float64)
        if z.shape != (2,):
            raise ValueError(f"xy must be two finite numbers, got {xy!r}")
        self._bank.update(("robot",), z.reshape(1, 2), t)

    def predict(self, t: float) -> State | None:
        """The state (x, y, vx, vy) [m, m/s] extrapolated to time ``t`` [s], or None before
        the first update and once ``t`` is more than ``max_coast`` after the last."""
        return self._bank.predict(t).get("robot")
