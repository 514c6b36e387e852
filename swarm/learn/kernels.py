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
    actions: NDArray[np.int64],
    returns: NDArray[np.float64],
    ages: NDArray[np.int64],
    valid: NDArray[np.bool_],
    powers: NDArray[np.float64],
    env_out: NDArray[np.int64],
    col_out: NDArray[np.int64],
) -> int:
    """One step of the n-step accumulator's bookkeeping (see its ``push``): the new step into
    column ``slot``, every pending step's return and age updated, the completed ones (n rewards,
    or an ended episode) written to ``env_out``/``col_out`` in row-major order and made
    invalid; returns their number."""
    n_envs, n = ages.shape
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
                env_out[m] = e
                col_out[m] = c
                m += 1
                valid[e, c] = False
    return m


choose = compile_kernel(_choose_kernel)
"""The compiled :func:`_choose_kernel`, or None without numba."""

nstep = compile_kernel(_nstep_kernel)
"""The compiled :func:`_nstep_kernel`, or None without numba."""
