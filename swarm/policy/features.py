"""The one state encoding shared by training and the runtime's learned policy.

A learned policy sees an :class:`~swarm.policy.base.Observation` through two steps:

1. :func:`features_of`: the *raw* feature vector of :func:`~swarm.policy.base.paper_features`
   (``kind="paper"``, 8 numbers) or :func:`~swarm.policy.base.extended_features`
   (``kind="extended"``, 10 numbers). Layout ``[ref_x, ref_y, target_x, target_y, o1_x, o1_y,
   o2_x, o2_y(, vref_x, vref_y)]``: four vectors from the follower [m, world frame] and, for
   ``extended``, the reference robot's estimated velocity [m/s, world frame].
2. :func:`encode`: a fixed scaling of that vector into roughly [-1, 1], float32, the network's
   input. Three encodings (:func:`encoded_size` long):

   - ``"polar"``: each of the 4 position vectors becomes ``(angle / pi, min(distance, 2 m) / 2 m)``
     with ``angle = atan2(y, x)`` in [-pi, pi] (world frame; a zero vector has angle 0), so
     angles lie in [-1, 1] and distances in [0, 1] (everything beyond 2 m, the far placeholder
     for a missing obstacle included, reads as 1); the velocity becomes
     ``clip(v / 0.2 m/s, -1, 1)`` per component. The angle is discontinuous where a vector
     crosses the -x axis (+1 and -1 are the same direction); the issue's prototype learned well
     with it all the same.
   - ``"cartesian"``: positions divided by 2 m, the velocity by 0.2 m/s, not clipped (the far
     placeholder at 5 m reads as 2.5).
   - ``"unit"``: each position vector becomes three numbers, its direction ``(cos angle,
     sin angle)`` (``(1, 0)`` for a zero vector) and ``min(distance, 2 m) / 2 m``; the velocity
     as in ``polar``. 12 numbers for ``paper``, 14 for ``extended``. The direction is continuous
     (no jump at the -x axis) and a heading's alignment with it, ``cos(angle - heading)``, is
     linear in the input, while the distance stays apart from it as in ``polar``.

The training environment (:class:`swarm.learn.env.FormationEnv`) computes the raw vector in bulk
with :func:`raw_features`, the vectorised twin of :func:`features_of` (a test checks that they
agree), and calls the same :func:`encode`, so a policy trained there sees at run time exactly
what it was trained on. Pure numpy, vectorised over leading dimensions.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm.policy.base import (
    DEFAULT_FAR,
    PAPER_N_OBSTACLES,
    Observation,
    Scene,
    extended_features,
    paper_features,
)

StateKind = Literal["paper", "extended"]
Encoding = Literal["cartesian", "polar", "unit"]

STATE_KINDS: tuple[StateKind, ...] = ("paper", "extended")
"""Raw state layouts: the paper's 8 numbers, or those plus the reference velocity (10)."""

ENCODINGS: tuple[Encoding, ...] = ("cartesian", "polar", "unit")
"""Scalings of the raw state into the network input."""

N_POSITION_VECTORS = 4
"""Position vectors in every raw state: reference, target, two nearest obstacles."""

POSITION_SCALE_M = 2.0
"""Distances are divided by this [m] (and clipped to it in ``polar``)."""

VELOCITY_SCALE_MPS = 0.2
"""Velocities are divided by this [m/s] (and clipped to [-1, 1] in ``polar``); the leader moves
at 0.08 m/s by default, so its estimate stays well inside."""

_SIZES: dict[str, int] = {"paper": 2 * N_POSITION_VECTORS, "extended": 2 * N_POSITION_VECTORS + 2}


def state_size(kind: str) -> int:
    """Length of the raw and encoded state of ``kind``: 8 (``paper``) or 10 (``extended``)."""
    try:
        return _SIZES[kind]
    except KeyError:
        raise ValueError(f"state kind must be one of {STATE_KINDS}, got {kind!r}") from None


def encoded_size(kind: str, encoding: str) -> int:
    """Length of the network input of ``kind`` under ``encoding``: :func:`state_size`, or for
    ``unit`` one more number per position vector (12 and 14)."""
    if encoding not in ENCODINGS:
        raise ValueError(f"encoding must be one of {ENCODINGS}, got {encoding!r}")
    return state_size(kind) + (N_POSITION_VECTORS if encoding == "unit" else 0)


