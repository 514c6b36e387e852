"""The true state of the episodes of a :class:`~swarm.learn.env.FormationEnv`, as arrays.

One :class:`WorldState` holds every episode's bodies and motion at once, world frame [m, m/s].
The motion (:mod:`~swarm.learn.env.motion`) evolves it, the episode starts
(:mod:`~swarm.learn.env.scenarios`) fill rows of it, the sensing
(:mod:`~swarm.learn.env.sensing`) reads it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarm.learn.env.config import OUTSIDE, BoolArray, FloatArray, IntArray


@dataclass(eq=False)
class WorldState:
    """True state of ``n`` episodes with ``m`` other robots and ``k`` cylinders each.

    Bodies are every body but the follower, ``B = 1 + m + k`` per episode: 0 the leader,
    1..m the other robots, m+1.. the cylinders; absent ones are parked at ``OUTSIDE`` and not
    ``active``.
    """

    bodies: FloatArray
    """Body positions, (n, B, 2) [m, world frame]."""
    radii: FloatArray
    """Body radii, (n, B) [m]."""
    active: BoolArray
    """Which bodies are present, (n, B)."""
    static: BoolArray
    """Which bodies are cylinders (never move), (n, B)."""
    follower: FloatArray
    """Follower positions, (n, 2) [m, world frame]."""
    vel: FloatArray
    """Robot velocities, (n, 1 + m, 2) [m/s, world frame]: 0 the follower, 1.. the others."""
    offset: FloatArray
    """Formation offsets follower - leader, (n, 2) [m, world frame]."""
    leader_vel: FloatArray
    """Leader velocities, (n, 2) [m/s, world frame]."""
    leader_heading: FloatArray
    """Heading of the leader's random walk, (n,) [rad]."""
    leader_lo: FloatArray
    """Lower corner of the box the leader's random walk turns back at, (n, 2) [m]."""
    leader_hi: FloatArray
    """Upper corner of that box, (n, 2) [m]."""
    path_kind: IntArray
    """Leader path of each episode, (n,): an index into ``PATH_KINDS``."""
    path_center: FloatArray
    """Centre of a circle / square path, (n, 2) [m]."""
    path_size: FloatArray
    """Radius of a circle / half side of a square path, (n,) [m]."""
    path_dir: FloatArray
    """Direction of a path, (n,): +1 counter-clockwise (a polyline: as given), -1 clockwise."""
    path_s: FloatArray
    """Path parameter, (n,): angle [rad] on a circle, arc length [m] on a square / polyline."""
    others_slot: BoolArray
    """Which other robots hold a formation slot (else they random-walk), (n, m)."""
    others_offset: FloatArray
    """The other robots' slots relative to the leader, (n, m, 2) [m]."""
    others_heading: FloatArray
    """Heading of the other robots' random walks, (n, m) [rad]."""

    @classmethod
    def empty(cls, n: int, m: int, k: int, radius: float) -> WorldState:
        """``n`` episodes with nothing present yet; every body of radius ``radius`` [m]."""
        b = 1 + m + k
        static = np.zeros((n, b), dtype=bool)
        static[:, 1 + m :] = True
        return cls(
            bodies=np.full((n, b, 2), OUTSIDE),
            radii=np.full((n, b), radius),
            active=np.zeros((n, b), dtype=bool),
            static=static,
            follower=np.zeros((n, 2)),
            vel=np.zeros((n, 1 + m, 2)),
            offset=np.zeros((n, 2)),
            leader_vel=np.zeros((n, 2)),
            leader_heading=np.zeros(n),
            leader_lo=np.zeros((n, 2)),
            leader_hi=np.zeros((n, 2)),
            path_kind=np.zeros(n, dtype=np.int64),
            path_center=np.zeros((n, 2)),
            path_size=np.ones(n),
            path_dir=np.ones(n),
            path_s=np.zeros(n),
            others_slot=np.zeros((n, m), dtype=bool),
            others_offset=np.zeros((n, m, 2)),
            others_heading=np.zeros((n, m)),
        )

    @property
    def n_others(self) -> int:
        """Largest number of other robots ``m`` [-]."""
        return int(self.others_slot.shape[1])

    @property
    def n_obstacles(self) -> int:
        """Largest number of cylinders ``k`` [-]."""
        return int(self.bodies.shape[1]) - 1 - self.n_others
