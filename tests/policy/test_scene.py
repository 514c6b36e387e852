"""Tests of the plain-float path of one tick (:class:`Scene`): it gives what the array path of
:class:`Observation` gives, mask, features and action, on random scenes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm.learn.numpy_mlp import init_params
from swarm.policy.base import Observation, Scene, scene_actor
from swarm.policy.baseline import BaselineParams, BaselinePolicy, predicted_clearance
from swarm.policy.dqn import DQNPolicy
from swarm.policy.features import ENCODINGS, STATE_KINDS, encode, features_of, scene_features
from swarm.policy.registry import model_path
from swarm.policy.shield import ShieldParams, scene_clearance, scene_mask, shield_mask
from swarm.robot import RobotSpec

R = 0.0365


def pair(rng: np.random.Generator, scale: float) -> tuple[float, float]:
    x, y = rng.uniform(-scale, scale, 2)
    return float(x), float(y)


def random_scene(rng: np.random.Generator, robot: RobotSpec | None = None) -> Scene:
    """A scene of 0..7 bodies within 0.35 m (many within the shield's reach), some of them
    cylinders; the reference among them most of the time, sometimes a body of its own at a
    tie of surface distances with another."""
    k = int(rng.integers(0, 8))
    bodies = [pair(rng, 0.35) for _ in range(k)]
    radii = [float(rng.choice([R, 0.05, 0.1])) for _ in range(k)]
    static = [bool(rng.random() < 0.3) for _ in range(k)]
    if k >= 2 and rng.random() < 0.1:  # a mirror image: the same surface distance
        bodies[1], radii[1] = (bodies[0][1], bodies[0][0]), radii[0]
    index: int | None = None
    if k and rng.random() < 0.8:
        index = int(rng.integers(0, k))
        static[index] = False
        reference = bodies[index]
    else:
        reference = pair(rng, 0.35)
    velocities: tuple[tuple[float, float], ...] = ()
    if rng.random() < 0.5:  # the other robots' estimated velocities (cylinders at rest)
        velocities = tuple((0.0, 0.0) if st else pair(rng, 0.12) for st in static)
    return Scene(
        reference,
        pair(rng, 0.4),
        tuple(bodies),
        tuple(radii),
        tuple(static),
        index,
        pair(rng, 0.1),
        pair(rng, 0.12),
        "reach" if rng.random() < 0.5 else "keep",
        robot if robot is not None else RobotSpec(),
        velocities,
    )


def scenes(n: int, seed: int, robot: RobotSpec | None = None) -> list[Scene]:
    rng = np.random.default_rng(seed)
    return [random_scene(rng, robot) for _ in range(n)]


def test_a_scene_is_the_observation_of_its_arguments() -> None:
    sc = scenes(1, 1)[0]
    obs = sc.observation()
    assert isinstance(obs, Observation)
    assert obs.target == pytest.approx(sc.target)
    assert obs.mode == sc.mode and obs.dt == sc.robot.dt
    assert len(obs.obstacles) == len(sc.bodies)
    assert sc.with_mode("keep").mode == "keep" and sc.with_mode("keep").bodies == sc.bodies


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"reference": (math.nan, 0.0)}, "not finite"),
        ({"own_velocity": (0.0, math.inf)}, "not finite"),
        ({"bodies": ((0.1, math.nan),)}, "finite"),
        ({"radii": (-0.1,)}, "obstacle_radii"),
        ({"mode": "lost"}, "mode"),
        ({"reference_index": 1}, "reference_index"),
        ({"velocities": ((0.0, math.nan),), "reference_index": None}, "finite"),
        ({"velocities": ((0.0, 0.0), (0.0, 0.0))}, "velocities"),
    ],
)
def test_a_scene_refuses_what_build_observation_refuses(
    change: dict[str, object], message: str
) -> None:
    fields: dict[str, object] = dict(
        reference=(0.2, 0.1),
        offset=(0.0, -0.3),
        bodies=((0.2, 0.1),),
        radii=(R,),
        static=(False,),
        reference_index=0,
        reference_velocity=(0.0, 0.0),
        own_velocity=(0.0, 0.0),
        mode="reach",
        robot=RobotSpec(),
    )
    fields.update(change)
    sc = Scene(**fields)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=message):
        sc.check()
    with pytest.raises(ValueError, match=message):
        sc.observation()
    with pytest.raises(ValueError, match=message):
        DQNPolicy(model_path("", "reach")).act_scene(sc)


def test_the_scene_mask_is_the_observation_mask() -> None:
    params = ShieldParams()
    pruned = 0
    for sc in scenes(3000, 2):
        obs = sc.observation()
        assert scene_mask(sc, params) == shield_mask(obs, params).tolist()
        # Where a heading is unsafe the clearance is the same number; elsewhere both are >= 0
        # (a body that cannot come near is skipped: inf).
        full = predicted_clearance(obs, BaselineParams(tau=params.tau))
        fast = scene_clearance(sc, params)
        for a in range(8):
            if full[a] < 0:
                assert fast[a] == full[a]
            else:
                assert fast[a] >= 0
        pruned += sum(c == math.inf for c in fast) and len(sc.bodies) > 0
    assert pruned > 100  # the skipping is exercised


def test_the_scene_mask_follows_the_robot_spec() -> None:
    robot = RobotSpec(speed=0.3, control_hz=10.0, safety_distance=0.2, radius=0.05)
    params = ShieldParams(tau=0.3, lookahead_steps=3, substeps=3)
    for sc in scenes(500, 3, robot):
        assert scene_mask(sc, params) == shield_mask(sc.observation(), params).tolist()


@pytest.mark.parametrize("kind", STATE_KINDS)
@pytest.mark.parametrize("encoding", ENCODINGS)
def test_the_scene_features_are_the_encoded_observation(kind: str, encoding: str) -> None:
    for sc in scenes(600, 4):
        want = encode(features_of(sc.observation(), kind), encoding)
        got = np.array(scene_features(sc, kind, encoding), dtype=np.float32)
        assert np.array_equal(got, want)


def test_the_shipped_models_act_the_same_on_a_scene() -> None:
    """Two copies of each model, one on the scenes, one on their observations: the reach
    model's stall escape keeps state, so each copy sees every scene once."""
    for name in ("reach", "keep"):
        fast, slow = DQNPolicy(model_path("", name)), DQNPolicy(model_path("", name))
        for sc in scenes(1500, 5):
            assert fast.act_scene(sc) == slow.act(sc.observation())


@pytest.mark.parametrize(("state", "encoding"), [("extended", "polar"), ("paper", "cartesian")])
def test_an_unshielded_model_acts_the_same_on_a_scene(state: str, encoding: str) -> None:
    size = 10 if state == "extended" else 8
    policy = DQNPolicy(
        (init_params(size, (32, 32), 8, seed=3), {"state": state, "encoding": encoding})
    )
    for sc in scenes(800, 6):
        assert policy.act_scene(sc) == policy.act(sc.observation())


def test_a_policy_without_a_scene_path_acts_on_the_observation() -> None:
    baseline = BaselinePolicy()
    act = scene_actor(baseline)
    for sc in scenes(100, 8):
        assert act(sc) == baseline.act(sc.observation())
    policy = DQNPolicy(model_path("", "reach"))
    assert scene_actor(policy) == policy.act_scene


def test_the_scene_of_a_lone_follower_allows_every_heading() -> None:
    sc = Scene(
        (1.0, 0.0), (0.0, 0.0), (), (), (), None, (0.0, 0.0), (0.0, 0.0), "reach", RobotSpec()
    )
    assert scene_clearance(sc) == [math.inf] * 8
    assert scene_mask(sc) == [True] * 8
    assert shield_mask(sc.observation()).all()


def test_a_body_just_outside_the_reach_is_skipped_and_one_inside_is_not() -> None:
    robot = RobotSpec()
    horizon = 4 * robot.dt  # the default lookahead
    edge = robot.safety_distance + robot.speed * horizon

    def one_robot_at(y: float) -> Scene:
        return Scene(
            (1.0, 0.0), (0.0, 0.0), ((0.0, y),), (R,), (False,), None, (0.0, 0.0), (0.0, 0.0),
            "reach", robot,
        )  # fmt: skip

    far, near = one_robot_at(edge + 1e-6), one_robot_at(edge - 1e-3)
    assert scene_clearance(far) == [math.inf] * 8
    fast = scene_clearance(near)
    assert max(fast) < math.inf  # computed, not skipped
    assert fast == pytest.approx(predicted_clearance(near.observation(), BaselineParams()).tolist())
