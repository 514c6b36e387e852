"""Tests of swarm.runtime.loop: RateLoop (absolute schedule, missed ticks, no bursts, stop) and
EventLoop (a tick per input, capped at its rate, deadline ticks, starvation, stop)."""

from __future__ import annotations

import itertools
import math
import threading
import time

import numpy as np
import pytest

from swarm.runtime.loop import MAX_HOLD_PERIODS, EventLoop, RateLoop


class FakeTime:
    """A clock that only moves when told to, and a stop flag whose wait() moves it.

    ``stop.wait(delay)`` never blocks: it advances the clock by ``delay`` (as a real wait that
    times out would), records the delay and returns whether the flag is set. ``stop_after``
    sets the flag during the n-th wait, as a signal arriving while the loop sleeps would.
    """

    def __init__(self, start: float = 100.0) -> None:
        self.now = start
        self.waits: list[float] = []
        self.stop_after: int | None = None
        clock = self

        class _Stop(threading.Event):
            def wait(self, timeout: float | None = None) -> bool:
                assert timeout is not None and timeout > 0
                clock.waits.append(timeout)
                if clock.stop_after is not None and len(clock.waits) >= clock.stop_after:
                    self.set()
                    return True
                clock.now += timeout
                return self.is_set()

        self.stop = _Stop()

    def __call__(self) -> float:
        return self.now

    def work(self, seconds: float) -> None:
        self.now += seconds


def test_first_tick_is_immediate() -> None:
    ft = FakeTime()
    loop = RateLoop(4.0, ft.stop, ft)
    assert loop.period == 0.25
    assert loop.wait() is True
    assert ft.waits == []
    assert (loop.ticks, loop.missed) == (1, 0)


def test_ticks_follow_an_absolute_schedule() -> None:
    ft = FakeTime(start=10.0)
    loop = RateLoop(4.0, ft.stop, ft)
    starts = []
    for k in range(8):
        assert loop.wait()
        starts.append(ft.now)
        ft.work(0.1 if k % 2 else 0.05)  # work shorter than the period, varying
    assert starts == pytest.approx([10.0 + 0.25 * k for k in range(8)])
    # Sleeps make up the rest of each period: no drift from the time spent working.
    assert ft.waits == pytest.approx([0.2, 0.15] * 3 + [0.2])
    assert (loop.ticks, loop.missed) == (8, 0)


def test_overrun_counts_the_skipped_slots() -> None:
    ft = FakeTime(start=0.0)
    loop = RateLoop(1.0, ft.stop, ft)  # slots at 0, 1, 2, ...
    assert loop.wait()  # slot 0
    ft.work(3.5)  # slots 1 and 2 pass while working; slot 3 has begun
    assert loop.wait()
    assert loop.missed == 2 and loop.last_skipped == 2
    assert ft.waits == []  # late already: no sleep
    assert loop.wait()  # the next tick waits for slot 4
    assert loop.last_skipped == 0  # on time
    assert ft.waits == pytest.approx([0.5])
    assert ft.now == pytest.approx(4.0)
    assert (loop.ticks, loop.missed) == (3, 2)


def test_overrun_does_not_burst() -> None:
    ft = FakeTime(start=0.0)
    loop = RateLoop(10.0, ft.stop, ft)
    assert loop.wait()
    ft.work(1.05)  # slots 0.1 .. 0.9 are over, slot 1.0 has begun
    assert loop.wait()
    assert loop.missed == 9
    # After the late tick, every tick waits for its own slot: one tick per period, none at once.
    starts = []
    for _ in range(5):
        assert loop.wait()
        starts.append(ft.now)
    assert len(ft.waits) == 5 and all(w > 0 for w in ft.waits)
    assert [b - a for a, b in itertools.pairwise(starts)] == pytest.approx([0.1] * 4)
    assert starts[0] == pytest.approx(1.1)
    assert loop.missed == 9 and loop.ticks == 7


