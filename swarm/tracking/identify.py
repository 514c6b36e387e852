"""Which SORT track is which robot: identification by lighting the robots' LEDs one at a time.

A deterministic state machine, stepped once per processed frame with that frame's SORT tracks; it
returns the LED commands that changed (for the caller to publish on ``led/<robot>``) and keeps
``robot -> track id`` bindings. No I/O, no clocks: every wait is counted in frames, so that it can
be unit-tested with hand-made track lists.

Identification round (at start-up, and later for robots that lost their track):
  every robot of the round is turned off; after ``settle_frames`` the first is lit; after another
  ``settle_frames`` exactly one *new* unbound track must carry a detection (one that had none when
  the LED was lit; tentative tracks count) and is bound to the robot, whose LED stays on, and the
  next robot is lit at once. None or several, or a lit bound robot's track dark at that moment
  (its blob may be the new track): the robot is turned off and tried again once the off state
  has settled, up to ``attempts`` times; then it counts as a failure, stays off, and is retried
  in a later round, ``retry_frames`` after. A bound track that disappears during a round puts
  its robot into the round and restarts the probe in progress. The phase is "identifying" while
  a round runs, "tracking" otherwise.

While tracking:
  - a bound track that disappears from the track list unbinds its robot (LED left on). If it is
    the only unbound robot and exactly one unbound track with a detection was born after the
    lost track's last detection (a reflection that was already there is not the robot), that
    track is bound by elimination; otherwise the unbound robots are re-identified by a round,
    together with any robot whose ambiguity with them (below) is still unresolved.
  - ambiguity: two bound tracks closer than ``blink_distance_px`` mark the pair. Once both are
    bound and apart again, the first robot of the pair (in ``robots`` order) is turned off for
    ``settle_frames``: the track that lost its detection is that robot; if it was bound to the
    other, the bindings are swapped (counted in ``swaps``). The LED is then lit again. An
    inconclusive blink (both or neither track dark) is judged again after another
    ``settle_frames``, up to ``attempts`` times, then both robots are re-identified.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from swarm.config import IdentifyConfig
from swarm.tracking.sort import Track


@dataclass(frozen=True)
class LedState:
    """An LED command: colour [0..255 per channel] and brightness [0..1]."""

    r: int
    g: int
    b: int
    brightness: float


LED_ON = LedState(255, 255, 255, 1.0)
LED_OFF = LedState(0, 0, 0, 0.0)


@dataclass
class IdentifyCounters:
    """Event counts of one :class:`Identifier`; ``Identifier.counters`` gives them as a dict."""

    identified: int = 0
    """bindings made by lighting a robot alone"""
    reidentifications: int = 0
    """of ``identified``, robots that had been bound before"""
    eliminations: int = 0
    """bindings made by elimination (one lost robot, one new track)"""
    failures: int = 0
    """robots not found after ``attempts`` tries (retried later)"""
    lost: int = 0
    """bound tracks that disappeared"""
    ambiguities: int = 0
    """pairs of bound tracks that came within ``blink_distance_px``"""
    resolved: int = 0
    """ambiguities resolved by a blink"""
    swaps: int = 0
    """of ``resolved``, those that swapped the two bindings"""
    unresolved: int = 0
    """ambiguities whose blinks stayed inconclusive (both robots re-identified)"""


@dataclass
class _Blink:
    """An ambiguity being resolved: ``robot`` is off, its partner ``other`` on."""

    robot: str
    other: str
    robot_track: int
    other_track: int
    wait: int = 0
    tries: int = 0


HISTORY = 64
"""Frames of detection history kept per track, for judging a probe."""


class Identifier:
    """Binds SORT tracks to robots by their LEDs (see the module docstring)."""

    def __init__(self, robots: Sequence[str], cfg: IdentifyConfig) -> None:
        self._robots = tuple(robots)
        if not self._robots:
            raise ValueError("robots must name at least one robot")
        if len(set(self._robots)) != len(self._robots):
            raise ValueError(f"robots has duplicate ids: {','.join(self._robots)}")
        self._order = {r: i for i, r in enumerate(self._robots)}
        self.cfg = cfg
        self._counts = IdentifyCounters()
        self._frame = 0
        self._bind: dict[str, int] = {}
        self._led: dict[str, LedState] = {}
        self._ever_bound: set[str] = set()
        self._last_seen: dict[str, int] = {}  # bound robot -> frame its track last had a detection
        self._born: dict[int, int] = {}  # live track id -> frame it was first seen
        self._lost: dict[str, int] = {}  # unbound robot, LED on -> frame its track was last seen
        self._retry: dict[str, int] = {}  # failed robot -> frames until it is retried
        self._marks: set[tuple[str, str]] = set()  # ambiguous pairs, in robots order
        # the identification round; _queue is None when no round runs
        self._queue: deque[str] | None = deque()  # the first step starts the first round
        self._probe: str | None = None  # the robot lit alone, or None while settling off
        self._wait = 0
        self._tries: dict[str, int] = {}
        self._lit_frame = 0  # the frame on which the probe's LED was lit
        self._seen: dict[int, deque[int]] = {}  # live track id -> frames it had a detection
        self._blink: _Blink | None = None
        self._changes: dict[str, LedState] = {}

    # ------------------------------------------------------------------------------------------
    # Public view
    # ------------------------------------------------------------------------------------------

    @property
    def robots(self) -> tuple[str, ...]:
        return self._robots

    @property
    def counters(self) -> dict[str, int]:
        """Event counts by name: the fields of :class:`IdentifyCounters` (a copy)."""
        return dataclasses.asdict(self._counts)

    @property
    def bindings(self) -> dict[str, int]:
        """Robot -> track id, for the robots currently identified."""
        return dict(self._bind)

    @property
    def phase(self) -> str:
        """Either "identifying" (an identification round runs) or "tracking"."""
        return "identifying" if self._queue is not None else "tracking"

    @property
    def leds(self) -> dict[str, LedState]:
        """The LED state last commanded to each robot (empty before the first step)."""
        return dict(self._led)

    @property
    def ambiguous(self) -> set[tuple[str, str]]:
        """Pairs of robots whose bindings may have been swapped and are not resolved yet."""
        return set(self._marks)

    def step(self, tracks: Sequence[Track]) -> dict[str, LedState]:
        """Advance one frame with this frame's tracks; return the LED commands that changed."""
        self._frame += 1
        self._changes = {}
        by_id = {t.id: t for t in tracks}
        self._born = {tid: self._born.get(tid, self._frame) for tid in by_id}
        self._seen = {tid: self._seen.get(tid, deque(maxlen=HISTORY)) for tid in by_id}
        for t in tracks:
            if t.detection is not None:
                self._seen[t.id].append(self._frame)
        if self._frame == 1:
            self._start_round(self._robots)

        for robot in self._robots:  # bound tracks that vanished
            tid = self._bind.get(robot)
            if tid is not None and tid not in by_id:
                self._lose(robot)
        for robot, tid in self._bind.items():
            if by_id[tid].detection is not None:
                self._last_seen[robot] = self._frame
        self._mark_ambiguities(by_id)

        if self._queue is not None:
            self._advance_round(tracks)
        elif self._blink is not None:
            self._advance_blink(by_id)
        else:
            self._idle(tracks, by_id)
        return self._changes

    # ------------------------------------------------------------------------------------------
    # Helpers
    # ------------------------------------------------------------------------------------------

    def _set_led(self, robot: str, state: LedState) -> None:
        if self._led.get(robot) != state:
            self._led[robot] = state
            self._changes[robot] = state

    def _in_order(self, robots: Iterable[str]) -> list[str]:
        return sorted(set(robots), key=self._order.__getitem__)

    def _bind_robot(self, robot: str, tid: int) -> None:
        self._bind[robot] = tid
        self._ever_bound.add(robot)
        self._last_seen[robot] = self._frame

    def _unbind(self, robot: str) -> None:
        self._bind.pop(robot, None)
        self._last_seen.pop(robot, None)

    def _partners(self, robots: Iterable[str]) -> set[str]:
        """Bound robots with an unresolved ambiguity with one of ``robots``."""
        group = set(robots)
        out: set[str] = set()
        for a, b in self._marks:
            if a in group and b in self._bind:
                out.add(b)
            if b in group and a in self._bind:
                out.add(a)
        return out - group

    def _unbound_detected(self, tracks: Sequence[Track]) -> list[Track]:
        bound = set(self._bind.values())
        return [t for t in tracks if t.detection is not None and t.id not in bound]

    def _lose(self, robot: str) -> None:
        """The track bound to ``robot`` disappeared."""
        self._counts.lost += 1
        last_seen = self._last_seen.get(robot, self._frame)
        self._unbind(robot)
        if self._blink is not None and robot in (self._blink.robot, self._blink.other):
            self._set_led(self._blink.robot, LED_ON)
            self._blink = None
        if self._queue is None:
            self._lost[robot] = last_seen
            return
        # During a round: queue it (and partners whose binding is now suspect), off; a probe
        # in progress is restarted, since the lost robot's blob could pass for the probe's.
        self._enqueue([robot, *self._partners([robot])])
        if self._probe is not None:
            self._set_led(self._probe, LED_OFF)
            self._queue.appendleft(self._probe)
            self._probe = None
        self._wait = 0

    def _mark_ambiguities(self, by_id: dict[int, Track]) -> None:
        limit = self.cfg.blink_distance_px
        if limit <= 0:
            return
        bound = [r for r in self._robots if r in self._bind]
        for i, a in enumerate(bound):
            ta = by_id[self._bind[a]]
            for b in bound[i + 1 :]:
                tb = by_id[self._bind[b]]
                if (a, b) not in self._marks and math.hypot(ta.u - tb.u, ta.v - tb.v) < limit:
                    self._marks.add((a, b))
                    self._counts.ambiguities += 1

    # ------------------------------------------------------------------------------------------
    # Identification rounds
    # ------------------------------------------------------------------------------------------

    def _enqueue(self, robots: Iterable[str]) -> None:
        assert self._queue is not None
        for robot in self._in_order(robots):
            self._unbind(robot)
            self._lost.pop(robot, None)
            self._retry.pop(robot, None)
            self._marks = {m for m in self._marks if robot not in m}
            self._set_led(robot, LED_OFF)
            if robot not in self._queue and robot != self._probe:
                self._queue.append(robot)
                self._tries[robot] = 0

    def _start_round(self, robots: Iterable[str]) -> None:
        self._queue = deque()
        self._probe = None
        self._wait = 0
        self._tries = {}
        self._enqueue(robots)

    def _end_round(self) -> None:
        self._queue = None
        self._probe = None
        self._wait = 0

    def _light_next(self, tracks: Sequence[Track]) -> None:
        assert self._queue is not None
        if not self._queue:
            self._end_round()
            return
        self._probe = self._queue.popleft()
        self._set_led(self._probe, LED_ON)
        self._lit_frame = self._frame
        self._wait = 0

    def _advance_round(self, tracks: Sequence[Track]) -> None:
        assert self._queue is not None
        self._wait += 1
        if self._wait < self.cfg.settle_frames:
            return
        robot = self._probe
        if robot is None:  # the off state has settled
            self._light_next(tracks)
            return
        # candidates: unbound tracks dark in the two frames up to the lighting and seen at
        # least twice since (a transient glint is seen once; one dropped frame is tolerated)
        bound = set(self._bind.values())
        lit = self._lit_frame
        before = lit - 2
        new = [
            t
            for t in tracks
            if t.id not in bound
            and not any(before < f <= lit for f in self._seen[t.id])
            and sum(f > lit for f in self._seen[t.id]) >= 2
            and t.misses <= 1
        ]
        # a lit, bound robot whose track went dark near the candidate may have jumped to it:
        # that new track would pass for the probe's, so the probe counts as inconclusive
        by_id = {t.id: t for t in tracks}
        dark = [
            r
            for r, tid in self._bind.items()
            if by_id[tid].detection is None
            and self._led.get(r) == LED_ON
            and any(
                math.hypot(by_id[tid].u - c.u, by_id[tid].v - c.v) < self.cfg.jump_px for c in new
            )
        ]
        if len(new) == 1 and not dark:
            if robot in self._ever_bound:
                self._counts.reidentifications += 1
            self._counts.identified += 1
            self._bind_robot(robot, new[0].id)
            self._light_next(tracks)
            return
        self._set_led(robot, LED_OFF)
        self._tries[robot] = self._tries.get(robot, 0) + 1
        if self._tries[robot] < self.cfg.attempts:
            self._queue.appendleft(robot)
        else:
            self._counts.failures += 1
            self._retry[robot] = self.cfg.retry_frames
        self._probe = None
        self._wait = 0
        if not self._queue:
            self._end_round()

    # ------------------------------------------------------------------------------------------
    # Tracking
    # ------------------------------------------------------------------------------------------

    def _idle(self, tracks: Sequence[Track], by_id: dict[int, Track]) -> None:
        for robot in self._retry:
            self._retry[robot] -= 1
        unbound = [r for r in self._robots if r not in self._bind]
        if len(unbound) == 1 and unbound[0] in self._lost:
            robot = unbound[0]
            since = self._lost[robot]
            new = [t for t in self._unbound_detected(tracks) if self._born[t.id] > since]
            if len(new) == 1:
                del self._lost[robot]
                self._bind_robot(robot, new[0].id)
                self._counts.eliminations += 1
                return
        due = [r for r in unbound if r in self._lost or self._retry.get(r, 1) <= 0]
        if due:
            self._start_round([*due, *self._partners(due)])
            return
        for a, b in sorted(self._marks, key=lambda m: (self._order[m[0]], self._order[m[1]])):
            if a not in self._bind or b not in self._bind:
                continue
            ta, tb = by_id[self._bind[a]], by_id[self._bind[b]]
            if math.hypot(ta.u - tb.u, ta.v - tb.v) >= self.cfg.blink_distance_px:
                self._blink = _Blink(a, b, ta.id, tb.id)
                self._set_led(a, LED_OFF)
                return

    def _advance_blink(self, by_id: dict[int, Track]) -> None:
        blink = self._blink
        assert blink is not None
        blink.wait += 1
        if blink.wait < self.cfg.settle_frames:
            return
        robot_dark = by_id[blink.robot_track].detection is None
        other_dark = by_id[blink.other_track].detection is None
        pair = (blink.robot, blink.other)
        if robot_dark != other_dark:
            if other_dark:  # the robot turned off is the one on the other's track
                self._bind[blink.robot] = blink.other_track
                self._bind[blink.other] = blink.robot_track
                self._counts.swaps += 1
            self._counts.resolved += 1
            self._marks.discard(pair)
            self._set_led(blink.robot, LED_ON)
            self._blink = None
            return
        blink.tries += 1
        blink.wait = 0
        if blink.tries < self.cfg.attempts:
            return  # judge again after another settle_frames, the LED still off
        self._counts.unresolved += 1
        self._blink = None
        self._marks.discard(pair)
        self._start_round(pair)


