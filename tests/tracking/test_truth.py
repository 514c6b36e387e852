"""Tests of swarm.tracking.truth: TruthSensor (exact geometry, noise statistics, dropout rates)
and DelayLine (the sensing latency)."""

from __future__ import annotations

import heapq
import itertools
import math
from collections.abc import Sequence

import numpy as np
import pytest

from swarm.config import TrackerConfig
from swarm.geometry import wrap_angle
from swarm.messages import Sense, SenseEntry, decode, encode
from swarm.tracking.truth import DELAY_SLACK_S, BodyState, DelayLine, Measurement, TruthSensor

R = 0.0365


def _sensor(
    obstacles: Sequence[tuple[float, float, float]] = (), seed: int = 0, **cfg: float | str
) -> TruthSensor:
    return TruthSensor(TrackerConfig(**cfg), obstacles, R, np.random.default_rng(seed))  # type: ignore[arg-type]


def _by_robot(measurements: list[Measurement]) -> dict[str, Measurement]:
    return {m.robot: m for m in measurements}


def _by_id(entries: tuple[SenseEntry, ...] | None) -> dict[str, SenseEntry]:
    assert entries is not None
    return {e.id: e for e in entries}


STATES = {
    "leader": BodyState(1.0, 1.0, 0.08, 0.0),
    "f1": BodyState(1.0, 0.0, 0.0, 0.1),
    "f2": BodyState(4.0, 4.0, -0.1, 0.05),
}
OBSTACLES = [(0.0, 0.0, 0.2), (1.0, 2.5, 0.15)]


# --------------------------------------------------------------------------------------------
# Exact (no noise)
# --------------------------------------------------------------------------------------------


def test_exact_bearings_and_distances() -> None:
    out = _by_robot(_sensor(OBSTACLES, sense_range=5.5).measure(STATES))
    assert list(out) == ["leader", "f1", "f2"]
    seen = _by_id(out["f1"].entries)
    assert set(seen) == {"leader", "f2", "obstacle0", "obstacle1"}
    # From f1 at (1, 0): the leader straight up, f2 along a 3-4-5 triangle, obstacle0 behind.
    assert (seen["leader"].bearing, seen["leader"].distance) == pytest.approx((math.pi / 2, 1.0))
    assert (seen["f2"].bearing, seen["f2"].distance) == pytest.approx((math.atan2(4, 3), 5.0))
    assert (seen["obstacle0"].bearing, seen["obstacle0"].distance) == pytest.approx((-math.pi, 1.0))
    assert (seen["obstacle1"].bearing, seen["obstacle1"].distance) == pytest.approx(
        (math.pi / 2, 2.5)
    )
    # From the leader at (1, 1): f1 straight down, f2 at (3, 3) away.
    lead = _by_id(out["leader"].entries)
    assert (lead["f1"].bearing, lead["f1"].distance) == pytest.approx((-math.pi / 2, 1.0))
    assert (lead["f2"].bearing, lead["f2"].distance) == pytest.approx(
        (math.pi / 4, 3 * math.sqrt(2))
    )
    assert (lead["obstacle0"].bearing, lead["obstacle0"].distance) == pytest.approx(
        (-3 * math.pi / 4, math.sqrt(2))
    )


def test_exact_pose_is_the_truth() -> None:
    out = _by_robot(_sensor().measure(STATES))
    for robot, state in STATES.items():
        assert out[robot].pose == state


def test_leader_flag_and_radius() -> None:
    states = {
        "boss": BodyState(0.0, 0.0, 0, 0),
        "a": BodyState(0.5, 0, 0, 0),
        "b": BodyState(0, 1, 0, 0),
    }
    out = _by_robot(_sensor([(0.2, 0.2, 0.3)], leader="boss").measure(states))
    seen = _by_id(out["a"].entries)
    assert seen["boss"].leader and not seen["boss"].obstacle
    assert not seen["b"].leader and not seen["b"].obstacle
    assert seen["boss"].radius == R and seen["b"].radius == R
    obstacle = seen["obstacle0"]
    assert obstacle.obstacle and not obstacle.leader
    assert obstacle.radius == 0.3
    # The leader sees the others too, none of them marked as the leader.
    assert not any(e.leader for e in _by_id(out["boss"].entries).values())


def test_a_robot_never_senses_itself() -> None:
    out = _sensor(OBSTACLES, sense_range=100.0).measure(STATES)
    for m in out:
        ids = [e.id for e in m.entries or ()]
        assert m.robot not in ids
        assert sorted(ids) == sorted({*STATES, "obstacle0", "obstacle1"} - {m.robot})


