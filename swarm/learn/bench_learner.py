"""Learner speed: Double-DQN updates per second on one CPU thread (``swarm bench learner``).

Measures, for each batch size, on a prioritized replay filled to 200 000 random transitions of
the paper's state size (8 -> 64 -> 64 -> 8):

- ``torch_fused``: :class:`~swarm.learn.ddqn.DDQNLearner` with its default fused engine;
- ``torch_autograd``: the same learner in plain torch (``nn.Module``, autograd,
  ``torch.optim.Adam(foreach=True)``), i.e. what a straightforward implementation gets;
- ``numpy``: :class:`~swarm.learn.numpy_mlp.NumpyDDQN`, the plain numpy forward/backward that
  serves as the reference for this hardware;

each as ``update`` (the update alone, on pre-sampled batches) and ``with_replay`` (sample from
the replay, update, write the new priorities back: one learner step), plus ``replay`` alone
(sample + update_priorities per second). Soft target updates, MSE loss, clipping on.

:func:`bench_ingest` measures the other half of a learner's work, taking experience in: the
bytes one transition costs on the wire (an actor's :class:`~swarm.messages.Experience` of
1 024 transitions of the training env's observation width, the shield's mask as bits as an
actor sends it, with its terms) and the
transitions per second one thread turns from those bytes into replay entries: decode
(msgpack, the field checks, the arrays) and :meth:`LearnerCore.ingest
<swarm.learn.apex.LearnerCore.ingest>` into the prioritized replay, as the learner's loop does
for every batch; and the seconds it takes to write the learner's checkpoint with that replay
full (:mod:`swarm.learn.checkpoint`), during which the experience waits in the learner's
channel. ``K`` actors of ``R`` transitions/s take ``K R / rate`` of the
learner's core and ``K R bytes`` per second of its network. In-process: the bus's own cost
(Zenoh's threads, the hand-over to the learner's channel) is not in it.

Torch runs single-threaded during the measurement (``torch.set_num_threads(1)``, restored
afterwards); numpy's BLAS keeps its own thread setting (set ``OMP_NUM_THREADS=1`` for a strict
single-thread comparison). Figures are wall-clock rates and vary with the machine and its load;
nothing here asserts a speed.
"""

from __future__ import annotations

import dataclasses
import platform
import time
from collections.abc import Callable, Sequence
from typing import Any, Protocol

import numpy as np
import torch

from swarm.learn.ddqn import DDQNConfig, DDQNLearner
from swarm.learn.numpy_mlp import BatchLike, NumpyDDQN
from swarm.learn.replay import Batch, PrioritizedReplay


class _Learner(Protocol):
    def update(self, batch: BatchLike) -> Any: ...


def _rate(step: Callable[[], Any], seconds: float, warmup: int = 20) -> float:
    """Calls of ``step`` per second over about ``seconds`` of wall time."""
    for _ in range(warmup):
        step()
    n = 0
    start = time.perf_counter()
    end = start + seconds
    now = start
    while now < end:
        step()
        n += 1
        now = time.perf_counter()
    return n / (now - start)


def filled_replay(capacity: int, obs_size: int, seed: int = 0) -> PrioritizedReplay:
    """A replay of ``capacity`` random transitions with random priorities (for benchmarks)."""
    return fill_replay(PrioritizedReplay(capacity, obs_size, seed=seed), seed)


def fill_replay(replay: PrioritizedReplay, seed: int = 0) -> PrioritizedReplay:
    """``replay`` filled to its capacity with random transitions and priorities; returned."""
    rng = np.random.default_rng(seed)
    capacity, obs_size = replay.capacity, replay.obs_size
    replay.add(
        rng.normal(size=(capacity, obs_size)),
        rng.integers(0, 8, capacity),
        rng.normal(size=capacity),
        rng.normal(size=(capacity, obs_size)),
        np.where(rng.random(capacity) < 0.05, 0.0, 0.99),
        rng.random(capacity),
    )
    return replay


def bench_learner(
    batch_sizes: Sequence[int] = (64, 256),
    seconds: float = 3.0,
    obs_size: int = 8,
    capacity: int = 200_000,
    seed: int = 0,
) -> dict[str, Any]:
    """Updates per second of the learners (see the module docstring); takes about
    ``7 * len(batch_sizes) * seconds`` seconds.

    Returns ``{"config": {...}, "batch": {"64": {"torch_fused": {"update": u/s,
    "with_replay": u/s}, "torch_autograd": {...}, "numpy": {...}, "replay": {"sample_update":
    per s}}, "256": ...}}``.
    """
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        replay = filled_replay(capacity, obs_size, seed)
        out: dict[str, Any] = {
            "config": {
                "obs_size": obs_size,
                "hidden": [64, 64],
                "n_actions": 8,
                "replay_capacity": capacity,
                "seconds": seconds,
                "torch_threads": 1,
                "torch": torch.__version__,
                "numpy": np.__version__,
                "machine": platform.processor() or platform.machine(),
            },
            "batch": {},
        }
        for b in batch_sizes:
            cfg = DDQNConfig(obs_size=obs_size, batch_size=b, target_update="soft", seed=seed)
            learners: dict[str, _Learner] = {
                "torch_fused": DDQNLearner(cfg),
                "torch_autograd": DDQNLearner(dataclasses.replace(cfg, engine="autograd")),
                "numpy": NumpyDDQN(cfg),
            }
            pool = [replay.sample(b, 0.4) for _ in range(32)]
            row: dict[str, Any] = {}
            for name, learner in learners.items():
                row[name] = {
                    "update": _rate(_cycle(learner, pool), seconds),
                    "with_replay": _rate(_step(learner, replay, b), seconds),
                }
            row["replay"] = {"sample_update": _rate(_replay_only(replay, b), seconds)}
            out["batch"][str(b)] = row
        return out
    finally:
        torch.set_num_threads(threads)


