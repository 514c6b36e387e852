"""The robots' own dynamics, as pure functions.

A Sphero SPRK+ runs its own velocity loop: it does not jump to a commanded velocity but approaches
it like a first-order system with time constant ``tau`` [s], its acceleration bounded by the motors
(``accel_limit`` [m/s^2]). All velocities are [m/s, world frame].
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


def velocity_loop_step(
    v: ArrayLike, v_cmd: ArrayLike, dt: float, tau: float, accel_limit: float
) -> NDArray[np.float64]:
    """One explicit-Euler step of the robot's first-order velocity loop.

    The acceleration is ``a = (v_cmd - v) / tau`` [m/s^2], its norm clipped to ``accel_limit``
    (the direction kept), and ``v_new = v + a * dt``. A step that would reach or pass ``v_cmd``
    lands on it exactly, so the loop never overshoots.

    Args:
        v: current velocity [m/s, world frame], shape (2,) or (n, 2) (rows independent).
        v_cmd: commanded velocity [m/s, world frame], same shape as ``v``.
        dt: time step [s], >= 0.
        tau: time constant [s], > 0.
        accel_limit: bound on the acceleration's norm [m/s^2], > 0.

    Returns:
        The new velocity [m/s, world frame], a new array of the shape of ``v``.

    Raises:
        ValueError: on mismatched or wrong shapes or non-positive ``tau``/``accel_limit``.
    """
    v_arr = np.asarray(v, dtype=np.float64)
    cmd = np.asarray(v_cmd, dtype=np.float64)
    if v_arr.shape != cmd.shape or v_arr.ndim not in (1, 2) or v_arr.shape[-1] != 2:
        raise ValueError(f"v and v_cmd must both be (2,) or (n, 2); got {v_arr.shape}, {cmd.shape}")
    if not dt >= 0:
        raise ValueError(f"dt must be >= 0, got {dt}")
    if not (tau > 0 and accel_limit > 0):
        raise ValueError(f"tau and accel_limit must be > 0, got {tau}, {accel_limit}")
    err = cmd - v_arr
    a = err / tau
    a_norm = np.linalg.norm(a, axis=-1, keepdims=True)
    clipped = a_norm > accel_limit
    scale = np.where(clipped, accel_limit / np.where(clipped, a_norm, 1.0), 1.0)
    # The step is err * (scale * dt / tau): it reaches v_cmd once that factor is >= 1.
    gain = scale * (dt / tau)
    return np.where(gain >= 1.0, cmd, v_arr + err * gain)
