"""Compiled kernels of the training environment's hot path, with numba where it is installed.

The shielded env step spends most of its time in the safety shield's bulk mask
(:func:`swarm.policy.shield.shield_masks`): numpy builds (n, 8, B, m, 2) temporaries for n
followers, 8 headings, B bodies and m path samples. :func:`shield_masks` here computes the same
masks in one pass per follower, without temporaries, with the same samples and the same
tie-breaking (a test checks that both agree on random and on the env's own inputs).

numba is optional (the ``fast`` extra, in ``train`` and ``cluster``): without it, or with
``SWARM_JIT=0`` in the environment, :func:`shield_masks` is the numpy one. :data:`ENGINE` says
which is in use. The kernel is compiled at its first call (about a second) and cached on disk
(numba's ``cache=True``, next to this module or under ``NUMBA_CACHE_DIR``). Robot processes
never import this module: their per-observation shield is :func:`swarm.policy.shield.shield_mask`.
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm.geometry import HEADINGS, N_ACTIONS
from swarm.policy import shield as numpy_shield
from swarm.policy.base import DEFAULT_FAR
from swarm.policy.features import (
    POSITION_SCALE_M,
    VELOCITY_SCALE_MPS,
    encoded_size,
    state_size,
)
from swarm.policy.shield import ShieldParams
from swarm.robot import safe_distances

BoolArray = NDArray[np.bool_]
FloatArray = NDArray[np.float64]


def _load_numba() -> Any:
    if os.environ.get("SWARM_JIT", "1") == "0":
        return None
    try:
        import numba
    except ImportError:
        return None
    return numba


_numba = _load_numba()
ENGINE = "numba" if _numba is not None else "numpy"
"""``numba`` when the compiled kernels are in use, else ``numpy``."""


def _reach_kernel(
    v0x: float, v0y: float, speed: float, horizon: float, tau: float, g_last: float
) -> float:  # pragma: no cover - compiled by numba; the numpy twin is tested against it
    """How far [m] a follower moving at ``(v0x, v0y)`` [m/s] can get within the horizon
    [s] under any command of ``speed`` [m/s] through its velocity loop (``g_last``: the
    loop's ``1 - exp(-horizon / tau)``): a body or wall farther than this plus its safe
    distance changes no heading's mask."""
    own = math.sqrt(v0x**2 + v0y**2)
    return speed * horizon + (own + speed) * tau * g_last


def _clearance_kernel(
    rel: Any,
    vis: Any,
    safe_d: Any,
    vref: Any,
    v0: Any,
    t: Any,
    g: Any,
    tau: float,
    headings: Any,
    out: Any,
) -> None:  # pragma: no cover - compiled by numba; the numpy twin is tested against it
    """Each follower's smallest clearance per heading into ``out`` (n, 8) [m].

    A body b at sample time t_j sits at ``rel_b + vref_b t_j`` (only body 0 moves) and the
    follower at ``u_h t_j + (v0 - u_h) tau g_j`` with ``g_j = 1 - exp(-t_j / tau)``: the numpy
    twin's operations in its order, so both give the same bits.
    """
    n, b = vis.shape
    m = t.shape[0]
    nh = headings.shape[0]
    horizon = t[m - 1]
    far = np.zeros(b, dtype=np.bool_)  # per follower, overwritten: one allocation per call
    speed = math.sqrt(headings[0, 0] ** 2 + headings[0, 1] ** 2)
    for i in range(n):
        # No heading's path comes closer to a body than its distance now less how far the
        # follower and the body can move within the horizon: such a body is safe whatever the
        # heading, and skipping it changes no mask (its clearance is positive where another's
        # is negative, and never the largest of a row's smallest clearances when all are).
        reach = _reach(v0[i, 0], v0[i, 1], speed, horizon, tau, g[m - 1])
        for k in range(b):
            moves = horizon * math.sqrt(vref[i, 0] ** 2 + vref[i, 1] ** 2) if k == 0 else 0.0
            now = math.sqrt(rel[i, k, 0] ** 2 + rel[i, k, 1] ** 2)
            far[k] = now - reach - moves > safe_d[i, k] + 1e-6
        for h in range(nh):
            ux = headings[h, 0]
            uy = headings[h, 1]
            best = np.inf
            for k in range(b):
                if not vis[i, k] or far[k]:
                    continue
                vx = 0.0
                vy = 0.0
                if k == 0:
                    vx = vref[i, 0]
                    vy = vref[i, 1]
                near = np.inf
                for j in range(m):
                    tj = t[j]
                    gj = g[j]
                    dx = (rel[i, k, 0] + vx * tj) - (ux * tj + (v0[i, 0] - ux) * tau * gj)
                    dy = (rel[i, k, 1] + vy * tj) - (uy * tj + (v0[i, 1] - uy) * tau * gj)
                    d2 = dx * dx + dy * dy
                    if d2 < near:
                        near = d2
                c = math.sqrt(near) - safe_d[i, k]
                if c < best:
                    best = c
            out[i, h] = best


def _path_kernel(
    v0x: float, v0y: float, t: Any, g: Any, tau: float, headings: Any, out: Any
) -> None:  # pragma: no cover - compiled by numba; the numpy twin is tested against it
    """Each heading's predicted displacement at each sample into ``out`` (8, m, 2) [m]:
    ``u t_j + (v0 - u) tau g_j``, :func:`swarm.policy.shield._paths` in its order."""
    for h in range(headings.shape[0]):
        ux = headings[h, 0]
        uy = headings[h, 1]
        for j in range(t.shape[0]):
            out[h, j, 0] = ux * t[j] + (v0x - ux) * tau * g[j]
            out[h, j, 1] = uy * t[j] + (v0y - uy) * tau * g[j]


def _wall_kernel(
    walls: Any,
    v0: Any,
    t: Any,
    g: Any,
    tau: float,
    headings: Any,
    wall_safe: float,
    out: Any,
) -> None:  # pragma: no cover - compiled by numba; the numpy twin is tested against it
    """Lower each follower's clearance per heading in ``out`` (n, 8) [m] to its smallest
    clearance to the walls (vectors follower -> nearest wall point, (n, W, 2) [m]): the
    operations of :func:`swarm.policy.shield.wall_clearances` in its order. A wall farther
    than the follower can move within the horizon plus ``wall_safe`` is skipped (its
    clearance is positive on every heading, so no mask changes)."""
    n, nw = walls.shape[0], walls.shape[1]
    m = t.shape[0]
    nh = headings.shape[0]
    horizon = t[m - 1]
    speed = math.sqrt(headings[0, 0] ** 2 + headings[0, 1] ** 2)
    path = np.empty((nh, m, 2))  # one follower's, filled where a wall is near
    for i in range(n):
        reach = _reach(v0[i, 0], v0[i, 1], speed, horizon, tau, g[m - 1])
        filled = False
        for k in range(nw):
            wx = walls[i, k, 0]
            wy = walls[i, k, 1]
            d = math.sqrt(wx * wx + wy * wy)
            if d - reach > wall_safe + 1e-6:
                continue
            if d <= 0.0:
                for h in range(nh):
                    if -wall_safe < out[i, h]:
                        out[i, h] = -wall_safe
                continue
            nx = wx / d
            ny = wy / d
            if not filled:
                _path(v0[i, 0], v0[i, 1], t, g, tau, headings, path)
                filled = True
            for h in range(nh):
                gap = np.inf
                for j in range(m):
                    c = d - (path[h, j, 0] * nx + path[h, j, 1] * ny)
                    if c < gap:
                        gap = c
                c = gap - wall_safe
                if c < out[i, h]:
                    out[i, h] = c


def _hull_distance(
    px: float, py: float, c1x: float, c1y: float, r1: float, c2x: float, c2y: float, r2: float
) -> float:  # pragma: no cover - compiled by numba; the numpy twin is tested against it
    """:func:`swarm.policy.shield.hull_distance` of one point [m], in its operations' order."""
    dx = c2x - c1x
    dy = c2y - c1y
    h = max(math.sqrt(dx * dx + dy * dy), 1e-12)
    ux = dx / h
    uy = dy / h
    qx = px - c1x
    qy = py - c1y
    y = qx * ux + qy * uy
    x = abs(qx * uy - qy * ux)
    b = min(max((r1 - r2) / h, -1.0), 1.0)
    a = math.sqrt(1.0 - b * b)
    k = a * y - b * x
    if k < 0.0:
        return math.sqrt(qx * qx + qy * qy) - r1
    if k > a * h:
        return math.sqrt((px - c2x) ** 2 + (py - c2y) ** 2) - r2
    return a * x + b * y - r1


def _pair_kernel(
    pairs: Any, row: int, c1x: float, c1y: float, r1: float, c2x: float, c2y: float, r2: float
) -> None:  # pragma: no cover - compiled by numba; the numpy twin is tested against it
    """Write one closed gap, the circles (``c1``, ``r1``) and (``c2``, ``r2``) [m], into row
    ``row`` of ``pairs`` (P, 6)."""
    pairs[row, 0] = c1x
    pairs[row, 1] = c1y
    pairs[row, 2] = r1
    pairs[row, 3] = c2x
    pairs[row, 4] = c2y
    pairs[row, 5] = r2


def _gap_kernel(
    rel: Any,
    safe_d: Any,
    cyl: Any,
    target: Any,
    v0: Any,
    walls: Any,
    gaps: float,
    wall_safe: float,
    t: Any,
    g: Any,
    tau: float,
    headings: Any,
    out: Any,
) -> None:  # pragma: no cover - compiled by numba; the numpy twin is tested against it
    """Lower each follower's clearance per heading in ``out`` (n, 8) [m] to its smallest
    clearance to the closed gaps: :func:`swarm.policy.shield.gap_clearances`, one follower
    at a time, its pairs of cylinders and of a cylinder and a wall (``walls`` (n, W, 2) [m];
    W = 0 for none) in its operations' order. A closed hull that holds the target is open,
    and one farther than the follower can move within the horizon is skipped (its clearance
    is positive on every heading, so no mask changes)."""
    n, b = cyl.shape
    nw = walls.shape[1]
    m = t.shape[0]
    nh = headings.shape[0]
    horizon = t[m - 1]
    speed = math.sqrt(headings[0, 0] ** 2 + headings[0, 1] ** 2)
    npair = b * (b - 1) // 2 + b * nw
    pairs = np.empty((npair, 6))  # c1x, c1y, r1, c2x, c2y, r2 of one follower's closed gaps
    path = np.empty((nh, m, 2))  # one follower's, filled where a closed hull is near
    for i in range(n):
        reach = _reach(v0[i, 0], v0[i, 1], speed, horizon, tau, g[m - 1])
        count = 0
        filled = False
        for k in range(b):
            if not cyl[i, k]:
                continue
            for q in range(k + 1, b):
                if not cyl[i, q]:
                    continue
                dx = rel[i, q, 0] - rel[i, k, 0]
                dy = rel[i, q, 1] - rel[i, k, 1]
                apart = math.sqrt(dx * dx + dy * dy)
                r1 = safe_d[i, k]
                r2 = safe_d[i, q]
                if apart - r1 - r2 < gaps and apart > abs(r1 - r2):
                    _pair(
                        pairs, count, rel[i, k, 0], rel[i, k, 1], r1, rel[i, q, 0], rel[i, q, 1], r2
                    )
                    count += 1
            for w in range(nw):
                wx = walls[i, w, 0]
                wy = walls[i, w, 1]
                d = math.sqrt(wx * wx + wy * wy)
                nx = wx / max(d, 1e-12)
                ny = wy / max(d, 1e-12)
                to_wall = d - (rel[i, k, 0] * nx + rel[i, k, 1] * ny)
                gap = to_wall - safe_d[i, k] - wall_safe
                if gap < gaps and to_wall > 0.0 and d > 0.0:  # the cylinder and its foot
                    cx, cy, r = rel[i, k, 0], rel[i, k, 1], safe_d[i, k]
                    _pair(pairs, count, cx, cy, r, cx + nx * to_wall, cy + ny * to_wall, r)
                    count += 1
        for e in range(count):
            c1x, c1y, r1, c2x, c2y, r2 = (
                pairs[e, 0],
                pairs[e, 1],
                pairs[e, 2],
                pairs[e, 3],
                pairs[e, 4],
                pairs[e, 5],
            )
            if _hull(target[i, 0], target[i, 1], c1x, c1y, r1, c2x, c2y, r2) < 0.0:
                continue  # the hull holds the target: open
            if _hull(0.0, 0.0, c1x, c1y, r1, c2x, c2y, r2) - reach > 1e-6:
                continue  # out of reach within the horizon
            if not filled:
                _path(v0[i, 0], v0[i, 1], t, g, tau, headings, path)
                filled = True
            for h in range(nh):
                near = np.inf
                for j in range(m):
                    c = _hull(path[h, j, 0], path[h, j, 1], c1x, c1y, r1, c2x, c2y, r2)
                    if c < near:
                        near = c
                if near < out[i, h]:
                    out[i, h] = near


def _lag_kernel(
    follower: Any,
    bodies: Any,
    vel: Any,
    cmd: Any,
    h: float,
    substeps: int,
    tau: float,
    accel_limit: float,
) -> None:  # pragma: no cover - compiled by numba; the numpy twin is tested against it
    """``substeps`` Euler substeps of ``h`` [s] of every robot's velocity loop, in place: the
    velocities ``vel`` (n, 1 + m, 2) [m/s] towards ``cmd`` (n, 1 + m, 2), the follower (n, 2)
    and the other robots ``bodies[:, 1 : 1 + m]`` [m] moved at each substep. The operations of
    :func:`swarm.sim.dynamics.velocity_loop_step` in its order, so both give the same bits."""
    n, r = vel.shape[0], vel.shape[1]
    gain0 = h / tau
    for _ in range(substeps):
        for i in range(n):
            for k in range(r):
                vx = vel[i, k, 0]
                vy = vel[i, k, 1]
                ex = cmd[i, k, 0] - vx
                ey = cmd[i, k, 1] - vy
                ax = ex / tau
                ay = ey / tau
                norm = math.sqrt(ax * ax + ay * ay)
                scale = accel_limit / norm if norm > accel_limit else 1.0
                gain = scale * gain0
                if gain >= 1.0:
                    vx = cmd[i, k, 0]
                    vy = cmd[i, k, 1]
                else:
                    vx = vx + ex * gain
                    vy = vy + ey * gain
                vel[i, k, 0] = vx
                vel[i, k, 1] = vy
                if k == 0:
                    follower[i, 0] += vx * h
                    follower[i, 1] += vy * h
                else:
                    bodies[i, k, 0] += vx * h
                    bodies[i, k, 1] += vy * h


def _others_kernel(
    bodies: Any,
    m: int,
    offsets: Any,
    leader_vel: Any,
    follower: Any,
    active: Any,
    slot_holder: Any,
    c: Any,
    s: Any,
    walls: Any,
    gains: Any,
    others_yield: bool,
    out: Any,
) -> None:  # pragma: no cover - compiled by numba; the numpy twin is tested against it
    """The other robots' velocity commands into ``out`` (n, m, 2) [m/s], turning the walkers'
    headings (their cosines ``c`` and sines ``s``, (n, m)) back from the walls in place.
    ``walls``: (lo, hx, hy) [m]; ``gains``: (others_gain [1/s], speed [m/s], walk speed [m/s],
    yield radius [m]). :func:`swarm.learn.env.motion.others_command`'s operations in its
    order, so both give the same bits."""
    n = bodies.shape[0]
    lo, hx, hy = walls[0], walls[1], walls[2]
    gain, speed, walk_speed, radius = gains[0], gains[1], gains[2], gains[3]
    for i in range(n):
        for j in range(m):
            px = bodies[i, 1 + j, 0]
            py = bodies[i, 1 + j, 1]
            cj = c[i, j]
            sj = s[i, j]
            if (px <= lo and cj < 0) or (px >= hx and cj > 0):
                cj = -cj
            if (py <= lo and sj < 0) or (py >= hy and sj > 0):
                sj = -sj
            c[i, j] = cj
            s[i, j] = sj
            if not active[i, 1 + j]:
                out[i, j, 0] = 0.0
                out[i, j, 1] = 0.0
                continue
            if slot_holder[i, j]:
                ex = (bodies[i, 0, 0] + offsets[i, j, 0]) - px
                ey = (bodies[i, 0, 1] + offsets[i, j, 1]) - py
                qx = leader_vel[i, 0] + gain * ex
                qy = leader_vel[i, 1] + gain * ey
                f = min(1.0, speed / max(math.hypot(qx, qy), 1e-12))
                qx *= f
                qy *= f
            else:
                qx = walk_speed * cj
                qy = walk_speed * sj
            if others_yield:
                tx = follower[i, 0] - px
                ty = follower[i, 1] - py
                dist = max(math.hypot(tx, ty), 1e-9)
                closing = (qx * tx + qy * ty) / dist
                cut = closing / dist if (dist < radius and closing > 0) else 0.0
                qx = qx - cut * tx
                qy = qy - cut * ty
            out[i, j, 0] = qx
            out[i, j, 1] = qy


def _walk_kernel(
    bodies: Any,
    first: int,
    offset: Any,
    radii: Any,
    active: Any,
    c: Any,
    s: Any,
    lo: Any,
    hi: Any,
    radius: float,
    gap: float,
    turn_at_cylinders: bool,
) -> None:  # pragma: no cover - compiled by numba; the numpy twin is tested against it
    """Turn the leaders' drawn headings (cosines ``c``, sines ``s``, (n,)) back in place: from
    the cylinders ``bodies[:, first:]`` that the leader or its target point comes within
    ``its radius + radius + gap`` [m] of, heading in (mirrored about the steepest one's normal), and
    from the box ``lo``..``hi`` (n, 2) [m]. :func:`swarm.learn.env.motion.random_walk_leader`'s
    operations in its order, so both give the same bits."""
    n, b = bodies.shape[0], bodies.shape[1]
    for i in range(n):
        ci = c[i]
        si = s[i]
        px = bodies[i, 0, 0]
        py = bodies[i, 0, 1]
        if turn_at_cylinders and b > first:
            best = np.inf
            wx = 0.0
            wy = 0.0
            for p in range(2):
                qx = px + offset[i, 0] if p == 1 else px
                qy = py + offset[i, 1] if p == 1 else py
                for j in range(first, b):
                    dx = qx - bodies[i, j, 0]
                    dy = qy - bodies[i, j, 1]
                    dist = max(math.hypot(dx, dy), 1e-9)
                    nx = dx / dist
                    ny = dy / dist
                    dot = ci * nx + si * ny
                    hit = active[i, j] and dist < radii[i, j] + radius + gap and dot < 0
                    score = dot if hit else 0.0
                    if score < best:
                        best = score
                        wx = nx
                        wy = ny
            ci = ci - 2.0 * best * wx
            si = si - 2.0 * best * wy
        if (px <= lo[i, 0] and ci < 0) or (px >= hi[i, 0] and ci > 0):
            ci = -ci
        if (py <= lo[i, 1] and si < 0) or (py >= hi[i, 1] and si > 0):
            si = -si
        c[i] = ci
        s[i] = si


def _observe_kernel(
    rel: Any,
    present: Any,
    radii: Any,
    offset: Any,
    ref_velocity: Any,
    extended: bool,
    far: float,
    position_scale: float,
    velocity_scale: float,
    mask: Any,
    raw: Any,
    obs: Any,
) -> None:  # pragma: no cover - compiled by numba; the numpy twin is tested against it
    """Raw states ``raw`` (n, 8 | 10) [m, m/s] and ``unit``-encoded observations ``obs`` (n, d)
    float32, the shield's ``mask`` (n, 8) appended where it has columns:
    :func:`swarm.policy.features.raw_features` then :func:`~swarm.policy.features.encode`
    and :func:`~swarm.policy.shield.with_mask`, their operations in their order, so both give
    the same bits."""
    n, b = present.shape
    n_vec = 4
    for i in range(n):
        first = 0
        second = 0
        best = np.inf
        for k in range(b):
            sd = math.hypot(rel[i, k, 0], rel[i, k, 1]) - radii[i, k] if present[i, k] else np.inf
            if sd < best:
                best = sd
                first = k
        ok1 = present[i, first]
        ok2 = False
        if b >= 2:
            best = np.inf
            for k in range(b):
                if k == first:
                    sd = np.inf
                elif present[i, k]:
                    sd = math.hypot(rel[i, k, 0], rel[i, k, 1]) - radii[i, k]
                else:
                    sd = np.inf
                if sd < best:
                    best = sd
                    second = k
            ok2 = present[i, second] and second != first
        rx = rel[i, 0, 0]
        ry = rel[i, 0, 1]
        tx = rx + offset[i, 0]
        ty = ry + offset[i, 1]
        norm = math.hypot(tx, ty)
        if norm < 1e-9:
            hx = -far
            hy = 0.0
        else:
            hx = -far * tx / norm
            hy = -far * ty / norm
        raw[i, 0] = rx
        raw[i, 1] = ry
        raw[i, 2] = tx
        raw[i, 3] = ty
        raw[i, 4] = rel[i, first, 0] if ok1 else hx
        raw[i, 5] = rel[i, first, 1] if ok1 else hy
        raw[i, 6] = rel[i, second, 0] if ok2 else hx
        raw[i, 7] = rel[i, second, 1] if ok2 else hy
        if extended:
            raw[i, 8] = ref_velocity[i, 0]
            raw[i, 9] = ref_velocity[i, 1]
        for q in range(n_vec):
            px = raw[i, 2 * q]
            py = raw[i, 2 * q + 1]
            dist = math.hypot(px, py)
            if dist < 1e-12:
                obs[i, 3 * q] = 1.0
                obs[i, 3 * q + 1] = 0.0
            else:
                obs[i, 3 * q] = px / dist
                obs[i, 3 * q + 1] = py / dist
            obs[i, 3 * q + 2] = min(dist, position_scale) / position_scale
        col = 3 * n_vec
        if extended:
            for q in range(2):
                obs[i, col + q] = min(max(raw[i, 8 + q] / velocity_scale, -1.0), 1.0)
            col += 2
        for a in range(mask.shape[1]):
            obs[i, col + a] = 1.0 if mask[i, a] else 0.0


def compile_kernel(fn: Any) -> Any:
    """``fn`` compiled by numba (cached on disk), or None without numba or with ``SWARM_JIT=0``
    (the caller then runs its numpy code)."""
    return _numba.njit(cache=True, nogil=True)(fn) if _numba is not None else None


_compile = compile_kernel


_reach = _compile(_reach_kernel)
_kernel = _compile(_clearance_kernel)
_path = _compile(_path_kernel)
_walls = _compile(_wall_kernel)
_hull = _compile(_hull_distance)
_pair = _compile(_pair_kernel)
_gaps = _compile(_gap_kernel)
_lag = _compile(_lag_kernel)
_others = _compile(_others_kernel)
_walk = _compile(_walk_kernel)
_observe = _compile(_observe_kernel)


def observe_unit(
    rel: FloatArray,
    present: BoolArray,
    radii: FloatArray,
    offset: FloatArray,
    ref_velocity: FloatArray,
    kind: str,
    mask: BoolArray | None,
) -> tuple[FloatArray, NDArray[np.float32]] | None:
    """``(raw states, observations)`` of n followers under the ``unit`` encoding:
    :func:`swarm.policy.features.raw_features` (``kind`` paper or extended) then
    :func:`~swarm.policy.features.encode` and, with a shield ``mask`` (n, 8),
    :func:`~swarm.policy.shield.with_mask`. None where numba is not in use (the caller takes
    the numpy path)."""
    if _observe is None:
        return None
    n = present.shape[0]
    extended = kind == "extended"
    raw = np.empty((n, state_size(kind)))
    mk = np.zeros((n, 0), dtype=np.bool_) if mask is None else np.ascontiguousarray(mask)
    obs = np.empty((n, encoded_size(kind, "unit") + mk.shape[1]), dtype=np.float32)
    _observe(
        np.ascontiguousarray(rel, dtype=np.float64),
        np.ascontiguousarray(present, dtype=np.bool_),
        np.ascontiguousarray(radii, dtype=np.float64),
        np.ascontiguousarray(offset, dtype=np.float64),
        np.ascontiguousarray(ref_velocity, dtype=np.float64),
        extended,
        DEFAULT_FAR,
        POSITION_SCALE_M,
        VELOCITY_SCALE_MPS,
        mk,
        raw,
        obs,
    )
    return raw, obs


def turn_leaders(
    bodies: FloatArray,
    first_cylinder: int,
    offset: FloatArray,
    radii: FloatArray,
    active: BoolArray,
    c: FloatArray,
    s: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    *,
    radius: float,
    gap: float,
    turn_at_cylinders: bool,
) -> bool:
    """The leaders' random-walk turns of :func:`swarm.learn.env.motion.random_walk_leader` on
    its drawn headings' cosines ``c`` and sines ``s`` (n,), in place. False, changing
    nothing, where numba is not in use (the caller takes the numpy path)."""
    if _walk is None:
        return False
    _walk(
        bodies,
        first_cylinder,
        offset,
        radii,
        active,
        c,
        s,
        lo,
        hi,
        radius,
        gap,
        turn_at_cylinders,
    )
    return True


def others_commands(
    bodies: FloatArray,
    m: int,
    offsets: FloatArray,
    leader_vel: FloatArray,
    follower: FloatArray,
    active: BoolArray,
    slot_holder: BoolArray,
    c: FloatArray,
    s: FloatArray,
    *,
    walls: tuple[float, float, float],
    gain: float,
    speed: float,
    walk_speed: float,
    yield_radius: float | None,
) -> FloatArray | None:
    """The other robots' commands (n, m, 2) [m/s] of
    :func:`swarm.learn.env.motion.others_command` from its drawn headings' cosines ``c`` and
    sines ``s`` (n, m), which are turned back from the walls in place; ``yield_radius`` None:
    no yielding. None where numba is not in use (the caller takes the numpy path)."""
    if _others is None:
        return None
    out = np.empty((bodies.shape[0], m, 2))
    _others(
        bodies,
        m,
        offsets,
        leader_vel,
        follower,
        active,
        slot_holder,
        c,
        s,
        np.array(walls, dtype=np.float64),
        np.array([gain, speed, walk_speed, yield_radius or 0.0], dtype=np.float64),
        yield_radius is not None,
        out,
    )
    return out


def move_lagged(
    follower: FloatArray,
    bodies: FloatArray,
    vel: FloatArray,
    cmd: FloatArray,
    *,
    dt: float,
    substeps: int,
    tau: float,
    accel_limit: float,
) -> bool:
    """Move the follower (n, 2) and the other robots ``bodies[:, 1 : 1 + m]`` [m] by one control
    step ``dt`` [s] through their velocity loops, in place: ``vel`` (n, 1 + m, 2) [m/s] follows
    ``cmd`` (n, 1 + m, 2) [m/s] in ``substeps`` Euler substeps (time constant ``tau`` [s],
    acceleration bounded by ``accel_limit`` [m/s^2]). Returns False, changing nothing, where
    numba is not in use (the caller takes the numpy path); every array must be C-contiguous
    float64."""
    if _lag is None:
        return False
    _lag(follower, bodies, vel, cmd, dt / substeps, substeps, tau, accel_limit)
    return True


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
    """:func:`swarm.policy.shield.shield_masks`, compiled: safe headings of n followers, (n, 8)
    bool. Arguments, units and frames as there, closed gaps (``params.gaps``) included."""
    if _kernel is None:  # no numba: every kernel is None
        return numpy_shield.shield_masks(
            rel,
            radii,
            present,
            static,
            reference_velocity,
            own_velocity,
            dt=dt,
            speed=speed,
            safety_distance=safety_distance,
            robot_radius=robot_radius,
            params=params,
            walls=walls,
            target=target,
        )
    p = params if params is not None else ShieldParams()
    r = np.ascontiguousarray(rel, dtype=np.float64)
    n = r.shape[0]
    vis = np.ascontiguousarray(present, dtype=np.bool_)
    safe_d = np.ascontiguousarray(
        safe_distances(radii, static, safety_distance, robot_radius), dtype=np.float64
    )
    vref = np.ascontiguousarray(reference_velocity, dtype=np.float64).reshape(n, 2)
    v0 = np.ascontiguousarray(own_velocity, dtype=np.float64).reshape(n, 2)
    m = p.lookahead_steps * p.substeps
    t = dt / p.substeps * np.arange(1, m + 1)
    g = 1.0 - np.exp(-t / p.tau)
    headings = np.ascontiguousarray(HEADINGS * speed, dtype=np.float64)
    clearance = np.empty((n, N_ACTIONS))
    _kernel(r, vis, safe_d, vref, v0, t, g, p.tau, headings, clearance)
    wall_safe = numpy_shield.wall_safe_distance(safety_distance, robot_radius)
    wv = (  # the walls the shield predicts, (n, W, 2); W = 0 for none
        np.ascontiguousarray(walls, dtype=np.float64).reshape(n, -1, 2)
        if walls is not None and p.walls
        else np.zeros((n, 0, 2))
    )
    if wv.shape[1]:
        _walls(wv, v0, t, g, p.tau, headings, wall_safe, clearance)
    if p.gaps > 0.0:
        if target is None:
            raise ValueError("a shield that closes gaps needs the followers' targets")
        cyl = vis & np.asarray(static, dtype=np.bool_).reshape(vis.shape)
        tgt = np.ascontiguousarray(target, dtype=np.float64).reshape(n, 2)
        _gaps(r, safe_d, cyl, tgt, v0, wv, p.gaps, wall_safe, t, g, p.tau, headings, clearance)
    return numpy_shield.mask_of_clearance(clearance)
