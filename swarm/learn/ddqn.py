"""Double DQN in torch, built for speed on one CPU core.

Double DQN (van Hasselt et al., 2016): the target of a transition (s, a, R, s', discount) is

    y = R + discount * Q_target(s', argmax_a' Q_online(s', a'))

(the online network *chooses* the next action, the target network *values* it; ``discount`` is
``gamma^k`` for a k-step return and 0 when the episode terminated), see :func:`ddqn_targets`.
With a safety shield (``DDQNConfig.masked``: the last ``n_actions`` entries of every state are
the shield's mask of allowed actions, :mod:`swarm.policy.shield`) the argmax runs over the
actions the shield allows in s', the action the shielded policy would take there.
With advantage learning (``DDQNConfig.advantage`` alpha > 0, Bellemare et al. 2016) the target
also loses ``alpha * (max_b Q_target(s, b) - Q_target(s, a))`` (:func:`action_gap`, the max over
the shield's actions of s): the greedy action's value is unchanged and the others' fall, which
widens the action gap by about ``1 / (1 - alpha)``.
The loss is the importance-weighted MSE or Huber loss of ``y - Q_online(s, a)``, the gradient is
clipped by its global norm, Adam steps, and the target network follows the online one either
hard (a copy every ``target_period`` updates) or soft (Polyak, ``polyak`` per update).

**Speed.** The network (8 -> 64 -> 64 -> 8) is so small that a CPU update costs what its ~50
library calls cost, not arithmetic. The default ``engine="fused"`` therefore does the forward
and backward passes by hand with preallocated tensors (``out=`` everywhere, no autograd graph),
runs the online network on ``[obs; next_obs]`` in one pass, and keeps the online and target
parameters, the gradients and the Adam moments in one flat buffer each (the layers are views into
them), so that clipping, Adam and a soft target update are a handful of calls on one tensor.
``engine="autograd"`` is the plain-torch reference (``nn.Module``,
``torch.optim.Adam(foreach=True)``, ``clip_grad_norm_(foreach=True)``); both give the same
updates (see the tests). ``swarm bench learner`` measures both against the plain numpy
reference (:class:`swarm.learn.numpy_mlp.NumpyDDQN`): the fused engine is several times faster
than autograd and on a par with numpy for the update alone, but torch's long code path suffers
more than numpy's when replay sampling between updates has evicted it from the caches.
Thread count is the caller's business: with torch's default intra-op pool a tiny matmul pays for
thread hand-offs, so a learner process should call ``torch.set_num_threads(1)`` at start (the
benchmark does, see :mod:`swarm.learn.bench_learner`).

Parameters leave and enter as float32 numpy dicts in the layout of
:func:`swarm.learn.numpy_mlp.param_names` (``fc0.weight`` (h0, obs_size), ``fc0.bias`` (h0,),
``fc1.weight`` (h1, h0), ..., ``fc{L-1}.bias`` (n_actions,)), which the numpy runtime policy
(:mod:`swarm.policy.dqn`) reads. Importing this module starts nothing and seeds nothing: initial
weights come from the config's seed through numpy.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, NamedTuple, overload

import numpy as np
import torch
import torch.nn.functional as F
from numpy.typing import NDArray
from torch import Tensor, nn

from swarm.config import ConfigError
from swarm.learn.hyper import DDQNConfig
from swarm.learn.numpy_mlp import BatchLike, ddqn_targets_np, init_params, param_names

F32 = NDArray[np.float32]
Params = dict[str, F32]

__all__ = ["DDQNConfig", "DDQNLearner", "QNetwork", "action_gap", "ddqn_targets"]


class QNetwork(nn.Module):
    """Linear-ReLU-...-Linear: (n, obs_size) -> (n, n_actions) Q-values.

    Layers are ``fc0``, ``fc1``, ...; its ``state_dict`` uses the names of
    :func:`swarm.learn.numpy_mlp.param_names`. Initial weights are
    :func:`~swarm.learn.numpy_mlp.init_params` of ``seed`` (torch's default scheme, drawn with
    numpy: torch's global generator is neither used nor advanced).
    """

    def __init__(
        self, obs_size: int, hidden: tuple[int, ...], n_actions: int, seed: int | None = 0
    ) -> None:
        super().__init__()
        sizes = [obs_size, *hidden, n_actions]
        self.n_layers = len(sizes) - 1
        for i in range(self.n_layers):
            self.add_module(f"fc{i}", nn.utils.skip_init(nn.Linear, sizes[i], sizes[i + 1]))
        init = init_params(obs_size, hidden, n_actions, seed)
        self.load_state_dict({k: torch.from_numpy(v) for k, v in init.items()})

    def layers(self) -> list[nn.Linear]:
        """The linear layers, input first."""
        return [getattr(self, f"fc{i}") for i in range(self.n_layers)]

    def forward(self, x: Tensor) -> Tensor:
        """Q-values (n, n_actions) of states ``x`` (n, obs_size)."""
        layers = self.layers()
        for layer in layers[:-1]:
            x = torch.relu(layer(x))
        return layers[-1](x)


@overload
def ddqn_targets(
    q_next_online: Tensor,
    q_next_target: Tensor,
    reward: Tensor,
    discount: Tensor,
    next_mask: Tensor | None = None,
) -> Tensor: ...
@overload
def ddqn_targets(
    q_next_online: NDArray[Any],
    q_next_target: NDArray[Any],
    reward: NDArray[Any],
    discount: NDArray[Any],
    next_mask: NDArray[Any] | None = None,
) -> NDArray[Any]: ...
def ddqn_targets(
    q_next_online: Tensor | NDArray[Any],
    q_next_target: Tensor | NDArray[Any],
    reward: Tensor | NDArray[Any],
    discount: Tensor | NDArray[Any],
    next_mask: Tensor | NDArray[Any] | None = None,
) -> Tensor | NDArray[Any]:
    """Double-DQN targets ``reward + discount * q_next_target[argmax q_next_online]``.

    Shapes: ``q_next_online``, ``q_next_target`` (n, n_actions) Q-values of the next states by
    the online and the target network; ``reward``, ``discount`` (n,) with ``discount = gamma^k``
    (0 on terminated transitions: no bootstrap); ``next_mask`` (n, n_actions) bool, optional:
    the argmax runs over the allowed actions only (at least one per row; the shield's mask of
    s'). Returns (n,). Works on torch tensors and on numpy arrays (then it is
    :func:`swarm.learn.numpy_mlp.ddqn_targets_np`); ties go to the lowest action in both.
    """
    if isinstance(q_next_online, np.ndarray):
        return ddqn_targets_np(q_next_online, q_next_target, reward, discount, next_mask)
    assert isinstance(q_next_target, Tensor)
    if next_mask is not None:
        q_next_online = q_next_online.masked_fill(~torch.as_tensor(next_mask), -math.inf)
    best = q_next_online.argmax(dim=-1, keepdim=True)
    value = q_next_target.gather(-1, best).squeeze(-1)
    return torch.addcmul(torch.as_tensor(reward), torch.as_tensor(discount), value)


def action_gap(q_target: Tensor, action: Tensor, mask: Tensor | None = None) -> Tensor:
    """``max_b Q_target(s, b) - Q_target(s, a)``, (n,) [Q units]: advantage learning's term.

    ``q_target`` (n, n_actions) the target network on s, ``action`` (n, 1) int64, ``mask``
    (n, n_actions) bool, optional: the max runs over the actions the shield allows in s. Never
    negative (clipped at 0 where the taken action itself is masked out); as
    :func:`swarm.learn.numpy_mlp.action_gap_np`.
    """
    taken = q_target.gather(1, action).squeeze(1)
    if mask is not None:
        q_target = q_target.masked_fill(~mask, -math.inf)
    return (q_target.amax(dim=1) - taken).clamp_(min=0.0)


@dataclass(frozen=True)
class UpdateResult:
    """What one update reports."""

    loss: float
    """Importance-weighted loss of the batch (before the step)."""
    td_error: F32
    """target - Q(s, a) per transition, (n,): new priorities are its absolute values."""
    q_mean: float
    """Mean Q(s, a) of the batch (before the step)."""
    grad_norm: float
    """Global gradient 2-norm before clipping."""


def _f32(a: NDArray[Any], device: torch.device | None = None) -> Tensor:
    """A float32 tensor of ``a`` on ``device`` (on the CPU it shares memory with ``a`` when that
    already is contiguous float32)."""
    t = torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32))
    return t if device is None or device.type == "cpu" else t.to(device)


def check_device(device: str) -> torch.device:
    """``device`` as a torch device that this machine has.

    Raises:
        ConfigError: one line naming ``--device``: not a device, or no CUDA device here.
    """
    try:
        dev = torch.device(device)
    except RuntimeError:
        raise ConfigError(f"--device must be cpu, cuda or cuda:N, got {device!r}") from None
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            build = "built without CUDA" if torch.version.cuda is None else "finds no GPU"
            raise ConfigError(
                f"--device {device}: no CUDA device here (torch {torch.__version__} {build}); "
                "use --device cpu"
            )
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise ConfigError(
                f"--device {device}: this machine has {torch.cuda.device_count()} CUDA devices"
            )
    elif dev.type != "cpu":
        raise ConfigError(f"--device must be cpu, cuda or cuda:N, got {device!r}")
    return dev


def _relu_backward(grad: Tensor, out: Tensor) -> Tensor:
    """``grad * (out > 0)`` for a ReLU output ``out``: the op autograd itself uses (one call,
    several times cheaper than multiplying by a boolean mask)."""
    result: Tensor = torch.ops.aten.threshold_backward(grad, out, 0.0)
    return result


class _Layer(NamedTuple):
    """Views of one linear layer in a flat buffer."""

    weight: Tensor
    """(out, in)."""
    bias: Tensor
    """(out,)."""
    weight_t: Tensor
    """(in, out): the transposed view, made once."""


class _Work:
    """Preallocated activations and deltas of the fused update for one batch size n."""

    def __init__(self, n: int, cfg: DDQNConfig) -> None:
        widths = [*cfg.hidden, cfg.n_actions]
        self.x = torch.zeros(2 * n, cfg.obs_size)
        """[obs; next_obs], (2n, obs_size)."""
        self.x_obs, self.x_next = self.x[:n], self.x[n:]
        self.h = [torch.zeros(2 * n, k) for k in widths]
        """Online-network outputs of each layer on [obs; next_obs] (after ReLU)."""
        self.h_obs = [h[:n] for h in self.h]
        self.h_next = [h[n:] for h in self.h]
        self.t = [torch.zeros(2 * n, k) for k in widths]
        """Target-network outputs of each layer on [obs; next_obs] (on obs only with
        advantage learning)."""
        self.t_next = [t[n:] for t in self.t]
        self.d = [torch.zeros(n, k) for k in widths]
        """dloss / d(pre-activation) of each layer on obs."""
        self.dtd = torch.zeros(n)
        self.zeros = torch.zeros(n)


class DDQNLearner:
    """Online and target Q-networks, Adam, and the Double-DQN update.

    ``update(batch)`` with a :class:`swarm.learn.replay.Batch` (or anything with ``obs`` (n, d),
    ``action`` (n,), ``reward`` (n,), ``next_obs`` (n, d), ``discount`` (n,), ``weight`` (n,)).
    """

    def __init__(self, cfg: DDQNConfig) -> None:
        self.cfg = cfg
        self.device = check_device(cfg.device)
        with self.device:  # every tensor made here lives on the learner's device
            self._build(cfg)

    def _build(self, cfg: DDQNConfig) -> None:
        self.updates = 0
        self._adam_t = 0
        self.names = param_names(len(cfg.hidden) + 1)
        init = init_params(cfg.obs_size, cfg.hidden, cfg.n_actions, cfg.seed)
        self.shapes = {k: tuple(v.shape) for k, v in init.items()}
        self.online = QNetwork(cfg.obs_size, cfg.hidden, cfg.n_actions, cfg.seed)
        self.target = QNetwork(cfg.obs_size, cfg.hidden, cfg.n_actions, cfg.seed)
        self.target.requires_grad_(False)
        self._opt: torch.optim.Adam | None = None
        self._work: dict[int, _Work] = {}
        if cfg.engine == "fused":
            n = sum(v.size for v in init.values())
            self._flat = torch.zeros(n)
            self._flat_target = torch.zeros(n)
            self._grad = torch.zeros(n)
            self._m = torch.zeros(n)
            self._v = torch.zeros(n)
            self._denom = torch.zeros(n)
            self._online_layers = self._layers(self._flat)
            self._target_layers = self._layers(self._flat_target)
            self._grad_layers = self._layers(self._grad)
            self.online.requires_grad_(False)
            # The modules' parameters become views of the flat buffers.
            for net, flat in ((self.online, self._flat), (self.target, self._flat_target)):
                views = self._views(flat)
                for name, p in net.named_parameters():
                    p.data = views[name]
        else:
            self._opt = torch.optim.Adam(self.online.parameters(), lr=cfg.lr, foreach=True)
        self.load_params(init)

    # -- parameters -------------------------------------------------------------------------

    def _views(self, flat: Tensor) -> dict[str, Tensor]:
        out: dict[str, Tensor] = {}
        offset = 0
        for name in self.names:
            shape = self.shapes[name]
            size = math.prod(shape)
            out[name] = flat[offset : offset + size].view(shape)
            offset += size
        return out

    def _layers(self, flat: Tensor) -> list[_Layer]:
        views = self._views(flat)
        out = []
        for i in range(len(self.names) // 2):
            weight = views[f"fc{i}.weight"]
            out.append(_Layer(weight, views[f"fc{i}.bias"], weight.t()))
        return out

    def params(self) -> Params:
        """The online network's parameters: float32 numpy copies, in :attr:`names` order."""
        sd = self.online.state_dict()
        return {k: sd[k].detach().cpu().numpy().astype(np.float32, copy=True) for k in self.names}

    def target_params(self) -> Params:
        """The target network's parameters, as :meth:`params`."""
        sd = self.target.state_dict()
        return {k: sd[k].detach().cpu().numpy().astype(np.float32, copy=True) for k in self.names}

    def _check(self, params: dict[str, NDArray[Any]]) -> None:
        missing = [k for k in self.names if k not in params]
        if missing:
            raise ValueError(f"missing parameters: {missing}")
        for k in self.names:
            if tuple(np.shape(params[k])) != self.shapes[k]:
                raise ValueError(f"{k}: shape {np.shape(params[k])} != {self.shapes[k]}")

    def load_params(self, params: dict[str, NDArray[Any]], sync_target: bool = True) -> None:
        """Set the online network (and, with ``sync_target``, the target network) to ``params``.

        ``params`` as :meth:`params` returns; shapes are checked. Adam's state is kept.
        """
        self._check(params)
        with torch.no_grad():
            nets = (self.online, self.target) if sync_target else (self.online,)
            for net in nets:
                sd = net.state_dict()
                for k in self.names:
                    sd[k].copy_(torch.from_numpy(np.asarray(params[k], dtype=np.float32)))

    def q_values(self, obs: NDArray[Any]) -> F32:
        """Online Q-values (n, n_actions) of states ``obs`` (n, obs_size) [numpy float32]."""
        with torch.no_grad():
            return self.online(_f32(obs, self.device)).cpu().numpy()

    # -- the update -------------------------------------------------------------------------

    def update(self, batch: BatchLike) -> UpdateResult:
        """One Double-DQN gradient step on ``batch``; then the target-network update."""
        if self.cfg.engine == "fused":
            result = self._update_fused(batch)
        else:
            result = self._update_autograd(batch)
        self.updates += 1
        if self.cfg.target_update == "hard":
            if self.updates % self.cfg.target_period == 0:
                self.sync_target()
        elif self.cfg.engine == "fused":
            self._flat_target.lerp_(self._flat, self.cfg.polyak)
        else:
            with torch.no_grad():
                for t, p in zip(self.target.parameters(), self.online.parameters(), strict=True):
                    t.lerp_(p, self.cfg.polyak)
        return result

    def sync_target(self) -> None:
        """Copy the online network into the target network."""
        with torch.no_grad():
            if self.cfg.engine == "fused":
                self._flat_target.copy_(self._flat)
            else:
                for t, p in zip(self.target.parameters(), self.online.parameters(), strict=True):
                    t.copy_(p)

    def _update_autograd(self, batch: BatchLike) -> UpdateResult:
        cfg = self.cfg
        assert self._opt is not None
        dev = self.device
        obs = _f32(batch.obs, dev)
        next_obs = _f32(batch.next_obs, dev)
        action = torch.from_numpy(np.asarray(batch.action, dtype=np.int64)).to(dev)
        with torch.no_grad():
            y = ddqn_targets(
                self.online(next_obs),
                self.target(next_obs),
                _f32(batch.reward, dev),
                _f32(batch.discount, dev),
                self._next_mask(batch),
            )
            if cfg.advantage > 0:
                gap = action_gap(self.target(obs), action[:, None], self._mask(batch.obs))
                y = y - cfg.advantage * gap
        q_sa = self.online(obs).gather(1, action[:, None]).squeeze(1)
        weight = _f32(batch.weight, self.device)
        if cfg.loss == "mse":
            per = F.mse_loss(q_sa, y, reduction="none")
        else:
            per = F.huber_loss(q_sa, y, reduction="none", delta=cfg.huber_delta)
        loss = (weight * per).mean()
        self._opt.zero_grad(set_to_none=True)
        loss.backward()
        max_norm = cfg.grad_clip if cfg.grad_clip > 0 else math.inf
        norm = nn.utils.clip_grad_norm_(self.online.parameters(), max_norm, foreach=True)
        self._opt.step()
        td = (y - q_sa).detach()
        return UpdateResult(
            loss=float(loss.item()),
            td_error=td.cpu().numpy().copy(),
            q_mean=float(q_sa.detach().mean().item()),
            grad_norm=float(norm.item()),
        )

    def _next_mask(self, batch: BatchLike) -> Tensor | None:
        """The shield's mask of the next states (the last n_actions entries), if masked."""
        return self._mask(batch.next_obs)

    def _mask(self, states: NDArray[Any]) -> Tensor | None:
        """The shield's mask of ``states`` (their last n_actions entries), if masked."""
        if not self.cfg.masked:
            return None
        k = self.cfg.n_actions
        return torch.from_numpy(np.asarray(states)[:, -k:] > 0.5).to(self.device)

    def _buffers(self, n: int) -> _Work:
        work = self._work.get(n)
        if work is None:
            with self.device:
                work = _Work(n, self.cfg)
            self._work[n] = work
        return work

    def _update_fused(self, batch: BatchLike) -> UpdateResult:
        cfg = self.cfg
        n = len(batch.action)
        w = self._buffers(n)
        w.x_obs.copy_(torch.from_numpy(batch.obs))
        w.x_next.copy_(torch.from_numpy(batch.next_obs))
        # Forward: online on [obs; next_obs], target on next_obs (on both with advantage
        # learning); ReLU in place.
        last = len(self._online_layers) - 1
        both = cfg.advantage > 0
        h, ht = w.x, (w.x if both else w.x_next)
        t_out = w.t if both else w.t_next
        for i, (lo, lt) in enumerate(zip(self._online_layers, self._target_layers, strict=True)):
            torch.addmm(lo.bias, h, lo.weight_t, out=w.h[i])
            torch.addmm(lt.bias, ht, lt.weight_t, out=t_out[i])
            h, ht = w.h[i], t_out[i]
            if i < last:
                h.relu_()
                ht.relu_()
        y = ddqn_targets(
            w.h_next[last],
            w.t_next[last],
            _f32(batch.reward, self.device),
            _f32(batch.discount, self.device),
            self._next_mask(batch),
        )
        action = torch.from_numpy(np.asarray(batch.action, dtype=np.int64)).to(self.device)
        action = action.unsqueeze(1)
        if both:
            gap = action_gap(w.t[last][:n], action, self._mask(batch.obs))
            y.sub_(gap.mul_(cfg.advantage))
        q_sa = w.h_obs[last].gather(1, action).squeeze(1)
        td = y.sub_(q_sa)  # y is a fresh tensor: reuse it as td = y - Q(s, a)
        weight = _f32(batch.weight, self.device)
        # dloss/dQ(s, a) into the last layer's delta, 0 for the other actions.
        dtd = w.dtd
        if cfg.loss == "mse":
            torch.mul(td, weight, out=dtd)
            loss = float(torch.dot(dtd, td).item()) / n
            dtd.mul_(-2.0 / n)
        else:
            per = F.huber_loss(td, w.zeros, reduction="none", delta=cfg.huber_delta)
            loss = float(torch.dot(per, weight).item()) / n
            torch.clamp(td, -cfg.huber_delta, cfg.huber_delta, out=dtd)
            dtd.mul_(weight).mul_(-1.0 / n)
        d = w.d[last]
        d.zero_().scatter_(1, action, dtd.unsqueeze(1))
        # Backward through the layers, into the views of the flat gradient buffer.
        for i in range(last, -1, -1):
            inp = w.h_obs[i - 1] if i > 0 else w.x_obs
            grad = self._grad_layers[i]
            torch.mm(d.t(), inp, out=grad.weight)
            torch.sum(d, 0, out=grad.bias)
            if i > 0:
                torch.mm(d, self._online_layers[i].weight, out=w.d[i - 1])
                d = _relu_backward(w.d[i - 1], inp)
        grad_norm = float(torch.linalg.vector_norm(self._grad).item())
        if cfg.grad_clip > 0:
            coef = cfg.grad_clip / (grad_norm + 1e-6)
            if coef < 1.0:
                self._grad.mul_(coef)
        self._adam_step()
        return UpdateResult(
            loss=loss,
            td_error=td.cpu().numpy().copy(),
            q_mean=float(q_sa.mean().item()),
            grad_norm=grad_norm,
        )

    def _adam_step(self, b1: float = 0.9, b2: float = 0.999, eps: float = 1e-8) -> None:
        """torch.optim.Adam's update on the flat buffers (same formula, same defaults)."""
        self._adam_t += 1
        t = self._adam_t
        self._m.lerp_(self._grad, 1.0 - b1)
        self._v.mul_(b2).addcmul_(self._grad, self._grad, value=1.0 - b2)
        torch.sqrt(self._v, out=self._denom)
        self._denom.div_(math.sqrt(1.0 - b2**t)).add_(eps)
        self._flat.addcdiv_(self._m, self._denom, value=-self.cfg.lr / (1.0 - b1**t))

    # -- checkpoints ------------------------------------------------------------------------

    def state_dict(self) -> dict[str, Any]:
        """Everything to continue bit-for-bit: networks, Adam moments and step, counters.

        Numpy only (no tensors): ``online`` and ``target`` (dicts as :meth:`params`),
        ``adam_m`` and ``adam_v`` (same layout), ``adam_step`` and ``updates`` (ints), and the
        ``config`` as a dict.
        """
        if self.cfg.engine == "fused":
            m = {k: v.cpu().numpy().copy() for k, v in self._views(self._m).items()}
            v = {k: t.cpu().numpy().copy() for k, t in self._views(self._v).items()}
            step = self._adam_t
        else:
            assert self._opt is not None
            m, v = {}, {}
            step = 0
            for k, p in self.online.named_parameters():
                st = self._opt.state.get(p, {})
                zero = np.zeros(self.shapes[k], dtype=np.float32)
                m[k] = st["exp_avg"].cpu().numpy().copy() if st else zero
                v[k] = st["exp_avg_sq"].cpu().numpy().copy() if st else zero.copy()
                step = int(st["step"].item()) if st else 0
        return {
            "online": self.params(),
            "target": self.target_params(),
            "adam_m": m,
            "adam_v": v,
            "adam_step": step,
            "updates": self.updates,
            "config": dataclasses.asdict(self.cfg),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict` (from either engine) into a learner of the same shapes."""
        self.load_params(state["online"], sync_target=False)
        self._check(state["target"])
        with torch.no_grad():
            sd = self.target.state_dict()
            for k in self.names:
                sd[k].copy_(torch.from_numpy(np.asarray(state["target"][k], dtype=np.float32)))
        self._check(state["adam_m"])
        self._check(state["adam_v"])
        self.updates = int(state["updates"])
        step = int(state["adam_step"])
        if self.cfg.engine == "fused":
            self._adam_t = step
            for dst, src in ((self._m, state["adam_m"]), (self._v, state["adam_v"])):
                views = self._views(dst)
                for k in self.names:
                    views[k].copy_(torch.from_numpy(np.asarray(src[k], dtype=np.float32)))
        else:
            assert self._opt is not None
            self._opt.state.clear()
            if step > 0:
                for k, p in self.online.named_parameters():
                    self._opt.state[p] = {
                        "step": torch.tensor(float(step)),
                        "exp_avg": _f32(state["adam_m"][k], self.device).clone(),
                        "exp_avg_sq": _f32(state["adam_v"][k], self.device).clone(),
                    }
