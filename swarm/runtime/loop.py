"""Fixed-rate loops that count the ticks they miss."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable


class RateLoop:
    """Paces a loop at ``rate_hz`` on an absolute schedule t0 + k / rate_hz.

    A tick that starts later than its slot's end has overrun: the slots it skipped are counted
    in :attr:`missed` and the schedule moves on (no burst of catch-up ticks).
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
        self._stop = stop
        self._clock = clock
        self._next = clock()

    def wait(self) -> bool:
        """Sleep until the next slot; return False once the stop flag is set."""
        now = self._clock()
        if now - self._next >= self.period:
            skipped = int((now - self._next) // self.period)
            self.missed += skipped
            self._next += skipped * self.period
        delay = self._next - now
        if delay > 0 and self._stop.wait(delay):
            return False
        if self._stop.is_set():
            return False
        self._next += self.period
        self.ticks += 1
        return True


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
