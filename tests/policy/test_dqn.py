"""The numpy DQN policy: no torch at import, agreement with torch, features, errors."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from swarm.geometry import HEADINGS
from swarm.learn.numpy_mlp import init_params
from swarm.policy.base import Observation, Policy, build_observation
from swarm.policy.dqn import DQNPolicy, mlp_forward, mlp_layers
from swarm.policy.features import encode, features_of
from swarm.policy.modelio import ModelError, save_model


def test_importing_the_policy_does_not_import_torch() -> None:
    code = "import sys, swarm.policy.dqn, swarm.policy.registry; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


@pytest.mark.parametrize("obs_size", [8, 10])
def test_numpy_and_torch_agree_on_q_values(obs_size: int) -> None:
    torch = pytest.importorskip("torch")
    from swarm.learn.ddqn import DDQNConfig, DDQNLearner

    rng = np.random.default_rng(obs_size)
    learner = DDQNLearner(DDQNConfig(obs_size=obs_size, seed=obs_size))
    # Random weights, larger than the initial ones, so that many ReLUs switch.
    params = {
        k: (3 * rng.normal(size=v.shape)).astype(np.float32) for k, v in learner.params().items()
    }
    learner.load_params(params)
    x = rng.normal(size=(500, obs_size)).astype(np.float32)
    q_np = mlp_forward(params, x)
    q_t = learner.q_values(x)
    with torch.no_grad():
        q_module = learner.online(torch.from_numpy(x)).numpy()
    assert q_np.shape == (500, 8) and q_np.dtype == np.float32
    # float32 sums of terms of order |q| lose about eps32 * |q| to summation order (BLAS kernels
    # differ), so the absolute tolerance scales with the largest Q-value.
    atol = 1e-6 * float(np.abs(q_np).max())
    np.testing.assert_allclose(q_np, q_t, rtol=1e-5, atol=atol)
    np.testing.assert_allclose(q_np, q_module, rtol=1e-5, atol=atol)
    assert np.mean(q_np.argmax(1) == q_t.argmax(1)) > 0.99
    # Leading dimensions broadcast.
    assert mlp_forward(params, x.reshape(5, 100, obs_size)).shape == (5, 100, 8)
    assert mlp_forward(params, x[0]) == pytest.approx(q_np[0], rel=1e-5)


def observation(target: tuple[float, float] = (0.6, 0.3)) -> Observation:
    return build_observation(
        reference=(0.5, 0.5),
        offset=np.subtract(target, (0.5, 0.5)),
        bodies=[(0.5, 0.5), (-0.3, 0.2)],
        radii=[0.0365, 0.0365],
        reference_index=0,
        reference_velocity=(0.05, -0.02),
    )


@pytest.mark.parametrize(("state", "encoding"), [("paper", "polar"), ("extended", "cartesian")])
def test_policy_acts_greedily_on_the_encoded_features(state: str, encoding: str) -> None:
    size = 8 if state == "paper" else 10
    params = init_params(size, (64, 64), 8, seed=3)
    policy = DQNPolicy((params, {"state": state, "encoding": encoding, "name": "reach"}))
    p: Policy = policy
    assert p.name == "reach"
    obs = observation()
    x = encode(features_of(obs, state), encoding)
    assert policy.features(obs) == pytest.approx(x)
    q = mlp_forward(params, x)
    assert policy.q_values(obs) == pytest.approx(q)
    assert policy.act(obs) == int(np.argmax(q))
    assert isinstance(policy.act(obs), int)
    policy.reset()


def heading_network() -> dict[str, np.ndarray]:
    """Cartesian paper state -> Q_j = heading_j . target (exactly, via relu(t) - relu(-t))."""
    w0 = np.zeros((4, 8), np.float32)
    w0[0, 2], w0[1, 3], w0[2, 2], w0[3, 3] = 1, 1, -1, -1
    w1 = np.hstack([HEADINGS, -HEADINGS]).astype(np.float32)  # (8, 4)
    return {
        "fc0.weight": w0,
        "fc0.bias": np.zeros(4, np.float32),
        "fc1.weight": w1,
        "fc1.bias": np.zeros(8, np.float32),
    }


def test_a_hand_built_network_heads_for_the_target(tmp_path: Path) -> None:
    save_model(tmp_path / "toward", heading_network(), {"state": "paper", "encoding": "cartesian"})
    policy = DQNPolicy(tmp_path / "toward.safetensors")
    assert policy.name == "dqn"
    for j in range(8):
        angle = j * math.pi / 4 + 0.2
        target = (0.8 * math.cos(angle), 0.8 * math.sin(angle))
        assert policy.act(observation(target)) == j


def test_model_errors(tmp_path: Path) -> None:
    params = init_params(8, (64, 64), 8)
    card = {"state": "paper", "encoding": "polar"}
    with pytest.raises(ModelError, match="'state'"):
        DQNPolicy((params, {"encoding": "polar"}))
    with pytest.raises(ModelError, match="'encoding'"):
        DQNPolicy((params, {"state": "paper", "encoding": "log"}))
    with pytest.raises(ModelError, match="input size 8"):
        DQNPolicy((params, {"state": "extended", "encoding": "polar"}))
    with pytest.raises(ModelError, match="4 outputs"):
        DQNPolicy((init_params(8, (16,), 4), card))
    with pytest.raises(ModelError, match="not found"):
        DQNPolicy(tmp_path / "missing")
    broken = dict(params)
    broken["fc1.weight"] = np.zeros((64, 32), np.float32)
    with pytest.raises(ModelError, match="does not take"):
        DQNPolicy((broken, card))
    nan = dict(params)
    nan["fc2.bias"] = np.full(8, np.nan, np.float32)
    with pytest.raises(ModelError, match="non-finite"):
        DQNPolicy((nan, card))


def test_mlp_layers_checks_the_structure() -> None:
    params = init_params(8, (16,), 8)
    assert [w.shape for w, _ in mlp_layers(params)] == [(16, 8), (8, 16)]
    with pytest.raises(ModelError, match=r"fc0\.weight is missing"):
        mlp_layers({})
    with pytest.raises(ModelError, match=r"fc1\.bias is missing"):
        mlp_layers({k: v for k, v in params.items() if k != "fc1.bias"})
    with pytest.raises(ModelError, match="unexpected"):
        mlp_layers({**params, "fc3.weight": np.zeros((1, 1), np.float32)})
    with pytest.raises(ModelError, match="do not match"):
        mlp_layers({**params, "fc0.bias": np.zeros(3, np.float32)})
