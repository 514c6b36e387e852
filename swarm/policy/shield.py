"""The safety shield of the learned policies: which of the 8 headings are safe right now.

The shield is the baseline's lag-aware safety filter (:func:`swarm.policy.baseline.
predicted_clearance`) turned into an *action mask*: heading ``a`` is safe when its predicted path
over the next ``lookahead_steps`` control periods keeps every sensed body at its safe distance
(robots ``safety_distance`` centre to centre, a cylinder of radius r ``r + robot_radius +
margin``) and, with ``walls``, its centre ``robot_radius + margin`` inside every wall it is
told of (:func:`wall_clearances`), the follower's velocity lagging its command through the
first-order loop (``tau``) from its estimated own velocity, the reference moving with its
estimated velocity, every other body at rest. When no heading is safe, the one with the largest
smallest clearance is the only one allowed (brake and back off, as the baseline does), so a
mask always allows one action.

A shielded Q-network acts by the *masked argmax* (the best safe action) and learns with the mask
of the next state in its Double-DQN target (:func:`swarm.learn.ddqn.ddqn_targets`), so it
learns the values of the shielded policy it runs as. The mask travels with the state: a shielded
observation is the encoded state followed by the 8 mask entries (1.0 safe, 0.0 unsafe), which
the network also reads (it tells of bodies beyond the two nearest and of the follower's lag).

Three implementations that agree (tests check it): :func:`shield_mask` on one
:class:`~swarm.policy.base.Observation`, :func:`scene_mask` on one
:class:`~swarm.policy.base.Scene` in plain floats (what the follower process runs every tick),
:func:`shield_masks` on arrays of many (the training environment; its compiled twin is in
:mod:`swarm.learn.env.jit`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm.geometry import HEADING_VECTORS, HEADINGS, N_ACTIONS
from swarm.policy.base import Observation, Scene
from swarm.policy.baseline import BaselineParams, lookahead_samples, predicted_clearance
from swarm.robot import RobotSpec, safe_distance, safe_distances

BoolArray = NDArray[np.bool_]
FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ShieldParams:
    """Prediction of the shield; the defaults are the baseline's (the default robot spec)."""

    tau: float = RobotSpec().velocity_tau
    """Assumed time constant of the follower's velocity loop [s]."""
    lookahead_steps: int = 4
    """Control periods of predicted path checked [-]."""
    substeps: int = 2
    """Path samples per control period [-]."""
    walls: bool = True
    """Predict the walls the follower is told of, as well as the bodies (:func:`wall_clearances`).
    False: the bodies only, the shield of every model trained before walls were predicted."""
    gaps: float = 0.0
    """Close every gap narrower than this [m] between the safe circles of two sensed cylinders,
    or between a sensed cylinder's safe circle and a wall's safe line (with ``walls``): the
    follower may not enter the convex hull of such a pair unless its target lies in it
    (:func:`gap_clearances`). 0: no gap is closed."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.tau) and self.tau > 0):
            raise ValueError(f"ShieldParams.tau must be positive, got {self.tau}")
        if self.lookahead_steps < 1 or self.substeps < 1:
            raise ValueError("ShieldParams.lookahead_steps and substeps must be >= 1")
        if not (math.isfinite(self.gaps) and self.gaps >= 0):
            raise ValueError(f"ShieldParams.gaps must be >= 0, got {self.gaps}")

    def card(self) -> dict[str, Any]:
        """The shield's entry of a model card."""
        return {
            "tau": self.tau,
            "lookahead_steps": self.lookahead_steps,
            "substeps": self.substeps,
            "walls": self.walls,
            "gaps": self.gaps,
        }

    @classmethod
    def from_card(cls, entry: Any) -> ShieldParams:
        """Inverse of :meth:`card`. ``True``, and a mapping without ``walls``, come from cards
        written before the shield predicted walls: their shield is the defaults' without walls;
        a mapping without ``gaps`` closes no gap."""
        if entry is True:
            return cls(walls=False)
        if not isinstance(entry, dict):
            raise ValueError(f"shield entry must be true or a mapping, got {entry!r}")
        walls = entry.get("walls", False)
        if not isinstance(walls, bool):
            raise ValueError(f"shield 'walls' must be true or false, got {walls!r}")
        gaps = entry.get("gaps", 0.0)
        if isinstance(gaps, bool) or not isinstance(gaps, int | float):
            raise ValueError(f"shield 'gaps' must be a number of metres, got {gaps!r}")
        return cls(
            tau=float(entry.get("tau", RobotSpec().velocity_tau)),
            lookahead_steps=int(entry.get("lookahead_steps", 4)),
            substeps=int(entry.get("substeps", 2)),
            walls=walls,
            gaps=float(gaps),
        )


