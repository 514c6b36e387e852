"""Tests of the velocity safety filter (the leader's CBF): exact QP solutions by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm.control.safety import filter_velocity


def test_far_bodies_leave_the_command_alone() -> None:
    r = filter_velocity([0.1, 0.0], [[1.0, 0.0]], [0.1], gain=2.0)
    assert not r.active and r.velocity.tolist() == [0.1, 0.0]
    assert r.clearance == pytest.approx(0.9)
    empty = filter_velocity([0.1, 0.2], np.zeros((0, 2)), np.zeros(0), gain=2.0)
    assert not empty.active and empty.clearance == math.inf


def test_approach_speed_is_bounded_by_gain_times_clearance() -> None:
    # Body 0.15 m ahead, safe at 0.1: approach allowed at 2 * 0.05 = 0.1 m/s; the sideways part
    # of the command is kept (the projection onto the constraint's line).
    r = filter_velocity([0.3, 0.05], [[0.15, 0.0]], [0.1], gain=2.0)
    assert r.active
    assert r.velocity == pytest.approx([0.1, 0.05])


def test_inside_the_safe_distance_it_must_back_off() -> None:
    r = filter_velocity([0.0, 0.0], [[0.08, 0.0]], [0.1], gain=2.0)
    assert r.velocity == pytest.approx([-0.04, 0.0])


def test_two_bodies_give_the_corner_of_both_constraints() -> None:
    # Bodies at +x and +y, each at clearance 0.05: both bind, the optimum is their corner.
    r = filter_velocity([0.3, 0.3], [[0.15, 0.0], [0.0, 0.15]], [0.1, 0.1], gain=2.0)
    assert r.velocity == pytest.approx([0.1, 0.1])


def test_squeezed_between_bodies_it_stops() -> None:
    # Inside the safe distance of two opposite bodies: no velocity backs off from both.
    r = filter_velocity([0.1, 0.0], [[0.08, 0.0], [-0.08, 0.0]], [0.1, 0.1], gain=2.0)
    assert r.active and r.velocity.tolist() == [0.0, 0.0]


def test_rejects_bad_arguments() -> None:
    with pytest.raises(ValueError, match="gain"):
        filter_velocity([0, 0], [[1, 0]], [0.1], gain=0.0)
    with pytest.raises(ValueError, match="one row per body"):
        filter_velocity([0, 0], [[1, 0]], [0.1, 0.2], gain=1.0)


vec = st.floats(-0.5, 0.5, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(
    u=st.tuples(vec, vec),
    bodies=st.lists(st.tuples(vec, vec), min_size=1, max_size=5),
    gain=st.floats(0.5, 10.0),
)
def test_the_result_is_feasible_and_no_farther_than_any_feasible_point(
    u: tuple[float, float], bodies: list[tuple[float, float]], gain: float
) -> None:
    r = np.array(bodies)
    safe = np.full(len(r), 0.1)
    out = filter_velocity(u, r, safe, gain)
    d = np.hypot(r[:, 0], r[:, 1])
    keep = d > 1e-9
    n = r[keep] / d[keep, None]
    b = gain * (d[keep] - safe[keep])
    if np.any(out.velocity != 0.0) or np.all(b >= 0):
        assert np.all(n @ out.velocity <= b + 1e-7)  # feasible (zero is the fallback)
    # Optimality: no feasible point on a grid around u is closer than the answer.
    grid = np.stack(np.meshgrid(np.linspace(-1, 1, 41), np.linspace(-1, 1, 41)), -1).reshape(-1, 2)
    feasible = grid[np.all(grid @ n.T <= b + 1e-12, axis=1)]
    if len(feasible) and np.all(n @ out.velocity <= b + 1e-7):
        best = np.min(np.sum((feasible - np.array(u)) ** 2, axis=1))
        assert np.sum((out.velocity - np.array(u)) ** 2) <= best + 1e-9
