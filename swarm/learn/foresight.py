"""How soon a robot that knew the leader's future could reach its target: the reach suite's
foresight bound.

The leader's random walk does not depend on what the follower does, so an episode's target
path is fixed by the suite's seed. A robot starting at rest covers at most
:func:`travel_m` of path by each step (full speed from the first step, through the velocity
loop's time constant, as on a straight line: turning only costs it more). Where even the
shortest path to the target's position at every step is longer than that, no policy can end
the episode in time, whatever it senses or knows.

Two versions of "the shortest path":

- :func:`straight_steps`: straight through every body (cheap, for every episode at once);
- :class:`ForesightGrid`: inside the walls, round the static cylinders and, given their paths,
  out of the way of the leader and the other robots, waiting where it must. The collision rule
  is the env's: the robot's centre stays a robot radius from the walls and a body's radius
  plus a robot radius from its centre.

The grid's answer is optimistic, never pessimistic, so it stays a bound: shortest paths run
over :data:`CELL_M` cells joined in 48 directions (a path at most 0.75 % longer than the
continuous one, divided back out), cylinders and walls shrink by a cell, and the start and the
tolerance disk each grow by half a cell's diagonal. Together the robot is given at most 0.75 %
of its path and 7 mm more (two control steps of free travel; more steps where it chases a
target that runs away), never less. Round the moving robots the search runs in time (a
Dijkstra of arrival times, compiled with numba; without numba the robots are left out): each
robot holds the cells within its collision distance less a cell and less its largest step,
the searching robot may wait anywhere (even where a robot passes over it) and has no velocity
loop there, so this part too only ever errs in its favour; a step counts as reached where both
parts reach it.
"""

from __future__ import annotations

import heapq
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm.learn.env.jit import compile_kernel
from swarm.robot import RobotSpec

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

CELL_M = 0.005
"""Side of the grid's square cells [m]."""

_REACH = 4
"""The grid's moves join a cell to every cell up to this many cells away along x and y [-]."""

_OFFSETS = tuple(
    (i, j)
    for i in range(0, _REACH + 1)
    for j in range(-_REACH, _REACH + 1)
    if (i > 0 or j > 0) and math.gcd(i, abs(j)) == 1
)
"""Half of the grid's 48 moves (the other half reverses them): every (i, j) with |i|, |j| <= 4
and no common factor."""

_RATIO = 1.0 / math.cos(math.atan2(1.0, _REACH) / 2.0)
"""Largest ratio of a grid path over these moves to the straight segment it follows: the
widest angle between two neighbouring moves is atan(1/4) = 14.0 deg, so 1.0075 [-]."""


def travel_m(robot: RobotSpec, steps: int) -> FloatArray:
    """Most path [m] a robot starting at rest covers by each step 0..steps, (steps + 1,):
    ``speed (t - tau (1 - exp(-t / tau)))``, full speed through its velocity loop."""
    t = robot.dt * np.arange(steps + 1)
    tau = robot.velocity_tau
    out: FloatArray = robot.speed * (t - tau * (1.0 - np.exp(-t / tau)))
    return out


def straight_steps(
    robot: RobotSpec, origin: FloatArray, targets: FloatArray, tolerance: float
) -> IntArray:
    """Per episode, the first step at which a robot from ``origin`` (n, 2) [m], heading
    straight through every body, could be within ``tolerance`` [m] of the target path
    ``targets`` (steps + 1, n, 2) [m] (``targets[k]``: after ``k`` steps); -1 where at no step."""
    travel = travel_m(robot, len(targets) - 1)
    gap = np.hypot(*(targets - origin[None]).transpose(2, 0, 1)) - tolerance
    ok = gap <= travel[:, None]
    out: IntArray = np.where(ok.any(axis=0), np.argmax(ok, axis=0), -1).astype(np.int64)
    return out