def test_sense_range_excludes_far_bodies() -> None:
    out = _by_robot(_sensor(OBSTACLES, sense_range=2.0).measure(STATES))
    # From f1: leader at 1.0, obstacle0 at 1.0 in; obstacle1 at 2.5 and f2 at 5.0 out.
    assert set(_by_id(out["f1"].entries)) == {"leader", "obstacle0"}
    # f2 at (4, 4) is at least 3*sqrt(2) from everything: it sees nothing.
    assert out["f2"].entries == ()
    out = _by_robot(_sensor(sense_range=0.999).measure(STATES))
    assert out["f1"].entries == ()
    out = _by_robot(_sensor(sense_range=1.001).measure(STATES))
    assert set(_by_id(out["f1"].entries)) == {"leader"}


def test_at_most_the_nearest_bodies_and_the_leader_are_sent() -> None:
    # A row of robots 0.1 m apart, the leader at the far end, a cylinder beside f3.
    states = {"leader": BodyState(0.0, 0.0, 0, 0)}
    states |= {f"f{i}": BodyState(0.1 * i, 0.0, 0, 0) for i in range(1, 10)}
    cylinder = [(0.3, 0.2, 0.1)]  # its surface 0.1 m from f3
    out = _by_robot(_sensor(cylinder, sense_max_entries=3).measure(states))
    ids = [e.id for e in out["f3"].entries or ()]
    # by surface distance: f2, f4 (0.064 m), obstacle0 (0.1 m); f1, f5 at 0.164 m are left
    # out; the leader (0.264 m) is sent in addition
    assert ids == ["leader", "f2", "f4", "obstacle0"]
    assert [e.id for e in out["f9"].entries or ()] == ["leader", "f6", "f7", "f8"]
    # the cylinder's surface (0.26 m) is nearer the leader than f3's (0.2635 m)
    assert [e.id for e in out["leader"].entries or ()] == ["f1", "f2", "obstacle0"]
    every = _by_robot(_sensor(cylinder, sense_max_entries=0).measure(states))
    assert len(every["f3"].entries or ()) == 10  # the 8 others, the leader and the cylinder
    # the cap only drops bodies: what is sent is measured as without it
    for e in out["f3"].entries or ():
        assert e == _by_id(every["f3"].entries)[e.id]


def test_sensing_is_symmetric_without_noise() -> None:
    out = _by_robot(_sensor(sense_range=10.0).measure(STATES))
    for a in STATES:
        for b in STATES:
            if a != b:
                ab = _by_id(out[a].entries)[b]
                ba = _by_id(out[b].entries)[a]
                assert ab.distance == pytest.approx(ba.distance)
                assert wrap_angle(ab.bearing - ba.bearing) == pytest.approx(-math.pi)


def test_no_states_no_measurements() -> None:
    assert _sensor(OBSTACLES).measure({}) == []


def test_same_seed_same_measurements() -> None:
    cfg = {"bearing_noise": 0.1, "distance_noise": 0.05, "position_noise": 0.01, "dropout": 0.3}
    a = _sensor(OBSTACLES, seed=7, **cfg)
    b = _sensor(OBSTACLES, seed=7, **cfg)
    c = _sensor(OBSTACLES, seed=8, **cfg)
    runs_a = [a.measure(STATES) for _ in range(5)]
    assert runs_a == [b.measure(STATES) for _ in range(5)]
    assert runs_a != [c.measure(STATES) for _ in range(5)]


# --------------------------------------------------------------------------------------------
# Noise statistics
# --------------------------------------------------------------------------------------------

N_DRAWS = 4000


def test_noise_std_matches_the_configuration() -> None:
    states = {"f1": BodyState(0.5, 0.5, 0.0, 0.0), "leader": BodyState(1.3, 1.1, 0.0, 0.0)}
    true_b = math.atan2(0.6, 0.8)
    true_d = 1.0
    sensor = _sensor(
        [(0.5, 1.5, 0.1)], seed=3, bearing_noise=0.05, distance_noise=0.02, position_noise=0.01
    )
    db, dd, dx, dy, ob = [], [], [], [], []
    for _ in range(N_DRAWS):
        m = _by_robot(sensor.measure(states))["f1"]
        seen = _by_id(m.entries)
        db.append(wrap_angle(seen["leader"].bearing - true_b))
        dd.append(seen["leader"].distance - true_d)
        ob.append(seen["obstacle0"].distance - 1.0)
        assert m.pose is not None
        dx.append(m.pose.x - 0.5)
        dy.append(m.pose.y - 0.5)
        assert (m.pose.vx, m.pose.vy) == (0.0, 0.0)
    for errors, std in ((db, 0.05), (dd, 0.02), (ob, 0.02), (dx, 0.01), (dy, 0.01)):
        a = np.asarray(errors)
        assert a.std() == pytest.approx(std, rel=0.10)
        assert abs(a.mean()) < 4 * std / math.sqrt(N_DRAWS)  # unbiased


