"""Tests of the n-step accumulator: returns by hand, flushes at episode ends, the vectorised
accumulator against a reference, and its output into the replay and the actor's queue."""

from __future__ import annotations

import numpy as np

from swarm.learn.replay import NStepAccumulator, PrioritizedReplay

# ----------------------------------------------------------------------------- n-step returns


def rows_of(out: dict[str, np.ndarray]) -> np.ndarray:
    """Emitted transitions as rows (obs[0], action, R, next_obs[0], discount), sorted by obs."""
    rows = np.column_stack(
        [out["obs"][:, 0], out["action"], out["reward"], out["next_obs"][:, 0], out["discount"]]
    ).astype(np.float64)
    return rows[np.argsort(rows[:, 0], kind="stable")].reshape(-1, 5)


def assert_rows(out: dict[str, np.ndarray] | np.ndarray, expected: list[tuple]) -> None:
    got = rows_of(out) if isinstance(out, dict) else out
    want = np.array(sorted(expected), dtype=np.float64).reshape(-1, 5)
    assert got.shape == want.shape
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-6)


def test_n_step_returns_by_hand() -> None:
    g = 0.5
    acc = NStepAccumulator(n_envs=1, n=3, gamma=g)
    no = np.zeros(1, dtype=bool)
    # obs numbered 0, 1, 2, ...; rewards 1, 2, 3, 4
    assert len(acc.push([[0]], [0], [1.0], [[1]], no, no)["obs"]) == 0
    assert len(acc.push([[1]], [1], [2.0], [[2]], no, no)["obs"]) == 0
    out = acc.push([[2]], [2], [3.0], [[3]], no, no)
    assert_rows(out, [(0, 0, 1 + g * 2 + g * g * 3, 3, g**3)])
    out = acc.push([[3]], [3], [4.0], [[4]], no, no)
    assert_rows(out, [(1, 1, 2 + g * 3 + g * g * 4, 4, g**3)])
    assert acc.pending == 2


def test_n_step_termination_flushes_without_bootstrap() -> None:
    g = 0.9
    acc = NStepAccumulator(n_envs=1, n=3, gamma=g)
    f, t = np.array([False]), np.array([True])
    acc.push([[0]], [0], [1.0], [[1]], f, f)
    out = acc.push([[1]], [1], [2.0], [[99]], t, f)  # terminated; 99 = final obs
    assert_rows(out, [(0, 0, 1 + g * 2, 99, 0.0), (1, 1, 2, 99, 0.0)])
    assert acc.pending == 0
    # The next episode starts fresh from the reset observation.
    acc.push([[10]], [4], [5.0], [[11]], f, f)
    acc.push([[11]], [5], [6.0], [[12]], f, f)
    out = acc.push([[12]], [6], [7.0], [[13]], f, f)
    assert_rows(out, [(10, 4, 5 + g * 6 + g * g * 7, 13, g**3)])


def test_n_step_truncation_flushes_with_bootstrap() -> None:
    g = 0.9
    acc = NStepAccumulator(n_envs=1, n=3, gamma=g)
    f, t = np.array([False]), np.array([True])
    acc.push([[0]], [0], [1.0], [[1]], f, f)
    out = acc.push([[1]], [1], [2.0], [[99]], f, t)  # truncated (time limit)
    assert_rows(out, [(0, 0, 1 + g * 2, 99, g**2), (1, 1, 2, 99, g)])
    assert acc.pending == 0


def test_one_step_is_plain_transitions() -> None:
    acc = NStepAccumulator(n_envs=3, n=1, gamma=0.99)
    out = acc.push(
        [[0], [1], [2]],
        [0, 1, 2],
        [1.0, 2.0, 3.0],
        [[5], [6], [7]],
        [False, True, False],
        [False, False, True],
    )
    assert_rows(out, [(0, 0, 1.0, 5, 0.99), (1, 1, 2.0, 6, 0.0), (2, 2, 3.0, 7, 0.99)])


def reference_n_step(
    episodes: list[list[tuple[float, int, float, float]]], ends: list[str], n: int, g: float
) -> list[tuple[float, int, float, float, float]]:
    """Transitions of whole episodes [(obs, action, reward, next_obs)] ending in 'term',
    'trunc' or 'open' (still running: its last n-1 steps are not emitted yet)."""
    out = []
    for steps, end in zip(episodes, ends, strict=True):
        for i in range(len(steps)):
            k = min(n, len(steps) - i)
            if k < n and end == "open":
                continue
            ret = sum(g**j * steps[i + j][2] for j in range(k))
            last = i + k - 1
            disc = 0.0 if (end == "term" and last == len(steps) - 1) else g**k
            out.append((steps[i][0], steps[i][1], ret, steps[last][3], disc))
    return sorted(out)


