"""Tests of the sum tree, the prioritized replay and beta annealing (the n-step accumulator:
test_nstep.py)."""

from __future__ import annotations

import numpy as np
import pytest

from swarm.learn import kernels
from swarm.learn.replay import PrioritizedReplay, SumTree, linear_schedule

ENGINES = ["numpy"] if kernels.tree_set is None else ["compiled", "numpy"]


@pytest.fixture(autouse=True, params=ENGINES)
def tree_engine(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    """Every test here runs on the sum tree's compiled kernels (where numba is) and on its
    numpy code."""
    if request.param == "numpy":
        monkeypatch.setattr(kernels, "tree_set", None)
        monkeypatch.setattr(kernels, "tree_find", None)
    return str(request.param)


# ---------------------------------------------------------------------------------- sum tree


def reference_find(priorities: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Leaf i holds [c_{i-1}, c_i) of the cumulative sums c."""
    return np.searchsorted(np.cumsum(priorities), values, side="right")


@pytest.mark.parametrize(("capacity", "fanout"), [(1, 2), (5, 2), (37, 4), (1000, 16), (4096, 16)])
def test_sum_tree_total_min_and_find_match_a_cumulative_sum(capacity: int, fanout: int) -> None:
    rng = np.random.default_rng(capacity)
    tree = SumTree(capacity, fanout)
    p = rng.random(capacity) + 0.01
    tree.update(np.arange(capacity), p)
    assert tree.total == pytest.approx(p.sum(), rel=1e-12)
    assert tree.min == p.min()
    values = np.concatenate([[0.0], rng.random(500) * p.sum(), [np.nextafter(p.sum(), 0)]])
    found = tree.find(values)
    expected = np.minimum(reference_find(p, values), capacity - 1)
    assert np.array_equal(found, expected)
    assert np.array_equal(tree.get(found), p[found])


def test_sum_tree_update_is_vectorised_and_last_write_wins() -> None:
    tree = SumTree(100, fanout=4)
    tree.update(np.arange(100), np.ones(100))
    tree.update([3, 7, 3], [5.0, 0.5, 2.0])
    assert tree.get([3, 7]) == pytest.approx([2.0, 0.5])
    assert tree.total == pytest.approx(98 + 2.0 + 0.5)
    assert tree.min == 0.5
    tree.update([7], [4.0])
    assert tree.min == 1.0
    assert tree.total == pytest.approx(98 + 2.0 + 4.0)


def _levels_from_leaves(tree: SumTree) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Every level of ``tree`` recomputed from its leaves (sums and minima)."""
    sums, mins = [tree._sum[0]], [tree._min[0]]
    for level in tree._sum[1:]:
        below = sums[-1].reshape(-1, tree.fanout).sum(axis=1)
        sums.append(np.pad(below, (0, len(level) - len(below))))
    for level in tree._min[1:]:
        below = mins[-1].reshape(-1, tree.min_fanout).min(axis=1)
        mins.append(np.pad(below, (0, len(level) - len(below)), constant_values=np.inf))
    return sums, mins


def test_every_parent_of_a_batch_is_recomputed_in_order_or_not() -> None:
    """A batch of consecutive leaves recomputes each parent once; a batch in no order, with
    repeats, and one wrapping round the ring still leave every level the sums and minima of
    its leaves (the replay's rows too)."""
    rng = np.random.default_rng(5)
    replay = PrioritizedReplay(3000, 2, fanout=4)
    tree = replay.tree
    ring = np.zeros((3000, 2), dtype=np.float32)
    pos = 0
    for _ in range(40):
        n = int(rng.integers(1, 700))
        obs = rng.normal(size=(n, 2)).astype(np.float32)
        replay.add(obs, np.zeros(n), np.zeros(n), obs, np.ones(n), rng.random(n))
        ring[(pos + np.arange(n)) % 3000] = obs
        pos = (pos + n) % 3000
        scattered = rng.integers(0, len(replay), 300)  # in no order, with repeats
        replay.update_priorities(scattered, rng.random(300))
        sums, mins = _levels_from_leaves(tree)
        for got, want in zip(tree._sum, sums, strict=True):
            np.testing.assert_allclose(got, want, rtol=1e-12)
        for got, want in zip(tree._min, mins, strict=True):
            np.testing.assert_array_equal(got, want)
    assert np.array_equal(replay._obs, ring)


def test_sum_tree_never_finds_zero_priority_leaves() -> None:
    tree = SumTree(64, fanout=4)
    p = np.zeros(64)
    p[[5, 6, 40]] = [1.0, 2.0, 1.0]
    tree.update(np.arange(64), p)
    values = np.linspace(0, 4.0, 1001)  # includes total itself: clipped into range
    assert set(tree.find(values).tolist()) == {5, 6, 40}
    assert np.array_equal(tree.find([0.0, 0.999, 1.0, 2.999, 3.0, 3.999]), [5, 5, 6, 6, 40, 40])


def test_sum_tree_unwritten_leaves_do_not_count_for_min() -> None:
    tree = SumTree(10)
    assert tree.min == np.inf
    assert tree.total == 0.0
    with pytest.raises(ValueError, match="empty"):
        tree.find([0.0])
    tree.update([2], [0.3])
    assert tree.min == 0.3
    assert np.array_equal(tree.find([0.0, 0.29]), [2, 2])


def test_sum_tree_rejects_bad_input() -> None:
    tree = SumTree(10)
    with pytest.raises(IndexError):
        tree.update([10], [1.0])
    with pytest.raises(IndexError):
        tree.update([-1], [1.0])
    with pytest.raises(ValueError, match="finite"):
        tree.update([0], [-1.0])
    with pytest.raises(ValueError, match="finite"):
        tree.update([0], [np.nan])
    with pytest.raises(ValueError):
        SumTree(0)


# ------------------------------------------------------------------------ prioritized replay


def fill(
    replay: PrioritizedReplay, n: int, priority: np.ndarray | None = None, start: int = 0
) -> None:
    """n transitions numbered start, start+1, ...: obs[:, 0] = reward = number, action = % 8."""
    k = np.arange(start, start + n, dtype=np.float64)
    obs = np.repeat(k[:, None], replay.obs_size, axis=1)
    replay.add(obs, k.astype(int) % 8, k, obs + 0.5, np.full(n, 0.99), priority)


def test_add_stores_rows_and_overwrites_the_oldest_when_full() -> None:
    replay = PrioritizedReplay(5, 3, seed=0)
    fill(replay, 3)
    assert len(replay) == 3
    fill(replay, 4, start=3)  # 7 in total: slots 0, 1 hold numbers 5, 6
    assert len(replay) == 5
    state = replay.state_dict()
    assert state["obs"][:, 0].tolist() == [5, 6, 2, 3, 4]
    assert state["next_obs"][:, 0].tolist() == [5.5, 6.5, 2.5, 3.5, 4.5]
    assert state["reward"].tolist() == [5, 6, 2, 3, 4]
    assert state["action"].tolist() == [5, 6, 2, 3, 4]
    assert state["obs"].dtype == np.float32


def test_add_more_than_capacity_keeps_the_last() -> None:
    replay = PrioritizedReplay(4, 2, seed=0)
    fill(replay, 10)
    assert sorted(replay.state_dict()["reward"].tolist()) == [6, 7, 8, 9]


def test_new_transitions_get_the_largest_priority_seen() -> None:
    replay = PrioritizedReplay(10, 2, alpha=1.0, seed=0)
    fill(replay, 2, priority=np.array([0.5, 3.0]))
    fill(replay, 1, start=2)
    assert replay.max_priority == 3.0
    assert replay.tree.get([2])[0] == pytest.approx(3.0 + replay.eps)
    replay.update_priorities([0], [7.0])
    fill(replay, 1, start=3)
    assert replay.tree.get([3])[0] == pytest.approx(7.0 + replay.eps)


def test_add_checks_lengths() -> None:
    replay = PrioritizedReplay(10, 2)
    with pytest.raises(ValueError, match="reward"):
        replay.add(np.zeros((3, 2)), [0, 1, 2], [0.0], np.zeros((3, 2)), [1, 1, 1])
    with pytest.raises(ValueError, match="priority"):
        replay.add(np.zeros((2, 2)), [0, 1], [0, 0], np.zeros((2, 2)), [1, 1], [1.0])
    with pytest.raises(ValueError, match="empty"):
        replay.sample(4)


def test_sampling_frequencies_are_proportional_to_priority_to_the_alpha() -> None:
    n, alpha = 10, 0.6
    priority = np.array([0.05, 0.1, 0.2, 0.4, 0.8, 1.0, 1.5, 2.0, 3.0, 5.0])
    replay = PrioritizedReplay(n, 1, alpha=alpha, seed=1234)
    fill(replay, n, priority)
    counts = np.zeros(n)
    draws = 400
    for _ in range(draws):
        batch = replay.sample(50, beta=0.4)
        counts += np.bincount(batch.index, minlength=n)
    mass = (priority + replay.eps) ** alpha
    expected = draws * 50 * mass / mass.sum()
    chi2 = float(((counts - expected) ** 2 / expected).sum())
    assert chi2 < 27.9  # 99.9 % quantile of chi^2 with 9 degrees of freedom
    # Uniform sampling would be far off.
    uniform = np.full(n, draws * 50 / n)
    assert float(((counts - uniform) ** 2 / uniform).sum()) > 1000


def test_importance_weights_are_normalised_by_the_buffer_wide_max() -> None:
    n, alpha, beta = 6, 0.7, 0.5
    priority = np.array([0.1, 0.3, 1.0, 2.0, 0.5, 4.0])
    replay = PrioritizedReplay(8, 2, alpha=alpha, seed=3)
    fill(replay, n, priority)
    batch = replay.sample(200, beta=beta)
    mass = (priority + replay.eps) ** alpha
    prob = mass / mass.sum()
    w = (n * prob) ** -beta
    expected = w / w.max()
    assert batch.weight == pytest.approx(expected[batch.index], rel=1e-6)
    assert batch.weight.dtype == np.float32
    assert batch.weight.max() <= 1.0
    # The least likely transition (if drawn) has weight 1; beta 0 gives all ones.
    assert np.all(replay.sample(20, beta=0.0).weight == 1.0)


def test_sample_returns_the_stored_rows() -> None:
    replay = PrioritizedReplay(100, 4, seed=0)
    fill(replay, 50)
    batch = replay.sample(32)
    k = batch.index.astype(np.float32)
    assert np.array_equal(batch.obs[:, 0], k)
    assert np.array_equal(batch.next_obs[:, 0], k + 0.5)
    assert np.array_equal(batch.reward, k)
    assert np.array_equal(batch.action, batch.index % 8)
    assert batch.obs.shape == (32, 4)
    assert np.all(batch.index < 50)


def test_update_priorities_moves_the_sampling() -> None:
    replay = PrioritizedReplay(20, 1, alpha=1.0, seed=0)
    fill(replay, 20, np.ones(20))
    replay.update_priorities(np.arange(20), np.r_[np.full(19, 1e-3), 100.0])
    batch = replay.sample(100)
    assert np.mean(batch.index == 19) > 0.95
    with pytest.raises(IndexError):
        replay.update_priorities([20], [1.0])
    with pytest.raises(ValueError):
        replay.update_priorities([0], [np.inf])


def test_state_dict_round_trip_continues_identically() -> None:
    a = PrioritizedReplay(50, 3, seed=7)
    fill(a, 70, np.linspace(0.1, 2, 70))
    a.sample(8)
    b = PrioritizedReplay(50, 3, seed=99)
    b.load_state_dict(a.state_dict())
    assert len(b) == len(a)
    for _ in range(3):
        x, y = a.sample(16, 0.6), b.sample(16, 0.6)
        assert np.array_equal(x.index, y.index)
        assert np.array_equal(x.obs, y.obs)
        assert np.array_equal(x.weight, y.weight)
        a.update_priorities(x.index, np.arange(16.0))
        b.update_priorities(y.index, np.arange(16.0))
    fill(a, 5, start=70)
    fill(b, 5, start=70)
    assert np.array_equal(a.state_dict()["obs"], b.state_dict()["obs"])
    with pytest.raises(ValueError, match="capacity"):
        PrioritizedReplay(10, 3).load_state_dict(a.state_dict())


def test_linear_schedule() -> None:
    beta = linear_schedule(0.4, 1.0, 100)
    assert beta(0) == 0.4
    assert beta(50) == pytest.approx(0.7)
    assert beta(100) == 1.0
    assert beta(1000) == 1.0
    assert beta(-5) == 0.4
    assert linear_schedule(0.4, 1.0, 0)(0) == 1.0