def test_bearing_noise_wraps_and_stays_valid() -> None:
    # The leader straight behind (bearing -pi): noise must wrap, never leave [-pi, pi].
    states = {"f1": BodyState(1.0, 1.0, 0, 0), "leader": BodyState(0.5, 1.0, 0, 0)}
    sensor = _sensor(seed=5, bearing_noise=0.2, distance_noise=0.6)
    errors = []
    for k in range(N_DRAWS):
        entries = _by_robot(sensor.measure(states))["f1"].entries
        assert entries is not None
        e = entries[0]
        assert -math.pi <= e.bearing <= math.pi
        assert e.distance >= 0.0
        errors.append(wrap_angle(e.bearing + math.pi))
        if k < 200:  # every noisy entry still makes a valid message
            msg = Sense(seq=k, t=1.0, robot="f1", stamp=1.0, entries=entries)
            assert decode(Sense, encode(msg)) == msg
    a = np.asarray(errors)
    assert a.std() == pytest.approx(0.2, rel=0.10)
    assert (a > 0).mean() == pytest.approx(0.5, abs=0.05)  # both sides of -pi


# --------------------------------------------------------------------------------------------
# Dropout
# --------------------------------------------------------------------------------------------

GRID = {f"r{i}": BodyState(0.1 * i, 0.05 * (i % 3), 0.0, 0.0) for i in range(6)}  # all in range


def test_entry_dropout_rate() -> None:
    sensor = _sensor([(0.3, 0.3, 0.05)], seed=11, dropout=0.3)
    calls = 1000
    seen = 0
    for _ in range(calls):
        for m in sensor.measure(GRID):
            assert m.entries is not None  # entries drop, messages do not
            assert m.pose is not None
            seen += len(m.entries)
    possible = calls * len(GRID) * len(GRID)  # 5 robots and 1 obstacle for each of 6
    assert seen / possible == pytest.approx(0.7, abs=0.015)  # ~6 standard deviations


def test_no_dropout_keeps_everything() -> None:
    sensor = _sensor([(0.3, 0.3, 0.05)], seed=11)
    for _ in range(50):
        for m in sensor.measure(GRID):
            assert m.pose is not None and m.entries is not None
            assert len(m.entries) == len(GRID)


def test_message_dropout_rate() -> None:
    sensor = _sensor(seed=13, message_dropout=0.2)
    calls = 1000
    no_pose = no_sense = neither = 0
    for _ in range(calls):
        for m in sensor.measure(GRID):
            no_pose += m.pose is None
            no_sense += m.entries is None
            neither += m.pose is None and m.entries is None
            if m.entries is not None:
                assert len(m.entries) == len(GRID) - 1  # a sent message is whole
    n = calls * len(GRID)
    assert no_pose / n == pytest.approx(0.2, abs=0.03)
    assert no_sense / n == pytest.approx(0.2, abs=0.03)
    assert neither / n == pytest.approx(0.04, abs=0.015)  # pose and sense drop independently


# --------------------------------------------------------------------------------------------
# Latency
# --------------------------------------------------------------------------------------------


def _m(robot: str) -> Measurement:
    return Measurement(robot, BodyState(0.0, 0.0, 0.0, 0.0), ())


def test_delay_line_rejects_a_bad_delay() -> None:
    for delay in (-0.1, math.nan, math.inf):
        with pytest.raises(ValueError, match="delay"):
            DelayLine(delay)


def test_zero_delay_releases_on_the_same_tick_with_the_push_time_as_stamp() -> None:
    line = DelayLine(0.0)
    a, b = _m("a"), _m("b")
    line.push([a, b], 10.0)
    assert len(line) == 2
    assert line.pop_due(10.0) == [(10.0, a), (10.0, b)]
    assert len(line) == 0
    assert line.pop_due(11.0) == []


def test_delay_holds_measurements_until_due_within_the_slack() -> None:
    assert DELAY_SLACK_S == 1e-4
    line = DelayLine(0.1)
    a = _m("a")
    line.push([a], 10.0)
    assert line.pop_due(10.0) == []
    assert line.pop_due(10.1 - 2e-4) == []  # beyond the slack: still held
    assert line.pop_due(10.1 - 0.5e-4) == [(10.0, a)]  # within the slack: out, stamp kept
    assert len(line) == 0


def test_delay_line_is_fifo_for_equal_release_times_and_orders_by_release() -> None:
    line = DelayLine(0.05)
    first, second, third = _m("x"), _m("x"), _m("y")  # equal measurements, distinct objects
    line.push([first, second], 10.0)
    line.push([third], 10.0)
    early = _m("early")
    line.push([early], 9.9)  # a clock that stepped back: released first
    out = line.pop_due(20.0)
    assert [stamp for stamp, _ in out] == [9.9, 10.0, 10.0, 10.0]
    assert out[0][1] is early
    assert [id(m) for _, m in out][1:] == [id(first), id(second), id(third)]


