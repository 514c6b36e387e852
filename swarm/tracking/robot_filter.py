"""The per-robot Kalman filter in world coordinates (x, y [m], world frame).

One constant-velocity filter (filterpy) per identified robot smooths its camera positions and
predicts it to the publish time, through missing detections for at most ``max_coast`` seconds.
The transition and process noise come from :func:`swarm.tracking.sort.constant_velocity`, rebuilt
from the actual time step.
"""

from __future__ import annotations

import math

import numpy as np
from filterpy.kalman import KalmanFilter

from swarm.config import RobotFilterConfig
from swarm.tracking.sort import constant_velocity


class RobotFilter:
    """Constant-velocity Kalman filter of one robot's position (x, y) [m, world frame].

    The first :meth:`update` initialises the state at the measurement with zero velocity and a
    large velocity variance (``velocity_std``); an update after more than ``max_coast`` without
    one re-initialises it the same way, since the old velocity says nothing any more.
    """

    def __init__(self, cfg: RobotFilterConfig) -> None:
        self.cfg = cfg
        kf = KalmanFilter(dim_x=4, dim_z=2)
        kf.H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
        kf.R = np.eye(2) * cfg.measurement_noise**2
        self._kf = kf
        self._t: float | None = None

    @property
    def last_update(self) -> float | None:
        """Time of the last measurement [s]; None before the first."""
        return self._t

    def coasting(self, t: float) -> float:
        """Time since the last measurement at time ``t`` [s]; ``inf`` before the first."""
        return math.inf if self._t is None else t - self._t

    def update(self, xy: tuple[float, float] | np.ndarray, t: float) -> None:
        """Fuse one position measurement ``xy`` [m, world frame] taken at time ``t`` [s].

        ``t`` must not be earlier than the previous update (ValueError); an equal ``t`` fuses
        the measurement without a prediction.
        """
        z = np.asarray(xy, dtype=np.float64).reshape(-1)
        if z.shape != (2,) or not np.isfinite(z).all():
            raise ValueError(f"xy must be two finite numbers, got {xy!r}")
        if not math.isfinite(t):
            raise ValueError(f"t must be finite, got {t}")
        kf = self._kf
        if self._t is None or t - self._t > self.cfg.max_coast:
            kf.x = np.array([z[0], z[1], 0.0, 0.0])
            pos_var = self.cfg.measurement_noise**2
            vel_var = self.cfg.velocity_std**2
            kf.P = np.diag([pos_var, pos_var, vel_var, vel_var])
            self._t = t
            return
        dt = t - self._t
        if dt < 0:
            raise ValueError(f"measurement older than the last update: {t} < {self._t}")
        if dt > 0:
            f, q = constant_velocity(dt, self.cfg.accel_noise)
            kf.predict(F=f, Q=q)
        kf.update(z)
        self._t = t

    def predict(self, t: float) -> tuple[float, float, float, float] | None:
        """The state (x, y, vx, vy) [m, m/s] extrapolated to time ``t`` [s], or None.

        None before the first update and once ``t`` is more than ``max_coast`` after the last.
        The filter itself is not changed: the prediction is ``F(t - last_update) @ x``.
        """
        if self._t is None or t - self._t > self.cfg.max_coast:
            return None
        x = self._kf.x
        dt = t - self._t
        return (
            float(x[0] + dt * x[2]),
            float(x[1] + dt * x[3]),
            float(x[2]),
            float(x[3]),
        )
