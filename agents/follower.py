"""A follower: its own sense message in, one of 8 headings out. Nothing else is read."""

from __future__ import annotations

import sys
import threading
import time

from swarm.bus import Bus
from swarm.config import BusConfig, FollowerConfig
from swarm.follower import FollowerController, reference_filter
from swarm.launch.roles import run_role
from swarm.messages import Cmd, Sense
from swarm.policy.registry import make_policies
from swarm.robot import RobotSpec
from swarm.runtime.loop import ControlLoop, control_loop
from swarm.runtime.shutdown import install_stop_flag
from swarm.runtime.status import StatusReporter


def main(
    bus_cfg: BusConfig,
    *,
    robot: RobotSpec,
    follower: FollowerConfig,
    stop: threading.Event | None = None,
) -> int:
    """Run the follower's control loop: on each new sense message (``follower.control`` event,
    at most at ``robot.control_hz``, with a deadline tick two periods after the last one) or at
    a fixed ``robot.control_hz`` (tick).

    Refuses to start (ConfigError) when a learned model was trained for another robot spec.

    The only subscription is ``sense/<own id>`` (decentralisation invariant, tested). Every tick
    publishes a command; a follower that has lost sight of its reference commands zero.
    """
    cfg = follower
    reach, keep = make_policies(cfg, robot)
    wake = threading.Event()
    stop = stop if stop is not None else install_stop_flag(wake=wake)
    loop = control_loop(cfg.control, robot.control_hz, stop, wake)
    controller = FollowerController(
        cfg,
        reach,
        keep,
        robot=robot,
        velocity_filter_tau=cfg.velocity_filter_tau,
        reference_filter=reference_filter(cfg),
        max_clock_skew=bus_cfg.max_clock_skew,
    )
    with Bus(bus_cfg, "follower", cfg.id) as bus:
        sense = bus.latest(bus.keys.sense(cfg.id), Sense, on_message=loop.on_message)
        # Not express: followers answering one tracker frame send at once, and a burst of express
        # messages (one batch each) overflowed the router's queue to the simulator.
        cmd = bus.publisher(bus.keys.cmd(cfg.id), Cmd, express=False)
        status = StatusReporter(bus)
        window_start, window_ticks = time.monotonic(), 0
        rate = 0.0
        mode = "idle"
        distance = float("nan")
        while loop.wait():
            fresh = sense.poll()
            now = time.time()
            if fresh is not None:
                controller.observe(fresh, now)
            d = controller.decide(now)
            sent = cmd.send(robot=cfg.id, vx=d.vx, vy=d.vy, source_stamp=d.source_stamp)
            if fresh is not None and d.source_stamp == fresh.stamp:
                status.add_latency((sent.t - fresh.t) * 1000.0)
            mode = d.mode
            distance = d.target_distance if d.target_distance is not None else float("nan")
            elapsed = time.monotonic() - window_start
            if elapsed >= 1.0:
                rate = (loop.ticks - window_ticks) / elapsed
                window_start, window_ticks = time.monotonic(), loop.ticks
            if status.due():  # the counters are built only when they are sent
                status.maybe_publish(
                    counters=_counters(loop, controller, rate, distance), mode=mode
                )
        cmd.send(robot=cfg.id, vx=0.0, vy=0.0, source_stamp=None)
        final = _counters(loop, controller, rate, distance)
        status.final(final, mode=mode)
    return 0


def _counters(
    loop: ControlLoop, controller: FollowerController, rate: float, distance: float
) -> dict[str, float]:
    c = controller.counters
    return {
        "sense_stale": c["stale"],
        "sense_future": c["future"],
        "sense_out_of_order": c["out_of_order"],
        "brake_ticks": c["brake_ticks"],
        "lost_ticks": c["lost_ticks"],
        "mode_switches": c["mode_switches"],
        "escape_ticks": int(getattr(controller.policies["reach"], "escape_ticks", 0)),
        **loop.counters(),
        "rate_hz": rate,
        "target_distance_m": distance,
    }


if __name__ == "__main__":
    sys.exit(run_role("follower", main))