def _arrival_kernel(
    free: Any,
    ny: int,
    di: Any,
    dj: Any,
    move_s: Any,
    source: int,
    start_s: float,
    column: Any,
    blocked: Any,
    dt: float,
    horizon_s: float,
    out: Any,
) -> None:  # pragma: no cover - compiled by numba; tested through ForesightGrid.arrivals
    """Earliest arrival times [s] at every cell into ``out`` (cells,), from ``source`` at
    ``start_s``: Dijkstra over the moves ``(di, dj)`` (each way) of ``move_s`` [s], into cells
    ``free`` (cells,) that are not ``blocked`` (steps + 1, touched) at the step of arrival
    (``column`` (cells,): a cell's column of ``blocked``, -1 for a cell no robot comes near);
    a robot may wait anywhere, so a blocked cell is entered at the first step it is free."""
    out[:] = np.inf
    out[source] = start_s
    steps = blocked.shape[0] - 1
    nx = len(free) // ny
    heap = [(start_s, source)]
    while heap:
        t, c = heapq.heappop(heap)
        if t > out[c] or t > horizon_s:
            continue
        ix, iy = c // ny, c % ny
        for m in range(len(di)):
            for sign in (1, -1):
                jx, jy = ix + sign * di[m], iy + sign * dj[m]
                if jx < 0 or jx >= nx or jy < 0 or jy >= ny:
                    continue
                d = jx * ny + jy
                if not free[d]:
                    continue
                arrive = t + move_s[m]
                col = column[d]
                if col >= 0:
                    k = max(int(arrive / dt), 0)
                    while k <= steps and blocked[k, col]:
                        k += 1
                    if k > steps:
                        continue
                    arrive = max(arrive, k * dt)
                if arrive < out[d]:
                    out[d] = arrive
                    heapq.heappush(heap, (arrive, d))


_arrivals = compile_kernel(_arrival_kernel)

ROBOTS_IN_BOUND = _arrivals is not None
"""Whether :meth:`ForesightGrid.earliest_step` keeps out of the moving robots' way: the search
in time is compiled with numba, and without it (or with ``SWARM_JIT=0``) they are left out."""


