"""Tests of the observation, its featurisation and the policy protocol."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm.policy.base import (
    DEFAULT_FAR,
    Observation,
    Policy,
    build_observation,
    extended_features,
    far_placeholder,
    paper_features,
    surface_order,
)
from swarm.policy.baseline import BaselinePolicy


def make_obs(**kw: object) -> Observation:
    args: dict[str, object] = dict(
        reference=(0.3, 0.1),
        target=(0.3, -0.2),
        obstacles=np.zeros((0, 2)),
        obstacle_radii=np.zeros(0),
        reference_velocity=(0.08, 0.0),
        own_velocity=(0.0, 0.0),
        mode="reach",
        dt=0.05,
    )
    args.update(kw)
    return Observation(**args)  # type: ignore[arg-type]


def rot(a: float) -> np.ndarray:
    return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])


def test_observation_validates_and_freezes() -> None:
    obs = make_obs(obstacles=[(0.3, 0.1)], obstacle_radii=[0.0365])
    assert obs.obstacles.shape == (1, 2)
    assert obs.obstacle_static.tolist() == [False]  # default: robots
    assert obs.obstacle_velocities.tolist() == [[0.0, 0.0]]  # default: at rest
    with pytest.raises(ValueError):
        obs.obstacles[0, 0] = 1.0  # read-only
    with pytest.raises(ValueError, match="reference"):
        make_obs(reference=(1.0, 2.0, 3.0))
    with pytest.raises(ValueError, match="obstacle_radii"):
        make_obs(obstacles=[(0.3, 0.1)], obstacle_radii=[0.1, 0.2])
    with pytest.raises(ValueError, match="mode"):
        make_obs(mode="lost")
    with pytest.raises(ValueError, match="dt"):
        make_obs(dt=0.0)
    with pytest.raises(ValueError, match="finite"):
        make_obs(obstacles=[(math.nan, 0.0)], obstacle_radii=[0.0])


def test_build_observation_sorts_by_surface_distance_and_marks_reference() -> None:
    reference = np.array([0.25, 0.0])
    # centre distances 0.25 (robot), 0.40 (cylinder r 0.3 -> surface 0.10), 0.20 (robot)
    bodies = np.array([reference, (0.0, 0.4), (-0.2, 0.0)])
    radii = np.array([0.0365, 0.3, 0.0365])
    obs = build_observation(
        reference,
        (0.0, -0.3),
        bodies,
        radii,
        static=[False, True, False],
        reference_index=0,
        reference_velocity=(0.05, 0.02),
        mode="keep",
    )
    assert obs.obstacles.tolist() == [[0.0, 0.4], [-0.2, 0.0], [0.25, 0.0]]
    assert obs.obstacle_static.tolist() == [True, False, False]
    assert obs.obstacle_velocities.tolist() == [[0.0, 0.0], [0.0, 0.0], [0.05, 0.02]]
    assert np.allclose(obs.target, (0.25, -0.3))
    assert np.all(np.diff(obs.surface_distances) >= 0)
    assert surface_order(bodies, radii).tolist() == [1, 2, 0]


def test_build_observation_checks_and_freezes_what_it_builds() -> None:
    """Its own checks stand in for the observation's: the same observation as the checked
    constructor gives, read-only, sharing nothing with its inputs, and bad input refused."""
    bodies = np.array([(0.25, 0.0), (0.0, 0.4)])
    radii = np.array([0.0365, 0.3])
    static = np.array([False, True])
    ref, offset = np.array([0.25, 0.0]), np.array([0.0, -0.3])
    obs = build_observation(ref, offset, bodies, radii, static=static, reference_index=0,
                            reference_velocity=(0.05, 0.02), own_velocity=(0.01, 0.0))  # fmt: skip
    checked = Observation(
        reference=obs.reference, target=obs.target, obstacles=obs.obstacles,
        obstacle_radii=obs.obstacle_radii, reference_velocity=obs.reference_velocity,
        own_velocity=obs.own_velocity, mode=obs.mode, dt=obs.dt, speed=obs.speed,
        safety_distance=obs.safety_distance, obstacle_static=obs.obstacle_static,
        obstacle_velocities=obs.obstacle_velocities, robot_radius=obs.robot_radius,
    )  # fmt: skip
    for name in ("reference", "target", "obstacles", "obstacle_radii", "reference_velocity",
                 "own_velocity", "obstacle_static", "obstacle_velocities"):  # fmt: skip
        got, want = getattr(obs, name), getattr(checked, name)
        assert got.dtype == want.dtype and got.shape == want.shape, name
        np.testing.assert_array_equal(got, want, err_msg=name)
        assert not got.flags.writeable, name
        for given in (bodies, radii, static, ref, offset):
            assert not np.shares_memory(got, given), name
    ref[0] = bodies[0, 0] = radii[0] = 9.0  # the caller's arrays change: the observation not
    assert obs.reference[0] == 0.25 and 9.0 not in obs.obstacles and 9.0 not in obs.obstacle_radii
    empty = (np.zeros((0, 2)), np.zeros(0))
    with pytest.raises(ValueError, match="finite"):
        build_observation((0.3, 0.0), (0.0, 0.0), [(math.nan, 0.0)], [0.0])
    with pytest.raises(ValueError, match="obstacle_radii"):
        build_observation((0.3, 0.0), (0.0, 0.0), [(0.2, 0.0)], [-0.1])
    with pytest.raises(ValueError, match="reference"):
        build_observation((math.inf, 0.0), (0.0, 0.0), *empty)
    with pytest.raises(ValueError, match="offset"):
        build_observation((0.3, 0.0), (0.0, 0.0, 1.0), *empty)
    with pytest.raises(ValueError, match="own_velocity"):
        build_observation((0.3, 0.0), (0.0, 0.0), *empty, own_velocity=(math.nan, 0.0))
    with pytest.raises(ValueError, match="mode"):
        build_observation((0.3, 0.0), (0.0, 0.0), *empty, mode="lost")  # type: ignore[arg-type]


def test_paper_features_layout_and_nearest_two() -> None:
    obs = make_obs(
        obstacles=[(0.2, 0.0), (0.0, 0.5), (1.0, 1.0)],
        obstacle_radii=[0.0365, 0.0365, 0.0365],
    )
    f = paper_features(obs)
    assert f.shape == (8,)
    assert f.tolist() == pytest.approx([0.3, 0.1, 0.3, -0.2, 0.2, 0.0, 0.0, 0.5])


@pytest.mark.parametrize("k", [0, 1])
def test_missing_obstacles_get_the_far_placeholder(k: int) -> None:
    obs = make_obs(obstacles=[(0.2, 0.0)][:k], obstacle_radii=[0.0365][:k])
    f = paper_features(obs)
    assert f.shape == (8,)
    behind = -DEFAULT_FAR * obs.target / np.linalg.norm(obs.target)
    for i in range(k, 2):
        assert f[4 + 2 * i : 6 + 2 * i] == pytest.approx(behind)
        assert np.linalg.norm(f[4 + 2 * i : 6 + 2 * i]) == pytest.approx(DEFAULT_FAR)
    if k:
        assert f[4:6].tolist() == [0.2, 0.0]
    assert paper_features(obs, far=9.0)[6:8] == pytest.approx(behind * 9.0 / DEFAULT_FAR)


def test_placeholder_for_a_zero_target_vector() -> None:
    assert far_placeholder(np.zeros(2)).tolist() == [-DEFAULT_FAR, 0.0]


def test_extended_features_append_reference_velocity() -> None:
    obs = make_obs(obstacles=[(0.2, 0.0)], obstacle_radii=[0.0365])
    f = extended_features(obs)
    assert f.shape == (10,)
    assert np.array_equal(f[:8], paper_features(obs))
    assert f[8:].tolist() == [0.08, 0.0]


def test_features_rotate_with_the_scene() -> None:
    """Rotation equivariance, placeholders included."""
    obs = make_obs(obstacles=[(0.2, 0.05)], obstacle_radii=[0.0365], reference_velocity=(0.1, 0))
    r = rot(0.7)
    turned = make_obs(
        reference=r @ obs.reference,
        target=r @ obs.target,
        obstacles=[r @ obs.obstacles[0]],
        obstacle_radii=[0.0365],
        reference_velocity=r @ obs.reference_velocity,
    )
    expected = (r @ extended_features(obs).reshape(5, 2).T).T.reshape(-1)
    assert extended_features(turned) == pytest.approx(expected)


def test_baseline_satisfies_the_policy_protocol() -> None:
    policy: Policy = BaselinePolicy()
    assert isinstance(policy.name, str) and policy.name
    policy.reset()
    assert 0 <= policy.act(make_obs()) < 8
