"""The leader's control logic, without any network: pose messages in, velocity commands out.

World frame (x right, y up), metres, seconds. ``now`` is the leader's clock [s]; the pose
timeout is measured from a pose's *arrival* (the ``now`` it was observed at), not from its stamp.

Per control tick the process calls :meth:`LeaderController.observe` for the pose that arrived
(if any) and then :meth:`LeaderController.decide`. The controller

- runs a reference along the trajectory at ``cfg.speed``; the reference time starts at 0 (the
  trajectory's start) and advances by ``dt`` only on ticks the leader tracks, so it waits while
  no pose has arrived or the newest one timed out;
- tracks it with a vector PID (:class:`~swarm.control.pid.PID`, integral limit 0.2 m*s, output
  limit ``cfg.max_speed``) on the position error reference - pose, with the reference's velocity
  as feedforward.

Lost: no pose yet, or the newest arrived more than ``cfg.pose_timeout`` ago. Then the command is
zero and the PID is reset.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from swarm import trajectory
from swarm.config import LeaderConfig
from swarm.control.pid import PID, PIDGains
from swarm.messages import Pose

LeaderMode = Literal["track", "lost"]

INTEGRAL_LIMIT = 0.2
"""Clamp of each component of the PID's integrated error [m*s]."""


@dataclass(frozen=True)
class LeaderDecision:
    """The outcome of one control tick."""

    vx: float
    """Commanded velocity x [m/s, world frame]."""
    vy: float
    """Commanded velocity y [m/s, world frame]."""
    mode: LeaderMode
    """``keeping`` (tracking the reference) or ``lost`` (no recent pose: zero command)."""
    source_stamp: float | None
    """Send time (header ``t``) [s] of the pose the command was computed from; None when lost."""
    tracking_error: float | None
    """Distance reference - pose this tick [m]; None when lost."""


class LeaderController:
    """The leader's decision logic (no network, no clock of its own: pass ``now``).

    Args:
        cfg: the leader's configuration (trajectory, resolved_size, resolved_center, speed, kp,
            ki, kd, max_speed, pose_timeout are used).
        dt: the control period [s], > 0: the PID's step and the reference's advance per tick.
        path: the trajectory to track (default: built from ``cfg``).
    """

    def __init__(
        self,
        cfg: LeaderConfig,
        dt: float,
        path: trajectory.Trajectory | None = None,
        max_clock_skew: float = 0.5,
    ) -> None:
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive number of seconds, got {dt}")
        if not (math.isfinite(max_clock_skew) and max_clock_skew > 0):
            raise ValueError(f"max_clock_skew must be positive, got {max_clock_skew}")
        self.max_clock_skew = max_clock_skew
        self.future_poses = 0
        """Poses dropped for a stamp more than ``max_clock_skew`` ahead of their arrival."""
        self.cfg = cfg
        self.dt = dt
        self.path = (
            path
            if path is not None
            else trajectory.make(cfg.trajectory, cfg.resolved_size, cfg.resolved_center)
        )
        self.pid = PID(
            PIDGains(
                cfg.kp, cfg.ki, cfg.kd, integral_limit=INTEGRAL_LIMIT, max_output=cfg.max_speed
            )
        )
        self.ref_time = 0.0
        """Time along the trajectory [s]; advances only while tracking."""
        self.tracking_error = float("nan")
        """The last tick's tracking error [m] (kept while lost; nan before the first)."""
        self._pose: Pose | None = None
        self._arrival = 0.0

    def observe(self, pose: Pose, now: float) -> bool:
        """Take ``pose`` as the newest, arrived at local time ``now`` [s]; return whether it was
        taken (a pose stamped more than ``max_clock_skew`` ahead of ``now`` is dropped)."""
        if pose.stamp - now > self.max_clock_skew:
            self.future_poses += 1
            return False
        self._pose, self._arrival = pose, now
        return True

    def is_lost(self, now: float) -> bool:
        """Whether no pose arrived yet or the newest is older than ``pose_timeout`` at ``now``."""
        return self._pose is None or now - self._arrival > self.cfg.pose_timeout

    def decide(self, now: float) -> LeaderDecision:
        """One control tick at local time ``now`` [s]: a zero command when lost, else a PID step
        towards the reference (which then advances by ``dt``)."""
        pose = self._pose
        if pose is None or self.is_lost(now):
            self.pid.reset()
            return LeaderDecision(0.0, 0.0, "lost", None, None)
        ref_pos, ref_vel = self.path.reference(self.ref_time, self.cfg.speed)
        error = ref_pos - np.array([pose.x, pose.y])
        self.tracking_error = float(np.linalg.norm(error))
        u = self.pid.step(error, self.dt, feedforward=ref_vel)
        self.ref_time += self.dt
        return LeaderDecision(float(u[0]), float(u[1]), "track", pose.t, self.tracking_error)
