"""The policy interface and the observation every follower policy sees.

Conventions: world frame (x right, y up), metres, seconds, radians. Every vector in an
:class:`Observation` points *from the follower* to the thing it names, so the follower sits at the
origin; velocities are absolute (world frame), not relative.

The same :class:`Observation` feeds the classical :class:`~swarm.policy.baseline.BaselinePolicy`
and the learned Double-DQN policies, which see it through :func:`paper_features` (8 numbers, as
in the source paper) or :func:`extended_features` (10 numbers). Training environments build
observations with :func:`build_observation`, the follower process with
:class:`~swarm.follower.FollowerController`, so both featurise identically.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm.geometry import as_vector2
from swarm.robot import RobotSpec

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

PolicyMode = Literal["reach", "keep"]
"""The two control modes a policy acts in (``lost`` never reaches a policy)."""

POLICY_MODES: tuple[PolicyMode, ...] = ("reach", "keep")

DEFAULT_FAR = 5.0
"""Distance [m] of the placeholder for a missing obstacle in the features: beyond any sensing
range and any arena side of the default setup (2.5 m x 2 m), so it looks like "nothing there"."""

PAPER_N_OBSTACLES = 2
"""Number of nearest obstacles in the paper's 8-number input."""


def _vec(x: ArrayLike, name: str) -> FloatArray:
    a = as_vector2(x, name)
    a.setflags(write=False)
    return a


def _frozen(a: NDArray[np.generic]) -> NDArray[np.generic]:
    a.setflags(write=False)
    return a


def _check_bodies(obstacles: FloatArray, radii: FloatArray, velocities: FloatArray) -> None:
    """ValueError unless the bodies' vectors and velocities are finite and their radii finite
    and >= 0 (shapes already checked)."""
    if not (np.isfinite(obstacles).all() and np.isfinite(velocities).all()):
        raise ValueError("obstacles and their velocities must be finite")
    if not (np.isfinite(radii).all() and (radii >= 0).all()):
        raise ValueError("obstacle_radii must be finite and >= 0")


def _check_mode(mode: str) -> None:
    if mode not in POLICY_MODES:
        raise ValueError(f"mode must be one of {POLICY_MODES}, got {mode!r}")


