"""Tests of the robots' first-order velocity loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm.sim.dynamics import velocity_loop_step

TAU = 0.15
ACCEL = 1.5


def test_first_order_response_reaches_63_percent_after_tau() -> None:
    # A 0.2 m/s step needs 0.2 / 0.15 = 1.33 m/s^2 < 1.5: the limit never acts.
    dt = 1e-3
    v = np.zeros(2)
    cmd = np.array([0.2, 0.0])
    for _ in range(round(TAU / dt)):
        v = velocity_loop_step(v, cmd, dt, TAU, ACCEL)
    assert v[0] / cmd[0] == pytest.approx(1 - math.exp(-1), abs=2e-3)
    assert v[1] == 0.0


def test_one_step_is_explicit_euler_when_unclipped() -> None:
    v = np.array([0.1, -0.05])
    cmd = np.array([0.2, 0.05])
    out = velocity_loop_step(v, cmd, 0.004, TAU, ACCEL)
    np.testing.assert_allclose(out, v + (cmd - v) / TAU * 0.004)


def test_accel_limit_bounds_the_change_and_keeps_direction() -> None:
    dt = 0.004
    v = np.array([0.1, 0.1])
    cmd = np.array([0.1 + 0.6, 0.1 - 0.8])  # error of norm 1 m/s: 6.7 m/s^2 unclipped
    out = velocity_loop_step(v, cmd, dt, TAU, ACCEL)
    dv = out - v
    assert np.linalg.norm(dv) == pytest.approx(ACCEL * dt)
    np.testing.assert_allclose(dv / np.linalg.norm(dv), [0.6, -0.8])


def test_accel_limited_ramp_is_linear() -> None:
    dt = 0.004
    v = np.zeros(2)
    cmd = np.array([0.0, 1.0])
    for _ in range(50):
        v = velocity_loop_step(v, cmd, dt, TAU, ACCEL)
    assert v[1] == pytest.approx(50 * ACCEL * dt)  # 0.3 m/s, error still > ACCEL * TAU


def test_never_overshoots_and_lands_on_command() -> None:
    cmd = np.array([0.3, -0.2])
    # dt longer than tau: the Euler step would pass the command.
    out = velocity_loop_step(np.zeros(2), cmd, 0.2, TAU, 100.0)
    np.testing.assert_array_equal(out, cmd)
    # Accel-limited with the error smaller than one step's change.
    near = cmd + np.array([1e-4, 0.0])
    np.testing.assert_array_equal(velocity_loop_step(near, cmd, 0.004, 1e-3, ACCEL), cmd)
    # A long run approaches monotonically from below.
    v = np.zeros(2)
    prev = 0.0
    for _ in range(1000):
        v = velocity_loop_step(v, cmd, 0.004, TAU, ACCEL)
        progress = float(np.dot(v, cmd) / np.dot(cmd, cmd))
        assert prev <= progress <= 1.0
        prev = progress


def test_zero_error_is_a_fixed_point() -> None:
    v = np.array([0.25, -0.1])
    np.testing.assert_array_equal(velocity_loop_step(v, v.copy(), 0.004, TAU, ACCEL), v)
    np.testing.assert_array_equal(
        velocity_loop_step(np.zeros(2), np.zeros(2), 0.004, TAU, ACCEL), 0
    )


def test_batched_rows_are_independent() -> None:
    rng = np.random.default_rng(1)
    v = rng.uniform(-1, 1, size=(7, 2))
    cmd = rng.uniform(-1, 1, size=(7, 2))
    cmd[3] = v[3]  # one row already on its command
    out = velocity_loop_step(v, cmd, 0.004, TAU, ACCEL)
    assert out.shape == (7, 2)
    for i in range(7):
        np.testing.assert_array_equal(out[i], velocity_loop_step(v[i], cmd[i], 0.004, TAU, ACCEL))


def test_inputs_are_not_modified() -> None:
    v = np.array([[0.0, 0.0], [0.1, 0.1]])
    cmd = np.array([[1.0, 0.0], [0.1, 0.1]])
    v0, cmd0 = v.copy(), cmd.copy()
    velocity_loop_step(v, cmd, 0.004, TAU, ACCEL)
    np.testing.assert_array_equal(v, v0)
    np.testing.assert_array_equal(cmd, cmd0)


@pytest.mark.parametrize(
    ("v", "cmd"),
    [(np.zeros(3), np.zeros(3)), (np.zeros((2, 2)), np.zeros(2)), (np.zeros((1, 2, 2)),) * 2],
)
def test_bad_shapes_raise(v: np.ndarray, cmd: np.ndarray) -> None:
    with pytest.raises(ValueError):
        velocity_loop_step(v, cmd, 0.004, TAU, ACCEL)


def test_bad_parameters_raise() -> None:
    with pytest.raises(ValueError):
        velocity_loop_step(np.zeros(2), np.ones(2), 0.004, 0.0, ACCEL)
    with pytest.raises(ValueError):
        velocity_loop_step(np.zeros(2), np.ones(2), 0.004, TAU, -1.0)
    with pytest.raises(ValueError):
        velocity_loop_step(np.zeros(2), np.ones(2), -0.004, TAU, ACCEL)
