"""Ape-X: actors that collect prioritized experience, one learner that trains and shares weights.

Both are plain classes that move numpy arrays; the process wrappers (``agents/actor.py``,
``agents/learner.py``) only move bytes over Zenoh, and the tests run the same classes in one
process. Design after Horgan et al., *Distributed Prioritized Experience Replay* (2018):

- actor i of N explores with its own epsilon, eps_i = 0.4^(1 + 7 i / (N - 1)) (or the paper's
  per-episode decay), builds n-step transitions, and computes their initial priorities with its
  own copy of the network, so the learner never has to;
- the learner keeps the prioritized replay, runs Double-DQN updates and publishes its parameters
  with a version; actors pick up the newest.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm.geometry import N_ACTIONS
from swarm.learn.config import PAPER_PRESET
from swarm.learn.ddqn import DDQNConfig, DDQNLearner
from swarm.learn.env import FormationEnv
from swarm.learn.replay import Batch, NStepAccumulator, PrioritizedReplay, linear_schedule
from swarm.learn.symmetry import Augmenter
from swarm.policy.dqn import mlp_forward
from swarm.policy.shield import mask_of_obs, masked_argmax

Arrays = dict[str, NDArray[Any]]


def apex_epsilon(index: int, n_actors: int, base: float = 0.4, alpha: float = 7.0) -> float:
    """Ape-X's fixed exploration rate of actor ``index`` of ``n_actors``."""
    if not 0 <= index < max(1, n_actors):
        raise ValueError(f"actor index {index} outside 0..{n_actors - 1}")
    if n_actors <= 1:
        return base
    return float(base ** (1.0 + alpha * index / (n_actors - 1)))


@dataclass(frozen=True)
class ActorConfig:
    """Exploration and batching of one actor."""

    index: int = 0
    n_actors: int = 1
    epsilon: str = "apex"
    """"apex" (fixed eps_i) or "paper" (1 -> 0.05, x0.9975 per finished episode, per env)."""
    n_step: int = 3
    gamma: float = 0.99
    batch_transitions: int = 1024
    """Transitions per experience message."""


class Actor:
    """Steps its own vector env with epsilon-greedy actions of its local network copy."""

    def __init__(self, env: FormationEnv, cfg: ActorConfig, seed: int = 0) -> None:
        self.env = env
        self.cfg = cfg
        self.rng = np.random.default_rng(seed)
        self.params: Arrays | None = None
        self.params_version = -1
        self.env_steps = 0
        self.episodes = 0
        self._episodes_per_env = np.zeros(env.cfg.n_envs, dtype=np.int64)
        self._obs, _ = env.reset(seed=seed)
        self._nstep = NStepAccumulator(env.cfg.n_envs, cfg.n_step, cfg.gamma)
        self._pending: list[Arrays] = []
        self._pending_n = 0
        self._recent: deque[bool] = deque(maxlen=200)

    def fits(self, params: Arrays) -> bool:
        """Whether ``params`` is a network this actor can act with: its input as wide as the
        env's observations, one output per action."""
        first, last = params.get("fc0.weight"), None
        i = 0
        while f"fc{i}.weight" in params:
            last = params[f"fc{i}.weight"]
            i += 1
        return (
            first is not None
            and last is not None
            and first.ndim == 2
            and last.ndim == 2
            and first.shape[1] == self.env.observation_size
            and last.shape[0] == N_ACTIONS
        )

    def set_params(self, params: Arrays, version: int) -> None:
        """Act with ``params`` from now on (the learner's version ``version``)."""
        self.params = params
        self.params_version = version

    def epsilon(self) -> NDArray[np.float64]:
        """Current exploration rate of each env, shape (n_envs,)."""
        n = self.env.cfg.n_envs
        if self.params is None:
            return np.ones(n)
        if self.cfg.epsilon == "paper":
            p = PAPER_PRESET
            return np.maximum(p.eps_end, p.eps_start * p.eps_decay**self._episodes_per_env)
        return np.full(n, apex_epsilon(self.cfg.index, self.cfg.n_actors))

    def _q(self, obs: NDArray[np.float32]) -> NDArray[np.float32]:
        assert self.params is not None
        return mlp_forward(self.params, obs)

    def act(self, obs: NDArray[np.float32]) -> NDArray[np.int64]:
        """Epsilon-greedy actions for a batch of observations.

        With the env's shield both the random and the greedy action are among the safe ones
        (uniform among them; the masked argmax).
        """
        n = len(obs)
        if self.env.cfg.shield:
            mask = mask_of_obs(obs)
            random = np.argmax(np.where(mask, self.rng.random((n, 8)), -1.0), axis=-1)
        else:
            random = self.rng.integers(0, 8, n)
        if self.params is None:
            return random
        q = self._q(obs)
        greedy = masked_argmax(q, mask) if self.env.cfg.shield else np.argmax(q, axis=-1)
        explore = self.rng.random(n) < self.epsilon()
        return np.where(explore, random, greedy)

    def step(self) -> None:
        """One step of every env; completed n-step transitions join the pending batch."""
        actions = self.act(self._obs)
        next_obs, reward, terminated, truncated, info = self.env.step(actions)
        true_next = next_obs.copy()
        done = terminated | truncated
        if done.any():
            true_next[done] = info["final_obs"][done]
            self._episodes_per_env += done
            self.episodes += int(done.sum())
            if self.env.cfg.task == "reach":
                self._recent.extend(bool(s) for s in info["success"][done])
            else:
                self._recent.extend(not bool(c) for c in info["collision"][done])
        out = self._nstep.push(self._obs, actions, reward, true_next, terminated, truncated)
        if out is not None and len(out["obs"]):
            self._pending.append(out)
            self._pending_n += len(out["obs"])
        self._obs = next_obs
        self.env_steps += len(actions)

    def priorities(self, t: Arrays) -> NDArray[np.float32]:
        """Initial priorities |TD error| from the local network (1 before any parameters)."""
        n = len(t["obs"])
        if self.params is None:
            return np.ones(n, dtype=np.float32)
        q = self._q(t["obs"])
        q_next = self._q(t["next_obs"])
        if self.env.cfg.shield:
            best = masked_argmax(q_next, mask_of_obs(t["next_obs"]))
        else:
            best = np.argmax(q_next, axis=-1)
        target = t["reward"] + t["discount"] * q_next[np.arange(n), best]
        return np.abs(target - q[np.arange(n), t["action"]]).astype(np.float32)

    def collect(self) -> Arrays:
        """Step until a full batch of transitions is ready and return it (with priorities)."""
        while self._pending_n < self.cfg.batch_transitions:
            self.step()
        merged = {k: np.concatenate([p[k] for p in self._pending]) for k in self._pending[0]}
        take = self.cfg.batch_transitions
        batch = {k: v[:take] for k, v in merged.items()}
        rest = {k: v[take:] for k, v in merged.items()}
        self._pending = [rest] if len(rest["obs"]) else []
        self._pending_n = len(rest["obs"])
        batch["priority"] = self.priorities(batch)
        return batch

    @property
    def success_rate(self) -> float:
        """Share of recent episodes that succeeded (reach) or ended without collision (keep)."""
        return float(np.mean(self._recent)) if self._recent else 0.0


