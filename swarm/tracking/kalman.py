"""Constant-velocity Kalman filters of 2-D points, many at once.

The state of filter ``i`` is ``x[i] = (p1, p2, v1, v2)`` with covariance ``P[i]`` (4 x 4); the
measurement is the position ``(p1, p2)`` with noise variance ``r_var`` on each axis. The frame and
units are the caller's: pixels for SORT (:mod:`swarm.tracking.sort`), metres in the world frame
for the robot filters (:mod:`swarm.tracking.robot_filter`).

The equations are filterpy's ``KalmanFilter.predict`` and ``KalmanFilter.update`` (Joseph-form
covariance update), written for a stack of filters so that one frame costs a few numpy calls
whatever the number of tracks; ``tests/tracking/test_kalman.py`` checks them against filterpy
step by step. The 2 x 2 innovation covariance is inverted in closed form.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

_H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])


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


def initial_state(
    z: NDArray[np.float64], pos_var: float, vel_var: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """States (N, 4) at the positions ``z`` (N, 2) with zero velocity, and their covariances
    (N, 4, 4): ``diag(pos_var, pos_var, vel_var, vel_var)``."""
    n = len(z)
    x = np.zeros((n, 4))
    x[:, :2] = z
    p = np.zeros((n, 4, 4))
    p[:, 0, 0] = p[:, 1, 1] = pos_var
    p[:, 2, 2] = p[:, 3, 3] = vel_var
    return x, p


def predict(
    x: NDArray[np.float64],
    p: NDArray[np.float64],
    dt: float | NDArray[np.float64],
    accel_std: float,
) -> None:
    """Advance the states ``x`` (N, 4) and covariances ``p`` (N, 4, 4) in place by ``dt`` [s]
    (one time step for all, or one per filter, shape (N,)): ``x = F x``, ``P = F P F' + Q``."""
    if len(x) == 0:
        return
    dt_arr = np.broadcast_to(np.asarray(dt, dtype=np.float64), (len(x),))
    f = np.broadcast_to(np.eye(4), (len(x), 4, 4)).copy()
    f[:, 0, 2] = f[:, 1, 3] = dt_arr
    a2 = accel_std**2
    q = np.zeros((len(x), 4, 4))
    q[:, 0, 0] = q[:, 1, 1] = a2 * dt_arr**4 / 4
    q[:, 0, 2] = q[:, 2, 0] = q[:, 1, 3] = q[:, 3, 1] = a2 * dt_arr**3 / 2
    q[:, 2, 2] = q[:, 3, 3] = a2 * dt_arr**2
    x[:] = np.einsum("nij,nj->ni", f, x)
    p[:] = f @ p @ f.transpose(0, 2, 1) + q


def update(
    x: NDArray[np.float64],
    p: NDArray[np.float64],
    z: NDArray[np.float64],
    r_var: float,
) -> None:
    """Fuse the position measurements ``z`` (N, 2) into ``x`` (N, 4) and ``p`` (N, 4, 4) in
    place: gain ``K = P H' S^-1`` with ``S = H P H' + R``, ``x += K (z - H x)``, and the Joseph
    form ``P = (I - K H) P (I - K H)' + K R K'``."""
    if len(x) == 0:
        return
    s = p[:, :2, :2] + np.eye(2) * r_var
    det = s[:, 0, 0] * s[:, 1, 1] - s[:, 0, 1] * s[:, 1, 0]
    s_inv = np.empty_like(s)
    s_inv[:, 0, 0] = s[:, 1, 1] / det
    s_inv[:, 1, 1] = s[:, 0, 0] / det
    s_inv[:, 0, 1] = -s[:, 0, 1] / det
    s_inv[:, 1, 0] = -s[:, 1, 0] / det
    k = p[:, :, :2] @ s_inv  # P H' S^-1: H picks the first two columns
    x += np.einsum("nij,nj->ni", k, z - x[:, :2])
    i_kh = np.broadcast_to(np.eye(4), p.shape) - k @ _H
    p[:] = i_kh @ p @ i_kh.transpose(0, 2, 1) + r_var * (k @ k.transpose(0, 2, 1))
