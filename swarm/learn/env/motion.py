"""How the bodies of a :class:`~swarm.learn.env.FormationEnv` move during one control step.

World frame [m, m/s], one step lasts ``cfg.robot.dt`` [s]. The leader moves kinematically at
``leader_speed``: a random walk turning back from walls and cylinders, or (keeping) a circle,
a square or a given polyline. The other robots head for their formation slots or random-walk,
yielding to the follower. The follower and the other robots follow their commands through the
robots' own velocity loop (:func:`swarm.sim.dynamics.velocity_loop_step`) or, without
``velocity_lag``, move at their commands.

Every function here draws its noise from the ``rng`` it is given (the env's motion stream), the
same amount every step whatever the follower does.
"""

from __future__ import annotations

import math

import numpy as np

from swarm.learn.env import jit
from swarm.learn.env.config import (
    CIRCLE,
    POLYLINE,
    SPAWN_GAP,
    WALK,
    EnvConfig,
    FloatArray,
    IntArray,
)
from swarm.learn.env.state import WorldState
from swarm.sim.dynamics import velocity_loop_step
from swarm.trajectory import PolylineBatch


def path_rows(
    kind: IntArray,
    center: FloatArray,
    size: FloatArray,
    direction: FloatArray,
    s: FloatArray,
    speed: float,
) -> tuple[FloatArray, FloatArray]:
    """Position (n, 2) [m] and velocity (n, 2) [m/s] on circle (kind 0) / square (kind 1) paths.

    ``s`` is the path parameter: the angle [rad] on a circle of radius ``size`` round ``center``,
    the arc length [m] on a square of half side ``size`` (counter-clockwise from its bottom-right
    corner); ``direction`` +1 counter-clockwise, -1 clockwise. Other kinds get square values.
    """
    v = speed * direction
    circle_pos = center + size[:, None] * np.stack([np.cos(s), np.sin(s)], axis=1)
    circle_vel = v[:, None] * np.stack([-np.sin(s), np.cos(s)], axis=1)
    side = np.clip(np.floor(s / (2.0 * size)).astype(np.int64), 0, 3)
    u = s - side * 2.0 * size
    start = np.array([[1.0, -1.0], [1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0]])[side]
    along = np.array([[0.0, 1.0], [-1.0, 0.0], [0.0, -1.0], [1.0, 0.0]])[side]
    square_pos = center + size[:, None] * start + u[:, None] * along
    square_vel = v[:, None] * along
    is_circle = (kind == CIRCLE)[:, None]
    return np.where(is_circle, circle_pos, square_pos), np.where(is_circle, circle_vel, square_vel)


class LeaderPaths:
    """The keeping scenario's leader paths: circles, squares and the configured polyline.

    Args:
        leader_speed: the leader's speed along every path [m/s].
        polyline: the closed polyline of path kind ``polyline`` (None: no episode uses it).
    """

    def __init__(self, leader_speed: float, polyline: PolylineBatch | None) -> None:
        self.leader_speed = leader_speed
        self.polyline = polyline

    @property
    def polyline_length(self) -> float:
        """Perimeter of the polyline [m] (1.0 without one: then no episode follows it)."""
        return self.polyline.length if self.polyline is not None else 1.0

    def state(
        self,
        kind: IntArray,
        center: FloatArray,
        size: FloatArray,
        direction: FloatArray,
        s: FloatArray,
    ) -> tuple[FloatArray, FloatArray]:
        """Leader position (n, 2) [m] and velocity (n, 2) [m/s] on circle / square / polyline
        paths (see :func:`path_rows`; on a polyline ``s`` is the arc length from its first
        vertex [m]); random-walk rows get square values."""
        pos, vel = path_rows(kind, center, size, direction, s, self.leader_speed)
        poly = kind == POLYLINE
        if poly.any():
            assert self.polyline is not None, "a polyline episode needs EnvConfig.keep_polyline"
            ppos, tangent = self.polyline.sample(s[poly])
            pos[poly] = ppos
            vel[poly] = self.leader_speed * direction[poly, None] * tangent
        return pos, vel


