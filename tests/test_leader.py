"""Tests of the leader controller: reference timing, pose timeout, closed loop, and equality with
the loop ``agents/leader.py`` ran inline before the controller existed.

No network: poses are built by hand and the closed loop is a pure integrator (x += u dt).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from swarm import trajectory
from swarm.config import LeaderConfig
from swarm.control.pid import PID, PIDGains
from swarm.geometry import bearing_distance
from swarm.leader import LeaderController, LeaderDecision
from swarm.messages import Pose, Sense, entry
from swarm.robot import RobotSpec

T0 = 1_000.0  # clock origin [s]: stamps are Unix-like, never 0
DT = 0.05


def pose(x: float, y: float, t: float, seq: int = 0) -> Pose:
    return Pose(seq=seq, t=t, robot="leader", x=x, y=y, vx=0.0, vy=0.0, stamp=t - 0.01)


def start(cfg: LeaderConfig) -> np.ndarray:
    return trajectory.make(cfg.trajectory, cfg.resolved_size, cfg.resolved_center).sample(0.0)[0]


def test_rejects_a_bad_period() -> None:
    for dt in (0.0, -0.05, math.nan, math.inf):
        with pytest.raises(ValueError, match="dt"):
            LeaderController(LeaderConfig(safety_gain=0.0), dt)


def test_lost_without_a_pose_and_the_reference_waits() -> None:
    cfg = LeaderConfig(safety_gain=0.0)
    c = LeaderController(cfg, DT)
    assert c.is_lost(T0)
    for k in range(10):
        d = c.decide(T0 + k * DT)
        assert d == LeaderDecision(0.0, 0.0, "lost", None, None)
    assert c.ref_time == 0.0
    assert math.isnan(c.tracking_error)
    # The first pose: the reference is at the trajectory's start, then advances by dt per tick.
    x, y = start(cfg)
    now = T0 + 10 * DT
    c.observe(pose(x, y, now), now)
    d = c.decide(now)
    assert d.mode == "track"
    assert d.source_stamp == now  # the pose's send time
    assert d.tracking_error == pytest.approx(0.0, abs=1e-12)
    # On the reference, the command is the feedforward: the reference velocity.
    _, v = c.path.reference(0.0, cfg.speed)
    assert (d.vx, d.vy) == pytest.approx((v[0], v[1]), abs=1e-12)
    assert c.ref_time == pytest.approx(DT)
    c.decide(now + DT)  # no fresh pose, not yet stale: keeps tracking the last pose
    assert c.ref_time == pytest.approx(2 * DT)


def test_a_stale_pose_gives_zero_and_resets_the_pid() -> None:
    cfg = LeaderConfig(pose_timeout=0.5, safety_gain=0.0)
    c = LeaderController(cfg, DT)
    x, y = start(cfg)
    c.observe(pose(x - 0.1, y + 0.1, T0), T0)
    for k in range(10):  # 0.45 s: within the timeout
        d = c.decide(T0 + k * DT)
        assert d.mode == "track"
    assert c.pid.state.has_previous
    assert np.any(c.pid.state.integral != 0.0)
    ref_time = c.ref_time
    assert c.decide(T0 + 0.5).mode == "track"  # exactly the timeout: not yet lost
    error = c.tracking_error
    d = c.decide(T0 + 0.5 + 1e-6)
    assert d == LeaderDecision(0.0, 0.0, "lost", None, None)
    assert not c.pid.state.has_previous
    assert np.all(c.pid.state.integral == 0.0)
    assert c.ref_time == pytest.approx(ref_time + DT)  # the reference waits while lost
    assert c.tracking_error == error  # the status keeps the last value while lost
    for k in range(5):
        assert c.decide(T0 + 1.0 + k * DT).mode == "lost"
    assert c.ref_time == pytest.approx(ref_time + DT)
    # A new pose resumes tracking from a fresh PID (no derivative kick on the first step).
    now = T0 + 2.0
    c.observe(pose(x, y, now), now)
    d = c.decide(now)
    assert d.mode == "track"
    fresh = PID(c.pid.gains)
    ref_pos, ref_vel = c.path.reference(ref_time + DT, cfg.speed)
    u = fresh.step(ref_pos - np.array([x, y]), DT, feedforward=ref_vel)
    assert (d.vx, d.vy) == (float(u[0]), float(u[1]))


@pytest.mark.parametrize("name", ["circle", "square"])
def test_converges_on_the_trajectory(name: str) -> None:
    cfg = LeaderConfig(trajectory=name, safety_gain=0.0, resume_nearest=False)
    c = LeaderController(cfg, DT)
    p = start(cfg) + np.array([0.15, -0.1])  # off the start
    errors = []
    for k in range(int(60 / DT)):
        now = T0 + k * DT
        c.observe(pose(float(p[0]), float(p[1]), now, seq=k), now)
        d = c.decide(now)
        assert math.hypot(d.vx, d.vy) <= cfg.max_speed + 1e-12
        p = p + DT * np.array([d.vx, d.vy])
        assert d.tracking_error is not None
        errors.append(d.tracking_error)
    assert errors[0] > 0.15
    assert max(errors[-int(20 / DT) :]) < 0.02  # the last 20 s: on the path


def _old_leader(
    cfg: LeaderConfig, dt: float, events: list[tuple[float, Pose | None]]
) -> list[tuple[float, float, str, float | None, float]]:
    """The loop body of ``agents/leader.py`` before :class:`LeaderController`, verbatim
    (``dt`` was ``1 / cfg.rate_hz``)."""
    path = trajectory.make(cfg.trajectory, cfg.resolved_size, cfg.resolved_center)
    pid = PID(PIDGains(cfg.kp, cfg.ki, cfg.kd, integral_limit=0.2, max_output=cfg.max_speed))
    pose: Pose | None = None
    pose_arrival = 0.0
    ref_time = 0.0
    tracking_error = float("nan")
    out: list[tuple[float, float, str, float | None, float]] = []
    for now, fresh in events:
        if fresh is not None:
            pose, pose_arrival = fresh, now
        if pose is None or now - pose_arrival > cfg.pose_timeout:
            pid.reset()
            out.append((0.0, 0.0, "lost", None, tracking_error))
        else:
            ref_pos, ref_vel = path.reference(ref_time, cfg.speed)
            error = ref_pos - np.array([pose.x, pose.y])
            tracking_error = float(np.linalg.norm(error))
            u = pid.step(error, dt, feedforward=ref_vel)
            out.append((float(u[0]), float(u[1]), "track", pose.t, tracking_error))
            ref_time += dt
    return out


@pytest.mark.parametrize("name", ["circle", "square"])
def test_same_commands_as_the_old_inline_loop(name: str) -> None:
    cfg = LeaderConfig(trajectory=name, safety_gain=0.0, resume_nearest=False)
    rng = np.random.default_rng(7)
    dt = 1.0 / 20.0
    events: list[tuple[float, Pose | None]] = [(T0 + k * dt, None) for k in range(5)]
    now = T0 + 5 * dt
    p = start(cfg) + rng.normal(0.0, 0.1, 2)
    for k in range(600):
        now += dt + rng.normal(0.0, 0.003)  # a jittery loop
        if 300 <= k < 320:  # an outage longer than the timeout
            events.append((now, None))
            continue
        fresh = None
        if rng.random() < 0.7:  # some ticks see no fresh pose
            p = p + rng.normal(0.0, 0.01, 2)
            fresh = pose(float(p[0]), float(p[1]), now, seq=k)  # sent now: arrival == now
        events.append((now, fresh))
    expected = _old_leader(cfg, dt, events)
    assert {e[2] for e in expected} == {"lost", "track"}
    c = LeaderController(cfg, dt)
    got = []
    for now, fresh in events:
        if fresh is not None:
            c.observe(fresh, now)
        d = c.decide(now)
        got.append((d.vx, d.vy, d.mode, d.source_stamp, c.tracking_error))
        if d.mode == "track":
            assert d.tracking_error == c.tracking_error
    np.testing.assert_equal(got, expected)  # exact, nan == nan


def test_a_pose_stamped_in_the_future_is_dropped_and_counted() -> None:
    c = LeaderController(LeaderConfig(safety_gain=0.0), dt=DT)
    assert not c.observe(pose(0.0, 0.0, T0 + 86400.0), T0)
    assert c.future_poses == 1 and c.decide(T0).mode == "lost"
    assert c.observe(pose(1.75, 1.0, T0), T0)
    assert c.decide(T0).mode == "track"


def view(t: float, *bodies: tuple[str, float, float, bool]) -> Sense:
    """The leader's sense message: (id, dx, dy, obstacle) per body [m]."""
    entries = []
    for ident, dx, dy, obstacle in bodies:
        b, d = bearing_distance(dx, dy)
        entries.append(entry(ident, b, d, obstacle=obstacle, radius=0.05 if obstacle else 0.0365))
    return Sense(seq=0, t=t, robot="leader", stamp=t, entries=tuple(entries))


