"""Tests of swarm.geometry: angles, polar conversion, actions, distances."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm.geometry import (
    HEADINGS,
    N_ACTIONS,
    action_velocity,
    angle_between,
    bearing_distance,
    from_polar,
    pairwise_min_distance,
    wrap_angle,
)


@pytest.mark.parametrize(
    ("a", "expected"),
    [
        (0.0, 0.0),
        (1.0, 1.0),
        (math.pi, -math.pi),
        (-math.pi, -math.pi),
        (1.5 * math.pi, -0.5 * math.pi),
        (-1.5 * math.pi, 0.5 * math.pi),
        (2.0 * math.pi + 0.25, 0.25),
        (-7.0 * math.pi + 0.5, -math.pi + 0.5),
    ],
)
def test_wrap_angle_values(a: float, expected: float) -> None:
    assert wrap_angle(a) == pytest.approx(expected, abs=1e-12)


def test_wrap_angle_range_and_equivalence() -> None:
    rng = np.random.default_rng(0)
    for a in rng.uniform(-50.0, 50.0, 2000):
        w = wrap_angle(float(a))
        assert -math.pi <= w < math.pi
        k = (a - w) / (2 * math.pi)
        assert k == pytest.approx(round(k), abs=1e-9)  # differs by a whole number of turns


def test_wrap_angle_just_below_minus_pi() -> None:
    assert wrap_angle(float(np.nextafter(-math.pi, -4.0))) < math.pi


def test_bearing_distance_known_vectors() -> None:
    assert bearing_distance(1.0, 0.0) == pytest.approx((0.0, 1.0))
    assert bearing_distance(0.0, 2.0) == pytest.approx((math.pi / 2, 2.0))
    assert bearing_distance(-3.0, 0.0) == pytest.approx((-math.pi, 3.0))  # wrapped, not +pi
    assert bearing_distance(-1.0, -1.0) == pytest.approx((-3 * math.pi / 4, math.sqrt(2)))
    assert bearing_distance(3.0, -4.0)[1] == pytest.approx(5.0)


def test_polar_round_trip() -> None:
    rng = np.random.default_rng(1)
    for dx, dy in rng.uniform(-3.0, 3.0, (500, 2)):
        bearing, distance = bearing_distance(float(dx), float(dy))
        assert -math.pi <= bearing < math.pi
        assert from_polar(bearing, distance) == pytest.approx((dx, dy), abs=1e-12)
    for bearing in np.linspace(-math.pi, math.pi, 37, endpoint=False):
        b, d = bearing_distance(*from_polar(float(bearing), 0.7))
        assert d == pytest.approx(0.7)
        assert b == pytest.approx(bearing, abs=1e-12)


def test_action_velocity() -> None:
    s = 0.12
    assert action_velocity(0, s) == pytest.approx((s, 0.0))
    assert action_velocity(2, s) == pytest.approx((0.0, s))
    assert action_velocity(4, s) == pytest.approx((-s, 0.0))
    assert action_velocity(5, s) == pytest.approx((-s / math.sqrt(2), -s / math.sqrt(2)))
    for j in range(N_ACTIONS):
        vx, vy = action_velocity(j, s)
        assert math.hypot(vx, vy) == pytest.approx(s)
        assert bearing_distance(vx, vy)[0] == pytest.approx(wrap_angle(j * math.pi / 4))
    assert HEADINGS.shape == (8, 2)


@pytest.mark.parametrize("action", [-1, 8, 100])
def test_action_velocity_rejects_bad_action(action: int) -> None:
    with pytest.raises(ValueError, match=r"0\.\.7"):
        action_velocity(action, 0.1)


def test_angle_between() -> None:
    x = np.array([1.0, 0.0])
    assert angle_between(x, np.array([0.0, 2.0])) == pytest.approx(math.pi / 2)
    assert angle_between(x, np.array([0.0, -2.0])) == pytest.approx(math.pi / 2)  # unsigned
    assert angle_between(x, np.array([-1.0, 0.0])) == pytest.approx(math.pi)
    assert angle_between(x, np.array([3.0, 3.0])) == pytest.approx(math.pi / 4)
    assert angle_between(x, np.zeros(2)) == pytest.approx(0.0)


def test_angle_between_broadcasts() -> None:
    target = np.array([0.0, 1.0])
    angles = angle_between(HEADINGS, target)
    assert angles.shape == (8,)
    expected = [math.pi / 2, math.pi / 4, 0, math.pi / 4, math.pi / 2, 3 * math.pi / 4, math.pi]
    assert angles[:7] == pytest.approx(expected, abs=1e-12)
    assert angles[7] == pytest.approx(3 * math.pi / 4)
    assert np.all((angles >= 0) & (angles <= math.pi))


def test_pairwise_min_distance() -> None:
    assert pairwise_min_distance(np.zeros((0, 2))) == math.inf
    assert pairwise_min_distance(np.array([[1.0, 1.0]])) == math.inf
    pts = np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 4.5], [-2.0, 0.0]])
    assert pairwise_min_distance(pts) == pytest.approx(0.5)
    assert pairwise_min_distance(pts[[0, 1, 3]]) == pytest.approx(2.0)
    assert pairwise_min_distance(np.array([[1.0, 1.0], [1.0, 1.0]])) == 0.0


def test_angle_between_zero_vector_is_zero_for_every_heading() -> None:
    for h in HEADINGS:
        assert angle_between(np.zeros(2), h) == 0.0
        assert angle_between(h, np.zeros(2)) == 0.0
