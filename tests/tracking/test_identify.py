"""Tests of swarm.tracking.identify: LED identification, re-identification, swap resolution.

A small fake world stands in for the camera: robots at pixel positions, each LED command taking
effect ``latency`` frames after it is given, a lit and visible robot giving one detection. The
detections go through the real :class:`Sort` (or, where the test must control the track ids, a
hand-made track list) into the :class:`Identifier`, whose LED commands go back into the world.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from swarm.config import ConfigError
from swarm.tracking.identify import LED_OFF, LED_ON, Identifier, IdentifyConfig, LedState
from swarm.tracking.sort import Sort, SortConfig, Track

DT = 1 / 30


@dataclass
class Robot:
    u: float
    v: float
    vu: float = 0.0
    vv: float = 0.0
    visible: bool = True


class World:
    """Robots [px] moving at constant velocity; LEDs that obey commands ``latency`` frames late."""

    def __init__(
        self,
        robots: dict[str, Robot],
        reflections: tuple[tuple[float, float], ...] = (),
        latency: int = 1,
        lit: bool = True,
    ) -> None:
        self.robots = robots
        self.reflections = list(reflections)
        self.latency = latency
        self.lit = dict.fromkeys(robots, lit)
        self.frame = 0
        self._pending: list[tuple[int, str, bool]] = []

    def command(self, changes: dict[str, LedState]) -> None:
        for robot, state in changes.items():
            self._pending.append((self.frame + self.latency, robot, state.brightness > 0))

    def advance(self) -> None:
        self.frame += 1
        for rb in self.robots.values():
            rb.u += rb.vu * DT
            rb.v += rb.vv * DT
        for due, robot, on in self._pending:
            if due <= self.frame:
                self.lit[robot] = on
        self._pending = [p for p in self._pending if p[0] > self.frame]

    def seen(self, robot: str) -> bool:
        return self.lit[robot] and self.robots[robot].visible

    def detections(self) -> np.ndarray:
        pts = [(rb.u, rb.v) for r, rb in self.robots.items() if self.seen(r)]
        return np.array(pts + self.reflections, dtype=np.float64).reshape(-1, 2)

    def owner(self, track: Track) -> str | None:
        """The robot within 5 px of ``track`` (None: a reflection or nothing)."""
        for robot, rb in self.robots.items():
            if math.hypot(track.u - rb.u, track.v - rb.v) < 5.0:
                return robot
        return None


class Loop:
    """World -> detections -> Sort -> Identifier -> LED commands -> world."""

    def __init__(self, world: World, robots: tuple[str, ...], **cfg: int | float) -> None:
        self.world = world
        self.sort = Sort(SortConfig())
        self.ident = Identifier(robots, IdentifyConfig(**cfg))  # type: ignore[arg-type]
        self.tracks: list[Track] = []
        self.log: list[dict[str, LedState]] = []

    def run(self, frames: int) -> None:
        for _ in range(frames):
            self.world.advance()
            self.tracks = self.sort.update(self.world.detections(), self.world.frame * DT)
            changes = self.ident.step(self.tracks)
            self.world.command(changes)
            self.log.append(changes)
            # identification lights at most one unidentified robot at a time
            bound = self.ident.bindings
            assert sum(on and r not in bound for r, on in self.ident_leds_on().items()) <= 1

    def ident_leds_on(self) -> dict[str, bool]:
        return {r: s == LED_ON for r, s in self.ident.leds.items()}

    def assert_correct(self) -> None:
        by_id = {t.id: t for t in self.tracks}
        for robot, tid in self.ident.bindings.items():
            assert self.world.owner(by_id[tid]) == robot, f"{robot} bound to the wrong track"


def three(**extra: Robot) -> dict[str, Robot]:
    return {
        "leader": Robot(200.0, 200.0, 20.0, 0.0),
        "f1": Robot(400.0, 250.0, 0.0, -15.0),
        "f2": Robot(600.0, 300.0, -10.0, 10.0),
        **extra,
    }


# ----------------------------------------------------------------------------------------------
# Start-up
# ----------------------------------------------------------------------------------------------


def test_startup_turns_all_off_then_binds_one_at_a_time() -> None:
    loop = Loop(World(three(), reflections=((800.0, 100.0),)), ("leader", "f1", "f2"))
    assert loop.ident.phase == "identifying"
    loop.run(1)
    assert loop.log[0] == {"leader": LED_OFF, "f1": LED_OFF, "f2": LED_OFF}
    loop.run(40)
    assert loop.ident.phase == "tracking"
    assert set(loop.ident.bindings) == {"leader", "f1", "f2"}
    loop.assert_correct()
    assert all(loop.ident_leds_on().values())
    # lit in order, each alone: the ON commands come one per step, leader first
    ons = [r for changes in loop.log for r, s in changes.items() if s == LED_ON]
    assert ons == ["leader", "f1", "f2"]
    counters = loop.ident.counters
    assert counters["identified"] == 3 and counters["failures"] == 0
    assert counters["reidentifications"] == 0
    # the static reflection is never bound; tracking goes on quietly
    loop.run(60)
    assert loop.log[-60:] == [{}] * 60
    loop.assert_correct()


def test_missing_robot_fails_then_is_retried_later() -> None:
    robots = three()
    robots["f2"].visible = False  # switched on late
    loop = Loop(World(robots), ("leader", "f1", "f2"), attempts=2, retry_frames=30)
    loop.run(40)
    assert loop.ident.phase == "tracking"
    assert set(loop.ident.bindings) == {"leader", "f1"}
    assert loop.ident.counters["failures"] == 1
    assert loop.ident.leds["f2"] == LED_OFF  # a robot not found stays dark
    ons = [r for changes in loop.log for r, s in changes.items() if s == LED_ON]
    assert ons.count("f2") == 2  # two attempts
    robots["f2"].visible = True
    loop.run(50)
    assert loop.ident.phase == "tracking"
    assert set(loop.ident.bindings) == {"leader", "f1", "f2"}
    loop.assert_correct()
    assert loop.ident.counters["identified"] == 3


def test_two_blobs_at_once_is_not_a_binding() -> None:
    # a reflection that flashes on exactly when f1 is lit: f1 must not be bound to either
    loop = Loop(World(three()), ("leader", "f1", "f2"), attempts=3)
    loop.run(9)  # leader is lit at step 5 and bound at step 9, f1 lit at once
    assert loop.ident.bindings.keys() == {"leader"}
    assert loop.ident.leds["f1"] == LED_ON
    loop.world.reflections.append((900.0, 500.0))
    loop.run(4)
    assert "f1" not in loop.ident.bindings and loop.ident.leds["f1"] == LED_OFF
    loop.run(60)  # the reflection is then old: the retry binds f1 alone
    assert set(loop.ident.bindings) == {"leader", "f1", "f2"}
    loop.assert_correct()


# ----------------------------------------------------------------------------------------------
# Lost tracks
# ----------------------------------------------------------------------------------------------


def started(**kwargs: int | float) -> Loop:
    loop = Loop(World(three(), reflections=((800.0, 100.0),)), ("leader", "f1", "f2"), **kwargs)
    loop.run(40)
    assert loop.ident.phase == "tracking" and len(loop.ident.bindings) == 3
    return loop


def test_single_lost_track_is_bound_by_elimination() -> None:
    loop = started()
    before = loop.ident.bindings
    loop.world.robots["f1"].u += 200.0  # a jump beyond the gate: SORT starts a new track
    loop.run(30)
    after = loop.ident.bindings
    assert after["f1"] != before["f1"]
    assert after["leader"] == before["leader"] and after["f2"] == before["f2"]
    loop.assert_correct()
    counters = loop.ident.counters
    assert counters["lost"] == 1 and counters["eliminations"] == 1
    assert counters["reidentifications"] == 0
    assert loop.log[-30:] == [{}] * 30  # no LED needed to blink


def test_old_reflection_is_not_taken_for_a_lost_robot() -> None:
    loop = started(retry_frames=1000)
    loop.world.robots["f1"].visible = False  # out of view: its track dies after max_misses
    loop.run(60)
    assert "f1" not in loop.ident.bindings  # not bound to the reflection
    assert loop.ident.counters["eliminations"] == 0
    assert loop.ident.counters["failures"] == 1  # re-identification tried and gave up
    loop.assert_correct()


def test_two_lost_tracks_are_reidentified_others_stay_lit() -> None:
    loop = started()
    loop.world.robots["leader"].v += 150.0
    loop.world.robots["f2"].u += 150.0
    loop.run(60)
    assert loop.ident.phase == "tracking"
    assert set(loop.ident.bindings) == {"leader", "f1", "f2"}
    loop.assert_correct()
    counters = loop.ident.counters
    assert counters["lost"] == 2 and counters["reidentifications"] == 2
    assert counters["eliminations"] == 0
    assert all("f1" not in changes for changes in loop.log[40:])  # f1 kept its LED on


def test_one_lost_track_and_two_candidates_is_reidentified() -> None:
    loop = started()
    loop.world.robots["f1"].u += 200.0
    loop.world.reflections.append((100.0, 500.0))  # a new reflection at the same moment
    loop.run(60)
    loop.assert_correct()
    assert set(loop.ident.bindings) == {"leader", "f1", "f2"}
    assert loop.ident.counters["eliminations"] == 0
    assert loop.ident.counters["reidentifications"] == 1


# ----------------------------------------------------------------------------------------------
# Ambiguity: a close pass, with hand-made tracks whose ids the test controls
# ----------------------------------------------------------------------------------------------


class HandLoop:
    """Like :class:`Loop`, with tracks made by the test: ``track_of[robot]`` is the id of the
    track following that robot's blob, which the test may swap at will."""

    def __init__(self, world: World, track_of: dict[str, int], **cfg: int | float) -> None:
        self.world = world
        self.track_of = track_of
        self.ident = Identifier(tuple(world.robots), IdentifyConfig(**cfg))  # type: ignore[arg-type]
        self.log: list[dict[str, LedState]] = []

    def tracks(self) -> list[Track]:
        out, det = [], 0
        for robot, tid in sorted(self.track_of.items(), key=lambda kv: kv[1]):
            rb, seen = self.world.robots[robot], self.world.seen(robot)
            detection = det if seen else None
            out.append(Track(tid, rb.u, rb.v, rb.vu, rb.vv, 10, int(not seen), True, detection))
            det += seen
        return out

    def run(self, frames: int) -> None:
        for _ in range(frames):
            self.world.advance()
            changes = self.ident.step(self.tracks())
            self.world.command(changes)
            self.log.append(changes)

    def correct(self) -> bool:
        return self.ident.bindings == self.track_of