@dataclass(frozen=True, eq=False)
class Observation:
    """What a follower knows at one control tick, relative to itself (it sits at the origin).

    All arrays are converted to float64 (bool for ``obstacle_static``), validated and made
    read-only. ``obstacles`` is sorted by surface distance (centre distance minus the body's
    radius), nearest first; the parallel arrays follow the same order.
    """

    reference: FloatArray
    """Vector from self to the reference robot's centre, shape (2,) [m, world frame]."""
    target: FloatArray
    """Vector from self to the target point (reference + formation offset), (2,) [m, world]."""
    obstacles: FloatArray
    """Vectors from self to the centres of ALL other sensed bodies, shape (k, 2), k >= 0
    [m, world frame]: robots (the reference and the other followers are dynamic obstacles) and
    static cylinders, sorted by surface distance."""
    obstacle_radii: FloatArray
    """Radius of each body in ``obstacles``, shape (k,) [m]."""
    reference_velocity: FloatArray
    """The follower's own estimate of the reference's velocity, (2,) [m/s, world frame]."""
    own_velocity: FloatArray
    """The follower's estimate of its own (lagging) velocity, (2,) [m/s, world frame]."""
    mode: PolicyMode
    """Control mode: ``reaching`` (approach the target, avoid obstacles) or ``keeping``."""
    dt: float
    """Control period [s]: the action is held this long (:attr:`RobotSpec.dt`)."""
    speed: float = RobotSpec().speed
    """Magnitude of every action's velocity [m/s] (:attr:`RobotSpec.speed`)."""
    safety_distance: float = RobotSpec().safety_distance
    """Centre-to-centre distance [m] below which a robot is too close (see the baseline)."""
    obstacle_static: BoolArray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    """Per body of ``obstacles``: True for a static cylinder, False for a robot, shape (k,).
    Empty (the default) means: every body is a robot."""
    obstacle_velocities: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))
    """Per body of ``obstacles``: its assumed velocity, shape (k, 2) [m/s, world frame].
    Empty (the default) means: all at rest."""
    robot_radius: float = RobotSpec().radius
    """Radius of the follower itself [m]."""
    walls: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))
    """Vectors self -> the nearest point of each wall it is told of, shape (w, 2) [m, world
    frame] (:func:`swarm.policy.shield.wall_clearances`); empty (the default): none. Only the
    shield reads them; they are not bodies and not in any network's state."""

    def __post_init__(self) -> None:
        put = object.__setattr__
        put(self, "reference", _vec(self.reference, "reference"))
        put(self, "target", _vec(self.target, "target"))
        put(self, "reference_velocity", _vec(self.reference_velocity, "reference_velocity"))
        put(self, "own_velocity", _vec(self.own_velocity, "own_velocity"))
        obstacles = np.array(self.obstacles, dtype=np.float64).reshape(-1, 2)
        k = len(obstacles)
        radii = np.array(self.obstacle_radii, dtype=np.float64).reshape(-1)
        static = np.array(self.obstacle_static, dtype=bool).reshape(-1)
        if len(static) == 0:
            static = np.zeros(k, dtype=bool)
        velocities = np.array(self.obstacle_velocities, dtype=np.float64).reshape(-1, 2)
        if len(velocities) == 0:
            velocities = np.zeros((k, 2))
        for name, arr in (("obstacle_radii", radii), ("obstacle_static", static)):
            if len(arr) != k:
                raise ValueError(f"{name}: {len(arr)} values for {k} obstacles")
        if len(velocities) != k:
            raise ValueError(f"obstacle_velocities: {len(velocities)} rows for {k} obstacles")
        _check_bodies(obstacles, radii, velocities)
        walls = _walls(self.walls)
        put(self, "walls", _frozen(walls))
        put(self, "obstacles", _frozen(obstacles))
        put(self, "obstacle_radii", _frozen(radii))
        put(self, "obstacle_static", _frozen(static))
        put(self, "obstacle_velocities", _frozen(velocities))
        _check_mode(self.mode)
        for name in ("dt", "speed", "safety_distance"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value}")
        if not (math.isfinite(self.robot_radius) and self.robot_radius >= 0):
            raise ValueError(f"robot_radius must be >= 0, got {self.robot_radius}")

    @classmethod
    def _owned(cls, **fields: object) -> Observation:
        """An observation of arrays that its caller made for it and checked (float64 and bool
        of the right shapes, finite, radii >= 0, referenced nowhere else): made read-only in
        place, without :meth:`__post_init__`'s copies and checks (what
        :func:`build_observation` gives it, 66 -> 55 µs per call; every other caller goes
        through the checks)."""
        out = object.__new__(cls)
        put = object.__setattr__
        for name, value in fields.items():
            if isinstance(value, np.ndarray):
                value.setflags(write=False)
            put(out, name, value)
        return out

    def with_mode(self, mode: PolicyMode) -> Observation:
        """This observation in control mode ``mode`` (its arrays, validated and read-only,
        are shared; only the mode is checked again)."""
        if mode not in POLICY_MODES:
            raise ValueError(f"mode must be one of {POLICY_MODES}, got {mode!r}")
        out = copy.copy(self)
        object.__setattr__(out, "mode", mode)
        return out

    @property
    def surface_distances(self) -> FloatArray:
        """Centre distance minus each body's radius, shape (k,) [m]; ascending."""
        return np.linalg.norm(self.obstacles, axis=1) - self.obstacle_radii


def surface_order(vectors: FloatArray, radii: FloatArray) -> NDArray[np.intp]:
    """Indices that sort bodies by surface distance (|vector| - radius), nearest first.

    Shapes: ``vectors`` (k, 2) [m], ``radii`` (k,) [m]; stable for ties.
    """
    return np.argsort(np.linalg.norm(vectors, axis=1) - radii, kind="stable")


