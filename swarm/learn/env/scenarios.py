"""Episode starts of a :class:`~swarm.learn.env.FormationEnv`: offsets, spawns, cylinders.

World frame [m, m/s]. :class:`ScenarioSampler` draws ``count`` new episodes at once from the
env's episode-start stream (see :mod:`swarm.learn.env` for the scenarios): the formation
offsets (a built-in shape's slots or uniform ones), the leader and its path, then for reaching
the follower ``reach_distance`` from its target, the cylinders and the other robots anywhere
free, for keeping the follower at its target and the others at their slots. The draws come in
a fixed order, so a seed fixes every episode start.
"""

from __future__ import annotations

import math

import numpy as np

from swarm.formations import BUILTIN, builtin
from swarm.learn.env.config import (
    OUTSIDE,
    PATH_KINDS,
    POLYLINE,
    SPAWN_GAP,
    SPAWN_TRIES,
    WALK,
    BoolArray,
    EnvConfig,
    FloatArray,
    IntArray,
)
from swarm.learn.env.motion import LeaderPaths
from swarm.learn.env.state import WorldState


def formation_table(cfg: EnvConfig) -> tuple[FloatArray, int]:
    """Built-in formation slots: (1 + n_others, Q, 1 + n_others, 2) [m] and Q.

    Entry ``[n - 1, q, :n]`` holds the n slots of shape/spacing number q for n followers; the rest
    is NaN.
    """
    size = 1 + cfg.n_others
    combos = [(name, s) for name in BUILTIN for s in cfg.formation_spacings]
    table = np.full((size, len(combos), size, 2), np.nan)
    for n in range(1, size + 1):
        for q, (name, s) in enumerate(combos):
            table[n - 1, q, :n] = np.array(builtin(name, n, spacing=s).offsets)
    return table, len(combos)


def clear(
    cand: FloatArray, pts: FloatArray, radii: FloatArray, active: BoolArray, extra: float
) -> BoolArray:
    """Per row: candidate (k, 2) farther than ``radii + extra`` from every active point of
    ``pts`` (k, j, 2) [m]."""
    if pts.shape[1] == 0:
        return np.ones(len(cand), dtype=bool)
    d = np.hypot(pts[..., 0] - cand[:, None, 0], pts[..., 1] - cand[:, None, 1])
    ok: BoolArray = np.all((d > radii + extra) | ~active, axis=1)
    return ok