def mask_of_clearance(clearance: FloatArray) -> BoolArray:
    """The mask of smallest clearances (..., 8) [m]: safe where clearance >= 0; where none is,
    only the argmax (ties to the lowest index)."""
    safe = clearance >= 0.0
    if safe.ndim == 1:  # one follower's: the reductions over an axis cost more than the rest
        if not safe.any():
            safe[int(np.argmax(clearance))] = True
        one: BoolArray = safe
        return one
    none = ~safe.any(axis=-1)
    if none.any():
        best = np.argmax(clearance[none], axis=-1)
        fallback = np.zeros((int(none.sum()), clearance.shape[-1]), dtype=bool)
        fallback[np.arange(len(best)), best] = True
        safe[none] = fallback
    out: BoolArray = safe
    return out


@functools.lru_cache(maxsize=16)
def _prediction(params: ShieldParams) -> BaselineParams:
    """The baseline's prediction parameters of ``params``, made once per shield (a follower
    asks every tick)."""
    return BaselineParams(
        tau=params.tau, lookahead_steps=params.lookahead_steps, substeps=params.substeps
    )


def _robot_of(obs: Observation) -> dict[str, float]:
    """The follower's control period [s], speed [m/s], safety distance and radius [m] of
    ``obs``, as the keyword arguments of :func:`wall_clearances` and :func:`gap_clearances`."""
    return {
        "dt": obs.dt,
        "speed": obs.speed,
        "safety_distance": obs.safety_distance,
        "robot_radius": obs.robot_radius,
    }


def shield_mask(obs: Observation, params: ShieldParams | None = None) -> BoolArray:
    """Safe headings of one observation, shape (8,) bool (at least one True); with
    ``params.walls``, ``obs.walls`` are predicted as well."""
    p = params if params is not None else ShieldParams()
    clearance = predicted_clearance(obs, _prediction(p))
    if p.walls and len(obs.walls):
        walls = wall_clearances(
            obs.walls[None], obs.own_velocity[None], **_robot_of(obs), params=p
        )[0]
        clearance = np.minimum(clearance, walls)
    if p.gaps > 0.0 and len(obs.obstacles):
        gaps = gap_clearances(
            obs.obstacles[None],
            obs.obstacle_radii[None],
            np.ones((1, len(obs.obstacles)), dtype=bool),
            obs.obstacle_static[None],
            obs.target[None],
            obs.own_velocity[None],
            obs.walls[None],
            **_robot_of(obs),
            params=p,
        )[0]
        clearance = np.minimum(clearance, gaps)
    return mask_of_clearance(clearance)


def wall_safe_distance(safety_distance: float, robot_radius: float) -> float:
    """Distance from a robot's centre to a wall below which it is too close [m]:
    ``robot_radius + margin``, the safe distance of a cylinder of radius 0 (the same surface
    gap as between two robots, :func:`swarm.robot.safe_distance`)."""
    return safe_distance(0.0, True, safety_distance, robot_radius)


