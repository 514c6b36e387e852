"""Tests of the follower controller: sense handling, modes, estimates, and closed loops.

The closed loops are pure numpy, no network: point masses with a first-order velocity loop
(tau 0.15 s, acceleration limit 1.5 m/s^2), 20 Hz control, exact relative sensing built with
``swarm.messages.entry``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import pytest

from swarm.config import ConfigError, FollowerConfig
from swarm.follower import (
    Decision,
    FirstOrderVelocityModel,
    FollowerController,
    reference_filter,
)
from swarm.geometry import HEADINGS, bearing_distance
from swarm.messages import Sense, SenseEntry, entry
from swarm.policy.base import Observation
from swarm.policy.baseline import BaselineParams, BaselinePolicy

R = 0.0365
T0 = 1_000.0  # clock origin [s]: stamps are Unix-like, never 0
DT = 0.05


# --------------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------------


class Recorder:
    """A policy that always goes +x and records what it was shown."""

    name = "recorder"

    def __init__(self) -> None:
        self.seen: list[Observation] = []
        self.resets = 0

    def act(self, obs: Observation) -> int:
        self.seen.append(obs)
        return 0

    def reset(self) -> None:
        self.resets += 1


def sense(stamp: float, entries: Sequence[SenseEntry], robot: str = "f1", seq: int = 0) -> Sense:
    return Sense(seq=seq, t=stamp, robot=robot, stamp=stamp, entries=tuple(entries))


def leader_at(dx: float, dy: float) -> SenseEntry:
    b, d = bearing_distance(dx, dy)
    return entry("leader", b, d, leader=True)


def controller(
    policy: Recorder | None = None, predict_to_now: bool = True, **cfg: object
) -> FollowerController:
    args: dict[str, object] = dict(id="f1", offset=(0.0, -0.3), follow="leader")
    args.update(cfg)
    return FollowerController(
        FollowerConfig(**args),  # type: ignore[arg-type]
        policy or Recorder(),
        predict_to_now=predict_to_now,
    )


@dataclass
class Run:
    """What a closed-loop simulation measured."""

    reach_time: list[float | None]
    min_separation: float
    errors: np.ndarray  # (n, followers) target errors [m] at the ticks after all reached
    velocity_errors: np.ndarray  # (n, followers) |v_ref estimate - truth| [m/s], same ticks
    final_modes: list[str]
    decisions: list[list[Decision]] = field(default_factory=list)


def simulate(
    leader: Callable[[float], tuple[np.ndarray, np.ndarray]],
    offsets: Sequence[tuple[float, float]],
    starts: Sequence[tuple[float, float]],
    duration: float,
    *,
    tau: float = 0.15,
    accel_limit: float = 1.5,
    substeps: int = 10,
    params: BaselineParams | None = None,
) -> Run:
    """Leader on a prescribed path (position, velocity of time [s]) and baseline followers."""
    n = len(offsets)
    ids = [f"f{i + 1}" for i in range(n)]
    names = ["leader", *ids]
    ctrls = [
        FollowerController(FollowerConfig(id=i, offset=o), BaselinePolicy(params))
        for i, o in zip(ids, offsets, strict=True)
    ]
    pos = np.array(starts, dtype=float)
    vel = np.zeros((n, 2))
    cmd = np.zeros((n, 2))
    off = np.array(offsets, dtype=float)
    reach: list[float | None] = [None] * n
    errors, v_errors, decisions = [], [], []
    min_sep = math.inf
    h = DT / substeps
    t = 0.0
    for k in range(round(duration / DT)):
        lp, lv = leader(t)
        bodies = np.vstack([lp[None], pos])
        row = []
        for i, ctl in enumerate(ctrls):
            entries = [
                entry(name, *bearing_distance(*(bodies[j] - pos[i])), leader=(j == 0))
                for j, name in enumerate(names)
                if j != i + 1
            ]
            ctl.observe(sense(T0 + t, entries, robot=ids[i], seq=k), T0 + t)
            d = ctl.decide(T0 + t)
            row.append(d)
            cmd[i] = (d.vx, d.vy)
            if d.mode == "keep" and reach[i] is None:
                reach[i] = t
        decisions.append(row)
        if all(r is not None for r in reach):
            errors.append(np.linalg.norm(lp + off - pos, axis=1))
            v_errors.append([np.linalg.norm(c.reference_velocity - lv) for c in ctrls])
        for _ in range(substeps):
            acc = (cmd - vel) / tau
            norm = np.linalg.norm(acc, axis=1, keepdims=True)
            acc = np.where(norm > accel_limit, acc * accel_limit / np.maximum(norm, 1e-12), acc)
            vel = vel + acc * h
            pos = pos + vel * h
            t += h
            everyone = np.vstack([leader(t)[0][None], pos])
            gaps = np.linalg.norm(everyone[:, None] - everyone[None], axis=-1)
            gaps[np.arange(n + 1), np.arange(n + 1)] = np.inf
            min_sep = min(min_sep, float(gaps.min()))
    return Run(
        reach,
        min_sep,
        np.array(errors).reshape(-1, n),
        np.array(v_errors).reshape(-1, n),
        [c.mode for c in ctrls],
        decisions,
    )


def circle(
    centre: tuple[float, float] = (1.25, 1.0), radius: float = 0.5, speed: float = 0.08
) -> Callable[[float], tuple[np.ndarray, np.ndarray]]:
    w = speed / radius

    def at(t: float) -> tuple[np.ndarray, np.ndarray]:
        c, s = math.cos(w * t), math.sin(w * t)
        return np.array(centre) + radius * np.array([c, s]), speed * np.array([-s, c])

    return at


# --------------------------------------------------------------------------------------------
# Closed loops
# --------------------------------------------------------------------------------------------


def test_closed_loop_circle_three_followers() -> None:
    offsets = [(0.0, -0.3), (-0.26, 0.15), (0.26, 0.15)]
    # leader starts at (1.75, 1.0) heading +y; f1 starts on the far side of the leader from its
    # target (it has to go round it), all 0.7-0.8 m from their targets
    starts = [(1.75, 1.5), (0.9, 0.8), (2.3, 0.5)]
    lead = circle()
    p0 = lead(0.0)[0]
    distances = [float(np.hypot(*(p0 + o - s))) for o, s in zip(offsets, starts, strict=True)]
    assert all(0.5 <= d <= 1.0 for d in distances)
    run = simulate(lead, offsets, starts, 60.0)
    err = run.errors
    print(
        f"\nclosed loop (circle r 0.5 m, 0.08 m/s, 3 followers): reach times "
        f"{[None if r is None else round(r, 2) for r in run.reach_time]} s, "
        f"min separation {run.min_separation:.4f} m, steady-state error after all reached "
        f"mean {err.mean():.4f} m, p95 {np.percentile(err, 95):.4f} m, max {err.max():.4f} m; "
        f"after +10 s mean {err[200:].mean():.4f} m, p95 {np.percentile(err[200:], 95):.4f} m; "
        f"reference-velocity error mean {run.velocity_errors[200:].mean():.4f} m/s"
    )
    assert all(r is not None and r < 40.0 for r in run.reach_time)
    assert run.min_separation > 2 * R
    assert err.mean() < 0.02
    assert err[200:].mean() < 0.01
    assert run.final_modes == ["keep"] * 3
    # the reference-velocity estimate converges to the leader's true velocity (0.08 m/s)
    assert run.velocity_errors[200:].mean() < 0.01
    assert run.velocity_errors[200:].max() < 0.02


def test_head_on_followers_do_not_collide() -> None:
    """Two followers whose targets lie behind each other on one line."""
    still = (np.array([0.0, 1.0]), np.zeros(2))
    offsets = [(0.5, -1.0), (-0.5, -1.0)]
    run = simulate(lambda t: still, offsets, [(-0.5, 0.0), (0.5, 0.0)], 25.0)
    print(f"\nhead-on: reach times {run.reach_time} s, min separation {run.min_separation:.4f} m")
    assert run.min_separation > 2 * R
    assert all(r is not None and r < 20.0 for r in run.reach_time)
    assert run.errors[-1].max() < 0.01


@pytest.mark.parametrize("offset_y", [0.0, 0.004])
def test_head_on_safety_filter_alone_prevents_collision(offset_y: float) -> None:
    """Without repulsion only the safety filter stands between them: they stop, not collide."""
    still = (np.array([0.0, 1.0]), np.zeros(2))
    offsets = [(0.5, -1.0), (-0.5, -1.0)]
    starts = [(-0.5, 0.0), (0.5, offset_y)]
    run = simulate(lambda t: still, offsets, starts, 15.0, params=BaselineParams(repulsion_gain=0))
    print(f"\nhead-on, safety filter only: min separation {run.min_separation:.4f} m")
    assert run.min_separation > 2 * R


# --------------------------------------------------------------------------------------------
# Sense handling and modes
# --------------------------------------------------------------------------------------------


def test_lost_reference_gives_zero_velocity() -> None:
    ctl = controller(reference_coast=0.0)  # a message without the reference: lost at once
    ctl.observe(sense(T0, [leader_at(0.5, 0.5)]), T0)
    assert ctl.decide(T0).mode == "reach"
    other = entry("f2", 0.0, 0.4)
    assert ctl.observe(sense(T0 + DT, [other]), T0 + DT)
    d = ctl.decide(T0 + DT)
    assert (d.vx, d.vy, d.action, d.mode, d.target_distance) == (0.0, 0.0, None, "lost", None)
    assert d.source_stamp == T0 + DT
    assert ctl.counters["lost_ticks"] == 1


@pytest.mark.parametrize("kalman", [False, True])
def test_a_message_that_misses_the_reference_coasts_then_is_lost(kalman: bool) -> None:
    """The reference predicted from its last sight by its velocity (the other bodies as
    sensed), for up to ``reference_coast``; then lost."""
    args: dict[str, object] = dict(id="f1", offset=(0.0, -0.3), follow="leader")
    cfg = FollowerConfig(reference_coast=0.25, **args)  # type: ignore[arg-type]
    policy = Recorder()
    kf = reference_filter(cfg) if kalman else None
    ctl = FollowerController(cfg, policy, reference_filter=kf, predict_to_now=False)
    v = np.array([0.08, 0.0])
    # The leader 0.5 m ahead moving at v; the recorder drives +x at 0.12 m/s.
    me, leader = np.zeros(2), np.array([0.5, 0.0])
    for k in range(40):
        t = T0 + k * DT
        ctl.observe(sense(t, [leader_at(*(leader - me))]), t)
        d = ctl.decide(t)
        me, leader = me + ctl.own_velocity(t) * DT, leader + v * DT
    other = entry("f2", math.pi / 2, 0.4)
    for k in range(40, 44):  # 0.2 s of messages without the leader
        t = T0 + k * DT
        assert ctl.observe(sense(t, [other]), t)
        d = ctl.decide(t)
        assert d.mode != "lost" and d.action == 0, k
        obs = policy.seen[-1]
        assert np.linalg.norm(obs.reference - (leader - me)) < 0.01, k  # predicted
        assert len(obs.obstacles) == 2  # f2 as sensed, and the predicted leader
        me, leader = me + ctl.own_velocity(t) * DT, leader + v * DT
    t = T0 + 46 * DT  # 0.35 s since the last sight
    ctl.observe(sense(t, [other]), t)
    d = ctl.decide(t)
    assert d.mode == "lost" and (d.vx, d.vy) == (0.0, 0.0)


def test_the_kalman_estimate_is_closer_than_the_raw_sensing_under_noise() -> None:
    """A leader on a circle sensed with 2 cm of noise: the filtered reference vector is within
    about half the raw error and its velocity within 2 cm/s of the truth."""
    cfg = FollowerConfig(id="f1", offset=(0.0, -0.3), follow="leader")
    rng = np.random.default_rng(0)
    ctl = FollowerController(cfg, Recorder(), reference_filter=reference_filter(cfg))
    raw_err, kf_err, v_err = [], [], []
    me = np.zeros(2)
    for k in range(400):
        t = T0 + k * DT
        a = 0.16 * k * DT  # 0.08 m/s on a circle of radius 0.5 m
        leader = np.array([0.5 * math.cos(a), 0.5 * math.sin(a)]) + np.array([1.0, 0.0])
        truth = leader - me
        noisy = truth + rng.normal(0.0, 0.02, 2)
        ctl.observe(sense(t, [leader_at(*noisy)]), t)
        ctl.decide(t)
        me = me + ctl.own_velocity(t) * DT
        if k > 100:
            est = ctl._latest.reference  # type: ignore[union-attr]
            raw_err.append(np.linalg.norm(noisy - truth))
            kf_err.append(np.linalg.norm(est - truth))
            lv = 0.08 * np.array([-math.sin(a), math.cos(a)])
            v_err.append(np.linalg.norm(ctl.reference_velocity - lv))
    assert np.mean(kf_err) < 0.5 * np.mean(raw_err)
    assert np.mean(v_err) < 0.02


def test_bad_reference_filter_options_are_refused() -> None:
    with pytest.raises(ConfigError, match="--reference-filter"):
        FollowerConfig(reference_filter="median")
    with pytest.raises(ConfigError, match="--reference-coast"):
        FollowerConfig(reference_coast=0.6, sense_timeout=0.5)
    with pytest.raises(ConfigError, match="--reference-noise"):
        FollowerConfig(reference_noise=0.0)
    assert reference_filter(FollowerConfig(reference_filter="lowpass")) is None


def test_no_sense_at_all_is_lost() -> None:
    d = controller().decide(T0)
    assert (d.vx, d.vy, d.action, d.mode, d.source_stamp) == (0.0, 0.0, None, "lost", None)


def test_sense_timeout_makes_it_lost() -> None:
    ctl = controller(sense_timeout=0.5)
    ctl.observe(sense(T0, [leader_at(0.5, 0.5)]), T0)
    assert ctl.decide(T0 + 0.49).mode == "reach"
    d = ctl.decide(T0 + 0.51)
    assert d.mode == "lost" and (d.vx, d.vy) == (0.0, 0.0) and d.action is None


def test_no_new_sense_brakes_at_once_and_keeps_the_mode() -> None:
    policy = Recorder()
    ctl = controller(policy, sense_timeout=0.5, brake_after=0.1)
    ctl.observe(sense(T0, [leader_at(0.5, 0.5)]), T0)
    for t in (T0, T0 + 0.05, T0 + 0.099):  # within brake_after: still acting
        assert ctl.decide(t).action == 0
    d = ctl.decide(T0 + 0.101)
    assert (d.vx, d.vy, d.action, d.mode) == (0.0, 0.0, None, "reach")
    assert d.target_distance is not None and d.source_stamp == T0
    assert ctl.counters["brake_ticks"] == 1 and ctl.counters["lost_ticks"] == 0
    assert ctl.own_velocity(T0 + 0.2)[0] < 0.6 * ctl.own_velocity(T0 + 0.101)[0]  # braking
    # The next message resumes acting in the same mode, without a reset of the policy.
    ctl.observe(sense(T0 + 0.3, [leader_at(0.5, 0.5)]), T0 + 0.3)
    d = ctl.decide(T0 + 0.3)
    assert d.action == 0 and d.mode == "reach" and policy.resets == 0
    # The arrival counts, not the stamp: a constant sensing latency does not brake.
    late = controller(sense_timeout=0.5, brake_after=0.1)
    for k in range(10):
        t = T0 + k * DT
        late.observe(sense(t - 0.3, [leader_at(0.5, 0.5)], seq=k), t)
        assert late.decide(t).action == 0
    assert late.counters["brake_ticks"] == 0


def test_brake_after_must_not_exceed_the_sense_timeout() -> None:
    with pytest.raises(ConfigError, match="--brake-after"):
        FollowerConfig(sense_timeout=0.2, brake_after=0.3)
    with pytest.raises(ConfigError, match="--brake-after"):
        FollowerConfig(brake_after=0.0)


def test_hysteresis_and_resume_in_reaching_after_lost() -> None:
    policy = Recorder()
    ctl = controller(policy, offset=(0.0, -0.3), reach_in=0.05, reach_out=0.15, reference_coast=0.0)
    modes = []
    # target distance = |leader + offset| with the leader at (x, 0.3): target at (x, 0)
    for k, x in enumerate([0.06, 0.049, 0.1, 0.149, 0.151, 0.1, 0.049]):
        t = T0 + k * DT
        ctl.observe(sense(t, [leader_at(x, 0.3)]), t)
        d = ctl.decide(t)
        assert d.target_distance == pytest.approx(x, abs=1e-9)
        modes.append(d.mode)
    assert modes == [
        "reach",
        "keep",
        "keep",
        "keep",
        "reach",
        "reach",
        "keep",
    ]
    assert [o.mode for o in policy.seen] == modes  # each policy call saw its mode
    t = T0 + 10 * DT
    ctl.observe(sense(t, []), t)
    assert ctl.decide(t).mode == "lost"
    assert policy.resets >= 1  # policies are reset on losing the reference
    ctl.observe(sense(t + DT, [leader_at(0.01, 0.3)]), t + DT)
    assert ctl.decide(t + DT).mode == "reach"  # even though the target is within reach_in
    ctl.observe(sense(t + 2 * DT, [leader_at(0.01, 0.3)]), t + 2 * DT)
    assert ctl.decide(t + 2 * DT).mode == "keep"


def test_messages_for_another_robot_are_ignored() -> None:
    ctl = controller()
    assert not ctl.observe(sense(T0, [leader_at(0.2, 0.2)], robot="f2"), T0)
    assert ctl.counters["foreign"] == 1
    assert ctl.decide(T0).mode == "lost"
    assert ctl.observe(sense(T0 + DT, [leader_at(0.2, 0.2)]), T0 + DT)
    assert ctl.decide(T0 + DT).mode == "reach"


def test_out_of_order_and_stale_stamps_are_ignored() -> None:
    ctl = controller(sense_timeout=0.5)
    assert ctl.observe(sense(T0 + 1.0, [leader_at(0.2, 0.2)]), T0 + 1.0)
    assert not ctl.observe(sense(T0 + 0.9, [leader_at(0.9, 0.9)]), T0 + 1.0)
    assert not ctl.observe(sense(T0 + 1.0, [leader_at(0.9, 0.9)]), T0 + 1.0)
    assert ctl.counters["out_of_order"] == 2
    assert not ctl.observe(sense(T0 + 1.2, [leader_at(0.9, 0.9)]), T0 + 1.8)  # 0.6 s old
    assert ctl.counters["stale"] == 1
    d = ctl.decide(T0 + 1.0)
    assert d.source_stamp == T0 + 1.0
    assert d.target_distance == pytest.approx(math.hypot(0.2, 0.2 - 0.3))


def test_a_stamp_from_the_future_is_dropped_and_never_locks_out_good_ones() -> None:
    """A well-formed sense message stamped a day ahead (a forged one, or a tracker whose clock
    is wrong) is dropped and counted; the real ones after it are taken. One stamped just inside
    the skew is taken, but does not hold back the next real message either."""
    ctl = controller()
    assert ctl.max_clock_skew == 0.5
    assert not ctl.observe(sense(T0 + 86400.0, [leader_at(0.9, 0.9)]), T0)
    assert ctl.counters["future"] == 1
    assert ctl.observe(sense(T0, [leader_at(0.2, 0.2)]), T0)
    assert ctl.observe(sense(T0 + 0.4, [leader_at(0.9, 0.9)]), T0 + 0.01)  # within the skew
    assert ctl.observe(sense(T0 + 0.05, [leader_at(0.2, 0.2)]), T0 + 0.05)  # not out of order
    assert ctl.counters["out_of_order"] == 0
    assert ctl.decide(T0 + 0.05).source_stamp == T0 + 0.05
    for k in range(1, 20):  # a stream of future stamps never gets in
        assert not ctl.observe(sense(T0 + 3600.0 + k, [leader_at(0.9, 0.9)]), T0 + 0.05)
    assert ctl.observe(sense(T0 + 0.1, [leader_at(0.2, 0.2)]), T0 + 0.1)
    assert ctl.counters["future"] == 20


def test_observation_holds_every_sensed_body_with_the_reference_moving() -> None:
    policy = Recorder()
    ctl = controller(policy, predict_to_now=False)
    cyl = entry("pillar", 0.0, 0.5, obstacle=True, radius=0.3)  # surface 0.2 m
    other = entry("f2", math.pi / 2, 0.4)  # surface 0.3635 m
    for k in range(3):  # the leader moves +x at 0.1 m/s; the follower is commanded +x
        t = T0 + k * DT
        ctl.observe(sense(t, [leader_at(-0.6 + 0.1 * k * DT, 0.0), other, cyl]), t)
        ctl.decide(t)
    obs = policy.seen[-1]
    assert obs.obstacles.shape == (3, 2)
    assert obs.obstacle_static.tolist() == [True, False, False]
    assert obs.obstacle_radii.tolist() == [0.3, R, R]
    ref_row = int(np.argmin(np.linalg.norm(obs.obstacles - obs.reference, axis=1)))
    assert ref_row == 2
    assert np.allclose(obs.obstacle_velocities[ref_row], obs.reference_velocity)
    assert np.allclose(obs.obstacle_velocities[:2], 0.0)
    assert obs.dt == DT and obs.speed == 0.12 and obs.safety_distance == 0.1


# --------------------------------------------------------------------------------------------
# Estimates
# --------------------------------------------------------------------------------------------


def test_first_order_model_matches_integration_and_answers_past_times() -> None:
    model = FirstOrderVelocityModel(tau=0.15)
    assert model.velocity(T0).tolist() == [0.0, 0.0]
    commands = [(0.12, 0.0), (0.0, 0.12), (-0.12, 0.0)]
    for k, u in enumerate(commands):
        model.command(T0 + k * 0.1, u)
    h, v, p = 1e-5, np.zeros(2), np.zeros(2)
    samples = {}
    for i in range(30_000):  # 0.3 s
        t = i * h
        now_u = np.array(commands[min(int(t / 0.1 + 1e-9), 2)])
        new = v + (now_u - v) / 0.15 * h
        p = p + (v + new) / 2 * h
        v = new
        if i + 1 in (5_000, 15_000, 30_000):
            samples[(i + 1) * h] = (p.copy(), v.copy())
    for t, (p_true, v_true) in samples.items():
        assert np.allclose(model.displacement(T0 + t), p_true, atol=1e-6)
        assert np.allclose(model.velocity(T0 + t), v_true, atol=1e-5)


def test_reference_velocity_from_own_stream_while_moving() -> None:
    """Leader at constant velocity; the follower itself moves (commanded +x by the recorder)."""
    ctl = controller(Recorder())
    v_leader = np.array([0.03, 0.08])
    me, my_v, leader = np.zeros(2), np.zeros(2), np.array([0.5, 0.5])
    tau = 0.15
    for k in range(60):  # 3 s at 20 Hz
        t = T0 + k * DT
        ctl.observe(sense(t, [leader_at(*(leader - me))]), t)
        d = ctl.decide(t)
        u = np.array([d.vx, d.vy])
        for _ in range(100):  # exact first-order plant
            h = DT / 100
            new = my_v + (u - my_v) * (1 - math.exp(-h / tau))
            me = me + (my_v + new) / 2 * h
            my_v = new
        leader = leader + v_leader * DT
    assert np.linalg.norm(my_v) > 0.1  # it did move
    assert ctl.reference_velocity == pytest.approx(v_leader, abs=2e-3)
    assert ctl.own_velocity(T0 + 60 * DT) == pytest.approx(my_v, abs=1e-3)


# --------------------------------------------------------------------------------------------
# Neighbours' velocities (the shield predicts them moving)
# --------------------------------------------------------------------------------------------


def robot_at(rid: str, dx: float, dy: float, obstacle: bool = False) -> SenseEntry:
    b, d = bearing_distance(dx, dy)
    return entry(rid, b, d, obstacle=obstacle, radius=0.05 if obstacle else R)


def test_a_near_robot_s_velocity_is_estimated_and_a_far_one_s_is_not() -> None:
    ctl = controller()  # no commands: at rest, the own-velocity model adds nothing
    v = (-0.1, 0.05)
    for k in range(40):  # 2 s at 20 Hz
        t = T0 + k * DT
        entries = [
            leader_at(0.0, 0.3),
            robot_at("f2", 0.25 + v[0] * k * DT, v[1] * k * DT),  # near, moving
            robot_at("f3", 0.9 - 0.1 * k * DT, 0.0),  # beyond the 0.34 m range
            robot_at("c1", -0.2, 0.0, obstacle=True),  # a cylinder
        ]
        assert ctl.observe(sense(t, entries, seq=k), t)
    scene = ctl.scene(t)
    assert scene is not None
    by_body = dict(zip(scene.bodies, scene.velocities, strict=True))
    near = next(vel for (x, _), vel in by_body.items() if abs(x - (0.25 + v[0] * 39 * DT)) < 1e-6)
    assert near == pytest.approx(v, abs=2e-3)  # converged (tau 0.2 s, 2 s of samples)
    assert [vel for (x, _), vel in by_body.items() if x > 0.5] == [(0.0, 0.0)]  # far
    assert [vel for (x, _), vel in by_body.items() if x < 0] == [(0.0, 0.0)]  # static
    obs = scene.observation()
    moving = np.linalg.norm(obs.obstacle_velocities, axis=1) > 0
    assert moving.sum() == 1  # the near robot (the leader stands still)


def test_without_neighbour_velocities_every_robot_but_the_reference_is_at_rest() -> None:
    ctl = controller(neighbour_tau=0.0)
    for k in range(10):
        t = T0 + k * DT
        entries = [leader_at(0.0, 0.3), robot_at("f2", 0.25 - 0.1 * k * DT, 0.0)]
        ctl.observe(sense(t, entries, seq=k), t)
    scene = ctl.scene(t)
    assert scene is not None and scene.velocities == ()
    with pytest.raises(ConfigError, match=r"^--neighbour-tau"):
        FollowerConfig(neighbour_tau=-1.0)


def test_a_robot_approaching_makes_the_headings_towards_it_unsafe_sooner() -> None:
    # f2 comes straight at the follower at 0.12 m/s, to 0.13 m: at rest it would still leave
    # room to go towards it for the shield's 0.2 s; moving, the shield forbids it.
    from swarm.policy.shield import scene_mask

    masks = {}
    for tau in (0.0, 0.2):
        ctl = controller(neighbour_tau=tau)
        for k in range(21):
            t = T0 + k * DT
            x = 0.25 - 0.12 * k * DT
            ctl.observe(sense(t, [leader_at(0.0, 0.3), robot_at("f2", x, 0.0)], seq=k), t)
            scene = ctl.scene(t)
        assert scene is not None
        masks[tau] = scene_mask(scene)
    assert masks[0.0][0]  # east, towards f2: allowed when f2 is taken to stand still
    assert not masks[0.2][0]  # not when it is known to come closer


def test_a_neighbour_that_jumps_between_close_stamps_gives_a_bounded_estimate() -> None:
    # Hostile or broken input: a robot 0.3 m away, then 0.1 m away a microsecond later. The
    # estimate moves by at most the jump over tau (1 m/s here), stays finite, and the
    # follower keeps deciding.
    ctl = controller()
    for k, (x, dt) in enumerate([(0.3, 0.0), (0.1, 1e-6), (0.3, 2e-6)]):
        t = T0 + dt
        assert ctl.observe(sense(t, [leader_at(0.0, 0.3), robot_at("f2", x, 0.0)], seq=k), t)
        scene = ctl.scene(t)
        assert scene is not None
        assert all(math.isfinite(v) and abs(v) <= 0.2 / 0.2 + 1e-9 for v in scene.velocities[1])
        assert ctl.decide(t).action is not None


# --------------------------------------------------------------------------------------------
# Walls (told by the tracker, for the shield only)
# --------------------------------------------------------------------------------------------


def wall_at(name: str, bearing: float, distance: float) -> SenseEntry:
    return entry(name, bearing, distance, wall=True)


def test_walls_reach_the_scene_and_nothing_else() -> None:
    """A wall entry becomes a wall of the scene: not a body, not in the observation's
    obstacles, so the network's state is what it was without it."""
    ctl = controller(predict_to_now=False)
    t = T0
    entries = [leader_at(0.0, 0.3), robot_at("f2", 0.4, 0.0), wall_at("wall-east", 0.0, 0.2)]
    assert ctl.observe(sense(t, entries), t)
    scene = ctl.scene(t)
    assert scene is not None
    np.testing.assert_allclose(scene.walls, [(0.2, 0.0)], atol=1e-12)
    assert len(scene.bodies) == 2  # the leader and f2
    plain = controller(predict_to_now=False)
    assert plain.observe(sense(t, entries[:2]), t)
    bare = plain.scene(t)
    assert bare is not None
    obs, obs_bare = scene.observation(), bare.observation()
    np.testing.assert_array_equal(obs.obstacles, obs_bare.obstacles)
    np.testing.assert_allclose(obs.walls, [(0.2, 0.0)])