class ScenarioSampler:
    """Draws episode starts for one :class:`EnvConfig` (the leader's paths from ``paths``)."""

    def __init__(self, cfg: EnvConfig, paths: LeaderPaths) -> None:
        self.cfg = cfg
        self.paths = paths
        self._table, self._n_combos = formation_table(cfg)
        self._m = cfg.n_others
        self._k = cfg.n_obstacles
        self._b = 1 + self._m + self._k

    def draw(self, rng: np.random.Generator, count: int) -> WorldState:
        """``count`` new episodes, drawn from ``rng`` (the env's episode-start stream)."""
        cfg, m = self.cfg, self._m
        w, hgt, r = cfg.arena_width, cfg.arena_height, cfg.robot.radius
        arena = np.array([w, hgt])
        offset, slots, has_slot, n_others = self._draw_offsets(rng, count)
        margin = cfg.wall_margin
        lo = margin + np.maximum(0.0, -offset)
        hi = np.maximum(arena - margin - np.maximum(0.0, offset), lo)
        leader = lo + rng.random((count, 2)) * (hi - lo)
        heading = rng.uniform(-math.pi, math.pi, size=count)
        lvel = cfg.leader_speed * np.stack([np.cos(heading), np.sin(heading)], axis=1)
        kind = np.full(count, WALK, dtype=np.int64)
        center = np.zeros((count, 2))
        size = np.ones(count)
        direction = np.ones(count)
        s = np.zeros(count)
        if cfg.task == "keep":
            kinds = np.array([PATH_KINDS.index(p) for p in cfg.keep_paths])
            kind = kinds[rng.integers(0, len(kinds), size=count)]
            room = (arena - 2.0 * margin - np.abs(offset)) / 2.0
            size = np.minimum(rng.uniform(*cfg.keep_size, size=count), room.min(axis=1))
            size = np.maximum(size, 1e-3)
            clo = lo + size[:, None]
            chi = np.maximum(hi - size[:, None], clo)
            center = clo + rng.random((count, 2)) * (chi - clo)
            direction = np.where(rng.random(count) < 0.5, -1.0, 1.0)
            s = np.where(
                kind == 0,
                rng.uniform(0.0, 2.0 * math.pi, size=count),
                rng.uniform(0.0, 8.0, size=count) * size,
            )
            poly = kind == POLYLINE  # the given polyline: its own place, in its own direction
            s = np.where(poly, rng.uniform(0.0, self.paths.polyline_length, size=count), s)
            direction = np.where(poly, 1.0, direction)
            if poly.any():
                rows = np.flatnonzero(poly)
                drawn = self._fit_offsets(
                    rng, offset[rows], slots[rows], has_slot[rows], n_others[rows]
                )
                offset[rows], slots[rows], has_slot[rows], n_others[rows] = drawn
        bodies = np.full((count, self._b, 2), OUTSIDE)
        radii = np.full((count, self._b), r)
        active = np.zeros((count, self._b), dtype=bool)
        active[:, 0] = True
        target = leader + offset

        if cfg.task == "reach":
            bodies[:, 0] = leader
            follower = self._place_follower(rng, target, leader)
            vel_f = np.zeros((count, 2))
            self._place_obstacles(rng, bodies, radii, active, follower, target)
            others_slot = self._place_others(
                rng, bodies, radii, active, follower, target, slots, has_slot, n_others
            )
        else:
            # Kinematic start on the path (random-walk rows keep the drawn leader).
            ppos, pvel = self.paths.state(kind, center, size, direction, s)
            walk = (kind == WALK)[:, None]
            leader = np.where(walk, leader, ppos)
            lvel = np.where(walk, lvel, pvel)
            bodies[:, 0] = leader
            target = leader + offset
            follower = target.copy()
            vel_f = lvel.copy()
            j = np.arange(m)[None, :]
            present = has_slot & (j < n_others[:, None])
            bodies[:, 1 : 1 + m] = np.where(present[..., None], leader[:, None, :] + slots, OUTSIDE)
            active[:, 1 : 1 + m] = present
            others_slot = present
        vel = np.zeros((count, 1 + m, 2))
        vel[:, 0] = vel_f
        if cfg.task == "keep":
            vel[:, 1:] = np.where(others_slot[..., None], lvel[:, None, :], 0.0)
        static = np.zeros(active.shape, dtype=bool)
        static[:, 1 + m :] = True  # the cylinders
        return WorldState(
            bodies=bodies,
            radii=radii,
            active=active,
            static=static,
            follower=follower,
            vel=vel,
            offset=offset,
            leader_vel=lvel,
            leader_heading=np.arctan2(lvel[:, 1], lvel[:, 0]),
            leader_lo=lo,
            leader_hi=hi,
            path_kind=kind,
            path_center=center,
            path_size=size,
            path_dir=direction,
            path_s=s,
            others_slot=others_slot,
            others_offset=slots,
            others_heading=rng.uniform(-math.pi, math.pi, size=(count, m)),
        )

    def _draw_offsets(
        self, rng: np.random.Generator, count: int
    ) -> tuple[FloatArray, FloatArray, BoolArray, IntArray]:
        """Offsets of ``count`` new episodes: follower (count, 2), others' slots
        (count, n_others, 2), whether each other robot has a slot, number of other robots."""
        cfg, m = self.cfg, self._m
        n_others = rng.integers(0, m + 1, size=count)
        offset = np.zeros((count, 2))
        slots = np.zeros((count, m, 2))
        has_slot = np.zeros((count, m), dtype=bool)
        use_table = rng.random(count) < cfg.formation_offset_prob
        # Built-in formations of 1 + n_others followers, slots shuffled.
        rows = np.flatnonzero(use_table)
        if len(rows):
            q = rng.integers(0, self._n_combos, size=len(rows))
            table = self._table[n_others[rows], q]  # (r, 1 + m, 2)
            keys = rng.random(table.shape[:2])
            keys[np.isnan(table[..., 0])] = np.inf
            perm = np.argsort(keys, axis=1)
            shuffled = np.take_along_axis(table, perm[..., None], axis=1)
            offset[rows] = shuffled[:, 0]
            slots[rows] = shuffled[:, 1:]
            has_slot[rows] = np.arange(m)[None, :] < n_others[rows, None]
        # Uniform offsets, slots at least min_slot_gap apart.
        rows = np.flatnonzero(~use_table)
        if len(rows):
            offset[rows] = self._uniform_offsets(rng, len(rows))
            for j in range(m):
                want = rows[j < n_others[rows]]
                placed = np.zeros(len(want), dtype=bool)
                for _ in range(SPAWN_TRIES):
                    todo = np.flatnonzero(~placed)
                    if not len(todo):
                        break
                    envs = want[todo]
                    cand = self._uniform_offsets(rng, len(envs))
                    ok = np.hypot(*(cand - offset[envs]).T) >= cfg.min_slot_gap
                    for jj in range(j):
                        d = np.hypot(*(cand - slots[envs, jj]).T)
                        ok &= (d >= cfg.min_slot_gap) | ~has_slot[envs, jj]
                    slots[envs[ok], j] = cand[ok]
                    has_slot[envs[ok], j] = True
                    placed[todo[ok]] = True
        return offset, slots, has_slot, n_others

    def _fit_offsets(
        self,
        rng: np.random.Generator,
        offset: FloatArray,
        slots: FloatArray,
        has_slot: BoolArray,
        n_others: IntArray,
    ) -> tuple[FloatArray, FloatArray, BoolArray, IntArray]:
        """Offsets of polyline episodes whose target stays ``wall_margin`` inside the arena
        along the whole given path: infeasible rows are drawn again (up to ``SPAWN_TRIES``
        times), and what still does not fit is moved to the nearest offset that does."""
        cfg = self.cfg
        assert self.paths.polyline is not None, "a polyline episode needs EnvConfig.keep_polyline"
        points = self.paths.polyline.points
        arena = np.array([cfg.arena_width, cfg.arena_height])
        lo = cfg.wall_margin - points.min(axis=0)
        hi = arena - cfg.wall_margin - points.max(axis=0)

        def bad(o: FloatArray) -> BoolArray:
            out: BoolArray = np.any((o < lo) | (o > hi), axis=1)
            return out

        for _ in range(SPAWN_TRIES):
            redo = np.flatnonzero(bad(offset))
            if not len(redo):
                break
            o, sl, hs, no = self._draw_offsets(rng, len(redo))
            offset[redo], slots[redo], has_slot[redo], n_others[redo] = o, sl, hs, no
        offset = np.clip(offset, lo, np.maximum(hi, lo))
        return offset, slots, has_slot, n_others

    def _uniform_offsets(self, rng: np.random.Generator, count: int) -> FloatArray:
        lo, hi = self.cfg.offset_range
        rho = rng.uniform(lo, hi, size=count)
        phi = rng.uniform(-math.pi, math.pi, size=count)
        return rho[:, None] * np.stack([np.cos(phi), np.sin(phi)], axis=1)

    def _place_follower(
        self, rng: np.random.Generator, target: FloatArray, leader: FloatArray
    ) -> FloatArray:
        """Reaching: each follower ``reach_distance`` from its target, inside the arena, clear
        of its leader (count, 2) [m]."""
        cfg = self.cfg
        r = cfg.robot.radius
        edge = r + SPAWN_GAP
        out = target + np.array([cfg.reach_distance[0], 0.0])
        todo = np.arange(len(target))
        for _ in range(4 * SPAWN_TRIES):
            dist = rng.uniform(*cfg.reach_distance, size=len(todo))
            phi = rng.uniform(-math.pi, math.pi, size=len(todo))
            cand = target[todo] + dist[:, None] * np.stack([np.cos(phi), np.sin(phi)], axis=1)
            ok = (
                (cand[:, 0] >= edge)
                & (cand[:, 0] <= cfg.arena_width - edge)
                & (cand[:, 1] >= edge)
                & (cand[:, 1] <= cfg.arena_height - edge)
                & (np.hypot(*(cand - leader[todo]).T) > 2 * r + SPAWN_GAP)
            )
            out[todo[ok]] = cand[ok]
            todo = todo[~ok]
            if not len(todo):
                break
        return out

    def _place_obstacles(
        self,
        rng: np.random.Generator,
        bodies: FloatArray,
        radii: FloatArray,
        active: BoolArray,
        follower: FloatArray,
        target: FloatArray,
    ) -> None:
        """Put 0..n_obstacles cylinders into the rows of ``bodies``/``radii``/``active``."""
        cfg = self.cfg
        k0 = 1 + self._m
        count = len(follower)
        r = cfg.robot.radius
        n_obst = rng.integers(0, self._k + 1, size=count)
        for j in range(self._k):
            col = k0 + j
            want = np.flatnonzero(j < n_obst)
            rad = rng.uniform(*cfg.obstacle_radius, size=len(want))
            on_path = rng.random(len(want)) < cfg.obstacle_on_path_prob
            todo = np.arange(len(want))
            for attempt in range(SPAWN_TRIES):
                envs = want[todo]
                rr = rad[todo]
                cand = rng.random((len(envs), 2)) * np.array([cfg.arena_width, cfg.arena_height])
                path = on_path[todo] & (attempt < SPAWN_TRIES // 2)
                if path.any():
                    f, t = follower[envs[path]], target[envs[path]]
                    along = rng.uniform(0.25, 0.75, size=len(f))[:, None]
                    seg = t - f
                    norm = np.maximum(np.hypot(seg[:, 0], seg[:, 1]), 1e-9)[:, None]
                    side = rng.uniform(-0.5, 0.5, size=len(f))[:, None] * rr[path, None]
                    perp = np.stack([-seg[:, 1], seg[:, 0]], axis=1) / norm
                    cand[path] = f + along * seg + side * perp
                edge = rr + 2 * r
                ok = (
                    (cand[:, 0] >= edge)
                    & (cand[:, 0] <= cfg.arena_width - edge)
                    & (cand[:, 1] >= edge)
                    & (cand[:, 1] <= cfg.arena_height - edge)
                )
                gap = rr + r + 2 * SPAWN_GAP
                for p in (bodies[envs, 0], follower[envs], target[envs]):
                    ok &= np.hypot(*(cand - p).T) > gap
                ok &= clear(
                    cand,
                    bodies[envs, k0:col],
                    radii[envs, k0:col] + rr[:, None],
                    active[envs, k0:col],
                    2 * r + SPAWN_GAP,
                )
                good = envs[ok]
                bodies[good, col] = cand[ok]
                radii[good, col] = rr[ok]
                active[good, col] = True
                todo = todo[~ok]
                if not len(todo):
                    break

    def _place_others(
        self,
        rng: np.random.Generator,
        bodies: FloatArray,
        radii: FloatArray,
        active: BoolArray,
        follower: FloatArray,
        target: FloatArray,
        slots: FloatArray,
        has_slot: BoolArray,
        n_others: IntArray,
    ) -> BoolArray:
        """Put 0..n_others robots anywhere free; return which of them hold a slot."""
        cfg = self.cfg
        count = len(follower)
        r = cfg.robot.radius
        edge = r + SPAWN_GAP
        span = np.array([cfg.arena_width - 2 * edge, cfg.arena_height - 2 * edge])
        for j in range(self._m):
            col = 1 + j
            todo = np.flatnonzero(j < n_others)
            for _ in range(SPAWN_TRIES):
                cand = edge + rng.random((len(todo), 2)) * span
                ok = np.hypot(*(cand - follower[todo]).T) > 2 * r + 2 * SPAWN_GAP
                ok &= np.hypot(*(cand - target[todo]).T) > 2 * r + SPAWN_GAP
                ok &= clear(cand, bodies[todo], radii[todo] + r, active[todo], SPAWN_GAP)
                good = todo[ok]
                bodies[good, col] = cand[ok]
                active[good, col] = True
                todo = todo[~ok]
                if not len(todo):
                    break
        slot_mode: BoolArray = (
            has_slot
            & active[:, 1 : 1 + self._m]
            & (rng.random((count, self._m)) < cfg.others_slot_prob)
        )
        return slot_mode