def test_delay_line_matches_the_old_inline_queue() -> None:
    """The tracker's queue before DelayLine, run beside it on a jittery 30 Hz loop."""
    rng = np.random.default_rng(3)
    delay = 0.1
    line = DelayLine(delay)
    pending: list[tuple[float, int, float, Measurement]] = []
    order = itertools.count()
    now = 100.0
    for k in range(400):
        now += 1 / 30 + rng.normal(0.0, 0.002)
        batch = [_m(f"r{i}") for i in range(int(rng.integers(0, 4)))]
        for m in batch:
            heapq.heappush(pending, (now + delay, next(order), now, m))
        expected = []
        while pending and pending[0][0] <= now + 1e-4:
            _, _, stamp, m = heapq.heappop(pending)
            expected.append((stamp, m))
        line.push(batch, now)
        got = line.pop_due(now)
        assert [(s, id(m)) for s, m in got] == [(s, id(m)) for s, m in expected], k
    assert len(line) == len(pending)


# --------------------------------------------------------------------------------------------
# Walls
# --------------------------------------------------------------------------------------------


def test_each_robot_is_told_the_walls_within_range() -> None:
    """In a 2.5 x 2 arena, f1 at (1, 0.3): every wall within 3 m, in the order west, east,
    south, north; within 1 m only the west and south ones; none without the arena or with
    ``walls`` off. The walls travel in the sense message and decode as such."""
    states = {"leader": BodyState(1.0, 1.0, 0.0, 0.0), "f1": BodyState(1.0, 0.3, 0.0, 0.0)}
    cfg = TrackerConfig(sense_range=3.0)
    sensor = TruthSensor(cfg, (), R, np.random.default_rng(0), arena=(2.5, 2.0))
    entries = _by_robot(sensor.measure(states))["f1"].entries
    assert entries is not None
    walls = [e for e in entries if e.wall]
    assert [e.id for e in walls] == ["wall-west", "wall-east", "wall-south", "wall-north"]
    got = [(e.bearing, e.distance) for e in walls]
    want = [(math.pi, 1.0), (0.0, 1.5), (-math.pi / 2, 0.3), (math.pi / 2, 1.7)]
    np.testing.assert_allclose(got, want, atol=1e-12)
    assert all(e.radius == 0.0 and not e.leader and not e.obstacle for e in walls)
    assert [e.id for e in entries if not e.wall] == ["leader"]
    msg = decode(Sense, encode(Sense(seq=0, t=1.0, robot="f1", stamp=1.0, entries=entries)))
    assert [e.wall for e in msg.entries] == [e.wall for e in entries]

    near = TruthSensor(TrackerConfig(sense_range=1.0), (), R, np.random.default_rng(0), (2.5, 2.0))
    entries = _by_robot(near.measure(states))["f1"].entries
    assert entries is not None
    assert [e.id for e in entries if e.wall] == ["wall-west", "wall-south"]
    for sensor in (
        TruthSensor(cfg, (), R, np.random.default_rng(0)),
        TruthSensor(TrackerConfig(walls=False), (), R, np.random.default_rng(0), (2.5, 2.0)),
    ):
        entries = _by_robot(sensor.measure(states))["f1"].entries
        assert entries is not None and not any(e.wall for e in entries)


def test_a_robot_beyond_a_wall_is_told_it_is_just_inside() -> None:
    from swarm.geometry import MIN_WALL_DISTANCE_M
    from swarm.tracking.truth import wall_entries

    walls = {e.id: e for e in wall_entries(-0.02, 1.0, 2.5, 2.0, 3.0)}
    assert walls["wall-west"].distance == MIN_WALL_DISTANCE_M
    assert walls["wall-west"].bearing == pytest.approx(math.pi)  # the side to back off from
    assert walls["wall-east"].distance == pytest.approx(2.52)


def test_walls_are_neither_noised_nor_dropped() -> None:
    states = {"leader": BodyState(1.0, 1.0, 0.0, 0.0), "f1": BodyState(1.0, 0.3, 0.0, 0.0)}
    cfg = TrackerConfig(bearing_noise=0.2, distance_noise=0.1, dropout=0.9)
    sensor = TruthSensor(cfg, (), R, np.random.default_rng(3), arena=(2.5, 2.0))
    for _ in range(20):
        entries = _by_robot(sensor.measure(states))["f1"].entries
        assert entries is not None
        south = {e.id: e for e in entries if e.wall}["wall-south"]
        assert (south.bearing, south.distance) == pytest.approx((-math.pi / 2, 0.3))