def arena_walls(position: ArrayLike, width: float, height: float) -> FloatArray:
    """The walls of a ``width`` x ``height`` arena [m] seen from robots at ``position`` (n, 2)
    [m, arena frame: origin at the south-west corner, x east, y north]: the vectors robot ->
    nearest point of the west, east, south and north wall, (n, 4, 2) [m, world frame]."""
    pos = np.asarray(position, dtype=np.float64).reshape(-1, 2)
    out = np.zeros((len(pos), 4, 2))
    out[:, 0, 0] = -pos[:, 0]
    out[:, 1, 0] = width - pos[:, 0]
    out[:, 2, 1] = -pos[:, 1]
    out[:, 3, 1] = height - pos[:, 1]
    return out


def _paths(v0: FloatArray, dt: float, speed: float, p: ShieldParams) -> FloatArray:
    """Each heading's predicted displacement at each sample, (n, 8, m, 2) [m, world frame]:
    ``u t + (v0 - u) tau (1 - exp(-t / tau))`` for the 8 commands ``u`` from own velocities
    ``v0`` (n, 1, 1, 2) [m/s]."""
    m = p.lookahead_steps * p.substeps
    t = dt / p.substeps * np.arange(1, m + 1)  # (m,)
    decay = np.exp(-t / p.tau)[None, None, :, None]
    u = (HEADINGS * speed)[None, :, None, :]  # (1, 8, 1, 2)
    tt = t[None, None, :, None]
    path: FloatArray = u * tt + (v0 - u) * p.tau * (1.0 - decay)
    return path


def wall_clearances(
    walls: ArrayLike,
    own_velocity: ArrayLike,
    *,
    dt: float,
    speed: float,
    safety_distance: float,
    robot_radius: float,
    params: ShieldParams | None = None,
) -> FloatArray:
    """Smallest clearance of each heading's predicted path to the walls, (n, 8) [m] (``inf``
    with no walls).

    A wall is the straight line through the point ``w`` (a vector from the follower) normal
    to ``w``, the follower on its inner side; the path point ``x`` keeps ``|w| - x . w / |w|``
    from it, and the clearance is the smallest of these over the lookahead's samples less
    :func:`wall_safe_distance`. A follower on a wall (``|w| = 0``) has ``-wall_safe_distance``
    on every heading. The path is the shield's (:func:`shield_masks`).

    Args:
        walls: vectors follower -> nearest point of each wall, (n, W, 2) [m, world frame]
            (:func:`arena_walls` for a rectangular arena).
        own_velocity: estimated own velocities, (n, 2) [m/s, world frame].
        dt, speed, safety_distance, robot_radius: as in :class:`Observation`.
        params: the prediction (default :class:`ShieldParams`).
    """
    p = params if params is not None else ShieldParams()
    wv = np.asarray(walls, dtype=np.float64)
    n = wv.shape[0]
    if wv.shape[1] == 0:
        return np.full((n, N_ACTIONS), np.inf)
    path = _paths(np.asarray(own_velocity, dtype=np.float64).reshape(n, 1, 1, 2), dt, speed, p)
    d = np.sqrt(wv[..., 0] * wv[..., 0] + wv[..., 1] * wv[..., 1])  # (n, W)
    on = d > 0.0
    safe_d = np.where(on, d, 1.0)
    nx, ny = wv[..., 0] / safe_d, wv[..., 1] / safe_d
    px, py = path[:, :, None, :, 0], path[:, :, None, :, 1]  # (n, 8, 1, m)
    proj = px * nx[:, None, :, None] + py * ny[:, None, :, None]  # (n, 8, W, m)
    gap = (d[:, None, :, None] - proj).min(axis=-1)  # (n, 8, W)
    gap = np.where(on[:, None, :], gap, 0.0) - wall_safe_distance(safety_distance, robot_radius)
    out: FloatArray = gap.min(axis=-1)
    return out


