"""Truth-mode sensing: ground truth in, per-robot local measurements out, with modelled errors.

This stands in for the camera pipeline in simulation. Its errors are configurable so that
robustness can be tested: Gaussian noise on positions, bearings and distances, dropout of single
entries or whole messages, and a fixed latency (:class:`DelayLine`, which the tracker process
puts between the sensor and its publishers). With ``walls`` each robot is also told the
arena's walls (:func:`wall_entries`), from its own (estimated) position.
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from swarm.config import TrackerConfig
from swarm.geometry import MIN_WALL_DISTANCE_M, wrap_angle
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
    """Sensed robots, obstacles and walls (None: the sense message is dropped)."""


@dataclass(frozen=True)
class _Bodies:
    """Every body of one frame, once: robots first, then cylinders."""

    ids: list[str]
    radii: list[float]
    """[m]"""
    leader: list[bool]
    robots: int
    """how many of them are robots"""


class TruthSensor:
    """Builds every robot's pose and sense message from ground truth."""

    def __init__(
        self,
        cfg: TrackerConfig,
        obstacles: Sequence[tuple[float, float, float]],
        robot_radius: float,
        rng: np.random.Generator,
        arena: tuple[float, float] | None = None,
    ) -> None:
        self.cfg = cfg
        self.obstacles = tuple(obstacles)
        self.robot_radius = robot_radius
        self._rng = rng
        self.arena = arena if cfg.walls else None
        """(width, height) of the arena [m] whose walls every robot is told of; None: none."""

    def measure(self, states: Mapping[str, BodyState]) -> list[Measurement]:
        """One measurement per robot in ``states``; noise and dropout drawn from the rng.

        Each robot's entries are the bodies (robots and cylinders, itself left out) within
        ``sense_range``, at most ``sense_max_entries`` of them, the nearest by surface distance
        (the leader in addition), in the order robots then cylinders, then with an ``arena``
        its walls within ``sense_range`` (:func:`wall_entries`; no noise or dropout: the arena
        is known, its errors are those of the robot's position). The geometry of every pair
        is computed at once (numpy), so a frame costs little more than the entries it sends.
        """
        cfg = self.cfg
        rng = self._rng
        ids = list(states)
        n = len(ids)
        if n == 0:
            return []
        obstacles = np.array(self.obstacles, dtype=np.float64).reshape(-1, 3)
        body_ids = ids + [f"obstacle{i}" for i in range(len(obstacles))]
        own = np.array([(s.x, s.y) for s in states.values()], dtype=np.float64)
        bx = np.concatenate([own[:, 0], obstacles[:, 0]])
        by = np.concatenate([own[:, 1], obstacles[:, 1]])
        radius = np.concatenate([np.full(n, self.robot_radius), obstacles[:, 2]])
        dx = bx[None, :] - own[:, 0, None]  # (robots, bodies) [m, world frame]
        dy = by[None, :] - own[:, 1, None]
        dist = np.hypot(dx, dy)
        visible = dist <= cfg.sense_range
        visible[np.arange(n), np.arange(n)] = False  # a robot never senses itself
        leader = np.array([b == cfg.leader for b in body_ids])
        cap = cfg.sense_max_entries
        ranked = visible & ~leader  # the leader is sent in addition to the nearest
        if cap and ranked.sum(axis=1).max() > cap:
            surface = np.where(ranked, dist - radius, np.inf)
            nearest = np.argpartition(surface, cap - 1, axis=1)[:, :cap]
            kept = np.zeros_like(visible)
            np.put_along_axis(kept, nearest, True, axis=1)
            visible &= kept | leader
        bearing = np.arctan2(dy, dx)
        bodies = _Bodies(body_ids, radius.tolist(), leader.tolist(), n)
        out: list[Measurement] = []
        for i, (robot, me) in enumerate(states.items()):
            pose: BodyState | None = None
            if rng.random() >= cfg.message_dropout:
                nx, ny = rng.normal(0.0, cfg.position_noise, 2) if cfg.position_noise else (0, 0)
                pose = BodyState(me.x + nx, me.y + ny, me.vx, me.vy)
            entries: tuple[SenseEntry, ...] | None = None
            if rng.random() >= cfg.message_dropout:
                entries = self._entries(np.flatnonzero(visible[i]), bearing[i], dist[i], bodies)
                if self.arena is not None:
                    entries += wall_entries(me.x, me.y, *self.arena, cfg.sense_range)
            out.append(Measurement(robot, pose, entries))
        return out

    def _entries(
        self,
        cols: np.ndarray,
        bearing: np.ndarray,
        dist: np.ndarray,
        bodies: _Bodies,
    ) -> tuple[SenseEntry, ...]:
        """The entries of the bodies ``cols`` (indices into ``bodies``: robots first, then
        cylinders) seen at ``bearing`` [rad] and ``dist`` [m], with dropout and noise."""
        cfg = self.cfg
        rng = self._rng
        if cfg.dropout:
            cols = cols[rng.random(len(cols)) >= cfg.dropout]
        b = bearing[cols]
        d = dist[cols]
        if cfg.bearing_noise:
            b = b + rng.normal(0.0, cfg.bearing_noise, len(cols))
        if cfg.distance_noise:
            d = np.abs(d + rng.normal(0.0, cfg.distance_noise, len(cols)))
        return tuple(
            entry(
                bodies.ids[j],
                wrap_angle(bj),
                dj,
                leader=bodies.leader[j],
                obstacle=j >= bodies.robots,
                radius=bodies.radii[j],
            )
            for j, bj, dj in zip(cols.tolist(), b.tolist(), d.tolist(), strict=True)
        )


WALLS = (
    ("wall-west", math.pi),
    ("wall-east", 0.0),
    ("wall-south", -math.pi / 2),
    ("wall-north", math.pi / 2),
)
"""Id and bearing [rad, world frame] of the nearest point of each wall of the arena."""


def wall_entries(
    x: float, y: float, width: float, height: float, sense_range: float
) -> tuple[SenseEntry, ...]:
    """The sense entries of the walls of a ``width`` x ``height`` arena [m] (spanning [0,
    width] x [0, height], world frame) within ``sense_range`` [m] of a robot at ``(x, y)``
    [m]: bearing and distance from it to each wall's nearest point, ``wall`` set, in the order
    west, east, south, north (distances below :data:`MIN_WALL_DISTANCE_M` raised to it)."""
    gaps = (x, width - x, y, height - y)
    return tuple(
        entry(name, bearing, max(gap, MIN_WALL_DISTANCE_M), wall=True)
        for (name, bearing), gap in zip(WALLS, gaps, strict=True)
        if gap <= sense_range
    )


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
