"""Tests of swarm.control.pid: each term, saturation, anti-windup, closed loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm.control.pid import PID, PIDGains, PIDState, pid_step
from swarm.trajectory import Circle


def test_pure_proportional() -> None:
    gains = PIDGains(kp=2.0)
    u, state = pid_step(PIDState(), np.array([0.1, -0.05]), 0.05, gains)
    assert u == pytest.approx([0.2, -0.1])
    u, _ = pid_step(state, np.array([0.1, -0.05]), 0.05, gains)
    assert u == pytest.approx([0.2, -0.1])  # constant error: no derivative, no integral


def test_integral_accumulates() -> None:
    gains = PIDGains(kp=0.0, ki=0.5)
    state = PIDState()
    e = np.array([0.2, -0.1])
    for k in range(1, 11):
        u, state = pid_step(state, e, 0.1, gains)
        assert state.integral == pytest.approx(e * 0.1 * k)
        assert u == pytest.approx(0.5 * e * 0.1 * k)


def test_integral_is_clamped_per_component() -> None:
    gains = PIDGains(kp=0.0, ki=1.0, integral_limit=0.05)
    state = PIDState()
    for _ in range(100):
        u, state = pid_step(state, np.array([1.0, -0.003]), 0.1, gains)
    assert state.integral[0] == pytest.approx(0.05)  # clamped
    assert state.integral[1] == pytest.approx(-0.03)  # 100 * -0.0003, not clamped
    assert u == pytest.approx([0.05, -0.03])


def test_output_saturates_keeping_direction() -> None:
    gains = PIDGains(kp=1.0, max_output=0.3)
    u, _ = pid_step(PIDState(), np.array([3.0, 4.0]), 0.05, gains)
    assert np.linalg.norm(u) == pytest.approx(0.3)
    assert u == pytest.approx([0.18, 0.24])
    u, _ = pid_step(PIDState(), np.array([0.1, 0.1]), 0.05, gains)
    assert u == pytest.approx([0.1, 0.1])  # under the limit: untouched


def test_anti_windup_holds_integral_while_saturated() -> None:
    gains = PIDGains(kp=1.0, ki=1.0, max_output=0.3)
    state = PIDState()
    e = np.array([1.0, 0.0])  # kp * e alone saturates
    for _ in range(200):
        u, state = pid_step(state, e, 0.05, gains)
        assert np.linalg.norm(u) == pytest.approx(0.3)
    assert state.integral == pytest.approx([0.0, 0.0])
    # Once the error is small the command leaves saturation at once (no wound-up integral).
    u, state = pid_step(state, np.array([0.1, 0.0]), 0.05, gains)
    assert u == pytest.approx([0.1 + 0.1 * 0.05, 0.0])


def test_windup_without_limit_for_comparison() -> None:
    """The same run without a saturation limit integrates: the hold above is the limit's doing."""
    gains = PIDGains(kp=1.0, ki=1.0)
    state = PIDState()
    for _ in range(200):
        _, state = pid_step(state, np.array([1.0, 0.0]), 0.05, gains)
    assert state.integral == pytest.approx([10.0, 0.0])


def test_saturated_integral_may_unwind() -> None:
    gains = PIDGains(kp=1.0, ki=1.0, max_output=0.3)
    state = PIDState(integral=np.array([0.5, 0.0]))
    # Saturated along +x by the wound-up integral while the error has turned negative:
    # integrating reduces the output, so it goes on (0.5 - 0.1 * 0.1).
    u, state = pid_step(state, np.array([-0.1, 0.0]), 0.1, gains)
    assert u == pytest.approx([0.3, 0.0])
    assert state.integral == pytest.approx([0.49, 0.0])
    # Saturated along -x by the error, a step that would push further into -x is held.
    state = PIDState(integral=np.array([0.5, 0.0]))
    _, state = pid_step(state, np.array([-1.0, 0.0]), 0.1, gains)
    assert state.integral == pytest.approx([0.5, 0.0])


def test_derivative_zero_on_first_step_then_difference_quotient() -> None:
    gains = PIDGains(kp=0.0, kd=0.5)
    u, state = pid_step(PIDState(), np.array([1.0, 2.0]), 0.1, gains)
    assert u == pytest.approx([0.0, 0.0])
    u, state = pid_step(state, np.array([1.2, 1.9]), 0.1, gains)
    assert u == pytest.approx([0.5 * 2.0, 0.5 * -1.0])
    assert state.previous_error == pytest.approx([1.2, 1.9])


