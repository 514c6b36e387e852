"""The numpy reference network against torch: forward, loss, gradients, Adam, whole updates."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from swarm.learn.ddqn import DDQNConfig, DDQNLearner, QNetwork
from swarm.learn.numpy_mlp import (
    Adam,
    NumpyDDQN,
    backward,
    clip_grad_norm,
    forward,
    init_params,
    param_names,
    weighted_loss,
)
from swarm.learn.replay import Batch


def torch_net(params: dict[str, np.ndarray]) -> QNetwork:
    d = params["fc0.weight"].shape[1]
    hidden = tuple(params[f"fc{i}.weight"].shape[0] for i in range(len(params) // 2 - 1))
    net = QNetwork(d, hidden, params[f"fc{len(hidden)}.weight"].shape[0])
    net.load_state_dict({k: torch.from_numpy(v.copy()) for k, v in params.items()})
    return net


def data(seed: int = 0, n: int = 64, d: int = 8) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, d)).astype(np.float32)
    action = rng.integers(0, 8, n)
    target = rng.normal(size=n).astype(np.float32) * 3
    weight = rng.uniform(0.1, 1.0, n).astype(np.float32)
    return x, action, target, weight


def test_init_params_layout_bounds_and_seed() -> None:
    p = init_params(8, (64, 32), 8, seed=3)
    assert list(p) == param_names(3)
    assert p["fc1.weight"].shape == (32, 64) and p["fc2.bias"].shape == (8,)
    assert all(v.dtype == np.float32 for v in p.values())
    assert np.abs(p["fc1.weight"]).max() <= 1 / np.sqrt(64)
    assert np.array_equal(p["fc0.weight"], init_params(8, (64, 32), 8, seed=3)["fc0.weight"])
    assert not np.array_equal(p["fc0.weight"], init_params(8, (64, 32), 8, seed=4)["fc0.weight"])


def test_forward_matches_torch() -> None:
    params = init_params(8, (64, 64), 8, seed=1)
    x, *_ = data()
    q, inputs = forward(params, x)
    with torch.no_grad():
        expected = torch_net(params)(torch.from_numpy(x)).numpy()
    assert q == pytest.approx(expected, abs=1e-5)
    assert [a.shape for a in inputs] == [(64, 8), (64, 64), (64, 64)]


@pytest.mark.parametrize("loss", ["mse", "huber"])
def test_loss_and_gradients_match_torch_autograd(loss: str) -> None:
    params = init_params(8, (64, 64), 8, seed=2)
    x, action, target, weight = data(1)
    q, inputs = forward(params, x)
    value, td, dq = weighted_loss(q, action, target, weight, loss)
    grads = backward(params, inputs, dq)

    net = torch_net(params)
    q_t = net(torch.from_numpy(x)).gather(1, torch.from_numpy(action)[:, None]).squeeze(1)
    y = torch.from_numpy(target)
    per = (
        F.mse_loss(q_t, y, reduction="none")
        if loss == "mse"
        else F.huber_loss(q_t, y, reduction="none")
    )
    loss_t = (torch.from_numpy(weight) * per).mean()
    loss_t.backward()
    assert value == pytest.approx(loss_t.item(), rel=1e-5, abs=1e-5)
    assert td == pytest.approx((y - q_t).detach().numpy(), abs=1e-5)
    for name, p in net.named_parameters():
        assert p.grad is not None
        assert grads[name] == pytest.approx(p.grad.numpy(), abs=1e-5), name
    assert list(grads) == param_names(3)


def test_huber_is_quadratic_inside_and_linear_outside() -> None:
    q = np.zeros((2, 1), np.float32)
    value, _, dq = weighted_loss(q, np.zeros(2, int), np.array([0.5, 3.0]), np.ones(2), "huber")
    assert value == pytest.approx((0.5 * 0.25 + (3.0 - 0.5)) / 2)
    assert dq[:, 0] == pytest.approx([-0.5 / 2, -1.0 / 2])
    with pytest.raises(ValueError):
        weighted_loss(q, np.zeros(2, int), np.zeros(2), np.ones(2), "l1")


def test_adam_matches_torch_adam() -> None:
    params = init_params(4, (16,), 3, seed=5)
    mine = {k: v.copy() for k, v in params.items()}
    tensors = {k: torch.tensor(v, requires_grad=True) for k, v in params.items()}
    opt = torch.optim.Adam(tensors.values(), lr=1e-2)
    adam = Adam(mine, lr=1e-2)
    rng = np.random.default_rng(0)
    for _ in range(5):
        grads = {k: rng.normal(size=v.shape).astype(np.float32) for k, v in params.items()}
        for k, t in tensors.items():
            t.grad = torch.from_numpy(grads[k].copy())
        opt.step()
        adam.step(mine, grads)
    for k, t in tensors.items():
        assert mine[k] == pytest.approx(t.detach().numpy(), abs=1e-6)


def test_clip_grad_norm_matches_torch() -> None:
    rng = np.random.default_rng(1)
    grads = {
        "a": rng.normal(size=(5, 3)).astype(np.float32),
        "b": rng.normal(size=4).astype(np.float32),
    }
    tensors = [torch.zeros(v.shape, requires_grad=True) for v in grads.values()]
    for t, g in zip(tensors, grads.values(), strict=True):
        t.grad = torch.from_numpy(g.copy())
    norm_t = torch.nn.utils.clip_grad_norm_(tensors, 0.5)
    norm = clip_grad_norm(grads, 0.5)
    assert norm == pytest.approx(norm_t.item(), rel=1e-6)
    for t, g in zip(tensors, grads.values(), strict=True):
        assert t.grad is not None
        assert g == pytest.approx(t.grad.numpy(), abs=1e-7)


@pytest.mark.parametrize("loss", ["mse", "huber"])
@pytest.mark.parametrize("target_update", ["hard", "soft"])
def test_numpy_learner_matches_the_torch_learner(loss: str, target_update: str) -> None:
    cfg = DDQNConfig(
        obs_size=8, loss=loss, target_update=target_update, target_period=2, grad_clip=0.05
    )
    reference, learner = NumpyDDQN(cfg), DDQNLearner(cfg)
    rng = np.random.default_rng(2)
    for _ in range(6):
        x, action, reward, weight = data(int(rng.integers(1 << 30)))
        batch = Batch(
            x, action, reward, x[::-1].copy(), np.full(64, 0.9, np.float32), weight, np.arange(64)
        )
        r_np, r_t = reference.update(batch), learner.update(batch)
        assert r_np.loss == pytest.approx(r_t.loss, rel=1e-5)
        assert r_np.td_error == pytest.approx(r_t.td_error, abs=1e-5)
        assert r_np.q_mean == pytest.approx(r_t.q_mean, abs=1e-5)
    for k, v in learner.params().items():
        assert reference.params[k] == pytest.approx(v, abs=1e-5), k
        assert reference.target[k] == pytest.approx(learner.target_params()[k], abs=1e-5), k


def test_importing_numpy_mlp_does_not_import_torch() -> None:
    code = "import sys, swarm.learn.numpy_mlp, swarm.learn.replay; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