def build_observation(
    reference: ArrayLike,
    offset: ArrayLike,
    bodies: ArrayLike,
    radii: ArrayLike,
    *,
    static: ArrayLike | None = None,
    reference_index: int | None = None,
    reference_velocity: ArrayLike = (0.0, 0.0),
    own_velocity: ArrayLike = (0.0, 0.0),
    mode: PolicyMode = "reach",
    robot: RobotSpec | None = None,
    velocities: ArrayLike | None = None,
    walls: ArrayLike | None = None,
) -> Observation:
    """Build an :class:`Observation` from unsorted relative measurements.

    Args:
        reference: vector self -> reference robot, (2,) [m, world frame].
        offset: formation offset of self from its reference, (2,) [m, world frame]; the target
            is ``reference + offset``.
        bodies: vectors self -> every other sensed body (the reference included), (k, 2) [m].
        radii: their radii, (k,) [m].
        static: per body, True for a static cylinder (default: all robots).
        reference_index: the row of ``bodies`` that is the reference robot, if sensed; it is
            given ``reference_velocity``, every other body ``velocities`` (default: at rest).
        reference_velocity: estimated reference velocity, (2,) [m/s, world frame].
        own_velocity: estimated own velocity, (2,) [m/s, world frame].
        mode: see :class:`Observation`.
        robot: the follower's robot spec: its control period, speed, safety distance and radius
            go into the observation (default: :class:`~swarm.robot.RobotSpec`'s defaults).
        velocities: estimated velocities of the bodies, (k, 2) [m/s, world frame] (the
            reference's row is replaced by ``reference_velocity``); None: all at rest.
        walls: vectors self -> nearest point of each wall, (w, 2) [m, world frame]; None: none.
    """
    spec = robot if robot is not None else RobotSpec()
    ref = as_vector2(reference, "reference")
    target = ref + as_vector2(offset, "offset")
    ref_velocity = as_vector2(reference_velocity, "reference_velocity")
    own = as_vector2(own_velocity, "own_velocity")
    vecs = np.asarray(bodies, dtype=np.float64).reshape(-1, 2)
    rad = np.asarray(radii, dtype=np.float64).reshape(-1)
    k = len(vecs)
    if len(rad) != k:
        raise ValueError(f"radii: {len(rad)} values for {k} bodies")
    stat = np.zeros(k, dtype=bool) if static is None else np.asarray(static, dtype=bool)
    if stat.shape != (k,):
        raise ValueError(f"static: shape {stat.shape} for {k} bodies")
    _check_mode(mode)
    if not (math.isfinite(target[0]) and math.isfinite(target[1])):
        raise ValueError(f"target: not finite: {target}")
    if velocities is None:
        vel = np.zeros((k, 2))
    else:
        vel = np.array(velocities, dtype=np.float64).reshape(-1, 2)
        if len(vel) != k:
            raise ValueError(f"velocities: {len(vel)} rows for {k} bodies")
    if reference_index is not None:
        if not 0 <= reference_index < k:
            raise ValueError(f"reference_index {reference_index} outside 0..{k - 1}")
        vel[reference_index] = ref_velocity
    _check_bodies(vecs, rad, vel)
    wall_vecs = _walls(walls if walls is not None else ())
    order = surface_order(vecs, rad)
    # Every array below is new (indexing by ``order`` copies) and checked above; the spec's
    # numbers are checked by RobotSpec itself.
    return Observation._owned(
        reference=ref,
        target=target,
        obstacles=vecs[order],
        obstacle_radii=rad[order],
        reference_velocity=ref_velocity,
        own_velocity=own,
        mode=mode,
        dt=spec.dt,
        speed=spec.speed,
        safety_distance=spec.safety_distance,
        obstacle_static=stat[order],
        obstacle_velocities=vel[order],
        robot_radius=spec.radius,
        walls=wall_vecs,
    )


