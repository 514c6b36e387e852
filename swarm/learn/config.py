"""The configuration of a training run: one frozen dataclass, with the paper's preset.

A trained model carries this whole config in its model card, so that a result can be
reproduced with ``swarm train --config CARD`` (the card's ``train`` section).
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from swarm.config import ConfigError, non_negative_metres, opt
from swarm.learn.rewards import COLLISION_PENALTY
from swarm.messages import ID_PATTERN

REACH_STARTS_M = (0.3, 1.5)
"""Start distances [m] of the reach episodes: the default of ``EnvConfig.reach_distance`` (the
suites' range) and of ``TrainConfig.reach_starts``."""


@dataclass(frozen=True)
class PaperPreset:
    """The source paper's hyper-parameters (what ``--preset paper`` selects)."""

    batch_size: int = 64
    """Transitions per update."""
    replay_capacity: int = 200_000
    """Replay size [transitions]."""
    learning_starts: int = 100_000
    """Transitions in the replay before the first update."""
    max_steps: int = 300
    """Steps per episode (then truncated)."""
    eps_start: float = 1.0
    """Initial exploration rate."""
    eps_end: float = 0.05
    """Final exploration rate."""
    eps_decay: float = 0.9975
    """Factor applied to epsilon after every episode."""
    gamma: float = 0.99
    """Discount per step."""
    lr: float = 3e-4
    """Adam learning rate."""

    def epsilon(self, episode: int) -> float:
        """Exploration rate after ``episode`` finished episodes: max(end, start * decay^episode)."""
        return max(self.eps_end, self.eps_start * self.eps_decay**episode)


PAPER_PRESET = PaperPreset()
"""The paper's values: batch 64, replay 200 000, 100 000 transitions before training, 300 steps
per episode, epsilon 1 -> 0.05 decaying by 0.9975 per episode, gamma 0.99, lr 3e-4."""


MODELS = ("reach", "keep")
PRESETS = ("default", "paper")


@dataclass(frozen=True)
class TrainConfig:
    """One Ape-X training run of the reaching or keeping model."""

    model: str = opt("reach", "which model: reach (formation reaching) or keep (keeping)")
    preset: str = opt("default", "default (measured defaults) or paper (the paper's values)")
    run: str = opt("train", "run name: keys live under swarm/<fleet>/train/<run>/")
    actors: int = opt(2, "number of actor processes")
    minutes: float = opt(0.0, "stop after this many minutes of training (0: no limit)")
    steps: int = opt(0, "stop after this many environment steps over all actors (0: none)")
    seed: int = opt(0, "seed of the learner and (offset per actor) of the actors")
    device: str = opt(
        "cpu", "the learner's torch device: cpu, cuda or cuda:N (actors always run numpy)"
    )
    state: str = opt("paper", "network input: paper (8 numbers) or extended (adds ref. velocity)")
    encoding: str = opt("unit", "state encoding: unit (direction + distance), polar or cartesian")
    reward: str = opt("shaped", "reward: shaped or paper (as the source paper writes it)")
    collision_penalty: float = opt(
        COLLISION_PENALTY, "shaped reward: penalty of a collision (x0.1 scale)"
    )
    shield: bool = opt(
        True, "safety shield: act by the best safe heading, mask in the state and DDQN target"
    )
    shield_walls: bool = opt(
        True, "the shield also predicts the arena's walls (false: the bodies only, as before)"
    )
    shield_gaps: float = opt(
        0.0,
        "the shield closes gaps narrower than this [m] between two cylinders or a cylinder and "
        "a wall, so the follower goes round them (0: none)",
    )
    escape: bool = opt(
        True,
        "reach: the model acts with the stall escape (swarm.policy.escape), in validation and "
        "in its card; not part of what it learns",
    )
    augment: bool = opt(
        True, "learn from a random rotation/reflection (D8) of every sampled transition"
    )
    n_envs: int = opt(128, "environments stepped together by each actor")
    n_step: int = opt(3, "n-step returns")
    hidden: tuple[int, ...] = opt((64, 64), "widths of the Q-network's ReLU hidden layers")
    advantage: float = opt(
        0.0, "advantage learning: the target loses alpha*(max Q(s) - Q(s, a)), alpha in [0, 1)"
    )
    gamma: float = opt(0.99, "discount factor")
    lr: float = opt(3e-4, "Adam learning rate")
    batch_size: int = opt(64, "minibatch size of an update")
    loss: str = opt("mse", "loss: mse or huber")
    target_update: str = opt("soft", "target network update: soft (Polyak) or hard")
    target_period: int = opt(1000, "updates between hard target updates")
    polyak: float = opt(
        0.005, "Polyak factor of soft target updates: target += polyak * (online - target)"
    )
    replay_capacity: int = opt(200_000, "prioritized replay size [transitions]")
    learning_starts: int = opt(5_000, "transitions in replay before the first update")
    max_replay_ratio: float = opt(8.0, "at most this many sampled per received transition")
    replay_ratio: float = opt(
        0.0, "actors wait to keep sampled/collected transitions near this (0: actors run free)"
    )
    epsilon: str = opt(
        "apex",
        "exploration: apex (actor i of N: eps_i = 0.4^(1+7i/(N-1))), apex-env (that law over "
        "every env of every actor) or paper (decay)",
    )
    max_steps: int = opt(300, "steps per episode (truncation)")
    reach_starts: tuple[float, ...] = opt(
        REACH_STARTS_M,
        "reach: lo,hi of the training episodes' start distance to the target [m]; validation "
        "and swarm eval keep the suite's 0.3,1.5",
    )
    velocity_lag: bool = opt(
        True, "model the robots' velocity loop in the env (the robot spec's velocity_tau)"
    )
    eval_every_s: float = opt(20.0, "seconds between evaluations on the validation set")
    eval_episodes: int = opt(500, "episodes of one validation evaluation")
    checkpoint_every_s: float = opt(30.0, "seconds between checkpoints")
    publish_every: int = opt(50, "updates between parameter publications")
    actor_nice: int = opt(10, "niceness of actor processes: the learner keeps its core")
    out: str = opt("", "output directory (default: runs/train-<model>)")
    resume: bool = opt(False, "continue from the last checkpoint in --out")

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise ConfigError(f"--model must be reach or keep, got {self.model!r}")
        if self.preset not in PRESETS:
            raise ConfigError(f"--preset must be default or paper, got {self.preset!r}")
        if not ID_PATTERN.match(self.run):
            raise ConfigError(f"--run must match {ID_PATTERN.pattern}, got {self.run!r}")
        if not 1 <= self.actors <= 64:
            raise ConfigError(f"--actors must be in 1..64, got {self.actors}")
        if self.minutes < 0 or self.steps < 0:
            raise ConfigError("--minutes and --steps must be >= 0")
        if not re.fullmatch(r"cpu|cuda(:\d+)?", self.device):
            raise ConfigError(f"--device must be cpu, cuda or cuda:N, got {self.device!r}")
        checks = {
            "state": ("paper", "extended"),
            "encoding": ("polar", "cartesian", "unit"),
            "reward": ("shaped", "paper"),
            "loss": ("mse", "huber"),
            "target_update": ("soft", "hard"),
            "epsilon": ("apex", "apex-env", "paper"),
        }
        for name, allowed in checks.items():
            if getattr(self, name) not in allowed:
                raise ConfigError(f"--{name.replace('_', '-')} must be one of {allowed}")
        for name in ("n_envs", "n_step", "batch_size", "replay_capacity", "max_steps"):
            if getattr(self, name) < 1:
                raise ConfigError(f"--{name.replace('_', '-')} must be >= 1")
        if not 0 < self.gamma <= 1:
            raise ConfigError("--gamma must be in (0, 1]")
        if not self.hidden or any(h < 1 for h in self.hidden):
            raise ConfigError(f"--hidden must be one or more widths >= 1, got {self.hidden}")
        if not 0 <= self.advantage < 1:
            raise ConfigError(f"--advantage must be in [0, 1), got {self.advantage}")
        non_negative_metres(self.shield_gaps, "--shield-gaps")
        lo_hi = self.reach_starts
        if (
            len(lo_hi) != 2
            or not all(math.isfinite(v) for v in lo_hi)
            or not 0 < lo_hi[0] <= lo_hi[1]
        ):
            raise ConfigError(f"--reach-starts must be lo,hi with 0 < lo <= hi [m], got {lo_hi}")

    @property
    def out_dir(self) -> str:
        """The output directory."""
        return self.out or f"runs/train-{self.model}"


def with_preset(cfg: TrainConfig) -> TrainConfig:
    """Apply ``cfg.preset``: ``paper`` sets the source paper's hyper-parameters.

    Paper: batch 64, replay 200 000, 100 000 transitions before training, 300 steps per
    episode, epsilon 1 -> 0.05 with decay 0.9975 per episode, gamma 0.99, lr 3e-4, 1-step
    returns, the paper's reward, hard target updates, the 8-number polar state (bearing and
    distance of each vector), no safety shield, no augmentation.
    """
    if cfg.preset != "paper":
        return cfg
    p = PAPER_PRESET
    return dataclasses.replace(
        cfg,
        batch_size=p.batch_size,
        replay_capacity=p.replay_capacity,
        learning_starts=p.learning_starts,
        max_steps=p.max_steps,
        epsilon="paper",
        gamma=p.gamma,
        lr=p.lr,
        n_step=1,
        reward="paper",
        target_update="hard",
        encoding="polar",
        shield=False,
        augment=False,
    )


@dataclass(frozen=True)
class ActorSlot:
    """Which of a run's actors this process is."""

    index: int = opt(0, "this actor's index, 0..actors-1 (its epsilon and seed follow from it)")
    auto_index: bool = opt(
        False,
        "instead of --index, take the lowest index no live actor holds (replicas started by one "
        "command, e.g. docker compose --scale actor=N)",
    )

    def __post_init__(self) -> None:
        if isinstance(self.index, bool) or self.index < 0:
            raise ConfigError(f"--index must be >= 0, got {self.index}")

    @property
    def id(self) -> str:
        """This actor's process id (its experience key and status name): ``actor<index>``."""
        return f"actor{self.index}"


def claim_slot(
    instance: str, live: Iterable[str], claimants: Iterable[str], actors: int
) -> ActorSlot:
    """The slot an ``--auto-index`` actor takes (pure).

    Args:
        instance: this process's claim id (random hex, unique per process).
        live: ids of the live actor processes (``actor<i>``; other ids are ignored).
        claimants: claim ids of the processes claiming a slot now, this one's included.
        actors: the run's number of actors.

    The free indices are those no live actor holds, lowest first; of the claimants that see
    each other, the one with the k-th smallest claim id takes the k-th free index, so replicas
    started together take distinct slots.

    Raises:
        ConfigError: no free slot is left for this claimant.
    """
    taken = set(live)
    free = [i for i in range(actors) if ActorSlot(index=i).id not in taken]
    rank = sum(1 for c in set(claimants) if c < instance)
    if rank >= len(free):
        raise ConfigError(
            f"--auto-index: no free actor slot: {actors - len(free)} of --actors {actors} are "
            f"live and {rank} other actors are claiming one"
        )
    return ActorSlot(index=free[rank])


LEGACY_TRAIN_KEYS = {"tau": "polyak"}
"""Keys of older model cards' ``train`` sections and their names now."""


def upgrade_train_section(data: Mapping[str, Any]) -> dict[str, Any]:
    """A model card's ``train`` section with its legacy keys renamed (``tau`` -> ``polyak``).

    Every other key and every value is kept as it is, in its place; ``data`` is not modified.

    Raises:
        ConfigError: a legacy key and its new name both present with different values.
    """
    out: dict[str, Any] = {}
    for key, value in data.items():
        new = LEGACY_TRAIN_KEYS.get(key)
        if new is None:
            out[key] = value
            continue
        if new in data and data[new] != value:
            raise ConfigError(
                f"train section has both {key!r} ({value!r}) and {new!r} ({data[new]!r})"
            )
        out[new] = value
    return out
