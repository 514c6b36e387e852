"""Tests of swarm.tracking.sort: gated optimal association and the SORT track life cycle."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from swarm.config import ConfigError
from swarm.tracking.kalman import constant_velocity
from swarm.tracking.sort import Sort, SortConfig, Track, associate

DT = 1 / 30


def pts(*xy: tuple[float, float]) -> np.ndarray:
    return np.array(xy, dtype=np.float64).reshape(-1, 2)


# ----------------------------------------------------------------------------------------------
# associate
# ----------------------------------------------------------------------------------------------


def test_associate_is_optimal_where_greedy_is_not() -> None:
    tracks = pts((0.0, 0.0), (10.0, 0.0))
    dets = pts((6.0, 0.0), (15.0, 0.0))
    # greedy takes the closest pair first (track 1 - det 0, 4 px), leaving track 0 - det 1 at
    # 15 px: 19 px in all. The optimal assignment costs 6 + 5 = 11 px.
    matches, lost, new = associate(tracks, dets, gate=20.0)
    assert matches == [(0, 0), (1, 1)]
    assert lost == [] and new == []


def test_associate_gate_prefers_more_pairs_inside_the_gate() -> None:
    tracks = pts((0.0, 0.0), (10.0, 0.0))
    dets = pts((6.0, 0.0), (15.0, 0.0))
    # gate 7: only track 0 - det 0 (6) and track 1 - det 1 (5) and track 1 - det 0 (4) are
    # allowed; two pairs beat the single closest one
    matches, lost, new = associate(tracks, dets, gate=7.0)
    assert matches == [(0, 0), (1, 1)]
    # gate 4.5: only track 1 - det 0 is allowed
    matches, lost, new = associate(tracks, dets, gate=4.5)
    assert matches == [(1, 0)]
    assert lost == [0] and new == [1]


def test_associate_rejects_everything_beyond_the_gate() -> None:
    matches, lost, new = associate(pts((0.0, 0.0)), pts((50.0, 0.0)), gate=40.0)
    assert matches == [] and lost == [0] and new == [0]
    matches, lost, new = associate(pts((0.0, 0.0)), pts((40.0, 0.0)), gate=40.0)
    assert matches == [(0, 0)]  # the gate is inclusive


def test_associate_empty_and_unequal_sizes() -> None:
    assert associate(np.zeros((0, 2)), pts((1.0, 1.0)), 10.0) == ([], [], [0])
    assert associate(pts((1.0, 1.0)), np.zeros((0, 2)), 10.0) == ([], [0], [])
    matches, lost, new = associate(pts((0.0, 0.0)), pts((30.0, 0.0), (1.0, 0.0), (-5.0, 0.0)), 40)
    assert matches == [(0, 1)] and lost == [] and new == [0, 2]


def test_associate_validates() -> None:
    with pytest.raises(ValueError, match="gate"):
        associate(pts((0.0, 0.0)), pts((0.0, 0.0)), 0.0)
    with pytest.raises(ValueError, match=r"\(N, 2\)"):
        associate(np.zeros((2, 3)), pts((0.0, 0.0)), 1.0)
    with pytest.raises(ValueError, match="finite"):
        associate(pts((math.nan, 0.0)), pts((0.0, 0.0)), 1.0)


def test_constant_velocity_model() -> None:
    f, q = constant_velocity(0.5, 2.0)
    np.testing.assert_allclose(f @ [1.0, 2.0, 3.0, -4.0], [2.5, 0.0, 3.0, -4.0])
    assert q[0, 0] == pytest.approx(4 * 0.5**4 / 4) and q[2, 2] == pytest.approx(4 * 0.25)
    assert q[0, 2] == pytest.approx(4 * 0.5**3 / 2) and q[0, 1] == 0.0
    np.testing.assert_allclose(q, q.T)


# ----------------------------------------------------------------------------------------------
# Sort
# ----------------------------------------------------------------------------------------------


def by_id(tracks: list[Track]) -> dict[int, Track]:
    return {t.id: t for t in tracks}


def test_birth_needs_min_hits() -> None:
    sort = Sort(SortConfig(min_hits=3))
    for frame in range(3):
        (track,) = sort.update(pts((100.0, 100.0)), frame * DT)
        assert track.id == 1 and track.hits == frame + 1
        assert track.confirmed == (frame == 2)
        assert track.detection == 0 and track.misses == 0
    # stays confirmed while coasting
    (track,) = sort.update(np.zeros((0, 2)), 3 * DT)
    assert track.confirmed and track.detection is None and track.misses == 1
    assert sort.tracks == [track]


def test_death_after_max_misses() -> None:
    sort = Sort(SortConfig(max_misses=4))
    sort.update(pts((50.0, 50.0)), 0.0)
    for frame in range(1, 4):
        (track,) = sort.update(np.zeros((0, 2)), frame * DT)
        assert track.misses == frame
    assert sort.update(np.zeros((0, 2)), 4 * DT) == []
    assert sort.tracks == []


def test_ids_come_from_the_object_passed_in() -> None:
    a = Sort(SortConfig(), ids=itertools.count(100, 10))
    b = Sort(SortConfig())
    ta = a.update(pts((0.0, 0.0), (200.0, 0.0)), 0.0)
    tb = b.update(pts((0.0, 0.0)), 0.0)
    assert [t.id for t in ta] == [100, 110]
    assert [t.id for t in tb] == [1]  # no counter shared between trackers


def test_track_follows_constant_velocity() -> None:
    sort = Sort(SortConfig())
    vel = np.array([300.0, -120.0])
    for frame in range(30):
        t = frame * DT
        (track,) = sort.update(pts(tuple(np.array([100.0, 400.0]) + vel * t)), t)
    assert track.id == 1 and track.hits == 30
    assert track.vu == pytest.approx(300.0, abs=5) and track.vv == pytest.approx(-120.0, abs=5)


def test_coasting_through_missed_frames_keeps_the_id() -> None:
    sort = Sort(SortConfig(max_misses=10, gate_px=15.0))
    vel = np.array([240.0, 90.0])

    def pos(t: float) -> np.ndarray:
        return np.array([200.0, 200.0]) + vel * t

    for frame in range(20):
        sort.update(pts(tuple(pos(frame * DT))), frame * DT)
    for frame in range(20, 27):  # seven frames unseen: 56 px travelled, beyond the gate
        (track,) = sort.update(np.zeros((0, 2)), frame * DT)
        assert track.detection is None
        assert math.hypot(track.u - pos(frame * DT)[0], track.v - pos(frame * DT)[1]) < 3.0
    (track,) = sort.update(pts(tuple(pos(27 * DT))), 27 * DT)
    assert track.id == 1 and track.detection == 0 and track.misses == 0


def test_two_crossing_targets_keep_their_ids() -> None:
    sort = Sort(SortConfig())
    a0, va = np.array([100.0, 100.0]), np.array([300.0, 150.0])
    b0, vb = np.array([100.0, 250.0]), np.array([300.0, -150.0])  # they cross at t = 0.5 s
    ids: dict[str, int] = {}
    for frame in range(31):
        t = frame * DT
        a, b = a0 + va * t, b0 + vb * t
        order = [b, a] if frame % 2 else [a, b]  # the detector's order means nothing
        tracks = sort.update(np.array(order), t)
        assert len(tracks) == 2
        for name, truth in (("a", a), ("b", b)):
            near = min(tracks, key=lambda tr: math.hypot(tr.u - truth[0], tr.v - truth[1]))
            if frame >= 3 and math.hypot(*(a - b)) > 5.0:  # not the frame where they meet
                assert ids.setdefault(name, near.id) == near.id, f"{name} swapped at {frame}"
                assert math.hypot(near.u - truth[0], near.v - truth[1]) < 2.0
    assert sorted(ids.values()) == [1, 2]


def test_associate_forbids_the_pairs_not_allowed() -> None:
    tracks, dets = pts((0.0, 0.0), (10.0, 0.0)), pts((1.0, 0.0), (11.0, 0.0))
    allowed = np.array([[False, True], [True, True]])
    assert associate(tracks, dets, 20.0, allowed) == ([(0, 1), (1, 0)], [], [])
    assert associate(tracks, dets, 20.0, np.zeros((2, 2), bool)) == ([], [0, 1], [0, 1])


def test_a_track_does_not_jump_to_a_blob_of_another_size() -> None:
    # A lit robot (area 750 px^2) passes by a floor reflection (130 px^2), 12 px off its path,
    # that shows from frame 12 on, and its LED drops out there (frames 12, 13): the track
    # coasts instead of taking the reflection, and picks the robot up again when it is seen.
    # With the area gate off, it sticks to the reflection and the robot starts a new track.
    reflection = (206.0, 212.0)

    def run(cfg: SortConfig) -> Track:
        sort = Sort(cfg)
        for frame in range(40):
            t = frame * DT
            robot = (150.0 + 120.0 * t, 200.0)  # 4 px per frame
            found = [] if 12 <= frame <= 13 else [(robot, 750.0)]
            found += [(reflection, 130.0)] if frame >= 12 else []
            centres = np.array([c for c, _ in found]).reshape(-1, 2)
            tracks = sort.update(centres, t, np.array([a for _, a in found]))
        return next(tr for tr in tracks if tr.id == 1)  # the robot's track, born first

    robot_end = (150.0 + 120.0 * 39 * DT, 200.0)
    kept = run(SortConfig())
    assert kept.detection is not None and math.dist((kept.u, kept.v), robot_end) < 2.0
    stuck = run(SortConfig(area_ratio=0.0))
    assert math.dist((stuck.u, stuck.v), reflection) < 2.0


def test_areas_must_match_the_detections() -> None:
    with pytest.raises(ValueError, match=r"areas must have shape \(1,\)"):
        Sort(SortConfig()).update(pts((1.0, 1.0)), 0.0, np.array([1.0, 2.0]))


def test_new_detection_outside_the_gate_starts_a_tentative_track() -> None:
    sort = Sort(SortConfig(gate_px=40.0, min_hits=2))
    sort.update(pts((100.0, 100.0)), 0.0)
    tracks = by_id(sort.update(pts((100.0, 101.0), (300.0, 300.0)), DT))
    assert tracks[1].confirmed and tracks[1].detection == 0
    assert not tracks[2].confirmed and tracks[2].detection == 1 and tracks[2].hits == 1


def test_equal_time_skips_prediction_and_backwards_time_is_refused() -> None:
    sort = Sort(SortConfig())
    sort.update(pts((10.0, 10.0)), 1.0)
    (track,) = sort.update(pts((11.0, 10.0)), 1.0)
    assert track.hits == 2
    with pytest.raises(ValueError, match="backwards"):
        sort.update(pts((11.0, 10.0)), 0.5)
    with pytest.raises(ValueError, match=r"\(N, 2\)"):
        sort.update(np.zeros((3,)), 2.0)


@pytest.mark.parametrize(
    ("kwargs", "option"),
    [
        ({"max_misses": 0}, "--max-misses"),
        ({"min_hits": 0}, "--min-hits"),
        ({"gate_px": -1.0}, "--gate-px"),
        ({"accel_noise": math.nan}, "--accel-noise"),
        ({"measurement_noise": 0.0}, "--measurement-noise"),
        ({"velocity_std": 0.0}, "--velocity-std"),
        ({"area_ratio": 0.9}, "--area-ratio"),
        ({"area_ratio": math.inf}, "--area-ratio"),
    ],
)
def test_config_errors_name_the_option(kwargs: dict[str, float], option: str) -> None:
    with pytest.raises(ConfigError, match=option):
        SortConfig(**kwargs)  # type: ignore[arg-type]
