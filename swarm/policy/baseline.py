"""The classical baseline policy: a safety-filtered potential field and a lag-aware tracker.

World frame (x right, y up), metres, seconds, radians; every vector is relative to the follower
(see :class:`~swarm.policy.base.Observation`). The follower can only command one of the 8
headings at a fixed speed, and its real velocity lags the command through a first-order loop
(time constant ``tau``), so everything below predicts with that model:

    v(t) = u + (v0 - u) * exp(-t / tau)
    p(t) = u * t + (v0 - u) * tau * (1 - exp(-t / tau))       (displacement from now)

for a command ``u`` held from now on, starting at the estimated own velocity ``v0``.

**Safety filter** (both modes). For each heading the follower's path over the next
``lookahead_steps`` control periods is predicted with the lag model (``substeps`` samples per
period). Each body moves with its velocity from ``Observation.obstacle_velocities``: the
follower's controller gives the reference robot its estimated velocity and assumes every other
body at rest (it estimates no other robot's velocity; with lookahead and margins, two followers
that both treat the other as static still stop short, see the tests). A heading is *unsafe* when
any sample comes closer to a body than that body's safe distance:

- a robot (``obstacle_static`` False): ``safety_distance`` centre to centre;
- a static cylinder of radius r: ``r + robot_radius + margin`` with
  ``margin = safety_distance - 2 * robot_radius`` (the same surface gap as between two robots).

The *clearance* of a sample is its centre distance minus the safe distance. If no heading is
safe, the heading with the largest minimum clearance over its path wins (brake and back off).

**Reaching**: among safe headings, the one best aligned (largest cosine) with
attraction + repulsion. The attraction has magnitude ``speed`` and points along the intercept
course: the velocity ``w`` with ``|w| = speed`` for which ``w - v_ref`` points at the target
(constant-bearing pursuit of a moving target; plain pursuit when the reference is faster than
``speed``, or with ``intercept=False``: ``swarm eval --policy pursuit``). The repulsion of
each body whose clearance is below ``influence_radius`` points away from it with magnitude
``repulsion_gain * speed * (1 - clearance / influence_radius)^2`` (clearance clipped at 0),
plus, for bodies ahead, a tangential part ``tangential_gain`` times as large that
steers round the side the attraction already lies on (to the right when dead ahead: two
followers meeting head-on both keep right and pass).

**Keeping**: the target moves with the reference, so the desired velocity is
``v_ref + keeping_gain * e`` (feed-forward plus target-error feedback). For each safe heading
the policy predicts, with the lag model, the target error ``e1`` and own velocity ``v1`` one
control period ahead, and picks the heading minimising ``|v_ref + keeping_gain * e1 - v1|``
(desired velocity clipped to ``keeping_max_speed_fraction * speed * cos(pi/8)``, which the 8
headings can realise on average). Equivalently: the heading whose predicted error, projected
``1/keeping_gain`` seconds further at the post-step velocities, is smallest. Switching between
neighbouring headings then acts like a sigma-delta modulator whose mean is the desired velocity,
smoothed by the robot's own lag.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from swarm.geometry import HEADINGS, N_ACTIONS
from swarm.policy.base import FloatArray, Observation
from swarm.robot import RobotSpec
from swarm.robot import safe_distances as robot_safe_distances


@dataclass(frozen=True)
class BaselineParams:
    """Parameters of :class:`BaselinePolicy`; the defaults suit the default
    :class:`~swarm.robot.RobotSpec` (20 Hz, 0.12 m/s, velocity loop 0.15 s)."""

    tau: float = RobotSpec().velocity_tau
    """Assumed time constant of the robot's first-order velocity loop [s]."""
    lookahead_steps: int = 4
    """Control periods of predicted path checked by the safety filter [-]."""
    substeps: int = 2
    """Path samples per control period in the safety filter [-]."""
    influence_radius: float = 0.15
    """Clearance below which a body repels in reaching [m] (clearance: centre distance minus
    safe distance)."""
    repulsion_gain: float = 1.5
    """Repulsion magnitude at zero clearance, in units of ``speed`` [-]."""
    tangential_gain: float = 1.0
    """Tangential (steer-round) part of the repulsion of a body ahead, relative to it [-]."""
    keeping_gain: float = 5.0
    """Target-error feedback gain of keeping [1/s]."""
    intercept: bool = True
    """Reaching attraction along the intercept course of the moving target (else plain pursuit:
    straight at the target's current position)."""
    keeping_max_speed_fraction: float = 0.95
    """The keeping desired velocity is clipped to this fraction of ``speed * cos(pi/8)`` (the
    largest speed the 8 headings can realise in every direction) [-]."""

    def __post_init__(self) -> None:
        for name in ("tau", "influence_radius", "keeping_gain", "keeping_max_speed_fraction"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive, got {value}")
        if self.lookahead_steps < 1 or self.substeps < 1:
            raise ValueError("lookahead_steps and substeps must be >= 1")
        for name in ("repulsion_gain", "tangential_gain"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"{name} must be >= 0")


def lag_response(
    v0: FloatArray, commands: FloatArray, t: ArrayLike, tau: float
) -> tuple[FloatArray, FloatArray]:
    """Displacement and velocity under a first-order velocity loop.

    Args:
        v0: velocity now, (2,) [m/s, world frame].
        commands: commanded velocities held from now on, (n, 2) [m/s].
        t: times from now, (m,) [s], >= 0.
        tau: time constant [s].

    Returns:
        ``(p, v)``, each (n, m, 2): displacement from now [m] and velocity [m/s] of command i at
        time j.
    """
    decay = np.exp(-np.asarray(t, dtype=np.float64) / tau)[None, :, None]
    u = commands[:, None, :]
    diff = v0[None, None, :] - u
    tt = np.asarray(t, dtype=np.float64)[None, :, None]
    p = u * tt + diff * tau * (1.0 - decay)
    v = u + diff * decay
    return p, v


def safe_distances(obs: Observation) -> FloatArray:
    """Per body of ``obs.obstacles``, the centre distance below which it is too close, (k,) [m].

    Robots: ``safety_distance``; static cylinders: ``r + robot_radius + margin`` with
    ``margin = max(safety_distance - 2 * robot_radius, 0)``.
    """
    return robot_safe_distances(
        obs.obstacle_radii, obs.obstacle_static, obs.safety_distance, obs.robot_radius
    )


def predicted_clearance(obs: Observation, params: BaselineParams) -> FloatArray:
    """Smallest predicted clearance of each heading over the lookahead, shape (8,) [m].

    The follower holds the heading's command (lag model from ``obs.own_velocity``), each body
    moves with its ``obs.obstacle_velocities`` row; samples at ``dt / substeps`` intervals
    strictly after now. Clearance = centre distance - :func:`safe_distances`; ``inf`` when
    nothing is sensed.
    """
    if len(obs.obstacles) == 0:
        return np.full(N_ACTIONS, np.inf)
    t, u_t, lag = lookahead_samples(
        obs.dt, params.substeps, params.lookahead_steps, params.tau, obs.speed
    )
    # lag_response's displacement, (8, n, 2), with its terms that depend on nothing but the
    # parameters computed once.
    p = u_t + (obs.own_velocity[None, None, :] - HEADINGS[:, None, :] * obs.speed) * lag
    bodies = obs.obstacles[:, None, :] + obs.obstacle_velocities[:, None, :] * t[None, :, None]
    rel = bodies[None, :, :, :] - p[:, None, :, :]  # (8, k, n, 2)
    dist = np.sqrt(np.einsum("...i,...i->...", rel, rel))
    clearance = dist - safe_distances(obs)[None, :, None]
    out: FloatArray = clearance.min(axis=(1, 2))
    return out


@functools.lru_cache(maxsize=16)
def lookahead_samples(
    dt: float, substeps: int, steps: int, tau: float, speed: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The sample times ``t`` (n,) [s] of :func:`predicted_clearance`, each heading's
    command times them ``u t`` (8, n, 2) [m] and ``tau (1 - exp(-t / tau))`` (1, n, 1) [s]."""
    t: FloatArray = dt / substeps * np.arange(1, steps * substeps + 1, dtype=np.float64)
    u_t: FloatArray = (HEADINGS * speed)[:, None, :] * t[None, :, None]
    lag: FloatArray = (tau * (1.0 - np.exp(-t / tau)))[None, :, None]
    for a in (t, u_t, lag):
        a.setflags(write=False)
    return t, u_t, lag


def intercept_direction(
    target: FloatArray, reference_velocity: FloatArray, speed: float
) -> FloatArray:
    """Velocity of magnitude ``speed`` on the intercept course to a target moving with
    ``reference_velocity``, (2,) [m/s, world frame].

    Solves ``|v_ref + lam * t_hat| = speed`` for the largest ``lam > 0`` (closing speed along the
    line of sight); plain pursuit ``speed * t_hat`` when no such ``lam`` exists; zero for a zero
    target vector.
    """
    dist = float(np.hypot(target[0], target[1]))
    if dist < 1e-9:
        return np.zeros(2)
    t_hat = target / dist
    along = float(reference_velocity @ t_hat)
    disc = along * along - float(reference_velocity @ reference_velocity) + speed * speed
    if disc < 0:
        return speed * t_hat
    lam = -along + math.sqrt(disc)
    if lam <= 0:
        return speed * t_hat
    return reference_velocity + lam * t_hat


def repulsion(obs: Observation, attraction: FloatArray, params: BaselineParams) -> FloatArray:
    """Potential-field repulsion of the sensed bodies, (2,) [m/s, world frame].

    See the module docstring: radial part ``repulsion_gain * speed * (1 - c / rho)^2`` away from
    each body with clearance ``c < rho = influence_radius`` (``c`` clipped at 0), and for bodies
    ahead of ``attraction`` a tangential part round the side the attraction lies on (right when
    dead ahead).
    """
    total = np.zeros(2)
    if len(obs.obstacles) == 0:
        return total
    dist = np.linalg.norm(obs.obstacles, axis=1)
    clearance = dist - safe_distances(obs)
    rho = params.influence_radius
    for vec, d, c in zip(obs.obstacles, dist, clearance, strict=True):
        if c >= rho or d < 1e-9:
            continue
        unit = vec / d
        mag = params.repulsion_gain * obs.speed * (1.0 - max(c, 0.0) / rho) ** 2
        total -= mag * unit
        if float(attraction @ unit) > 0 and params.tangential_gain > 0:
            cross = unit[0] * attraction[1] - unit[1] * attraction[0]
            norm_a = float(np.hypot(attraction[0], attraction[1]))
            left = cross > 1e-3 * norm_a  # the attraction lies counter-clockwise of the body
            perp = np.array([-unit[1], unit[0]]) if left else np.array([unit[1], -unit[0]])
            total += params.tangential_gain * mag * perp
    return total


def keeping_cost(obs: Observation, params: BaselineParams) -> FloatArray:
    """Keeping cost of each heading, shape (8,) [m/s]: ``|v_des(e1) - v1|``.

    ``e1``, ``v1``: target error and own velocity one control period ahead under the lag model;
    the target moves with ``obs.reference_velocity``; ``v_des(e) = v_ref + keeping_gain * e``,
    clipped to ``keeping_max_speed_fraction * speed * cos(pi/8)``.
    """
    p, v = lag_response(obs.own_velocity, HEADINGS * obs.speed, np.array([obs.dt]), params.tau)
    e1 = obs.target[None, :] + obs.reference_velocity[None, :] * obs.dt - p[:, 0, :]
    desired = obs.reference_velocity[None, :] + params.keeping_gain * e1
    limit = params.keeping_max_speed_fraction * obs.speed * math.cos(math.pi / N_ACTIONS)
    norm = np.linalg.norm(desired, axis=1, keepdims=True)
    desired = np.where(norm > limit, desired * (limit / np.maximum(norm, 1e-12)), desired)
    cost: FloatArray = np.linalg.norm(desired - v[:, 0, :], axis=1)
    return cost


class BaselinePolicy:
    """Classical follower policy for both modes (see the module docstring).

    Stateless: :meth:`reset` does nothing. ``last_safe`` holds the safety mask of the latest
    :meth:`act` call (for diagnostics and tests).
    """

    name = "baseline"

    def __init__(self, params: BaselineParams | None = None) -> None:
        self.params = params if params is not None else BaselineParams()
        self.last_safe: np.ndarray = np.ones(N_ACTIONS, dtype=bool)

    def reset(self) -> None:
        """Nothing to forget."""

    def act(self, obs: Observation) -> int:
        """Action index 0..7 for ``obs`` in its mode (``reaching`` or ``keeping``)."""
        clearance = predicted_clearance(obs, self.params)
        safe = clearance >= 0.0
        self.last_safe = safe
        if not safe.any():
            return int(np.argmax(clearance))
        if obs.mode == "keep":
            cost = keeping_cost(obs, self.params)
            return int(np.argmin(np.where(safe, cost, np.inf)))
        velocity = obs.reference_velocity if self.params.intercept else np.zeros(2)
        attraction = intercept_direction(obs.target, velocity, obs.speed)
        force = attraction + repulsion(obs, attraction, self.params)
        score = HEADINGS @ force
        return int(np.argmax(np.where(safe, score, -np.inf)))
