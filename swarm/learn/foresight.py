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
- :class:`ForesightGrid`: inside the walls and round the static cylinders (the leader and the
  other robots move and are ignored: a robot that knew their future could time its way past
  them). The collision rule is the env's: the robot's centre stays a robot radius from the
  walls and a cylinder's radius plus a robot radius from its centre.

The grid's answer is optimistic, never pessimistic, so it stays a bound: shortest paths run
over :data:`CELL_M` cells joined in 48 directions (a path at most 0.75 % longer than the
continuous one, divided back out), cylinders and walls shrink by a cell, and the start and the
tolerance disk each grow by half a cell's diagonal. Together the robot is given at most 0.75 %
of its path and 7 mm more (two control steps of free travel; more steps where it chases a
target that runs away), never less.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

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


def segment_clear(a: FloatArray, b: FloatArray, centres: FloatArray, clearance: FloatArray) -> bool:
    """Whether the segment ``a`` -> ``b`` (2,) [m] keeps farther than ``clearance`` (k,) [m] from
    every centre of ``centres`` (k, 2) [m]."""
    if len(centres) == 0:
        return True
    d = b - a
    length2 = float(d @ d)
    s = np.clip(((centres - a) @ d) / length2, 0.0, 1.0) if length2 > 0 else np.zeros(len(centres))
    near = a[None] + s[:, None] * d[None]
    return bool((np.hypot(*(centres - near).T) >= clearance).all())


class ForesightGrid:
    """Shortest paths inside an arena's walls round static cylinders, on a grid of
    :data:`CELL_M` cells, for robots of ``robot``'s radius in a ``width`` x ``height`` arena [m]
    (world frame: x along the width, y along the height, the origin at a corner).

    The grid's moves are built once (4.5 M of them, 40 MB, for the suite's 2.5 x 2 m arena);
    every query blocks the cells of its cylinders and runs Dijkstra from its start.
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
        self._move_m = cell * np.hypot(*np.array(_OFFSETS, dtype=np.float64).T)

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
        self, origin: FloatArray, centres: FloatArray, radii: FloatArray, limit: float = np.inf
    ) -> FloatArray:
        """(nx, ny) lower bounds [m] of the shortest path from ``origin`` (2,) [m] to each cell's
        centre, inside the walls and round the cylinders ``centres`` (k, 2), ``radii`` (k,) [m];
        ``inf`` beyond ``limit`` [m] of grid path or where no path is."""
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import dijkstra

        free = self.free_cells(centres, radii).ravel()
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

    def earliest_step(
        self,
        origin: FloatArray,
        centres: FloatArray,
        radii: FloatArray,
        targets: FloatArray,
        tolerance: float,
    ) -> int:
        """The first step at which a robot from ``origin`` (2,) [m], going round the cylinders
        ``centres`` (k, 2), ``radii`` (k,) [m] inside the walls, could be within ``tolerance``
        [m] of the target path ``targets`` (steps + 1, 2) [m]; -1 where at no step."""
        from scipy.ndimage import minimum_filter

        travel = travel_m(self.robot, len(targets) - 1)
        field = self.distances(origin, centres, radii, limit=_RATIO * (travel[-1] + tolerance))
        # Every cell centre within the tolerance of a point of a target's cell lies within
        # tolerance + half a diagonal of that cell's centre.
        span = (tolerance + self.cell * math.sqrt(0.5)) / self.cell
        k = math.floor(span)
        ii, jj = np.mgrid[-k : k + 1, -k : k + 1]
        footprint = ii**2 + jj**2 <= span**2
        near = minimum_filter(field, footprint=footprint, mode="constant", cval=np.inf)
        cells = np.array([self.cell_of(p) for p in targets])
        ok = near[cells[:, 0], cells[:, 1]] <= travel
        return int(np.argmax(ok)) if ok.any() else -1
