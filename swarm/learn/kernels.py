"""Compiled kernels of the actor's own hot path and of the learner's replay, with numba where
it is installed.

Outside the env step, an actor spends its time in the network's forward pass (BLAS already), the
n-step accumulator (:class:`swarm.learn.replay.NStepAccumulator`) and the shielded
epsilon-greedy choice (:meth:`swarm.learn.actor.Actor.act`): a dozen small numpy operations
each, on (n_envs, 8) and (n_envs, n) arrays. The kernels here do each in one pass. They take the
same random numbers (drawn by the caller with numpy, in the same order) and give the same
results as the numpy code, which stays the reference and the fallback (no numba, or
``SWARM_JIT=0``; :data:`swarm.learn.env.jit.ENGINE`); ``tests/learn/test_kernels.py`` checks
that both agree. The learner's prioritized replay walks its sum tree with two more
(:func:`_tree_set_kernel`, :func:`_tree_find_kernel`), the same to rounding (a compiled sum
adds left to right, numpy's by a matrix product).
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


def _tree_set_kernel(
    sums: NDArray[np.float64],
    sum_ends: NDArray[np.int64],
    fanout: int,
    mins: NDArray[np.float64],
    min_ends: NDArray[np.int64],
    min_fanout: int,
    leaves: NDArray[np.int64],
    values: NDArray[np.float64],
) -> None:
    """Set ``leaves`` (n,) of a sum tree to ``values`` (n,) (the last write of a repeated leaf
    wins) and recompute their parents, level by level, in the flat arrays of
    :class:`swarm.learn.replay.SumTree` (``sums``: every level of sums, leaves first, level
    ``l`` at ``sum_ends[l]:sum_ends[l + 1]``; ``mins`` likewise). As its numpy code, a run of
    equal parents is recomputed once; a parent is the sum (the minimum) of its children, added
    left to right."""
    n = len(leaves)
    for j in range(n):
        sums[sum_ends[0] + leaves[j]] = values[j]
        mins[min_ends[0] + leaves[j]] = values[j]
    nodes = np.empty(n, dtype=np.int64)
    for tree in range(2):
        if tree == 0:
            ends, k, level_values = sum_ends, fanout, sums
        else:
            ends, k, level_values = min_ends, min_fanout, mins
        m = n
        for j in range(n):
            nodes[j] = leaves[j]
        for level in range(len(ends) - 2):
            below, above = ends[level], ends[level + 1]
            kept, last = 0, -1
            for j in range(m):
                parent = nodes[j] // k
                if parent == last:
                    continue
                last = parent
                start = below + parent * k
                acc = level_values[start]
                for c in range(1, k):
                    v = level_values[start + c]
                    if tree == 0:
                        acc += v
                    elif v < acc:
                        acc = v
                level_values[above + parent] = acc
                nodes[kept] = parent
                kept += 1
            m = kept


def _tree_find_kernel(
    sums: NDArray[np.float64],
    sum_ends: NDArray[np.int64],
    fanout: int,
    values: NDArray[np.float64],
    out: NDArray[np.int64],
) -> None:
    """For each mass in ``values`` (m,), >= 0, the leaf holding it into ``out`` (m,): from the
    root down, the first child whose upper bound (the sum of the children up to it, left to
    right) exceeds the mass, the mass first kept below its block's total (so rounding never
    steps past the last child with mass), as :meth:`swarm.learn.replay.SumTree.find` does."""
    k = fanout
    top = len(sum_ends) - 2
    for j in range(len(values)):
        v = values[j]
        node = 0
        for level in range(top, -1, -1):
            start = sum_ends[level] + node * k
            total = 0.0
            for c in range(k):
                total += sums[start + c]
            limit = np.nextafter(total, 0.0)
            if v > limit:
                v = limit
            lower, child = 0.0, 0
            for c in range(k):
                upper = lower + sums[start + c]
                if upper > v:
                    child = c
                    break
                lower = upper
            else:
                lower = 0.0  # none (numpy's argmin of all True): the first child
            v -= lower
            node = node * k + child
        out[j] = node


choose = compile_kernel(_choose_kernel)
"""The compiled :func:`_choose_kernel`, or None without numba."""

nstep = compile_kernel(_nstep_kernel)
"""The compiled :func:`_nstep_kernel`, or None without numba."""

priorities = compile_kernel(_priorities_kernel)
"""The compiled :func:`_priorities_kernel`, or None without numba."""

tree_set = compile_kernel(_tree_set_kernel)
"""The compiled :func:`_tree_set_kernel`, or None without numba."""

tree_find = compile_kernel(_tree_find_kernel)
"""The compiled :func:`_tree_find_kernel`, or None without numba."""
