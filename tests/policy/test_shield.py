"""Tests of the safety shield: one observation and the bulk twin agree; never unsafe when a
safe heading exists; the masked argmax; a shielded model acts like the env's masked greedy."""

from __future__ import annotations

import numpy as np
import pytest

from swarm.learn.env import EnvConfig, FormationEnv
from swarm.learn.numpy_mlp import init_params
from swarm.policy.base import build_observation
from swarm.policy.baseline import BaselineParams, predicted_clearance
from swarm.policy.dqn import DQNPolicy, mlp_forward
from swarm.policy.shield import (
    ShieldParams,
    mask_of_clearance,
    mask_of_obs,
    masked_argmax,
    shield_mask,
    shield_masks,
    with_mask,
)

R = 0.0365


def test_a_robot_dead_ahead_blocks_the_headings_towards_it() -> None:
    # A robot 0.12 m to the east (centre distance), the follower already moving east.
    obs = build_observation((1.0, 1.0), (0.0, 0.0), [(0.12, 0.0)], [R], own_velocity=(0.12, 0.0))
    mask = shield_mask(obs)
    assert not mask[0]  # east: into the robot
    assert mask[4]  # west: away from it
    assert mask.dtype == np.bool_ and mask.shape == (8,)


def test_with_no_safe_heading_only_the_best_one_is_allowed() -> None:
    # Boxed in by four robots closer than the safety distance: nothing is safe.
    bodies = [(0.09, 0.0), (-0.09, 0.0), (0.0, 0.09), (0.0, -0.09)]
    obs = build_observation((0.09, 0.0), (0.0, 0.0), bodies, [R] * 4)
    clearance = predicted_clearance(obs, BaselineParams())
    assert (clearance < 0).all()
    mask = shield_mask(obs)
    assert mask.sum() == 1 and mask[int(np.argmax(clearance))]


def test_the_shield_never_allows_an_unsafe_heading_when_a_safe_one_exists() -> None:
    env = FormationEnv(EnvConfig(n_envs=64, shield=True, seed=5))
    env.reset()
    rng = np.random.default_rng(0)
    params = BaselineParams()
    seen_unsafe = 0
    for _ in range(40):
        mask = env.action_mask
        for i, obs in enumerate(env.observations()):
            clearance = predicted_clearance(obs, params)
            safe = clearance >= 0
            if safe.any():
                assert np.array_equal(mask[i], safe)
            seen_unsafe += int((~safe).sum())
        env.step(np.argmax(np.where(mask, rng.random((64, 8)), -1.0), axis=1))
    assert seen_unsafe > 0  # the scenes did test the shield


@pytest.mark.parametrize("task", ["reach", "keep"])
def test_bulk_and_per_observation_masks_agree(task: str) -> None:
    cfg = EnvConfig(
        n_envs=48, task=task, shield=True, seed=11, bearing_noise=0.02, dropout=0.1, delay_steps=1
    )
    env = FormationEnv(cfg)
    obs, _ = env.reset()
    rng = np.random.default_rng(1)
    for _ in range(30):
        mask = env.action_mask
        assert np.array_equal(mask_of_obs(obs), mask)
        for i, o in enumerate(env.observations()):
            assert np.array_equal(shield_mask(o, cfg.shield_params), mask[i])
        obs, *_ = env.step(rng.integers(0, 8, 48))


def test_bulk_masks_match_one_by_one_on_random_scenes() -> None:
    rng = np.random.default_rng(3)
    n, b = 200, 5
    rel = rng.uniform(-0.3, 0.3, size=(n, b, 2))
    radii = np.where(rng.random((n, b)) < 0.5, R, rng.uniform(0.04, 0.1, (n, b)))
    static = rng.random((n, b)) < 0.4
    static[:, 0] = False
    present = rng.random((n, b)) < 0.8
    present[:, 0] = True
    vref = rng.uniform(-0.08, 0.08, size=(n, 2))
    vown = rng.uniform(-0.12, 0.12, size=(n, 2))
    kw = dict(dt=0.05, speed=0.12, safety_distance=0.1, robot_radius=R)
    bulk = shield_masks(rel, radii, present, static, vref, vown, **kw)  # type: ignore[arg-type]
    for i in range(n):
        v = present[i]
        obs = build_observation(
            rel[i, 0],
            (0.1, 0.0),
            rel[i][v],
            radii[i][v],
            static=static[i][v],
            reference_index=0,
            reference_velocity=vref[i],
            own_velocity=vown[i],
        )
        assert np.array_equal(shield_mask(obs), bulk[i])