@dataclass(frozen=True)
class LearnerConfig:
    """Replay and update schedule of the learner."""

    replay_capacity: int = 200_000
    learning_starts: int = 5_000
    alpha: float = 0.6
    beta_start: float = 0.4
    beta_end: float = 1.0
    beta_steps: int = 100_000
    """Updates over which beta anneals to beta_end."""
    publish_every: int = 50
    """Publish parameters every this many updates."""
    max_replay_ratio: float = 8.0
    """At most this many sampled transitions per transition received (keeps the learner from
    overfitting a small replay when actors are slow)."""
    seed: int = 0
    ddqn: DDQNConfig = field(default_factory=lambda: DDQNConfig(obs_size=8))
    augment: bool = False
    """Train on a random element of the tasks' symmetry group D8 of every sampled transition
    (:mod:`swarm.learn.symmetry`); needs the state layout below."""
    state: str = "paper"
    """State kind of the experience (for ``augment``)."""
    encoding: str = "polar"
    """Encoding of the experience (for ``augment``)."""
    shield: bool = False
    """Whether the states end with the shield's mask (for ``augment``)."""


class LearnerCore:
    """Prioritized replay plus a Double-DQN learner; counts everything it does."""

    def __init__(self, cfg: LearnerConfig) -> None:
        self.cfg = cfg
        self.learner = DDQNLearner(cfg.ddqn)
        self.replay = PrioritizedReplay(
            cfg.replay_capacity, cfg.ddqn.obs_size, alpha=cfg.alpha, seed=cfg.seed
        )
        self.beta = linear_schedule(cfg.beta_start, cfg.beta_end, cfg.beta_steps)
        self._augmenter = (
            Augmenter(cfg.state, cfg.encoding, cfg.shield, seed=cfg.seed + 7919)
            if cfg.augment
            else None
        )
        self.updates = 0
        self.received = 0
        self.version = 0
        self.last_loss = math.nan

    def ingest(self, t: Arrays) -> None:
        """Add a batch of transitions (dict of arrays as sent by an actor)."""
        self.replay.add(
            t["obs"], t["action"], t["reward"], t["next_obs"], t["discount"], t["priority"]
        )
        self.received += len(t["obs"])

    def can_update(self) -> bool:
        """Enough data, and not ahead of the replay-ratio budget."""
        if len(self.replay) < max(self.cfg.learning_starts, self.cfg.ddqn.batch_size):
            return False
        budget = self.cfg.max_replay_ratio * self.received
        return (self.updates + 1) * self.cfg.ddqn.batch_size <= budget

    def update(self) -> float:
        """One prioritized DDQN update; returns the loss."""
        batch = self.replay.sample(self.cfg.ddqn.batch_size, self.beta(self.updates))
        result = self.learner.update(self._augment(batch) if self.cfg.augment else batch)
        self.replay.update_priorities(batch.index, np.abs(result.td_error))
        self.updates += 1
        self.last_loss = float(result.loss)
        if self.updates % self.cfg.publish_every == 0:
            self.version = self.updates
        return self.last_loss

    def _augment(self, batch: Batch) -> Batch:
        """``batch`` under one random symmetry per transition (states, next states, actions)."""
        assert self._augmenter is not None
        obs, next_obs, action = self._augmenter(batch.obs, batch.next_obs, batch.action)
        return dataclasses.replace(batch, obs=obs, next_obs=next_obs, action=action)

    def params(self) -> Arrays:
        """The online network's parameters (float32 numpy)."""
        return self.learner.params()

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to resume: learner, replay and counters."""
        return {
            "learner": self.learner.state_dict(),
            "replay": self.replay.state_dict(),
            "updates": self.updates,
            "received": self.received,
            "version": self.version,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Resume from :meth:`state_dict`."""
        self.learner.load_state_dict(state["learner"])
        self.replay.load_state_dict(state["replay"])
        self.updates = int(state["updates"])
        self.received = int(state["received"])
        self.version = int(state["version"])
