"""Tests of the state encoding shared by training and the runtime's learned policy."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm.policy.base import build_observation, extended_features, paper_features, surface_order
from swarm.policy.features import (
    ENCODINGS,
    STATE_KINDS,
    encode,
    encoded_features,
    encoded_size,
    features_of,
    raw_features,
    state_size,
    two_nearest,
)

RAW = np.array([1.0, 0.0, 0.0, 1.0, -1.0, 0.0, 0.0, -3.0, 0.1, -0.3])
"""Reference +x 1 m, target +y 1 m, obstacle -x 1 m, obstacle -y 3 m, v_ref (0.1, -0.3) m/s."""


def test_state_sizes_and_names() -> None:
    assert STATE_KINDS == ("paper", "extended")
    assert ENCODINGS == ("cartesian", "polar", "unit")
    assert state_size("paper") == 8
    assert state_size("extended") == 10
    assert [encoded_size(k, "unit") for k in STATE_KINDS] == [12, 14]
    assert encoded_size("extended", "polar") == 10
    with pytest.raises(ValueError):
        encoded_size("paper", "log")
    with pytest.raises(ValueError):
        state_size("full")


def test_polar_by_hand() -> None:
    out = encode(RAW, "polar")
    # (angle/pi, min(d, 2)/2) per vector; velocity / 0.2 clipped to [-1, 1].
    expected = [0.0, 0.5, 0.5, 0.5, 1.0, 0.5, -0.5, 1.0, 0.5, -1.0]
    np.testing.assert_allclose(out, expected, atol=1e-7)
    assert out.dtype == np.float32
    np.testing.assert_allclose(encode(RAW[:8], "polar"), expected[:8], atol=1e-7)


def test_cartesian_by_hand() -> None:
    out = encode(RAW, "cartesian")
    expected = [0.5, 0.0, 0.0, 0.5, -0.5, 0.0, 0.0, -1.5, 0.5, -1.5]
    np.testing.assert_allclose(out, expected, atol=1e-7)
    assert out.dtype == np.float32


def test_unit_by_hand() -> None:
    out = encode(RAW, "unit")
    # (cos, sin, min(d, 2)/2) per vector; velocity / 0.2 clipped to [-1, 1].
    expected = [1, 0, 0.5, 0, 1, 0.5, -1, 0, 0.5, 0, -1, 1.0, 0.5, -1.0]
    np.testing.assert_allclose(out, expected, atol=1e-7)
    assert out.dtype == np.float32
    np.testing.assert_allclose(encode(np.zeros(8), "unit")[:3], [1.0, 0.0, 0.0])  # zero vector


@pytest.mark.parametrize("encoding", ENCODINGS)
@pytest.mark.parametrize("size", [8, 10])
def test_vectorised_over_leading_dims(encoding: str, size: int) -> None:
    rng = np.random.default_rng(0)
    raw = rng.normal(0.0, 1.0, (3, 4, size))
    out = encode(raw, encoding)
    kind = "paper" if size == 8 else "extended"
    assert out.shape == (*raw.shape[:-1], encoded_size(kind, encoding))
    for i in range(3):
        for j in range(4):
            np.testing.assert_array_equal(out[i, j], encode(raw[i, j], encoding))


def test_polar_angles_and_distances_in_range() -> None:
    rng = np.random.default_rng(1)
    out = encode(rng.normal(0.0, 3.0, (1000, 10)), "polar")
    assert np.all(np.abs(out) <= 1.0)
    assert np.all(out[:, 1:8:2] >= 0.0)


def test_rejects_bad_input() -> None:
    with pytest.raises(ValueError):
        encode(np.zeros(9), "polar")
    with pytest.raises(ValueError):
        encode(np.zeros(8), "spherical")


def test_features_of_is_the_runtime_featurisation() -> None:
    obs = build_observation(
        (0.3, 0.1),
        (0.0, -0.3),
        [(0.3, 0.1), (0.2, -0.5), (-1.0, 0.0)],
        [0.0365, 0.0365, 0.08],
        static=[False, False, True],
        reference_index=0,
        reference_velocity=(0.05, -0.02),
    )
    np.testing.assert_array_equal(features_of(obs, "paper"), paper_features(obs))
    np.testing.assert_array_equal(features_of(obs, "extended"), extended_features(obs))
    np.testing.assert_array_equal(
        encoded_features(obs, "extended", "polar"), encode(extended_features(obs), "polar")
    )
    with pytest.raises(ValueError):
        features_of(obs, "full")


def test_far_placeholder_reads_as_far_and_behind() -> None:
    obs = build_observation((0.5, 0.0), (0.0, 0.5), np.zeros((0, 2)), np.zeros(0))
    out = encode(features_of(obs, "paper"), "polar")
    target_angle = math.atan2(0.5, 0.5) / math.pi
    # Both missing obstacles: 5 m straight behind as seen from the target -> distance 1.
    np.testing.assert_allclose(out[[5, 7]], [1.0, 1.0])
    np.testing.assert_allclose(out[[4, 6]], [target_angle - 1.0] * 2, atol=1e-6)


# ---------------------------------------------------------------------------------------------
# raw_features / two_nearest: the vectorised twins of features_of
# ---------------------------------------------------------------------------------------------


def _random_scenes(
    seed: int, n: int = 300, b: int = 6
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """n random scenes of b bodies (body 0 the reference, always present): rel, present,
    radii, offset, reference velocity; some with zero target vectors, some with one body."""
    rng = np.random.default_rng(seed)
    rel = rng.uniform(-1.5, 1.5, (n, b, 2))
    present = rng.random((n, b)) < 0.5
    present[:, 0] = True
    present[: n // 10, 1:] = False  # the reference alone: both placeholders
    radii = rng.uniform(0.02, 0.12, (n, b))
    offset = rng.uniform(-0.5, 0.5, (n, 2))
    offset[n // 10 : n // 5] = -rel[n // 10 : n // 5, 0]  # at the target: placeholder (-far, 0)
    velocity = rng.normal(0.0, 0.1, (n, 2))
    return rel, present, radii, offset, velocity


@pytest.mark.parametrize("kind", STATE_KINDS)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_raw_features_equal_features_of_row_by_row(kind: str, seed: int) -> None:
    rel, present, radii, offset, velocity = _random_scenes(seed)
    out = raw_features(rel, present, radii, offset, velocity, kind)
    assert out.shape == (len(rel), state_size(kind))
    for i in range(len(rel)):
        obs = build_observation(
            rel[i, 0],
            offset[i],
            rel[i][present[i]],
            radii[i][present[i]],
            reference_index=0,
            reference_velocity=velocity[i],
        )
        np.testing.assert_allclose(out[i], features_of(obs, kind), rtol=0, atol=1e-12)


def test_two_nearest_is_the_runtime_order() -> None:
    rel, present, radii, _, _ = _random_scenes(3)
    idx, ok = two_nearest(rel, radii, present)
    assert idx.shape == ok.shape == (len(rel), 2)
    for i in range(len(rel)):
        rows = np.flatnonzero(present[i])
        order = rows[surface_order(rel[i, rows], radii[i, rows])][:2]
        np.testing.assert_array_equal(ok[i], np.arange(2) < len(order))
        np.testing.assert_array_equal(idx[i][ok[i]], order)


def test_two_nearest_of_one_body() -> None:
    idx, ok = two_nearest(np.ones((2, 1, 2)), np.zeros((2, 1)), np.array([[True], [False]]))
    np.testing.assert_array_equal(idx, [[0, 0], [0, 0]])
    np.testing.assert_array_equal(ok, [[True, False], [False, False]])