def test_n_step_vectorised_matches_a_reference_over_random_episodes() -> None:
    rng = np.random.default_rng(5)
    n_envs, n, g, T = 4, 3, 0.8, 60
    acc = NStepAccumulator(n_envs, n, g)
    emitted: list[np.ndarray] = []
    episodes: list[list[list[tuple[float, int, float, float]]]] = [[[]] for _ in range(n_envs)]
    ends: list[list[str]] = [[] for _ in range(n_envs)]
    obs = np.arange(n_envs, dtype=float)[:, None]
    counter = float(n_envs)
    for _ in range(T):
        action = rng.integers(0, 8, n_envs)
        reward = rng.normal(size=n_envs).round(2)
        term = rng.random(n_envs) < 0.08
        trunc = ~term & (rng.random(n_envs) < 0.05)
        next_obs = counter + np.arange(n_envs, dtype=float)[:, None]
        counter += n_envs
        emitted.append(rows_of(acc.push(obs, action, reward, next_obs, term, trunc)))
        reset_obs = next_obs.copy()
        for e in range(n_envs):
            episodes[e][-1].append((obs[e, 0], int(action[e]), reward[e], next_obs[e, 0]))
            if term[e] or trunc[e]:
                ends[e].append("term" if term[e] else "trunc")
                episodes[e].append([])
                reset_obs[e, 0] = counter + 1000 + e  # a fresh reset observation
        counter += 2000
        obs = reset_obs
    expected = []
    for e in range(n_envs):
        expected += reference_n_step(episodes[e], [*ends[e], "open"], n, g)
    got = np.concatenate(emitted)
    assert_rows(got[np.argsort(got[:, 0])], expected)


def test_n_step_output_feeds_the_replay_directly() -> None:
    acc = NStepAccumulator(n_envs=2, n=2, gamma=0.9)
    replay = PrioritizedReplay(10, 3, seed=0)
    f = np.zeros(2, dtype=bool)
    for t in range(4):
        obs = np.full((2, 3), t, np.float32)
        replay.add(**acc.push(obs, [1, 2], [1.0, 1.0], obs + 1, f, f))
    assert len(replay) == 6  # 2 envs x 3 completed 2-step transitions
    assert np.allclose(replay.state_dict()["discount"], 0.81)
    assert np.allclose(replay.state_dict()["reward"], 1.9)


def test_push_into_a_queue_gives_the_rows_push_returns() -> None:
    from swarm.learn.replay import TransitionQueue

    n_envs, d = 16, 3
    by_push, by_queue = NStepAccumulator(n_envs, 3, 0.9), NStepAccumulator(n_envs, 3, 0.9)
    queue = TransitionQueue(8, d)  # smaller than one push may complete: it grows
    rng = np.random.default_rng(4)
    want: list[dict[str, np.ndarray]] = []
    for _ in range(40):
        obs, next_obs = rng.normal(size=(2, n_envs, d)).astype(np.float32)
        action, reward = rng.integers(0, 8, n_envs), rng.normal(size=n_envs)
        term = rng.random(n_envs) < 0.1
        trunc = ~term & (rng.random(n_envs) < 0.05)
        want.append(by_push.push(obs, action, reward, next_obs, term, trunc))
        m = by_queue.push_into(queue, obs, action, reward, next_obs, term, trunc)
        assert m == len(want[-1]["obs"])
    total = sum(len(w["obs"]) for w in want)
    assert len(queue) == total and queue.capacity >= total
    head = queue.head(10)
    for key in TransitionQueue.KEYS:
        expected = np.concatenate([w[key] for w in want])
        np.testing.assert_array_equal(queue.head(total)[key], expected, err_msg=key)
        np.testing.assert_array_equal(head[key], expected[:10])
    first = {key: value.copy() for key, value in queue.head(total).items()}
    queue.drop(10)  # the rest moves to the front
    assert len(queue) == total - 10
    for key in TransitionQueue.KEYS:
        np.testing.assert_array_equal(queue.head(total)[key], first[key][10:], err_msg=key)
    queue.drop(10 * total)
    assert len(queue) == 0