class OrderIdentifier:
    """Binds confirmed tracks to robots in order of appearance, without touching any LED.

    For inputs whose LEDs the tracker cannot switch (a recorded video): the first confirmed
    track is ``robots[0]``, the next ``robots[1]``, and so on; a robot whose track dies is free
    again and takes the next new confirmed track. Identities are only as good as that order, so
    this is for checking detection and tracking on recordings, not for running robots.
    """

    def __init__(self, robots: Sequence[str]) -> None:
        if not robots:
            raise ValueError("robots must name at least one robot")
        self._robots = tuple(robots)
        self._bind: dict[str, int] = {}
        self._counts = {"identified": 0, "lost": 0}

    @property
    def robots(self) -> tuple[str, ...]:
        return self._robots

    @property
    def counters(self) -> dict[str, int]:
        return dict(self._counts)

    @property
    def bindings(self) -> dict[str, int]:
        return dict(self._bind)

    @property
    def phase(self) -> str:
        return "tracking" if len(self._bind) == len(self._robots) else "identifying"

    def step(self, tracks: Sequence[Track]) -> dict[str, LedState]:
        """Update the bindings from this frame's tracks; never asks for an LED change."""
        live = {tr.id for tr in tracks}
        for robot, tid in list(self._bind.items()):
            if tid not in live:
                del self._bind[robot]
                self._counts["lost"] += 1
        bound = set(self._bind.values())
        free = [r for r in self._robots if r not in self._bind]
        for tr in sorted(tracks, key=lambda tr: tr.id):
            if free and tr.confirmed and tr.id not in bound:
                self._bind[free.pop(0)] = tr.id
                self._counts["identified"] += 1
        return {}
