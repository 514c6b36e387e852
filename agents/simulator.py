"""The PyBullet simulator: commands in, ground truth out, paced to wall-clock time."""

from __future__ import annotations

import sys
import threading
import time

from swarm.bus import Bus
from swarm.camera.model import CameraModel
from swarm.camera.synthetic import RenderConfig
from swarm.config import ArenaConfig, BusConfig, SimConfig
from swarm.keys import last_part
from swarm.launch.roles import run_role
from swarm.messages import Cmd, Truth
from swarm.robot import RobotSpec
from swarm.runtime.loop import RateLoop
from swarm.runtime.shutdown import install_stop_flag
from swarm.runtime.status import StatusReporter
from swarm.sim.camera_feed import CameraFeed
from swarm.sim.spawn import simulator_spawn
from swarm.sim.world import World


def main(
    bus_cfg: BusConfig,
    *,
    arena: ArenaConfig,
    robot: RobotSpec,
    sim: SimConfig,
    camera_model: CameraModel | None = None,
    render: RenderConfig | None = None,
    stop: threading.Event | None = None,
) -> int:
    """Step the world at ``sim.physics_hz``, publish truth at ``sim.truth_hz``.

    Commands come from ``cmd/*`` (``hw/cmd/*``, the emulated Spheros' motion, with
    ``sim.hardware``); either way the world bounds them to ``sim.max_speed`` and refuses
    non-finite ones (``cmd_clamped``, ``cmd_refused`` in the status).

    Every robot is ``robot`` (radius, velocity loop). With ``sim.camera`` set, also render the
    overhead camera (``camera_model``, ``render``) at ``sim.camera_fps`` on ``camera/<sim.camera>``.
    """
    stop = stop if stop is not None else install_stop_flag()
    spawn = simulator_spawn(sim, arena, robot)
    steps = max(1, round(sim.physics_hz / sim.truth_hz))
    robots = set(sim.robots)
    with World(arena, sim, spawn, robot) as world, Bus(bus_cfg, "simulator", "sim") as bus:
        cmd_key = bus.keys.hw_cmd() if sim.hardware else bus.keys.cmd()
        cmds = bus.subscribe(cmd_key, Cmd, capacity=8 * len(robots) + 64)
        # Every robot's truth leaves at once each step: batched, as one burst.
        truth = {r: bus.publisher(bus.keys.truth(r), Truth, express=False) for r in sim.robots}
        status = StatusReporter(bus)
        loop = RateLoop(sim.truth_hz, stop if sim.realtime else threading.Event())
        misaddressed = 0
        feed: CameraFeed | None = None
        if sim.camera:
            feed = CameraFeed(
                bus,
                sim,
                camera_model or CameraModel(),
                render or RenderConfig(seed=sim.seed),
                robot.radius,
                stop,
            )
            feed.start()
        while not stop.is_set() and loop.wait():
            # The ticks that the loop skipped (this process woke too late) are stepped now, so
            # that the world keeps wall-clock time (up to MAX_CATCH_UP_TICKS at once).
            behind = min(loop.last_skipped, MAX_CATCH_UP_TICKS) if sim.realtime else 0
            for key, cmd in cmds.drain():
                rid = last_part(key)
                if rid not in robots:
                    misaddressed += 1
                    bus.stats.count_dropped("cmd", f"{key}: no such robot in this world")
                    continue
                world.set_command(rid, cmd.vx, cmd.vy, world.time)
            world.step(steps * (1 + behind))
            states = world.states()
            for rid, s in states.items():
                truth[rid].send(robot=rid, x=s.x, y=s.y, vx=s.vx, vy=s.vy, sim_time=world.time)
            if feed is not None:
                feed.update({r: (s.x, s.y) for r, s in states.items()}, time.time())
            status.maybe_publish(counters=_counters(world, loop, misaddressed, feed))
        stop.set()
        if feed is not None:
            feed.join()
        status.final(_counters(world, loop, misaddressed, feed))
    return 0


MAX_CATCH_UP_TICKS = 25
"""Most skipped ticks whose physics one tick steps (0.5 s at the default 50 Hz): a simulator
that wakes late keeps the world on wall-clock time, one that cannot keep up at all falls
behind (the run reports its clock short of the duration) instead of stepping ever more."""


def _counters(
    world: World, loop: RateLoop, misaddressed: int, feed: CameraFeed | None
) -> dict[str, float]:
    extra = feed.counters() if feed is not None else {}
    return extra | {
        "ticks": loop.ticks,
        "missed_ticks": loop.missed,
        "sim_time": world.time,
        "collisions": world.collisions,
        "wall_contacts": world.wall_contacts,
        "cmd_timeouts": world.cmd_timeouts,
        # Totals only: a status carries at most 64 counters, too few for two per robot.
        "cmd_clamped": sum(world.cmd_clamped.values()),
        "cmd_refused": sum(world.cmd_refused.values()),
        "unknown_robot_cmd": misaddressed,
    }


if __name__ == "__main__":
    sys.exit(run_role("simulator", main))
