"""The actor's compiled kernels give what the numpy code gives, step for step."""

from __future__ import annotations

import numpy as np
import pytest

from swarm.learn import kernels
from swarm.learn.replay import NStepAccumulator
from swarm.policy.shield import mask_of_obs, masked_argmax

pytestmark = pytest.mark.skipif(kernels.choose is None, reason="numba not installed")


def test_the_compiled_choice_is_the_numpy_one() -> None:
    rng = np.random.default_rng(5)
    n, d = 2000, 30
    obs = rng.normal(size=(n, d)).astype(np.float32)
    obs[:, -8:] = rng.random((n, 8)) < 0.6
    obs[0, -8:] = 0.0  # nothing allowed: both give action 0, as numpy's argmax of a flat row
    q = rng.normal(size=(n, 8)).astype(np.float32)
    q[1, :] = 0.25  # ties: the lowest allowed index
    u_random, u_explore = rng.random((n, 8)), rng.random(n)
    epsilon = np.full(n, 0.3)
    mask = mask_of_obs(obs)
    random = np.argmax(np.where(mask, u_random, -1.0), axis=-1)
    greedy = masked_argmax(q, mask)
    want = np.where(u_explore < epsilon, random, greedy)
    got = np.empty(n, dtype=np.int64)
    assert kernels.choose is not None
    kernels.choose(obs, q, u_random, u_explore, epsilon, got)
    np.testing.assert_array_equal(got, want)
    assert (got != greedy).any() and (got != random).any()  # both kinds were chosen


@pytest.mark.parametrize("n", [1, 3, 5])
def test_the_compiled_n_step_push_is_the_numpy_one(n: int, monkeypatch: pytest.MonkeyPatch) -> None:
    n_envs, d, gamma = 64, 6, 0.97
    compiled = NStepAccumulator(n_envs, n, gamma)
    reference = NStepAccumulator(n_envs, n, gamma)
    rng = np.random.default_rng(n)
    emitted = 0
    for _ in range(80):
        obs = rng.normal(size=(n_envs, d)).astype(np.float32)
        next_obs = rng.normal(size=(n_envs, d)).astype(np.float32)
        action = rng.integers(0, 8, n_envs)
        reward = rng.normal(size=n_envs)
        terminated = rng.random(n_envs) < 0.05
        truncated = ~terminated & (rng.random(n_envs) < 0.03)
        got = compiled.push(obs, action, reward, next_obs, terminated, truncated)
        with monkeypatch.context() as m:
            m.setattr(kernels, "nstep", None)
            want = reference.push(obs, action, reward, next_obs, terminated, truncated)
        assert got.keys() == want.keys()
        for key in want:
            np.testing.assert_array_equal(got[key], want[key], err_msg=key)
            assert got[key].dtype == want[key].dtype
        emitted += len(want["obs"])
        assert compiled.pending == reference.pending
    assert emitted > 80 * n_envs // 2


@pytest.mark.parametrize("shielded", [True, False])
def test_the_compiled_priorities_are_the_numpy_ones(shielded: bool) -> None:
    rng = np.random.default_rng(7)
    m, d = 3000, 20
    obs = rng.normal(size=(m, d + 8)).astype(np.float32)
    next_obs = rng.normal(size=(m, d + 8)).astype(np.float32)
    next_obs[:, d - 8 : d] = rng.random((m, 8)) < 0.6  # the shield's mask, ahead of the Q columns
    next_obs[0, d - 8 : d] = 0.0  # nothing allowed: numpy's argmax of all -inf is the first
    next_obs[1, d:] = 0.25  # ties: the lowest allowed index
    action = rng.integers(0, 8, m)
    reward = rng.normal(size=m).astype(np.float32)
    discount = np.where(rng.random(m) < 0.1, 0.0, 0.97**3).astype(np.float32)
    q, q_next = obs[:, d:], next_obs[:, d:]
    mask = next_obs[:, d - 8 : d] > 0.5
    best = masked_argmax(q_next, mask) if shielded else np.argmax(q_next, axis=-1)
    rows = np.arange(m)
    want = np.abs(reward + discount * q_next[rows, best] - q[rows, action]).astype(np.float32)
    got = np.empty(m, dtype=np.float32)
    assert kernels.priorities is not None
    assert kernels.priorities(obs, next_obs, d, shielded, action, reward, discount, got)
    np.testing.assert_array_equal(got, want)
    obs[m // 2, d + 3] = np.nan  # a step taken before any parameters: the caller's to compute
    assert not kernels.priorities(obs, next_obs, d, shielded, action, reward, discount, got)


def test_the_compiled_sum_tree_is_the_numpy_one(monkeypatch: pytest.MonkeyPatch) -> None:
    """The same updates (consecutive batches, wrapping round the ring, scattered slots with
    repeats, zeros) give the same levels, to rounding, and the same leaves for the same
    masses, compiled and in numpy."""
    from swarm.learn.replay import SumTree

    capacity, fanout = 5000, 16
    compiled, reference = SumTree(capacity, fanout), SumTree(capacity, fanout)
    rng = np.random.default_rng(11)
    pos = 0
    for step in range(60):
        if step % 3 == 2:  # scattered, with repeats and some zeros
            idx = rng.integers(0, capacity, 200)
            p = np.where(rng.random(200) < 0.1, 0.0, rng.random(200) * 5)
        else:  # an actor's batch in consecutive slots, wrapping round
            n = int(rng.integers(1, 1500))
            idx = (pos + np.arange(n)) % capacity
            pos = (pos + n) % capacity
            p = rng.random(n) ** 3
        compiled.update(idx, p)
        with monkeypatch.context() as m:
            m.setattr(kernels, "tree_set", None)
            reference.update(idx, p)
        for got, want in zip(compiled._sum, reference._sum, strict=True):
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-300)
        for got, want in zip(compiled._min, reference._min, strict=True):
            np.testing.assert_array_equal(got, want)
        masses = np.concatenate([rng.random(300) * reference.total, [0.0, reference.total]])
        found = compiled.find(masses)
        with monkeypatch.context() as m:
            m.setattr(kernels, "tree_find", None)
            want_found = reference.find(masses)
        np.testing.assert_array_equal(found, want_found)
        assert (compiled.get(found) > 0).all()  # a leaf of no mass is never found
