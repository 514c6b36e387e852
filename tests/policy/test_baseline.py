"""Tests of the classical baseline policy: prediction, safety filter, reaching and keeping."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm.geometry import HEADINGS
from swarm.policy.base import Observation, build_observation
from swarm.policy.baseline import (
    BaselineParams,
    BaselinePolicy,
    intercept_direction,
    keeping_cost,
    lag_response,
    predicted_clearance,
    repulsion,
    safe_distances,
)
from swarm.robot import RobotSpec

ROBOT = RobotSpec()
R = ROBOT.radius
SPEED = ROBOT.speed
DT = ROBOT.dt
TAU = ROBOT.velocity_tau


def scene(
    target: tuple[float, float] = (1.0, 0.0),
    bodies: list[tuple[float, float]] | None = None,
    radii: list[float] | None = None,
    static: list[bool] | None = None,
    own_velocity: tuple[float, float] = (0.0, 0.0),
    reference_velocity: tuple[float, float] = (0.0, 0.0),
    reference_index: int | None = None,
    mode: str = "reach",
) -> Observation:
    """An observation with the reference far away unless it is one of ``bodies``."""
    bodies = bodies or []
    radii = radii if radii is not None else [R] * len(bodies)
    reference = np.array(bodies[reference_index]) if reference_index is not None else (3.0, 3.0)
    offset = np.asarray(target) - np.asarray(reference)
    return build_observation(
        reference,
        offset,
        np.array(bodies, dtype=float).reshape(-1, 2),
        radii,
        static=static,
        reference_index=reference_index,
        reference_velocity=reference_velocity,
        own_velocity=own_velocity,
        mode=mode,  # type: ignore[arg-type]
        robot=ROBOT,
    )


def step_lag(v: np.ndarray, u: np.ndarray, h: float) -> np.ndarray:
    return v + (u - v) * (1.0 - math.exp(-h / TAU))


def test_lag_response_matches_numerical_integration() -> None:
    v0 = np.array([0.05, -0.02])
    u = HEADINGS * SPEED
    p, v = lag_response(v0, u, [0.0, 0.1, 0.3], TAU)
    assert p.shape == v.shape == (8, 3, 2)
    assert np.allclose(p[:, 0], 0) and np.allclose(v[:, 0], v0)
    h, pos, vel = 1e-5, np.zeros((8, 2)), np.tile(v0, (8, 1))
    for _ in range(10000):  # 0.1 s, trapezoidal
        new = vel + (u - vel) / TAU * h
        pos = pos + (vel + new) / 2 * h
        vel = new
    assert np.allclose(p[:, 1], pos, atol=1e-6)
    assert np.allclose(v[:, 1], vel, atol=1e-4)


def test_safe_distances_for_robots_and_cylinders() -> None:
    obs = scene(bodies=[(0.5, 0), (0, 0.5)], radii=[R, 0.2], static=[False, True])
    margin = 0.1 - 2 * R
    assert obs.obstacle_static.tolist() == [True, False]  # sorted: the cylinder's surface is nearer
    assert safe_distances(obs) == pytest.approx([0.2 + R + margin, 0.1])


def test_safety_filter_rejects_heading_into_obstacle_in_front() -> None:
    policy = BaselinePolicy()
    free = scene(own_velocity=(SPEED, 0.0))
    assert policy.act(free) == 0  # straight at the target when nothing is in the way
    blocked = scene(bodies=[(0.12, 0.0)], own_velocity=(SPEED, 0.0))
    action = policy.act(blocked)
    assert not policy.last_safe[0]
    assert action != 0
    assert policy.last_safe[action]
    assert predicted_clearance(blocked, policy.params)[action] >= 0


def test_safety_filter_rejects_heading_into_a_cylinder() -> None:
    policy = BaselinePolicy()
    obs = scene(bodies=[(0.18, 0.0)], radii=[0.1], static=[True], own_velocity=(SPEED, 0.0))
    action = policy.act(obs)
    assert not policy.last_safe[0] and action != 0
    as_robot = scene(bodies=[(0.18, 0.0)], radii=[0.1], own_velocity=(SPEED, 0.0))
    policy.act(as_robot)
    assert policy.last_safe.all()  # a robot at 0.18 m is far enough: the cylinder's size counts


def test_no_safe_heading_backs_off() -> None:
    policy = BaselinePolicy()
    obs = scene(bodies=[(0.06, 0.0)])  # already inside the safety distance, target beyond it
    assert policy.act(obs) == 4  # straight away from it
    assert not policy.last_safe.any()


def test_reference_robot_is_predicted_to_move() -> None:
    params = BaselineParams()
    still = scene(bodies=[(0.16, 0.0)], reference_index=0, reference_velocity=(0.0, 0.0))
    coming = scene(bodies=[(0.16, 0.0)], reference_index=0, reference_velocity=(-0.3, 0.0))
    assert predicted_clearance(still, params)[0] > 0
    assert predicted_clearance(coming, params)[0] < 0
    other = scene(bodies=[(0.16, 0.0), (2.0, 2.0)], reference_index=1, reference_velocity=(-0.3, 0))
    assert predicted_clearance(other, params)[0] > 0  # non-reference bodies are assumed at rest


def test_intercept_direction() -> None:
    target = np.array([1.0, 0.0])
    v_ref = np.array([0.0, 0.08])
    w = intercept_direction(target, v_ref, SPEED)
    assert np.linalg.norm(w) == pytest.approx(SPEED)
    rel = w - v_ref
    assert rel[1] == pytest.approx(0.0, abs=1e-12) and rel[0] > 0  # closes along the line of sight
    fast = intercept_direction(target, np.array([0.0, 0.5]), SPEED)
    assert fast == pytest.approx([SPEED, 0.0])  # pursuit when the target is too fast
    assert intercept_direction(np.zeros(2), v_ref, SPEED).tolist() == [0.0, 0.0]


def test_repulsion_keeps_right_when_dead_ahead_and_steers_round_the_target_side() -> None:
    params = BaselineParams()
    ahead = scene(bodies=[(0.15, 0.0)])
    force = repulsion(ahead, np.array([SPEED, 0.0]), params)
    assert force[0] < 0 and force[1] < 0  # back and to the right
    left = scene(bodies=[(0.15, -0.01)])  # body slightly right of the line: pass on its left
    assert repulsion(left, np.array([SPEED, 0.0]), params)[1] > 0
    far = scene(bodies=[(0.5, 0.0)])
    assert repulsion(far, np.array([SPEED, 0.0]), params).tolist() == [0.0, 0.0]


def test_keeping_heads_for_the_error_and_follows_the_reference() -> None:
    policy = BaselinePolicy()
    moving = scene(
        target=(0.0, 0.0), own_velocity=(0.08, 0.0), reference_velocity=(0.08, 0.0), mode="keep"
    )
    assert policy.act(moving) == 0
    behind = scene(target=(0.0, 0.05), mode="keep")
    assert policy.act(behind) == 2
    cost = keeping_cost(behind, policy.params)
    assert cost.shape == (8,) and int(np.argmin(cost)) == 2


def simulate_policy(
    policy: BaselinePolicy,
    start: np.ndarray,
    target_fn: object,
    v_target_fn: object,
    cylinders: list[tuple[float, float, float]],
    duration: float,
    mode: str,
) -> tuple[np.ndarray, np.ndarray]:
    """Point mass with a first-order velocity loop driven by ``policy`` at 20 Hz.

    Returns the path (n, 2) and the target path (n, 2) at the control ticks.
    """
    pos, vel = start.astype(float).copy(), np.zeros(2)
    path, targets = [], []
    sub = 10
    for k in range(int(duration / DT)):
        t = k * DT
        tgt = np.asarray(target_fn(t))  # type: ignore[operator]
        vt = np.asarray(v_target_fn(t))  # type: ignore[operator]
        bodies = [np.array(c[:2]) - pos for c in cylinders]
        obs = build_observation(
            tgt - pos + (3.0, 3.0),  # reference far away, not sensed
            (-3.0, -3.0),
            np.array(bodies).reshape(-1, 2),
            [c[2] for c in cylinders],
            static=[True] * len(cylinders),
            reference_velocity=vt,
            own_velocity=vel,
            mode=mode,  # type: ignore[arg-type]
            robot=ROBOT,
        )
        u = HEADINGS[policy.act(obs)] * SPEED
        path.append(pos.copy())
        targets.append(tgt)
        for _ in range(sub):
            vel = step_lag(vel, u, DT / sub)
            pos = pos + vel * DT / sub
    return np.array(path), np.array(targets)


def test_reaching_goes_round_a_cylinder_on_the_straight_line() -> None:
    cyl = (0.5, 0.0, 0.1)
    target = np.array([1.0, 0.0])
    path, _ = simulate_policy(
        BaselinePolicy(),
        np.zeros(2),
        lambda t: target,
        lambda t: (0.0, 0.0),
        [cyl],
        20.0,
        "reach",
    )
    centre_gap = np.linalg.norm(path - np.array(cyl[:2]), axis=1).min()
    assert centre_gap > cyl[2] + R  # never touches it
    err = np.linalg.norm(path - target, axis=1)
    reached = np.flatnonzero(err < 0.05)
    assert reached.size and reached[0] * DT < 15.0


def test_keeping_tracks_a_moving_target_within_a_few_millimetres() -> None:
    v = 0.08 * np.array([math.cos(0.5), math.sin(0.5)])
    path, targets = simulate_policy(
        BaselinePolicy(),
        np.zeros(2),
        lambda t: v * t,
        lambda t: v,
        [],
        20.0,
        "keep",
    )
    err = np.linalg.norm(path - targets, axis=1)[100:]
    print(f"keeping a straight line at 0.08 m/s: mean {err.mean():.4f} m, max {err.max():.4f} m")
    assert err.max() < 0.005


def test_params_are_validated() -> None:
    with pytest.raises(ValueError):
        BaselineParams(tau=0.0)
    with pytest.raises(ValueError):
        BaselineParams(lookahead_steps=0)
    with pytest.raises(ValueError):
        BaselineParams(repulsion_gain=-1.0)