def bench_ingest(
    capacities: Sequence[int] = (200_000, 2_000_000),
    seconds: float = 3.0,
    batch: int = 1024,
    seed: int = 0,
) -> dict[str, Any]:
    """Experience in, per learner thread (see the module docstring): ``{"obs_size",
    "mask_bits", "batch_transitions", "bytes_per_transition", "decode_per_s": transitions/s
    decoded, "checked_twice_decode_per_s": the same with every array checked a second time
    (the learner's intake before its checks ran once per message), "floats":
    {"bytes_per_transition", "decode_per_s"} of the same batch with no column sent as bits,
    "decode_insert_per_s": {"<capacity>": transitions/s decoded and inserted}, "checkpoint":
    {"<capacity>": {"seconds", "megabytes"}}}`` (the last: the learner's checkpoint with that
    replay full, which the learner writes while its experience waits); takes about ``(3 +
    len(capacities)) * seconds`` seconds after filling each replay."""
    from swarm.learn.apex import LearnerCore
    from swarm.learn.config import TrainConfig
    from swarm.learn.handshake import actor_terms, terms_text
    from swarm.learn.setup import learner_config, make_env
    from swarm.messages import Experience, decode, encode
    from swarm.robot import RobotSpec

    cfg = TrainConfig()
    env = make_env(cfg, 1, seed)
    obs_size, bits = env.observation_size, env.mask_columns
    rng = np.random.default_rng(seed)

    def observations() -> Any:  # the encoded state, then the shield's mask (0 or 1)
        state = rng.normal(size=(batch, obs_size - bits))
        return np.hstack([state, rng.integers(0, 2, (batch, bits))])

    arrays = {
        "obs": observations(),
        "action": rng.integers(0, 8, batch),
        "reward": rng.normal(size=batch),
        "next_obs": observations(),
        "discount": np.where(rng.random(batch) < 0.05, 0.0, 0.97),
        "priority": rng.random(batch),
    }
    msg = Experience(
        seq=1,
        t=time.time(),
        actor="actor-0",
        **Experience.pack(arrays, mask_bits=bits),
        params_version=7,
        env_steps=10**7,
        episodes=10**5,
        epsilon=0.4,
        success_rate=0.9,
        instance="0123456789abcdef",
        terms=terms_text(actor_terms(cfg, RobotSpec(), obs_size)),
    )
    wire = encode(msg)
    floats = encode(dataclasses.replace(msg, **Experience.pack(arrays)))  # the mask as floats

    def decoded(wire: bytes = wire) -> dict[str, Any]:
        return decode(Experience, wire).arrays()

    def checked_twice() -> dict[str, Any]:  # as the learner took a batch in before 2026-12-25
        msg = decode(Experience, wire)
        msg._check_arrays()
        return msg.arrays()

    out: dict[str, Any] = {
        "obs_size": obs_size,
        "mask_bits": bits,
        "batch_transitions": batch,
        "bytes_per_transition": len(wire) / batch,
        "decode_per_s": batch * _rate(decoded, seconds),
        "checked_twice_decode_per_s": batch * _rate(checked_twice, seconds),
        "floats": {  # the same batch with its mask sent as floats, as before 2026-12-25
            "bytes_per_transition": len(floats) / batch,
            "decode_per_s": batch * _rate(lambda: decoded(floats), seconds),
        },
        "decode_insert_per_s": {},
        "checkpoint": {},
    }
    for capacity in capacities:  # the learner's own intake, into its own replay
        core = LearnerCore(
            learner_config(dataclasses.replace(cfg, replay_capacity=capacity), obs_size)
        )
        fill_replay(core.replay, seed)

        def ingest(core: LearnerCore = core) -> None:
            core.ingest(decoded())

        out["decode_insert_per_s"][str(capacity)] = batch * _rate(ingest, seconds)
        out["checkpoint"][str(capacity)] = _checkpoint_write(core)
    return out


def _checkpoint_write(core: Any, repeats: int = 3) -> dict[str, float]:
    """The learner's checkpoint of ``core`` (its full replay) written to a temporary
    directory as :meth:`~swarm.learn.trainer.TrainingSession.save_checkpoint` writes it:
    ``{"seconds": median, "megabytes": file size}``."""
    import tempfile
    from pathlib import Path

    from swarm.learn.checkpoint import CHECKPOINT, write_checkpoint

    times = []
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / CHECKPOINT
        for _ in range(repeats):
            start = time.perf_counter()
            write_checkpoint(path, {"core": core.state_dict()})
            times.append(time.perf_counter() - start)
        size = path.stat().st_size
    return {"seconds": float(np.median(times)), "megabytes": size / 1e6}


def _cycle(learner: _Learner, pool: list[Batch]) -> Callable[[], Any]:
    state = {"i": 0}

    def step() -> Any:
        state["i"] = (state["i"] + 1) % len(pool)
        return learner.update(pool[state["i"]])

    return step


def _step(learner: _Learner, replay: PrioritizedReplay, b: int) -> Callable[[], None]:
    def step() -> None:
        batch = replay.sample(b, 0.4)
        result = learner.update(batch)
        replay.update_priorities(batch.index, np.abs(result.td_error))

    return step


def _replay_only(replay: PrioritizedReplay, b: int) -> Callable[[], None]:
    rng = np.random.default_rng(1)

    def step() -> None:
        batch = replay.sample(b, 0.4)
        replay.update_priorities(batch.index, rng.random(b))

    return step


if __name__ == "__main__":
    import json

    print(json.dumps(bench_learner(), indent=2))