class ForesightGrid:
    """Shortest paths inside an arena's walls round static cylinders (and moving robots), on
    a grid of :data:`CELL_M` cells, for robots of ``robot``'s radius in a ``width`` x
    ``height`` arena [m] (world frame: x along the width, y along the height, the origin at a
    corner).

    The grid's moves are built once (4.5 M of them, 40 MB, for the suite's 2.5 x 2 m arena);
    every query blocks the cells of its cylinders and runs Dijkstra from its start (scipy's),
    and with the moving robots' paths a second Dijkstra in time (:meth:`arrivals`).
    """

    def __init__(self, width: float, height: float, robot: RobotSpec, cell: float = CELL_M):
        if not (width > 0 and height > 0 and cell > 0):
            raise ValueError("ForesightGrid needs a positive arena and cell size")
        self.robot, self.cell = robot, cell
        self.nx, self.ny = math.ceil(width / cell), math.ceil(height / cell)
        self.x = (np.arange(self.nx) + 0.5) * cell
        self.y = (np.arange(self.ny) + 0.5) * cell
        r = robot.radius
        inside = np.outer(
            (self.x >= r - cell) & (self.x <= width - r + cell),
            (self.y >= r - cell) & (self.y <= height - r + cell),
        )
        self._inside = inside
        index = np.arange(self.nx * self.ny).reshape(self.nx, self.ny)
        heads, tails, moves = [], [], []
        for move, (di, dj) in enumerate(_OFFSETS):
            a = index[: self.nx - di, max(0, -dj) : self.ny - max(0, dj)]
            b = index[di:, max(0, dj) : self.ny - max(0, -dj) or None]
            keep = inside.ravel()[a.ravel()] & inside.ravel()[b.ravel()]
            heads.append(a.ravel()[keep])
            tails.append(b.ravel()[keep])
            moves.append(np.full(int(keep.sum()), move, dtype=np.uint8))
        self._heads = np.concatenate(heads).astype(np.int32)
        self._tails = np.concatenate(tails).astype(np.int32)
        self._moves = np.concatenate(moves)
        offsets = np.array(_OFFSETS, dtype=np.int64)
        self._di, self._dj = offsets[:, 0].copy(), offsets[:, 1].copy()
        self._move_m = cell * np.hypot(self._di, self._dj)

    def cell_of(self, point: FloatArray) -> tuple[int, int]:
        """Grid indices (ix, iy) of the cell holding ``point`` (2,) [m], clipped to the grid."""
        ix = min(max(int(point[0] / self.cell), 0), self.nx - 1)
        iy = min(max(int(point[1] / self.cell), 0), self.ny - 1)
        return ix, iy

    def free_cells(self, centres: FloatArray, radii: FloatArray) -> NDArray[np.bool_]:
        """(nx, ny) cells whose centre a robot's centre may hold: inside the walls and outside
        every cylinder of ``centres`` (k, 2) [m] and ``radii`` (k,) [m], each shrunk by a cell."""
        free = self._inside.copy()
        for (cx, cy), rc in zip(centres, radii, strict=True):
            reach = rc + self.robot.radius - self.cell
            dx = (self.x - cx) ** 2
            dy = (self.y - cy) ** 2
            free &= dx[:, None] + dy[None, :] >= reach**2
        return free

    def distances(
        self, origin: FloatArray, cells: NDArray[np.bool_], limit: float = np.inf
    ) -> FloatArray:
        """(nx, ny) lower bounds [m] of the shortest path from ``origin`` (2,) [m] to each cell's
        centre through the ``cells`` (nx, ny) a robot may hold (:meth:`free_cells`); ``inf``
        beyond ``limit`` [m] of grid path or where no path is."""
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import dijkstra

        free = cells.ravel()
        keep = free[self._heads] & free[self._tails]
        n = self.nx * self.ny
        graph = coo_matrix(
            (self._move_m[self._moves[keep]], (self._heads[keep], self._tails[keep])),
            shape=(n, n),
        ).tocsr()
        ix, iy = self.cell_of(origin)
        grid = dijkstra(graph, directed=False, indices=ix * self.ny + iy, limit=limit)
        # The start cell's centre lies within half a diagonal of the origin.
        out: FloatArray = np.maximum(grid / _RATIO - self.cell * math.sqrt(0.5), 0.0)
        return out.reshape(self.nx, self.ny)

    def blocked_steps(
        self, robots: FloatArray, radii: FloatArray
    ) -> tuple[NDArray[np.int32], NDArray[np.bool_]]:
        """Which cells the moving robots ``robots`` (steps + 1, m, 2) [m] (their positions
        after each step), of radii ``radii`` (m,) [m], hold at each step: ``(column (cells,),
        blocked (steps + 1, touched))``, ``column`` a cell's column of ``blocked`` (-1 for a
        cell no robot comes near). A cell is held where its centre lies closer to a robot than
        the collision distance less a cell and less the most that robot moves in a step, so
        that it is held throughout the step; no cell is held at the last step."""
        steps1, m = robots.shape[:2]
        moved = np.hypot(*np.diff(robots, axis=0).transpose(2, 0, 1)) if steps1 > 1 else None
        step_m = moved.max(axis=0) if moved is not None else np.zeros(m)
        reach = radii + self.robot.radius - self.cell - step_m  # (m,)
        k = max(math.ceil(float(reach.max(initial=0.0)) / self.cell), 0)
        ii, jj = (a.ravel() for a in np.mgrid[-k : k + 1, -k : k + 1])
        ix = np.floor(robots[..., 0] / self.cell).astype(np.int64)[..., None] + ii  # (S, m, K)
        iy = np.floor(robots[..., 1] / self.cell).astype(np.int64)[..., None] + jj
        inside = (ix >= 0) & (ix < self.nx) & (iy >= 0) & (iy < self.ny)
        dx = (ix + 0.5) * self.cell - robots[..., 0, None]
        dy = (iy + 0.5) * self.cell - robots[..., 1, None]
        held = inside & (dx**2 + dy**2 < np.maximum(reach, 0.0)[None, :, None] ** 2)
        held[-1] = False
        step = np.broadcast_to(np.arange(steps1)[:, None, None], held.shape)[held]
        cells = (ix * self.ny + iy)[held]
        touched, col = np.unique(cells, return_inverse=True)
        column = np.full(self.nx * self.ny, -1, dtype=np.int32)
        column[touched] = np.arange(len(touched), dtype=np.int32)
        blocked = np.zeros((steps1, max(len(touched), 1)), dtype=bool)
        blocked[step, col] = True
        return column, blocked

    def arrivals(
        self,
        origin: FloatArray,
        cells: NDArray[np.bool_],
        robots: FloatArray,
        robot_radii: FloatArray,
    ) -> FloatArray | None:
        """(nx, ny) lower bounds [s] of the earliest time at which a robot from ``origin`` (2,)
        [m] at full speed (no velocity loop) could be at each cell's centre, through the
        ``cells`` (nx, ny) it may hold (:meth:`free_cells`) and out of the way of the moving
        robots ``robots`` (steps + 1, m, 2), ``robot_radii`` (m,) [m] (:meth:`blocked_steps`),
        waiting where it must; ``inf`` where not within the steps. None without numba (the
        search is compiled)."""
        if _arrivals is None:
            return None
        column, blocked = self.blocked_steps(robots, robot_radii)
        speed, dt = self.robot.speed, self.robot.dt
        out = np.empty(self.nx * self.ny)
        ix, iy = self.cell_of(origin)
        _arrivals(
            cells.ravel(),
            self.ny,
            self._di,
            self._dj,
            self._move_m / (_RATIO * speed),
            ix * self.ny + iy,
            -self.cell * math.sqrt(0.5) / speed,  # the start cell's centre, half a diagonal off
            column,
            blocked,
            dt,
            (len(robots) - 1) * dt,
            out,
        )
        return out.reshape(self.nx, self.ny)

    def earliest_step(
        self,
        origin: FloatArray,
        centres: FloatArray,
        radii: FloatArray,
        targets: FloatArray,
        tolerance: float,
        robots: FloatArray | None = None,
        robot_radii: FloatArray | None = None,
    ) -> int:
        """The first step at which a robot from ``origin`` (2,) [m], going round the cylinders
        ``centres`` (k, 2), ``radii`` (k,) [m] inside the walls, could be within ``tolerance``
        [m] of the target path ``targets`` (steps + 1, 2) [m]; -1 where at no step. With
        ``robots`` (steps + 1, m, 2) [m] and ``robot_radii`` (m,) [m] it must also keep out of
        their way (:meth:`arrivals`; left out without numba)."""
        travel = travel_m(self.robot, len(targets) - 1)
        free = self.free_cells(centres, radii)
        field = self.distances(origin, free, limit=_RATIO * (travel[-1] + tolerance))
        cells = np.array([self.cell_of(p) for p in targets])
        ok = self._near(field, tolerance)[cells[:, 0], cells[:, 1]] <= travel
        if robots is not None and robot_radii is not None and len(robot_radii) and ok.any():
            times = self.arrivals(origin, free, robots, robot_radii)
            if times is not None:
                due = self.robot.dt * np.arange(len(targets))
                ok &= self._near(times, tolerance)[cells[:, 0], cells[:, 1]] <= due
        return int(np.argmax(ok)) if ok.any() else -1

    def _near(self, field: FloatArray, tolerance: float) -> FloatArray:
        """Per cell, the least of ``field`` (nx, ny) over the cells whose centres lie within
        ``tolerance`` [m] of some point of it: every such centre lies within tolerance + half a
        diagonal of the cell's own."""
        from scipy.ndimage import minimum_filter

        span = (tolerance + self.cell * math.sqrt(0.5)) / self.cell
        k = math.floor(span)
        ii, jj = np.mgrid[-k : k + 1, -k : k + 1]
        footprint = ii**2 + jj**2 <= span**2
        out: FloatArray = minimum_filter(field, footprint=footprint, mode="constant", cval=np.inf)
        return out