def test_late_by_less_than_a_period_is_not_missed() -> None:
    ft = FakeTime(start=0.0)
    loop = RateLoop(1.0, ft.stop, ft)
    loop.wait()
    ft.work(1.75)  # slot 1 started 0.75 ago and is not over
    assert loop.wait()
    assert loop.missed == 0 and ft.waits == []
    loop.wait()
    assert ft.now == pytest.approx(2.0)  # slot 2 keeps its place
    assert loop.missed == 0


def test_late_by_exactly_a_period_is_missed() -> None:
    ft = FakeTime(start=0.0)
    loop = RateLoop(1.0, ft.stop, ft)
    loop.wait()
    ft.work(2.0)  # slot 1 is over as slot 2 begins
    assert loop.wait()
    assert loop.missed == 1
    loop.wait()
    assert ft.now == pytest.approx(3.0)


def test_missed_ticks_accumulate() -> None:
    ft = FakeTime(start=0.0)
    loop = RateLoop(2.0, ft.stop, ft)
    loop.wait()
    for _ in range(3):
        ft.work(1.25)  # 2.5 periods of work after each tick
        loop.wait()
    assert loop.ticks == 4
    # t=1.25: slot 1 at 0.5 skipped and 1.0 current -> 1 missed (next 1.5)
    # t=2.5: from 1.5: 2 skipped, current 2.5 (next 3.0)
    # t=3.75: from 3.0: 1 skipped, current 3.5 (next 4.0)
    assert loop.missed == 4


def test_returns_false_when_stop_is_set_before_waiting() -> None:
    ft = FakeTime()
    loop = RateLoop(4.0, ft.stop, ft)
    assert loop.wait()
    ft.stop.set()
    assert loop.wait() is False
    assert loop.wait() is False
    assert loop.ticks == 1


def test_returns_false_when_stop_is_set_with_no_delay_left() -> None:
    ft = FakeTime()
    loop = RateLoop(4.0, ft.stop, ft)
    ft.stop.set()
    assert loop.wait() is False  # the first slot needs no sleep, but the flag is set
    assert loop.ticks == 0


def test_returns_false_when_stop_is_set_during_the_wait() -> None:
    ft = FakeTime()
    loop = RateLoop(4.0, ft.stop, ft)
    assert loop.wait()
    ft.stop_after = 1
    assert loop.wait() is False
    assert loop.ticks == 1


@pytest.mark.parametrize("rate", [0.0, -1.0, math.nan, math.inf, -math.inf])
def test_rejects_a_bad_rate(rate: float) -> None:
    with pytest.raises(ValueError, match="rate"):
        RateLoop(rate, threading.Event())


def test_real_clock_paces_the_loop() -> None:
    stop = threading.Event()
    loop = RateLoop(200.0, stop)  # 5 ms period
    t0 = time.monotonic()
    for _ in range(21):
        assert loop.wait()
    elapsed = time.monotonic() - t0
    assert elapsed >= 20 * 0.005 - 0.002  # 20 periods after the immediate first tick
    assert elapsed < 1.0
    assert loop.ticks == 21


def test_real_stop_interrupts_a_long_wait() -> None:
    stop = threading.Event()
    loop = RateLoop(0.1, stop)  # a 10 s period
    assert loop.wait()
    timer = threading.Timer(0.05, stop.set)
    timer.start()
    t0 = time.monotonic()
    try:
        assert loop.wait() is False
    finally:
        timer.cancel()
    assert time.monotonic() - t0 < 2.0
    assert loop.ticks == 1


def test_arrival_is_the_send_time_clipped_to_the_polling_window() -> None:
    from swarm.runtime.loop import arrival_time

    assert arrival_time(10.03, 10.05, 10.0) == 10.03  # sent within the window: then
    assert arrival_time(9.5, 10.05, 10.0) == 10.0  # sent long ago (delayed): after the last poll
    assert arrival_time(10.2, 10.05, 10.0) == 10.05  # a clock ahead: no later than now
    assert arrival_time(10.03, 10.05, None) == 10.05  # first poll: now


