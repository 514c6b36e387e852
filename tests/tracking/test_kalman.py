"""Tests of swarm.tracking.kalman: the stacked constant-velocity filters against filterpy."""

from __future__ import annotations

import numpy as np
from filterpy.kalman import KalmanFilter

from swarm.tracking import kalman


def _filterpy(z0: np.ndarray, pos_var: float, vel_var: float, r_var: float) -> KalmanFilter:
    kf = KalmanFilter(dim_x=4, dim_z=2)
    kf.x = np.array([z0[0], z0[1], 0.0, 0.0])
    kf.P = np.diag([pos_var, pos_var, vel_var, vel_var])
    kf.H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
    kf.R = np.eye(2) * r_var
    return kf


def test_a_stack_of_filters_steps_as_filterpy_does() -> None:
    rng = np.random.default_rng(4)
    n, accel, pos_var, vel_var, r_var = 7, 300.0, 2.0, 400.0**2, 1.5
    z0 = rng.uniform(0, 1000, (n, 2))
    x, p = kalman.initial_state(z0, pos_var, vel_var)
    reference = [_filterpy(z, pos_var, vel_var, r_var) for z in z0]
    for _ in range(40):
        dt = rng.uniform(0.01, 0.1, n)  # one time step per filter
        z = x[:, :2] + rng.normal(0, 5, (n, 2))
        kalman.predict(x, p, dt, accel)
        some = rng.random(n) < 0.7  # some filters miss the measurement
        xs, ps = x[some], p[some]
        kalman.update(xs, ps, z[some], r_var)
        x[some], p[some] = xs, ps
        for i, kf in enumerate(reference):
            f, q = kalman.constant_velocity(float(dt[i]), accel)
            kf.predict(F=f, Q=q)
            if some[i]:
                kf.update(z[i])
    np.testing.assert_allclose(x, [kf.x for kf in reference], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(p, [kf.P for kf in reference], rtol=1e-9, atol=1e-9)


def test_one_time_step_for_all_and_empty_stacks() -> None:
    x, p = kalman.initial_state(np.array([[1.0, 2.0], [3.0, 4.0]]), 1.0, 100.0)
    x[:, 2:] = [[10.0, 0.0], [0.0, -10.0]]
    kalman.predict(x, p, 0.5, 1.0)
    np.testing.assert_allclose(x[:, :2], [[6.0, 2.0], [3.0, -1.0]])
    f, q = kalman.constant_velocity(0.5, 1.0)
    np.testing.assert_allclose(p[0], f @ np.diag([1.0, 1.0, 100.0, 100.0]) @ f.T + q)
    empty_x, empty_p = kalman.initial_state(np.zeros((0, 2)), 1.0, 1.0)
    kalman.predict(empty_x, empty_p, 0.1, 1.0)
    kalman.update(empty_x, empty_p, np.zeros((0, 2)), 1.0)
    assert empty_x.shape == (0, 4) and empty_p.shape == (0, 4, 4)
