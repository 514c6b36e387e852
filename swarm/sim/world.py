"""The PyBullet world that stands in for the arena.

World frame: x right, y up, z up out of the floor [m]; the arena spans [0, width] x [0, height]
and is closed by four static walls. Obstacles are static cylinders. Each robot is a sphere
(radius ``RobotSpec.radius``, mass :data:`ROBOT_MASS_KG`) on a frictionless floor, driven
in the plane by its own first-order velocity loop (:func:`swarm.sim.dynamics.velocity_loop_step`):
every physics step reads each robot's actual velocity back from PyBullet, so that contacts
perturb it, and sets the loop's next velocity. Time is simulation time [s]; the world never
looks at the wall clock (pacing to real time is the caller's business).

Each :class:`World` owns its own ``DIRECT`` physics client, so several worlds may exist at once.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import TracebackType
from typing import Any

import numpy as np
import pybullet
from pybullet_utils.bullet_client import BulletClient

from swarm.config import ArenaConfig, ConfigError, SimConfig, parse_obstacles
from swarm.robot import RobotSpec
from swarm.sim.dynamics import velocity_loop_step

ROBOT_MASS_KG = 0.2
"""Mass of one simulated robot [kg]."""
WALL_THICKNESS_M = 0.1
"""Thickness of the arena walls [m]; they lie outside [0, width] x [0, height]."""
WALL_HEIGHT_M = 0.2
"""Height of the arena walls [m]."""
OBSTACLE_HEIGHT_M = 0.2
"""Height of the obstacle cylinders [m]."""
CONTACT_TOUCH_M = 1e-3
"""A pair starts touching when PyBullet reports a contact at a distance <= this [m]."""
CONTACT_RELEASE_M = 5e-3
"""A touching pair stops touching once its bodies are farther apart than this [m] (hysteresis)."""
GRAVITY_MPS2 = 9.81
"""Gravity [m/s^2], along -z."""

_WALLS = ("west", "east", "south", "north")


@dataclass(frozen=True)
class RobotState:
    """Ground-truth planar state of one robot."""

    x: float
    """Position x [m, world frame]."""
    y: float
    """Position y [m, world frame]."""
    vx: float
    """Velocity x [m/s, world frame]."""
    vy: float
    """Velocity y [m/s, world frame]."""


class World:
    """A PyBullet arena with robots driven by velocity commands.

    Use as a context manager, or call :meth:`close`. Robots are the keys of ``spawn``, in its
    order (``sim.robots`` is not consulted); they start at rest at those positions [m, world
    frame] with a zero command. ``sim`` supplies ``physics_hz``, ``max_speed`` and
    ``cmd_timeout`` (``realtime`` is for the caller that paces the world); ``robot`` the robots'
    velocity loop (``velocity_tau``, ``accel_limit``).

    Contacts are counted as onsets (a pair that was not touching after the previous physics
    step and is now): robot-robot and robot-obstacle onsets in :attr:`collisions`, robot-wall
    onsets in :attr:`wall_contacts`, and every onset in :attr:`collision_log` as
    ``(time [s], a, b)`` where ``a`` is a robot id and ``b`` a robot id, ``obstacle:<i>`` (index
    in ``parse_obstacles(arena.obstacles)``) or ``wall:<west|east|south|north>``.

    Raises:
        ConfigError: if ``spawn`` is empty or puts a robot (with its radius) outside the arena.
    """

    def __init__(
        self,
        arena: ArenaConfig,
        sim: SimConfig,
        spawn: Mapping[str, tuple[float, float]],
        robot: RobotSpec | None = None,
    ) -> None:
        if not spawn:
            raise ConfigError("the world needs at least one robot")
        self._arena = arena
        self._sim = sim
        self._robot = robot if robot is not None else RobotSpec()
        self._radius = self._robot.radius
        self._dt = 1.0 / sim.physics_hz
        self._steps = 0
        self._robots = tuple(spawn)
        self._index = {name: i for i, name in enumerate(self._robots)}
        n = len(self._robots)
        self._v_cmd = np.zeros((n, 2))
        self._t_cmd = np.full(n, -math.inf)
        self._stale = np.ones(n, dtype=bool)
        self.cmd_clamped = dict.fromkeys(self._robots, 0)
        """Per robot: commands faster than ``sim.max_speed``, executed at that speed."""
        self.cmd_refused = dict.fromkeys(self._robots, 0)
        """Per robot: commands with a non-finite velocity, refused (the previous command holds,
        and times out as before)."""
        self.cmd_timeouts = 0
        """Times a robot's non-zero command went older than ``sim.cmd_timeout`` (the watchdog
        braked it): a dead or frozen sender, or commands late by more than the timeout."""
        self.collisions = 0
        """Onsets of robot-robot and robot-obstacle contacts."""
        self.wall_contacts = 0
        """Onsets of robot-wall contacts."""
        self.collision_log: list[tuple[float, str, str]] = []
        """Every contact onset as (time [s], robot id, other body's name)."""
        self._touching: set[tuple[int, int]] = set()

        w, h, r = arena.arena_width, arena.arena_height, self._radius
        for name, (x, y) in spawn.items():
            if not (r <= x <= w - r and r <= y <= h - r):
                raise ConfigError(f"robot {name!r} spawns at ({x}, {y}), outside the arena")

        self._client: BulletClient | None = BulletClient(connection_mode=pybullet.DIRECT)
        try:
            self._build(spawn)
        except BaseException:
            self.close()
            raise

    # ----------------------------------------------------------------------------------------
    # Construction
    # ----------------------------------------------------------------------------------------

    def _build(self, spawn: Mapping[str, tuple[float, float]]) -> None:
        c = self._live()
        c.setGravity(0.0, 0.0, -GRAVITY_MPS2)
        c.setPhysicsEngineParameter(fixedTimeStep=self._dt, numSubSteps=0)
        # Named bodies other than robots: id -> (name, is_wall).
        self._others: dict[int, tuple[str, bool]] = {}

        self._ground = c.createMultiBody(0.0, c.createCollisionShape(pybullet.GEOM_PLANE))
        self._frictionless(self._ground)

        w, h, t = self._arena.arena_width, self._arena.arena_height, WALL_THICKNESS_M
        z = WALL_HEIGHT_M / 2
        walls = {
            "west": ((-t / 2, h / 2, z), (t / 2, h / 2 + t, z)),
            "east": ((w + t / 2, h / 2, z), (t / 2, h / 2 + t, z)),
            "south": ((w / 2, -t / 2, z), (w / 2 + t, t / 2, z)),
            "north": ((w / 2, h + t / 2, z), (w / 2 + t, t / 2, z)),
        }
        for name in _WALLS:
            pos, half = walls[name]
            shape = c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half)
            body = c.createMultiBody(0.0, shape, -1, pos, useMaximalCoordinates=True)
            self._frictionless(body)
            self._others[body] = (f"wall:{name}", True)

        for i, (ox, oy, orad) in enumerate(parse_obstacles(self._arena.obstacles)):
            shape = c.createCollisionShape(
                pybullet.GEOM_CYLINDER, radius=orad, height=OBSTACLE_HEIGHT_M
            )
            pos = (ox, oy, OBSTACLE_HEIGHT_M / 2)
            body = c.createMultiBody(0.0, shape, -1, pos, useMaximalCoordinates=True)
            self._frictionless(body)
            self._others[body] = (f"obstacle:{i}", False)

        sphere = c.createCollisionShape(pybullet.GEOM_SPHERE, radius=self._radius)
        self._bodies: list[int] = []
        for x, y in spawn.values():
            body = c.createMultiBody(
                ROBOT_MASS_KG, sphere, -1, (x, y, self._radius), useMaximalCoordinates=True
            )
            self._frictionless(body)
            c.changeDynamics(
                body,
                -1,
                linearDamping=0.0,
                angularDamping=0.0,
                activationState=pybullet.ACTIVATION_STATE_DISABLE_SLEEPING,
            )
            self._bodies.append(body)
        self._robot_of = {body: i for i, body in enumerate(self._bodies)}

        # Bound once: BulletClient.__getattr__ builds a new partial on every attribute access.
        self._get_velocity: Callable[..., Any] = c.getBaseVelocity
        self._set_velocity: Callable[..., Any] = c.resetBaseVelocity
        self._get_pose: Callable[..., Any] = c.getBasePositionAndOrientation
        self._step_simulation: Callable[..., Any] = c.stepSimulation
        self._contact_points: Callable[..., Any] = c.getContactPoints
        self._closest_points: Callable[..., Any] = c.getClosestPoints

    def _frictionless(self, body: int) -> None:
        self._live().changeDynamics(
            body,
            -1,
            lateralFriction=0.0,
            rollingFriction=0.0,
            spinningFriction=0.0,
            restitution=0.0,
        )

    def _live(self) -> BulletClient:
        if self._client is None:
            raise RuntimeError("the world is closed")
        return self._client

    # ----------------------------------------------------------------------------------------
    # Public interface
    # ----------------------------------------------------------------------------------------

    @property
    def robots(self) -> tuple[str, ...]:
        """Robot ids, in spawn order."""
        return self._robots

    @property
    def time(self) -> float:
        """Simulation time [s] since construction."""
        return self._steps * self._dt

    @property
    def dt(self) -> float:
        """Physics time step [s] (1 / physics_hz)."""
        return self._dt

    def set_command(self, robot: str, vx: float, vy: float, t: float) -> bool:
        """Command velocity (vx, vy) [m/s, world frame] to ``robot``, received at sim time t [s].

        A speed above ``sim.max_speed`` is scaled down to it, keeping the direction, and counted
        in :attr:`cmd_clamped`. A non-finite velocity is refused and counted in
        :attr:`cmd_refused`: the previous command holds, with its own receipt time, so it
        times out as if this one had never come. An accepted command holds until the next one
        or until it is older than ``sim.cmd_timeout``. Returns whether it was accepted.

        Raises:
            KeyError: for an unknown robot.
            ValueError: for a non-finite time (the caller's clock, not the command's sender).
        """
        i = self._index[robot]
        if not math.isfinite(t):
            raise ValueError(f"command to {robot!r} received at a non-finite time {t}")
        if not (math.isfinite(vx) and math.isfinite(vy)):
            self.cmd_refused[robot] += 1
            return False
        limit = self._sim.max_speed
        if math.hypot(vx, vy) > limit:  # inf for huge components: normalise first
            big = max(abs(vx), abs(vy))
            ux, uy = vx / big, vy / big
            norm = math.hypot(ux, uy)
            vx, vy = ux / norm * limit, uy / norm * limit
            self.cmd_clamped[robot] += 1
        self._v_cmd[i] = (vx, vy)
        self._t_cmd[i] = t
        return True

    def stopped_by_timeout(self, robot: str) -> bool:
        """Whether ``robot`` was commanded and its last command is now older than the timeout.

        A robot that never received a command is not "stopped by timeout" (its command is
        zero from the start). Raises KeyError for an unknown robot.
        """
        i = self._index[robot]
        t_cmd = float(self._t_cmd[i])
        return math.isfinite(t_cmd) and self.time - t_cmd > self._sim.cmd_timeout

    def commanded_velocity(self, robot: str) -> tuple[float, float]:
        """The velocity [m/s, world frame] that ``robot``'s loop is tracking now (0 on timeout)."""
        if self.stopped_by_timeout(robot):
            return (0.0, 0.0)
        vx, vy = self._v_cmd[self._index[robot]]
        return (float(vx), float(vy))

    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps of ``dt`` [s] each."""
        self._live()
        sim, robot = self._sim, self._robot
        bodies = self._bodies
        get_v, set_v, step_sim = self._get_velocity, self._set_velocity, self._step_simulation
        zero = (0.0, 0.0, 0.0)
        for _ in range(n):
            stale = (self.time - self._t_cmd) > sim.cmd_timeout
            moving = np.any(self._v_cmd != 0.0, axis=1)  # a stale zero command brakes nothing
            self.cmd_timeouts += int(np.count_nonzero(stale & ~self._stale & moving))
            self._stale = stale
            cmd = np.where(stale[:, None], 0.0, self._v_cmd)
            v = np.array([get_v(b)[0][:2] for b in bodies])
            v_new = velocity_loop_step(v, cmd, self._dt, robot.velocity_tau, robot.accel_limit)
            for b, (vx, vy) in zip(bodies, v_new.tolist(), strict=True):
                set_v(b, (vx, vy, 0.0), zero)
            step_sim()
            self._steps += 1
            self._count_contacts()

    def states(self) -> dict[str, RobotState]:
        """Ground truth of every robot, keyed by id in spawn order."""
        self._live()
        out: dict[str, RobotState] = {}
        for name, body in zip(self._robots, self._bodies, strict=True):
            (x, y, _), _ = self._get_pose(body)
            (vx, vy, _), _ = self._get_velocity(body)
            out[name] = RobotState(x, y, vx, vy)
        return out

    def positions(self) -> np.ndarray:
        """Robot positions [m, world frame], shape (n, 2), rows in spawn order."""
        self._live()
        return np.array([self._get_pose(b)[0][:2] for b in self._bodies])

    def close(self) -> None:
        """Disconnect the physics client; idempotent. The world is unusable afterwards."""
        client, self._client = self._client, None
        if client is not None:
            client.disconnect()

    def __enter__(self) -> World:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # ----------------------------------------------------------------------------------------
    # Contacts
    # ----------------------------------------------------------------------------------------

    def _count_contacts(self) -> None:
        """Update the touching pairs from this step's contact points and count the onsets."""
        robot_of, ground = self._robot_of, self._ground
        nearest: dict[tuple[int, int], float] = {}
        for point in self._contact_points():
            a, b, dist = point[1], point[2], point[8]
            if a == ground or b == ground:
                continue
            if b in robot_of and (a not in robot_of or b < a):
                a, b = b, a
            if a not in robot_of:
                continue  # static-static: never reported, but be safe
            key = (a, b)
            if dist < nearest.get(key, math.inf):
                nearest[key] = dist
        touching = {key for key, dist in nearest.items() if dist <= CONTACT_TOUCH_M}
        # Bullet reports sphere-sphere contacts only at distance <= 0, so a pair pressed
        # together flickers in and out of the contact list; a pair that was touching is asked
        # directly whether it is still within the release distance.
        closest = self._closest_points
        for key in self._touching - touching:
            if closest(key[0], key[1], CONTACT_RELEASE_M):
                touching.add(key)
        for a, b in sorted(touching - self._touching):
            robot = self._robots[robot_of[a]]
            if b in robot_of:
                other, is_wall = self._robots[robot_of[b]], False
            else:
                other, is_wall = self._others[b]
            if is_wall:
                self.wall_contacts += 1
            else:
                self.collisions += 1
            self.collision_log.append((self.time, robot, other))
        self._touching = touching