class FakeInput(threading.Event):
    """An EventLoop's wake event on a fake clock: inputs arrive at the given times, and
    ``wait(timeout)`` moves the clock to the next arrival within the timeout (setting the
    event), or by the whole timeout."""

    def __init__(self, clock: FakeTime, arrivals: list[float]) -> None:
        super().__init__()
        self.clock = clock
        self.arrivals = sorted(arrivals)

    def wait(self, timeout: float | None = None) -> bool:
        assert timeout is not None and timeout > 0
        if self.arrivals and self.arrivals[0] <= self.clock.now + timeout:
            self.clock.now = max(self.clock.now, self.arrivals.pop(0))
            self.set()
            return True
        self.clock.now += timeout
        return self.is_set()


def run_event_loop(
    arrivals: list[float], until: float, rate_hz: float = 20.0, hold_s: float | None = None
) -> tuple:
    ft = FakeTime(0.0)
    wake = FakeInput(ft, arrivals)
    loop = EventLoop(rate_hz, ft.stop, clock=ft, wake=wake, max_hold_s=hold_s)
    times = []
    while ft.now < until and loop.wait():
        times.append(round(ft.now, 6))
    return loop, times


def test_an_event_loop_ticks_on_each_input_at_once() -> None:
    # 20 Hz input into a 20 Hz loop: every message is decided when it arrives.
    arrivals = [0.063 + 0.05 * k for k in range(10)]
    loop, times = run_event_loop(arrivals, until=0.5)
    assert times[0] == 0.0  # the first tick is at once (a deadline tick: no input yet)
    assert times[1:] == [round(a, 6) for a in arrivals]
    assert loop.input_ticks == 10 and loop.held == 0 and loop.missed == 0


def test_an_event_loop_holds_input_that_comes_faster_than_its_rate() -> None:
    # 30 Hz input into a 20 Hz loop: 20 input ticks a second, never three within a period (its
    # burst is two; the first tick, a deadline tick, costs no token); each input is decided
    # when it arrives or left to the next one.
    arrivals = [0.001 + k / 30.0 for k in range(60)]
    loop, times = run_event_loop(arrivals, until=2.0)
    inputs = times[1:]
    assert all(c - a >= 0.05 - 1e-9 for a, c in zip(inputs, inputs[2:], strict=False))
    assert {t for t in times[1:] if t <= arrivals[-1]} <= {round(a, 6) for a in arrivals}
    assert loop.held == 0 and loop.skipped > 15
    assert 38 <= loop.input_ticks <= 43  # about 20 Hz, not 30


def test_an_event_loop_holds_input_that_finds_a_token_soon() -> None:
    # 25 Hz input into a 20 Hz loop holding up to 12.5 ms: some inputs wait for a token, never
    # beyond the hold; the others are left to the next input. With the default hold (a
    # twentieth of a period) none finds a token that soon here: each is decided or skipped.
    arrivals = [0.001 + k / 25.0 for k in range(50)]
    loop, _ = run_event_loop(arrivals, until=2.0, hold_s=0.0125)
    assert loop.held > 0 and loop.skipped > 0
    assert loop.held_s / loop.held <= 0.0125 + 1e-9
    assert 38 <= loop.input_ticks <= 43
    loop, _ = run_event_loop(arrivals, until=2.0)
    assert loop.max_hold == MAX_HOLD_PERIODS * 0.05 and loop.held == 0 and loop.skipped > 0
    assert 38 <= loop.input_ticks <= 43


