"""Which frames' sense messages each robot gets: at most its control rate of them.

A robot decides at most at its control rate (``robot.control_hz``, 20 Hz), so of a 30 Hz
tracker's sense messages it acts on two in three and skips the third (its event loop's token
bucket, ``swarm/runtime/loop.py``). Sent anyway, the third costs the tracker its encoding, the
router its relay and the robot's process a callback and a wake-up, for nothing. The gate is a
token bucket on the tracker's side at the same rate: each robot's tokens come back at
``rate_hz`` and a message goes when the robot has :data:`THRESHOLD` of them, costing one.

The quarter token above one is the robot's margin. Its own bucket refills at the same rate, so
with a threshold of exactly one, every third message at 30 Hz would reach it just as its token
came back, and any jitter would have it skip that message (and wait two frames). Waiting for
the quarter costs no rate: the tokens are not lost, only spent a frame later, and never reach
the robot's cap of two (1.25 plus two thirds). So the robot decides every message it gets at
once, at the same 20 a second, as fresh as before.

Each robot's bucket starts at its own phase, spread over a token, so that at 30 Hz about two
thirds of the robots get a message each frame instead of all of them on two frames in three:
the bursts that wake every follower at once are a third smaller.
"""

from __future__ import annotations

import math

THRESHOLD = 1.25
"""Tokens a robot's bucket must hold for its message to go [messages]: one, and a margin of a
quarter period (12.5 ms at 20 Hz) for the jitter between the tracker's clock and the robot's."""

GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0
"""The phase step between robots (the golden ratio's fraction: phases spread evenly)."""


class SenseGate:
    """At most ``rate_hz`` sense messages a second per robot; ``rate_hz`` 0 lets every one by.

    :meth:`due` is called once per robot and frame, at the frame's time ``now`` [s, any
    monotonic clock]; it says whether that robot's message is sent. Counters: :attr:`sent`,
    :attr:`held_back` (messages not sent).
    """

    def __init__(self, rate_hz: float) -> None:
        if not (math.isfinite(rate_hz) and rate_hz >= 0):
            raise ValueError(f"sense rate must be >= 0, got {rate_hz}")
        self.rate = rate_hz
        self.sent = 0
        self.held_back = 0
        self._tokens: dict[str, float] = {}
        self._at: dict[str, float] = {}

    def due(self, robot: str, now: float) -> bool:
        """Whether ``robot``'s sense message of the frame at ``now`` [s] is sent."""
        if self.rate == 0:
            self.sent += 1
            return True
        if robot not in self._tokens:  # a first message always goes; then the robot's phase
            # The next one a period or up to two later: never sooner than the robot's own
            # bucket has a token back, whatever the phase.
            self._tokens[robot] = THRESHOLD - 1.0 - (len(self._tokens) * GOLDEN) % 1.0
            self._at[robot] = now
            self.sent += 1
            return True
        elapsed = max(0.0, now - self._at[robot])
        tokens = self._tokens[robot] + elapsed * self.rate
        self._at[robot] = now
        if tokens >= THRESHOLD:
            self._tokens[robot] = min(tokens - 1.0, THRESHOLD)  # at most a frame's wait banked
            self.sent += 1
            return True
        self._tokens[robot] = tokens
        self.held_back += 1
        return False