def test_the_filter_never_drives_into_a_robot_it_sees() -> None:
    """A stopped robot on the path: the leader slows, slides by, and keeps its distance."""
    cfg = LeaderConfig(trajectory="circle", size=0.5, center=(1.25, 1.0))
    robot = RobotSpec()
    c = LeaderController(cfg, DT, robot=robot)
    p = start(cfg)
    path = c.path
    blocker = path.reference(3.0, cfg.speed)[0] + np.array([0.01, 0.0])  # 24 cm down the path
    closest = math.inf
    for k in range(int(15 / DT)):
        now = T0 + k * DT
        c.observe(pose(float(p[0]), float(p[1]), now, seq=k), now)
        rel = blocker - p
        assert c.observe_sense(view(now, ("f1", float(rel[0]), float(rel[1]), False)), now)
        d = c.decide(now)
        p = p + DT * np.array([d.vx, d.vy])
        closest = min(closest, float(np.linalg.norm(blocker - p)))
    assert closest > robot.safety_distance - 0.005  # never closer than the safety distance
    assert c.filtered_ticks > 0
    assert c.min_clearance > -0.005
    assert c.tracking_error < 0.05  # past the blocker and back on the path


def test_the_leader_leaves_the_walls_of_its_view_out() -> None:
    """A wall entry (for the followers' shield) is no body of the leader's safety filter: a
    wall 0.02 m ahead changes no command."""
    cfg = LeaderConfig(trajectory="circle", size=0.5, center=(1.25, 1.0))
    commands = []
    for walls in (False, True):
        c = LeaderController(cfg, DT)
        p = start(cfg)
        c.observe(pose(float(p[0]), float(p[1]), T0), T0)
        sense = view(T0, ("f1", 0.3, 0.0, False))
        if walls:
            wall = entry("wall-east", 0.0, 0.02, wall=True)
            sense = dataclasses.replace(sense, entries=(*sense.entries, wall))
        assert c.observe_sense(sense, T0)
        d = c.decide(T0)
        commands.append((d.vx, d.vy))
    assert commands[0] == commands[1]


