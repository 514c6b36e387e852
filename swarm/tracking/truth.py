"""Truth-mode sensing: ground truth in, per-robot local measurements out, with modelled errors.

This stands in for the camera pipeline in simulation. Its errors are configurable so that
robustness can be tested: Gaussian noise on positions, bearings and distances, dropout of single
entries or whole messages, and a fixed latency (applied by the tracker process).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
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
        for robot, me in states.items():
            pose: BodyState | None = None
            if rng.random() >= cfg.message_dropout:
                nx, ny = rng.normal(0.0, cfg.position_noise, 2) if cfg.position_noise else (0, 0)
                pose = BodyState(me.x + nx, me.y + ny, me.vx, me.vy)
            entries: tuple[SenseEntry, ...] | None = None
            if rng.random() >= cfg.message_dropout:
                entries = tuple(self._entries(robot, me, states))
            out.append(Measurement(robot, pose, entries))
        return out

    def _entries(
        self, robot: str, me: BodyState, states: Mapping[str, BodyState]
    ) -> list[SenseEntry]:
        cfg = self.cfg
        seen: list[SenseEntry] = []
        bodies = [
            (other, s.x, s.y, self.robot_radius, False)
            for other, s in states.items()
            if other != robot
        ]
        bodies += [(f"obstacle{i}", x, y, r, True) for i, (x, y, r) in enumerate(self.obstacles)]
        for ident, x, y, radius, is_obstacle in bodies:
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
