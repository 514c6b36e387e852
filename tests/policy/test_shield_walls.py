"""Tests of the shield's walls: the clearance to a wall by hand, the four implementations agree
with walls, a wall-aware shield keeps a follower off the walls where the bodies-only one does
not, and the model card says which shield a model was trained with."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm.learn.env import EnvConfig, FormationEnv, jit
from swarm.learn.evaluate import run_reach
from swarm.policy.base import Scene, build_observation
from swarm.policy.shield import (
    ShieldParams,
    arena_walls,
    masked_argmax,
    scene_clearance,
    scene_mask,
    shield_mask,
    shield_masks,
    wall_clearances,
    wall_safe_distance,
)
from swarm.robot import RobotSpec

R = 0.0365
SPEC = RobotSpec()
KW = {
    "dt": SPEC.dt,
    "speed": SPEC.speed,
    "safety_distance": SPEC.safety_distance,
    "robot_radius": SPEC.radius,
}


def test_the_wall_safe_distance_is_the_gap_between_two_robots() -> None:
    # 0.0365 + (0.1 - 2 * 0.0365): the same surface gap as between two robots.
    assert wall_safe_distance(0.1, R) == pytest.approx(0.0635)


def test_arena_walls_are_the_vectors_to_the_four_walls() -> None:
    walls = arena_walls([(0.5, 0.25)], 2.5, 2.0)
    assert walls.shape == (1, 4, 2)
    np.testing.assert_allclose(walls[0], [(-0.5, 0), (2.0, 0), (0, -0.25), (0, 1.75)])


def test_the_wall_clearance_by_hand() -> None:
    """A follower at rest 0.2 m east of the west wall: heading west comes closest at the last
    sample, ``speed (T - tau (1 - exp(-T / tau)))`` nearer; heading east is farthest at its
    first sample; heading north keeps the distance."""
    p = ShieldParams()
    clearance = wall_clearances([[(-0.2, 0.0)]], [(0.0, 0.0)], params=p, **KW)[0]
    safe = wall_safe_distance(SPEC.safety_distance, R)
    t_last = SPEC.dt * p.lookahead_steps
    t_first = SPEC.dt / p.substeps

    def travel(t: float) -> float:
        return SPEC.speed * (t - p.tau * (1.0 - math.exp(-t / p.tau)))

    assert clearance[4] == pytest.approx(0.2 - travel(t_last) - safe)  # west
    assert clearance[0] == pytest.approx(0.2 + travel(t_first) - safe)  # east
    assert clearance[2] == pytest.approx(0.2 - safe)  # north
    assert clearance[3] == pytest.approx(0.2 - travel(t_last) / math.sqrt(2) - safe)  # NW
    assert (wall_clearances(np.zeros((3, 0, 2)), np.zeros((3, 2)), **KW) == math.inf).all()


def test_a_near_wall_masks_the_headings_into_it_and_only_with_walls() -> None:
    # 0.08 m from the east wall, moving east at full speed, nothing else near: heading north
    # drifts 0.013 m east through the velocity loop and keeps the wall at 0.067 > 0.0635.
    obs = build_observation(
        (-0.5, 0.0), (0.0, 0.0), [(-0.5, 0.0)], [R], own_velocity=(0.12, 0.0), walls=[(0.08, 0)]
    )
    mask = shield_mask(obs, ShieldParams())
    assert not mask[0] and not mask[1] and not mask[7]  # east, north-east, south-east
    assert mask[2] and mask[4] and mask[6]  # north, west, south
    assert shield_mask(obs, ShieldParams(walls=False)).all()  # the bodies-only shield
    assert obs.walls.shape == (1, 2) and not obs.walls.flags.writeable


def test_on_a_wall_with_nothing_safe_only_the_way_off_it_is_allowed() -> None:
    obs = build_observation((-0.5, 0.0), (0.0, 0.0), [], [], walls=[(0.01, 0.0)])
    mask = shield_mask(obs)
    assert mask.sum() == 1 and mask[4]  # west, straight off the east wall


def _random_walls(rng: np.random.Generator, n: int) -> np.ndarray:
    pos = rng.uniform(0.0, 0.25, (n, 2)) * rng.choice([-1.0, 1.0], (n, 2)) % 2.0
    return arena_walls(pos, 2.0, 2.0)


def test_the_four_implementations_agree_with_walls() -> None:
    """Bulk numpy, compiled, per observation and per scene: the same masks on random followers
    near walls and bodies (and the wall clearances of the scene are the numpy ones)."""
    rng = np.random.default_rng(4)
    n, b = 600, 4
    rel = rng.uniform(-0.3, 0.3, (n, b, 2))
    radii = np.where(rng.random((n, b)) < 0.5, R, rng.uniform(0.04, 0.1, (n, b)))
    static = rng.random((n, b)) < 0.4
    static[:, 0] = False
    present = rng.random((n, b)) < 0.7
    present[:, 0] = True
    vref = rng.uniform(-0.08, 0.08, (n, 2))
    vown = rng.uniform(-0.12, 0.12, (n, 2))
    walls = _random_walls(rng, n)
    bulk = shield_masks(rel, radii, present, static, vref, vown, walls=walls, **KW)  # type: ignore[arg-type]
    without = shield_masks(rel, radii, present, static, vref, vown, **KW)  # type: ignore[arg-type]
    assert (bulk != without).any(axis=1).mean() > 0.2  # the walls do change masks
    if jit.ENGINE == "numba":
        fast = jit.shield_masks(rel, radii, present, static, vref, vown, walls=walls, **KW)  # type: ignore[arg-type]
        np.testing.assert_array_equal(fast, bulk)
    near = wall_clearances(walls, vown, **KW)  # type: ignore[arg-type]
    for i in range(n):
        v = present[i]
        scene = Scene(
            tuple(rel[i, 0]),
            (0.1, 0.0),
            tuple(map(tuple, rel[i][v])),
            tuple(radii[i][v]),
            tuple(bool(x) for x in static[i][v]),
            0,
            tuple(vref[i]),
            tuple(vown[i]),
            "reach",
            SPEC,
            walls=tuple(map(tuple, walls[i])),
        )
        assert scene_mask(scene) == bulk[i].tolist()
        assert np.array_equal(shield_mask(scene.observation()), bulk[i])  # build_observation
        bodies_only = scene_clearance(
            Scene(**{**_fields(scene), "walls": ()})  # type: ignore[arg-type]
        )
        with_walls = scene_clearance(scene)
        for a in range(8):
            if near[i, a] < 0 and near[i, a] < bodies_only[a]:
                assert with_walls[a] == pytest.approx(near[i, a], abs=1e-12)


def _fields(scene: Scene) -> dict[str, object]:
    return {name: getattr(scene, name) for name in Scene.__slots__}


def test_a_scene_refuses_walls_that_are_not_finite() -> None:
    scene = Scene(
        (0.1, 0.0), (0, 0), (), (), (), None, (0, 0), (0, 0), "reach", SPEC, (), ((math.nan, 0),)
    )
    with pytest.raises(ValueError, match="walls"):
        scene.check()
    with pytest.raises(ValueError, match="walls"):
        build_observation((0.1, 0.0), (0, 0), [], [], walls=[(math.inf, 0.0)])


@pytest.mark.parametrize("walls", [False, True])
def test_a_shield_with_walls_keeps_always_west_off_the_wall(walls: bool) -> None:
    """A policy that always wants west, acting by the shield's best safe heading in free
    scenes: the bodies-only shield lets it into the west wall, the wall-aware one never."""
    env = FormationEnv(
        EnvConfig(n_envs=64, seed=3, n_obstacles=0, n_others=0, shield=True, shield_walls=walls)
    )
    west = np.zeros(8)
    west[4] = 1.0
    figures = run_reach(env, lambda env, obs: masked_argmax(west, env.action_mask), 3)
    if walls:
        assert figures["wall_collision_rate"] == 0.0
    else:
        assert figures["wall_collision_rate"] > 0.5


def test_the_env_tells_the_shield_the_walls_from_the_measured_position() -> None:
    cfg = EnvConfig(n_envs=1, shield=True, velocity_lag=False, leader_speed=1e-6, seed=1)
    env = FormationEnv(cfg)
    env.reset()
    env.set_layout(0, leader=(2.0, 0.3), offset=(0.0, 0.3), follower=(R + 0.03, 1.0))
    obs = env.observations()[0]
    np.testing.assert_allclose(obs.walls[0], (-(R + 0.03), 0.0))
    assert not env.action_mask[0, 4]  # west: into the wall
    assert env.action_mask[0, 0]  # east


def test_the_card_says_whether_the_shield_predicts_walls() -> None:
    p = ShieldParams(tau=0.2, lookahead_steps=3, substeps=1, walls=True)
    assert p.card()["walls"] is True
    assert ShieldParams.from_card(p.card()) == p
    old = {"tau": 0.15, "lookahead_steps": 4, "substeps": 2}  # a card from before walls
    assert ShieldParams.from_card(old).walls is False
    assert ShieldParams.from_card(True) == ShieldParams(walls=False)
    with pytest.raises(ValueError, match="walls"):
        ShieldParams.from_card({**old, "walls": "yes"})
