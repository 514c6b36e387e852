"""When the Ape-X processes act: the actors' pace, the learner's parameter publications, rates.

No clock of its own: every function and object takes ``now`` [s] (any monotonic clock) from its
caller, so tests drive it tick by tick.
"""

from __future__ import annotations

from collections.abc import Sequence

from swarm.learn.config import TrainConfig

PARAMS_REFRESH_S = 1.0
"""The learner publishes its parameters again at least this often [s], updates or not."""

RATE_WINDOW_S = 2.0
"""The learner's rates (updates/s, env steps/s) are measured over windows this long [s]."""


def transition_budget(cfg: TrainConfig, learner_updates: int) -> float:
    """Transitions one actor may have sent when the learner has made ``learner_updates``.

    With ``--replay-ratio R`` > 0 the actors together stay within learning_starts + updates x
    batch / R transitions (each learner sample then is used about R times); 0: no limit (Ape-X
    as published, actors run free). A negative ``learner_updates`` (no parameters yet) counts
    as 0.
    """
    if cfg.replay_ratio <= 0:
        return float("inf")
    updates = max(learner_updates, 0)
    total = cfg.learning_starts + updates * cfg.batch_size / cfg.replay_ratio
    return total / cfg.actors


class ParamsSchedule:
    """When the learner publishes its parameters: every ``every`` updates, and at least every
    ``refresh_s`` seconds, so that an actor that joined after the last publication (before the
    first updates none come) gets them.

    Call :meth:`due` to ask, :meth:`published` after each publication. Before the first
    publication it is always due.
    """

    def __init__(self, every: int, refresh_s: float = PARAMS_REFRESH_S) -> None:
        self.every = every
        self.refresh_s = refresh_s
        self._updates: int | None = None
        self._at = 0.0

    def due(self, updates: int, now: float) -> bool:
        """Whether to publish at ``updates`` learner updates and time ``now`` [s]."""
        if self._updates is None:
            return True
        return updates - self._updates >= self.every or now - self._at >= self.refresh_s

    def published(self, updates: int, now: float) -> None:
        """Record a publication at ``updates`` learner updates and time ``now`` [s]."""
        self._updates = updates
        self._at = now


class RateWindow:
    """Rates [1/s] of cumulative counters, each measured over a window of at least ``span``.

    The rates are 0 until the first window closes; then each closed window (from the previous
    close, or the start, to the first :meth:`update` at least ``span`` later) gives
    ``(count - count at window start) / window length``, held until the next one closes.
    """

    def __init__(self, now: float, counts: Sequence[float], span: float = RATE_WINDOW_S) -> None:
        self.span = span
        self._start = now
        self._counts = tuple(counts)
        self.rates: tuple[float, ...] = (0.0,) * len(self._counts)
        """The rates of the last closed window [1/s], one per counter."""

    def update(self, now: float, counts: Sequence[float]) -> tuple[float, ...]:
        """The counters' values at ``now`` [s]; returns :attr:`rates`."""
        if now - self._start >= self.span:
            dt = now - self._start
            self.rates = tuple((c - c0) / dt for c, c0 in zip(counts, self._counts, strict=True))
            self._start, self._counts = now, tuple(counts)
        return self.rates
