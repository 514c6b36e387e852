"""Tests of the seeded start positions."""

from __future__ import annotations

import itertools
import math
import time

import pytest

from swarm.config import ArenaConfig, ConfigError, parse_obstacles
from swarm.robot import RobotSpec
from swarm.sim.spawn import LEADER_CLEARANCE_M, spawn_positions

ROBOTS = ["leader", "f1", "f2", "f3", "f4"]


def _check(
    pos: dict[str, tuple[float, float]],
    leader: str,
    arena: ArenaConfig,
    obstacles: list[tuple[float, float, float]],
    min_gap: float,
    margin: float,
) -> None:
    for name, (x, y) in pos.items():
        if name == leader:
            continue
        assert margin <= x <= arena.arena_width - margin
        assert margin <= y <= arena.arena_height - margin
        lx, ly = pos[leader]
        assert math.hypot(x - lx, y - ly) >= LEADER_CLEARANCE_M
        for ox, oy, r in obstacles:
            assert math.hypot(x - ox, y - oy) - r >= min_gap + RobotSpec().radius
    for (_, a), (_, b) in itertools.combinations(pos.items(), 2):
        assert math.dist(a, b) >= min_gap


def test_leader_defaults_to_arena_centre_and_keys_keep_order() -> None:
    arena = ArenaConfig()
    pos = spawn_positions(["f1", "leader", "f2"], "leader", arena, None, seed=0)
    assert list(pos) == ["f1", "leader", "f2"]
    assert pos["leader"] == (1.25, 1.0)


def test_leader_start_is_used() -> None:
    pos = spawn_positions(ROBOTS, "leader", ArenaConfig(), (1.75, 1.0), seed=0)
    assert pos["leader"] == (1.75, 1.0)


def test_deterministic_for_a_seed() -> None:
    arena = ArenaConfig()
    a = spawn_positions(ROBOTS, "leader", arena, None, seed=7)
    b = spawn_positions(ROBOTS, "leader", arena, None, seed=7)
    c = spawn_positions(ROBOTS, "leader", arena, None, seed=8)
    assert a == b
    assert a != c
    assert all(isinstance(v, float) for xy in a.values() for v in xy)


def test_constraints_hold_with_obstacles() -> None:
    arena = ArenaConfig(obstacles="0.6,0.6,0.15;1.9,1.4,0.2;1.25,0.4,0.1")
    obstacles = parse_obstacles(arena.obstacles)
    robots = ["leader", *(f"f{i}" for i in range(1, 21))]
    for seed in range(5):
        pos = spawn_positions(robots, "leader", arena, None, seed, obstacles, 0.2, 0.2)
        assert set(pos) == set(robots)
        _check(pos, "leader", arena, obstacles, 0.2, 0.2)


def test_places_50_followers_in_the_default_arena() -> None:
    arena = ArenaConfig()
    robots = ["leader", *(f"f{i}" for i in range(1, 51))]
    t0 = time.perf_counter()
    for seed in range(3):
        pos = spawn_positions(robots, "leader", arena, None, seed, min_gap=0.15)
        assert len(pos) == 51
        _check(pos, "leader", arena, [], 0.15, 0.15)
    assert time.perf_counter() - t0 < 10  # generous: it takes milliseconds


def test_impossible_request_raises() -> None:
    arena = ArenaConfig(arena_width=0.6, arena_height=0.6)
    robots = ["leader", *(f"f{i}" for i in range(1, 21))]
    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match="cannot place 20 robots"):
        spawn_positions(robots, "leader", arena, None, seed=0)
    assert time.perf_counter() - t0 < 10  # bounded number of tries


def test_obstacles_can_make_it_impossible() -> None:
    # One cylinder fills the arena but for its corners; the leader fits in one, no follower
    # fits at margin 0.15 m and 0.15 m + radius from the cylinder's surface.
    big = [(1.25, 1.0, 1.5)]
    with pytest.raises(ConfigError, match="cannot place 1 robots"):
        spawn_positions(["leader", "f1"], "leader", ArenaConfig(), (0.04, 0.04), 0, big)


@pytest.mark.parametrize(
    ("robots", "leader", "start", "kwargs"),
    [
        (["f1", "f2"], "leader", None, {}),  # leader not among the robots
        (["leader", "f1", "f1"], "leader", None, {}),  # duplicate ids
        (["leader", "f1"], "leader", (3.0, 1.0), {}),  # leader outside the arena
        (["leader", "f1"], "leader", (1.0, 1.0), {"obstacles": [(1.0, 1.0, 0.1)]}),
        (["leader", "f1"], "leader", None, {"margin": 0.01}),  # robots would touch walls
        (["leader", "f1"], "leader", None, {"min_gap": 0.05}),  # robots would overlap
    ],
)
def test_invalid_requests_raise(
    robots: list[str], leader: str, start: tuple[float, float] | None, kwargs: dict[str, object]
) -> None:
    with pytest.raises(ConfigError):
        spawn_positions(robots, leader, ArenaConfig(), start, 0, **kwargs)  # type: ignore[arg-type]


def test_leader_alone() -> None:
    assert spawn_positions(["leader"], "leader", ArenaConfig(), None, 0) == {"leader": (1.25, 1.0)}
