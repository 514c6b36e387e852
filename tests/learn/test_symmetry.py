"""The symmetry group of the tasks: transformed states are the states of transformed scenes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm.geometry import HEADINGS
from swarm.learn.apex import LearnerConfig, LearnerCore
from swarm.learn.ddqn import DDQNConfig
from swarm.learn.env import EnvConfig, FormationEnv
from swarm.learn.symmetry import (
    Augmenter,
    random_elements,
    transform_actions,
    transform_states,
)
from swarm.policy.base import Observation
from swarm.policy.features import encode, features_of
from swarm.policy.shield import shield_mask, with_mask


def _g(v: np.ndarray, k: int, reflect: bool) -> np.ndarray:
    """Reflect y -> -y (if asked), then rotate by k pi/4; v (..., 2)."""
    v = np.asarray(v, dtype=np.float64).copy()
    if reflect:
        v[..., 1] = -v[..., 1]
    c, s = math.cos(k * math.pi / 4), math.sin(k * math.pi / 4)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


def _transformed(obs: Observation, k: int, reflect: bool) -> Observation:
    return Observation(
        reference=_g(obs.reference, k, reflect),
        target=_g(obs.target, k, reflect),
        obstacles=_g(obs.obstacles, k, reflect),
        obstacle_radii=obs.obstacle_radii,
        reference_velocity=_g(obs.reference_velocity, k, reflect),
        own_velocity=_g(obs.own_velocity, k, reflect),
        mode=obs.mode,
        dt=obs.dt,
        speed=obs.speed,
        safety_distance=obs.safety_distance,
        obstacle_static=obs.obstacle_static,
        obstacle_velocities=_g(obs.obstacle_velocities, k, reflect),
        robot_radius=obs.robot_radius,
    )


def _encoded(obs: Observation, state: str, encoding: str, shield: bool) -> np.ndarray:
    x = encode(features_of(obs, state), encoding)
    return with_mask(x, shield_mask(obs)) if shield else x


def test_actions_follow_the_headings() -> None:
    for k in range(8):
        for reflect in (False, True):
            a = transform_actions(np.arange(8), k, reflect)
            want = _g(HEADINGS, k, reflect)
            np.testing.assert_allclose(HEADINGS[a], want, atol=1e-12)
    assert sorted(transform_actions(np.arange(8), 3, True).tolist()) == list(range(8))


@pytest.mark.parametrize(
    ("state", "encoding", "shield"),
    [
        ("paper", "polar", True),
        ("paper", "cartesian", True),
        ("paper", "unit", True),
        ("extended", "polar", False),
        ("extended", "unit", False),
    ],
)
def test_transformed_states_are_the_states_of_transformed_scenes(
    state: str, encoding: str, shield: bool
) -> None:
    env = FormationEnv(EnvConfig(n_envs=40, state=state, encoding=encoding, shield=shield, seed=4))
    env.reset()
    rng = np.random.default_rng(0)
    for _ in range(5):
        env.step(rng.integers(0, 8, 40))
    observations = env.observations()
    x = np.stack([_encoded(o, state, encoding, shield) for o in observations])
    np.testing.assert_allclose(x, env.last_obs, atol=1e-6)
    for k in range(8):
        for reflect in (False, True):
            got = transform_states(
                x,
                np.full(40, k),
                np.full(40, reflect),
                state=state,
                encoding=encoding,
                shield=shield,
            )
            want = np.stack(
                [
                    _encoded(_transformed(o, k, reflect), state, encoding, shield)
                    for o in observations
                ]
            )
            diff = got - want
            if encoding == "polar":  # angles are circular: -1 and 1 are the same direction
                diff[:, 0:8:2] = np.mod(diff[:, 0:8:2] + 1.0, 2.0) - 1.0
            np.testing.assert_allclose(diff, 0.0, atol=1e-5)


@pytest.mark.parametrize("encoding", ["polar", "cartesian", "unit"])
def test_the_fast_augmenter_applies_the_same_transforms(encoding: str) -> None:
    rng = np.random.default_rng(5)
    aug = Augmenter("paper", encoding, True, seed=3)
    d = aug.size
    obs = rng.uniform(-1, 1, (50, d)).astype(np.float32)
    nxt = rng.uniform(-1, 1, (50, d)).astype(np.float32)
    obs[:, -8:] = rng.random((50, 8)) < 0.5
    nxt[:, -8:] = rng.random((50, 8)) < 0.5
    act = rng.integers(0, 8, 50)
    o2, n2, a2 = aug(obs, nxt, act)
    k, reflect = random_elements(np.random.default_rng(3), 50)  # the augmenter's draws
    layout = dict(state="paper", encoding=encoding, shield=True)
    np.testing.assert_allclose(o2, transform_states(obs, k, reflect, **layout), atol=1e-6)
    np.testing.assert_allclose(n2, transform_states(nxt, k, reflect, **layout), atol=1e-6)
    assert a2.tolist() == transform_actions(act, k, reflect).tolist()


def test_an_augmenting_learner_trains_on_transformed_batches() -> None:
    cfg = LearnerConfig(
        replay_capacity=1000,
        learning_starts=64,
        ddqn=DDQNConfig(obs_size=16, masked=True),
        augment=True,
        shield=True,
    )
    core = LearnerCore(cfg)
    rng = np.random.default_rng(1)
    n = 200
    obs = rng.uniform(-1, 1, (n, 16)).astype(np.float32)
    obs[:, 8:] = 1.0
    core.ingest(
        {
            "obs": obs,
            "action": rng.integers(0, 8, n),
            "reward": rng.normal(size=n).astype(np.float32),
            "next_obs": obs,
            "discount": np.full(n, 0.9, np.float32),
            "priority": np.ones(n, np.float32),
        }
    )
    assert all(np.isfinite(core.update()) for _ in range(5))
    with pytest.raises(ValueError):
        transform_states(obs[:, :10], 0, False, state="paper", encoding="polar", shield=True)
