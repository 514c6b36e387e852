"""Tests of the vectorised formation environment."""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import pytest

from swarm.formations import BUILTIN, builtin
from swarm.geometry import HEADINGS
from swarm.learn.env import (
    EnvConfig,
    FormationEnv,
    baseline_actions,
    expected_lead,
    first_episodes,
    heading_to_target_actions,
    lead_actions,
    tangent_actions,
)
from swarm.learn.rewards import paper_keeping_reward, paper_reaching_reward, shaped_reward
from swarm.policy.base import Observation, build_observation, paper_features
from swarm.policy.baseline import BaselinePolicy
from swarm.policy.features import encode, features_of
from swarm.policy.shield import ShieldParams
from swarm.robot import RobotSpec

R = 0.0365
DT = 0.05
SPEED = 0.12


def make(**kw: Any) -> FormationEnv:
    args: dict[str, Any] = {"n_envs": 16}
    args.update(kw)
    return FormationEnv(EnvConfig(**args))


def random_actions(rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.integers(0, 8, size=n)


def runtime_observation(env: FormationEnv, i: int) -> Observation:
    """The runtime's Observation of env i, built here from the true world state."""
    pos, radii, present, static = env.bodies
    follower = env.follower_position[i]
    rel = pos[i] - follower
    return build_observation(
        rel[0],
        env.offset[i],
        rel[present[i]],
        radii[i][present[i]],
        static=static[i][present[i]],
        reference_index=0,
    )


# ---------------------------------------------------------------------------------------------
# API, shapes, determinism
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("state", ["paper", "extended"])
@pytest.mark.parametrize("encoding", ["polar", "cartesian"])
@pytest.mark.parametrize("task", ["reach", "keep"])
def test_shapes_and_dtypes(state: str, encoding: str, task: str) -> None:
    env = make(n_envs=8, state=state, encoding=encoding, task=task)
    d = 8 if state == "paper" else 10
    assert env.observation_size == d
    assert env.n_actions == 8
    obs, info = env.reset()
    assert obs.shape == (8, d) and obs.dtype == np.float32
    assert info["target_distance"].shape == (8,)
    obs, reward, terminated, truncated, info = env.step(np.zeros(8, dtype=np.int64))
    assert obs.shape == (8, d) and obs.dtype == np.float32
    assert reward.shape == (8,) and reward.dtype == np.float32
    assert terminated.shape == (8,) and terminated.dtype == np.bool_
    assert truncated.shape == (8,) and truncated.dtype == np.bool_
    assert info["final_obs"].shape == (8, d) and info["final_obs"].dtype == np.float32
    for key in ("success", "collision", "_final_obs"):
        assert info[key].shape == (8,) and info[key].dtype == np.bool_
    assert info["episode_steps"].shape == (8,)
    assert info["target_distance"].shape == (8,)
    assert np.all(np.isfinite(obs)) and np.all(np.isfinite(reward))


def test_step_validates() -> None:
    env = make(n_envs=4)
    with pytest.raises(RuntimeError):
        env.step(np.zeros(4, dtype=np.int64))
    env.reset()
    with pytest.raises(ValueError):
        env.step(np.zeros(3, dtype=np.int64))
    with pytest.raises(ValueError):
        env.step(np.zeros(4))
    with pytest.raises(ValueError):
        env.step(np.full(4, 8))


@pytest.mark.parametrize(
    "bad",
    [
        {"task": "chase"},
        {"state": "full"},
        {"encoding": "raw"},
        {"reward": "dense"},
        {"n_envs": 0},
        {"dropout": 1.0},
        {"reach_distance": (1.0, 0.5)},
        {"keep_paths": ("spiral",)},
        {"wall_margin": 0.03},  # below the robot's radius
        {"robot": "sphero"},
    ],
)
def test_config_validation(bad: dict[str, Any]) -> None:
    with pytest.raises(ValueError):
        EnvConfig(**bad)


def test_the_robot_spec_is_the_envs_robot() -> None:
    """Radius, speed, velocity loop, period and safety distance all come from ``cfg.robot``."""
    spec = RobotSpec(radius=0.05, speed=0.1, control_hz=10.0, safety_distance=0.15)
    env = make(n_envs=1, velocity_lag=False, leader_speed=1e-6, robot=spec, shield=True)
    env.reset()
    _, radii, _, _ = env.bodies
    np.testing.assert_array_equal(radii, 0.05)
    assert env.cfg.shield_params == ShieldParams(tau=spec.velocity_tau)
    env.set_layout(0, leader=(2.0, 1.6), offset=(-1.0, 0.0), follower=(1.0, 1.0))
    env.step(np.array([0]))
    assert env.follower_position[0, 0] - 1.0 == pytest.approx(0.1 * 0.1)  # speed * dt
    obs = env.observations()[0]
    assert (obs.dt, obs.speed, obs.robot_radius) == (0.1, 0.1, 0.05)
    assert obs.safety_distance == 0.15
    lagged = make(n_envs=1, robot=RobotSpec(velocity_tau=0.3), seed=1)
    assert lagged.cfg.shield_params.tau == 0.3
    with pytest.raises(ValueError, match="wall_margin"):
        EnvConfig(robot=RobotSpec(radius=0.2))


def test_determinism_for_a_seed() -> None:
    kw: dict[str, Any] = dict(n_envs=32, bearing_noise=0.02, distance_noise=0.01, dropout=0.2)
    a, b, c = make(seed=3, **kw), make(seed=3, **kw), make(seed=4, **kw)
    obs_a, _ = a.reset()
    obs_b, _ = b.reset()
    obs_c, _ = c.reset()
    np.testing.assert_array_equal(obs_a, obs_b)
    assert not np.array_equal(obs_a, obs_c)
    rng = np.random.default_rng(0)
    for _ in range(120):
        act = random_actions(rng, 32)
        out_a, out_b = a.step(act), b.step(act)
        for x, y in zip(out_a[:4], out_b[:4], strict=True):
            np.testing.assert_array_equal(x, y)
        np.testing.assert_array_equal(out_a[4]["final_obs"], out_b[4]["final_obs"])
    again, _ = a.reset(seed=11)
    np.testing.assert_array_equal(again, b.reset(seed=11)[0])


# ---------------------------------------------------------------------------------------------
# Episodes: auto-reset, terminated vs truncated
# ---------------------------------------------------------------------------------------------


def _starts_seen(env: FormationEnv, actions: Any, steps: int) -> list[tuple[float, ...]]:
    """The leader position and the offset of every episode start, in the order handed out."""
    env.reset(seed=5)
    seen = [tuple(r) for r in np.hstack([env.leader_position, env.offset])]
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(actions(env))
        done = np.flatnonzero(terminated | truncated)
        seen += [tuple(r) for r in np.hstack([env.leader_position, env.offset])[done]]
    return seen


def test_pooled_starts_are_the_unpooled_first_and_the_same_whatever_the_policy() -> None:
    """With ``start_pool`` (the default) the first reset's starts are those of a draw per reset,
    and every later start comes from the same stream in the same order, whichever episodes end
    when (no sensing randomisation here); the pool is refilled as it runs out."""
    pooled, unpooled = make(n_envs=16), make(n_envs=16, start_pool=False)
    np.testing.assert_array_equal(pooled.reset(seed=5)[0], unpooled.reset(seed=5)[0])
    rng = np.random.default_rng(1)
    a = _starts_seen(make(n_envs=16, max_steps=40), heading_to_target_actions, 200)
    b = _starts_seen(make(n_envs=16, max_steps=40), lambda e: random_actions(rng, 16), 200)
    assert min(len(a), len(b)) > 3 * 16  # refilled more than twice
    common = min(len(a), len(b))
    assert a[:common] == b[:common]
    # A draw per reset: the starts depend on which episodes ended when.
    c = _starts_seen(
        make(n_envs=16, max_steps=40, start_pool=False), heading_to_target_actions, 200
    )
    d = _starts_seen(
        make(n_envs=16, max_steps=40, start_pool=False), lambda e: random_actions(rng, 16), 200
    )
    assert c[:16] == d[:16] and c[: min(len(c), len(d))] != d[: min(len(c), len(d))]


def test_auto_reset_and_final_obs() -> None:
    env = make(n_envs=32, max_steps=5, encoding="polar")
    env.reset(seed=1)
    for t in range(1, 6):
        obs, _, terminated, truncated, info = env.step(heading_to_target_actions(env))
        done = terminated | truncated
        np.testing.assert_array_equal(info["_final_obs"], done)
        # Polar: obs[:, 3] is the target distance / 2 m (noise-free here).
        np.testing.assert_allclose(info["final_obs"][:, 3] * 2, info["target_distance"], atol=1e-6)
        np.testing.assert_allclose(obs[:, 3] * 2, env.target_distance, atol=1e-6)
        np.testing.assert_array_equal(info["final_obs"][~done], obs[~done])
        if t < 5:
            assert not truncated.any()
    assert done.all()
    assert truncated.sum() > 0 and np.all(info["episode_steps"][truncated] == 5)
    # Every episode restarted: the new episodes begin at their first step.
    assert np.all(env.target_distance >= 0.3 - 0.01)
    assert not np.allclose(info["final_obs"], obs)
    _, _, _, _, info = env.step(heading_to_target_actions(env))
    assert np.all(info["episode_steps"] == 1)


def test_terminated_and_truncated_kept_apart() -> None:
    env = make(n_envs=64, max_steps=60)
    env.reset(seed=2)
    rng = np.random.default_rng(2)
    seen_terminated = seen_truncated = 0
    for _ in range(200):
        act = np.where(
            rng.random(64) < 0.2, random_actions(rng, 64), heading_to_target_actions(env)
        )
        _, _, terminated, truncated, info = env.step(act)
        assert not np.any(terminated & truncated)
        np.testing.assert_array_equal(terminated, info["success"] | info["collision"])
        assert np.all(info["episode_steps"][truncated] == 60)
        assert np.all(info["episode_steps"][~truncated] <= 60)
        assert np.all(info["target_distance"][info["success"]] < 0.05)
        seen_terminated += int(terminated.sum())
        seen_truncated += int(truncated.sum())
    assert seen_terminated > 0 and seen_truncated > 0


def test_heading_to_target_reaches_without_obstacles() -> None:
    env = make(n_envs=100, n_others=0, n_obstacles=0, seed=5)
    out = first_episodes(env, heading_to_target_actions, seed=5)
    # Only the leader can be in the way (about 8 % of the episodes).
    assert out.success_rate >= 0.85
    last = out.distances[out.steps[out.success] - 1, np.flatnonzero(out.success)]
    assert np.all(last < 0.05)
    exclusive = out.success.astype(int) + out.collision + out.timeout
    np.testing.assert_array_equal(exclusive, 1)


def test_heading_to_target_in_a_hand_made_layout() -> None:
    env = make(n_envs=2, velocity_lag=False, leader_speed=1e-6)
    env.reset()
    # Target 0.503 m straight up (+y): heading 2; the leader far to the right.
    env.set_layout(0, leader=(2.0, 1.6), offset=(-1.0, 0.0), follower=(1.0, 1.097))
    env.set_layout(1, leader=(2.0, 1.6), offset=(-1.0, 0.0), follower=(1.5, 1.6))
    np.testing.assert_array_equal(heading_to_target_actions(env), [2, 4])
    steps = 0
    terminated = np.zeros(2, dtype=bool)
    while not terminated[0] and steps < 200:
        _, reward, terminated, _, info = env.step(np.array([2, 4]))
        steps += 1
    assert info["success"][0] and not info["collision"][0]
    assert steps == math.ceil((0.503 - 0.05) / (SPEED * DT))
    assert reward[0] == pytest.approx(0.1 * (100 * SPEED * DT - 0.1 + 10.0), rel=1e-5)


def test_tangent_heads_round_a_cylinder_in_the_way_and_straight_otherwise() -> None:
    """Target 0.6 m east (heading 0). A cylinder 0.25 m ahead on the line: its safe circle
    (0.06 + R + margin + buffer = 0.134 m) is seen at +-32 deg, so the tangent's best heading is
    45 deg off the line (heading 1, the left side on a tie), where heading-to-target keeps 0;
    off the line or behind the follower the cylinder changes nothing."""
    env = make(n_envs=3, velocity_lag=False, leader_speed=1e-6, shield=True)
    env.reset()
    lay: dict[str, Any] = {"leader": (2.0, 0.3), "offset": (-0.4, 0.7), "follower": (1.0, 1.0)}
    env.set_layout(0, **lay, obstacles=[(1.25, 1.0, 0.06)])
    env.set_layout(1, **lay, obstacles=[(1.25, 1.5, 0.06)])
    env.set_layout(2, **lay, obstacles=[(0.75, 1.0, 0.06)])
    np.testing.assert_array_equal(heading_to_target_actions(env), [0, 0, 0])
    np.testing.assert_array_equal(tangent_actions(env), [1, 0, 0])
    done = np.zeros(3, dtype=bool)
    success = np.zeros(3, dtype=bool)
    for _ in range(200):
        _, _, terminated, truncated, info = env.step(tangent_actions(env))
        assert not info["collision"][~done].any()
        success |= info["success"] & ~done
        done |= terminated | truncated
        if done.all():
            break
    assert success.all()


@pytest.mark.parametrize(
    ("layout", "action", "collides"),
    [
        ({"obstacles": [(1.09, 1.0, 0.05)]}, 0, True),  # 0.09 -> 0.084 < 0.0865
        ({"obstacles": [(1.09, 1.0, 0.05)]}, 4, False),
        ({"obstacles": [(1.09, 1.0, 0.05)]}, 2, False),  # passing: 0.0902 > 0.0865
        ({"others": [(1.0, 1.077)]}, 2, True),  # 0.077 -> 0.071 < 0.073
        ({"others": [(1.0, 1.077)]}, 6, False),
        ({"leader": (1.0, 0.923)}, 6, True),
        ({"follower": (R + 0.004, 1.0)}, 4, True),  # into the west wall
        ({"follower": (R + 0.004, 1.0)}, 0, False),
        ({"follower": (1.0, 2.0 - R - 0.004)}, 2, True),  # into the north wall
    ],
)
def test_collisions_detected(layout: dict[str, Any], action: int, collides: bool) -> None:
    env = make(n_envs=1, velocity_lag=False, leader_speed=1e-6)
    env.reset()
    kw: dict[str, Any] = {"leader": (2.0, 0.3), "offset": (0.0, 0.3), "follower": (1.0, 1.0)}
    kw.update(layout)
    env.set_layout(0, **kw)
    _, reward, terminated, truncated, info = env.step(np.array([action]))
    assert bool(info["collision"][0]) is collides
    assert bool(info["wall_collision"][0]) is (collides and "follower" in layout)
    assert bool(terminated[0]) is collides
    assert not truncated[0] and not info["success"][0]
    if collides:
        assert reward[0] < -0.9


# ---------------------------------------------------------------------------------------------
# Observation: the runtime's featurisation
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("encoding", ["polar", "cartesian"])
def test_features_equal_the_runtime_for_random_states(encoding: str) -> None:
    env = make(n_envs=48, encoding=encoding, seed=7)
    env.reset()
    rng = np.random.default_rng(7)
    for _ in range(40):
        obs, *_ = env.step(random_actions(rng, 48))
        for i in range(48):
            expected = encode(paper_features(runtime_observation(env, i)), encoding)
            np.testing.assert_allclose(obs[i], expected, atol=2e-6)


@pytest.mark.parametrize("state", ["paper", "extended"])
def test_features_equal_observations_with_sensing_errors(state: str) -> None:
    env = make(
        n_envs=32,
        state=state,
        bearing_noise=0.05,
        distance_noise=0.02,
        dropout=0.3,
        delay_steps=3,
        randomize_sensing=True,
        seed=8,
    )
    env.reset()
    rng = np.random.default_rng(8)
    for _ in range(30):
        obs, *_ = env.step(random_actions(rng, 32))
        for i, o in enumerate(env.observations()):
            np.testing.assert_allclose(obs[i], encode(features_of(o, state), "polar"), atol=2e-6)


def test_reference_velocity_estimate() -> None:
    env = make(n_envs=8, state="extended", seed=9)
    env.reset()
    np.testing.assert_array_equal(env.raw_features[:, 8:10], 0.0)  # none before two samples
    env.step(np.zeros(8, dtype=np.int64))
    v1 = env.leader_velocity
    np.testing.assert_allclose(env.raw_features[:, 8:10], v1, atol=1e-12)
    env.step(np.zeros(8, dtype=np.int64))
    beta = 1.0 - math.exp(-DT / 0.5)
    expected = v1 + beta * (env.leader_velocity - v1)
    np.testing.assert_allclose(env.raw_features[:, 8:10], expected, atol=1e-12)


def test_delay() -> None:
    fresh, late = make(n_envs=16, seed=10), make(n_envs=16, seed=10, delay_steps=3)
    history = [fresh.reset()[0]]
    late.reset()
    rng = np.random.default_rng(10)
    for t in range(1, 40):
        act = random_actions(rng, 16)
        obs, *_ = fresh.step(act)
        history.append(obs)
        delayed, *_, info = late.step(act)
        running = info["episode_steps"] >= 4  # no restart within the last 3 steps
        if t >= 3:
            np.testing.assert_array_equal(delayed[running], history[t - 3][running])


def test_sensing_noise_statistics() -> None:
    env = make(n_envs=4000, bearing_noise=0.02, distance_noise=0.01, seed=11)
    env.reset()
    rel = env.leader_position - env.follower_position
    raw = env.raw_features
    err_d = np.hypot(raw[:, 0], raw[:, 1]) - np.hypot(rel[:, 0], rel[:, 1])
    err_b = np.angle(np.exp(1j * (np.arctan2(raw[:, 1], raw[:, 0]) - np.arctan2(*rel.T[::-1]))))
    assert abs(err_d.mean()) < 0.001 and 0.009 < err_d.std() < 0.011
    assert abs(err_b.mean()) < 0.002 and 0.018 < err_b.std() < 0.022


def test_dropout_spares_the_leader() -> None:
    env = make(n_envs=400, dropout=0.5, seed=12)
    env.reset()
    _, _, present, _ = env.bodies
    observations = env.observations()
    seen = sum(len(o.obstacles) - 1 for o in observations)
    total = int(present[:, 1:].sum())
    assert total > 300
    assert 0.44 < seen / total < 0.56
    for o in observations:
        assert np.any(np.all(o.obstacles == o.reference, axis=1))


# ---------------------------------------------------------------------------------------------
# Dynamics and scenarios
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("lag", [True, False])
def test_velocity_lag(lag: bool) -> None:
    env = make(n_envs=1, velocity_lag=lag)
    env.reset()
    env.set_layout(0, leader=(2.0, 1.6), offset=(-1.0, 0.0), follower=(1.0, 1.0))
    env.step(np.array([0]))
    v = env.follower_velocity[0]
    moved = env.follower_position[0, 0] - 1.0
    if lag:
        assert 0.0 < v[0] < 0.9 * SPEED and moved < 0.6 * SPEED * DT
    else:
        assert v[0] == pytest.approx(SPEED) and moved == pytest.approx(SPEED * DT)


def test_reach_scenarios() -> None:
    env = make(n_envs=500, seed=13)
    _, info = env.reset()
    d = info["target_distance"]
    assert np.all((d >= 0.3 - 1e-9) & (d <= 1.5 + 1e-9))
    pos, radii, present, static = env.bodies
    f = env.follower_position
    gap = np.hypot(*(pos - f[:, None, :]).transpose(2, 0, 1)) - radii - R
    assert np.all(gap[present] > 0.0)  # nothing touches the follower at the start
    t = env.target_position
    to_target = np.hypot(*(pos - t[:, None, :]).transpose(2, 0, 1)) - radii - R
    assert np.all(to_target[present & static] > 0.0)  # every target is free of cylinders
    assert np.all((f > R) & (f < np.array([2.5, 2.0]) - R))
    assert np.all((radii[static & present] >= 0.04) & (radii[static & present] <= 0.1))
    others = present[:, 1:4].sum(axis=1)
    cylinders = present[:, 4:].sum(axis=1)
    assert set(others.tolist()) == {0, 1, 2, 3}
    assert set(cylinders.tolist()) == {0, 1, 2}
    slots = {
        (round(x, 6), round(y, 6))
        for name in BUILTIN
        for n in range(1, 5)
        for s in (0.25, 0.3, 0.35)
        for x, y in builtin(name, n, spacing=s).offsets
    }
    norm = np.hypot(env.offset[:, 0], env.offset[:, 1])
    uniform = (norm >= 0.2 - 1e-9) & (norm <= 0.5 + 1e-9)
    table = np.array([(round(x, 6), round(y, 6)) in slots for x, y in env.offset])
    assert np.all(uniform | table) and table.sum() > 150 and (~table).sum() > 150


def test_keep_starts_at_the_target() -> None:
    env = make(n_envs=64, task="keep", state="extended", seed=14)
    _, info = env.reset()
    np.testing.assert_allclose(info["target_distance"], 0.0, atol=1e-12)
    np.testing.assert_allclose(env.raw_features[:, 2:4], 0.0, atol=1e-12)
    np.testing.assert_allclose(env.follower_velocity, env.leader_velocity)
    np.testing.assert_allclose(env.raw_features[:, 8:10], env.leader_velocity)
    speed = np.hypot(env.leader_velocity[:, 0], env.leader_velocity[:, 1])
    np.testing.assert_allclose(speed, 0.08)


@pytest.mark.parametrize("path", ["circle", "square", "random"])
def test_keep_paths_move_at_leader_speed(path: str) -> None:
    env = make(n_envs=32, task="keep", keep_paths=(path,), seed=15)
    env.reset()
    rng = np.random.default_rng(15)
    for _ in range(150):
        before = env.leader_position
        env.step(random_actions(rng, 32))
        step = np.hypot(*(env.leader_position - before).T)
        running = env.target_distance > 0  # rows that were not just reset
        # The chord of a circle's arc and a square's corner cut the step a little.
        assert np.all(step[running] <= 0.08 * DT + 1e-9)
        assert np.mean(step[running] > 0.08 * DT * (1 - 1e-4)) > 0.9
        t = env.target_position
        assert np.all((t >= 0.15 - 0.01) & (t <= np.array([2.5, 2.0]) - 0.15 + 0.01))


def test_keep_ends_only_by_truncation_or_collision() -> None:
    env = make(n_envs=64, task="keep", max_steps=40, seed=16)
    env.reset()
    rng = np.random.default_rng(16)
    ended = 0
    for _ in range(120):
        _, _, terminated, truncated, info = env.step(random_actions(rng, 64))
        np.testing.assert_array_equal(terminated, info["collision"])
        np.testing.assert_array_equal(info["success"], truncated)
        ended += int(truncated.sum())
    assert ended > 0


# ---------------------------------------------------------------------------------------------
# Rewards inside the environment
# ---------------------------------------------------------------------------------------------


def test_paper_reaching_reward_in_env() -> None:
    env = make(n_envs=32, reward="paper", seed=17)
    env.reset()
    rng = np.random.default_rng(17)
    for _ in range(30):
        pos, radii, present, _ = env.bodies
        rel = pos - env.follower_position[:, None, :]
        surface = np.where(present, np.hypot(rel[..., 0], rel[..., 1]) - radii, np.inf)
        order = np.argsort(surface, axis=1, kind="stable")[:, :2]
        near = np.take_along_axis(rel, order[..., None], axis=1)
        ok = np.take_along_axis(present, order, axis=1)
        target = env.target_position - env.follower_position
        act = random_actions(rng, 32)
        expected = paper_reaching_reward(target, near, act, ok)
        _, reward, *_ = env.step(act)
        np.testing.assert_allclose(reward, expected, rtol=1e-6, atol=1e-6)


def test_paper_keeping_reward_in_env() -> None:
    env = make(n_envs=16, task="keep", reward="paper", seed=18)
    env.reset()
    rng = np.random.default_rng(18)
    for _ in range(20):
        target = env.target_position - env.follower_position
        act = random_actions(rng, 16)
        _, reward, *_ = env.step(act)
        np.testing.assert_allclose(reward, paper_keeping_reward(target, act), rtol=1e-6, atol=1e-6)


def test_shaped_reward_in_env() -> None:
    env = make(n_envs=32, seed=19)
    env.reset()
    rng = np.random.default_rng(19)
    for _ in range(60):
        prev = env.target_distance
        _, reward, _, _, info = env.step(random_actions(rng, 32))
        expected = shaped_reward(prev, info["target_distance"], info["collision"], info["success"])
        np.testing.assert_allclose(reward, expected, rtol=1e-6, atol=1e-7)


# ---------------------------------------------------------------------------------------------
# Heuristics on the same suite
# ---------------------------------------------------------------------------------------------


def test_baseline_actions_are_the_baseline_policy() -> None:
    env = make(n_envs=12, seed=20)
    env.reset()
    actions = baseline_actions(env)
    assert actions.shape == (12,) and actions.dtype == np.int64
    policy = BaselinePolicy()
    np.testing.assert_array_equal(actions, [policy.act(o) for o in env.observations()])
    heading = heading_to_target_actions(env)
    target = env.raw_features[:, 2:4]
    np.testing.assert_array_equal(heading, np.argmax(target @ HEADINGS.T, axis=1))


def test_baseline_beats_heading_straight() -> None:
    env = make(n_envs=60, seed=21)
    baseline = first_episodes(env, baseline_actions, seed=21)
    heading = first_episodes(env, heading_to_target_actions, seed=21)
    assert baseline.success_rate >= 0.85
    assert baseline.collision_rate <= 0.05
    assert heading.collision_rate > baseline.collision_rate + 0.15


@pytest.mark.parametrize("n_envs", [256, 1024])
def test_throughput(n_envs: int) -> None:
    """Measured and printed, not asserted (run with -s to see it)."""
    env = make(n_envs=n_envs)
    env.reset()
    actions = np.random.default_rng(0).integers(0, 8, size=(100, n_envs))
    start = time.perf_counter()
    for a in actions:
        env.step(a)
    rate = actions.size / (time.perf_counter() - start)
    print(f"\nFormationEnv n_envs={n_envs}: {rate:,.0f} transitions/s (random actions)")
    assert rate > 0


def test_first_episodes_are_paired_across_policies() -> None:
    """Two policies from the same seed meet the same first episodes: the leaders move alike
    in every env until its episode ends under either policy."""
    kw: dict[str, Any] = dict(n_envs=64, seed=22, bearing_noise=0.02, dropout=0.2)
    a, b = make(**kw), make(**kw)
    a.reset()
    b.reset()
    np.testing.assert_array_equal(a.leader_position, b.leader_position)
    rng = np.random.default_rng(22)
    live = np.ones(64, dtype=bool)
    ended_somewhere = False
    for _ in range(120):
        _, _, term_a, trunc_a, _ = a.step(heading_to_target_actions(a))
        _, _, term_b, trunc_b, _ = b.step(random_actions(rng, 64))
        live &= ~(term_a | trunc_a | term_b | trunc_b)
        ended_somewhere |= not live.all()
        np.testing.assert_array_equal(a.leader_position[live], b.leader_position[live])
        np.testing.assert_allclose(bearing_error(a)[live], bearing_error(b)[live], atol=1e-9)
    assert ended_somewhere and live.sum() > 0


def bearing_error(env: FormationEnv) -> np.ndarray:
    """The sensing noise on each follower's bearing to its leader [rad]."""
    raw = env.raw_features
    true = env.leader_position - env.follower_position
    diff = np.arctan2(raw[:, 1], raw[:, 0]) - np.arctan2(true[:, 1], true[:, 0])
    return np.angle(np.exp(1j * diff))


def test_the_expected_lead_follows_the_walks_decaying_persistence() -> None:
    """The walk's expected displacement over the time to go T: v tau (1 - exp(-T / tau)),
    tau = 2 / leader_turn_std^2, T the straight-line time to the target at the robot's speed;
    with no diffusion, v T (a constant-velocity intercept)."""
    for turn_std in (1.5, 0.0):
        env = make(n_envs=2, leader_turn_std=turn_std, velocity_lag=False)
        env.reset(seed=3)
        lay: dict[str, Any] = {"leader": (2.0, 1.0), "offset": (-0.5, 0.0)}
        env.set_layout(0, **lay, follower=(0.3, 1.0))  # 1.2 m to the target
        env.set_layout(1, **lay, follower=(1.44, 1.0))  # 0.06 m
        v = env.leader_velocity
        time_to_go = np.array([1.2, 0.06]) / SPEED
        tau = 2.0 / turn_std**2 if turn_std else math.inf
        scale = tau * -np.expm1(-time_to_go / tau) if turn_std else time_to_go
        np.testing.assert_allclose(expected_lead(env), v * scale[:, None], rtol=1e-9)
        if turn_std:  # however far the follower is: at most v tau
            assert np.hypot(*expected_lead(env)[0]) <= np.hypot(*v[0]) * tau


def test_the_lead_planner_aims_ahead_of_a_moving_target() -> None:
    """A target 1 m north of its follower, on a leader walking at 0.08 m/s without diffusion:
    crossing east, the lead planner aims v T = 0.67 m east of it (56 deg: heading 1, north-
    east) where the tangent planner heads due north (heading 2); walking north, away along
    the line, both head north."""
    env = make(n_envs=2, leader_turn_std=0.0, velocity_lag=False, leader_speed=0.08)
    env.reset(seed=1)
    for i, heading in enumerate((0.0, math.pi / 2)):
        env.set_layout(
            i, leader=(1.5, 2.0), offset=(0.0, 0.0), follower=(1.5, 1.0), leader_heading=heading
        )
    np.testing.assert_allclose(expected_lead(env)[0], [0.08 / SPEED, 0.0], atol=1e-12)
    np.testing.assert_array_equal(tangent_actions(env), [2, 2])
    np.testing.assert_array_equal(lead_actions(env), [1, 2])