def passing(swap: bool) -> HandLoop:
    """a and b pass within 10 px of each other at frame ~60; with ``swap`` the tracker swaps
    their track ids at the closest point."""
    world = World(
        {"a": Robot(100.0, 100.0, 150.0, 0.0), "b": Robot(400.0, 110.0, -150.0, 0.0)}, lit=False
    )
    loop = HandLoop(world, {"a": 1, "b": 2})
    loop.run(20)
    assert loop.correct() and loop.ident.phase == "tracking"
    while world.robots["a"].u < world.robots["b"].u:
        loop.run(1)
        assert loop.correct()
    assert loop.ident.ambiguous == {("a", "b")}
    if swap:
        loop.track_of = {"a": 2, "b": 1}
    return loop


def test_swap_after_a_close_pass_is_resolved_by_a_blink() -> None:
    loop = passing(swap=True)
    assert not loop.correct()
    loop.run(30)
    assert loop.correct()
    assert loop.ident.ambiguous == set()
    counters = loop.ident.counters
    assert counters["ambiguities"] == 1 and counters["resolved"] == 1 and counters["swaps"] == 1
    blink = [c for c in loop.log[-30:] if c]
    assert blink == [{"a": LED_OFF}, {"a": LED_ON}]  # a was blinked once, b stayed lit
    assert loop.ident.leds == {"a": LED_ON, "b": LED_ON}