def test_a_wall_entry_named_as_the_leader_never_becomes_the_reference() -> None:
    """A wall entry is a wall whatever else it claims: one with the leader's id and the leader
    flag set is not the reference, nor a body; with no real leader entry the follower is
    lost."""
    ctl = controller(predict_to_now=False)
    fake = SenseEntry(
        seq=0,
        t=0.0,
        id="leader",
        bearing=0.0,
        distance=0.3,
        leader=True,
        obstacle=False,
        radius=0.0365,
        wall=True,
    )
    assert ctl.observe(sense(T0, [fake]), T0)
    assert ctl.scene(T0) is None  # no reference: lost
    assert ctl.observe(sense(T0 + DT, [leader_at(0.0, 0.5), fake], seq=1), T0 + DT)
    scene = ctl.scene(T0 + DT)
    assert scene is not None
    np.testing.assert_allclose(scene.reference, (0.0, 0.5), atol=1e-12)
    assert len(scene.bodies) == 1
    np.testing.assert_allclose(scene.walls, [(0.3, 0.0)], atol=1e-12)


def test_walls_are_predicted_along_their_normal() -> None:
    """Predicted to ``now``, the follower moving east 0.1 m since the stamp: the east wall
    0.3 m away is 0.2 m away, the north wall as far as it was (the line does not move), and
    a wall it would have passed is just inside it."""
    from swarm.follower import _wall_moved
    from swarm.geometry import MIN_WALL_DISTANCE_M

    assert _wall_moved((0.3, 0.0), 0.1, 0.0) == pytest.approx((0.2, 0.0))
    assert _wall_moved((0.0, 0.5), 0.1, 0.0) == pytest.approx((0.0, 0.5))
    assert _wall_moved((0.05, 0.0), 0.1, 0.0) == pytest.approx((MIN_WALL_DISTANCE_M, 0.0))


