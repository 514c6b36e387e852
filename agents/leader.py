"""The leader: a PID position controller on a reference moving along the trajectory."""

from __future__ import annotations

import threading
import time

import numpy as np

from swarm import trajectory
from swarm.bus import Bus
from swarm.config import BusConfig, LeaderConfig
from swarm.control.pid import PID, PIDGains
from swarm.messages import Cmd, Pose
from swarm.runtime.loop import RateLoop
from swarm.runtime.shutdown import install_stop_flag
from swarm.runtime.status import StatusReporter


def main(bus_cfg: BusConfig, cfg: LeaderConfig, stop: threading.Event | None = None) -> int:
    """Track ``cfg.trajectory`` from ``pose/<id>``; command ``cmd/<id>``.

    The reference starts at the trajectory's start when the first pose arrives. Without a pose
    for ``cfg.pose_timeout`` the leader commands zero velocity (and its reference waits).
    """
    stop = stop if stop is not None else install_stop_flag()
    path = trajectory.make(cfg.trajectory, cfg.size, (cfg.center[0], cfg.center[1]))
    pid = PID(PIDGains(cfg.kp, cfg.ki, cfg.kd, integral_limit=0.2, max_output=cfg.max_speed))
    dt = 1.0 / cfg.rate_hz
    with Bus(bus_cfg, "leader", cfg.id) as bus:
        poses = bus.latest(bus.keys.pose(cfg.id), Pose)
        cmd = bus.publisher(bus.keys.cmd(cfg.id), Cmd)
        status = StatusReporter(bus)
        loop = RateLoop(cfg.rate_hz, stop)
        pose: Pose | None = None
        pose_arrival = 0.0
        ref_time = 0.0  # time along the trajectory [s]; advances only while tracking
        tracking_error = float("nan")
        while loop.wait():
            now = time.time()
            fresh = poses.poll()
            if fresh is not None:
                pose, pose_arrival = fresh, now
            if pose is None or now - pose_arrival > cfg.pose_timeout:
                pid.reset()
                cmd.send(robot=cfg.id, vx=0.0, vy=0.0, source_stamp=None)
                mode = "lost"
            else:
                ref_pos, ref_vel = path.reference(ref_time, cfg.speed)
                error = ref_pos - np.array([pose.x, pose.y])
                tracking_error = float(np.linalg.norm(error))
                u = pid.step(error, dt, feedforward=ref_vel)
                sent = cmd.send(robot=cfg.id, vx=float(u[0]), vy=float(u[1]), source_stamp=pose.t)
                if fresh is not None:
                    status.add_latency((sent.t - fresh.t) * 1000.0)
                ref_time += dt
                mode = "keeping"
            status.maybe_publish(
                counters={
                    "ticks": loop.ticks,
                    "missed_ticks": loop.missed,
                    "tracking_error_m": tracking_error,
                },
                mode=mode,
            )
        cmd.send(robot=cfg.id, vx=0.0, vy=0.0, source_stamp=None)
        status.final({"ticks": loop.ticks, "missed_ticks": loop.missed})
    return 0
