"""A safety filter for a continuous velocity command: never drive into a body one can see.

The leader's PID asks for any velocity; the followers choose among 8 headings and have their own
shield (:mod:`swarm.policy.shield`). This filter is the leader's: a control-barrier-function
(CBF) constraint per sensed body, solved exactly as the smallest change of the command.

For a body at vector ``r`` from the robot (distance ``d = |r|``, unit ``n = r / d``) with safe
centre distance ``s`` (:func:`swarm.robot.safe_distances`), the barrier is the clearance
``h = d - s`` and the constraint, with the body taken at rest,

    n . u <= gain * h,

bounds the speed of approach to ``gain`` times the clearance: far away it binds nowhere, at the
safe distance the robot may only slide along or move away, and inside it (``h < 0``) it must move
away at ``gain * |h|``. The filter returns ``argmin |u - u_ref|^2`` over all constraints (a 2-D
quadratic programme, solved by checking the unconstrained point, the projection on every
constraint's line and every pair's intersection); when the constraints contradict each other (a
robot squeezed between bodies) it returns zero velocity.

World frame, metres, m/s. Pure numpy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

FEASIBILITY_TOLERANCE = 1e-9
"""Slack allowed on each constraint when checking a candidate [m/s]."""


@dataclass(frozen=True)
class SafetyFilterResult:
    """The filtered command and what the filter did."""

    velocity: FloatArray
    """The safe command (2,) [m/s, world frame]."""
    active: bool
    """Whether the command was changed (some constraint bound)."""
    clearance: float
    """The smallest clearance ``d - s`` over the bodies considered [m]; inf without bodies."""


def filter_velocity(
    u_ref: ArrayLike,
    bodies: ArrayLike,
    safe: ArrayLike,
    gain: float,
) -> SafetyFilterResult:
    """The velocity closest to ``u_ref`` that keeps every body beyond its safe distance.

    Args:
        u_ref: the requested command (2,) [m/s, world frame].
        bodies: (k, 2) vectors from the robot to each body's centre [m, world frame].
        safe: (k,) safe centre distances [m].
        gain: the barrier's gain [1/s], > 0: the approach speed allowed per metre of clearance.

    Returns:
        The filtered command, whether it changed, and the smallest clearance.

    Raises:
        ValueError: on wrong shapes or a non-positive gain.
    """
    u = np.asarray(u_ref, dtype=np.float64).reshape(2)
    r = np.asarray(bodies, dtype=np.float64).reshape(-1, 2)
    s = np.asarray(safe, dtype=np.float64).reshape(-1)
    if len(s) != len(r):
        raise ValueError(f"bodies {r.shape} and safe {s.shape} must have one row per body")
    if not (math.isfinite(gain) and gain > 0):
        raise ValueError(f"gain must be positive, got {gain}")
    d = np.hypot(r[:, 0], r[:, 1])
    keep = d > 1e-9  # a body at the robot's own centre gives no direction
    r, s, d = r[keep], s[keep], d[keep]
    if len(d) == 0:
        return SafetyFilterResult(u.copy(), False, math.inf)
    n = r / d[:, None]
    b = gain * (d - s)
    clearance = float((d - s).min())
    if np.all(n @ u <= b + FEASIBILITY_TOLERANCE):
        return SafetyFilterResult(u.copy(), False, clearance)
    best: FloatArray | None = None
    best_cost = math.inf
    for candidate in _candidates(u, n, b):
        if np.all(n @ candidate <= b + FEASIBILITY_TOLERANCE):
            cost = float(np.sum((candidate - u) ** 2))
            if cost < best_cost:
                best, best_cost = candidate, cost
    if best is None:
        return SafetyFilterResult(np.zeros(2), True, clearance)
    return SafetyFilterResult(best, True, clearance)


def _candidates(u: FloatArray, n: FloatArray, b: FloatArray) -> list[FloatArray]:
    """The points where the 2-D QP's optimum can lie: projections on each line n_i . x = b_i
    and the intersections of every pair of lines."""
    out = [u - (float(n[i] @ u) - b[i]) * n[i] for i in range(len(b))]
    for i in range(len(b)):
        for j in range(i + 1, len(b)):
            a = np.stack([n[i], n[j]])
            det = a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]
            if abs(det) > 1e-12:
                out.append(np.linalg.solve(a, np.array([b[i], b[j]])))
    return out
