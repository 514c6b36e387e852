"""A 2-D vector PID position controller (the leader's), as a pure step function.

The error is a position error e = reference - position [m, world frame], the output a velocity
command u [m/s, world frame]:

    u = feedforward + kp * e + ki * integral(e dt) + kd * de/dt,

saturated to |u| <= max_output (vector norm, direction kept). Anti-windup: each component of the
integral is clamped to +-integral_limit [m*s], and while the output is saturated the integral is
held wherever integrating would push the output further into saturation (conditional
integration); it may still unwind.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm.geometry import as_vector2

Vector = NDArray[np.float64]


def _frozen(v: Vector) -> Vector:
    v.setflags(write=False)
    return v


@dataclass(frozen=True)
class PIDGains:
    """Gains and limits of :func:`pid_step`."""

    kp: float
    """Proportional gain [1/s]: m/s of command per m of error."""
    ki: float = 0.0
    """Integral gain [1/s^2]: m/s of command per m*s of integrated error."""
    kd: float = 0.0
    """Derivative gain [-]: m/s of command per m/s of error rate."""
    integral_limit: float = math.inf
    """Clamp of each component of the integrated error [m*s], positive (inf: no clamp)."""
    max_output: float = math.inf
    """Limit on the norm of the command [m/s], positive (inf: no limit)."""

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"PID gain {name} must be finite and >= 0, got {value}")
        for name in ("integral_limit", "max_output"):
            value = getattr(self, name)
            if math.isnan(value) or value <= 0:
                raise ValueError(f"PID {name} must be positive (inf for none), got {value}")


@dataclass(frozen=True, eq=False)
class PIDState:
    """Memory of the controller between steps; arrays are read-only copies."""

    integral: Vector = field(default_factory=lambda: np.zeros(2))
    """Integrated error [m*s, world frame], shape (2,)."""
    previous_error: Vector = field(default_factory=lambda: np.zeros(2))
    """Error of the last step [m, world frame], shape (2,)."""
    has_previous: bool = False
    """Whether ``previous_error`` holds a real error (False before the first step)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "integral", _frozen(as_vector2(self.integral, "integral")))
        object.__setattr__(
            self, "previous_error", _frozen(as_vector2(self.previous_error, "previous_error"))
        )


def _saturate(u: Vector, limit: float) -> Vector:
    norm = float(np.linalg.norm(u))
    return u * (limit / norm) if norm > limit else u


def pid_step(
    state: PIDState,
    error: ArrayLike,
    dt: float,
    gains: PIDGains,
    feedforward: ArrayLike | None = None,
) -> tuple[Vector, PIDState]:
    """One controller step: (command [m/s, world frame], next state).

    ``error`` is reference - position [m, world frame], shape (2,); ``dt`` [s] the time since
    the previous step, > 0; ``feedforward`` a velocity [m/s] added before saturation (e.g. the
    reference's velocity). The derivative term is zero on the first step after a reset.
    """
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive number of seconds, got {dt}")
    e = as_vector2(error, "error")
    ff = np.zeros(2) if feedforward is None else as_vector2(feedforward, "feedforward")
    derivative = (e - state.previous_error) / dt if state.has_previous else np.zeros(2)
    base = ff + gains.kp * e + gains.kd * derivative

    lim = gains.integral_limit
    integral = np.clip(state.integral + e * dt, -lim, lim)
    trial = base + gains.ki * integral
    if float(np.linalg.norm(trial)) > gains.max_output:
        # Saturated: keep each component whose integration would push along the output.
        growing = (integral - state.integral) * trial > 0
        integral = np.where(growing, state.integral, integral)

    u = _saturate(base + gains.ki * integral, gains.max_output)
    return u, PIDState(integral=integral, previous_error=e, has_previous=True)


class PID:
    """Stateful convenience wrapper of :func:`pid_step`."""

    def __init__(self, gains: PIDGains) -> None:
        self.gains = gains
        self.state = PIDState()

    def reset(self) -> None:
        """Forget the integral and the previous error."""
        self.state = PIDState()

    def step(self, error: ArrayLike, dt: float, feedforward: ArrayLike | None = None) -> Vector:
        """Command [m/s, world frame] for position ``error`` [m] after ``dt`` [s]."""
        u, self.state = pid_step(self.state, error, dt, self.gains, feedforward)
        return u