def test_close_pass_without_a_swap_keeps_the_bindings() -> None:
    loop = passing(swap=False)
    loop.run(30)
    assert loop.correct()
    counters = loop.ident.counters
    assert counters["resolved"] == 1 and counters["swaps"] == 0
    assert loop.ident.ambiguous == set()


def test_inconclusive_blink_reidentifies_both() -> None:
    loop = passing(swap=True)
    loop.world.robots["b"].visible = False  # b hidden: both tracks dark during the blink
    for _ in range(40):
        loop.run(1)
        if loop.ident.counters["unresolved"]:
            break
    assert loop.ident.counters["unresolved"] == 1
    assert loop.ident.counters["resolved"] == 0
    assert loop.ident.phase == "identifying" and loop.ident.bindings == {}
    loop.world.robots["b"].visible = True
    loop.run(30)
    assert loop.ident.phase == "tracking" and loop.correct()
    assert loop.ident.counters["reidentifications"] == 2


def test_lost_partner_of_an_ambiguous_pair_is_reidentified_with_it() -> None:
    # after a merge the tracker keeps one track: which robot it follows is unknown, so both
    # robots are identified again (elimination would only guess)
    loop = passing(swap=True)
    del loop.track_of["b"]  # track 1, bound to a but following b's blob, vanishes
    loop.world.robots["b"].visible = False
    loop.run(1)
    assert loop.ident.phase == "identifying" and loop.ident.bindings == {}
    loop.world.robots["b"].visible = True
    loop.track_of["b"] = 3  # b's blob is tracked again, by a new track
    loop.run(30)
    assert loop.ident.phase == "tracking" and loop.correct()
    assert loop.ident.ambiguous == set()


