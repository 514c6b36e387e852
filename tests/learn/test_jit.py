"""The training env's compiled kernels give the numpy twins' bits (swarm.learn.env.jit)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from swarm.learn.env import jit
from swarm.policy import shield

pytestmark = pytest.mark.skipif(jit.ENGINE != "numba", reason="numba is not installed")

KW = {"dt": 0.05, "speed": 0.2, "safety_distance": 0.18, "robot_radius": 0.0365}


def _inputs(rng: np.random.Generator, n: int, b: int, spread: float) -> tuple[np.ndarray, ...]:
    rel = rng.uniform(-spread, spread, (n, b, 2))
    radii = rng.uniform(0.03, 0.1, (n, b))
    present = rng.random((n, b)) < 0.8
    static = rng.random((n, b)) < 0.5
    static[:, 0] = False
    vref = rng.normal(0.0, 0.2, (n, 2))
    vown = rng.normal(0.0, 0.2, (n, 2))
    return rel, radii, present, static, vref, vown


@pytest.mark.parametrize("spread", [0.12, 0.3, 1.0])
def test_the_compiled_shield_gives_the_numpy_masks(spread: float) -> None:
    # spread 0.12: most followers have no safe heading (the fallback's argmax decides).
    rng = np.random.default_rng(int(spread * 100))
    for b in (1, 3, 6):
        args = _inputs(rng, 2000, b, spread)
        expected = shield.shield_masks(*args, **KW)
        got = jit.shield_masks(*args, **KW)
        assert got.dtype == np.bool_ and got.shape == (2000, 8)
        np.testing.assert_array_equal(got, expected)
        assert got.any(axis=1).all()


def test_the_compiled_shield_takes_the_params_and_no_present_body() -> None:
    rng = np.random.default_rng(7)
    rel, radii, present, static, vref, vown = _inputs(rng, 500, 4, 0.4)
    present[:100] = False  # nothing sensed: every heading safe
    params = shield.ShieldParams(tau=0.3, lookahead_steps=6, substeps=3)
    got = jit.shield_masks(rel, radii, present, static, vref, vown, params=params, **KW)
    want = shield.shield_masks(rel, radii, present, static, vref, vown, params=params, **KW)
    np.testing.assert_array_equal(got, want)
    assert got[:100].all()


@pytest.mark.parametrize("spread", [0.2, 0.5, 1.0])
def test_the_compiled_shield_closes_the_numpy_gaps(spread: float) -> None:
    """Closed gaps between cylinders and between a cylinder and a wall, near and out of the
    horizon's reach, with targets inside and outside their hulls: the numpy masks, with the
    walls and without them."""
    rng = np.random.default_rng(int(spread * 100) + 1)
    kw = KW | {"safety_distance": 0.1}
    for b in (2, 4, 6):
        rel, radii, present, static, vref, vown = _inputs(rng, 2000, b, spread)
        static = rng.random((2000, b)) < 0.8
        static[:, 0] = False
        pos = rng.uniform(0.0, 1.0, (2000, 2)) * rng.choice([0.2, 2.0], (2000, 1))
        walls = shield.arena_walls(pos, 2.5, 2.0)
        target = rel[:, 0] + rng.uniform(-0.4, 0.4, (2000, 2))
        args = (rel, radii, present, static, vref, vown)
        for params in (shield.ShieldParams(gaps=0.05), shield.ShieldParams(gaps=0.2, walls=False)):
            want = shield.shield_masks(*args, walls=walls, target=target, params=params, **kw)
            opened = shield.shield_masks(*args, walls=walls, params=shield.ShieldParams(), **kw)
            assert (want != opened).any()  # the gaps do close headings
            got = jit.shield_masks(*args, walls=walls, target=target, params=params, **kw)
            np.testing.assert_array_equal(got, want)
        with pytest.raises(ValueError, match="targets"):
            jit.shield_masks(*args, walls=walls, params=shield.ShieldParams(gaps=0.05), **kw)


_RUN = """
import sys
import numpy as np
from swarm.learn.config import TrainConfig
from swarm.learn.env import EnvConfig, FormationEnv, jit
from swarm.learn.setup import make_env
if sys.argv[2] == "train":
    env = make_env(TrainConfig(), 256, seed=3)
elif sys.argv[2] == "gaps":  # the shield of models/reach: walls and closed gaps
    env = make_env(TrainConfig(shield_gaps=0.03), 256, seed=3)
else:  # sensing errors, the extended state, keeping on every path
    env = FormationEnv(EnvConfig(
        n_envs=256, seed=3, shield=True, encoding="unit", state="extended", task=sys.argv[2],
        bearing_noise=0.03, distance_noise=0.01, dropout=0.2, delay_steps=2,
        randomize_sensing=True, keep_paths=("circle", "square", "random"), max_steps=120,
    ))
env.reset(seed=3)
rng = np.random.default_rng(3)
rows = []
for _ in range(400):
    obs, reward, term, trunc, info = env.step(rng.integers(0, 8, 256))
    rows.append(np.concatenate([obs.ravel(), reward, term, trunc]))
np.save(sys.argv[1], np.stack(rows))
print(jit.ENGINE)
"""


@pytest.mark.parametrize("case", ["train", "gaps", "keep"])
def test_a_compiled_env_run_is_the_numpy_run_bit_for_bit(tmp_path: Path, case: str) -> None:
    """400 steps of 256 shielded envs (episodes end, reset, collide): the same observations,
    rewards and ends with SWARM_JIT=0 (numpy) and with numba; the training env (reaching), the
    same with closed gaps in its shield, and keeping with sensing errors and the extended
    state."""
    out = {}
    for engine, flag in (("numba", "1"), ("numpy", "0")):
        path = tmp_path / f"{engine}.npy"
        env = os.environ | {"SWARM_JIT": flag}
        run = subprocess.run(
            [sys.executable, "-c", _RUN, str(path), case],
            env=env,
            capture_output=True,
            text=True,
            timeout=120,
            check=True,
        )
        assert run.stdout.strip() == engine
        out[engine] = np.load(path)
    assert out["numba"].shape[0] == 400
    np.testing.assert_array_equal(out["numba"], out["numpy"])