def random_walk_leader(
    cfg: EnvConfig, w: WorldState, rng: np.random.Generator
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(heading (n,) [rad], velocity (n, 2) [m/s], new position (n, 2) [m]) of the leader's
    random walk: its heading diffuses, it turns back (its velocity mirrored) where it or its
    target point comes too close to a cylinder (reaching) or to ``leader_lo``/``leader_hi``."""
    dt = cfg.robot.dt
    k, m = w.n_obstacles, w.n_others
    pos = w.bodies[:, 0]
    h = w.leader_heading
    if cfg.leader_turn_std > 0:
        h = h + cfg.leader_turn_std * math.sqrt(dt) * rng.standard_normal(len(h))
    c, s = np.cos(h), np.sin(h)
    if jit.turn_leaders(
        w.bodies,
        1 + m,
        w.offset,
        w.radii,
        w.active,
        c,
        s,
        w.leader_lo,
        w.leader_hi,
        radius=cfg.robot.radius,
        gap=SPAWN_GAP,
        turn_at_cylinders=bool(k) and cfg.task == "reach",
    ):
        vel = cfg.leader_speed * np.stack([c, s], axis=1)
        return np.arctan2(s, c), vel, pos + vel * dt
    if k and cfg.task == "reach":
        # Turn back from the cylinder whose clearance the leader or its target point violates
        # most steeply: mirror the heading about that surface normal.
        centres = w.bodies[:, None, 1 + m :]  # (n, 1, k, 2)
        points = np.stack([pos, pos + w.offset], axis=1)[:, :, None, :]  # (n, 2, 1, 2)
        diff = points - centres
        dist = np.maximum(np.hypot(diff[..., 0], diff[..., 1]), 1e-9)  # (n, 2, k)
        nx, ny = diff[..., 0] / dist, diff[..., 1] / dist
        dot = c[:, None, None] * nx + s[:, None, None] * ny
        clear = w.radii[:, None, 1 + m :] + cfg.robot.radius + SPAWN_GAP
        hit = w.active[:, None, 1 + m :] & (dist < clear) & (dot < 0)
        score = np.where(hit, dot, 0.0).reshape(len(h), -1)
        worst = np.argmin(score, axis=1)[:, None]
        d = np.take_along_axis(score, worst, axis=1)[:, 0]
        wx = np.take_along_axis(nx.reshape(len(h), -1), worst, axis=1)[:, 0]
        wy = np.take_along_axis(ny.reshape(len(h), -1), worst, axis=1)[:, 0]
        c = c - 2.0 * d * wx
        s = s - 2.0 * d * wy
    lo, hi = w.leader_lo, w.leader_hi
    c = np.where(((pos[:, 0] <= lo[:, 0]) & (c < 0)) | ((pos[:, 0] >= hi[:, 0]) & (c > 0)), -c, c)
    s = np.where(((pos[:, 1] <= lo[:, 1]) & (s < 0)) | ((pos[:, 1] >= hi[:, 1]) & (s > 0)), -s, s)
    vel = cfg.leader_speed * np.stack([c, s], axis=1)
    return np.arctan2(s, c), vel, pos + vel * dt


def move_leader(
    cfg: EnvConfig, w: WorldState, paths: LeaderPaths, rng: np.random.Generator
) -> None:
    """Move every leader by one step: the random walk (drawn in every episode), or in keeping
    along its path (circle, square, polyline)."""
    heading, vel, pos = random_walk_leader(cfg, w, rng)
    if cfg.task == "keep":
        walk = w.path_kind == WALK
        size = w.path_size
        step = cfg.leader_speed * cfg.robot.dt * w.path_dir
        perimeter = np.where(w.path_kind == CIRCLE, 2.0 * math.pi, 8.0 * size)
        perimeter = np.where(w.path_kind == POLYLINE, paths.polyline_length, perimeter)
        ds = np.where(w.path_kind == CIRCLE, step / size, step)
        w.path_s = np.where(walk, w.path_s, np.mod(w.path_s + ds, perimeter))
        ppos, pvel = paths.state(w.path_kind, w.path_center, size, w.path_dir, w.path_s)
        pos = np.where(walk[:, None], pos, ppos)
        vel = np.where(walk[:, None], vel, pvel)
    w.leader_heading = heading
    w.leader_vel = vel
    w.bodies[:, 0] = pos


def others_command(cfg: EnvConfig, w: WorldState, rng: np.random.Generator) -> FloatArray:
    """Velocity commands of the other robots, (n, n_others, 2) [m/s, world frame].

    A slot holder commands ``v_leader + others_gain * slot error`` clipped to the robot's speed,
    a walker ``others_walk_speed`` along its random-walk heading (drawn for every robot every
    step, updated in ``w``), turning back from the walls; with ``others_yield`` both drop the
    part that closes in on the follower within ``yield_radius``. Absent robots get zero.
    """
    n, m = len(w.follower), w.n_others
    if m == 0:
        return np.zeros((n, 0, 2))
    dt = cfg.robot.dt
    # The walk is drawn for every robot every step (a policy-independent amount of noise).
    h = w.others_heading
    if cfg.leader_turn_std > 0:
        noise = rng.standard_normal(h.shape)
        h = h + cfg.leader_turn_std * math.sqrt(dt) * noise
    c, s = np.cos(h), np.sin(h)
    lo = cfg.robot.radius + SPAWN_GAP
    hx, hy = cfg.arena_width - lo, cfg.arena_height - lo
    fast = jit.others_commands(
        w.bodies,
        m,
        w.others_offset,
        w.leader_vel,
        w.follower,
        w.active,
        w.others_slot,
        c,
        s,
        walls=(lo, hx, hy),
        gain=cfg.others_gain,
        speed=cfg.robot.speed,
        walk_speed=cfg.others_walk_speed,
        yield_radius=cfg.yield_radius if cfg.others_yield else None,
    )
    if fast is not None:
        w.others_heading = np.arctan2(s, c)
        return fast
    pos = w.bodies[:, 1 : 1 + m]
    err = w.bodies[:, None, 0] + w.others_offset - pos
    slot = w.leader_vel[:, None, :] + cfg.others_gain * err
    norm = np.hypot(slot[..., 0], slot[..., 1])
    slot *= np.minimum(1.0, cfg.robot.speed / np.maximum(norm, 1e-12))[..., None]
    c = np.where(((pos[..., 0] <= lo) & (c < 0)) | ((pos[..., 0] >= hx) & (c > 0)), -c, c)
    s = np.where(((pos[..., 1] <= lo) & (s < 0)) | ((pos[..., 1] >= hy) & (s > 0)), -s, s)
    w.others_heading = np.arctan2(s, c)
    walk = cfg.others_walk_speed * np.stack([c, s], axis=-1)
    cmd = np.where(w.others_slot[..., None], slot, walk)
    if cfg.others_yield:
        to_f = w.follower[:, None, :] - pos
        dist = np.maximum(np.hypot(to_f[..., 0], to_f[..., 1]), 1e-9)
        closing = (cmd[..., 0] * to_f[..., 0] + cmd[..., 1] * to_f[..., 1]) / dist
        cut = np.where((dist < cfg.yield_radius) & (closing > 0), closing / dist, 0.0)
        cmd = cmd - cut[..., None] * to_f
    out: FloatArray = np.where(w.active[:, 1 : 1 + m, None], cmd, 0.0)
    return out


def move_robots(
    cfg: EnvConfig, w: WorldState, follower_cmd: FloatArray, others_cmd: FloatArray
) -> None:
    """Move the follower and the other robots by one step under their velocity commands,
    (n, 2) and (n, n_others, 2) [m/s]: through the velocity loop (``velocity_tau``,
    ``accel_limit``, ``lag_substeps`` Euler substeps, positions integrated at each substep) or,
    without ``velocity_lag``, at the commands."""
    robot = cfg.robot
    n, m = len(w.follower), w.n_others
    others = w.bodies[:, 1 : 1 + m]
    if not cfg.velocity_lag:
        w.vel[:, 0] = follower_cmd
        w.vel[:, 1:] = others_cmd
        w.follower += follower_cmd * robot.dt
        others += others_cmd * robot.dt
        return
    cmd3 = np.concatenate([follower_cmd[:, None, :], others_cmd], axis=1)
    if (
        w.follower.flags.c_contiguous
        and w.bodies.flags.c_contiguous
        and w.vel.flags.c_contiguous
        and jit.move_lagged(
            w.follower,
            w.bodies,
            w.vel,
            cmd3,
            dt=robot.dt,
            substeps=cfg.lag_substeps,
            tau=robot.velocity_tau,
            accel_limit=robot.accel_limit,
        )
    ):
        return
    h = robot.dt / cfg.lag_substeps
    cmd = cmd3.reshape(-1, 2)
    v = w.vel.reshape(-1, 2)
    for _ in range(cfg.lag_substeps):
        v = velocity_loop_step(v, cmd, h, robot.velocity_tau, robot.accel_limit)
        vv = v.reshape(n, 1 + m, 2)
        w.follower += vv[:, 0] * h
        others += vv[:, 1:] * h
    w.vel = v.reshape(n, 1 + m, 2)