def _walls(walls: ArrayLike) -> FloatArray:
    """Wall vectors as a new (w, 2) float64 array; ValueError unless finite."""
    out = np.array(walls, dtype=np.float64).reshape(-1, 2)
    if not np.all(np.isfinite(out)):
        raise ValueError("walls must be finite")
    return out


@dataclass(frozen=True, slots=True)
class Scene:
    """One tick's unsorted view in plain floats: the arguments of :func:`build_observation`.

    The follower process builds this at every control tick (numpy's per-call cost on a handful
    of 2-vectors was most of its CPU); a policy with ``act_scene`` (the learned one) decides on
    it directly, any other one on :meth:`observation`. Frame and units as in
    :class:`Observation`: vectors from the follower [m, world frame], velocities [m/s, world
    frame]. The caller guarantees the shapes (``bodies``, ``radii`` and ``static`` of one
    length); :meth:`check` tests the values as :func:`build_observation` does.
    """

    reference: tuple[float, float]
    """Vector self -> reference robot [m]."""
    offset: tuple[float, float]
    """Formation offset of self from its reference [m]; the target is ``reference + offset``."""
    bodies: tuple[tuple[float, float], ...]
    """Vectors self -> every other sensed body (the reference included), unsorted [m]."""
    radii: tuple[float, ...]
    """Their radii [m]."""
    static: tuple[bool, ...]
    """Per body, True for a static cylinder, False for a robot."""
    reference_index: int | None
    """The entry of ``bodies`` that is the reference robot (it moves with
    ``reference_velocity``, every other body with its entry of ``velocities``), None when not
    among them."""
    reference_velocity: tuple[float, float]
    """Estimated reference velocity [m/s]."""
    own_velocity: tuple[float, float]
    """Estimated own velocity [m/s]."""
    mode: PolicyMode
    """Control mode."""
    robot: RobotSpec
    """The follower's robot: control period, speed, safety distance and radius."""
    velocities: tuple[tuple[float, float], ...] = ()
    """Estimated velocity of each body [m/s] (the reference's entry is replaced by
    ``reference_velocity``); empty: every body but the reference at rest."""
    walls: tuple[tuple[float, float], ...] = ()
    """Vectors self -> the nearest point of each wall it is told of [m] (as
    :attr:`Observation.walls`); empty: none."""

    @property
    def target(self) -> tuple[float, float]:
        """Vector self -> target point, ``reference + offset`` [m]."""
        return self.reference[0] + self.offset[0], self.reference[1] + self.offset[1]

    def check(self) -> None:
        """ValueError unless what :func:`build_observation` checks holds: finite vectors and
        velocities, finite radii >= 0, a known mode, ``reference_index`` among the bodies."""
        numbers = (*self.reference, *self.target, *self.reference_velocity, *self.own_velocity)
        if not all(map(math.isfinite, numbers)):
            raise ValueError(f"scene: not finite: {numbers}")
        for x, y in (*self.bodies, *self.velocities):
            if not (math.isfinite(x) and math.isfinite(y)):
                raise ValueError("obstacles and their velocities must be finite")
        for x, y in self.walls:
            if not (math.isfinite(x) and math.isfinite(y)):
                raise ValueError("walls must be finite")
        if self.velocities and len(self.velocities) != len(self.bodies):
            raise ValueError(
                f"velocities: {len(self.velocities)} rows for {len(self.bodies)} bodies"
            )
        if not all(math.isfinite(r) and r >= 0 for r in self.radii):
            raise ValueError("obstacle_radii must be finite and >= 0")
        _check_mode(self.mode)
        k = len(self.bodies)
        if self.reference_index is not None and not 0 <= self.reference_index < k:
            raise ValueError(f"reference_index {self.reference_index} outside 0..{k - 1}")

    def observation(self) -> Observation:
        """The :class:`Observation` of this scene (:func:`build_observation`)."""
        return build_observation(
            self.reference,
            self.offset,
            self.bodies,
            self.radii,
            static=self.static,
            reference_index=self.reference_index,
            reference_velocity=self.reference_velocity,
            own_velocity=self.own_velocity,
            mode=self.mode,
            robot=self.robot,
            velocities=self.velocities or None,
            walls=self.walls,
        )

    def with_mode(self, mode: PolicyMode) -> Scene:
        """This scene in control mode ``mode``."""
        _check_mode(mode)
        return Scene(
            self.reference,
            self.offset,
            self.bodies,
            self.radii,
            self.static,
            self.reference_index,
            self.reference_velocity,
            self.own_velocity,
            mode,
            self.robot,
            self.velocities,
            self.walls,
        )