def hull_distance(
    point: FloatArray, c1: FloatArray, r1: FloatArray, c2: FloatArray, r2: FloatArray
) -> FloatArray:
    """Signed distance [m] from ``point`` to the convex hull of the circles (``c1``, ``r1``) and
    (``c2``, ``r2``): negative inside. Arrays broadcast: points and centres (..., 2) [m],
    radii (...) [m]. Neither circle may hold the other (``|c2 - c1| > |r1 - r2|``).

    In the frame of the axis ``c1 -> c2`` (length ``h``, ``y`` along it, ``x >= 0`` across),
    the hull's straight sides are the outer tangents, of direction ``(b, a)`` with
    ``b = (r1 - r2) / h``, ``a = sqrt(1 - b^2)``; a point on the ``c1`` side of the normal
    through the first tangent point is nearest the first circle, beyond the second's nearest
    the second, and between them nearest the tangent."""
    d = c2 - c1
    h = np.maximum(np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]), 1e-12)
    ux, uy = d[..., 0] / h, d[..., 1] / h
    qx, qy = point[..., 0] - c1[..., 0], point[..., 1] - c1[..., 1]
    y = qx * ux + qy * uy
    x = np.abs(qx * uy - qy * ux)
    b = np.clip((r1 - r2) / h, -1.0, 1.0)
    a = np.sqrt(1.0 - b * b)
    k = a * y - b * x
    near1 = np.sqrt(qx * qx + qy * qy) - r1
    near2 = np.sqrt((point[..., 0] - c2[..., 0]) ** 2 + (point[..., 1] - c2[..., 1]) ** 2) - r2
    out: FloatArray = np.where(k < 0.0, near1, np.where(k > a * h, near2, a * x + b * y - r1))
    return out


