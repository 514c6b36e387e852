"""The configuration of a :class:`~swarm.learn.env.FormationEnv` and the constants it shares.

World frame (x right, y up) [m], velocities [m/s], time [s]. The robot itself (radius, speed,
velocity loop, control period, safety distance) is one :class:`~swarm.robot.RobotSpec`
(:attr:`EnvConfig.robot`), the spec every other side of the system reads too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from swarm.learn.config import REACH_STARTS_M
from swarm.learn.rewards import ShapedReward
from swarm.policy.features import ENCODINGS, STATE_KINDS, Encoding, StateKind
from swarm.policy.shield import ShieldParams
from swarm.robot import RobotSpec

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

Task = Literal["reach", "keep"]
TASKS: tuple[Task, ...] = ("reach", "keep")
RewardKind = Literal["paper", "shaped"]
REWARDS: tuple[RewardKind, ...] = ("paper", "shaped")
KEEP_PATHS = ("circle", "square", "random")
"""Leader paths of the keeping scenario (the default mix)."""
PATH_KINDS = (*KEEP_PATHS, "polyline")
"""Every leader path of the keeping scenario: ``polyline`` follows ``EnvConfig.keep_polyline``."""
CIRCLE, SQUARE, WALK, POLYLINE = range(len(PATH_KINDS))
"""Indices of the leader paths in :data:`PATH_KINDS` (``WALK``: the random walk)."""

SPAWN_TRIES = 32
"""Attempts at a free spot per body and episode start [-]."""
SPAWN_GAP = 0.05
"""Free space kept between spawned bodies [m]; the leader also turns back this far outside a
cylinder's clearance."""
OUTSIDE = -100.0
"""Coordinate where absent bodies are parked [m]."""


