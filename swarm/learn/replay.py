"""Prioritized experience replay (numpy only): a sum tree, the replay buffer, n-step returns.

After Schaul et al., *Prioritized Experience Replay* (2016), with the interface RLlib's
``PrioritizedReplayBuffer`` made familiar: ``add`` / ``sample(batch_size, beta)`` /
``update_priorities(index, priority)``.

- A transition with priority ``p`` (an |TD error|) is stored with weight ``(p + eps)^alpha``
  and sampled with probability ``P(i) = w_i / sum_j w_j``; the sampling is stratified (one draw
  per equal slice of the total mass).
- Its importance weight is ``(N * P(i))^-beta`` divided by the largest such weight in the buffer,
  ``(N * P_min)^-beta``, which the sum tree's tracked minimum gives in O(1): so every weight is
  ``(P_min / P(i))^beta`` in ``(0, 1]``.
- :class:`NStepAccumulator` turns the per-step output of an auto-resetting vector environment into
  n-step transitions whose ``discount`` already holds ``gamma^k`` (0 when the episode
  terminated), so the learner bootstraps with ``reward + discount * Q(next_obs)`` whatever ``k``.

Importing this module starts nothing; every random draw comes from a generator the object owns.
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm.learn import kernels

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
Arrays = dict[str, NDArray[Any]]


class SumTree:
    """Sums and minima of ``capacity`` non-negative priorities, for sampling by mass.

    Array-based, with ``fanout`` children per node (16 by default rather than 2): a tree over
    200 000 leaves is then 5 levels deep instead of 18, and since every numpy call of an update
    or a search handles one level for the whole batch, the depth is what costs time. Each level
    is one float64 array whose length is a multiple of ``fanout``; a parent is recomputed from all
    its children on every update (so no rounding error accumulates), and the sums of a block of
    children are small matrix products (much cheaper in numpy than reductions along an axis).
    The minima, needed only at the root, use a wider fanout (64) to have fewer levels.

    Leaves never written hold priority 0 (they are never found) and count as +inf for
    :attr:`min` (they are not in the buffer). Where numba is installed, updates and searches
    run as compiled kernels over the same levels (:mod:`swarm.learn.kernels`), which are kept
    in one flat array per kind for them.
    """

    def __init__(self, capacity: int, fanout: int = 16, min_fanout: int = 64) -> None:
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        if fanout < 2 or min_fanout < 2:
            raise ValueError(f"fanouts must be >= 2, got {fanout}, {min_fanout}")
        self.capacity = capacity
        self.fanout = fanout
        self.min_fanout = min_fanout
        # Each kind of level in one flat array (what the compiled kernels walk), level l at
        # ends[l]:ends[l + 1]; the lists hold views of those slices for the numpy code.
        self._sum_ends, self._sum_flat, self._sum = _levels(capacity, fanout, 0.0)
        self._min_ends, self._min_flat, self._min = _levels(capacity, min_fanout, np.inf)
        self._ones = np.ones(fanout)
        # (k, k+1) with [i, j] = 1 for i < j: children @ it = exclusive prefix sums and total.
        self._prefix = np.triu(np.ones((fanout, fanout + 1)), k=1)

    @property
    def total(self) -> float:
        """Sum of all priorities."""
        return float(self._sum[-1] @ self._ones)

    @property
    def min(self) -> float:
        """Smallest priority written so far that is still in the tree (+inf when empty)."""
        return float(self._min[-1].min())

    def get(self, idx: ArrayLike) -> F64:
        """Priorities of leaves ``idx``, shape of ``idx``."""
        return np.take(self._sum[0], np.asarray(idx, dtype=np.int64))

    def update(self, idx: ArrayLike, priority: ArrayLike) -> None:
        """Set leaves ``idx`` (shape (n,), ints in [0, capacity)) to ``priority`` (n,), >= 0.

        Vectorised; with repeated indices the last value wins.
        """
        i = np.asarray(idx, dtype=np.int64).reshape(-1)
        p = np.broadcast_to(np.asarray(priority, dtype=np.float64).reshape(-1), i.shape)
        if i.size == 0:
            return
        if i.min() < 0 or i.max() >= self.capacity:
            raise IndexError(f"leaf index outside 0..{self.capacity - 1}")
        if not np.isfinite(p.sum()) or p.min() < 0:
            raise ValueError("priorities must be finite and >= 0")
        self._set(i, p)

    def _set(self, i: I64, p: F64) -> None:
        """:meth:`update` without the checks (compiled where numba is, the same to rounding:
        the compiled sums add children left to right, numpy's by a matrix product)."""
        if kernels.tree_set is not None:
            kernels.tree_set(
                self._sum_flat,
                self._sum_ends,
                self.fanout,
                self._min_flat,
                self._min_ends,
                self.min_fanout,
                np.ascontiguousarray(i, dtype=np.int64),
                np.ascontiguousarray(p, dtype=np.float64),
            )
            return
        self._sum[0][i] = p
        self._min[0][i] = p
        # A batch of neighbouring leaves (an actor's batch, stored in consecutive slots)
        # shares its parents: each parent is recomputed once, not once per child.
        k, node = self.fanout, i
        for below, above in zip(self._sum[:-1], self._sum[1:], strict=True):
            node = _parents(node, k)
            above[node] = np.take(below.reshape(-1, k), node, axis=0) @ self._ones
        k, node = self.min_fanout, i
        for below, above in zip(self._min[:-1], self._min[1:], strict=True):
            node = _parents(node, k)
            above[node] = np.take(below.reshape(-1, k), node, axis=0).min(axis=1)

    def find(self, values: ArrayLike) -> I64:
        """For each mass ``v`` in ``values`` (shape (m,), in [0, total)), the leaf holding it.

        Leaf ``i`` holds the masses ``[c_{i-1}, c_i)`` where ``c`` is the cumulative sum of the
        priorities, so a leaf of priority 0 is never returned. Values outside [0, total) are
        clipped into it. Shape (m,), int64.
        """
        v = np.maximum(np.asarray(values, dtype=np.float64).reshape(-1), 0.0)
        if not self.total > 0:
            raise ValueError("cannot search an empty sum tree (total priority is 0)")
        k = self.fanout
        if kernels.tree_find is not None:  # the same search, compiled (see _set)
            out = np.empty(len(v), dtype=np.int64)
            kernels.tree_find(self._sum_flat, self._sum_ends, k, v, out)
            return out
        flat_row = np.arange(len(v)) * (k + 1)
        node = np.zeros(len(v), dtype=np.int64)
        for level in reversed(self._sum):
            # Exclusive prefix sums of each sample's block of children, and the block total.
            cum = np.take(level.reshape(-1, k), node, axis=0) @ self._prefix
            # Keep v strictly below the block's own total, so rounding never steps past the
            # last child with mass.
            np.minimum(v, np.nextafter(cum[:, k], 0.0), out=v)
            # The first child whose upper bound exceeds v (there is one, the last, by the clip).
            child = np.argmin(cum[:, 1:] <= v[:, None], axis=1)
            v -= cum.ravel()[flat_row + child]
            node = node * k + child
        return node


def _parents(node: I64, k: int) -> I64:
    """The parents of ``node`` in a tree of fanout ``k``, a run of equal parents once: a batch
    of consecutive leaves (an actor's, in a ring) then recomputes each of its parents once.
    Parents of nodes in no order may repeat, which recomputes them again and changes nothing."""
    up = node // k
    if len(up) <= k:
        return up
    first = np.empty(len(up), dtype=bool)
    first[0] = True
    np.not_equal(up[1:], up[:-1], out=first[1:])
    return up[first]


def _levels(capacity: int, k: int, fill: float) -> tuple[I64, F64, list[F64]]:
    """The levels of a tree of fanout ``k`` over ``capacity`` leaves, filled with ``fill``:
    where each ends in one flat array (leaves first; level l at ends[l]:ends[l + 1]), that
    array, and a view of each level."""
    ends = np.concatenate([[0], np.cumsum(_level_sizes(capacity, k))]).astype(np.int64)
    flat = np.full(int(ends[-1]), fill)
    return ends, flat, [flat[a:b] for a, b in itertools.pairwise(ends)]


def _level_sizes(capacity: int, k: int) -> list[int]:
    """Lengths of the tree levels, leaves first, each a multiple of ``k``; the last <= k."""
    sizes = [_round_up(capacity, k)]
    while sizes[-1] > k:
        sizes.append(_round_up(sizes[-1] // k, k))
    return sizes


def _round_up(n: int, k: int) -> int:
    return -(-n // k) * k


@dataclass(frozen=True, eq=False)
class Batch:
    """A sampled minibatch; all arrays have n = batch_size rows.

    From :meth:`PrioritizedReplay.sample`, ``obs``, ``next_obs``, ``reward`` and ``discount`` are
    column views of one gathered (n, 2 obs_size + 3) block, so not contiguous.
    """

    obs: F32
    """States, (n, obs_size)."""
    action: I64
    """Actions taken, (n,), in 0..n_actions-1."""
    reward: F32
    """(n-step) discounted returns R = sum_i gamma^i r_i, (n,)."""
    next_obs: F32
    """State after k <= n steps, (n, obs_size)."""
    discount: F32
    """Bootstrap factor gamma^k, 0 when the episode terminated, (n,)."""
    weight: F32
    """Importance weights (N P(i))^-beta / max_j (N P(j))^-beta, (n,), in (0, 1]."""
    index: I64
    """Slots in the buffer, (n,): pass them back to ``update_priorities``."""


class PrioritizedReplay:
    """A ring buffer of transitions sampled in proportion to ``(priority + eps)^alpha``.

    Storage is one preallocated float32 row per transition (obs, next_obs, action, reward,
    discount) for ``capacity`` transitions; when full, the oldest are overwritten.
    """

    def __init__(
        self,
        capacity: int,
        obs_size: int,
        alpha: float = 0.6,
        eps: float = 1e-6,
        seed: int | None = None,
        fanout: int = 16,
    ) -> None:
        if obs_size < 1:
            raise ValueError(f"obs_size must be >= 1, got {obs_size}")
        if not (math.isfinite(alpha) and alpha >= 0):
            raise ValueError(f"alpha must be >= 0, got {alpha}")
        if not (math.isfinite(eps) and eps > 0):
            raise ValueError(f"eps must be > 0, got {eps}")
        self.capacity = capacity
        self.obs_size = obs_size
        self.alpha = alpha
        self.eps = eps
        self.tree = SumTree(capacity, fanout)
        self.rng = np.random.default_rng(seed)
        # One row per transition, [obs | next_obs | action | reward | discount] in float32
        # (actions are small integers, exact in float32): a sample gathers one row per
        # transition instead of touching five arrays at random places.
        d = obs_size
        self._rows = np.zeros((capacity, 2 * d + 3), dtype=np.float32)
        self._obs = self._rows[:, :d]
        self._next_obs = self._rows[:, d : 2 * d]
        self._action = self._rows[:, 2 * d]
        self._reward = self._rows[:, 2 * d + 1]
        self._discount = self._rows[:, 2 * d + 2]
        self._pos = 0
        self._size = 0
        self.max_priority = 1.0
        """Largest raw priority seen (1 at first): what ``add`` gives transitions without one."""

    def __len__(self) -> int:
        return self._size

    def _weight(self, priority: NDArray[Any]) -> F64:
        return np.power(np.abs(priority.astype(np.float64)) + self.eps, self.alpha)

    def add(
        self,
        obs: ArrayLike,
        action: ArrayLike,
        reward: ArrayLike,
        next_obs: ArrayLike,
        discount: ArrayLike,
        priority: ArrayLike | None = None,
    ) -> I64:
        """Store n transitions; returns their slots, shape (n,).

        Shapes: ``obs``, ``next_obs`` (n, obs_size); ``action``, ``reward``, ``discount`` (n,);
        ``priority`` (n,) raw |TD errors| >= 0, or None for the largest priority seen so far
        (new experience is sampled at least once soon). If n > capacity only the last
        ``capacity`` are kept.
        """
        o = np.asarray(obs, dtype=np.float32).reshape(-1, self.obs_size)
        n = len(o)
        no = np.asarray(next_obs, dtype=np.float32).reshape(-1, self.obs_size)
        a = np.asarray(action, dtype=np.int64).reshape(-1)
        r = np.asarray(reward, dtype=np.float32).reshape(-1)
        d = np.asarray(discount, dtype=np.float32).reshape(-1)
        for name, arr in (("next_obs", no), ("action", a), ("reward", r), ("discount", d)):
            if len(arr) != n:
                raise ValueError(f"{name}: {len(arr)} rows for {n} transitions")
        if n and not (a.min() >= 0 and a.max() < 1 << 24):
            raise ValueError("actions must be integers in 0..2^24-1")
        if priority is None:
            p = np.full(n, self.max_priority)
        else:
            p = np.asarray(priority, dtype=np.float64).reshape(-1)
            if len(p) != n:
                raise ValueError(f"priority: {len(p)} values for {n} transitions")
            if not np.all(np.isfinite(p)):
                raise ValueError("priorities must be finite")
        if n == 0:
            return np.zeros(0, dtype=np.int64)
        if n > self.capacity:
            keep = slice(n - self.capacity, n)
            o, no, a, r, d, p = o[keep], no[keep], a[keep], r[keep], d[keep], p[keep]
            n = self.capacity
        if self._pos + n <= self.capacity:  # one block of rows: slices, not an index
            idx = np.arange(self._pos, self._pos + n)
            at: slice | I64 = slice(self._pos, self._pos + n)
        else:
            idx = at = (self._pos + np.arange(n)) % self.capacity
        self._obs[at] = o
        self._next_obs[at] = no
        self._action[at] = a
        self._reward[at] = r
        self._discount[at] = d
        self.tree._set(idx, self._weight(p))
        self.max_priority = max(self.max_priority, float(np.abs(p).max()))
        self._pos = int((self._pos + n) % self.capacity)
        self._size = min(self.capacity, self._size + n)
        return idx

    def sample(self, batch_size: int, beta: float = 0.4) -> Batch:
        """Draw ``batch_size`` transitions (stratified, with replacement) and their weights.

        ``beta`` in [0, 1] is the importance-sampling exponent (annealed towards 1, see
        :func:`linear_schedule`).
        """
        if self._size == 0:
            raise ValueError("cannot sample from an empty replay")
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        total = self.tree.total
        values = (np.arange(batch_size) + self.rng.random(batch_size)) * (total / batch_size)
        idx = self.tree.find(values)
        # Every stored transition has mass > 0, so this only guards against rounding.
        np.minimum(idx, self._size - 1, out=idx)
        # P(i) / P_min = w_i / w_min, so the weights need neither N nor the total.
        weight = np.power(self.tree.min / self.tree.get(idx), beta).astype(np.float32)
        rows = np.take(self._rows, idx, axis=0)
        d = self.obs_size
        return Batch(
            obs=rows[:, :d],
            action=rows[:, 2 * d].astype(np.int64),
            reward=rows[:, 2 * d + 1],
            next_obs=rows[:, d : 2 * d],
            discount=rows[:, 2 * d + 2],
            weight=weight,
            index=idx,
        )

    def update_priorities(self, index: ArrayLike, priority: ArrayLike) -> None:
        """Give the transitions in slots ``index`` (n,) new raw priorities ``priority`` (n,)."""
        idx = np.asarray(index, dtype=np.int64).reshape(-1)
        p = np.asarray(priority, dtype=np.float64).reshape(-1)
        if len(p) != len(idx):
            raise ValueError(f"priority: {len(p)} values for {len(idx)} slots")
        if len(idx) == 0:
            return
        if idx.min() < 0 or idx.max() >= self._size:
            raise IndexError(f"slot outside 0..{self._size - 1}")
        if not np.isfinite(p.sum()):
            raise ValueError("priorities must be finite")
        self.tree._set(idx, self._weight(p))
        self.max_priority = max(self.max_priority, float(np.abs(p).max()))

    def state_dict(self) -> Arrays:
        """Everything needed to continue exactly, as numpy arrays (only the filled rows).

        The generator's state is stored as the UTF-8 bytes of its JSON form (``rng``, uint8), so
        the whole dict can go into ``np.savez``.
        """
        n = self._size
        rng_state = json.dumps(self.rng.bit_generator.state).encode()
        return {
            "obs": self._obs[:n].copy(),
            "action": self._action[:n].astype(np.int64),
            "reward": self._reward[:n].copy(),
            "next_obs": self._next_obs[:n].copy(),
            "discount": self._discount[:n].copy(),
            "priority": self.tree.get(np.arange(n)),
            "pos": np.array(self._pos, dtype=np.int64),
            "capacity": np.array(self.capacity, dtype=np.int64),
            "alpha": np.array(self.alpha),
            "eps": np.array(self.eps),
            "max_priority": np.array(self.max_priority),
            "rng": np.frombuffer(rng_state, dtype=np.uint8).copy(),
        }

    def load_state_dict(self, state: Arrays) -> None:
        """Restore :meth:`state_dict` into a replay of the same capacity and obs_size."""
        capacity = int(state["capacity"])
        if capacity != self.capacity:
            raise ValueError(f"checkpoint capacity {capacity} != replay capacity {self.capacity}")
        obs = np.asarray(state["obs"], dtype=np.float32)
        if obs.ndim != 2 or obs.shape[1] != self.obs_size:
            raise ValueError(f"checkpoint obs shape {obs.shape} != (n, {self.obs_size})")
        n = len(obs)
        self.alpha = float(state["alpha"])
        self.eps = float(state["eps"])
        self.tree = SumTree(self.capacity, self.tree.fanout, self.tree.min_fanout)
        self._obs[:n] = obs
        self._next_obs[:n] = state["next_obs"]
        self._action[:n] = state["action"]
        self._reward[:n] = state["reward"]
        self._discount[:n] = state["discount"]
        self.tree.update(np.arange(n), state["priority"])
        self._pos = int(state["pos"])
        self._size = n
        self.max_priority = float(state["max_priority"])
        self.rng.bit_generator.state = json.loads(bytes(np.asarray(state["rng"])).decode())


def linear_schedule(start: float, end: float, steps: int) -> Callable[[float], float]:
    """``t -> start + (end - start) * min(t / steps, 1)`` (``end`` for every t when steps <= 0).

    For annealing beta from e.g. 0.4 to 1 over ``steps`` updates.
    """

    def value(t: float) -> float:
        if steps <= 0:
            return end
        frac = min(max(t / steps, 0.0), 1.0)
        return start + (end - start) * frac

    return value


class NStepAccumulator:
    """n-step transitions from the per-step output of an auto-resetting vector env.

    Call :meth:`push` once per environment step with that step's vectors. Each env keeps its last
    steps (at most n-1 between calls); a transition leaves when it has n rewards, or when its
    episode ends:

    - ``R = sum_{i<k} gamma^i r_i`` over the k <= n rewards it has collected;
    - ``next_obs``: the observation after those k steps (pass the *true* next observation: for
      ended envs the env's ``final_obs``, not the reset observation);
    - ``discount``: ``gamma^k``, or 0 when the episode *terminated*. At truncation (a time limit)
      every pending transition is flushed with ``gamma^k``: the learner still bootstraps.

    Vectorised over envs: the pending steps live in (n_envs, n) arrays indexed by step mod n.
    """

    def __init__(self, n_envs: int, n: int, gamma: float) -> None:
        if n_envs < 1 or n < 1:
            raise ValueError(f"n_envs and n must be >= 1, got {n_envs}, {n}")
        if not 0 <= gamma <= 1:
            raise ValueError(f"gamma must be in [0, 1], got {gamma}")
        self.n_envs = n_envs
        self.n = n
        self.gamma = gamma
        self._t = 0
        self._obs: F32 | None = None
        self._action = np.zeros((n_envs, n), dtype=np.int64)
        self._ret = np.zeros((n_envs, n), dtype=np.float64)
        self._age = np.zeros((n_envs, n), dtype=np.int64)
        self._valid = np.zeros((n_envs, n), dtype=bool)
        self._powers = gamma ** np.arange(n + 1, dtype=np.float64)

    @property
    def pending(self) -> int:
        """Steps held back, waiting for more rewards."""
        return int(self._valid.sum())

    def reset(self) -> None:
        """Drop every pending step (e.g. after the envs were reset from outside)."""
        self._valid[:] = False

    def push(
        self,
        obs: ArrayLike,
        action: ArrayLike,
        reward: ArrayLike,
        next_obs: ArrayLike,
        terminated: ArrayLike,
        truncated: ArrayLike,
    ) -> Arrays:
        """Add one step of every env; return the transitions it completes.

        Inputs: ``obs``, ``next_obs`` (n_envs, d); ``action``, ``reward``, ``terminated``,
        ``truncated`` (n_envs,). Returns a dict of m rows: ``obs`` (m, d) float32, ``action``
        (m,) int64, ``reward`` (m,) float32, ``next_obs`` (m, d) float32, ``discount`` (m,)
        float32 (m may be 0). The keys are the parameters of :meth:`PrioritizedReplay.add`:
        ``replay.add(**acc.push(...))`` stores them.
        """
        width = np.asarray(obs).reshape(self.n_envs, -1).shape[1]
        queue = TransitionQueue(self.n_envs * self.n, width)
        self.push_into(queue, obs, action, reward, next_obs, terminated, truncated)
        return {key: value.copy() for key, value in queue.head(len(queue)).items()}

    def push_into(
        self,
        queue: TransitionQueue,
        obs: ArrayLike,
        action: ArrayLike,
        reward: ArrayLike,
        next_obs: ArrayLike,
        terminated: ArrayLike,
        truncated: ArrayLike,
    ) -> int:
        """:meth:`push`, with the completed transitions appended to ``queue`` instead of
        returned; their number."""
        o = np.asarray(obs, dtype=np.float32).reshape(self.n_envs, -1)
        no = np.asarray(next_obs, dtype=np.float32).reshape(self.n_envs, -1)
        a = np.asarray(action, dtype=np.int64).reshape(self.n_envs)
        r = np.asarray(reward, dtype=np.float64).reshape(self.n_envs)
        term = np.asarray(terminated, dtype=bool).reshape(self.n_envs)
        done = term | np.asarray(truncated, dtype=bool).reshape(self.n_envs)
        if self._obs is None:
            self._obs = np.zeros((self.n_envs, self.n, o.shape[1]), dtype=np.float32)
        if o.shape[1] != self._obs.shape[2] or no.shape != o.shape:
            raise ValueError(f"obs {o.shape} / next_obs {no.shape}: expected (n_envs, d)")
        if queue.width != o.shape[1]:
            raise ValueError(f"the queue holds rows of {queue.width}, obs has {o.shape[1]}")
        queue.reserve(self.n_envs * self.n)
        slot = self._t % self.n
        self._t += 1
        self._obs[:, slot] = o
        start = len(queue)
        if kernels.nstep is not None:  # the same bookkeeping and copies in one compiled pass
            m = kernels.nstep(
                slot,
                a,
                r,
                done,
                term,
                no,
                self._obs,
                self._action,
                self._ret,
                self._age,
                self._valid,
                self._powers,
                queue.obs,
                queue.action,
                queue.reward,
                queue.next_obs,
                queue.discount,
                start,
            )
            queue.size += m
            return int(m)
        self._action[:, slot] = a
        self._ret[:, slot] = 0.0
        self._age[:, slot] = 0
        self._valid[:, slot] = True
        valid = self._valid
        self._ret += np.where(valid, self._powers[self._age] * r[:, None], 0.0)
        self._age += valid
        emitted = valid & (done[:, None] | (self._age >= self.n))
        env, col = np.nonzero(emitted)
        k = self._age[env, col]
        queue.extend(
            {
                "obs": self._obs[env, col],
                "action": self._action[env, col],
                "reward": self._ret[env, col].astype(np.float32),
                "next_obs": no[env],
                "discount": np.where(term[env], 0.0, self._powers[k]).astype(np.float32),
            }
        )
        self._valid[emitted] = False
        return len(env)


class TransitionQueue:
    """Transitions waiting to leave, in preallocated rows: :meth:`NStepAccumulator.push_into`
    appends at the back, the reader takes from the front (:meth:`head`, then :meth:`drop`);
    the rows grow when a push needs more.

    Arrays (``capacity`` rows; the first ``len(queue)`` hold transitions): ``obs`` and
    ``next_obs`` (capacity, width) float32, ``action`` (capacity,) int64, ``reward`` and
    ``discount`` (capacity,) float32, as :meth:`NStepAccumulator.push` returns them.
    """

    KEYS = ("obs", "action", "reward", "next_obs", "discount")

    def __init__(self, capacity: int, width: int) -> None:
        if capacity < 1 or width < 1:
            raise ValueError(f"capacity and width must be >= 1, got {capacity}, {width}")
        self.capacity = capacity
        self.width = width
        self.obs = np.empty((capacity, width), dtype=np.float32)
        self.next_obs = np.empty((capacity, width), dtype=np.float32)
        self.action = np.empty(capacity, dtype=np.int64)
        self.reward = np.empty(capacity, dtype=np.float32)
        self.discount = np.empty(capacity, dtype=np.float32)
        self.size = 0
        """Transitions held (the first rows)."""

    def __len__(self) -> int:
        return self.size

    def reserve(self, m: int) -> None:
        """Make room for ``m`` more transitions (the arrays at least double when they grow)."""
        if self.size + m <= self.capacity:
            return
        capacity = max(2 * self.capacity, self.size + m)
        for key in self.KEYS:
            old = getattr(self, key)
            new = np.empty((capacity, *old.shape[1:]), dtype=old.dtype)
            new[: self.size] = old[: self.size]
            setattr(self, key, new)
        self.capacity = capacity

    def extend(self, rows: Arrays) -> None:
        """Append ``rows`` (a dict of :data:`KEYS`, each of m rows)."""
        m = len(rows["obs"])
        self.reserve(m)
        for key in self.KEYS:
            getattr(self, key)[self.size : self.size + m] = rows[key]
        self.size += m

    def head(self, k: int) -> Arrays:
        """The first ``k`` transitions, as views (valid until the next :meth:`drop` or push)."""
        k = min(k, self.size)
        return {key: getattr(self, key)[:k] for key in self.KEYS}

    def drop(self, k: int) -> None:
        """Remove the first ``k`` transitions; the rest move to the front."""
        k = min(k, self.size)
        rest = self.size - k
        for key in self.KEYS:
            array = getattr(self, key)
            array[:rest] = array[k : self.size]  # numpy copies overlapping ranges correctly
        self.size = rest
