"""The stall escape of a reaching policy: a follower that stops closing on its target keeps to
one side of it for a while.

A shielded follower can stall at a body: the heading best aligned with its target is unsafe,
and the safe headings it takes step after step alternate between the two sides of it, so it
stays where it is (``timeout_stalled_rate`` in ``swarm eval``). The escape watches the sensed
target distance. Where it has fallen by less than ``min_progress`` over the last
``window_steps`` control periods and the action heading nearest the target's direction is
unsafe now, the follower picks a side of that heading: the side of the heading the policy
chose, or, at a later stall, the other side from the last time. For
``hold_steps`` periods it then acts by the best of the policy's safe headings on that side
(at most 180 deg from the target heading) and goes round the body. Where no safe heading lies on
that side, it acts as the policy says. The escape then watches again from the start.

It only acts in the reach mode and does not change what the network learnt; it is part of how a
model acts (its card's ``escape`` entry), in the follower process and in ``swarm eval``.

Two implementations of one rule: :class:`StallEscape` for one robot in plain floats (the
follower's tick) and :class:`StallEscapes` for a vector of environments (evaluation); a test
checks that they agree step for step.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm.geometry import N_ACTIONS
from swarm.policy.shield import masked_argmax

_SECTOR = 2.0 * math.pi / N_ACTIONS


@dataclass(frozen=True)
class EscapeParams:
    """When a follower counts as stalled, and how long it then keeps to one side."""

    window_steps: int = 120
    """Control periods over which the target distance must fall (120: 6 s at 20 Hz) [-]."""
    min_progress: float = 0.02
    """The fall in target distance over the window below which the follower stalled [m]."""
    hold_steps: int = 60
    """Control periods the follower keeps to the side it picked (60: 3 s at 20 Hz) [-]."""

    def __post_init__(self) -> None:
        for name in ("window_steps", "hold_steps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"escape '{name}' must be an integer >= 1, got {value!r}")
        p = self.min_progress
        number = isinstance(p, int | float) and not isinstance(p, bool)
        if not (number and math.isfinite(p) and p > 0):
            raise ValueError(f"escape 'min_progress_m' must be a positive number, got {p!r}")

    def card(self) -> dict[str, Any]:
        """The ``escape`` entry of a model card."""
        return {
            "window_steps": self.window_steps,
            "min_progress_m": self.min_progress,
            "hold_steps": self.hold_steps,
        }

    @classmethod
    def from_card(cls, entry: Any) -> EscapeParams | None:
        """Inverse of :meth:`card`; ``None`` or ``False`` (a card without the escape) give None.

        Raises:
            ValueError: not a mapping, unknown keys, or values :class:`EscapeParams` refuses.
        """
        if entry is None or entry is False:
            return None
        if not isinstance(entry, Mapping):
            raise ValueError(f"escape entry must be false or a mapping, got {entry!r}")
        known = {"window_steps", "min_progress_m", "hold_steps"}
        if set(entry) - known:
            raise ValueError(f"escape entry has unknown keys {sorted(set(entry) - known)}")
        base = cls()
        return cls(
            window_steps=entry.get("window_steps", base.window_steps),
            min_progress=entry.get("min_progress_m", base.min_progress),
            hold_steps=entry.get("hold_steps", base.hold_steps),
        )


def target_heading(tx: float, ty: float) -> int:
    """The action heading (``index * 2 pi / 8``) nearest the direction of ``(tx, ty)``."""
    return round(math.atan2(ty, tx) / _SECTOR) % N_ACTIONS


_SIDE_OF_TURN = tuple(
    2 if o == N_ACTIONS // 2 else (0 if o == 0 else (1 if o < N_ACTIONS // 2 else -1))
    for o in range(N_ACTIONS)
)
"""The side of a turn of ``o`` sectors anticlockwise (0..7): +1 anticlockwise (1-3 sectors),
-1 clockwise, 0 none; 4 sectors (opposite) is on both sides: +2. Both twins read it."""


def _side(action: int, heading: int) -> int:
    """The side of ``action`` from ``heading`` (:data:`_SIDE_OF_TURN`)."""
    return _SIDE_OF_TURN[(action - heading) % N_ACTIONS]


class StallEscape:
    """The escape of one robot, in plain floats (the follower process's tick)."""

    def __init__(self, params: EscapeParams) -> None:
        self.params = params
        self._distances: deque[float] = deque(maxlen=params.window_steps)
        self._side = 0
        self._left = 0
        self.held_ticks = 0
        """Periods in which the escape kept to a side, since construction (not cleared by
        :meth:`reset`): the follower's ``escape_ticks`` status counter."""

    def reset(self) -> None:
        """Forget the distances and the side (a new approach)."""
        self._distances.clear()
        self._side = 0
        self._left = 0

    def choose(
        self, target: tuple[float, float], q: Sequence[float], allowed: Sequence[int]
    ) -> int:
        """The action for one control period.

        Args:
            target: sensed vector to the target [m, body-free world frame of the observation].
            q: the policy's 8 action values.
            allowed: the safe actions (the shield's), at least one.
        """
        tx, ty = target
        d = math.hypot(tx, ty)
        chosen = max(allowed, key=q.__getitem__)
        heading = target_heading(tx, ty)
        full = len(self._distances) == self.params.window_steps
        old = self._distances[0] if full else math.inf
        self._distances.append(d)
        if self._left == 0 and old - d < self.params.min_progress and heading not in allowed:
            if self._side == 0:
                first = _side(chosen, heading)
                self._side = first if first in (1, -1) else 1
            else:
                self._side = -self._side
            self._left = self.params.hold_steps
            self._distances.clear()
        if self._left > 0:
            self._left -= 1
            self.held_ticks += 1
            sides = [a for a in allowed if _side(a, heading) in (self._side, 2)]
            if sides:
                return max(sides, key=q.__getitem__)
        return chosen


class StallEscapes:
    """The escape of ``n`` environments at once (``swarm eval``), the rule of
    :class:`StallEscape`."""

    def __init__(self, params: EscapeParams, n: int) -> None:
        self.params = params
        self.n = n
        """Environments."""
        self._distances = np.full((params.window_steps, n), np.inf)
        self._at = 0
        self._side = np.zeros(n, dtype=np.int64)
        self._left = np.zeros(n, dtype=np.int64)

    def reset(self, rows: NDArray[np.bool_]) -> None:
        """Forget the distances and the side of the environments where ``rows`` (n,) is True."""
        self._distances[:, rows] = np.inf
        self._side[rows] = 0
        self._left[rows] = 0

    def choose(
        self, target: NDArray[np.floating[Any]], q: NDArray[np.floating[Any]], mask: ArrayLike
    ) -> NDArray[np.int64]:
        """Actions (n,) from sensed target vectors (n, 2) [m], values (n, 8) and safe masks
        (n, 8) bool (each row with at least one True)."""
        ok = np.asarray(mask, dtype=bool)
        n = len(q)
        rows = np.arange(n)
        d = np.hypot(target[:, 0], target[:, 1])
        chosen = masked_argmax(q, ok)
        heading = np.rint(np.arctan2(target[:, 1], target[:, 0]) / _SECTOR).astype(np.int64)
        heading %= N_ACTIONS
        side = np.asarray(_SIDE_OF_TURN)[
            (np.arange(N_ACTIONS)[None, :] - heading[:, None]) % N_ACTIONS
        ]
        old = self._distances[self._at].copy()
        self._distances[self._at] = d
        self._at = (self._at + 1) % self.params.window_steps
        stalled = (self._left == 0) & (old - d < self.params.min_progress)
        stalled &= ~ok[rows, heading]
        first = side[rows, chosen]
        first = np.where(np.isin(first, (1, -1)), first, 1)
        self._side = np.where(stalled, np.where(self._side == 0, first, -self._side), self._side)
        self._left[stalled] = self.params.hold_steps
        self._distances[:, stalled] = np.inf
        on = self._left > 0
        self._left[on] -= 1
        keep = ok & ((side == self._side[:, None]) | (side == 2))
        use = on & keep.any(axis=1)
        # rows not kept to a side take ``chosen``; their mask is opened so every row has a True
        out: NDArray[np.int64] = np.where(use, masked_argmax(q, keep | ~use[:, None]), chosen)
        return out
