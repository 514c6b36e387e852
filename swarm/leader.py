"""The leader's control logic, without any network: pose messages in, velocity commands out.

World frame (x right, y up), metres, seconds. ``now`` is the leader's clock [s]; the pose
timeout is measured from a pose's *arrival* (its send time clipped to the interval since the
previous tick, :func:`~swarm.runtime.loop.arrival_time`), not from its stamp.

Per control tick the process calls :meth:`LeaderController.observe` for the pose that arrived
(if any) and then :meth:`LeaderController.decide`. The controller

- runs a reference along the trajectory at ``cfg.speed``; the reference time starts at 0 (the
  trajectory's start) or, with ``cfg.resume_nearest``, at the path's point nearest the first
  pose (so a restarted leader resumes where its robot is, rather than driving back to the
  start), and advances by ``dt`` only on ticks the leader tracks, so it waits while no pose has
  arrived or the newest one timed out;
- tracks it with a vector PID (:class:`~swarm.control.pid.PID`, integral limit 0.2 m*s, output
  limit ``cfg.max_speed``) on the position error reference - pose, with the reference's velocity
  as feedforward;
- with ``cfg.safety_gain`` > 0, passes the PID's command through the safety filter
  (:func:`~swarm.control.safety.filter_velocity`) against every body of its own sense message
  (``sense/<id>``: robots at ``robot.safety_distance``, obstacles by their radius, see
  :func:`~swarm.robot.safe_distances`), so it never drives into a robot it can see, a stopped or
  dead one included.

Lost: no pose yet, or the newest arrived more than ``cfg.pose_timeout`` ago, or (filtering) no
sense message arrived for as long. Then the command is zero and the PID is reset.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from swarm import trajectory
from swarm.config import LeaderConfig
from swarm.control.pid import PID, PIDGains
from swarm.control.safety import filter_velocity
from swarm.geometry import from_polar
from swarm.messages import Pose, Sense
from swarm.robot import RobotSpec, safe_distances
from swarm.runtime.loop import arrival_time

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
        max_clock_skew: a pose stamped more than this ahead of its arrival is dropped [s].
        robot: the robot (radius and safety distance of the safety filter).
        timed: False: each tracking tick steps the PID and advances the reference by ``dt`` (a
            fixed-rate loop); True: by the time since the previous tracking tick, within
            ``[dt / 10, 2 dt]`` (``dt`` at the first after a start or a loss): a loop paced by
            its poses.
    """

    def __init__(
        self,
        cfg: LeaderConfig,
        dt: float,
        path: trajectory.Trajectory | None = None,
        max_clock_skew: float = 0.5,
        robot: RobotSpec | None = None,
        timed: bool = False,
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
        self.robot = robot if robot is not None else RobotSpec()
        self.filtered_ticks = 0
        """Ticks on which the safety filter changed the PID's command."""
        self.min_clearance = float("inf")
        """The safety filter's smallest clearance seen [m] (inf before any body)."""
        self._pose: Pose | None = None
        self._arrival = 0.0
        self._bodies = np.zeros((0, 2))
        self._safe = np.zeros(0)
        self._sense_arrival = -math.inf
        self._last_tick: float | None = None
        self._timed = timed
        self._last_track: float | None = None

    def observe(self, pose: Pose, now: float) -> bool:
        """Take ``pose`` as the newest, arrived at local time ``now`` [s]; return whether it was
        taken (a pose stamped more than ``max_clock_skew`` ahead of ``now`` is dropped)."""
        if pose.stamp - now > self.max_clock_skew:
            self.future_poses += 1
            return False
        if self._pose is None and self.cfg.resume_nearest:
            self.ref_time = self.path.nearest((pose.x, pose.y)) / self.cfg.speed
        self._pose, self._arrival = pose, arrival_time(pose.t, now, self._last_tick)
        return True

    def observe_sense(self, sense: Sense, now: float) -> bool:
        """Take ``sense`` (the leader's own local view; its walls are left out, the trajectory
        keeps inside them) as the newest, arrived at ``now`` [s]; return whether it was taken
        (another robot's, or one stamped more than ``max_clock_skew`` ahead, is dropped)."""
        if sense.robot != self.cfg.id or sense.stamp - now > self.max_clock_skew:
            return False
        entries = [e for e in sense.entries if e.id != self.cfg.id and not e.wall]
        self._bodies = np.array(
            [from_polar(e.bearing, e.distance) for e in entries], dtype=np.float64
        ).reshape(-1, 2)
        self._safe = safe_distances(
            [e.radius for e in entries],
            [e.obstacle for e in entries],
            self.robot.safety_distance,
            self.robot.radius,
        )
        self._sense_arrival = arrival_time(sense.t, now, self._last_tick)
        return True

    @property
    def filtering(self) -> bool:
        """Whether the safety filter is on (``cfg.safety_gain`` > 0)."""
        return self.cfg.safety_gain > 0

    def is_lost(self, now: float) -> bool:
        """Whether no pose arrived yet or the newest is older than ``pose_timeout`` at ``now``;
        filtering, also whether no sense message arrived within ``pose_timeout``."""
        if self._pose is None or now - self._arrival > self.cfg.pose_timeout:
            return True
        return self.filtering and now - self._sense_arrival > self.cfg.pose_timeout

    def decide(self, now: float) -> LeaderDecision:
        """One control tick at local time ``now`` [s]: a zero command when lost, else a PID step
        towards the reference (which then advances by ``dt``, or with ``timed`` by the time
        since the previous tracking tick)."""
        self._last_tick = now
        pose = self._pose
        if pose is None or self.is_lost(now):
            self.pid.reset()
            self._last_track = None
            return LeaderDecision(0.0, 0.0, "lost", None, None)
        step = self.dt
        if self._timed and self._last_track is not None:
            step = min(max(now - self._last_track, 0.1 * self.dt), 2.0 * self.dt)
        self._last_track = now
        ref_pos, ref_vel = self.path.reference(self.ref_time, self.cfg.speed)
        error = ref_pos - np.array([pose.x, pose.y])
        self.tracking_error = float(np.linalg.norm(error))
        u = self.pid.step(error, step, feedforward=ref_vel)
        if self.filtering:
            safe = filter_velocity(u, self._bodies, self._safe, self.cfg.safety_gain)
            self.min_clearance = min(self.min_clearance, safe.clearance)
            if safe.active:
                self.filtered_ticks += 1
                u = safe.velocity
        self.ref_time += step
        return LeaderDecision(float(u[0]), float(u[1]), "track", pose.t, self.tracking_error)
