"""A vectorised numpy formation environment for training and evaluating follower policies.

World frame (x right, y up) [m], velocities [m/s], time [s]; the arena spans
``[0, arena_width] x [0, arena_height]``. One :class:`FormationEnv` steps ``n_envs`` independent
episodes at once, each with one learning *follower*, its *leader* (the reference robot), up to
``n_others`` other robots and up to ``n_obstacles`` static cylinders. The API is Gymnasium's
vector-env API with same-step auto-reset (``info["final_obs"]``), ``terminated`` and
``truncated`` kept apart.

**Control.** Every step lasts ``dt`` (the runtime's 20 Hz control period); the follower picks one
of 8 actions, a velocity ``speed`` at heading ``action * pi/4``. With ``velocity_lag`` the
follower and the other robots follow their commands through the robots' own velocity loop
(:func:`swarm.sim.dynamics.velocity_loop_step`, ``tau``, ``accel_limit``, ``lag_substeps`` Euler
substeps per control step, positions integrated at each substep); without it the velocity is
the command. The leader moves kinematically at ``leader_speed`` (the runtime's leader follows
its reference with a PID; the reference is what moves at constant speed).

**Observation**, computed the way the runtime's follower computes it. Each body (leader, other
robots, cylinders) is sensed as a vector from the follower; with sensing errors each vector's
bearing gets Gaussian noise of std ``bearing_noise`` [rad] and its distance ``distance_noise``
[m] (``|d + noise|``), each entry but the leader's is missing with probability ``dropout`` (the
runtime stops a follower that loses its leader, so training never sees that), and the follower
sees the measurement of ``delay_steps`` control steps ago. The measured vectors then become the
raw state of :func:`~swarm.policy.base.paper_features` / :func:`extended_features` (reference,
target = reference + offset, the two nearest bodies by surface distance, the reference
included, the far placeholder for missing ones, and for ``extended`` the reference velocity),
then :func:`swarm.policy.features.encode`; with ``shield`` the safety shield's mask of safe
headings (:func:`swarm.policy.shield.shield_masks` of the same measurements, the follower's
true velocity as its own velocity estimate) follows as 8 more entries. The reference velocity
is estimated as the runtime's :class:`~swarm.follower.FollowerController` does: from
consecutive measurements, ``(r1 - r0 + own displacement) / dt``, low-pass filtered with
``velocity_filter_tau`` (zero until the second measurement in reaching; keeping starts with
the true velocity, as a follower that has just reached its target has a settled estimate).
:meth:`FormationEnv.observations` builds the same measurements into
:class:`~swarm.policy.base.Observation` objects through
:func:`~swarm.policy.base.build_observation` (the slow path, for the classical baseline, the
shield's per-observation twin and for the test that both paths agree).

**Collisions** (they terminate the episode): the follower's centre closer than
``2 * robot_radius`` to a robot's centre, closer than ``robot_radius + r`` to a cylinder of
radius ``r``, or closer than ``robot_radius`` to a wall (touching it; the runtime's walls are at
the arena border).

**Scenarios** (drawn per episode):

- *Formation offset*: with probability ``formation_offset_prob`` a random slot of one of the
  :func:`swarm.formations.builtin` shapes with ``1 + (number of others)`` followers at one of
  ``formation_spacings`` (the other robots take the remaining slots), otherwise uniform with
  ``|offset|`` in ``offset_range`` and the others' slots drawn the same way, at least
  ``min_slot_gap`` from every other slot.
- *reach*: the follower starts ``reach_distance`` from its target, at rest. The leader moves
  as in the source paper: constant speed, its heading a random walk (``leader_turn_std``), and
  it turns back (its velocity mirrored) where it, or its follower's target point, comes within
  ``wall_margin`` of a wall or close to a cylinder, so the target stays reachable. Cylinders
  (radius in ``obstacle_radius``) lie, each with probability ``obstacle_on_path_prob``, on the
  straight line from the follower to its target, elsewhere at random, never on the target.
  Success (it terminates the episode): target distance below ``reach_tolerance``.
- *keep*: the follower starts at its target, moving with the leader; the leader follows one of
  ``keep_paths``: a circle (radius in ``keep_size``), a square (half side in ``keep_size``),
  both at a random phase and direction, the random walk of *reach*, or a given closed polyline
  (``keep_polyline``, world coordinates, its own direction, a random start point; formation
  offsets are drawn again until the target stays ``wall_margin`` inside the arena all along
  the path). No cylinders. A keeping episode ends only by the step limit or a collision;
  ``info["success"]`` marks an episode that ended without collision.
- *Other robots* (0..``n_others`` per episode; in *keep* all hold their slots): each either
  holds a formation slot of its own (commanded ``v_leader + others_gain * slot error``, clipped
  to ``speed``: it heads for its slot like a follower, then tracks it) or, with probability
  ``1 - others_slot_prob`` (always when no slot is left for it), random-walks at
  ``others_walk_speed`` like the leader, turning back from the walls. With ``others_yield`` they
  drop the part of their command that closes in on the follower within ``yield_radius`` (the
  runtime's followers keep a safety distance too), so the follower can always avoid them.

**Seeds**: episode starts, the motion noise (leader and walking robots) and the per-step
sensing noise come from three streams of one seed; the last two draw the same amounts every step
whatever the policy does, so two policies run from the same seed meet identical first episodes
in every env (a paired comparison, see :func:`first_episodes`).

**Rewards**: :mod:`swarm.learn.rewards`. ``paper`` uses the true (noise-free) geometry before
the step: the target vector and the two nearest bodies by surface distance; ``shaped`` the true
target distance before and after the step.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm import ROBOT_RADIUS_M
from swarm.formations import BUILTIN, builtin
from swarm.geometry import HEADINGS, N_ACTIONS
from swarm.learn.rewards import (
    ShapedReward,
    paper_keeping_reward,
    paper_reaching_reward,
    shaped_keeping_reward,
    shaped_reward,
)
from swarm.policy.base import DEFAULT_FAR, Observation, PolicyMode, build_observation
from swarm.policy.baseline import BaselinePolicy
from swarm.policy.features import (
    ENCODINGS,
    STATE_KINDS,
    Encoding,
    StateKind,
    encode,
    encoded_size,
    state_size,
)
from swarm.policy.shield import ShieldParams, shield_masks, with_mask
from swarm.sim.dynamics import velocity_loop_step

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

_SPAWN_TRIES = 32
_SPAWN_GAP = 0.05  # free space between spawned bodies [m]
_OUTSIDE = -100.0  # where absent bodies are parked [m]


@dataclass(frozen=True)
class EnvConfig:
    """Configuration of a :class:`FormationEnv` (see the module docstring for the scenarios)."""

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
    dt: float = 0.05
    """Control period [s] (20 Hz, the runtime's follower rate)."""
    speed: float = 0.12
    """Magnitude of every action's velocity [m/s] (FollowerConfig.speed)."""
    leader_speed: float = 0.08
    """Speed of the leader [m/s] (LeaderConfig.speed)."""
    robot_radius: float = ROBOT_RADIUS_M
    """Radius of every robot [m]."""
    arena_width: float = 2.5
    """Arena size along x [m]."""
    arena_height: float = 2.0
    """Arena size along y [m]."""
    reach_tolerance: float = 0.05
    """A reaching episode succeeds when the target distance falls below this [m]."""
    reach_distance: tuple[float, float] = (0.3, 1.5)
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
    """Robots follow their commands through the first-order velocity loop."""
    tau: float = 0.15
    """Time constant of the velocity loop [s]."""
    accel_limit: float = 1.5
    """Acceleration limit of the velocity loop [m/s^2]."""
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
    safety_distance: float = 0.1
    """Safety distance put into the :class:`Observation` objects (the baseline and the shield
    use it) [m]."""
    shield: bool = False
    """Append the safety shield's mask of safe headings (:mod:`swarm.policy.shield`, 8 entries,
    1.0 safe) to every observation; :attr:`FormationEnv.action_mask` holds it as bools."""
    shield_params: ShieldParams = field(default_factory=ShieldParams)
    """Prediction of the shield."""
    seed: int = 0
    """Seed of every random draw of the environment (three streams: episode starts, motion
    noise, per-step sensing noise; see :meth:`FormationEnv.reset`)."""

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
        for name in ("n_envs", "max_steps", "lag_substeps"):
            if getattr(self, name) < 1:
                raise ValueError(f"EnvConfig.{name} must be >= 1")
        for name in ("n_others", "n_obstacles", "delay_steps"):
            if getattr(self, name) < 0:
                raise ValueError(f"EnvConfig.{name} must be >= 0")
        for name in (
            "dt",
            "speed",
            "leader_speed",
            "robot_radius",
            "arena_width",
            "arena_height",
            "reach_tolerance",
            "tau",
            "accel_limit",
            "velocity_filter_tau",
            "safety_distance",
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
        if self.wall_margin < self.robot_radius:
            raise ValueError("EnvConfig.wall_margin must be >= robot_radius")


@dataclass(frozen=True)
class Outcomes:
    """Outcome of the first episode of every environment of a :class:`FormationEnv`."""

    success: BoolArray
    """Per env: reach: reached the target without collision; keep: ended without collision."""
    collision: BoolArray
    """Per env: ended by a collision."""
    timeout: BoolArray
    """Per env: ended by the step limit (for reach: without reaching)."""
    steps: IntArray
    """Per env: steps of the episode [-]."""
    mean_distance: FloatArray
    """Per env: mean target distance after each step of the episode [m]."""
    distances: FloatArray
    """Target distance after every step, (max_steps, n_envs) [m]; NaN after an episode ended."""

    @property
    def success_rate(self) -> float:
        """Fraction of successful episodes."""
        return float(self.success.mean())

    @property
    def collision_rate(self) -> float:
        """Fraction of episodes ended by a collision."""
        return float(self.collision.mean())

    @property
    def timeout_rate(self) -> float:
        """Fraction of episodes ended by the step limit."""
        return float(self.timeout.mean())

    @property
    def mean_steps_to_reach(self) -> float:
        """Mean episode length of the successful episodes [steps]; NaN if none."""
        return float(self.steps[self.success].mean()) if self.success.any() else math.nan


def _formation_table(cfg: EnvConfig) -> tuple[FloatArray, int]:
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


def _clear(
    cand: FloatArray, pts: FloatArray, radii: FloatArray, active: BoolArray, extra: float
) -> BoolArray:
    """Per row: candidate (k, 2) farther than ``radii + extra`` from every active point of
    ``pts`` (k, j, 2)."""
    if pts.shape[1] == 0:
        return np.ones(len(cand), dtype=bool)
    d = np.hypot(pts[..., 0] - cand[:, None, 0], pts[..., 1] - cand[:, None, 1])
    ok: BoolArray = np.all((d > radii + extra) | ~active, axis=1)
    return ok


class FormationEnv:
    """Vectorised formation environment (see the module docstring).

    Attributes:
        cfg: the configuration.
        n_envs, num_envs: number of parallel episodes.
        observation_size: length of one observation (8 or 10, 12 or 14 in the ``unit``
            encoding; 8 more with ``cfg.shield``).
        n_actions: number of actions (8).
    """

    def __init__(self, cfg: EnvConfig) -> None:
        self.cfg = cfg
        self.n_envs = cfg.n_envs
        self.num_envs = cfg.n_envs
        size = encoded_size(cfg.state, cfg.encoding)
        self.observation_size = size + (N_ACTIONS if cfg.shield else 0)
        self.n_actions = N_ACTIONS
        self.mode: PolicyMode = "reaching" if cfg.task == "reach" else "keeping"
        self._seed(cfg.seed)
        self._table, self._n_combos = _formation_table(cfg)
        self._m = cfg.n_others
        self._k = cfg.n_obstacles
        self._b = 1 + self._m + self._k
        self._cmd_table = HEADINGS * cfg.speed
        n, m, b = self.n_envs, self._m, self._b
        # True state. Bodies: 0 = leader, 1..m = other robots, m+1.. = cylinders.
        self._bodies = np.full((n, b, 2), _OUTSIDE)
        self._radii = np.full((n, b), cfg.robot_radius)
        self._active = np.zeros((n, b), dtype=bool)
        self._static = np.zeros((n, b), dtype=bool)
        self._static[:, 1 + m :] = True
        self._follower = np.zeros((n, 2))
        self._vel = np.zeros((n, 1 + m, 2))  # 0 = follower, 1.. = other robots [m/s]
        self._offset = np.zeros((n, 2))
        self._leader_vel = np.zeros((n, 2))
        self._leader_heading = np.zeros(n)
        self._leader_lo = np.zeros((n, 2))
        self._leader_hi = np.zeros((n, 2))
        self._path_kind = np.zeros(n, dtype=np.int64)  # index into PATH_KINDS
        self._poly = _PolylinePath(cfg.keep_polyline if "polyline" in cfg.keep_paths else ())
        self._path_center = np.zeros((n, 2))
        self._path_size = np.ones(n)
        self._path_dir = np.ones(n)
        self._path_s = np.zeros(n)
        self._others_slot = np.zeros((n, m), dtype=bool)
        self._others_offset = np.zeros((n, m, 2))
        self._others_heading = np.zeros((n, m))
        self._steps = np.zeros(n, dtype=np.int64)
        self._return = np.zeros(n)
        # Sensing.
        self._bearing_std = np.full(n, cfg.bearing_noise)
        self._distance_std = np.full(n, cfg.distance_noise)
        self._dropout = np.full(n, cfg.dropout)
        self._delay = np.full(n, cfg.delay_steps, dtype=np.int64)
        self._noisy = cfg.bearing_noise > 0 or cfg.distance_noise > 0
        depth = cfg.delay_steps + 1
        self._buf_rel = np.zeros((depth, n, b, 2))
        self._buf_vis = np.zeros((depth, n, b), dtype=bool)
        self._buf_vel = np.zeros((depth, n, 2))
        self._ptr = 0
        self._ref_prev = np.zeros((n, 2))
        self._follower_prev = np.zeros((n, 2))
        self._vel_est = np.zeros((n, 2))
        self._vel_init = np.zeros(n, dtype=bool)
        self._beta = 1.0 - math.exp(-cfg.dt / cfg.velocity_filter_tau)
        # What the follower currently sees (the delayed measurement) and its features.
        self._cur_rel = np.zeros((n, b, 2))
        self._cur_vis = np.zeros((n, b), dtype=bool)
        self._cur_vel = np.zeros((n, 2))
        self._raw = np.zeros((n, state_size(cfg.state)))
        self._mask = np.ones((n, N_ACTIONS), dtype=bool)
        self._obs = np.zeros((n, self.observation_size), dtype=np.float32)
        self._started = False

    # -------------------------------------------------------------------------------------------
    # Read-only views of the true state (world frame) and of what the follower sees
    # -------------------------------------------------------------------------------------------

    @property
    def leader_position(self) -> FloatArray:
        """Leader positions, (n, 2) [m, world frame]."""
        return self._bodies[:, 0].copy()

    @property
    def leader_velocity(self) -> FloatArray:
        """Leader velocities, (n, 2) [m/s, world frame]."""
        return self._leader_vel.copy()

    @property
    def follower_position(self) -> FloatArray:
        """Follower positions, (n, 2) [m, world frame]."""
        return self._follower.copy()

    @property
    def follower_velocity(self) -> FloatArray:
        """Follower velocities, (n, 2) [m/s, world frame]."""
        return self._vel[:, 0].copy()

    @property
    def offset(self) -> FloatArray:
        """Formation offsets of the followers from their leaders, (n, 2) [m, world frame]."""
        return self._offset.copy()

    @property
    def target_position(self) -> FloatArray:
        """Target points (leader + offset), (n, 2) [m, world frame]."""
        return self._bodies[:, 0] + self._offset

    @property
    def target_distance(self) -> FloatArray:
        """True follower-to-target distances, (n,) [m]."""
        t = self._bodies[:, 0] + self._offset - self._follower
        return np.hypot(t[:, 0], t[:, 1])

    @property
    def bodies(self) -> tuple[FloatArray, FloatArray, BoolArray, BoolArray]:
        """Every body but the follower: ``(positions (n, B, 2) [m], radii (n, B) [m],
        present (n, B), static (n, B))``; row 0 is the leader, then ``n_others`` robots, then
        ``n_obstacles`` cylinders (absent ones are not ``present``)."""
        return self._bodies.copy(), self._radii.copy(), self._active.copy(), self._static.copy()

    @property
    def raw_features(self) -> FloatArray:
        """The current raw states (before :func:`encode`), (n, 8 | 10) [m, m/s, world frame]."""
        return self._raw.copy()

    @property
    def others_velocity(self) -> FloatArray:
        """Velocities of the other robots, (n, n_others, 2) [m/s, world frame]."""
        return self._vel[:, 1:].copy()

    def place_follower(self, i: int, position: ArrayLike, velocity: ArrayLike) -> None:
        """Put follower ``i`` at ``position`` [m] with ``velocity`` [m/s] (world frame) before
        the next step: the env then scripts the other bodies around a follower simulated
        elsewhere (:mod:`swarm.learn.bullet_eval`). Its observation is not recomputed."""
        self._follower[i] = np.asarray(position, dtype=np.float64).reshape(2)
        self._vel[i, 0] = np.asarray(velocity, dtype=np.float64).reshape(2)

    @property
    def action_mask(self) -> BoolArray:
        """The shield's safe headings now, (n, 8) bool (all True without ``cfg.shield``)."""
        return self._mask.copy()

    @property
    def last_obs(self) -> NDArray[np.float32]:
        """The latest observation returned by :meth:`reset` or :meth:`step`, (n, d)."""
        return self._obs.copy()

    # -------------------------------------------------------------------------------------------
    # Gymnasium vector-env API
    # -------------------------------------------------------------------------------------------

    def reset(self, seed: int | None = None) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Start a new episode in every environment.

        Args:
            seed: reseeds the environment's generator (None: continue its stream; the first
                stream comes from ``cfg.seed``).

        Returns:
            ``(obs (n, d) float32, info)`` with ``info["target_distance"]`` (n,) [m] and
            ``info["episode_steps"]`` (n,) zeros.
        """
        if seed is not None:
            self._seed(seed)
        self._ptr = 0
        self._reset_envs(np.arange(self.n_envs))
        self._started = True
        info: dict[str, Any] = {
            "target_distance": self.target_distance,
            "episode_steps": self._steps.copy(),
        }
        return self._obs.copy(), info

    def close(self) -> None:
        """Nothing to release (Gymnasium compatibility)."""

    def _seed(self, seed: int) -> None:
        """Three independent streams: episode starts, motion noise (leader and walking robots)
        and per-step sensing noise. The last two draw the same amounts every step whatever the
        policy does, so two policies run from the same seed meet identical first episodes."""
        starts, motion, sensing = np.random.SeedSequence(seed).spawn(3)
        self._rng = np.random.default_rng(starts)
        self._rng_motion = np.random.default_rng(motion)
        self._rng_sense = np.random.default_rng(sensing)

    def step(
        self, actions: ArrayLike
    ) -> tuple[NDArray[np.float32], NDArray[np.float32], BoolArray, BoolArray, dict[str, Any]]:
        """Apply one action per environment for ``dt`` seconds.

        Args:
            actions: (n,) integer action indices 0..7 (heading ``action * pi/4``).

        Returns:
            ``(obs, reward, terminated, truncated, info)``: ``obs`` (n, d) float32, the first
            observation of the next episode where one ended (auto-reset); ``reward`` (n,)
            float32; ``terminated`` (n,) bool (reached or collided); ``truncated`` (n,) bool
            (step limit, not terminated). ``info``: ``final_obs`` (n, d) float32, the
            observation after this step before any reset (equal to ``obs`` where nothing
            ended; bootstrap from it), ``_final_obs`` (n,) bool (the episode ended),
            ``success``, ``collision`` (n,) bool, ``episode_steps`` (n,) int (steps of the
            episode this step belonged to), ``episode_return`` (n,) float, and
            ``target_distance`` (n,) [m] after this step, before any reset.
        """
        if not self._started:
            raise RuntimeError("call reset() before step()")
        cfg = self.cfg
        a = np.asarray(actions)
        if a.shape != (self.n_envs,) or not np.issubdtype(a.dtype, np.integer):
            raise ValueError(f"actions must be ({self.n_envs},) integers, got {a.shape} {a.dtype}")
        if a.min() < 0 or a.max() >= N_ACTIONS:
            raise ValueError(f"actions must be in 0..{N_ACTIONS - 1}")
        leader = self._bodies[:, 0]
        pre_target = leader + self._offset - self._follower
        prev_d = np.hypot(pre_target[:, 0], pre_target[:, 1])
        paper: FloatArray | None = None
        if cfg.reward == "paper":
            if cfg.task == "reach":
                near, near_ok = self._true_nearest()
                paper = paper_reaching_reward(pre_target, near, a, near_ok)
            else:
                paper = paper_keeping_reward(pre_target, a)

        self._move_leader()
        self._move_robots(self._cmd_table[a], self._others_command())

        leader = self._bodies[:, 0]
        f = self._follower
        target = leader + self._offset - f
        d = np.hypot(target[:, 0], target[:, 1])
        rel = self._bodies - f[:, None, :]
        centre = np.hypot(rel[..., 0], rel[..., 1])
        r = cfg.robot_radius
        hit = np.any(self._active & (centre < self._radii + r), axis=1)
        wall = (
            (f[:, 0] < r)
            | (f[:, 0] > cfg.arena_width - r)
            | (f[:, 1] < r)
            | (f[:, 1] > cfg.arena_height - r)
        )
        collided = hit | wall
        if cfg.task == "reach":
            reached = (d < cfg.reach_tolerance) & ~collided
            terminated = collided | reached
        else:
            reached = np.zeros(self.n_envs, dtype=bool)
            terminated = collided
        if paper is not None:
            reward = paper
        elif cfg.task == "reach":
            reward = shaped_reward(prev_d, d, collided, reached, cfg.shaped)
        else:
            reward = shaped_keeping_reward(prev_d, d, collided, cfg.shaped)
        self._steps += 1
        self._return += reward
        truncated = (self._steps >= cfg.max_steps) & ~terminated
        done = terminated | truncated
        success = reached if cfg.task == "reach" else truncated

        self._sense(slice(None), rel)
        self._observe(slice(None))
        final_obs = self._obs.copy()
        info: dict[str, Any] = {
            "final_obs": final_obs,
            "_final_obs": done,
            "success": success,
            "collision": collided,
            "episode_steps": self._steps.copy(),
            "episode_return": self._return.copy(),
            "target_distance": d,
        }
        if done.any():
            self._reset_envs(np.flatnonzero(done))
        return self._obs.copy(), reward.astype(np.float32), terminated, truncated, info

    def set_layout(
        self,
        i: int,
        *,
        leader: ArrayLike,
        offset: ArrayLike,
        follower: ArrayLike,
        others: ArrayLike = (),
        obstacles: ArrayLike = (),
        leader_heading: float = 0.0,
        follower_velocity: ArrayLike = (0.0, 0.0),
    ) -> NDArray[np.float32]:
        """Restart episode ``i`` from a hand-made layout (tests, scenario files).

        Args:
            i: environment index.
            leader: leader position, (2,) [m, world frame]; it then random-walks from heading
                ``leader_heading`` [rad] (also in ``keep``).
            offset: formation offset of the follower, (2,) [m].
            follower: follower position, (2,) [m].
            others: other robots' positions, (j, 2) [m], j <= n_others; each holds its place
                relative to the leader as its slot.
            obstacles: cylinders, rows (x, y, radius), (k, 3) [m], k <= n_obstacles.
            follower_velocity: the follower's initial velocity, (2,) [m/s].

        Returns:
            The episode's first observation, (d,) float32 (also in :attr:`last_obs`).
        """
        if not self._started:
            raise RuntimeError("call reset() before set_layout()")
        cfg, m = self.cfg, self._m
        lead = np.asarray(leader, dtype=np.float64).reshape(2)
        oth = np.asarray(others, dtype=np.float64).reshape(-1, 2)
        obst = np.asarray(obstacles, dtype=np.float64).reshape(-1, 3)
        if len(oth) > m or len(obst) > self._k:
            raise ValueError(f"at most {m} other robots and {self._k} obstacles")
        self._bodies[i] = _OUTSIDE
        self._radii[i] = cfg.robot_radius
        self._active[i] = False
        self._active[i, 0] = True
        self._bodies[i, 0] = lead
        self._bodies[i, 1 : 1 + len(oth)] = oth
        self._active[i, 1 : 1 + len(oth)] = True
        self._others_slot[i] = np.arange(m) < len(oth)
        self._others_offset[i] = 0.0
        self._others_offset[i, : len(oth)] = oth - lead
        k0 = 1 + m
        self._bodies[i, k0 : k0 + len(obst)] = obst[:, :2]
        self._radii[i, k0 : k0 + len(obst)] = obst[:, 2]
        self._active[i, k0 : k0 + len(obst)] = True
        off = np.asarray(offset, dtype=np.float64).reshape(2)
        self._offset[i] = off
        self._follower[i] = np.asarray(follower, dtype=np.float64).reshape(2)
        self._vel[i] = 0.0
        self._vel[i, 0] = np.asarray(follower_velocity, dtype=np.float64).reshape(2)
        lvel = cfg.leader_speed * np.array([math.cos(leader_heading), math.sin(leader_heading)])
        self._leader_vel[i] = lvel
        self._leader_heading[i] = leader_heading
        arena = np.array([cfg.arena_width, cfg.arena_height])
        lo = cfg.wall_margin + np.maximum(0.0, -off)
        self._leader_lo[i] = lo
        self._leader_hi[i] = np.maximum(arena - cfg.wall_margin - np.maximum(0.0, off), lo)
        self._path_kind[i] = PATH_KINDS.index("random")
        self._steps[i] = 0
        self._return[i] = 0.0
        keep = cfg.task == "keep"
        self._vel_est[i] = lvel if keep else 0.0
        self._vel_init[i] = keep
        rows = np.array([i])
        self._sense(rows, self._bodies[rows] - self._follower[rows][:, None, :], fill=True)
        self._observe(rows)
        return self._obs[i].copy()

    # -------------------------------------------------------------------------------------------
    # The runtime's slow path
    # -------------------------------------------------------------------------------------------

    def observations(self) -> list[Observation]:
        """What every follower sees now, as runtime :class:`Observation` objects.

        Built with :func:`build_observation` from the same (noisy, delayed) measurements as the
        observation vector: bodies in the order leader, other robots, cylinders (missing ones
        left out), the leader as ``reference_index`` 0 with the estimated reference velocity,
        the follower's true velocity as its own velocity (the runtime models it from its
        commands), mode ``reaching`` or ``keeping`` by task.
        """
        cfg = self.cfg
        out: list[Observation] = []
        for i in range(self.n_envs):
            vis = self._cur_vis[i]
            rel = self._cur_rel[i]
            out.append(
                build_observation(
                    rel[0],
                    self._offset[i],
                    rel[vis],
                    self._radii[i][vis],
                    static=self._static[i][vis],
                    reference_index=0,
                    reference_velocity=self._cur_vel[i],
                    own_velocity=self._vel[i, 0],
                    mode=self.mode,
                    dt=cfg.dt,
                    speed=cfg.speed,
                    safety_distance=cfg.safety_distance,
                    robot_radius=cfg.robot_radius,
                )
            )
        return out

    # -------------------------------------------------------------------------------------------
    # Dynamics
    # -------------------------------------------------------------------------------------------

    def _random_walk_leader(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(heading [rad], velocity (n, 2) [m/s], new position (n, 2) [m]) of the random walk."""
        cfg = self.cfg
        pos = self._bodies[:, 0]
        h = self._leader_heading
        if cfg.leader_turn_std > 0:
            h = h + cfg.leader_turn_std * math.sqrt(cfg.dt) * self._rng_motion.standard_normal(
                len(h)
            )
        c, s = np.cos(h), np.sin(h)
        if self._k and cfg.task == "reach":
            # Turn back from the cylinder whose clearance the leader or its target point violates
            # most steeply: mirror the heading about that surface normal.
            centres = self._bodies[:, None, 1 + self._m :]  # (n, 1, k, 2)
            points = np.stack([pos, pos + self._offset], axis=1)[:, :, None, :]  # (n, 2, 1, 2)
            diff = points - centres
            dist = np.maximum(np.hypot(diff[..., 0], diff[..., 1]), 1e-9)  # (n, 2, k)
            nx, ny = diff[..., 0] / dist, diff[..., 1] / dist
            dot = c[:, None, None] * nx + s[:, None, None] * ny
            clear = self._radii[:, None, 1 + self._m :] + cfg.robot_radius + _SPAWN_GAP
            hit = self._active[:, None, 1 + self._m :] & (dist < clear) & (dot < 0)
            score = np.where(hit, dot, 0.0).reshape(len(h), -1)
            worst = np.argmin(score, axis=1)[:, None]
            d = np.take_along_axis(score, worst, axis=1)[:, 0]
            wx = np.take_along_axis(nx.reshape(len(h), -1), worst, axis=1)[:, 0]
            wy = np.take_along_axis(ny.reshape(len(h), -1), worst, axis=1)[:, 0]
            c = c - 2.0 * d * wx
            s = s - 2.0 * d * wy
        lo, hi = self._leader_lo, self._leader_hi
        c = np.where(
            ((pos[:, 0] <= lo[:, 0]) & (c < 0)) | ((pos[:, 0] >= hi[:, 0]) & (c > 0)), -c, c
        )
        s = np.where(
            ((pos[:, 1] <= lo[:, 1]) & (s < 0)) | ((pos[:, 1] >= hi[:, 1]) & (s > 0)), -s, s
        )
        vel = cfg.leader_speed * np.stack([c, s], axis=1)
        return np.arctan2(s, c), vel, pos + vel * cfg.dt

    def _move_leader(self) -> None:
        heading, vel, pos = self._random_walk_leader()
        if self.cfg.task == "keep":
            walk = self._path_kind == 2
            size = self._path_size
            step = self.cfg.leader_speed * self.cfg.dt * self._path_dir
            perimeter = np.where(self._path_kind == 0, 2.0 * math.pi, 8.0 * size)
            perimeter = np.where(self._path_kind == 3, self._poly.length, perimeter)
            ds = np.where(self._path_kind == 0, step / size, step)
            self._path_s = np.where(walk, self._path_s, np.mod(self._path_s + ds, perimeter))
            ppos, pvel = self._path_state(
                self._path_kind, self._path_center, size, self._path_dir, self._path_s
            )
            pos = np.where(walk[:, None], pos, ppos)
            vel = np.where(walk[:, None], vel, pvel)
        self._leader_heading = heading
        self._leader_vel = vel
        self._bodies[:, 0] = pos

    def _path_state(
        self,
        kind: IntArray,
        center: FloatArray,
        size: FloatArray,
        direction: FloatArray,
        s: FloatArray,
    ) -> tuple[FloatArray, FloatArray]:
        """Leader position and velocity on circle / square / polyline paths (see _path_rows)."""
        pos, vel = _path_rows(kind, center, size, direction, s, self.cfg.leader_speed)
        poly = kind == 3
        if poly.any():
            ppos, tangent = self._poly.sample(s[poly])
            pos[poly] = ppos
            vel[poly] = self.cfg.leader_speed * direction[poly, None] * tangent
        return pos, vel

    def _others_command(self) -> FloatArray:
        """Velocity commands of the other robots, (n, n_others, 2) [m/s, world frame]."""
        cfg = self.cfg
        m = self._m
        if m == 0:
            return np.zeros((self.n_envs, 0, 2))
        pos = self._bodies[:, 1 : 1 + m]
        err = self._bodies[:, None, 0] + self._others_offset - pos
        slot = self._leader_vel[:, None, :] + cfg.others_gain * err
        norm = np.hypot(slot[..., 0], slot[..., 1])
        slot *= np.minimum(1.0, cfg.speed / np.maximum(norm, 1e-12))[..., None]
        # The walk is drawn for every robot every step (a policy-independent amount of noise).
        h = self._others_heading
        if cfg.leader_turn_std > 0:
            noise = self._rng_motion.standard_normal(h.shape)
            h = h + cfg.leader_turn_std * math.sqrt(cfg.dt) * noise
        c, s = np.cos(h), np.sin(h)
        lo = cfg.robot_radius + _SPAWN_GAP
        hx, hy = cfg.arena_width - lo, cfg.arena_height - lo
        c = np.where(((pos[..., 0] <= lo) & (c < 0)) | ((pos[..., 0] >= hx) & (c > 0)), -c, c)
        s = np.where(((pos[..., 1] <= lo) & (s < 0)) | ((pos[..., 1] >= hy) & (s > 0)), -s, s)
        self._others_heading = np.arctan2(s, c)
        walk = cfg.others_walk_speed * np.stack([c, s], axis=-1)
        cmd = np.where(self._others_slot[..., None], slot, walk)
        if cfg.others_yield:
            to_f = self._follower[:, None, :] - pos
            dist = np.maximum(np.hypot(to_f[..., 0], to_f[..., 1]), 1e-9)
            closing = (cmd[..., 0] * to_f[..., 0] + cmd[..., 1] * to_f[..., 1]) / dist
            cut = np.where((dist < cfg.yield_radius) & (closing > 0), closing / dist, 0.0)
            cmd = cmd - cut[..., None] * to_f
        out: FloatArray = np.where(self._active[:, 1 : 1 + m, None], cmd, 0.0)
        return out

    def _move_robots(self, follower_cmd: FloatArray, others_cmd: FloatArray) -> None:
        cfg = self.cfg
        m = self._m
        others = self._bodies[:, 1 : 1 + m]
        if not cfg.velocity_lag:
            self._vel[:, 0] = follower_cmd
            self._vel[:, 1:] = others_cmd
            self._follower += follower_cmd * cfg.dt
            others += others_cmd * cfg.dt
            return
        h = cfg.dt / cfg.lag_substeps
        cmd = np.concatenate([follower_cmd[:, None, :], others_cmd], axis=1).reshape(-1, 2)
        v = self._vel.reshape(-1, 2)
        for _ in range(cfg.lag_substeps):
            v = velocity_loop_step(v, cmd, h, cfg.tau, cfg.accel_limit)
            vv = v.reshape(self.n_envs, 1 + m, 2)
            self._follower += vv[:, 0] * h
            others += vv[:, 1:] * h
        self._vel = v.reshape(self.n_envs, 1 + m, 2)

    def _true_nearest(self) -> tuple[FloatArray, BoolArray]:
        """The two nearest bodies by true surface distance: vectors (n, 2, 2) [m] and whether
        they exist (n, 2)."""
        rel = self._bodies - self._follower[:, None, :]
        idx, ok = _two_nearest(rel, self._radii, self._active)
        near = np.take_along_axis(rel, idx[..., None], axis=1)
        return near, ok

    # -------------------------------------------------------------------------------------------
    # Sensing and features
    # -------------------------------------------------------------------------------------------

    def _sense(self, idx: slice | IntArray, rel: FloatArray, fill: bool = False) -> None:
        """Measure the true vectors ``rel`` (k, B, 2) of envs ``idx``, update the reference
        velocity estimate and push the measurement into the delay buffer (all slots when
        ``fill``: a new episode, whose noise comes from the episode-start stream)."""
        rng = self._rng if fill else self._rng_sense
        if self._noisy:
            dist = np.hypot(rel[..., 0], rel[..., 1])
            bearing = np.arctan2(rel[..., 1], rel[..., 0])
            bs = self._bearing_std[idx][:, None]
            ds = self._distance_std[idx][:, None]
            bearing = bearing + bs * rng.standard_normal(bearing.shape)
            dist = np.abs(dist + ds * rng.standard_normal(dist.shape))
            rel = np.stack([dist * np.cos(bearing), dist * np.sin(bearing)], axis=-1)
        vis = self._active[idx].copy()
        if self.cfg.dropout > 0:
            keep = rng.random((vis.shape[0], vis.shape[1] - 1)) >= self._dropout[idx][:, None]
            vis[:, 1:] &= keep
        ref = rel[:, 0]
        if not fill:
            own = self._follower[idx] - self._follower_prev[idx]
            raw = (ref - self._ref_prev[idx] + own) / self.cfg.dt
            est = self._vel_est[idx]
            init = self._vel_init[idx][:, None]
            self._vel_est[idx] = np.where(init, est + self._beta * (raw - est), raw)
            self._vel_init[idx] = True
        self._ref_prev[idx] = ref
        self._follower_prev[idx] = self._follower[idx]
        if fill:
            self._buf_rel[:, idx] = rel
            self._buf_vis[:, idx] = vis
            self._buf_vel[:, idx] = self._vel_est[idx]
        else:
            depth = self.cfg.delay_steps + 1
            self._ptr = (self._ptr + 1) % depth
            self._buf_rel[self._ptr] = rel
            self._buf_vis[self._ptr] = vis
            self._buf_vel[self._ptr] = self._vel_est

    def _observe(self, idx: slice | IntArray) -> None:
        """Set what envs ``idx`` see (the delayed measurement), their raw features and obs."""
        depth = self.cfg.delay_steps + 1
        if depth == 1:
            rel, vis, vel = self._buf_rel[0, idx], self._buf_vis[0, idx], self._buf_vel[0, idx]
        elif not self.cfg.randomize_sensing:
            slot = (self._ptr - self.cfg.delay_steps) % depth
            rel, vis, vel = (
                self._buf_rel[slot, idx],
                self._buf_vis[slot, idx],
                self._buf_vel[slot, idx],
            )
        else:
            envs = np.arange(self.n_envs)[idx]
            slots = (self._ptr - self._delay[envs]) % depth
            rel, vis, vel = (
                self._buf_rel[slots, envs],
                self._buf_vis[slots, envs],
                self._buf_vel[slots, envs],
            )
        self._cur_rel[idx] = rel
        self._cur_vis[idx] = vis
        self._cur_vel[idx] = vel
        raw = _raw_features(rel, vis, self._radii[idx], self._offset[idx], vel, self.cfg.state)
        self._raw[idx] = raw
        cfg = self.cfg
        if cfg.shield:
            mask = shield_masks(
                rel,
                self._radii[idx],
                vis,
                self._static[idx],
                vel,
                self._vel[idx, 0],
                dt=cfg.dt,
                speed=cfg.speed,
                safety_distance=cfg.safety_distance,
                robot_radius=cfg.robot_radius,
                params=cfg.shield_params,
            )
            self._mask[idx] = mask
            self._obs[idx] = with_mask(encode(raw, cfg.encoding), mask)
        else:
            self._obs[idx] = encode(raw, cfg.encoding)

    # -------------------------------------------------------------------------------------------
    # Episode starts
    # -------------------------------------------------------------------------------------------

    def _draw_offsets(self, count: int) -> tuple[FloatArray, FloatArray, BoolArray, IntArray]:
        """Offsets of ``count`` new episodes: follower (count, 2), others' slots
        (count, n_others, 2), whether each other robot has a slot, number of other robots."""
        cfg, rng, m = self.cfg, self._rng, self._m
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
            offset[rows] = self._uniform_offsets(len(rows))
            for j in range(m):
                want = rows[j < n_others[rows]]
                placed = np.zeros(len(want), dtype=bool)
                for _ in range(_SPAWN_TRIES):
                    todo = np.flatnonzero(~placed)
                    if not len(todo):
                        break
                    envs = want[todo]
                    cand = self._uniform_offsets(len(envs))
                    ok = np.hypot(*(cand - offset[envs]).T) >= cfg.min_slot_gap
                    for jj in range(j):
                        d = np.hypot(*(cand - slots[envs, jj]).T)
                        ok &= (d >= cfg.min_slot_gap) | ~has_slot[envs, jj]
                    slots[envs[ok], j] = cand[ok]
                    has_slot[envs[ok], j] = True
                    placed[todo[ok]] = True
        return offset, slots, has_slot, n_others

    def _fit_offsets(
        self, offset: FloatArray, slots: FloatArray, has_slot: BoolArray, n_others: IntArray
    ) -> tuple[FloatArray, FloatArray, BoolArray, IntArray]:
        """Offsets of polyline episodes whose target stays ``wall_margin`` inside the arena
        along the whole given path: infeasible rows are drawn again (up to ``_SPAWN_TRIES``
        times), and what still does not fit is moved to the nearest offset that does."""
        cfg = self.cfg
        arena = np.array([cfg.arena_width, cfg.arena_height])
        lo = cfg.wall_margin - self._poly.points.min(axis=0)
        hi = arena - cfg.wall_margin - self._poly.points.max(axis=0)

        def bad(o: FloatArray) -> BoolArray:
            out: BoolArray = np.any((o < lo) | (o > hi), axis=1)
            return out

        for _ in range(_SPAWN_TRIES):
            redo = np.flatnonzero(bad(offset))
            if not len(redo):
                break
            o, sl, hs, no = self._draw_offsets(len(redo))
            offset[redo], slots[redo], has_slot[redo], n_others[redo] = o, sl, hs, no
        offset = np.clip(offset, lo, np.maximum(hi, lo))
        return offset, slots, has_slot, n_others

    def _uniform_offsets(self, count: int) -> FloatArray:
        lo, hi = self.cfg.offset_range
        rho = self._rng.uniform(lo, hi, size=count)
        phi = self._rng.uniform(-math.pi, math.pi, size=count)
        return rho[:, None] * np.stack([np.cos(phi), np.sin(phi)], axis=1)

    def _reset_envs(self, idx: IntArray) -> None:
        """Start new episodes in envs ``idx`` (state, sensing, delay buffer, observation)."""
        cfg, rng = self.cfg, self._rng
        count, m = len(idx), self._m
        w, hgt, r = cfg.arena_width, cfg.arena_height, cfg.robot_radius
        arena = np.array([w, hgt])
        offset, slots, has_slot, n_others = self._draw_offsets(count)
        margin = cfg.wall_margin
        lo = margin + np.maximum(0.0, -offset)
        hi = np.maximum(arena - margin - np.maximum(0.0, offset), lo)
        leader = lo + rng.random((count, 2)) * (hi - lo)
        heading = rng.uniform(-math.pi, math.pi, size=count)
        lvel = cfg.leader_speed * np.stack([np.cos(heading), np.sin(heading)], axis=1)
        kind = np.full(count, 2, dtype=np.int64)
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
            poly = kind == 3  # the given polyline: its own place, in its own direction
            s = np.where(poly, rng.uniform(0.0, self._poly.length, size=count), s)
            direction = np.where(poly, 1.0, direction)
            if poly.any():
                rows = np.flatnonzero(poly)
                drawn = self._fit_offsets(offset[rows], slots[rows], has_slot[rows], n_others[rows])
                offset[rows], slots[rows], has_slot[rows], n_others[rows] = drawn
        bodies = np.full((count, self._b, 2), _OUTSIDE)
        radii = np.full((count, self._b), r)
        active = np.zeros((count, self._b), dtype=bool)
        active[:, 0] = True
        target = leader + offset

        if cfg.task == "reach":
            bodies[:, 0] = leader
            follower = self._place_follower(target, leader)
            vel_f = np.zeros((count, 2))
            self._place_obstacles(bodies, radii, active, follower, target)
            others_slot = self._place_others(
                bodies, radii, active, follower, target, slots, has_slot, n_others
            )
        else:
            # Kinematic start on the path (random-walk rows keep the drawn leader).
            ppos, pvel = self._path_state(kind, center, size, direction, s)
            walk = (kind == 2)[:, None]
            leader = np.where(walk, leader, ppos)
            lvel = np.where(walk, lvel, pvel)
            bodies[:, 0] = leader
            target = leader + offset
            follower = target.copy()
            vel_f = lvel.copy()
            j = np.arange(m)[None, :]
            present = has_slot & (j < n_others[:, None])
            bodies[:, 1 : 1 + m] = np.where(
                present[..., None], leader[:, None, :] + slots, _OUTSIDE
            )
            active[:, 1 : 1 + m] = present
            others_slot = present
        vel = np.zeros((count, 1 + m, 2))
        vel[:, 0] = vel_f
        if cfg.task == "keep":
            vel[:, 1:] = np.where(others_slot[..., None], lvel[:, None, :], 0.0)

        self._bodies[idx], self._radii[idx], self._active[idx] = bodies, radii, active
        self._follower[idx], self._vel[idx], self._offset[idx] = follower, vel, offset
        self._leader_vel[idx], self._leader_heading[idx] = lvel, np.arctan2(lvel[:, 1], lvel[:, 0])
        self._leader_lo[idx], self._leader_hi[idx] = lo, hi
        self._path_kind[idx], self._path_center[idx] = kind, center
        self._path_size[idx], self._path_dir[idx], self._path_s[idx] = size, direction, s
        self._others_slot[idx], self._others_offset[idx] = others_slot, slots
        self._others_heading[idx] = rng.uniform(-math.pi, math.pi, size=(count, m))
        self._steps[idx] = 0
        self._return[idx] = 0.0
        if cfg.randomize_sensing:
            self._bearing_std[idx] = rng.uniform(0.0, cfg.bearing_noise, size=count)
            self._distance_std[idx] = rng.uniform(0.0, cfg.distance_noise, size=count)
            self._dropout[idx] = rng.uniform(0.0, cfg.dropout, size=count)
            self._delay[idx] = rng.integers(0, cfg.delay_steps + 1, size=count)
        keep = cfg.task == "keep"
        self._vel_est[idx] = lvel if keep else 0.0
        self._vel_init[idx] = keep
        self._sense(idx, bodies - follower[:, None, :], fill=True)
        self._observe(idx)

    def _place_follower(self, target: FloatArray, leader: FloatArray) -> FloatArray:
        cfg, rng = self.cfg, self._rng
        r = cfg.robot_radius
        edge = r + _SPAWN_GAP
        out = target + np.array([cfg.reach_distance[0], 0.0])
        todo = np.arange(len(target))
        for _ in range(4 * _SPAWN_TRIES):
            dist = rng.uniform(*cfg.reach_distance, size=len(todo))
            phi = rng.uniform(-math.pi, math.pi, size=len(todo))
            cand = target[todo] + dist[:, None] * np.stack([np.cos(phi), np.sin(phi)], axis=1)
            ok = (
                (cand[:, 0] >= edge)
                & (cand[:, 0] <= cfg.arena_width - edge)
                & (cand[:, 1] >= edge)
                & (cand[:, 1] <= cfg.arena_height - edge)
                & (np.hypot(*(cand - leader[todo]).T) > 2 * r + _SPAWN_GAP)
            )
            out[todo[ok]] = cand[ok]
            todo = todo[~ok]
            if not len(todo):
                break
        return out

    def _place_obstacles(
        self,
        bodies: FloatArray,
        radii: FloatArray,
        active: BoolArray,
        follower: FloatArray,
        target: FloatArray,
    ) -> None:
        """Put 0..n_obstacles cylinders into the rows of ``bodies``/``radii``/``active``."""
        cfg, rng = self.cfg, self._rng
        k0 = 1 + self._m
        count = len(follower)
        r = cfg.robot_radius
        n_obst = rng.integers(0, self._k + 1, size=count)
        for j in range(self._k):
            col = k0 + j
            want = np.flatnonzero(j < n_obst)
            rad = rng.uniform(*cfg.obstacle_radius, size=len(want))
            on_path = rng.random(len(want)) < cfg.obstacle_on_path_prob
            todo = np.arange(len(want))
            for attempt in range(_SPAWN_TRIES):
                envs = want[todo]
                rr = rad[todo]
                cand = rng.random((len(envs), 2)) * np.array([cfg.arena_width, cfg.arena_height])
                path = on_path[todo] & (attempt < _SPAWN_TRIES // 2)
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
                gap = rr + r + 2 * _SPAWN_GAP
                for p in (bodies[envs, 0], follower[envs], target[envs]):
                    ok &= np.hypot(*(cand - p).T) > gap
                ok &= _clear(
                    cand,
                    bodies[envs, k0:col],
                    radii[envs, k0:col] + rr[:, None],
                    active[envs, k0:col],
                    2 * r + _SPAWN_GAP,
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
        cfg, rng = self.cfg, self._rng
        count = len(follower)
        r = cfg.robot_radius
        edge = r + _SPAWN_GAP
        span = np.array([cfg.arena_width - 2 * edge, cfg.arena_height - 2 * edge])
        for j in range(self._m):
            col = 1 + j
            todo = np.flatnonzero(j < n_others)
            for _ in range(_SPAWN_TRIES):
                cand = edge + rng.random((len(todo), 2)) * span
                ok = np.hypot(*(cand - follower[todo]).T) > 2 * r + 2 * _SPAWN_GAP
                ok &= np.hypot(*(cand - target[todo]).T) > 2 * r + _SPAWN_GAP
                ok &= _clear(cand, bodies[todo], radii[todo] + r, active[todo], _SPAWN_GAP)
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


class _PolylinePath:
    """A closed polyline parametrised by arc length, sampled in bulk (as
    :meth:`swarm.trajectory.Polyline.sample`: from the first vertex, wrapping, the closing
    segment last)."""

    def __init__(self, points: ArrayLike) -> None:
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if len(pts) < 2:
            pts = np.array([[0.0, 0.0], [1.0, 0.0]])  # unused placeholder
        self.points = pts
        seg = np.roll(pts, -1, axis=0) - pts
        self.seg_len = np.hypot(seg[:, 0], seg[:, 1])
        self.dirs = seg / np.maximum(self.seg_len, 1e-12)[:, None]
        self.cum = np.concatenate(([0.0], np.cumsum(self.seg_len)))
        self.length = float(self.cum[-1])

    def sample(self, s: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Points (n, 2) [m] and unit tangents (n, 2) at arc lengths ``s`` (n,) [m]."""
        u = np.mod(s, self.length)
        i = np.clip(np.searchsorted(self.cum, u, side="right") - 1, 0, len(self.points) - 1)
        along = np.clip(u - self.cum[i], 0.0, self.seg_len[i])
        return self.points[i] + along[:, None] * self.dirs[i], self.dirs[i].copy()


def _path_rows(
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
    is_circle = (kind == 0)[:, None]
    return np.where(is_circle, circle_pos, square_pos), np.where(is_circle, circle_vel, square_vel)


def _two_nearest(
    rel: FloatArray, radii: FloatArray, present: BoolArray
) -> tuple[IntArray, BoolArray]:
    """Indices (n, 2) of the two nearest present bodies by surface distance (``|rel| - radius``,
    ties to the lower index, as a stable sort) and whether each exists (n, 2)."""
    n, b = present.shape
    sd = np.where(present, np.hypot(rel[..., 0], rel[..., 1]) - radii, np.inf)
    rows = np.arange(n)
    first = np.argmin(sd, axis=1)
    ok1 = present[rows, first]
    if b < 2:
        return np.stack([first, first], axis=1), np.stack([ok1, np.zeros(n, dtype=bool)], axis=1)
    sd[rows, first] = np.inf
    second = np.argmin(sd, axis=1)
    ok2 = present[rows, second] & (second != first)
    return np.stack([first, second], axis=1), np.stack([ok1, ok2], axis=1)


def _raw_features(
    rel: FloatArray,
    present: BoolArray,
    radii: FloatArray,
    offset: FloatArray,
    ref_velocity: FloatArray,
    kind: str,
    far: float = DEFAULT_FAR,
) -> FloatArray:
    """Vectorised :func:`paper_features` / :func:`extended_features` of measured bodies.

    Args:
        rel: vectors follower -> bodies, (n, B, 2) [m, world frame]; row 0 is the reference.
        present: which bodies are sensed, (n, B).
        radii: body radii, (n, B) [m].
        offset: formation offsets, (n, 2) [m].
        ref_velocity: estimated reference velocities, (n, 2) [m/s].
        kind: ``paper`` or ``extended``.
        far: distance of the placeholder of a missing obstacle [m].

    Returns:
        (n, 8) or (n, 10) raw states [m, m/s, world frame].
    """
    n = rel.shape[0]
    ref = rel[:, 0]
    target = ref + offset
    idx, ok = _two_nearest(rel, radii, present)
    near = np.take_along_axis(rel, idx[..., None], axis=1)
    norm = np.hypot(target[:, 0], target[:, 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        placeholder = np.where(
            (norm < 1e-9)[:, None],
            np.array([-far, 0.0]),
            -far * target / norm[:, None],
        )
    near = np.where(ok[..., None], near, placeholder[:, None, :])
    out = np.empty((n, state_size(kind)))
    out[:, 0:2] = ref
    out[:, 2:4] = target
    out[:, 4:8] = near.reshape(n, 4)
    if kind == "extended":
        out[:, 8:10] = ref_velocity
    return out


def heading_to_target_actions(env: FormationEnv) -> IntArray:
    """The heading best aligned with each follower's sensed target vector, (n,) int."""
    target = env.raw_features[:, 2:4]
    actions: IntArray = np.argmax(target @ HEADINGS.T, axis=1).astype(np.int64)
    return actions


def baseline_actions(env: FormationEnv, policy: BaselinePolicy | None = None) -> IntArray:
    """Actions of :class:`~swarm.policy.baseline.BaselinePolicy` on every environment, (n,).

    The slow path: one runtime :class:`Observation` per env (:meth:`FormationEnv.observations`).
    """
    pol = policy if policy is not None else BaselinePolicy()
    return np.array([pol.act(obs) for obs in env.observations()], dtype=np.int64)


def first_episodes(
    env: FormationEnv,
    act: Callable[[FormationEnv], ArrayLike],
    seed: int | None = None,
) -> Outcomes:
    """Reset ``env`` (with ``seed``) and run until every env has finished one episode.

    Every env contributes exactly its first episode, so the set of scenarios is fixed by the
    seed and short episodes are not over-represented. ``act(env)`` returns (n,) actions for the
    current state (e.g. :func:`baseline_actions`, or a network applied to ``env.last_obs``).
    """
    env.reset(seed=seed)
    n, steps_max = env.n_envs, env.cfg.max_steps
    finished = np.zeros(n, dtype=bool)
    success = np.zeros(n, dtype=bool)
    collision = np.zeros(n, dtype=bool)
    timeout = np.zeros(n, dtype=bool)
    steps = np.zeros(n, dtype=np.int64)
    distances = np.full((steps_max, n), np.nan)
    for t in range(steps_max):
        _, _, terminated, truncated, info = env.step(np.asarray(act(env), dtype=np.int64))
        live = ~finished
        distances[t, live] = info["target_distance"][live]
        ended = (terminated | truncated) & live
        success[ended] = info["success"][ended]
        collision[ended] = info["collision"][ended]
        timeout[ended] = truncated[ended]
        steps[ended] = info["episode_steps"][ended]
        finished |= ended
        if finished.all():
            break
    with np.errstate(invalid="ignore"):
        mean_distance = np.nanmean(distances, axis=0)
    return Outcomes(success, collision, timeout, steps, mean_distance, distances)