def far_placeholder(target: FloatArray, far: float = DEFAULT_FAR) -> FloatArray:
    """The stand-in vector for a missing obstacle, (2,) [m, world frame].

    It lies ``far`` metres from the follower, straight *behind* it as seen from its target
    (``-far * target / |target|``; ``(-far, 0)`` when the target vector is zero). Placing it
    relative to the target rather than along a fixed axis keeps the features rotation
    equivariant (a rotated scene gives rotated features), and behind the follower it never
    stands between the follower and its target.
    """
    n = float(np.hypot(target[0], target[1]))
    if n < 1e-9:
        return np.array([-far, 0.0])
    return -far * np.asarray(target, dtype=np.float64) / n


def paper_features(
    obs: Observation, n_obstacles: int = PAPER_N_OBSTACLES, far: float = DEFAULT_FAR
) -> FloatArray:
    """The source paper's network input: shape (4 + 2 * n_obstacles,), (8,) by default.

    Layout: ``[reference_x, reference_y, target_x, target_y, o1_x, o1_y, o2_x, o2_y]``, all
    vectors from self [m, world frame], unscaled; ``o1``, ``o2`` are the centres of the nearest
    sensed bodies by surface distance (the reference robot included, as it is a dynamic obstacle
    too). Missing obstacles are filled with :func:`far_placeholder` (``far`` metres behind).
    """
    if n_obstacles < 0:
        raise ValueError(f"n_obstacles must be >= 0, got {n_obstacles}")
    out = np.empty(4 + 2 * n_obstacles)
    out[0:2] = obs.reference
    out[2:4] = obs.target
    k = min(n_obstacles, len(obs.obstacles))
    out[4 : 4 + 2 * k] = obs.obstacles[:k].reshape(-1)
    if k < n_obstacles:
        out[4 + 2 * k :] = np.tile(far_placeholder(obs.target, far), n_obstacles - k)
    return out


def extended_features(
    obs: Observation, n_obstacles: int = PAPER_N_OBSTACLES, far: float = DEFAULT_FAR
) -> FloatArray:
    """:func:`paper_features` followed by the reference velocity: shape (10,) by default.

    The last two numbers are ``reference_velocity`` [m/s, world frame], unscaled.
    """
    return np.concatenate([paper_features(obs, n_obstacles, far), obs.reference_velocity])


class Policy(Protocol):
    """A follower policy: an observation in, one of the 8 headings out.

    Gymnasium-like: :meth:`reset` at the start of an episode (and whenever the follower resumes
    after losing its reference), then :meth:`act` once per control tick.
    """

    name: str
    """Short name, used in reports and status."""

    def act(self, obs: Observation) -> int:
        """Action index 0..7: velocity ``speed`` at heading ``index * pi/4`` (world frame)."""
        ...

    def reset(self) -> None:
        """Forget any internal state."""
        ...


def scene_actor(policy: Policy) -> Callable[[Scene], int]:
    """How ``policy`` acts on a :class:`Scene`: its own ``act_scene`` (the learned policy's
    plain-float path), else :meth:`Policy.act` on :meth:`Scene.observation`."""
    fast: Callable[[Scene], int] | None = getattr(policy, "act_scene", None)
    if fast is not None:
        return fast
    return lambda scene: policy.act(scene.observation())