def gap_clearances(
    rel: ArrayLike,
    radii: ArrayLike,
    present: ArrayLike,
    static: ArrayLike,
    target: ArrayLike | None,
    own_velocity: ArrayLike,
    walls: ArrayLike | None = None,
    *,
    dt: float,
    speed: float,
    safety_distance: float,
    robot_radius: float,
    params: ShieldParams | None = None,
) -> FloatArray:
    """Smallest clearance of each heading's predicted path to the closed gaps, (n, 8) [m]
    (``inf`` where none is closed or ``params.gaps`` is 0).

    A follower whose target lies beyond two cylinders set closer than it can pass heads into
    the bay between them, and the shield stops it at the neck: it dithers there until its
    time runs out (``timeout_stalled_rate`` of ``swarm eval``). So a pair of sensed cylinders
    whose safe circles (:func:`swarm.robot.safe_distances`) leave a gap narrower than
    ``params.gaps``, or a cylinder whose safe circle leaves such a gap to a wall's safe line
    (``walls`` given and ``params.walls``: :func:`wall_safe_distance` inside the wall), is
    closed: the follower keeps out of the convex hull of the two circles
    (:func:`hull_distance`), a cylinder and a wall making the hull of its safe circle and the
    same circle at its foot on the wall, and goes round the pair. A pair whose hull holds the
    target stays open (the target may lie in the bay), and so does a pair one of whose
    circles holds the other. Robots are never paired: they move, their gaps open and close.
    The path is the shield's (:func:`shield_masks`).

    Args:
        rel, radii, present, static: the sensed bodies, as :func:`shield_masks`'s.
        target: vectors follower -> target, (n, 2) [m, world frame].
        own_velocity: estimated own velocities, (n, 2) [m/s, world frame].
        walls: vectors follower -> nearest point of each wall, (n, W, 2) [m, world frame],
            or None; read where ``params.walls``.
        dt, speed, safety_distance, robot_radius: as in :class:`Observation`.
        params: the prediction and ``gaps`` (default :class:`ShieldParams`: no gap closed).

    Raises:
        ValueError: ``params.gaps`` closes gaps and ``target`` is None.
    """
    p = params if params is not None else ShieldParams()
    r = np.asarray(rel, dtype=np.float64)
    n = r.shape[0]
    out = np.full((n, N_ACTIONS), np.inf)
    if p.gaps <= 0.0:
        return out
    if target is None:
        raise ValueError("a shield that closes gaps needs the followers' targets")
    cyl = np.asarray(present, dtype=bool) & np.asarray(static, dtype=bool)  # (n, B)
    cols = np.nonzero(cyl.any(axis=0))[0]  # the bodies that are a cylinder somewhere
    if not len(cols):
        return out
    r, cyl = r[:, cols], cyl[:, cols]
    safe = safe_distances(
        np.asarray(radii, dtype=np.float64)[:, cols], cyl, safety_distance, robot_radius
    )
    i, j = np.triu_indices(len(cols), 1)
    c1, c2, r1, r2 = r[:, i], r[:, j], safe[:, i], safe[:, j]  # pairs of cylinders, (n, P)
    apart = np.sqrt(((c2 - c1) ** 2).sum(axis=-1))
    closed = cyl[:, i] & cyl[:, j] & (apart - r1 - r2 < p.gaps) & (apart > np.abs(r1 - r2))
    if walls is not None and p.walls:
        wv = np.asarray(walls, dtype=np.float64).reshape(n, -1, 2)
        d = np.sqrt((wv**2).sum(axis=-1))  # (n, W)
        normal = wv / np.maximum(d, 1e-12)[..., None]
        # each cylinder against each wall, (n, C, W): the centre's distance to the wall
        to_wall = d[:, None, :] - np.einsum("nck,nwk->ncw", r, normal)
        foot = r[:, :, None, :] + normal[:, None, :, :] * to_wall[..., None]
        gap = to_wall - safe[:, :, None] - wall_safe_distance(safety_distance, robot_radius)
        near = cyl[:, :, None] & (gap < p.gaps) & (to_wall > 0.0) & (d[:, None, :] > 0.0)
        w = wv.shape[1]
        c1 = np.concatenate([c1, np.repeat(r, w, axis=1)], axis=1)
        c2 = np.concatenate([c2, foot.reshape(n, -1, 2)], axis=1)
        r1 = np.concatenate([r1, np.repeat(safe, w, axis=1)], axis=1)
        r2 = np.concatenate([r2, np.repeat(safe, w, axis=1)], axis=1)
        closed = np.concatenate([closed, near.reshape(n, -1)], axis=1)
    row, pair = np.nonzero(closed)  # one entry per closed gap
    if not len(row):
        return out
    c1, c2, r1, r2 = c1[row, pair], c2[row, pair], r1[row, pair], r2[row, pair]
    tgt = np.asarray(target, dtype=np.float64).reshape(n, 2)[row]
    keep = hull_distance(tgt, c1, r1, c2, r2) >= 0.0  # a hull that holds the target is open
    if not keep.any():
        return out
    row, c1, c2, r1, r2 = row[keep], c1[keep], c2[keep], r1[keep], r2[keep]
    v0 = np.asarray(own_velocity, dtype=np.float64).reshape(n, 2)[row]
    path = _paths(v0.reshape(-1, 1, 1, 2), dt, speed, p)  # (E, 8, m, 2)
    e = (slice(None), None, None)  # (E, ...) -> (E, 1, 1, ...)
    dist = hull_distance(path, c1[e], r1[e], c2[e], r2[e]).min(axis=-1)  # (E, 8)
    np.minimum.at(out, row, dist)
    return out


@functools.lru_cache(maxsize=16)
def _samples(
    params: ShieldParams, dt: float, speed: float
) -> tuple[tuple[tuple[float, float], ...], tuple[tuple[float, float], ...]]:
    """The prediction of :func:`predicted_clearance` as plain floats: each heading's command
    ``(ux, uy)`` [m/s] and each sample's ``(t, tau (1 - exp(-t / tau)))`` [s], from the same
    numpy arrays, so the same numbers."""
    p = _prediction(params)
    t, _, lag = lookahead_samples(dt, p.substeps, p.lookahead_steps, p.tau, speed)
    return (
        tuple((x * speed, y * speed) for x, y in HEADING_VECTORS),
        tuple(zip(t.tolist(), lag.reshape(-1).tolist(), strict=True)),
    )