@pytest.mark.parametrize("hold_s", [None, 0.0125])
def test_jittered_input_faster_than_the_rate_is_decided_fresh_at_the_rate(
    hold_s: float | None,
) -> None:
    # 30 Hz sensing with +-4 ms of jitter into a 20 Hz loop whose decision takes 1 ms: about 20
    # ticks a second, each on an input at most the hold old; the default hold keeps every
    # decision within 2.5 ms of its input, where a quarter period let some wait up to 12.5 ms
    # for the same rate.
    rng = np.random.default_rng(0)
    arrivals = sorted(0.001 + k / 30.0 + rng.uniform(-0.004, 0.004) for k in range(300))
    ft = FakeTime(0.0)
    loop = EventLoop(20.0, ft.stop, clock=ft, wake=FakeInput(ft, arrivals), max_hold_s=hold_s)
    ages = []
    pending = list(arrivals)
    while ft.now < 10.0 and loop.wait():
        seen = [a for a in pending if a <= ft.now]
        if seen:
            ages.append(ft.now - seen[-1])  # the tick takes the newest input
            pending = pending[len(seen) :]
        ft.work(0.001)
    assert 195 <= loop.input_ticks <= 201  # 20 Hz over the 10 s, either hold
    limit = loop.max_hold + 1e-9
    assert max(ages) <= limit and loop.held_s <= loop.held * limit
    if hold_s is None:
        assert max(ages) <= 0.0025 + 1e-9
    else:
        assert max(ages) > 0.0025  # the longer hold does make some decisions older


def test_an_event_loop_without_input_ticks_at_its_deadline() -> None:
    loop, times = run_event_loop([0.06, 0.12], until=1.0)
    assert times[:3] == [0.0, 0.06, 0.12]
    later = times[3:]
    assert later[0] == pytest.approx(0.12 + 0.1)  # two periods after the last tick
    assert all(b - a == pytest.approx(0.1) for a, b in itertools.pairwise(later))
    assert loop.deadline_ticks == len(later) + 1 and loop.input_ticks == 2


def test_an_event_loop_counts_the_periods_a_starved_tick_started_late() -> None:
    ft = FakeTime(0.0)
    wake = FakeInput(ft, [])
    loop = EventLoop(20.0, ft.stop, clock=ft, wake=wake)
    assert loop.wait()  # t = 0
    ft.work(0.06)
    loop.notify()  # after a period: due at once
    ft.work(0.16)  # but the process was busy for 3.2 periods
    assert loop.wait()
    assert loop.missed == 3 and loop.input_ticks == 1


def test_an_event_loop_stops_when_woken() -> None:
    stop = threading.Event()
    loop = EventLoop(20.0, stop, deadline_s=10.0)
    assert loop.wait()
    threading.Timer(0.05, lambda: (stop.set(), loop.notify())).start()
    start = time.monotonic()
    assert not loop.wait()
    assert time.monotonic() - start < 5.0  # woken, not at the 10 s deadline


def test_an_event_loop_refuses_a_deadline_shorter_than_its_period() -> None:
    with pytest.raises(ValueError, match="deadline"):
        EventLoop(20.0, threading.Event(), deadline_s=0.01)
    with pytest.raises(ValueError, match="rate"):
        EventLoop(0.0, threading.Event())


def test_a_late_tick_does_not_hold_later_input_back() -> None:
    # 20 Hz input into a 20 Hz loop, the first 30 ms after the first tick, and one input that
    # finds the process busy for 15 ms: every other input is decided when it arrives (a cap
    # counted from the previous tick would hold each later one back by that phase, for good).
    arrivals = [0.03 + 0.05 * k for k in range(20)]
    ft = FakeTime(0.0)
    wake = FakeInput(ft, list(arrivals))
    loop = EventLoop(20.0, ft.stop, clock=ft, wake=wake)
    assert loop.wait()  # t = 0
    starts = []
    for k in range(20):
        if k == 4:
            ft.work(arrivals[4] - arrivals[3] + 0.015)  # busy when input 4 arrives
        assert loop.wait()
        starts.append(ft.now)
    assert starts[4] == pytest.approx(arrivals[4] + 0.015)
    del starts[4], arrivals[4]
    assert starts == pytest.approx(arrivals)
    assert loop.held == 0 and loop.missed == 0
