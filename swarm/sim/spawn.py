"""Seeded start positions of the robots in the arena.

World frame: x right, y up [m]; the arena spans [0, width] x [0, height].
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from swarm.config import ArenaConfig, ConfigError, SimConfig, parse_obstacles
from swarm.robot import RobotSpec

LEADER_CLEARANCE_M = 0.25
"""Smallest centre-to-centre distance [m] between a follower's start and the leader's."""

_BATCH = 512
"""Candidate positions drawn at once."""
_BATCHES_PER_ROBOT = 40
"""Batches tried for one robot before the pass is given up."""
_PASSES = 20
"""Passes (each placing every follower afresh) tried before giving up."""


def spawn_positions(
    robots: Sequence[str],
    leader: str,
    arena: ArenaConfig,
    leader_start: tuple[float, float] | None,
    seed: int,
    obstacles: Sequence[tuple[float, float, float]] = (),
    min_gap: float = 0.15,
    margin: float = 0.15,
    robot_radius: float = RobotSpec().radius,
) -> dict[str, tuple[float, float]]:
    """Start positions (x, y) [m, world frame] of every robot, keyed by id in ``robots`` order.

    The leader starts at ``leader_start`` (default: the arena centre). Every other robot gets a
    random position, drawn in ``robots`` order from a generator seeded with ``seed`` (the same
    arguments give the same positions), such that its centre is

    - at least ``margin`` from each wall,
    - at least ``min_gap`` from every other robot's centre,
    - at least ``LEADER_CLEARANCE_M`` (and ``min_gap``) from the leader's centre,
    - at least ``min_gap + robot_radius`` from each obstacle's surface, obstacles being
      cylinders (x, y, r) [m] as :func:`swarm.config.parse_obstacles` returns them.

    Placement is random sequential: each robot is drawn until it fits; if one does not fit after
    a bounded number of draws, the whole placement starts again, a bounded number of times.

    Raises:
        ConfigError: if the ids are invalid (leader missing, duplicates), the leader's start is
            outside the arena or inside an obstacle, ``margin``/``min_gap`` would let robots
            overlap the walls or each other, or the robots cannot be placed. Nothing is shrunk.
    """
    robots = list(robots)
    if leader not in robots:
        raise ConfigError(f"leader {leader!r} is not among the robots {','.join(robots)}")
    if len(set(robots)) != len(robots):
        raise ConfigError(f"duplicate robot ids: {','.join(robots)}")
    radius = robot_radius
    width, height = arena.arena_width, arena.arena_height
    if not margin >= radius:
        raise ConfigError(f"spawn margin {margin} m is below the robot radius {radius} m")
    if not min_gap >= 2 * radius:
        raise ConfigError(f"spawn min_gap {min_gap} m is below the robot diameter {2 * radius} m")

    obs = np.asarray(obstacles, dtype=np.float64).reshape(-1, 3)
    if leader_start is None:
        lead = (width / 2, height / 2)
    else:
        lead = (float(leader_start[0]), float(leader_start[1]))
    if not (radius <= lead[0] <= width - radius and radius <= lead[1] <= height - radius):
        raise ConfigError(
            f"leader start ({lead[0]}, {lead[1]}) is not inside the {width} x {height} m arena"
        )
    if len(obs) and np.any(np.hypot(obs[:, 0] - lead[0], obs[:, 1] - lead[1]) < obs[:, 2] + radius):
        raise ConfigError(f"leader start ({lead[0]}, {lead[1]}) overlaps an obstacle")

    followers = [r for r in robots if r != leader]
    lo = np.array([margin, margin])
    hi = np.array([width - margin, height - margin])
    if followers and np.any(hi < lo):
        raise ConfigError(f"spawn margin {margin} m leaves no room in a {width} x {height} m arena")

    rng = np.random.default_rng(seed)
    for _ in range(_PASSES):
        placed = _place(rng, len(followers), lo, hi, lead, obs, min_gap, radius)
        if placed is not None:
            positions = dict(zip(followers, placed, strict=True))
            positions[leader] = lead
            return {r: positions[r] for r in robots}
    raise ConfigError(
        f"cannot place {len(followers)} robots in the {width} x {height} m arena with "
        f"min_gap {min_gap} m, margin {margin} m and {len(obs)} obstacles "
        f"({_PASSES} tries of {_BATCHES_PER_ROBOT * _BATCH} draws per robot)"
    )


def simulator_spawn(
    sim: SimConfig, arena: ArenaConfig, robot: RobotSpec
) -> dict[str, tuple[float, float]]:
    """Where the simulator of ``sim`` starts its robots (:func:`spawn_positions` of its robots,
    leader, leader start and seed, the arena's obstacles and the robot's radius): the one call
    that the simulator makes and that ``swarm up`` repeats to give the slots (the same
    arguments, the same positions) [m, world frame]."""
    start = (sim.leader_start[0], sim.leader_start[1]) if sim.leader_start else None
    return spawn_positions(
        sim.robots,
        sim.leader,
        arena,
        start,
        sim.seed,
        parse_obstacles(arena.obstacles),
        robot_radius=robot.radius,
    )


def _place(
    rng: np.random.Generator,
    n: int,
    lo: NDArray[np.float64],
    hi: NDArray[np.float64],
    lead: tuple[float, float],
    obs: NDArray[np.float64],
    min_gap: float,
    radius: float,
) -> list[tuple[float, float]] | None:
    """One pass of random sequential placement of ``n`` robots; None if one did not fit."""
    placed = np.empty((n, 2))
    obs_clear = obs[:, 2] + radius + min_gap
    lead_clear = max(LEADER_CLEARANCE_M, min_gap)
    for k in range(n):
        for _ in range(_BATCHES_PER_ROBOT):
            cand = rng.uniform(lo, hi, size=(_BATCH, 2))
            ok = np.hypot(cand[:, 0] - lead[0], cand[:, 1] - lead[1]) >= lead_clear
            if k:
                d = np.linalg.norm(cand[:, None, :] - placed[None, :k, :], axis=-1)
                ok &= np.all(d >= min_gap, axis=1)
            if len(obs):
                d = np.linalg.norm(cand[:, None, :] - obs[None, :, :2], axis=-1)
                ok &= np.all(d >= obs_clear[None, :], axis=1)
            hits = np.flatnonzero(ok)
            if len(hits):
                placed[k] = cand[hits[0]]
                break
        else:
            return None
    return [(float(x), float(y)) for x, y in placed]
