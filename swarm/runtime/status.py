"""Periodic status of one process on ``status/<role>/<id>``."""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from swarm.bus import Bus
from swarm.messages import MAX_LATENCY_SAMPLES, Status
from swarm.runtime.logs import LogForwarder

FINAL_FLUSH_S = 0.05
"""Time the last status gets to leave before the Zenoh session closes [s]."""


class StatusReporter:
    """Publishes a :class:`~swarm.messages.Status` at most every ``period`` seconds.

    Counters are the bus's (rx, tx, dropped, dropped_<family>) plus those the role adds.
    Latency samples [ms] are collected with :meth:`add_latency` and sent with the next status
    (at most :data:`~swarm.messages.MAX_LATENCY_SAMPLES`; extra samples are subsampled away).
    The process's log lines go out with each status on ``log/<role>/<id>``
    (:class:`~swarm.runtime.logs.LogForwarder`; counters ``log_lines``, ``log_dropped``).
    """

    def __init__(
        self,
        bus: Bus,
        period: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._bus = bus
        # High priority: a status tells the process alive, and must pass a link that a burst of
        # data (truth, sense, frames) congests; a run counts 3 s without one as a failure.
        self._pub = bus.publisher(
            bus.keys.status(bus.role, bus.ident), Status, express=False, high_priority=True
        )
        self._period = period
        self._clock = clock
        self._last = -float("inf")
        self._latency: list[float] = []
        self._seen = 0
        self._logs = LogForwarder(bus)

    def add_latency(self, ms: float) -> None:
        """Record one sense-to-command latency [ms] (reservoir-limited per period)."""
        self._seen += 1
        if len(self._latency) < MAX_LATENCY_SAMPLES:
            self._latency.append(max(0.0, ms))

    def due(self) -> bool:
        """Whether :meth:`maybe_publish` would publish now (so that a caller builds its
        counters only then)."""
        return self._due(self._clock())

    def _due(self, now: float) -> bool:
        return now - self._last >= self._period

    def maybe_publish(
        self,
        state: str = "running",
        counters: dict[str, float] | None = None,
        mode: str | None = None,
        force: bool = False,
    ) -> bool:
        """Publish if the period has passed (or ``force``); return whether it did."""
        now = self._clock()
        if not force and not self._due(now):
            return False
        self._last = now
        self._logs.flush()
        merged = self._bus.stats.counters()
        merged["log_lines"] = self._logs.sent
        merged["log_dropped"] = self._logs.dropped
        if counters:
            # A counter that is not known yet (NaN) is left out rather than sent.
            merged.update({k: v for k, v in counters.items() if math.isfinite(v)})
        self._pub.send(
            role=self._bus.role,
            id=self._bus.ident,
            state=state,
            counters=merged,
            mode=mode,
            latency_ms=tuple(self._latency),
        )
        self._latency = []
        return True

    def final(self, counters: dict[str, float] | None = None, mode: str | None = None) -> None:
        """Publish the last status ("stopping") and give it time to leave before the session
        closes (every process calls this once, just before leaving its ``with Bus`` block)."""
        for _ in range(4):  # what waits, but not forever behind a thread that keeps logging
            if not self._logs.flush():
                break
        self.maybe_publish("stopping", counters, mode=mode, force=True)
        self._logs.close()
        time.sleep(FINAL_FLUSH_S)