def test_filtering_leader_stops_without_a_view() -> None:
    cfg = LeaderConfig(pose_timeout=0.1)
    c = LeaderController(cfg, DT)
    x, y = start(cfg)
    c.observe(pose(x, y, T0), T0)
    assert c.decide(T0).mode == "lost"  # sees nothing yet: does not move
    assert c.observe_sense(view(T0), T0)
    assert c.decide(T0).mode == "track"
    c.observe(pose(x, y, T0 + 0.15), T0 + 0.15)
    assert c.decide(T0 + 0.15) == LeaderDecision(0.0, 0.0, "lost", None, None)  # view stale
    # Another robot's view is not its own.
    other = dataclasses.replace(view(T0 + 0.15), robot="f1")
    assert not c.observe_sense(other, T0 + 0.15)


def test_default_pose_timeout_stops_the_leader_within_two_periods() -> None:
    cfg = LeaderConfig(safety_gain=0.0)
    c = LeaderController(cfg, DT)
    x, y = start(cfg)
    c.observe(pose(x - 0.1, y, T0), T0)
    assert c.decide(T0 + 0.099).mode == "track"
    assert c.decide(T0 + 0.101).mode == "lost"


def test_a_restarted_leader_resumes_at_the_nearest_point_of_its_path() -> None:
    cfg = LeaderConfig(trajectory="circle", safety_gain=0.0)
    c = LeaderController(cfg, DT)
    p, _ = c.path.reference(20.0, cfg.speed)  # where a leader is 20 s into its run
    c.observe(pose(float(p[0]), float(p[1]), T0), T0)
    assert c.ref_time * cfg.speed == pytest.approx(20.0 * cfg.speed, abs=0.003)
    d = c.decide(T0)
    assert d.tracking_error is not None and d.tracking_error < 0.003  # no drive back
    fresh = LeaderController(cfg, DT)
    x, y = start(cfg)
    fresh.observe(pose(x, y, T0), T0)
    assert fresh.ref_time == 0.0  # a fresh run starts on the path's start
