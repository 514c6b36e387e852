"""A follower's estimate of its reference's position and velocity from noisy sense vectors.

The follower senses its reference as a vector ``r(s)`` [m, world frame] at stamps ``s`` [s] and
knows its own modelled displacement ``D(s)`` [m] since its first command
(:class:`~swarm.follower.FirstOrderVelocityModel`), so ``z(s) = r(s) + D(s)`` is the reference's
position in a frame fixed to the ground. :class:`ReferenceKalman` filters ``z`` with a
constant-velocity Kalman filter, one per axis (the axes are independent under isotropic noise):
state ``(position, velocity)``, white acceleration noise of std ``accel_std`` [m/s^2] (the
reference's manoeuvres), measurement noise of std ``noise_std`` [m] (the sensing's). Its
position, less ``D(s)``, is the filtered reference vector; its velocity the reference-velocity
estimate. Plain float arithmetic, no arrays: a follower runs it at every sense message.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

INITIAL_SPEED_STD = 0.2
"""Std of the first velocity estimate [m/s]: a reference moves at most about this fast."""


@dataclass
class _Axis:
    p: float
    v: float
    pp: float
    pv: float
    vv: float


class ReferenceKalman:
    """Constant-velocity Kalman filter of a reference's ground-fixed position (see the module
    docstring).

    Args:
        noise_std: std of one sensed position [m], > 0.
        accel_std: std of the reference's acceleration [m/s^2], > 0.
    """

    def __init__(self, noise_std: float, accel_std: float) -> None:
        for name, v in (("noise_std", noise_std), ("accel_std", accel_std)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be positive, got {v}")
        self.noise_std = noise_std
        self.accel_std = accel_std
        self._axes: tuple[_Axis, _Axis] | None = None
        self._stamp = 0.0

    @property
    def started(self) -> bool:
        """Whether a measurement has been taken since the last :meth:`reset`."""
        return self._axes is not None

    def reset(self) -> None:
        """Forget the estimate (the next measurement starts a new one, at rest)."""
        self._axes = None

    def predict(self, stamp: float) -> tuple[float, float]:
        """The estimated position ``(x, y)`` [m] at ``stamp`` [s], the state unchanged (a
        message that misses the reference); call only when :attr:`started`."""
        if self._axes is None:
            raise RuntimeError("predict() before the first update()")
        h = max(stamp - self._stamp, 0.0)
        ax, ay = self._axes
        return ax.p + h * ax.v, ay.p + h * ay.v

    def update(self, stamp: float, x: float, y: float) -> tuple[float, float, float, float]:
        """Take the ground-fixed position ``(x, y)`` [m] measured at ``stamp`` [s] (increasing);
        return the filtered ``(x, y, vx, vy)`` at ``stamp`` [m, m/s]."""
        r = self.noise_std**2
        if self._axes is None:
            v0 = INITIAL_SPEED_STD**2
            self._axes = (_Axis(x, 0.0, r, 0.0, v0), _Axis(y, 0.0, r, 0.0, v0))
            self._stamp = stamp
            return x, y, 0.0, 0.0
        h = max(stamp - self._stamp, 0.0)
        self._stamp = stamp
        q = self.accel_std**2
        out = []
        for a, z in zip(self._axes, (x, y), strict=True):
            # Predict over h: F = [[1, h], [0, 1]], Q = q [[h^4/4, h^3/2], [h^3/2, h^2]].
            p = a.p + h * a.v
            pp = a.pp + 2.0 * h * a.pv + h * h * a.vv + q * h**4 / 4.0
            pv = a.pv + h * a.vv + q * h**3 / 2.0
            vv = a.vv + q * h * h
            # Update with z = position + noise.
            s = pp + r
            kp, kv = pp / s, pv / s
            e = z - p
            a.p, a.v = p + kp * e, a.v + kv * e
            a.pp, a.pv, a.vv = (1.0 - kp) * pp, (1.0 - kp) * pv, vv - kv * pv
            out.append((a.p, a.v))
        (px, vx), (py, vy) = out
        return px, py, vx, vy
