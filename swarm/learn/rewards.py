"""Rewards of the formation tasks, as pure vectorised numpy functions.

Vectors are from the follower [m, world frame]; ``action`` is an action index 0..7 whose heading
is ``action * pi/4`` (:data:`swarm.geometry.HEADINGS`). Every function broadcasts over leading
dimensions and returns float64.

**The source paper's rewards**, exactly as DESIGN.md writes them:

    r_t = 2^|t| * (1 - delta_t/pi - 5/8)
    r_o = 2^(1/(|o| + 0.1)) * (1 - delta_o/pi - 5/8)          for each obstacle o
    reaching: R = r_t - max_o r_o          keeping: R = r_t

with ``delta`` the angle between the action's heading and the vector, in [0, pi]; |t| and |o|
are centre distances [m]. Heading within 3/8 pi of a vector is rewarded, beyond it punished.
Note what this pays: ``2^|t|`` grows with the target distance (a far target pays more than a near
one), and the reference robot sits 0.2-0.5 m from the target point, so it is one of the
obstacles that the reaching reward pushes away from near the goal.

**The shaped reward** (:class:`ShapedReward`), the default of the training environment and the
variant the issue's prototype learned well with: progress towards the target, a small step cost,
a bonus on reaching, a penalty on collision, all scaled by 0.1 (MSE on returns of order one).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm.geometry import HEADINGS, N_ACTIONS, angle_between

FloatArray = NDArray[np.float64]

_SPREAD = 5.0 / 8.0

COLLISION_PENALTY = 50.0
"""Penalty of a collision in the shaped rewards [-] (before the 0.1 scale: -5 per collision),
the measured default of :class:`ShapedReward` and of ``TrainConfig.collision_penalty``."""


def _headings(action: ArrayLike) -> FloatArray:
    a = np.asarray(action)
    if not np.issubdtype(a.dtype, np.integer):
        raise TypeError(f"action must be integer action indices, got dtype {a.dtype}")
    if a.size and (a.min() < 0 or a.max() >= N_ACTIONS):
        raise ValueError(f"action must be in 0..{N_ACTIONS - 1}")
    h: FloatArray = HEADINGS[a]
    return h


def action_angle(vec: ArrayLike, action: ArrayLike) -> FloatArray:
    """Unsigned angle [rad, in [0, pi]] between the heading of ``action`` and ``vec``.

    Shapes: ``vec`` (..., 2) [m, world frame], ``action`` (...) int; broadcast against each
    other. A zero vector has angle 0 to every heading.
    """
    v = np.asarray(vec, dtype=np.float64)
    angle = angle_between(_headings(action), v)
    # angle_between gives pi, not 0, for a zero vector against headings with a negative
    # component (arctan2(0, -0.0) = pi), so zero vectors are handled here.
    zero = (v[..., 0] == 0.0) & (v[..., 1] == 0.0)
    out: FloatArray = np.where(zero, 0.0, angle)
    return out


def paper_target_reward(target_vec: ArrayLike, action: ArrayLike) -> FloatArray:
    """``r_t = 2^|t| * (1 - delta_t/pi - 5/8)``, shape: broadcast of (...) [-].

    Args:
        target_vec: vector follower -> target point, (..., 2) [m, world frame].
        action: action index, (...) int.
    """
    t = np.asarray(target_vec, dtype=np.float64)
    delta = action_angle(t, action)
    return np.exp2(np.hypot(t[..., 0], t[..., 1])) * (1.0 - delta / math.pi - _SPREAD)


def paper_obstacle_reward(obstacle_vec: ArrayLike, action: ArrayLike) -> FloatArray:
    """``r_o = 2^(1/(|o| + 0.1)) * (1 - delta_o/pi - 5/8)``, shape: broadcast of (...) [-].

    Args:
        obstacle_vec: vector follower -> obstacle centre, (..., 2) [m, world frame].
        action: action index, (...) int.
    """
    o = np.asarray(obstacle_vec, dtype=np.float64)
    delta = action_angle(o, action)
    return np.exp2(1.0 / (np.hypot(o[..., 0], o[..., 1]) + 0.1)) * (1.0 - delta / math.pi - _SPREAD)


def paper_reaching_reward(
    target_vec: ArrayLike,
    obstacle_vecs: ArrayLike,
    action: ArrayLike,
    valid: ArrayLike | None = None,
) -> FloatArray:
    """``R = r_t - max_o r_o``, shape (...) [-].

    Args:
        target_vec: vector follower -> target, (..., 2) [m, world frame].
        obstacle_vecs: vectors follower -> obstacle centres, (..., k, 2) [m, world frame]
            (the paper: the two nearest, the reference robot included).
        action: action index, (...) int.
        valid: which obstacles exist, (..., k) bool (default: all). Missing ones take no part
            in the max; with none left the obstacle term is 0 (``R = r_t``).
    """
    a = np.asarray(action)
    o = np.asarray(obstacle_vecs, dtype=np.float64)
    r_o = paper_obstacle_reward(o, a[..., None])
    if valid is not None:
        ok = np.asarray(valid, dtype=bool)
        r_o = np.where(ok, r_o, -np.inf)
    worst = r_o.max(axis=-1) if r_o.shape[-1] else np.full(r_o.shape[:-1], -np.inf)
    worst = np.where(np.isfinite(worst), worst, 0.0)
    return paper_target_reward(target_vec, a) - worst


def paper_keeping_reward(target_vec: ArrayLike, action: ArrayLike) -> FloatArray:
    """The paper's keeping reward ``R = r_t`` (see :func:`paper_target_reward`)."""
    return paper_target_reward(target_vec, action)


