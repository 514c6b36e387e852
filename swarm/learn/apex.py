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
from typing import Any

import numpy as np

from swarm.learn.actor import Actor, ActorConfig, Arrays, apex_epsilon
from swarm.learn.ddqn import DDQNLearner
from swarm.learn.hyper import LearnerConfig
from swarm.learn.replay import Batch, PrioritizedReplay, linear_schedule
from swarm.learn.symmetry import Augmenter

__all__ = ["Actor", "ActorConfig", "Arrays", "LearnerConfig", "LearnerCore", "apex_epsilon"]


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
        self._window = [0, 0.0, 0.0]  # updates, sum of losses, sum of mean Q since last read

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
        self._window[0] += 1
        self._window[1] += self.last_loss
        self._window[2] += float(result.q_mean)
        if self.updates % self.cfg.publish_every == 0:
            self.version = self.updates
        return self.last_loss

    def read_window(self) -> dict[str, float]:
        """Mean loss and mean Q(s, a) of the sampled batches over the updates since the last
        call (NaN when there was none), and how many; starts a new window."""
        n, loss, q = self._window
        self._window = [0, 0.0, 0.0]
        return {
            "window_updates": float(n),
            "loss": loss / n if n else math.nan,
            "q_mean": q / n if n else math.nan,
        }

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
