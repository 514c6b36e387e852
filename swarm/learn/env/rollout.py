"""Running a :class:`~swarm.learn.env.FormationEnv`: heuristic actions and first episodes.

:func:`first_episodes` runs every env until it has finished one episode, so the set of scenarios
is fixed by the seed (a paired comparison of policies run from the same seed); the actions come
from any ``act(env)``: :func:`heading_to_target_actions`, :func:`baseline_actions`,
:func:`tangent_actions` or a network applied to ``env.last_obs``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from swarm.geometry import HEADINGS, angle_between
from swarm.learn.env.config import BoolArray, FloatArray, IntArray
from swarm.learn.env.core import FormationEnv
from swarm.policy.baseline import BaselinePolicy
from swarm.policy.shield import masked_argmax
from swarm.robot import safe_distances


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


def heading_to_target_actions(env: FormationEnv) -> IntArray:
    """The heading best aligned with each follower's sensed target vector, (n,) int."""
    target = env.raw_features[:, 2:4]
    actions: IntArray = np.argmax(target @ HEADINGS.T, axis=1).astype(np.int64)
    return actions


TANGENT_BUFFER_M = 0.01
"""What :func:`tangent_actions` adds to each body's safe distance when it plans round it [m]."""


def tangent_actions(
    env: FormationEnv, buffer: float = TANGENT_BUFFER_M, aim: FloatArray | None = None
) -> IntArray:
    """A planner's actions from the world's truth, (n,) int: a reference, not a robot's policy.

    Each follower heads straight for its target (or for ``aim``, (n, 2) [m, world frame]);
    where the straight segment crosses the safe circle of a present body
    (:func:`swarm.robot.safe_distances` + ``buffer`` [m]), it heads along the tangent to the
    first such circle on the side nearer the target's direction (along the circle where it is
    already inside it). It takes the shield's safe heading
    (``env.action_mask``) best aligned with that direction. A body whose circle holds the
    target is not routed round. It sees every body's true position, not only the two nearest,
    so ``swarm eval --policy tangent`` shows what a policy that plans its detours from perfect
    knowledge of the present (not of the leader's future) would score on a suite.
    """
    p = env.follower_position
    t = env.target_position if aim is None else np.asarray(aim, dtype=np.float64)
    pos, radii, present, static = env.bodies
    robot = env.cfg.robot
    rho = safe_distances(radii, static, robot.safety_distance, robot.radius) + buffer  # (n, B)
    d = t - p
    length = np.hypot(d[:, 0], d[:, 1])
    u = d / np.maximum(length, 1e-12)[:, None]
    rel = pos - p[:, None, :]  # (n, B, 2)
    along = np.einsum("nbk,nk->nb", rel, u)
    across = np.abs(rel[..., 0] * u[:, None, 1] - rel[..., 1] * u[:, None, 0])
    dist = np.hypot(rel[..., 0], rel[..., 1])
    to_target = pos - t[:, None, :]
    holds_target = np.hypot(to_target[..., 0], to_target[..., 1]) <= rho
    blocks = present & ~holds_target & (along > 0) & (along < length[:, None] + rho)
    blocks &= (across < rho) & (dist > 1e-9)
    first = np.argmin(np.where(blocks, along, np.inf), axis=1)
    rows = np.nonzero(blocks.any(axis=1))[0]
    want = u.copy()
    if len(rows):
        c, dc, r = rel[rows, first[rows]], dist[rows, first[rows]], rho[rows, first[rows]]
        centre = np.arctan2(c[:, 1], c[:, 0])
        half = np.where(dc > r, np.arcsin(np.clip(r / dc, 0.0, 1.0)), math.pi / 2)
        left, right = (
            np.stack([np.cos(a), np.sin(a)], axis=1) for a in (centre + half, centre - half)
        )
        nearer_left = angle_between(left, u[rows]) <= angle_between(right, u[rows])
        want[rows] = np.where(nearer_left[:, None], left, right)
    return masked_argmax(want @ HEADINGS.T, env.action_mask)


def expected_lead(env: FormationEnv) -> FloatArray:
    """Where each target is expected to have moved when its follower gets there, (n, 2) [m].

    The leader's random walk diffuses its heading at ``leader_turn_std`` [rad/s^0.5], so its
    expected velocity decays from the present one as ``exp(-t / tau)``, ``tau = 2 /
    leader_turn_std^2`` [s] (0.89 s at the default 1.5), and its expected displacement over a
    time ``T`` is ``v tau (1 - exp(-T / tau))``: at most ``v tau`` (0.071 m at 0.08 m/s),
    however far the follower is. ``T`` is the straight-line time to the present target at the
    robot's speed. The walk's turns back at walls and cylinders are not predicted. With no
    diffusion (``leader_turn_std`` 0) the lead is ``v T``, a constant-velocity intercept.
    """
    cfg = env.cfg
    d = env.target_position - env.follower_position
    time_to_go = np.hypot(d[:, 0], d[:, 1]) / cfg.robot.speed  # (n,) [s]
    if cfg.leader_turn_std > 0:
        tau = 2.0 / cfg.leader_turn_std**2
        scale = tau * -np.expm1(-time_to_go / tau)
    else:
        scale = time_to_go
    lead: FloatArray = env.leader_velocity * scale[:, None]
    return lead


def lead_actions(env: FormationEnv) -> IntArray:
    """:func:`tangent_actions` aimed at the target's expected position when the follower gets
    there (:func:`expected_lead`): the planner given the leader's true velocity and the law of
    its walk, so ``swarm eval --policy lead`` shows what knowing the reference's motion (the
    ``extended`` state's extra input, and more: the true velocity, the walk's law) is worth."""
    return tangent_actions(env, aim=env.target_position + expected_lead(env))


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
