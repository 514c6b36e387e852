"""Loops that pace a process: at a fixed rate, or on its input (capped at a rate, with a
deadline); both count the ticks they miss."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Protocol


class RateLoop:
    """Paces a loop at ``rate_hz`` on an absolute schedule t0 + k / rate_hz.

    A tick that starts later than its slot's end has overrun: the slots it skipped are counted
    in :attr:`missed` (and :attr:`last_skipped`, those of the last :meth:`wait`) and the schedule
    moves on (no burst of catch-up ticks; a simulator steps their time in its next tick).
    """

    def __init__(
        self,
        rate_hz: float,
        stop: threading.Event,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate must be positive, got {rate_hz}")
        self.period = 1.0 / rate_hz
        self.ticks = 0
        self.missed = 0
        self.last_skipped = 0
        """Slots that the last :meth:`wait` skipped (0 when on time)."""
        self._stop = stop
        self._clock = clock
        self._next = clock()

    def wait(self) -> bool:
        """Sleep until the next slot; return False once the stop flag is set."""
        now = self._clock()
        self.last_skipped = 0
        if now - self._next >= self.period:
            self.last_skipped = int((now - self._next) // self.period)
            self.missed += self.last_skipped
            self._next += self.last_skipped * self.period
        delay = self._next - now
        if delay > 0 and self._stop.wait(delay):
            return False
        if self._stop.is_set():
            return False
        self._next += self.period
        self.ticks += 1
        return True

    def on_message(self, key: str, msg: object) -> None:
        """Input arrived: nothing to do, the loop reads it at its next tick."""

    def counters(self) -> dict[str, float]:
        """``ticks`` and ``missed_ticks``, for a status message."""
        return {"ticks": self.ticks, "missed_ticks": self.missed}


def arrival_time(sent: float, now: float, previous_poll: float | None) -> float:
    """When a message that a loop polled at ``now`` arrived [s, this process's clock].

    It arrived after the previous poll and by ``now``; within that window its send time ``sent``
    (the header's ``t``: the same clock on one host, or NTP) is the best estimate, transport
    latency being far below a control period. So a timeout measured from it is not stretched by
    up to a period of polling. Without a previous poll: ``now``.
    """
    if previous_poll is None:
        return now
    return min(now, max(sent, previous_poll))


MAX_HOLD_PERIODS = 0.05
"""How long an :class:`EventLoop` holds input for a token by default [periods]: 2.5 ms at 20 Hz,
the jitter of an input at the loop's own rate. Holding longer only ages the decision: a 30 Hz
sense stream into a 20 Hz follower, held up to a quarter period, gave a sense-to-command p99 of
14.4 ms with 3 followers (3.6 ms with this hold) at the same 20 ticks a second
(docs/benchmarks.md)."""


class EventLoop:
    """Paces a loop on its input: a tick as soon as :meth:`notify` says that new input arrived,
    within a rate cap; with no input, a deadline tick ``deadline_s`` after the previous tick,
    and every ``deadline_s`` after that, so that a watchdog downstream is still fed and the loop
    notices that its input stopped.

    The cap is a token bucket: input ticks cost a token, tokens come back at ``rate_hz`` and at
    most ``burst`` wait: ``rate_hz`` input ticks a second in the long run, never more than
    ``burst`` in a row. A deadline tick costs none: it comes only after two periods without
    input, and charged, it would leave a loop fed at exactly its rate (the tracker's gated
    sense, ``swarm/tracking/gate.py``) a token short for good. Input that finds no token is
    held until one is there if that is within ``max_hold`` (default :data:`MAX_HOLD_PERIODS` of
    a period; the tick then takes the newest input), else skipped: the next input, or the
    deadline tick, takes its place, so a tick never acts on input older than ``max_hold``.
    Input at the rate itself is decided at once, also after a tick that ran late (a cap
    counted from the previous tick would hold every later input back by that delay, for good);
    input at 30 Hz into a 20 Hz loop is decided at once or skipped, not held a period.

    :meth:`notify` may be called from any thread (a Zenoh callback: it only sets an event).
    Counters: :attr:`ticks` (all), :attr:`input_ticks`, :attr:`deadline_ticks`, :attr:`held`
    (input ticks delayed by the cap), :attr:`held_s` (their total delay [s]), :attr:`skipped`
    (inputs left to a newer one) and :attr:`missed`: the whole periods by which ticks started
    after their due time (input arrival or a token, or the deadline), as a starved process
    would.
    """

    def __init__(
        self,
        rate_hz: float,
        stop: threading.Event,
        deadline_s: float | None = None,
        clock: Callable[[], float] = time.monotonic,
        wake: threading.Event | None = None,
        burst: float = 2.0,
        max_hold_s: float | None = None,
    ) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate must be positive, got {rate_hz}")
        self.rate = rate_hz
        self.period = 1.0 / rate_hz
        self.deadline = 2.0 * self.period if deadline_s is None else deadline_s
        if not (math.isfinite(self.deadline) and self.deadline >= self.period):
            raise ValueError(f"deadline must be at least one period, got {deadline_s}")
        if not (math.isfinite(burst) and burst >= 1):
            raise ValueError(f"burst must be at least 1 tick, got {burst}")
        self.burst = burst
        self.max_hold = MAX_HOLD_PERIODS * self.period if max_hold_s is None else max_hold_s
        if not (math.isfinite(self.max_hold) and self.max_hold >= 0):
            raise ValueError(f"max_hold must be >= 0, got {max_hold_s}")
        self.skipped = 0
        self.ticks = 0
        self.input_ticks = 0
        self.deadline_ticks = 0
        self.held = 0
        self.held_s = 0.0
        self.missed = 0
        self.wake = wake if wake is not None else threading.Event()
        """Set by :meth:`notify` (and by whoever wants the loop to look at its stop flag now)."""
        self._stop = stop
        self._clock = clock
        self._notified: float | None = None
        self._arrived: float | None = None
        self._last: float | None = None
        self._tokens = burst
        self._token_at = -math.inf  # when the bucket holds a whole token again

    def notify(self) -> None:
        """New input arrived: the next tick may run now (any thread; never blocks). The first
        arrival since the last tick is the time a held or late tick is measured from."""
        if self._notified is None:
            self._notified = self._clock()
        self.wake.set()

    def on_message(self, key: str, msg: object) -> None:
        """:meth:`notify`, as a subscription's ``on_message`` (Zenoh's callback thread)."""
        self.notify()

    def counters(self) -> dict[str, float]:
        """``ticks``, ``missed_ticks`` and the input/deadline/held counts, for a status."""
        return {
            "ticks": self.ticks,
            "missed_ticks": self.missed,
            "input_ticks": self.input_ticks,
            "deadline_ticks": self.deadline_ticks,
            "held_ticks": self.held,
            "held_ms": self.held_s * 1000.0,
            "skipped_inputs": self.skipped,
        }

    def wait(self) -> bool:
        """Block until the next tick is due; return False once the stop flag is set."""
        while True:
            if self._stop.is_set():
                return False
            now = self._clock()
            if self.wake.is_set():
                self.wake.clear()
                notified, self._notified = self._notified, None
                if self._arrived is None and not self._stop.is_set():
                    self._arrived = min(notified, now) if notified is not None else now
            if self._arrived is not None and self._token_at - self._arrived > self.max_hold:
                self.skipped += 1  # no token soon enough: the next input takes its place
                self._arrived = None
            if self._arrived is not None:
                due, kind = max(self._arrived, self._token_at), "input"
            elif self._last is None:  # the first tick: at once
                due, kind = now, "deadline"
            else:
                due, kind = self._last + self.deadline, "deadline"
            if now >= due:
                break
            self.wake.wait(due - now)
        if self._stop.is_set():
            return False
        late = now - due
        if late >= self.period:
            self.missed += int(late // self.period)
        if kind == "input":
            assert self._arrived is not None
            if due > self._arrived:
                self.held += 1
                self.held_s += due - self._arrived
            self.input_ticks += 1
        else:
            self.deadline_ticks += 1
        self._arrived = None
        if self._last is not None:
            self._tokens = min(self.burst, self._tokens + (now - self._last) * self.rate)
        if kind == "input":  # a deadline tick costs none: it comes only after input stopped
            self._tokens = max(0.0, self._tokens - 1.0)
        self._token_at = now + max(0.0, 1.0 - self._tokens) * self.period
        self._last = now
        self.ticks += 1
        return True


class ControlLoop(Protocol):
    """What a robot's control loop needs of its pacing: :class:`RateLoop` or :class:`EventLoop`."""

    ticks: int
    missed: int

    def wait(self) -> bool: ...

    def on_message(self, key: str, msg: object) -> None: ...

    def counters(self) -> dict[str, float]: ...


def control_loop(
    mode: str, rate_hz: float, stop: threading.Event, wake: threading.Event
) -> RateLoop | EventLoop:
    """The loop of ``--control`` ``mode``: ``event`` (an :class:`EventLoop` on ``wake``, whose
    deadline is two periods) or ``tick`` (a :class:`RateLoop`) at ``rate_hz``."""
    if mode == "event":
        return EventLoop(rate_hz, stop, wake=wake)
    if mode == "tick":
        return RateLoop(rate_hz, stop)
    raise ValueError(f"control mode must be event or tick, got {mode!r}")
