"""Compiled kernels of the actor's own hot path, with numba where it is installed.

Outside the env step, an actor spends its time in the network's forward pass (BLAS already), the
n-step accumulator (:class:`swarm.learn.replay.NStepAccumulator`) and the shielded
epsilon-greedy choice (:meth:`swarm.learn.actor.Actor.act`): a dozen small numpy operations
each, on (n_envs, 8) and (n_envs, n) arrays. The kernels here do each in one pass. They take the
same random numbers (drawn by the caller with numpy, in the same order) and give the same
results as the numpy code, which stays the reference and the fallback (no numba, or
``SWARM_JIT=0``; :data:`swarm.learn.env.jit.ENGINE`); ``tests/learn/test_kernels.py`` checks
that both agree.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from swarm.learn.env.jit import compile_kernel


def _choose_kernel(
    obs: NDArray[np.float32],
    q: NDArray[np.float32],
    u_random: NDArray[np.float64],
    u_explore: NDArray[np.float64],
    epsilon: NDArray[np.float64],
    out: NDArray[np.int64],
) -> None:
    """Shielded epsilon-greedy actions into ``out`` (n,): the mask is the last 8 entries of each
    observation (> 0.5 allowed); the random action is the allowed one with the largest
    ``u_random`` draw, the greedy one the allowed one with the largest Q (ties to the lowest
    index, as numpy's argmax); ``u_explore < epsilon`` picks the random one."""
    n, width = obs.shape
    start = width - 8
    for i in range(n):
        best_u = -np.inf
        random = 0
        best_q = -np.inf
        greedy = 0
        for a in range(8):
            allowed = obs[i, start + a] > 0.5
            u = u_random[i, a] if allowed else -1.0
            if u > best_u:
                best_u = u
                random = a
            v = q[i, a] if allowed else -np.inf
            if v > best_q:
                best_q = v
                greedy = a
        out[i] = random if u_explore[i] < epsilon[i] else greedy


def _nstep_kernel(
    slot: int,
    action: NDArray[np.int64],
    reward: NDArray[np.float64],
    done: NDArray[np.bool_],
    terminated: NDArray[np.bool_],
    next_obs: NDArray[np.float32],
    ring_obs: NDArray[np.float32],
    actions: NDArray[np.int64],
    returns: NDArray[np.float64],
    ages: NDArray[np.int64],
    valid: NDArray[np.bool_],
    powers: NDArray[np.float64],
    out_obs: NDArray[np.float32],
    out_action: NDArray[np.int64],
    out_reward: NDArray[np.float32],
    out_next: NDArray[np.float32],
    out_discount: NDArray[np.float32],
    start: int,
) -> int:
    """One step of the n-step accumulator (see its ``push_into``): the new step into column
    ``slot``, every pending step's return and age updated, and the completed ones (n rewards,
    or an ended episode), in row-major (env, column) order, written as transitions into the
    ``out_*`` rows from ``start`` on (their observation from ``ring_obs``, their next one from
    ``next_obs``, the return and ``gamma^k`` (0 when terminated) as float32) and made invalid;
    returns their number."""
    n_envs, n = ages.shape
    width = next_obs.shape[1]
    m = 0
    for e in range(n_envs):
        actions[e, slot] = action[e]
        returns[e, slot] = 0.0
        ages[e, slot] = 0
        valid[e, slot] = True
        r = reward[e]
        for c in range(n):
            if valid[e, c]:
                returns[e, c] += powers[ages[e, c]] * r
                ages[e, c] += 1
        for c in range(n):
            if valid[e, c] and (done[e] or ages[e, c] >= n):
                row = start + m
                for j in range(width):
                    out_obs[row, j] = ring_obs[e, c, j]
                    out_next[row, j] = next_obs[e, j]
                out_action[row] = actions[e, c]
                out_reward[row] = np.float32(returns[e, c])
                out_discount[row] = np.float32(0.0 if terminated[e] else powers[ages[e, c]])
                m += 1
                valid[e, c] = False
    return m


def _priorities_kernel(
    obs: NDArray[np.float32],
    next_obs: NDArray[np.float32],
    d: int,
    shielded: bool,
    action: NDArray[np.int64],
    reward: NDArray[np.float32],
    discount: NDArray[np.float32],
    out: NDArray[np.float32],
) -> bool:
    """Initial priorities |TD error| of m transitions into ``out`` (m,), from the Q-values the
    actor carried with them: ``obs`` and ``next_obs`` (m, d + 8) are the observations (width
    ``d``) followed by their 8 Q-values. The bootstrap action is the argmax of the next
    Q-values, among the allowed ones of the next observation's mask (its last 8 entries > 0.5)
    when ``shielded`` (ties to the lowest index); ``|reward + discount * Q'(best) -
    Q(action)|`` in float32. Returns False, with ``out`` unfinished, when a Q-value is not
    finite (steps taken before any parameters): the caller computes those rows itself."""
    m = obs.shape[0]
    for i in range(m):
        best_q = -np.inf
        for a in range(8):
            v = next_obs[i, d + a]
            if not (np.isfinite(v) and np.isfinite(obs[i, d + a])):
                return False
            if shielded and not next_obs[i, d - 8 + a] > 0.5:
                continue
            if v > best_q:
                best_q = v
        if best_q == -np.inf:  # no allowed action: numpy's argmax of all -inf, the first
            best_q = next_obs[i, d]
        target = reward[i] + discount[i] * np.float32(best_q)
        out[i] = abs(target - obs[i, d + action[i]])
    return True


choose = compile_kernel(_choose_kernel)
"""The compiled :func:`_choose_kernel`, or None without numba."""

nstep = compile_kernel(_nstep_kernel)
"""The compiled :func:`_nstep_kernel`, or None without numba."""

priorities = compile_kernel(_priorities_kernel)
"""The compiled :func:`_priorities_kernel`, or None without numba."""