def encode(raw: ArrayLike, encoding: str) -> NDArray[np.float32]:
    """Scale raw states into the network input (see the module docstring).

    Args:
        raw: raw states, shape (..., 8) or (..., 10), layout of
            :func:`~swarm.policy.base.paper_features` / :func:`extended_features`
            [m and m/s, world frame].
        encoding: ``"polar"`` or ``"cartesian"``.

    Returns:
        A new float32 array, shape (..., :func:`encoded_size`).

    Raises:
        ValueError: on an unknown encoding or a last dimension other than 8 or 10.
    """
    x = np.asarray(raw, dtype=np.float64)
    d = x.shape[-1] if x.ndim else 0
    if d not in (8, 10):
        raise ValueError(f"raw state must have last dimension 8 or 10, got shape {x.shape}")
    n_pos = 2 * N_POSITION_VECTORS
    if encoding == "unit":
        px = x[..., 0:n_pos:2]
        py = x[..., 1:n_pos:2]
        dist = np.hypot(px, py)
        zero = dist < 1e-12
        safe = np.where(zero, 1.0, dist)
        unit = np.empty((*x.shape[:-1], 3 * N_POSITION_VECTORS + d - n_pos), dtype=np.float32)
        unit[..., 0 : 3 * N_POSITION_VECTORS : 3] = np.where(zero, 1.0, px / safe)
        unit[..., 1 : 3 * N_POSITION_VECTORS : 3] = np.where(zero, 0.0, py / safe)
        unit[..., 2 : 3 * N_POSITION_VECTORS : 3] = (
            np.minimum(dist, POSITION_SCALE_M) / POSITION_SCALE_M
        )
        if d > n_pos:
            unit[..., 3 * N_POSITION_VECTORS :] = np.clip(
                x[..., n_pos:] / VELOCITY_SCALE_MPS, -1.0, 1.0
            )
        return unit
    out = np.empty(x.shape, dtype=np.float32)
    if encoding == "polar":
        px = x[..., 0:n_pos:2]
        py = x[..., 1:n_pos:2]
        out[..., 0:n_pos:2] = np.arctan2(py, px) / math.pi
        out[..., 1:n_pos:2] = np.minimum(np.hypot(px, py), POSITION_SCALE_M) / POSITION_SCALE_M
        if d > n_pos:
            out[..., n_pos:] = np.clip(x[..., n_pos:] / VELOCITY_SCALE_MPS, -1.0, 1.0)
    elif encoding == "cartesian":
        out[..., :n_pos] = x[..., :n_pos] / POSITION_SCALE_M
        if d > n_pos:
            out[..., n_pos:] = x[..., n_pos:] / VELOCITY_SCALE_MPS
    else:
        raise ValueError(f"encoding must be one of {ENCODINGS}, got {encoding!r}")
    return out


def features_of(obs: Observation, kind: str) -> NDArray[np.float64]:
    """The raw state of ``obs``: :func:`paper_features` (8,) or :func:`extended_features` (10,)
    with their defaults (two nearest obstacles, far placeholder at 5 m) [m, m/s, world frame]."""
    if kind == "paper":
        return paper_features(obs)
    if kind == "extended":
        return extended_features(obs)
    raise ValueError(f"state kind must be one of {STATE_KINDS}, got {kind!r}")


def scene_features(scene: Scene, kind: str, encoding: str) -> list[float]:
    """``encode(features_of(scene.observation(), kind), encoding)`` in plain floats (before the
    cast to float32): the network input of one scene, :func:`encoded_size` numbers.

    The same operations on the same numbers as the array path (the two nearest bodies by
    ``sqrt(x^2 + y^2) - radius``, ties to the earlier body, as the stable sort of
    :func:`~swarm.policy.base.surface_order`), so the float32 inputs agree (a test checks it).
    """
    size = state_size(kind)
    if encoding not in ENCODINGS:
        raise ValueError(f"encoding must be one of {ENCODINGS}, got {encoding!r}")
    rx, ry = scene.reference
    tx, ty = scene.target
    vectors = [(rx, ry), (tx, ty)]
    surface = [
        math.sqrt(x * x + y * y) - r for (x, y), r in zip(scene.bodies, scene.radii, strict=True)
    ]
    nearest = sorted(range(len(surface)), key=surface.__getitem__)[:PAPER_N_OBSTACLES]
    vectors.extend(scene.bodies[i] for i in nearest)
    if len(nearest) < PAPER_N_OBSTACLES:
        norm = math.hypot(tx, ty)
        far = (
            (-DEFAULT_FAR, 0.0)
            if norm < 1e-9
            else (-DEFAULT_FAR * tx / norm, -DEFAULT_FAR * ty / norm)
        )
        vectors.extend([far] * (PAPER_N_OBSTACLES - len(nearest)))
    velocity = scene.reference_velocity if size > 2 * N_POSITION_VECTORS else ()
    out: list[float] = []
    if encoding == "cartesian":
        for x, y in vectors:
            out += (x / POSITION_SCALE_M, y / POSITION_SCALE_M)
        out += (v / VELOCITY_SCALE_MPS for v in velocity)
        return out
    for x, y in vectors:
        d = math.hypot(x, y)
        scaled = min(d, POSITION_SCALE_M) / POSITION_SCALE_M
        if encoding == "polar":
            out += (math.atan2(y, x) / math.pi, scaled)
        elif d < 1e-12:
            out += (1.0, 0.0, scaled)
        else:
            out += (x / d, y / d, scaled)
    out += (min(max(v / VELOCITY_SCALE_MPS, -1.0), 1.0) for v in velocity)
    return out


