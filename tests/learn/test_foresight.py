"""The foresight bound: a robot that knew the target's path, straight or round the cylinders
inside the walls, against path lengths worked out by hand."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from swarm.learn.foresight import (
    CELL_M,
    ROBOTS_IN_BOUND,
    ForesightGrid,
    straight_steps,
    travel_m,
)
from swarm.robot import RobotSpec

ROBOT = RobotSpec()
R_ROBOT = ROBOT.radius
TOL = 0.05
STEPS = 300
CELL = CELL_M


def optimism_m(length_m: Any) -> Any:
    """What the grid gives a robot [m] on a path of ``length_m``: 0.75 % of it, half a cell's
    diagonal at the start and as much at the target."""
    return length_m * (1.0 - math.cos(math.atan2(1.0, 4.0) / 2.0)) + CELL * math.sqrt(2.0)


def first_step(length_m: float | np.ndarray) -> int:
    """The first step by which a robot from rest covers ``length_m`` of path (or, per step,
    the path to that step's target)."""
    ok = travel_m(ROBOT, STEPS) >= length_m
    return int(np.argmax(ok)) if ok.any() else -1


def assert_bound(
    k: int, length_m: float | np.ndarray, shrunk_m: float | np.ndarray | None = None
) -> None:
    """The grid's step ``k`` for a shortest path of ``length_m`` to the target (to each step's
    target) lies between the exact step and that of the path less the grid's optimism;
    ``shrunk_m``: the path's length round the cylinders shrunk by a cell, as the grid has them."""
    exact = first_step(length_m - TOL)
    shrunk = length_m if shrunk_m is None else shrunk_m
    lower = first_step(shrunk - TOL - optimism_m(shrunk))
    assert lower <= k <= exact, (lower, k, exact)


def round_circle(a: tuple[float, float], b: tuple[float, float], c: tuple[float, float], r: float):
    """Lengths of the two ways from ``a`` to ``b`` round a circle (centre ``c``, radius ``r``)
    that the segment crosses: tangent, arc, tangent (the shorter first)."""
    da, db = math.dist(a, c), math.dist(b, c)
    ta, tb = math.sqrt(da**2 - r**2), math.sqrt(db**2 - r**2)
    ua = np.subtract(a, c) / da
    ub = np.subtract(b, c) / db
    phi = math.acos(float(np.clip(ua @ ub, -1.0, 1.0)))
    wrap = math.acos(r / da) + math.acos(r / db)
    return ta + tb + r * (phi - wrap), ta + tb + r * (2 * math.pi - phi - wrap)


@pytest.fixture(scope="module")
def grid() -> ForesightGrid:
    return ForesightGrid(2.5, 2.0, ROBOT)


def test_a_robot_from_rest_covers_1_782_m_in_300_steps() -> None:
    travel = travel_m(ROBOT, STEPS)
    assert travel[0] == 0.0 and np.all(np.diff(travel) > 0)
    assert travel[-1] == pytest.approx(0.12 * (15.0 - 0.15 * (1 - math.exp(-100))), abs=1e-12)


def test_straight_to_a_target_reaches_it_when_its_path_is_covered() -> None:
    """A target 1.80 m away (less the 0.05 m tolerance) is reachable in 300 steps, one at
    1.85 m is not, and one that comes towards the robot is, sooner than it would be at rest."""
    origin = np.zeros((3, 2))
    targets = np.zeros((STEPS + 1, 3, 2))
    targets[:, 0] = (1.80, 0.0)
    targets[:, 1] = (1.85, 0.0)
    targets[:, 2, 0] = np.linspace(3.0, 1.0, STEPS + 1)
    steps = straight_steps(ROBOT, origin, targets, TOL)
    assert steps[0] == first_step(1.75) and steps[1] == -1
    assert 0 < steps[2] < first_step(1.75)


def test_in_free_space_the_grid_is_the_straight_line_to_a_few_steps(grid: ForesightGrid) -> None:
    """Optimistic, never pessimistic: a cell's worth of start and tolerance, and the 32 moves'
    1.3 % divided out."""
    origin = np.array([0.5, 1.0])
    for end in ((1.5, 1.0), (1.3, 1.6), (2.2, 0.4)):
        path = np.tile(end, (STEPS + 1, 1))
        k = grid.earliest_step(origin, np.zeros((0, 2)), np.zeros(0), path, TOL)
        assert_bound(k, math.dist(origin, end))


def test_round_a_cylinder_the_grid_takes_the_detour(grid: ForesightGrid) -> None:
    """A 0.1 m cylinder on the way: tangent, arc, tangent of its circle grown by a robot
    radius, 7 steps longer than the straight line."""
    a, b, c, rc = (0.5, 1.0), (1.5, 1.0), (1.0, 1.0), 0.1
    short, _ = round_circle(a, b, c, rc + R_ROBOT)
    exact = first_step(short - TOL)
    straight = first_step(1.0 - TOL)
    assert exact >= straight + 6
    path = np.tile(b, (STEPS + 1, 1))
    k = grid.earliest_step(np.array(a), np.array([c]), np.array([rc]), path, TOL)
    assert_bound(k, short, round_circle(a, b, c, rc + R_ROBOT - CELL)[0])
    assert k > straight


def test_a_cylinder_at_a_wall_closes_the_way_between_them(grid: ForesightGrid) -> None:
    """The shorter way round lies between the cylinder and the west wall, where its grown
    circle leaves no room for a robot's centre: the grid goes the longer way, east."""
    a, b, c, rc = (0.2, 0.4), (0.2, 1.4), (0.25, 0.9), 0.2
    assert c[0] - (rc + R_ROBOT) < R_ROBOT  # no room at the wall
    short, long = round_circle(a, b, c, rc + R_ROBOT)
    assert first_step(short - TOL) < first_step(long - TOL) - 10
    path = np.tile(b, (STEPS + 1, 1))
    k = grid.earliest_step(np.array(a), np.array([c]), np.array([rc]), path, TOL)
    assert_bound(k, long, round_circle(a, b, c, rc + R_ROBOT - CELL)[1])
    assert k > first_step(short - TOL)


def test_a_target_inside_a_cylinder_is_never_reached(grid: ForesightGrid) -> None:
    path = np.tile((1.0, 1.0), (STEPS + 1, 1))
    k = grid.earliest_step(np.array([0.5, 1.0]), np.array([[1.0, 1.0]]), np.array([0.1]), path, TOL)
    assert k == -1


def test_a_moving_target_is_met_where_its_path_first_comes_in_reach(grid: ForesightGrid) -> None:
    """A target leaving at 0.08 m/s from 0.3 m away, straight away from the robot: met where
    the robot's travel catches 0.3 m + 0.004 m a step, less the tolerance."""
    origin = np.array([0.5, 1.0])
    path = np.zeros((STEPS + 1, 2))
    path[:, 0] = 0.8 + 0.004 * np.arange(STEPS + 1)
    path[:, 1] = 1.0
    path[:, 0] = np.minimum(path[:, 0], 2.3)  # turned back at the wall, as the walk does
    k = grid.earliest_step(origin, np.zeros((0, 2)), np.zeros(0), path, TOL)
    assert_bound(k, path[:, 0] - origin[0])


ONE_ROBOT = np.array([R_ROBOT])
needs_numba = pytest.mark.skipif(not ROBOTS_IN_BOUND, reason="the search in time needs numba")


def test_a_robot_holds_the_cells_within_its_collision_distance_but_at_the_last_step(
    grid: ForesightGrid,
) -> None:
    """A parked robot holds the cells whose centres lie within two robot radii less a cell of
    it, at every step but the last; one that moves holds less by its largest step."""
    parked = np.tile([[1.0, 1.0]], (11, 1, 1))
    column, blocked = grid.blocked_steps(parked, ONE_ROBOT)
    held = column >= 0
    cx = np.repeat(grid.x, grid.ny)
    cy = np.tile(grid.y, grid.nx)
    within = np.hypot(cx - 1.0, cy - 1.0) < 2 * R_ROBOT - CELL
    assert (held == within).all()
    assert blocked[:-1, column[held]].all() and not blocked[-1].any()
    moving = parked.copy()
    moving[:, 0, 0] += 0.006 * np.arange(11)  # 6 mm a step
    column, blocked = grid.blocked_steps(moving, ONE_ROBOT)
    at_start = (column >= 0) & blocked[0, np.maximum(column, 0)]
    assert (at_start == (np.hypot(cx - 1.0, cy - 1.0) < 2 * R_ROBOT - CELL - 0.006)).all()


@needs_numba
def test_a_robot_on_the_target_holds_it_off_until_it_leaves(grid: ForesightGrid) -> None:
    """A robot parked on a target 0.7 m away for 200 steps, then driven off north at 0.12 m/s:
    the target is reached only once the robot has left it (free space: in about 120 steps)."""
    origin, end = np.array([0.5, 1.0]), (1.2, 1.0)
    path = np.tile(end, (STEPS + 1, 1))
    free = grid.earliest_step(origin, np.zeros((0, 2)), np.zeros(0), path, TOL)
    assert free < 130
    robot = np.tile([[end]], (STEPS + 1, 1, 1)).astype(float)
    robot[200:, 0, 1] += 0.006 * np.arange(STEPS + 1 - 200)
    k = grid.earliest_step(origin, np.zeros((0, 2)), np.zeros(0), path, TOL, robot, ONE_ROBOT)
    # It may enter the tolerance disk where the robot's circle no longer covers it.
    assert 200 <= k <= 200 + math.ceil((2 * R_ROBOT + TOL) / 0.006)


@needs_numba
def test_a_robot_in_a_gap_sends_the_search_the_long_way(grid: ForesightGrid) -> None:
    """A cylinder leaves a 0.13 m way between it and the west wall; a robot parked in it
    closes it, and the search goes east round the cylinder, as far as it would without its
    velocity loop (which only the search without robots has)."""
    a, b, c, rc = (0.2, 0.4), (0.2, 1.4), (0.35, 0.9), 0.15
    centres, radii = np.array([c]), np.array([rc])
    path = np.tile(b, (STEPS + 1, 1))
    short, long = round_circle(a, b, c, rc + R_ROBOT)
    open_way = grid.earliest_step(np.array(a), centres, radii, path, TOL)
    assert_bound(open_way, short, round_circle(a, b, c, rc + R_ROBOT - CELL)[0])
    robot = np.tile([[(0.1, 0.9)]], (STEPS + 1, 1, 1))
    k = grid.earliest_step(np.array(a), centres, radii, path, TOL, robot, ONE_ROBOT)
    shrunk = round_circle(a, b, c, rc + R_ROBOT - CELL)[1]
    no_loop = math.ceil((shrunk - TOL - optimism_m(shrunk)) / (ROBOT.speed * ROBOT.dt))
    assert no_loop <= k <= first_step(long - TOL)
    assert k > open_way + 10


@needs_numba
def test_a_robot_that_crosses_early_costs_nothing(grid: ForesightGrid) -> None:
    """A robot that crosses the straight way 0.3 m out in the first 20 steps, long before the
    searching robot gets there, leaves the answer as in free space."""
    origin, end = np.array([0.5, 1.0]), (1.5, 1.0)
    path = np.tile(end, (STEPS + 1, 1))
    robot = np.zeros((STEPS + 1, 1, 2))
    robot[:, 0, 0] = 0.8
    robot[:, 0, 1] = np.clip(0.88 + 0.012 * np.arange(STEPS + 1), 0.0, 1.8)
    none = np.zeros((0, 2)), np.zeros(0)
    free = grid.earliest_step(origin, *none, path, TOL)
    assert grid.earliest_step(origin, *none, path, TOL, robot, ONE_ROBOT) == free
