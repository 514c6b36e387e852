"""The Q-network in plain numpy: init, forward, backward, Adam, and a whole DDQN update.

The same network as :class:`swarm.learn.ddqn.QNetwork` (Linear-ReLU-...-Linear) with the same
parameter names and layout (``fc{i}.weight`` of shape (out, in), ``fc{i}.bias`` (out,), see
:func:`param_names`) and the same loss conventions, so it serves two purposes:

- the **speed reference** for this hardware: on a CPU such a small network is dominated by
  per-call overhead, and numpy's per-call overhead is about the lowest there is, so the torch
  learner is measured against :class:`NumpyDDQN` (``swarm bench learner``);
- a **gradient check** of the torch learner (same loss and gradients for the same weights and
  batch, see the tests).

It also provides :func:`ddqn_targets_np`, the numpy twin of the Double-DQN target, which actors
use for initial priorities without torch. Importing this module does not import torch.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:
    from swarm.learn.hyper import DDQNConfig

F32 = NDArray[np.float32]
Params = dict[str, F32]


class BatchLike(Protocol):
    """What an update reads from a minibatch (e.g. :class:`swarm.learn.replay.Batch`)."""

    @property
    def obs(self) -> NDArray[Any]: ...
    @property
    def action(self) -> NDArray[Any]: ...
    @property
    def reward(self) -> NDArray[Any]: ...
    @property
    def next_obs(self) -> NDArray[Any]: ...
    @property
    def discount(self) -> NDArray[Any]: ...
    @property
    def weight(self) -> NDArray[Any]: ...


def param_names(n_layers: int) -> list[str]:
    """Parameter names in their canonical order: fc0.weight, fc0.bias, fc1.weight, ..."""
    return [f"fc{i}.{kind}" for i in range(n_layers) for kind in ("weight", "bias")]


def layer_sizes(obs_size: int, hidden: tuple[int, ...], n_actions: int) -> list[int]:
    """Widths from input to output: [obs_size, *hidden, n_actions]."""
    return [obs_size, *hidden, n_actions]


def init_params(
    obs_size: int, hidden: tuple[int, ...], n_actions: int, seed: int | None = 0
) -> Params:
    """Random float32 parameters, drawn like torch's ``nn.Linear`` default.

    Weights and biases of a layer with ``fan_in`` inputs are uniform in
    ``[-1/sqrt(fan_in), 1/sqrt(fan_in)]`` (torch's kaiming-uniform with a = sqrt(5)), drawn from
    ``numpy.random.default_rng(seed)`` (torch's global generator is never touched).
    """
    rng = np.random.default_rng(seed)
    sizes = layer_sizes(obs_size, hidden, n_actions)
    params: Params = {}
    for i, (n_in, n_out) in enumerate(itertools.pairwise(sizes)):
        bound = 1.0 / math.sqrt(n_in)
        params[f"fc{i}.weight"] = rng.uniform(-bound, bound, (n_out, n_in)).astype(np.float32)
        params[f"fc{i}.bias"] = rng.uniform(-bound, bound, n_out).astype(np.float32)
    return params


def n_layers_of(params: Mapping[str, NDArray[Any]]) -> int:
    """Number of linear layers in ``params`` (consecutive fc0, fc1, ...)."""
    n = 0
    while f"fc{n}.weight" in params:
        n += 1
    return n


def forward(params: Mapping[str, F32], x: NDArray[Any]) -> tuple[F32, list[F32]]:
    """Q-values (n, n_actions) of states ``x`` (n, obs_size) and the activations for backward.

    The second value lists each layer's input: ``[x, h1, h2, ...]`` (after ReLU).
    """
    n = n_layers_of(params)
    h = np.asarray(x, dtype=np.float32)
    inputs: list[F32] = []
    for i in range(n):
        inputs.append(h)
        h = h @ params[f"fc{i}.weight"].T
        h += params[f"fc{i}.bias"]
        if i < n - 1:
            np.maximum(h, 0.0, out=h)
    return h, inputs


def backward(params: Mapping[str, F32], inputs: list[F32], dq: F32) -> Params:
    """Gradients of a loss w.r.t. every parameter, given dloss/dq (n, n_actions).

    ``inputs`` is the second value of :func:`forward`. Shapes as in ``params``.
    """
    n = len(inputs)
    grads: Params = {}
    g = dq
    for i in range(n - 1, -1, -1):
        grads[f"fc{i}.weight"] = g.T @ inputs[i]
        grads[f"fc{i}.bias"] = g.sum(axis=0)
        if i > 0:
            g = g @ params[f"fc{i}.weight"]
            g *= inputs[i] > 0
    return {name: grads[name] for name in param_names(n)}


def weighted_loss(
    q: F32,
    action: NDArray[Any],
    target: NDArray[Any],
    weight: NDArray[Any],
    loss: str = "mse",
    huber_delta: float = 1.0,
) -> tuple[float, F32, F32]:
    """Importance-weighted loss of the taken actions' Q-values.

    With ``td = target - q[a]`` (n,): MSE ``mean(w * td^2)`` or Huber
    ``mean(w * huber_delta(td))`` (0.5 td^2 inside delta, delta (|td| - 0.5 delta) outside, as
    torch's ``smooth_l1_loss`` with beta = delta scaled by delta, i.e. ``huber_loss``).
    Returns (loss, td (n,), dloss/dq (n, n_actions)).
    """
    n = len(q)
    rows = np.arange(n)
    td = np.asarray(target, dtype=np.float32) - q[rows, action]
    w = np.asarray(weight, dtype=np.float32)
    if loss == "mse":
        value = float(np.mean(w * td * td))
        dtd = w * td * (2.0 / n)
    elif loss == "huber":
        a = np.abs(td)
        inside = a <= huber_delta
        per = np.where(inside, 0.5 * td * td, huber_delta * (a - 0.5 * huber_delta))
        value = float(np.mean(w * per))
        dtd = w * np.clip(td, -huber_delta, huber_delta) / n
    else:
        raise ValueError(f"loss must be mse or huber, got {loss!r}")
    dq = np.zeros_like(q)
    dq[rows, action] = -dtd
    return value, td.astype(np.float32), dq


def ddqn_targets_np(
    q_next_online: ArrayLike,
    q_next_target: ArrayLike,
    reward: ArrayLike,
    discount: ArrayLike,
    next_mask: ArrayLike | None = None,
) -> NDArray[Any]:
    """Double-DQN targets ``reward + discount * Q_target(s', argmax_a Q_online(s', a))``.

    Shapes: ``q_next_*`` (..., n_actions), ``reward`` and ``discount`` (...). ``discount`` is
    ``gamma^k``, already 0 on terminated transitions (no bootstrap). With ``next_mask``
    (..., n_actions) bool, at least one True per row, the argmax runs over the allowed next
    actions only (a shielded policy's next action). Ties go to the lowest action index, as in
    torch.
    """
    qo = np.asarray(q_next_online)
    qt = np.asarray(q_next_target)
    if next_mask is not None:
        qo = np.where(np.asarray(next_mask, dtype=bool), qo, -np.inf)
    best = np.argmax(qo, axis=-1)
    value = np.take_along_axis(qt, best[..., None], axis=-1)[..., 0]
    return np.asarray(reward) + np.asarray(discount) * value


def action_gap_np(
    q_target: ArrayLike, action: ArrayLike, mask: ArrayLike | None = None
) -> NDArray[Any]:
    """``max_b Q_target(s, b) - Q_target(s, a)`` [Q units], >= 0: advantage learning's term.

    Shapes: ``q_target`` (..., n_actions) the target network on s, ``action`` (...) int, ``mask``
    (..., n_actions) bool, optional: the max runs over the actions allowed in s (the shield's).
    Where the taken action is itself masked out the term is clipped at 0 (it is never negative).
    """
    q = np.asarray(q_target)
    taken = np.take_along_axis(q, np.asarray(action)[..., None], axis=-1)[..., 0]
    if mask is not None:
        q = np.where(np.asarray(mask, dtype=bool), q, -np.inf)
    gap: NDArray[Any] = np.maximum(q.max(axis=-1) - taken, 0.0)
    return gap


class Adam:
    """Adam on a dict of float32 arrays, updated in place (torch.optim.Adam's exact formula).

    ``m = b1 m + (1 - b1) g``, ``v = b2 v + (1 - b2) g^2``, and
    ``p -= lr / (1 - b1^t) * m / (sqrt(v) / sqrt(1 - b2^t) + eps)``.
    """

    def __init__(
        self,
        params: Mapping[str, F32],
        lr: float = 3e-4,
        betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-8,
    ) -> None:
        self.lr = lr
        self.b1, self.b2 = betas
        self.eps = eps
        self.t = 0
        self.m = {k: np.zeros_like(v) for k, v in params.items()}
        self.v = {k: np.zeros_like(v) for k, v in params.items()}

    def step(self, params: Mapping[str, F32], grads: Mapping[str, F32]) -> None:
        """One update of every array in ``params`` (in place) with ``grads``."""
        self.t += 1
        step = self.lr / (1.0 - self.b1**self.t)
        bc2 = math.sqrt(1.0 - self.b2**self.t)
        for k, p in params.items():
            g = grads[k]
            m = self.m[k]
            v = self.v[k]
            m *= self.b1
            m += (1.0 - self.b1) * g
            v *= self.b2
            v += (1.0 - self.b2) * g * g
            p -= step * m / (np.sqrt(v) / bc2 + self.eps)


def clip_grad_norm(grads: Mapping[str, F32], max_norm: float) -> float:
    """Scale ``grads`` in place so their joint 2-norm is at most ``max_norm``; returns the norm.

    As ``torch.nn.utils.clip_grad_norm_``: factor ``min(1, max_norm / (norm + 1e-6))``.
    """
    norm = math.sqrt(sum(float(np.dot(g.ravel(), g.ravel())) for g in grads.values()))
    coef = max_norm / (norm + 1e-6)
    if coef < 1.0:
        for g in grads.values():
            g *= coef
    return norm


@dataclass(frozen=True)
class NumpyUpdate:
    """Result of one :meth:`NumpyDDQN.update`."""

    loss: float
    td_error: F32
    """target - Q(s, a), (n,)."""
    q_mean: float
    """Mean Q(s, a) over the batch."""


class NumpyDDQN:
    """A whole Double-DQN learner in numpy, mirroring :class:`swarm.learn.ddqn.DDQNLearner`.

    Same update (Double-DQN target, weighted MSE or Huber, gradient clipping, Adam, hard or soft
    target update) for the speed reference and cross-checks; not used for training.
    """

    def __init__(self, cfg: DDQNConfig) -> None:
        self.cfg = cfg
        self.params = init_params(cfg.obs_size, cfg.hidden, cfg.n_actions, cfg.seed)
        self.target = {k: v.copy() for k, v in self.params.items()}
        self.adam = Adam(self.params, lr=cfg.lr)
        self.updates = 0

    def _mask(self, states: NDArray[Any]) -> NDArray[np.bool_] | None:
        """The shield's mask of ``states`` (their last n_actions entries), if masked."""
        if not self.cfg.masked:
            return None
        mask: NDArray[np.bool_] = np.asarray(states)[:, -self.cfg.n_actions :] > 0.5
        return mask

    def update(self, batch: BatchLike) -> NumpyUpdate:
        """One gradient step on ``batch``."""
        cfg = self.cfg
        q_next_target, _ = forward(self.target, batch.next_obs)
        q_next_online, _ = forward(self.params, batch.next_obs)
        target = ddqn_targets_np(
            q_next_online, q_next_target, batch.reward, batch.discount, self._mask(batch.next_obs)
        )
        if cfg.advantage > 0:
            q_target, _ = forward(self.target, batch.obs)
            gap = action_gap_np(q_target, batch.action, self._mask(batch.obs))
            target = target - cfg.advantage * gap
        q, inputs = forward(self.params, batch.obs)
        loss, td, dq = weighted_loss(
            q, batch.action, target, batch.weight, cfg.loss, cfg.huber_delta
        )
        grads = backward(self.params, inputs, dq)
        if cfg.grad_clip > 0:
            clip_grad_norm(grads, cfg.grad_clip)
        self.adam.step(self.params, grads)
        self.updates += 1
        if cfg.target_update == "soft":
            for k, p in self.params.items():
                t = self.target[k]
                t += cfg.polyak * (p - t)
        elif self.updates % cfg.target_period == 0:
            for k, p in self.params.items():
                self.target[k][...] = p
        q_sa = target - td
        return NumpyUpdate(loss=loss, td_error=td, q_mean=float(np.mean(q_sa)))