def test_a_wall_aware_model_does_not_head_into_a_near_wall() -> None:
    """A model that always values east most, its card's shield with walls, at rest 0.07 m
    from the east wall: it takes the best heading the shield allows, off the wall; the same
    model told no wall heads east."""
    from swarm.learn.numpy_mlp import init_params
    from swarm.policy.dqn import DQNPolicy
    from swarm.policy.features import encoded_size
    from swarm.policy.shield import ShieldParams

    params = init_params(encoded_size("paper", "unit") + 8, (16,), 8, seed=1)
    params = {k: v * 0.0 for k, v in params.items()}
    params["fc1.bias"][:] = [8.0, 7.0, 3.0, 1.0, 0.0, 1.0, 2.0, 7.0]  # east, then NE and SE
    card = {"state": "paper", "encoding": "unit", "shield": ShieldParams().card()}
    for walls, into in ((True, False), (False, True)):
        policy = DQNPolicy((params, card))
        ctl = FollowerController(
            FollowerConfig(id="f1", offset=(0.6, -0.5), follow="leader"), policy
        )
        entries = [leader_at(0.0, 0.5)]
        if walls:
            entries.append(wall_at("wall-east", 0.0, 0.07))
        assert ctl.observe(sense(T0, entries), T0)
        scene = ctl.scene(T0)
        assert scene is not None
        action = policy.act_scene(scene)
        assert bool(HEADINGS[action][0] > 0.1) is into
        if walls:
            assert action == 2  # north: the best-valued heading that keeps off the wall