@dataclass(frozen=True)
class EnvConfig:
    """Configuration of a :class:`FormationEnv` (see :mod:`swarm.learn.env` for the scenarios)."""

    n_envs: int = 256
    """Number of episodes stepped at once [-]."""
    task: Task = "reach"
    """``reach`` (approach the target, avoid obstacles) or ``keep`` (hold the formation)."""
    state: StateKind = "paper"
    """Raw state: ``paper`` (8 numbers) or ``extended`` (10: plus the reference velocity)."""
    encoding: Encoding = "polar"
    """Network input scaling: ``polar`` or ``cartesian`` (:mod:`swarm.policy.features`)."""
    reward: RewardKind = "shaped"
    """``paper`` (DESIGN.md's rewards as written) or ``shaped`` (:class:`ShapedReward`)."""
    shaped: ShapedReward = field(default_factory=ShapedReward)
    """Constants of the shaped reward."""
    max_steps: int = 300
    """Steps per episode before truncation [-]."""
    robot: RobotSpec = field(default_factory=RobotSpec)
    """Every robot (the follower and the others): radius, speed of every action, velocity loop
    (``velocity_tau``, ``accel_limit``), control period ``dt`` (20 Hz, the runtime's follower
    rate) and the safety distance put into the :class:`~swarm.policy.base.Observation` objects
    and the shield."""
    leader_speed: float = 0.08
    """Speed of the leader [m/s] (LeaderConfig.speed)."""
    arena_width: float = 2.5
    """Arena size along x [m]."""
    arena_height: float = 2.0
    """Arena size along y [m]."""
    reach_tolerance: float = 0.05
    """A reaching episode succeeds when the target distance falls below this [m]."""
    reach_distance: tuple[float, float] = REACH_STARTS_M
    """Range of the follower's initial target distance in reaching [m]."""
    offset_range: tuple[float, float] = (0.2, 0.5)
    """Range of |offset| of uniformly drawn formation offsets [m]."""
    formation_offset_prob: float = 0.5
    """Probability that an episode's offsets come from a built-in formation shape [-]."""
    formation_spacings: tuple[float, ...] = (0.25, 0.3, 0.35)
    """Spacings of the built-in formations drawn from [m]."""
    min_slot_gap: float = 0.2
    """Smallest distance between two uniformly drawn slots [m]."""
    n_others: int = 3
    """Largest number of other robots (0..n_others drawn per episode, uniformly) [-]."""
    others_slot_prob: float = 0.5
    """Probability that another robot holds a formation slot (else it random-walks) [-]."""
    others_gain: float = 2.0
    """Slot-error feedback gain of the other robots [1/s]."""
    others_walk_speed: float = 0.1
    """Speed of random-walking other robots [m/s]."""
    others_yield: bool = True
    """Other robots drop the part of their command that closes in on the follower."""
    yield_radius: float = 0.2
    """Centre distance to the follower below which the other robots yield [m]."""
    n_obstacles: int = 2
    """Largest number of static cylinders in reaching (0..n_obstacles per episode) [-]."""
    obstacle_radius: tuple[float, float] = (0.04, 0.1)
    """Range of the cylinders' radii [m]."""
    obstacle_on_path_prob: float = 0.75
    """Probability that a cylinder is put on the straight line follower -> target [-] (else
    anywhere free). Heading straight for the target succeeds in about 0.63 of the episodes at
    0.5, 0.55 at 0.75, 0.46 at 1.0; the baseline in about 0.97 at each."""
    leader_turn_std: float = 1.5
    """Std of the random walk of the leader's (and the walking robots') heading [rad/sqrt(s)]:
    its direction decorrelates in about ``2 / leader_turn_std^2`` = 0.9 s. At 1.0 a persistent
    leader ran away from 1.6 % of the followers heading straight for their targets (time-outs
    with nothing in the way), at 1.5 from 0.4 %."""
    wall_margin: float = 0.15
    """The leader and the target point turn back this close to a wall [m]."""
    keep_paths: tuple[str, ...] = KEEP_PATHS
    """Leader paths of the keeping scenario, drawn uniformly (any of :data:`PATH_KINDS`)."""
    keep_polyline: tuple[tuple[float, float], ...] = ()
    """Vertices of the closed polyline of path ``polyline`` [m, world frame], used as they are:
    the leader runs it in the given order at ``leader_speed`` from a random point (the points
    of :func:`swarm.trajectory.load_csv`, the runtime's trajectory file format)."""
    keep_size: tuple[float, float] = (0.3, 0.6)
    """Range of the keeping circle's radius / square's half side [m] (shrunk to fit)."""
    velocity_lag: bool = True
    """Robots follow their commands through the first-order velocity loop of ``robot``
    (``velocity_tau``, ``accel_limit``)."""
    lag_substeps: int = 4
    """Euler substeps of the velocity loop per control step [-]."""
    bearing_noise: float = 0.0
    """Std of Gaussian noise on each sensed bearing [rad]."""
    distance_noise: float = 0.0
    """Std of Gaussian noise on each sensed distance [m]."""
    dropout: float = 0.0
    """Probability that a sensed entry other than the leader's is missing [-]."""
    delay_steps: int = 0
    """The follower sees the measurement of this many control steps ago [-]."""
    randomize_sensing: bool = False
    """Draw each episode's noise stds and dropout uniformly in [0, configured value] and its
    delay uniformly in 0..delay_steps (domain randomisation)."""
    velocity_filter_tau: float = 0.5
    """Low-pass time constant of the reference-velocity estimate [s] (as the runtime's)."""
    shield: bool = False
    """Append the safety shield's mask of safe headings (:mod:`swarm.policy.shield`, 8 entries,
    1.0 safe) to every observation; :attr:`FormationEnv.action_mask` holds it as bools."""
    shield_walls: bool = True
    """With ``shield``, the shield also predicts the arena's four walls, from the follower's
    measured position (:func:`swarm.policy.shield.wall_clearances`); False: the bodies only,
    the shield of the models trained before it predicted walls."""
    shield_gaps: float = 0.0
    """With ``shield``, the shield closes the gaps narrower than this [m] between two
    cylinders, or a cylinder and a wall (:attr:`swarm.policy.shield.ShieldParams.gaps`; the
    sensed target, reference plus offset, keeps a gap open that holds it); 0: none."""
    start_pool: bool = True
    """Draw episode starts ``n_envs`` at a time and hand them out in order (resets of a few
    envs cost one draw's overhead per ``n_envs`` episodes, not one per step; the first reset's
    starts are the same either way). False: each reset draws its own, as before issue 12."""
    seed: int = 0
    """Seed of every random draw of the environment (three streams: episode starts, motion
    noise, per-step sensing noise; see :meth:`FormationEnv.reset`)."""

    @property
    def shield_params(self) -> ShieldParams:
        """Prediction of the shield: its velocity loop is the robot's (``velocity_tau``), walls
        as ``shield_walls``, gaps as ``shield_gaps``."""
        return ShieldParams(
            tau=self.robot.velocity_tau, walls=self.shield_walls, gaps=self.shield_gaps
        )

    def __post_init__(self) -> None:
        def positive(name: str) -> None:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"EnvConfig.{name} must be positive, got {value}")

        def non_negative(name: str) -> None:
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"EnvConfig.{name} must be >= 0, got {value}")

        def interval(name: str, low: float = 0.0) -> None:
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and low <= lo <= hi):
                raise ValueError(f"EnvConfig.{name} must be an interval lo <= hi, got {lo, hi}")

        def probability(name: str) -> None:
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"EnvConfig.{name} must be in [0, 1]")

        choices: dict[str, tuple[str, ...]] = {
            "task": TASKS,
            "state": STATE_KINDS,
            "encoding": ENCODINGS,
            "reward": REWARDS,
        }
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"EnvConfig.{name} must be one of {allowed}")
        if not isinstance(self.robot, RobotSpec):
            raise ValueError(f"EnvConfig.robot must be a RobotSpec, got {self.robot!r}")
        for name in ("n_envs", "max_steps", "lag_substeps"):
            if getattr(self, name) < 1:
                raise ValueError(f"EnvConfig.{name} must be >= 1")
        for name in ("n_others", "n_obstacles", "delay_steps"):
            if getattr(self, name) < 0:
                raise ValueError(f"EnvConfig.{name} must be >= 0")
        for name in (
            "leader_speed",
            "arena_width",
            "arena_height",
            "reach_tolerance",
            "velocity_filter_tau",
            "others_walk_speed",
            "yield_radius",
        ):
            positive(name)
        for name in (
            "others_gain",
            "leader_turn_std",
            "wall_margin",
            "bearing_noise",
            "distance_noise",
            "min_slot_gap",
            "shield_gaps",
        ):
            non_negative(name)
        for name in ("reach_distance", "offset_range", "keep_size"):
            interval(name)
        interval("obstacle_radius", low=1e-3)
        for name in ("formation_offset_prob", "others_slot_prob", "obstacle_on_path_prob"):
            probability(name)
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError("EnvConfig.dropout must be in [0, 1)")
        if not self.keep_paths or any(p not in PATH_KINDS for p in self.keep_paths):
            raise ValueError(f"EnvConfig.keep_paths must be a non-empty subset of {PATH_KINDS}")
        if "polyline" in self.keep_paths:
            pts = np.asarray(self.keep_polyline, dtype=np.float64).reshape(-1, 2)
            if len(pts) < 3 or not np.all(np.isfinite(pts)):
                raise ValueError("EnvConfig.keep_polyline needs >= 3 finite vertices (x, y)")
            seg = np.roll(pts, -1, axis=0) - pts
            if np.any(np.hypot(seg[:, 0], seg[:, 1]) <= 0):
                raise ValueError("EnvConfig.keep_polyline has repeated consecutive vertices")
        if not all(math.isfinite(s) and s > 0 for s in self.formation_spacings):
            raise ValueError("EnvConfig.formation_spacings must be positive")
        if self.wall_margin < self.robot.radius:
            raise ValueError("EnvConfig.wall_margin must be >= robot.radius")
