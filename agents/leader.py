"""The leader: a PID position controller on a reference moving along the trajectory."""

from __future__ import annotations

import sys
import threading
import time

from swarm.bus import Bus
from swarm.config import BusConfig, LeaderConfig
from swarm.launch.roles import run_role
from swarm.leader import LeaderController
from swarm.messages import Cmd, Pose, Sense
from swarm.robot import RobotSpec
from swarm.runtime.loop import ControlLoop, control_loop
from swarm.runtime.shutdown import install_stop_flag
from swarm.runtime.status import StatusReporter


def main(
    bus_cfg: BusConfig,
    *,
    robot: RobotSpec,
    leader: LeaderConfig,
    stop: threading.Event | None = None,
) -> int:
    """Track ``leader.trajectory`` from ``pose/<id>``; command ``cmd/<id>`` on each new pose
    (``leader.control`` event: at most at ``robot.control_hz``, a deadline tick two periods
    after the last) or at a fixed ``robot.control_hz`` (tick).

    The reference starts at the trajectory's start when the first pose arrives. Without a pose
    for ``cfg.pose_timeout`` the leader commands zero velocity (and its reference waits). With
    the safety filter on (``cfg.safety_gain`` > 0) it also reads ``sense/<id>``, its own local
    view, and never drives into a body it sees; without a sense message for ``pose_timeout`` it
    stops as well.
    """
    cfg = leader
    wake = threading.Event()
    stop = stop if stop is not None else install_stop_flag(wake=wake)
    loop = control_loop(cfg.control, robot.control_hz, stop, wake)
    controller = LeaderController(
        cfg,
        dt=robot.dt,
        max_clock_skew=bus_cfg.max_clock_skew,
        robot=robot,
        timed=cfg.control == "event",
    )
    with Bus(bus_cfg, "leader", cfg.id) as bus:
        poses = bus.latest(bus.keys.pose(cfg.id), Pose, on_message=loop.on_message)
        senses = bus.latest(bus.keys.sense(cfg.id), Sense) if controller.filtering else None
        cmd = bus.publisher(bus.keys.cmd(cfg.id), Cmd)
        status = StatusReporter(bus)
        while loop.wait():
            now = time.time()
            fresh = poses.poll()
            if fresh is not None:
                controller.observe(fresh, now)
            view = senses.poll() if senses is not None else None
            if view is not None:
                controller.observe_sense(view, now)
            d = controller.decide(now)
            sent = cmd.send(robot=cfg.id, vx=d.vx, vy=d.vy, source_stamp=d.source_stamp)
            if fresh is not None and d.mode == "track":
                status.add_latency((sent.t - fresh.t) * 1000.0)
            status.maybe_publish(
                counters=_counters(loop, controller),
                mode=d.mode,
            )
        cmd.send(robot=cfg.id, vx=0.0, vy=0.0, source_stamp=None)
        status.final(_counters(loop, controller))
    return 0


def _counters(loop: ControlLoop, controller: LeaderController) -> dict[str, float]:
    return {
        **loop.counters(),
        "tracking_error_m": controller.tracking_error,
        "pose_future": controller.future_poses,
        "safety_filtered_ticks": controller.filtered_ticks,
        "min_clearance_m": controller.min_clearance,
    }


if __name__ == "__main__":
    sys.exit(run_role("leader", main))