def scene_clearance(scene: Scene, params: ShieldParams | None = None) -> list[float]:
    """:func:`predicted_clearance` of one scene in plain floats, 8 values [m] (``inf`` where no
    body can come within its safe distance).

    Bodies move with ``scene.velocities`` (the reference with its estimated velocity), as the
    observation's ``obstacle_velocities``. A body is skipped when no heading can bring it within
    its safe distance over the lookahead: the follower's velocity stays a mix of its own
    velocity and the command, so it moves at most ``max(|own velocity|, speed) * t``, the body
    ``|its velocity| * t``; a body farther than their sum plus its safe distance (plus 1 nm)
    has a positive clearance on every heading (a wall, with ``params.walls``, likewise).
    Skipping it changes no mask (:func:`mask_of_clearance` reads only the signs, and on a
    heading that has a negative clearance the negative one is the smallest), and in a
    formation it skips almost every body. Closed gaps (``params.gaps``) come from
    :func:`gap_clearances`, in numpy: only a scene with a cylinder pays for them.
    """
    p = params if params is not None else ShieldParams()
    robot = scene.robot
    commands, samples = _samples(p, robot.dt, robot.speed)
    horizon = samples[-1][0]
    v0x, v0y = scene.own_velocity
    own_reach = max(math.sqrt(v0x * v0x + v0y * v0y), robot.speed) * horizon
    velocities = scene.velocities
    out = [math.inf] * N_ACTIONS
    for i, (bx, by) in enumerate(scene.bodies):
        safe = safe_distance(scene.radii[i], scene.static[i], robot.safety_distance, robot.radius)
        if i == scene.reference_index:
            bvx, bvy = scene.reference_velocity
        elif velocities:
            bvx, bvy = velocities[i]
        else:
            bvx, bvy = 0.0, 0.0
        reach = own_reach + math.sqrt(bvx * bvx + bvy * bvy) * horizon
        if math.sqrt(bx * bx + by * by) - reach - safe > 1e-9:
            continue
        for a, (ux, uy) in enumerate(commands):
            smallest = out[a]
            for t, lag in samples:
                dx = (bx + bvx * t) - (ux * t + (v0x - ux) * lag)
                dy = (by + bvy * t) - (uy * t + (v0y - uy) * lag)
                c = math.sqrt(dx * dx + dy * dy) - safe
                if c < smallest:
                    smallest = c
            out[a] = smallest
    if p.walls and scene.walls:
        wall_safe = wall_safe_distance(robot.safety_distance, robot.radius)
        for wx, wy in scene.walls:
            d = math.sqrt(wx * wx + wy * wy)
            if d - own_reach - wall_safe > 1e-9:
                continue
            if d <= 0.0:
                out = [min(c, -wall_safe) for c in out]
                continue
            nx, ny = wx / d, wy / d
            for a, (ux, uy) in enumerate(commands):
                smallest = out[a]
                for t, lag in samples:
                    px = ux * t + (v0x - ux) * lag
                    py = uy * t + (v0y - uy) * lag
                    c = d - (px * nx + py * ny) - wall_safe
                    if c < smallest:
                        smallest = c
                out[a] = smallest
    if p.gaps > 0.0 and _closed_gap_within(scene, p, own_reach):
        gaps = gap_clearances(
            np.array(scene.bodies, dtype=np.float64).reshape(1, -1, 2),
            np.array(scene.radii, dtype=np.float64).reshape(1, -1),
            np.ones((1, len(scene.bodies)), dtype=bool),
            np.array(scene.static, dtype=bool).reshape(1, -1),
            np.array(scene.target, dtype=np.float64).reshape(1, 2),
            np.array(scene.own_velocity, dtype=np.float64).reshape(1, 2),
            np.array(scene.walls, dtype=np.float64).reshape(1, -1, 2),
            dt=robot.dt,
            speed=robot.speed,
            safety_distance=robot.safety_distance,
            robot_radius=robot.radius,
            params=p,
        )[0]
        out = [min(c, float(g)) for c, g in zip(out, gaps, strict=True)]
    return out


