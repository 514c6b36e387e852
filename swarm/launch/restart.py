"""When to start a dead process again: systemd's ``Restart=`` with backoff, as pure logic.

``swarm up --restart on-failure`` restarts a process that exited with a non-zero status or was
killed by a signal; one that exited 0 on its own is not restarted (``Restart=on-failure``). The
delay before a restart starts at ``delay`` and doubles with every failure in a row up to
``max_delay`` (``RestartSec=`` with ``RestartSteps=``/``RestartMaxDelaySec=``); a process that
then stays up for ``reset_after`` counts as healthy again and its next failure starts from
``delay``. More than ``burst`` restarts within ``interval`` give up on it
(``StartLimitBurst=``/``StartLimitIntervalSec=``). Times are monotonic seconds.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

from swarm.config import ConfigError

RESTART_MODES = ("no", "on-failure")
"""Values of ``--restart``."""


@dataclass(frozen=True)
class RestartPolicy:
    """How a supervisor restarts dead processes."""

    mode: str = "no"
    """``no`` or ``on-failure``."""
    delay: float = 0.5
    """Delay before the first restart after a healthy run [s]."""
    max_delay: float = 8.0
    """Cap of the doubling delay [s]."""
    reset_after: float = 10.0
    """Uptime after which a restarted process counts as healthy again [s]."""
    burst: int = 5
    """Most restarts of one process within ``interval``; one more gives up on it."""
    interval: float = 60.0
    """Window of ``burst`` [s]."""

    def __post_init__(self) -> None:
        if self.mode not in RESTART_MODES:
            raise ConfigError(f"--restart must be one of {', '.join(RESTART_MODES)}: {self.mode!r}")
        for name in ("delay", "max_delay", "reset_after", "interval"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ConfigError(f"restart {name} must be positive")
        if self.burst < 1:
            raise ConfigError("restart burst must be >= 1")


@dataclass
class _History:
    failures_in_row: int = 0
    started_at: float = -math.inf
    restarts: deque[float] = field(default_factory=deque)


class Restarter:
    """Decides, per process, whether and when to restart it (no processes of its own)."""

    def __init__(self, policy: RestartPolicy) -> None:
        self.policy = policy
        self._history: dict[str, _History] = {}
        self._due: dict[str, float] = {}
        self.gave_up: set[str] = set()
        """Processes that hit the start limit: no more restarts."""

    def died(self, name: str, returncode: int, now: float) -> float | None:
        """Process ``name`` exited with ``returncode`` at ``now``: the time of its restart, or
        None when it is not restarted (mode ``no``, a clean exit, or the start limit hit)."""
        p = self.policy
        if p.mode == "no" or returncode == 0 or name in self.gave_up:
            return None
        h = self._history.setdefault(name, _History())
        if now - h.started_at >= p.reset_after:
            h.failures_in_row = 0
        while h.restarts and now - h.restarts[0] > p.interval:
            h.restarts.popleft()
        if len(h.restarts) >= p.burst:
            self.gave_up.add(name)
            return None
        wait = min(p.delay * 2.0**h.failures_in_row, p.max_delay)
        h.failures_in_row += 1
        self._due[name] = now + wait
        return now + wait

    def due(self, now: float) -> list[str]:
        """Processes whose restart time has come (each returned once); call :meth:`started`
        after starting each."""
        names = sorted(n for n, t in self._due.items() if t <= now)
        for n in names:
            del self._due[n]
        return names

    def started(self, name: str, now: float) -> None:
        """Record that ``name`` was started again at ``now``."""
        h = self._history.setdefault(name, _History())
        h.started_at = now
        h.restarts.append(now)

    @property
    def pending(self) -> dict[str, float]:
        """Restarts scheduled and not yet due: name -> time."""
        return dict(self._due)