def test_feedforward_passes_through_and_is_saturated() -> None:
    gains = PIDGains(kp=1.0, ki=0.2, kd=0.1, max_output=1.0)
    u, _ = pid_step(PIDState(), np.zeros(2), 0.05, gains, feedforward=np.array([0.08, -0.03]))
    assert u == pytest.approx([0.08, -0.03])
    u, _ = pid_step(PIDState(), np.array([0.1, 0.0]), 0.05, gains, np.array([0.0, 0.2]))
    assert u == pytest.approx([0.1 + 0.2 * 0.005, 0.2])
    u, _ = pid_step(PIDState(), np.zeros(2), 0.05, gains, feedforward=np.array([3.0, 4.0]))
    assert u == pytest.approx([0.6, 0.8])


def test_state_is_immutable_and_inputs_not_aliased() -> None:
    e = np.array([0.1, 0.2])
    _, state = pid_step(PIDState(), e, 0.1, PIDGains(kp=1.0, ki=1.0))
    e[0] = 99.0
    assert state.previous_error == pytest.approx([0.1, 0.2])
    with pytest.raises(ValueError):
        state.integral[0] = 1.0


@pytest.mark.parametrize("dt", [0.0, -0.1, math.nan])
def test_bad_dt_raises(dt: float) -> None:
    with pytest.raises(ValueError, match="dt"):
        pid_step(PIDState(), np.zeros(2), dt, PIDGains(kp=1.0))


def test_bad_inputs_raise() -> None:
    with pytest.raises(ValueError, match="shape"):
        pid_step(PIDState(), np.zeros(3), 0.1, PIDGains(kp=1.0))
    with pytest.raises(ValueError, match="finite"):
        pid_step(PIDState(), np.array([math.nan, 0.0]), 0.1, PIDGains(kp=1.0))
    with pytest.raises(ValueError, match="kp"):
        PIDGains(kp=-1.0)
    with pytest.raises(ValueError, match="max_output"):
        PIDGains(kp=1.0, max_output=0.0)


def test_pid_class_wraps_step_and_resets() -> None:
    gains = PIDGains(kp=1.0, ki=2.0, kd=0.5)
    pid = PID(gains)
    state = PIDState()
    errors = [np.array([0.1, 0.0]), np.array([0.05, 0.02]), np.array([-0.01, 0.03])]
    for e in errors:
        expected, state = pid_step(state, e, 0.05, gains)
        assert pid.step(e, 0.05) == pytest.approx(expected)
    pid.reset()
    assert pid.state.integral == pytest.approx([0.0, 0.0])
    assert not pid.state.has_previous
    assert pid.step(errors[0], 0.05) == pytest.approx(
        pid_step(PIDState(), errors[0], 0.05, gains)[0]
    )


def _track(
    gains: PIDGains, reference, use_feedforward: bool, t_end: float, dt: float = 0.05
) -> np.ndarray:
    """Point mass x' = u (Euler) driven by the PID; returns the tracking error norms per step."""
    pid = PID(gains)
    x = np.array([1.25, 0.6])
    errs = []
    for k in range(int(t_end / dt)):
        p_ref, v_ref = reference(k * dt)
        u = pid.step(p_ref - x, dt, v_ref if use_feedforward else None)
        x = x + u * dt
        errs.append(float(np.linalg.norm(reference((k + 1) * dt)[0] - x)))
    return np.array(errs)


LEADER = PIDGains(kp=1.5, ki=0.1, kd=0.05, integral_limit=0.2, max_output=0.3)


def test_closed_loop_converges_on_circle() -> None:
    circle = Circle((1.25, 1.0), 0.5)
    errs = _track(LEADER, lambda t: circle.reference(t, 0.08), True, t_end=60.0)
    assert errs[0] > 0.3  # starts 0.64 m from the reference
    assert errs[-400:].max() < 0.005  # the last 20 s: millimetres


def test_closed_loop_integral_removes_ramp_error() -> None:
    """Without feedforward, P alone lags a moving reference by v / kp; the integral removes it."""
    v = np.array([0.08, 0.0])

    def line(t: float) -> tuple[np.ndarray, np.ndarray]:
        return np.array([0.5, 0.6]) + v * t, v

    p_only = _track(PIDGains(kp=1.5, max_output=0.3), line, False, t_end=120.0)
    pi = _track(PIDGains(kp=1.5, ki=0.1, max_output=0.3), line, False, t_end=120.0)
    assert p_only[-1] == pytest.approx(0.08 / 1.5, rel=0.1)
    assert pi[-1] < 0.002