def _segment_distance(ax: float, ay: float, bx: float, by: float) -> float:
    """Distance from the origin to the segment from (ax, ay) to (bx, by) [m]."""
    dx, dy = bx - ax, by - ay
    length2 = dx * dx + dy * dy
    t = 0.0 if length2 <= 0.0 else min(1.0, max(0.0, -(ax * dx + ay * dy) / length2))
    return math.hypot(ax + t * dx, ay + t * dy)


def _closed_gap_within(scene: Scene, p: ShieldParams, reach: float) -> bool:
    """Whether ``scene`` may hold a gap that :func:`gap_clearances` closes within ``reach``
    [m] of the follower, in plain floats: a pair of cylinders, or a cylinder and a wall, whose
    gap is narrower than ``p.gaps`` and whose hull comes within ``reach`` (the hull lies
    within the larger radius of the segment between the two centres). False is certain: no
    heading's path can enter a closed hull, so :func:`scene_clearance` skips the numpy call."""
    robot = scene.robot
    cylinders = [
        (x, y, safe_distance(r, True, robot.safety_distance, robot.radius))
        for (x, y), r, static in zip(scene.bodies, scene.radii, scene.static, strict=True)
        if static
    ]
    for k, (x1, y1, r1) in enumerate(cylinders):
        for x2, y2, r2 in cylinders[k + 1 :]:
            apart = math.hypot(x2 - x1, y2 - y1)
            if (
                apart - r1 - r2 < p.gaps
                and _segment_distance(x1, y1, x2, y2) - max(r1, r2) < reach + 1e-9
            ):
                return True
    if p.walls:
        wall_safe = wall_safe_distance(robot.safety_distance, robot.radius)
        for wx, wy in scene.walls:
            d = math.hypot(wx, wy)
            if d <= 0.0:
                continue
            nx, ny = wx / d, wy / d
            for x, y, r in cylinders:
                to_wall = d - (x * nx + y * ny)
                if to_wall > 0.0 and to_wall - r - wall_safe < p.gaps:
                    foot_x, foot_y = x + nx * to_wall, y + ny * to_wall
                    if _segment_distance(x, y, foot_x, foot_y) - r < reach + 1e-9:
                        return True
    return False


def scene_mask(scene: Scene, params: ShieldParams | None = None) -> list[bool]:
    """:func:`shield_mask` of one scene in plain floats: 8 safe flags, at least one True
    (where none is safe, only the heading of the largest clearance, ties to the lowest)."""
    clearance = scene_clearance(scene, params)
    safe = [c >= 0.0 for c in clearance]
    if not any(safe):
        safe[max(range(N_ACTIONS), key=clearance.__getitem__)] = True
    return safe


