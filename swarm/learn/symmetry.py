"""The symmetries of the formation tasks, for augmenting sampled transitions.

The 8 actions are the headings ``j * pi/4``, and every state entry is a vector from the follower
(or a velocity) in the world frame, so the 16 elements of the dihedral group D8 (rotations by
``k * pi/4`` and the reflections ``y -> -y`` followed by them) map a state to another valid
state and heading ``j`` to heading ``(k + j) mod 8`` (reflected: ``(k - j) mod 8``). The
environment's dynamics, rewards and the shield commute with them; only the arena's walls and
its 2.5 x 2 m aspect break the symmetry, and the follower does not sense those. Training on a
random group element of each sampled transition therefore asks the Q-network for what it must
learn anyway, ``Q(g s, g a) = Q(s, a)``, from 16 times as many examples, and lets it resolve the
small differences between neighbouring headings the same way in every direction.

Layout of an encoded state (:mod:`swarm.policy.features`, :mod:`swarm.policy.shield`): 4
position vectors, for ``extended`` a velocity, for a shielded state then 8 mask entries, one per
heading. ``polar`` vectors are ``(angle / pi, distance / 2 m)``: a group element adds to or
negates the angle (wrapped into [-1, 1)) and keeps the distance; ``cartesian`` vectors,
``unit`` directions and every velocity rotate as vectors (a clipped velocity rotates only
approximately, which is rare at the leader's 0.08 m/s against the 0.2 m/s scale). Pure numpy.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm.geometry import N_ACTIONS
from swarm.policy.features import N_POSITION_VECTORS, encoded_size, state_size

GROUP_SIZE = 2 * N_ACTIONS
"""Elements of D8: 8 rotations, each with and without the reflection."""

F32 = NDArray[np.float32]
I64 = NDArray[np.int64]


def transform_actions(action: ArrayLike, k: ArrayLike, reflect: ArrayLike) -> I64:
    """Heading indices under the group elements: ``(k + s * a) mod 8`` with ``s = -1`` where
    ``reflect``, else 1; shapes broadcast, int64."""
    a = np.asarray(action, dtype=np.int64)
    sign = np.where(np.asarray(reflect, dtype=bool), -1, 1)
    out: I64 = np.mod(np.asarray(k, dtype=np.int64) + sign * a, N_ACTIONS)
    return out


def transform_states(
    obs: ArrayLike,
    k: ArrayLike,
    reflect: ArrayLike,
    *,
    state: str,
    encoding: str,
    shield: bool,
) -> F32:
    """Encoded states (n, d) under per-row group elements ``k`` (n,) in 0..7 and ``reflect``
    (n,) bool: first reflect ``y -> -y`` where asked, then rotate by ``k * pi/4``.

    Returns a new float32 (n, d) array; ``d`` must be the layout's size.
    """
    x = np.array(obs, dtype=np.float32, copy=True)
    n = x.shape[0]
    d = encoded_size(state, encoding) + (N_ACTIONS if shield else 0)
    if x.ndim != 2 or x.shape[1] != d:
        raise ValueError(f"states must be (n, {d}) for this layout, got {x.shape}")
    kk = np.broadcast_to(np.asarray(k, dtype=np.int64), (n,))
    ref = np.broadcast_to(np.asarray(reflect, dtype=bool), (n,))
    sign = np.where(ref, -1.0, 1.0).astype(np.float32)
    xs, ys = _vector_columns(state, encoding)
    if encoding == "polar":
        angles = np.arange(0, 2 * N_POSITION_VECTORS, 2)
        ang = x[:, angles] * sign[:, None] + (kk / 4.0)[:, None]
        x[:, angles] = np.mod(ang + 1.0, 2.0) - 1.0
    if len(xs):
        theta = kk * (math.pi / 4.0)
        c = np.cos(theta).astype(np.float32)[:, None]
        s = np.sin(theta).astype(np.float32)[:, None]
        vx = x[:, xs]
        vy = x[:, ys] * sign[:, None]
        x[:, xs] = c * vx - s * vy
        x[:, ys] = s * vx + c * vy
    if shield:
        mask = x[:, -N_ACTIONS:].copy()
        j = np.arange(N_ACTIONS)[None, :]
        dest = transform_actions(j, kk[:, None], ref[:, None])
        out_mask = np.empty_like(mask)
        np.put_along_axis(out_mask, dest, mask, axis=1)
        x[:, -N_ACTIONS:] = out_mask
    return x


def _vector_columns(state: str, encoding: str) -> tuple[I64, I64]:
    """Columns (x, y) of the entries that rotate as vectors in an encoded state."""
    n_pos = 2 * N_POSITION_VECTORS
    if encoding == "polar":
        xs = list(range(n_pos, state_size(state), 2))  # the velocity only
    elif encoding == "cartesian":
        xs = list(range(0, state_size(state), 2))
    elif encoding == "unit":
        xs = [3 * i for i in range(N_POSITION_VECTORS)]  # the directions
        xs += list(range(3 * N_POSITION_VECTORS, encoded_size(state, encoding), 2))
    else:
        raise ValueError(f"unknown encoding {encoding!r}")
    cols = np.array(xs, dtype=np.int64)
    return cols, cols + 1


def random_elements(rng: np.random.Generator, n: int) -> tuple[I64, NDArray[np.bool_]]:
    """``n`` group elements drawn uniformly: rotations (n,) in 0..7 and reflections (n,)."""
    k: I64 = rng.integers(0, N_ACTIONS, size=n)
    reflect: NDArray[np.bool_] = rng.random(n) < 0.5
    return k, reflect


class Augmenter:
    """Applies random group elements to batches of one state layout, fast.

    For the ``cartesian`` and ``unit`` encodings every element is a linear map of the encoded
    state (rotation blocks, the identity on distances, a permutation of the mask entries), so
    the 16 matrices are built once (from :func:`transform_states` of the unit vectors) and a
    batch costs one batched matrix product; ``polar`` falls back to :func:`transform_states`.
    """

    def __init__(self, state: str, encoding: str, shield: bool, seed: int = 0) -> None:
        self.state, self.encoding, self.shield = state, encoding, shield
        self.size = encoded_size(state, encoding) + (N_ACTIONS if shield else 0)
        self.rng = np.random.default_rng(seed)
        self._maps: F32 | None = None
        if encoding in ("cartesian", "unit"):
            eye = np.eye(self.size, dtype=np.float32)
            maps = np.empty((GROUP_SIZE, self.size, self.size), dtype=np.float32)
            for g in range(GROUP_SIZE):
                k, reflect = g % N_ACTIONS, g >= N_ACTIONS
                # Row i of the image of the basis is the image of e_i: the map's column i.
                maps[g] = self._transform(eye, np.int64(k), np.bool_(reflect)).T
            self._maps = maps

    def _transform(self, x: ArrayLike, k: ArrayLike, reflect: ArrayLike) -> F32:
        return transform_states(
            x, k, reflect, state=self.state, encoding=self.encoding, shield=self.shield
        )

    def __call__(self, obs: F32, next_obs: F32, action: ArrayLike) -> tuple[F32, F32, I64]:
        """``(g obs, g next_obs, g action)`` with one random element ``g`` per row."""
        n = len(obs)
        k, reflect = random_elements(self.rng, n)
        if self._maps is None:
            return (
                self._transform(obs, k, reflect),
                self._transform(next_obs, k, reflect),
                transform_actions(action, k, reflect),
            )
        m = self._maps[k + N_ACTIONS * reflect]  # (n, d, d)
        both = np.stack([np.asarray(obs, np.float32), np.asarray(next_obs, np.float32)], axis=2)
        out = np.matmul(m, both)  # (n, d, 2)
        return (
            np.ascontiguousarray(out[..., 0]),
            np.ascontiguousarray(out[..., 1]),
            transform_actions(action, k, reflect),
        )
