"""Tests of the shield's closed gaps: the distance to the hull of two circles against its
definition, which headings a closed gap masks (and when it stays open), the four
implementations agree, the shipped model stalls less often with them, and the card and the
configs carry the width."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from swarm.config import ConfigError
from swarm.learn.config import TrainConfig
from swarm.learn.env import EnvConfig, jit
from swarm.learn.evaluate import EvalConfig, run_eval
from swarm.policy.base import Scene, build_observation
from swarm.policy.modelio import load_model, save_model
from swarm.policy.registry import models_dir
from swarm.policy.shield import (
    ShieldParams,
    arena_walls,
    gap_clearances,
    hull_distance,
    scene_mask,
    shield_mask,
    shield_masks,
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
GAPS = ShieldParams(gaps=0.03)
CYLINDER = 0.075
"""A cylinder radius whose safe circle is 0.075 + 0.0365 + 0.027 = 0.1385 m."""
SAFE = CYLINDER + R + (SPEC.safety_distance - 2 * R)


def test_the_hull_distance_is_the_distance_to_the_union_of_the_discs_between() -> None:
    """The hull of two discs is the union of the discs of linearly mixed centres and radii:
    outside, the distance to it is the smallest distance to one of them; inside, negative."""
    rng = np.random.default_rng(2)
    c1, c2 = np.array([0.0, 0.0]), np.array([0.3, 0.1])
    r1, r2 = 0.12, 0.05
    t = np.linspace(0.0, 1.0, 20001)[:, None]
    centres, radii = c1 + t * (c2 - c1), r1 + t[:, 0] * (r2 - r1)
    points = rng.uniform(-0.4, 0.7, (400, 2))
    got = hull_distance(points, c1, np.array(r1), c2, np.array(r2))
    union = (np.hypot(*(points[:, None] - centres[None]).transpose(2, 0, 1)) - radii).min(axis=1)
    outside = union > 0
    np.testing.assert_allclose(got[outside], union[outside], atol=1e-6)
    assert (got[~outside] <= 1e-9).all() and (~outside).sum() > 20
    # Equal radii: a capsule; the middle of the axis is r deep.
    assert hull_distance(np.array([0.15, 0.0]), c1, 0.05, np.array([0.3, 0.0]), 0.05) == (
        pytest.approx(-0.05)
    )


def test_a_closed_gap_masks_the_way_into_it_and_the_target_beyond_it_opens_nothing() -> None:
    """Two cylinders 0.30 m apart whose safe circles leave 0.023 m between them, the hull's
    near side 5 mm east of a follower at rest (its east path covers 0.0107 m in the
    lookahead), the target 0.6 m east beyond them: east is masked only with the gap closed."""
    obs = build_observation(
        (0.6, 0.0),
        (0.0, 0.0),
        [(0.2 - 0.0565, 0.15), (0.2 - 0.0565, -0.15)],
        [CYLINDER, CYLINDER],
        static=[True, True],
    )
    assert math.isclose(0.3 - 2 * SAFE, 0.023)
    bodies_only = shield_mask(obs, ShieldParams())
    closed = shield_mask(obs, GAPS)
    assert bodies_only[0] and not closed[0]  # east: into the gap
    assert closed[2] and closed[4] and closed[6]  # north, west, south stay open
    # A target in the hull (between the circles): the gap stays open; so does a wider gap.
    inside = build_observation(
        (0.2 - 0.0565, 0.0), (0.0, 0.0), obs.obstacles, obs.obstacle_radii, static=[True, True]
    )
    assert shield_mask(inside, GAPS)[0]
    assert shield_mask(obs, ShieldParams(gaps=0.02))[0]  # 0.023 m is wider than 0.02
    # Robots are never paired.
    robots = build_observation(
        (0.6, 0.0), (0.0, 0.0), obs.obstacles, obs.obstacle_radii, static=[False, False]
    )
    assert shield_mask(robots, GAPS)[0]


def test_a_cylinder_near_a_wall_closes_the_way_between_them() -> None:
    """A cylinder 0.2 m from the south wall: its safe circle and the wall's safe line (0.0635
    m inside it) overlap, so the strip between them is closed to a follower whose target lies
    beyond; without walls, or with the target in the strip, it is open."""
    wall = (0.0, -0.1)  # the south wall 0.1 m below the follower
    cylinder = (0.2 - 0.0565, 0.1)  # 0.2 m above the wall; the strip's near side at x 0.0615

    def obs(target: tuple[float, float], walls: Any) -> Any:
        return build_observation(
            target, (0.0, 0.0), [cylinder], [CYLINDER], static=[True], walls=walls
        )

    far = obs((0.6, 0.0), [wall])
    assert shield_mask(far, ShieldParams())[0]
    assert not shield_mask(far, GAPS)[0]
    assert shield_mask(obs((0.6, 0.0), []), GAPS)[0]
    assert shield_mask(obs((0.6, 0.0), [wall]), ShieldParams(walls=False, gaps=0.03))[0]
    assert shield_mask(obs((cylinder[0], -0.05), [wall]), GAPS)[0]  # the target in the strip


def test_gap_clearances_are_infinite_with_nothing_to_close() -> None:
    rel = np.array([[(0.2, 0.15), (0.2, -0.15)]])
    args = (np.full((1, 2), CYLINDER), np.ones((1, 2), bool), np.ones((1, 2), bool))
    far = np.array([(0.6, 0.0)])
    v0 = np.zeros((1, 2))
    assert (gap_clearances(rel, *args, far, v0, **KW) == math.inf).all()  # gaps 0: off
    closed = gap_clearances(rel, *args, far, v0, params=GAPS, **KW)
    assert np.isfinite(closed).all()
    one = gap_clearances(rel[:, :1], *(a[:, :1] for a in args), far, v0, params=GAPS, **KW)
    assert (one == math.inf).all()  # a lone cylinder and no wall


def _fields(scene: Scene) -> dict[str, object]:
    return {name: getattr(scene, name) for name in Scene.__slots__}


def test_the_four_implementations_agree_with_gaps() -> None:
    """Bulk numpy, compiled, per observation and per scene, closing gaps: the same masks on
    random followers among cylinders near walls."""
    rng = np.random.default_rng(7)
    n, b = 600, 4
    rel = rng.uniform(-0.35, 0.35, (n, b, 2))
    radii = np.where(rng.random((n, b)) < 0.3, R, rng.uniform(0.04, 0.1, (n, b)))
    static = rng.random((n, b)) < 0.7
    static[:, 0] = False
    present = rng.random((n, b)) < 0.8
    present[:, 0] = True
    vref = rng.uniform(-0.08, 0.08, (n, 2))
    vown = rng.uniform(-0.12, 0.12, (n, 2))
    pos = rng.uniform(0.0, 0.3, (n, 2)) * rng.choice([-1.0, 1.0], (n, 2)) % 2.0
    walls = arena_walls(pos, 2.0, 2.0)
    offset = rng.uniform(-0.5, 0.5, (n, 2))
    target = rel[:, 0] + offset
    p = ShieldParams(gaps=0.05)
    args = (rel, radii, present, static, vref, vown)
    bulk = shield_masks(*args, walls=walls, target=target, params=p, **KW)  # type: ignore[arg-type]
    open_ = shield_masks(*args, walls=walls, **KW)  # type: ignore[arg-type]
    assert (bulk != open_).any(axis=1).mean() > 0.05  # closed gaps do change masks
    if jit.ENGINE == "numba":
        fast = jit.shield_masks(*args, walls=walls, target=target, params=p, **KW)  # type: ignore[arg-type]
        np.testing.assert_array_equal(fast, bulk)
    with pytest.raises(ValueError, match="targets"):
        shield_masks(*args, walls=walls, params=p, **KW)  # type: ignore[arg-type]
    for i in range(n):
        v = present[i]
        scene = Scene(
            tuple(rel[i, 0]),
            tuple(offset[i]),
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
        assert scene_mask(scene, p) == bulk[i].tolist()
        assert np.array_equal(shield_mask(scene.observation(), p), bulk[i])


def test_the_shipped_model_stalls_at_fewer_gaps_with_them_closed(tmp_path: Path) -> None:
    """``models/reach`` on 1 000 episodes of seed 5, its card's shield closing gaps of 0.03 m
    as shipped and with ``gaps`` 0, without its stall escape: 8 of its time-outs stall at a
    narrow gap or a cylinder by a wall without, 2 with (docs/learning.md); the figures are
    deterministic, so a bound between them is the check that the closed gaps still reach the
    model's shield."""
    shipped = models_dir() / "reach.safetensors"
    params, card = load_model(shipped)
    assert card["shield"]["gaps"] == 0.03
    opened = tmp_path / "open.safetensors"
    save_model(opened, params, {**card, "shield": {**card["shield"], "gaps": 0.0}})
    base: dict[str, Any] = dict(suite="reach", episodes=1000, seed=5, escape=False)
    open_ = run_eval(EvalConfig(model=str(opened), **base))
    closed = run_eval(EvalConfig(model=str(shipped), **base))
    # --shield-gaps overrides the card's: 0 opens the shipped card's gaps, 0.03 closes them
    # (on fewer episodes: the same figures either way is the point).
    few: dict[str, Any] = {**base, "episodes": 200}
    by_card = {str(m): run_eval(EvalConfig(model=str(m), **few)) for m in (shipped, opened)}
    assert (
        by_card[str(shipped)]["mean_steps_to_reach"] != by_card[str(opened)]["mean_steps_to_reach"]
    )
    for model, width, same in ((shipped, 0.0, opened), (opened, 0.03, shipped)):
        override = run_eval(EvalConfig(model=str(model), shield_gaps=width, **few))
        assert override == {**by_card[str(same)], "policy": str(model), "shield_gaps": width}
    assert open_["timeout_stalled_rate"] >= 0.006
    assert closed["timeout_stalled_rate"] <= 0.004
    assert closed["collision_rate"] == 0.0


def test_the_card_and_the_configs_carry_the_gap_width() -> None:
    p = ShieldParams(gaps=0.03)
    assert p.card()["gaps"] == 0.03 and ShieldParams.from_card(p.card()) == p
    assert ShieldParams.from_card({"tau": 0.15, "walls": True}).gaps == 0.0  # an older card
    for bad in ("wide", True, None):
        with pytest.raises(ValueError, match="gaps"):
            ShieldParams.from_card({"walls": True, "gaps": bad})
    with pytest.raises(ValueError, match="gaps"):
        ShieldParams(gaps=-0.01)
    with pytest.raises(ConfigError, match=r"^--shield-gaps must be >= 0"):
        TrainConfig(shield_gaps=-1.0)
    with pytest.raises(ValueError, match="shield_gaps"):
        EnvConfig(shield_gaps=math.nan)
    assert EnvConfig(shield_gaps=0.03).shield_params.gaps == 0.03