def shield_masks(
    rel: ArrayLike,
    radii: ArrayLike,
    present: ArrayLike,
    static: ArrayLike,
    reference_velocity: ArrayLike,
    own_velocity: ArrayLike,
    *,
    dt: float,
    speed: float,
    safety_distance: float,
    robot_radius: float,
    params: ShieldParams | None = None,
    walls: ArrayLike | None = None,
    target: ArrayLike | None = None,
) -> BoolArray:
    """Safe headings of n followers at once, shape (n, 8) bool: :func:`shield_mask` in bulk.

    Args:
        rel: vectors follower -> bodies, (n, B, 2) [m, world frame]; body 0 is the reference
            (it moves with ``reference_velocity``, the others are assumed at rest).
        radii: body radii, (n, B) [m].
        present: which bodies are sensed, (n, B) bool.
        static: which bodies are cylinders (else robots), (n, B) bool.
        reference_velocity: estimated reference velocities, (n, 2) [m/s, world frame].
        own_velocity: estimated own velocities, (n, 2) [m/s, world frame].
        dt, speed, safety_distance, robot_radius: as in :class:`Observation`.
        params: the prediction (default :class:`ShieldParams`).
        walls: vectors follower -> nearest point of each wall, (n, W, 2) [m, world frame]
            (:func:`wall_clearances`); predicted where ``params.walls``. None: no walls.
        target: vectors follower -> target, (n, 2) [m, world frame]; needed where
            ``params.gaps`` closes gaps (:func:`gap_clearances`).
    """
    p = params if params is not None else ShieldParams()
    r = np.asarray(rel, dtype=np.float64)
    n, b = r.shape[:2]
    rad = np.asarray(radii, dtype=np.float64)
    vis = np.asarray(present, dtype=bool)
    stat = np.asarray(static, dtype=bool)
    v0 = np.asarray(own_velocity, dtype=np.float64).reshape(n, 1, 1, 2)
    m = p.lookahead_steps * p.substeps
    t = dt / p.substeps * np.arange(1, m + 1)  # (m,)
    path = _paths(v0, dt, speed, p)  # (n, 8, m, 2)
    vel = np.zeros((n, b, 2))
    vel[:, 0] = np.asarray(reference_velocity, dtype=np.float64)
    bodies = r[:, :, None, :] + vel[:, :, None, :] * t[None, None, :, None]  # (n, B, m, 2)
    diff = bodies[:, None] - path[:, :, None]  # (n, 8, B, m, 2)
    dist = np.sqrt(diff[..., 0] ** 2 + diff[..., 1] ** 2)
    safe_d = safe_distances(rad, stat, safety_distance, robot_radius)  # (n, B)
    clearance = dist.min(axis=-1) - safe_d[:, None, :]  # (n, 8, B)
    clearance = np.where(vis[:, None, :], clearance, np.inf).min(axis=-1)  # (n, 8)
    robot = {
        "dt": dt,
        "speed": speed,
        "safety_distance": safety_distance,
        "robot_radius": robot_radius,
    }
    if walls is not None and p.walls:
        near = wall_clearances(walls, own_velocity, **robot, params=p)
        clearance = np.minimum(clearance, near)
    if p.gaps > 0.0:
        gaps = gap_clearances(r, rad, vis, stat, target, own_velocity, walls, **robot, params=p)
        clearance = np.minimum(clearance, gaps)
    return mask_of_clearance(clearance)


def masked_argmax(q: ArrayLike, mask: ArrayLike) -> NDArray[np.int64]:
    """Index of the largest ``q`` among the ``mask``-allowed actions, (...,) int.

    Shapes: ``q`` (..., 8), ``mask`` (..., 8) bool with at least one True per row (ties to the
    lowest index, as :func:`numpy.argmax`).
    """
    qq = np.asarray(q)
    out: NDArray[np.int64] = np.argmax(np.where(np.asarray(mask, dtype=bool), qq, -np.inf), axis=-1)
    return out


def mask_of_obs(obs: ArrayLike) -> BoolArray:
    """The mask carried in the last 8 entries of shielded observations, (..., 8) bool."""
    out: BoolArray = np.asarray(obs)[..., -N_ACTIONS:] > 0.5
    return out


def with_mask(features: ArrayLike, mask: ArrayLike) -> NDArray[np.float32]:
    """A shielded observation: ``features`` (..., d) followed by ``mask`` (..., 8) as 1.0/0.0."""
    f = np.asarray(features, dtype=np.float32)
    mk = np.asarray(mask, dtype=np.float32)
    return np.concatenate([f, mk], axis=-1)