def test_masked_argmax_and_the_mask_entries() -> None:
    q = np.array([[5.0, 1.0, 3.0, 0, 0, 0, 0, 0], [1.0, 1.0, 0, 0, 0, 0, 0, 0]])
    mask = np.zeros((2, 8), dtype=bool)
    mask[0, [1, 2]] = True
    mask[1, [0, 1]] = True
    assert masked_argmax(q, mask).tolist() == [2, 0]  # best allowed; ties to the lowest
    x = with_mask(np.ones((2, 3)), mask)
    assert x.shape == (2, 11) and x.dtype == np.float32
    assert np.array_equal(mask_of_obs(x), mask)


def test_shield_params_round_trip_and_validation() -> None:
    p = ShieldParams(tau=0.2, lookahead_steps=3, substeps=1)
    assert ShieldParams.from_card(p.card()) == p
    assert ShieldParams.from_card(True) == ShieldParams(walls=False)  # a card from before walls
    with pytest.raises(ValueError):
        ShieldParams(lookahead_steps=0)
    with pytest.raises(ValueError):
        ShieldParams.from_card("yes")


def test_a_shielded_model_acts_as_the_env_masked_greedy() -> None:
    cfg = EnvConfig(n_envs=32, shield=True, seed=9)
    env = FormationEnv(cfg)
    obs, _ = env.reset()
    params = init_params(16, (64, 64), 8, seed=4)
    card = {"state": "paper", "encoding": "polar", "shield": ShieldParams().card()}
    policy = DQNPolicy((params, card))
    assert policy.shield == ShieldParams()  # with walls, as the env's shield
    rng = np.random.default_rng(2)
    for _ in range(20):
        want = masked_argmax(mlp_forward(params, obs), mask_of_obs(obs))
        for i, o in enumerate(env.observations()):
            assert policy.features(o) == pytest.approx(obs[i], abs=1e-6)
            assert policy.act(o) == want[i]
            assert policy.safe_actions(o)[want[i]]
        obs, *_ = env.step(rng.integers(0, 8, 32))


def test_a_shielded_card_needs_the_mask_inputs() -> None:
    from swarm.policy.modelio import ModelError

    with pytest.raises(ModelError, match="with the shield"):
        DQNPolicy(
            (init_params(8, (16,), 8), {"state": "paper", "encoding": "polar", "shield": True})
        )
    with pytest.raises(ModelError, match="shield"):
        DQNPolicy((init_params(16, (16,), 8), {"state": "paper", "encoding": "polar", "shield": 3}))


def test_the_shipped_models_load_and_act() -> None:
    from swarm.policy.registry import model_path

    obs = build_observation(
        (0.3, 0.2), (0.2, 0.0), [(0.3, 0.2), (0.1, -0.05)], [R, 0.06], static=[False, True]
    )
    for name in ("reach", "keep"):
        policy = DQNPolicy(model_path("", name))
        assert 0 <= policy.act(obs) < 8
        if policy.shield is not None:
            assert policy.safe_actions(obs)[policy.act(obs)]
    assert DQNPolicy(model_path("", "reach")).shield is not None  # the shipped reach model


def test_one_rows_mask_is_the_batch_mask() -> None:
    rng = np.random.default_rng(5)
    rows = rng.normal(0.0, 0.05, (400, 8))
    rows[::7] = -np.abs(rows[::7])  # no safe heading: only the best is allowed
    rows[3] = -1.0  # all tied: the lowest index
    batch = mask_of_clearance(rows.copy())
    for row, want in zip(rows, batch, strict=True):
        got = mask_of_clearance(row.copy())
        assert got.shape == (8,) and (got == want).all()
        assert got.any()
    assert mask_of_clearance(rows[3].copy()).tolist() == [True] + [False] * 7