@dataclass(frozen=True)
class ShapedReward:
    """Constants of the shaped rewards (:func:`shaped_reward`, :func:`shaped_keeping_reward`).

    At the default 0.12 m/s and 20 Hz a step covers at most 6 mm, so heading straight at the
    target earns ``0.1 * (100 * 0.006 - 0.1) = 0.05`` per step, standing still ``-0.01``, moving
    straight away ``-0.07``; reaching pays ``+1``, a collision ``-5`` (and ends the episode:
    :data:`COLLISION_PENALTY`, the training default).
    """

    progress_scale: float = 100.0
    """Reward per metre of decrease of the target distance [1/m] (before ``scale``)."""
    step_cost: float = 0.1
    """Cost of every step [-] (before ``scale``)."""
    reach_bonus: float = 10.0
    """Bonus on the step that reaches the target [-] (before ``scale``)."""
    collision_penalty: float = COLLISION_PENALTY
    """Penalty on the step that collides [-] (before ``scale``)."""
    keep_distance_cost: float = 20.0
    """Keeping only: cost per metre of target distance after the step [1/m] (before ``scale``);
    at 1 cm error it costs as much as two steps' cost of reaching."""
    scale: float = 0.1
    """Factor applied to the whole reward [-] (keeps returns of order one for an MSE loss)."""

    def __post_init__(self) -> None:
        for name in (
            "progress_scale",
            "step_cost",
            "reach_bonus",
            "collision_penalty",
            "keep_distance_cost",
            "scale",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"ShapedReward.{name} must be finite and >= 0, got {value}")


def shaped_reward(
    prev_distance: ArrayLike,
    distance: ArrayLike,
    collided: ArrayLike,
    reached: ArrayLike,
    params: ShapedReward | None = None,
) -> FloatArray:
    """Shaped reaching reward, shape: broadcast of the inputs [-].

    ``scale * (progress_scale * (prev_distance - distance) - step_cost
    + reach_bonus * reached - collision_penalty * collided)``.

    Args:
        prev_distance: target distance before the step [m].
        distance: target distance after the step [m].
        collided: the step ended in a collision (bool).
        reached: the step reached the target (bool).
        params: the constants (default :class:`ShapedReward`).
    """
    p = params if params is not None else ShapedReward()
    progress = np.asarray(prev_distance, dtype=np.float64) - np.asarray(distance, dtype=np.float64)
    raw = (
        p.progress_scale * progress
        - p.step_cost
        + p.reach_bonus * np.asarray(reached, dtype=np.float64)
        - p.collision_penalty * np.asarray(collided, dtype=np.float64)
    )
    out: FloatArray = p.scale * raw
    return out


def shaped_keeping_reward(
    prev_distance: ArrayLike,
    distance: ArrayLike,
    collided: ArrayLike,
    params: ShapedReward | None = None,
) -> FloatArray:
    """Shaped keeping reward, shape: broadcast of the inputs [-].

    ``scale * (progress_scale * (prev_distance - distance) - keep_distance_cost * distance
    - collision_penalty * collided)``: closing in on the moving target point pays, every metre
    of remaining error costs, no step cost (a keeping episode ends only by the step limit or a
    collision).

    Args:
        prev_distance: target distance before the step [m].
        distance: target distance after the step [m].
        collided: the step ended in a collision (bool).
        params: the constants (default :class:`ShapedReward`).
    """
    p = params if params is not None else ShapedReward()
    prev = np.asarray(prev_distance, dtype=np.float64)
    d = np.asarray(distance, dtype=np.float64)
    raw = (
        p.progress_scale * (prev - d)
        - p.keep_distance_cost * d
        - p.collision_penalty * np.asarray(collided, dtype=np.float64)
    )
    out: FloatArray = p.scale * raw
    return out
