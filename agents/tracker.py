"""The tracker, truth mode: ground truth in, each robot's pose and local measurements out."""

from __future__ import annotations

import heapq
import itertools
import threading
import time

import numpy as np

from swarm.bus import Bus, Publisher
from swarm.config import ArenaConfig, BusConfig, TrackerConfig, parse_obstacles
from swarm.messages import Pose, Sense, Truth
from swarm.runtime.loop import RateLoop
from swarm.runtime.shutdown import install_stop_flag
from swarm.runtime.status import StatusReporter
from swarm.tracking.truth import BodyState, Measurement, TruthSensor


def main(
    bus_cfg: BusConfig,
    arena: ArenaConfig,
    cfg: TrackerConfig,
    stop: threading.Event | None = None,
) -> int:
    """Publish ``pose/<id>`` and ``sense/<id>`` for every robot seen in ``truth/*``."""
    stop = stop if stop is not None else install_stop_flag()
    sensor = TruthSensor(
        cfg, parse_obstacles(arena.obstacles), arena.robot_radius, np.random.default_rng(cfg.seed)
    )
    with Bus(bus_cfg, "tracker", "tracker") as bus:
        truths = bus.subscribe(bus.keys.truth(), Truth, capacity=4096)
        poses: dict[str, Publisher[Pose]] = {}
        senses: dict[str, Publisher[Sense]] = {}
        latest: dict[str, tuple[Truth, float]] = {}
        pending: list[tuple[float, int, float, Measurement]] = []  # (release, n, stamp, m)
        order = itertools.count()
        status = StatusReporter(bus)
        loop = RateLoop(cfg.rate_hz, stop)
        while loop.wait():
            now = time.time()
            for _, msg in truths.drain():
                latest[msg.robot] = (msg, now)
            states = {
                r: BodyState(m.x, m.y, m.vx, m.vy)
                for r, (m, seen) in latest.items()
                if now - seen <= cfg.truth_timeout
            }
            for m in sensor.measure(states):
                heapq.heappush(pending, (now + cfg.delay, next(order), now, m))
            while pending and pending[0][0] <= now + 1e-4:
                _, _, stamp, m = heapq.heappop(pending)
                _publish(bus, m, stamp, poses, senses)
            status.maybe_publish(
                counters={"ticks": loop.ticks, "missed_ticks": loop.missed, "robots": len(states)}
            )
        status.final()
    return 0


def _publish(
    bus: Bus,
    m: Measurement,
    stamp: float,
    poses: dict[str, Publisher[Pose]],
    senses: dict[str, Publisher[Sense]],
) -> None:
    if m.pose is not None:
        if m.robot not in poses:
            poses[m.robot] = bus.publisher(bus.keys.pose(m.robot), Pose)
        p = m.pose
        poses[m.robot].send(robot=m.robot, x=p.x, y=p.y, vx=p.vx, vy=p.vy, stamp=stamp)
    if m.entries is not None:
        if m.robot not in senses:
            senses[m.robot] = bus.publisher(bus.keys.sense(m.robot), Sense)
        senses[m.robot].send(robot=m.robot, stamp=stamp, entries=m.entries)