def two_nearest(
    rel: ArrayLike, radii: ArrayLike, present: ArrayLike
) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
    """The two nearest present bodies of n followers by surface distance, as
    :func:`~swarm.policy.base.surface_order` picks them for one.

    Args:
        rel: vectors follower -> bodies, (n, B, 2) [m, world frame].
        radii: body radii, (n, B) [m].
        present: which bodies are sensed, (n, B) bool.

    Returns:
        ``(indices (n, 2) int, exists (n, 2) bool)``: the nearest and second nearest body by
        ``|rel| - radius`` (ties to the lower index, as a stable sort), and whether each is
        a present body (with fewer than two present, the index of a missing one is arbitrary).
    """
    r = np.asarray(rel, dtype=np.float64)
    rad = np.asarray(radii, dtype=np.float64)
    ok = np.asarray(present, dtype=bool)
    n, b = ok.shape
    sd = np.where(ok, np.hypot(r[..., 0], r[..., 1]) - rad, np.inf)
    rows = np.arange(n)
    first = np.argmin(sd, axis=1)
    ok1 = ok[rows, first]
    if b < 2:
        return np.stack([first, first], axis=1), np.stack([ok1, np.zeros(n, dtype=bool)], axis=1)
    sd[rows, first] = np.inf
    second = np.argmin(sd, axis=1)
    ok2 = ok[rows, second] & (second != first)
    return np.stack([first, second], axis=1), np.stack([ok1, ok2], axis=1)


def raw_features(
    rel: ArrayLike,
    present: ArrayLike,
    radii: ArrayLike,
    offset: ArrayLike,
    ref_velocity: ArrayLike,
    kind: str,
    far: float = DEFAULT_FAR,
) -> NDArray[np.float64]:
    """The vectorised twin of :func:`features_of`: the raw states of n followers at once.

    Row ``i`` equals ``features_of(build_observation(rel[i, 0], offset[i], rel[i][present[i]],
    radii[i][present[i]], reference_velocity=ref_velocity[i]), kind)`` (to rounding).

    Args:
        rel: vectors follower -> bodies, (n, B, 2) [m, world frame]; body 0 is the reference
            (sensed: it is one of the nearest bodies too).
        present: which bodies are sensed, (n, B) bool.
        radii: body radii, (n, B) [m].
        offset: formation offsets, (n, 2) [m, world frame].
        ref_velocity: estimated reference velocities, (n, 2) [m/s, world frame].
        kind: ``paper`` or ``extended``.
        far: distance of the placeholder of a missing obstacle [m].

    Returns:
        (n, 8) or (n, 10) raw states [m, m/s, world frame].
    """
    size = state_size(kind)
    r = np.asarray(rel, dtype=np.float64)
    n = r.shape[0]
    ref = r[:, 0]
    target = ref + np.asarray(offset, dtype=np.float64)
    idx, ok = two_nearest(r, radii, present)
    near = np.take_along_axis(r, idx[..., None], axis=1)
    norm = np.hypot(target[:, 0], target[:, 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        placeholder = np.where(
            (norm < 1e-9)[:, None],
            np.array([-far, 0.0]),
            -far * target / norm[:, None],
        )
    near = np.where(ok[..., None], near, placeholder[:, None, :])
    out = np.empty((n, size))
    out[:, 0:2] = ref
    out[:, 2:4] = target
    out[:, 4:8] = near.reshape(n, 4)
    if kind == "extended":
        out[:, 8:10] = ref_velocity
    return out


def encoded_features(obs: Observation, kind: str, encoding: str) -> NDArray[np.float32]:
    """``encode(features_of(obs, kind), encoding)``: the network input for one observation."""
    return encode(features_of(obs, kind), encoding)
