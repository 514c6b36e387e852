"""Truth-mode sensing: ground truth in, per-robot local measurements out, with modelled errors.

This stands in for the camera pipeline in simulation. Its errors are configurable so that
robustness can be tested: Gaussian noise on positions, bearings and distances, dropout of single
entries or whole messages, and a fixed latency (:class:`DelayLine`, which the tracker process
puts between the sensor and its publishers).
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from swarm.config import TrackerConfig
from swarm.geometry import bearing_distance, wrap_angle
from swarm.messages import SenseEntry, entry


@dataclass(frozen=True)
class BodyState:
    """Position [m] and velocity [m/s] of one robot, world frame."""

    x: float
    y: float
    vx: float
    vy: float


@dataclass(frozen=True)
class Measurement:
    """What the tracker publishes for one robot at one instant."""

    robot: str
    pose: BodyState | None
    """Estimated own pose (None: the pose message is dropped)."""
    entries: tuple[SenseEntry, ...] | None
    """Sensed robots and obstacles (None: the sense message is dropped)."""


class TruthSensor:
    """Builds every robot's pose and sense message from ground truth."""

    def __init__(
        self,
        cfg: TrackerConfig,
        obstacles: Sequence[tuple[float, float, float]],
        robot_radius: float,
        rng: np.random.Generator,
    ) -> None:
        self.cfg = cfg
        self.obstacles = tuple(obstacles)
        self.robot_radius = robot_radius
        self._rng = rng

    def measure(self, states: Mapping[str, BodyState]) -> list[Measurement]:
        """One measurement per robot in ``states``; noise and dropout drawn from the rng."""
        cfg = self.cfg
        rng = self._rng
        out: list[Measurement] = []
        # Every body once per frame (not once per robot): (id, x, y, radius, is_obstacle).
        bodies = [(other, s.x, s.y, self.robot_radius, False) for other, s in states.items()]
        bodies += [(f"obstacle{i}", x, y, r, True) for i, (x, y, r) in enumerate(self.obstacles)]
        for robot, me in states.items():
            pose: BodyState | None = None
            if rng.random() >= cfg.message_dropout:
                nx, ny = rng.normal(0.0, cfg.position_noise, 2) if cfg.position_noise else (0, 0)
                pose = BodyState(me.x + nx, me.y + ny, me.vx, me.vy)
            entries: tuple[SenseEntry, ...] | None = None
            if rng.random() >= cfg.message_dropout:
                entries = tuple(self._entries(robot, me, bodies))
            out.append(Measurement(robot, pose, entries))
        return out

    def _entries(
        self,
        robot: str,
        me: BodyState,
        bodies: Sequence[tuple[str, float, float, float, bool]],
    ) -> list[SenseEntry]:
        """What ``robot`` at ``me`` sees of ``bodies`` (every robot and cylinder, itself
        included and skipped), in their order."""
        cfg = self.cfg
        seen: list[SenseEntry] = []
        for ident, x, y, radius, is_obstacle in bodies:
            if ident == robot and not is_obstacle:
                continue
            bearing, distance = bearing_distance(x - me.x, y - me.y)
            if distance > cfg.sense_range:
                continue
            if cfg.dropout and self._rng.random() < cfg.dropout:
                continue
            if cfg.bearing_noise:
                bearing = wrap_angle(bearing + self._rng.normal(0.0, cfg.bearing_noise))
            if cfg.distance_noise:
                distance = abs(distance + self._rng.normal(0.0, cfg.distance_noise))
            seen.append(
                entry(
                    ident,
                    max(-math.pi, min(math.pi, bearing)),
                    distance,
                    leader=ident == cfg.leader,
                    obstacle=is_obstacle,
                    radius=radius,
                )
            )
        return seen


DELAY_SLACK_S = 1e-4
"""A delayed measurement is released up to this long before its due time [s], so that a loop
ticking at exactly the delay does not hold it one tick longer for float rounding."""


class DelayLine:
    """A fixed sensing latency: measurements go in at ``now``, come out ``delay`` later.

    Each measurement keeps the time it went in as its stamp (the measurement time). The caller
    drives the clock: :meth:`push` at ``now`` [s], then :meth:`pop_due` at ``now`` returns every
    measurement whose release time ``push time + delay`` is at most ``now + DELAY_SLACK_S``, in
    release order; equal release times come out in the order they went in (FIFO). A zero delay
    releases a measurement on the same tick.
    """

    def __init__(self, delay: float) -> None:
        if not (math.isfinite(delay) and delay >= 0):
            raise ValueError(f"delay must be a finite number of seconds >= 0, got {delay}")
        self.delay = delay
        self._pending: list[tuple[float, int, float, Measurement]] = []  # (release, n, stamp, m)
        self._order = itertools.count()

    def __len__(self) -> int:
        """Measurements held, not yet released."""
        return len(self._pending)

    def push(self, measurements: Iterable[Measurement], now: float) -> None:
        """Hold ``measurements`` taken at ``now`` [s] (their stamp) until ``now + delay``."""
        for m in measurements:
            heapq.heappush(self._pending, (now + self.delay, next(self._order), now, m))

    def pop_due(self, now: float) -> list[tuple[float, Measurement]]:
        """(stamp [s], measurement) of every measurement due at ``now`` [s], released now."""
        pending = self._pending
        out: list[tuple[float, Measurement]] = []
        while pending and pending[0][0] <= now + DELAY_SLACK_S:
            _, _, stamp, m = heapq.heappop(pending)
            out.append((stamp, m))
        return out
