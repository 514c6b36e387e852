"""Tests of swarm.metrics against hand-computed values."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from swarm.formations import Formation
from swarm.metrics import (
    Recording,
    follower_errors,
    formation_metrics,
    latency_summary,
    min_separation,
    sum_counter,
)

NAN = math.nan


def _rec(times: list[float], positions: dict[str, list[tuple[float, float]]]) -> Recording:
    robots = tuple(positions)
    pos = np.array([positions[r] for r in robots], dtype=float).transpose(1, 0, 2)
    return Recording(np.array(times, dtype=float), pos, robots)


# --------------------------------------------------------------------------------------------
# Recording
# --------------------------------------------------------------------------------------------


def test_from_rows_sorts_times_and_fills_missing_with_nan() -> None:
    rows = [
        (0.2, "f1", 5.0, 6.0),
        (0.0, "leader", 1.0, 2.0),
        (0.1, "leader", 1.1, 2.1),
        (0.0, "f1", 3.0, 4.0),
        (0.2, "leader", 1.2, 2.2),
        (0.1, "intruder", 9.0, 9.0),  # not a recorded robot: ignored
    ]
    rec = Recording.from_rows(rows, ["leader", "f1", "f2"])
    assert rec.robots == ("leader", "f1", "f2")
    np.testing.assert_array_equal(rec.times, [0.0, 0.1, 0.2])
    assert rec.positions.shape == (3, 3, 2)
    np.testing.assert_array_equal(rec.positions[:, 0], [[1.0, 2.0], [1.1, 2.1], [1.2, 2.2]])
    np.testing.assert_array_equal(rec.positions[:, 1], [[3.0, 4.0], [NAN, NAN], [5.0, 6.0]])
    assert np.isnan(rec.positions[:, 2]).all()  # f2 never reported


def test_from_rows_later_row_of_the_same_tick_wins() -> None:
    rec = Recording.from_rows([(1.0, "a", 0.0, 0.0), (1.0, "a", 2.0, 3.0)], ["a"])
    np.testing.assert_array_equal(rec.positions, [[[2.0, 3.0]]])


def test_from_rows_empty() -> None:
    rec = Recording.from_rows([], ["leader", "f1"])
    assert rec.times.shape == (0,)
    assert rec.positions.shape == (0, 2, 2)
    assert rec.robots == ("leader", "f1")


def test_from_rows_accepts_a_generator() -> None:
    rows = ((float(k), "a", float(k), 0.0) for k in (2, 0, 1))
    rec = Recording.from_rows(rows, ("a",))
    np.testing.assert_array_equal(rec.positions[:, 0, 0], [0.0, 1.0, 2.0])


def test_save_load_round_trip(tmp_path: Path) -> None:
    rows = [(0.0, "leader", 1.0, 2.0), (0.5, "f1", 3.0, 4.0), (0.25, "f1", -1.0, 0.5)]
    rec = Recording.from_rows(rows, ["leader", "f1"])
    path = tmp_path / "truth.npz"
    rec.save(path)
    back = Recording.load(path)
    assert back.robots == rec.robots
    assert all(isinstance(r, str) for r in back.robots)
    np.testing.assert_array_equal(back.times, rec.times)
    np.testing.assert_array_equal(back.positions, rec.positions)  # NaN where missing, too
    assert back.positions.dtype == np.float64


# --------------------------------------------------------------------------------------------
# Errors
# --------------------------------------------------------------------------------------------


def test_follower_errors_hand_computed() -> None:
    rec = _rec(
        [0.0, 1.0],
        {
            "leader": [(0.0, 0.0), (1.0, 1.0)],
            "f1": [(3.0, 4.0 - 0.5), (1.0, 0.5)],  # target leader + (0, -0.5)
            "f2": [(NAN, NAN), (0.0, 0.0)],
        },
    )
    form = Formation(offsets=((0.0, -0.5), (-1.0, 1.0)), follow=("leader", "leader"))
    errors = follower_errors(rec, form)
    assert errors.shape == (2, 2)
    # f1: (3, 3.5) vs target (0, -0.5): a 3-4-5 triangle; then exactly on target.
    assert errors[:, 0] == pytest.approx([5.0, 0.0])
    # f2: unknown at t=0; at t=1 target (0, 2), f2 at (0, 0).
    assert math.isnan(errors[0, 1])
    assert errors[1, 1] == pytest.approx(2.0)


def test_follower_errors_of_a_chain_use_the_reference_follower() -> None:
    # f2 follows f1 with offset (1, 0); f1 follows the leader with offset (0, -1).
    rec = _rec(
        [0.0],
        {
            "leader": [(0.0, 0.0)],
            "f1": [(0.3, -1.4)],  # off its target (0, -1) by (0.3, -0.4): error 0.5
            "f2": [(1.3, -1.4)],  # exactly at f1 + (1, 0), though not at leader + (1, -1)
        },
    )
    form = Formation(offsets=((0.0, -1.0), (1.0, 0.0)), follow=("leader", "f1"))
    assert follower_errors(rec, form)[0] == pytest.approx([0.5, 0.0])


def test_follower_errors_missing_robot_column_is_nan() -> None:
    rec = _rec([0.0, 1.0], {"leader": [(0.0, 0.0), (0.0, 0.0)], "f1": [(0.0, 0.0), (0.0, 0.0)]})
    form = Formation(offsets=((0.0, 0.0), (1.0, 0.0)), follow=("leader", "leader"))
    errors = follower_errors(rec, form)
    assert errors[:, 0] == pytest.approx([0.0, 0.0])
    assert np.isnan(errors[:, 1]).all()  # f2 is not in the recording


def test_min_separation() -> None:
    rec = _rec(
        [0.0, 1.0, 2.0],
        {
            "a": [(0.0, 0.0), (0.0, 0.0), (NAN, NAN)],
            "b": [(3.0, 4.0), (1.0, 0.0), (0.0, 0.0)],
            "c": [(10.0, 0.0), (10.0, 0.0), (0.3, 0.4)],
        },
    )
    # a-b: 5, 1, unknown; a-c: 10, 10, unknown; b-c: 8.06, 9, 0.5
    assert min_separation(rec) == pytest.approx(0.5)
    assert min_separation(_rec([0.0], {"a": [(0.0, 0.0)]})) == math.inf
    assert min_separation(_rec([0.0], {"a": [(0.0, 0.0)], "b": [(NAN, NAN)]})) == math.inf


# --------------------------------------------------------------------------------------------
# Formation metrics
# --------------------------------------------------------------------------------------------

TIMES = [0.0, 0.5, 1.0, 1.5, 2.0, 2.5]
E1 = [0.01, 0.3, 0.2, 0.02, 0.06, 0.03]  # under tolerance before t_start; reaches at 1.5
E2 = [0.5, 0.4, 0.04, 0.1, 0.01, 0.02]  # reaches at 1.0
CHAIN = Formation(offsets=((0.0, -0.3), (-0.3, 0.0)), follow=("leader", "f1"))


def _chain_recording(e1: list[float], e2: list[float]) -> Recording:
    """Leader moving along x; f1 off its target along +x by e1; f2 off f1 + offset by -y e2."""
    leader = [(0.25 * t, 1.0) for t in TIMES]  # binary fractions: exact sums
    f1 = [(x + e, y - 0.3) for (x, y), e in zip(leader, e1, strict=True)]
    f2 = [(x - 0.3, y - e) for (x, y), e in zip(f1, e2, strict=True)]
    return _rec(TIMES, {"leader": leader, "f1": f1, "f2": f2})


def test_formation_metrics_hand_computed() -> None:
    rec = _chain_recording(E1, E2)
    np.testing.assert_allclose(follower_errors(rec, CHAIN), np.array([E1, E2]).T, atol=1e-12)
    m = formation_metrics(rec, CHAIN, t_start=0.75, reach_tolerance=0.05)
    # First tick at or after t_start under 0.05: f1 at 1.5 (its 0.01 at t=0 is too early),
    # f2 at 1.0.
    assert m["reach_time_s"] == pytest.approx({"f1": 0.75, "f2": 0.25})
    # Overall: ticks from 1.5 on (when the last one reached): errors 0.02 .06 .03 / .1 .01 .02.
    overall = m["formation_error_m"]
    assert overall["mean"] == pytest.approx(0.24 / 6)
    assert overall["max"] == pytest.approx(0.1)
    assert overall["p95"] == pytest.approx(0.09)  # linear: 0.06 + 0.75 * (0.1 - 0.06)
    # Per follower: from its own reach on.
    f1 = m["per_follower"]["f1"]
    assert f1["reach_time_s"] == pytest.approx(0.75)
    assert f1["error_m"] == pytest.approx({"mean": 0.11 / 3, "p95": 0.057, "max": 0.06})
    f2 = m["per_follower"]["f2"]
    assert f2["reach_time_s"] == pytest.approx(0.25)
    assert f2["error_m"] == pytest.approx({"mean": 0.17 / 4, "p95": 0.091, "max": 0.1})
    # Separations: f1-f2 is hypot(0.3, e2); the smallest is 0.3 at e2 = 0.01 .. (hypot 0.30017).
    assert m["min_separation_m"] == pytest.approx(math.hypot(0.3, 0.01))


def test_formation_metrics_reach_counts_from_t_start() -> None:
    rec = _chain_recording(E1, E2)
    m = formation_metrics(rec, CHAIN, t_start=0.0, reach_tolerance=0.05)
    assert m["reach_time_s"] == pytest.approx({"f1": 0.0, "f2": 1.0})
    # t_start exactly on a tick: that tick counts.
    m = formation_metrics(rec, CHAIN, t_start=1.5, reach_tolerance=0.05)
    assert m["reach_time_s"] == pytest.approx({"f1": 0.0, "f2": 0.5})
    # A looser tolerance reaches earlier.
    m = formation_metrics(rec, CHAIN, t_start=0.75, reach_tolerance=0.25)
    assert m["reach_time_s"] == pytest.approx({"f1": 0.25, "f2": 0.25})


def test_formation_metrics_tolerance_is_strict() -> None:
    e = [0.25, 0.25, 0.25, 0.25, 0.25, 0.25]
    m = formation_metrics(_chain_recording(e, E2), CHAIN, t_start=0.0, reach_tolerance=0.25)
    assert m["reach_time_s"]["f1"] is None


def test_formation_metrics_none_when_one_never_reaches() -> None:
    never = [0.5, 0.4, 0.3, 0.2, 0.1, 0.06]
    m = formation_metrics(_chain_recording(E1, never), CHAIN, t_start=0.75)
    assert m["formation_error_m"] is None
    assert m["reach_time_s"]["f2"] is None
    assert m["reach_time_s"]["f1"] == pytest.approx(0.75)
    assert m["per_follower"]["f2"] == {"reach_time_s": None, "error_m": None}
    assert m["per_follower"]["f1"]["error_m"]["max"] == pytest.approx(0.06)


def test_formation_metrics_nothing_after_t_start() -> None:
    m = formation_metrics(_chain_recording(E1, E2), CHAIN, t_start=10.0)
    assert m["reach_time_s"] == {"f1": None, "f2": None}
    assert m["formation_error_m"] is None


def test_formation_metrics_ignore_unknown_ticks() -> None:
    e1 = [0.01, 0.3, 0.2, 0.02, NAN, 0.03]  # f1's truth missing at t=2.0
    m = formation_metrics(_chain_recording(e1, E2), CHAIN, t_start=0.75)
    # f2 has no target at t=2.0 either (it follows f1), so both skip that tick.
    assert m["formation_error_m"]["max"] == pytest.approx(0.1)
    assert m["formation_error_m"]["mean"] == pytest.approx((0.02 + 0.03 + 0.1 + 0.02) / 4)
    assert m["per_follower"]["f1"]["error_m"]["mean"] == pytest.approx(0.025)


def test_formation_metrics_single_robot_has_no_separation() -> None:
    rec = _rec([0.0], {"leader": [(0.0, 0.0)]})
    form = Formation(offsets=((0.0, -0.3),), follow=("leader",))
    m = formation_metrics(rec, form, t_start=0.0)
    assert m["min_separation_m"] is None
    assert m["reach_time_s"] == {"f1": None}


# --------------------------------------------------------------------------------------------
# Latency and counters
# --------------------------------------------------------------------------------------------


def test_latency_summary() -> None:
    assert latency_summary([]) == {"p50": None, "p99": None, "samples": 0}
    s = latency_summary([float(v) for v in range(1, 101)])
    assert s == pytest.approx({"p50": 50.5, "p99": 99.01, "samples": 100})
    assert isinstance(s["samples"], int)
    assert latency_summary([7.0]) == {"p50": 7.0, "p99": 7.0, "samples": 1}
    s = latency_summary([3.0, 1.0, 2.0])  # order does not matter
    assert s["p50"] == 2.0 and s["p99"] == pytest.approx(2.98)


def test_sum_counter() -> None:
    statuses = {
        "follower/f1": {"dropped": 2.0, "rx": 5.0},
        "follower/f2": {"dropped": 3.0},
        "tracker/tracker": {"dropped": 10.0},
        "leader/leader": {},
    }
    assert sum_counter(statuses, "dropped") == 15
    assert sum_counter(statuses, "rx") == 5
    assert sum_counter(statuses, "ticks") == 0
    assert sum_counter(statuses, "dropped", roles=("follower",)) == 5
    assert sum_counter(statuses, "dropped", roles=["tracker", "leader"]) == 10
    assert sum_counter(statuses, "dropped", roles=()) == 0
    assert sum_counter(statuses, "dropped", roles=("follow",)) == 0  # whole role names only
    assert sum_counter({}, "dropped") == 0
    total = sum_counter({"a/1": {"x": 2.5}, "a/2": {"x": 2.5}}, "x")
    assert total == 5 and isinstance(total, int)


def test_track_is_one_robots_samples_where_it_was_seen() -> None:
    rows = [(0.0, "a", 1.0, 2.0), (0.0, "b", 5.0, 5.0), (0.1, "b", 5.1, 5.0), (0.2, "a", 1.2, 2.0)]
    rec = Recording.from_rows(rows, ("a", "b"))
    t, p = rec.track("a")
    assert t.tolist() == [0.0, 0.2] and p.tolist() == [[1.0, 2.0], [1.2, 2.0]]
    assert rec.track("b")[0].tolist() == [0.0, 0.1]