# ----------------------------------------------------------------------------------------------
# Construction
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "option"),
    [
        ({"settle_frames": 0}, "--settle-frames"),
        ({"attempts": 0}, "--attempts"),
        ({"blink_distance_px": -1.0}, "--blink-distance-px"),
        ({"retry_frames": -1}, "--retry-frames"),
        ({"jump_px": 0.0}, "--jump-px"),
    ],
)
def test_config_errors_name_the_option(kwargs: dict[str, float], option: str) -> None:
    with pytest.raises(ConfigError, match=option):
        IdentifyConfig(**kwargs)  # type: ignore[arg-type]


def test_robot_list_is_validated() -> None:
    with pytest.raises(ValueError, match="at least one"):
        Identifier((), IdentifyConfig())
    with pytest.raises(ValueError, match="duplicate"):
        Identifier(("a", "b", "a"), IdentifyConfig())


def test_bound_robot_jumping_during_a_probe_is_not_taken_for_it() -> None:
    loop = started(retry_frames=1000)
    loop.world.robots["f1"].visible = False  # lost, then probed while out of view
    while loop.ident.leds["f1"] != LED_ON or loop.ident.phase != "identifying":
        loop.run(1)
        assert loop.world.frame < 100
    # f2's blob moves beyond SORT's 40 px gate just after the lighting: a new track, within
    # --jump-px of f2's old one
    loop.world.robots["f2"].u += 45.0
    loop.run(60)
    assert "f1" not in loop.ident.bindings  # never bound to f2's new track
    assert set(loop.ident.bindings) == {"leader", "f2"}
    loop.assert_correct()
    assert loop.ident.counters["failures"] == 1


def test_track_lost_during_a_probe_restarts_it() -> None:
    world = World(
        {"a": Robot(100.0, 100.0), "b": Robot(300.0, 100.0), "c": Robot(500.0, 100.0)}, lit=False
    )
    world.robots["c"].visible = False
    loop = HandLoop(world, {"a": 1, "b": 2, "c": 3}, retry_frames=1000)
    while loop.ident.leds.get("c") != LED_ON:
        loop.run(1)
    assert loop.ident.bindings == {"a": 1, "b": 2}
    loop.run(3)  # the probe of c judges on the next frame
    loop.track_of["b"] = 7  # b's blob jumps to a new track: track 2 vanishes at that frame
    loop.run(1)
    assert "c" not in loop.ident.bindings  # track 7 was not taken for c
    assert loop.ident.leds["b"] == LED_OFF and loop.ident.leds["c"] == LED_OFF
    loop.run(80)
    assert loop.ident.bindings == {"a": 1, "b": 7}
    counters = loop.ident.counters
    assert counters["failures"] == 1 and counters["reidentifications"] == 1


def test_order_identifier_binds_confirmed_tracks_in_order_and_frees_lost_robots() -> None:
    from swarm.tracking.identify import OrderIdentifier
    from swarm.tracking.sort import Track

    def track(tid: int, confirmed: bool = True) -> Track:
        return Track(tid, 0.0, 0.0, 0.0, 0.0, 3, 0, confirmed, 0)

    ident = OrderIdentifier(["a", "b"])
    assert ident.step([track(5, confirmed=False)]) == {}
    assert ident.bindings == {} and ident.phase == "identifying"
    ident.step([track(5), track(3)])
    assert ident.bindings == {"a": 3, "b": 5} and ident.phase == "tracking"
    ident.step([track(5)])  # a's track died
    assert ident.bindings == {"b": 5}
    ident.step([track(5), track(9)])
    assert ident.bindings == {"a": 9, "b": 5}
    assert ident.counters == {"identified": 3, "lost": 1}


def test_a_robot_dark_far_from_the_new_track_does_not_block_the_probe() -> None:
    # With LED dropouts some lit robot is dark in most frames: only one near the candidate
    # track could have jumped to it, so a far one does not make the probe inconclusive.
    world = World({"a": Robot(100.0, 100.0), "b": Robot(500.0, 100.0)}, lit=False)
    loop = HandLoop(world, {"a": 1, "b": 2}, retry_frames=1000)
    while loop.ident.leds.get("b") != LED_ON:
        loop.run(1)
    world.robots["a"].visible = False  # a drops out while b is judged, 400 px away
    loop.run(8)
    assert loop.ident.bindings == {"a": 1, "b": 2}
    assert loop.ident.counters["failures"] == 0
