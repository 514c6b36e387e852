"""An Ape-X actor: its own vector env, its own exploration rate, prioritized n-step experience.

Runs the network with numpy alone (:func:`swarm.policy.dqn.layers_forward`, the followers' own
inference), so an actor process, and a cluster node that runs only actors, needs no torch
(checked by import-linter). After Horgan et al., *Distributed Prioritized Experience Replay*
(2018): actor i of N explores with its own epsilon, eps_i = 0.4^(1 + 7 i / (N - 1)) (or that
law over every env of every actor, ``apex-env``, or the paper's per-episode decay), builds
n-step transitions, and computes their initial priorities with its own copy of the network, so
the learner never has to. The learner's side is
:mod:`swarm.learn.apex`.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm.geometry import N_ACTIONS
from swarm.learn import kernels
from swarm.learn.config import PAPER_PRESET
from swarm.learn.env import FormationEnv
from swarm.learn.replay import NStepAccumulator, TransitionQueue
from swarm.policy.dqn import Layers, layers_forward, mlp_layers
from swarm.policy.shield import mask_of_obs, masked_argmax

Arrays = dict[str, NDArray[Any]]


def apex_epsilon(index: int, n_actors: int, base: float = 0.4, alpha: float = 7.0) -> float:
    """Ape-X's fixed exploration rate of actor ``index`` of ``n_actors``."""
    if not 0 <= index < max(1, n_actors):
        raise ValueError(f"actor index {index} outside 0..{n_actors - 1}")
    if n_actors <= 1:
        return base
    return float(base ** (1.0 + alpha * index / (n_actors - 1)))


def env_epsilons(index: int, n_actors: int, n_envs: int) -> NDArray[np.float64]:
    """Ape-X's law spread over envs: env j of actor ``index`` explores as actor
    ``index * n_envs + j`` of ``n_actors * n_envs``, shape (n_envs,).

    One actor of 128 envs then explores from 0.4 down to 0.4^8 as 128 Ape-X actors would,
    where ``apex`` gives all its envs 0.4 (and a lone actor sees no near-greedy experience).
    """
    total = max(1, n_actors) * n_envs
    return np.array([apex_epsilon(index * n_envs + j, total) for j in range(n_envs)])


@dataclass(frozen=True)
class ActorConfig:
    """Exploration and batching of one actor."""

    index: int = 0
    n_actors: int = 1
    epsilon: str = "apex"
    """"apex" (fixed eps_i per actor), "apex-env" (the same law over every env of every actor:
    :func:`env_epsilons`) or "paper" (1 -> 0.05, x0.9975 per finished episode, per env)."""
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
        self._layers: Layers = []
        self.params_version = -1
        self.env_steps = 0
        self.episodes = 0
        self._episodes_per_env = np.zeros(env.cfg.n_envs, dtype=np.int64)
        self._obs, _ = env.reset(seed=seed)
        self._q_obs: NDArray[np.float32] | None = None  # Q(self._obs) under self.params
        self._nstep = NStepAccumulator(env.cfg.n_envs, cfg.n_step, cfg.gamma)
        # completed transitions, observations with their Q-values as 8 more columns
        self._pending = TransitionQueue(
            cfg.batch_transitions + env.cfg.n_envs * cfg.n_step, env.observation_size + N_ACTIONS
        )
        self._recent: deque[bool] = deque(maxlen=200)
        self._env_epsilons = env_epsilons(cfg.index, cfg.n_actors, env.cfg.n_envs)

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
        self._layers = mlp_layers(params)
        self._q_obs = None  # computed with the previous parameters

    def epsilon(self) -> NDArray[np.float64]:
        """Current exploration rate of each env, shape (n_envs,)."""
        n = self.env.cfg.n_envs
        if self.params is None:
            return np.ones(n)
        if self.cfg.epsilon == "paper":
            p = PAPER_PRESET
            return np.maximum(p.eps_end, p.eps_start * p.eps_decay**self._episodes_per_env)
        if self.cfg.epsilon == "apex-env":
            return self._env_epsilons
        return np.full(n, apex_epsilon(self.cfg.index, self.cfg.n_actors))

    def _q(self, obs: NDArray[np.float32]) -> NDArray[np.float32]:
        assert self.params is not None
        return layers_forward(self._layers, obs)

    def act(self, obs: NDArray[np.float32]) -> NDArray[np.int64]:
        """Epsilon-greedy actions for a batch of observations.

        With the env's shield both the random and the greedy action are among the safe ones
        (uniform among them; the masked argmax).
        """
        return self._act(obs, None if self.params is None else self._q(obs))

    def _act(self, obs: NDArray[np.float32], q: NDArray[np.float32] | None) -> NDArray[np.int64]:
        """:meth:`act` with the Q-values ``q`` of ``obs`` given (None: no parameters yet)."""
        n = len(obs)
        if self.env.cfg.shield:
            u_random = self.rng.random((n, 8))
            if q is not None and kernels.choose is not None:  # the same choice, one pass
                u_explore = self.rng.random(n)
                out = np.empty(n, dtype=np.int64)
                kernels.choose(obs, q, u_random, u_explore, self.epsilon(), out)
                return out
            mask = mask_of_obs(obs)
            random = np.argmax(np.where(mask, u_random, -1.0), axis=-1)
        else:
            random = self.rng.integers(0, 8, n)
        if q is None:
            return random
        greedy = masked_argmax(q, mask) if self.env.cfg.shield else np.argmax(q, axis=-1)
        explore = self.rng.random(n) < self.epsilon()
        return np.where(explore, random, greedy)

    def step(self) -> None:
        """One step of every env; completed n-step transitions join the pending batch.

        Each observation's Q-values are computed once: for acting on it, and carried with it
        through the n-step accumulator (8 more columns, NaN before any parameters) for the
        initial priorities, so a transition costs one forward pass, not three."""
        q = None
        if self.params is not None:
            q = self._q_obs if self._q_obs is not None else self._q(self._obs)
        actions = self._act(self._obs, q)
        next_obs, reward, terminated, truncated, info = self.env.step(actions)
        true_next = info["final_obs"]  # equal to next_obs where no episode ended
        done = terminated | truncated
        ended = np.flatnonzero(done)
        q_next = q_true = None
        if self.params is not None:  # one forward pass for the next and the final observations
            n = len(next_obs)
            both = np.concatenate([next_obs, true_next[ended]]) if len(ended) else next_obs
            q_both = self._q(both)
            q_next = q_both[:n]
            q_true = q_next.copy()
            q_true[ended] = q_both[n:]
        self._q_obs = q_next
        if len(ended):
            self._episodes_per_env += done
            self.episodes += int(done.sum())
            if self.env.cfg.task == "reach":
                self._recent.extend(bool(s) for s in info["success"][done])
            else:
                self._recent.extend(not bool(c) for c in info["collision"][done])
        self._nstep.push_into(
            self._pending,
            _with_q(self._obs, q),
            actions,
            reward,
            _with_q(true_next, q_true),
            terminated,
            truncated,
        )
        self._obs = next_obs
        self.env_steps += len(actions)

    def priorities(self, t: Arrays) -> NDArray[np.float32]:
        """Initial priorities |TD error| from the local network (1 before any parameters)."""
        if self.params is None:
            return np.ones(len(t["obs"]), dtype=np.float32)
        return self._priorities(t, self._q(t["obs"]), self._q(t["next_obs"]))

    def _priorities(
        self, t: Arrays, q: NDArray[np.float32], q_next: NDArray[np.float32]
    ) -> NDArray[np.float32]:
        """|TD errors| of transitions ``t`` from the Q-values of their observations ``q`` and
        next observations ``q_next`` (n, 8); 1 before any parameters."""
        n = len(t["obs"])
        if self.params is None:
            return np.ones(n, dtype=np.float32)
        if self.env.cfg.shield:
            best = masked_argmax(q_next, mask_of_obs(t["next_obs"]))
        else:
            best = np.argmax(q_next, axis=-1)
        target = t["reward"] + t["discount"] * q_next[np.arange(n), best]
        return np.abs(target - q[np.arange(n), t["action"]]).astype(np.float32)

    def collect(self) -> Arrays:
        """Step until a full batch of transitions is ready and return it (with priorities)."""
        while len(self._pending) < self.cfg.batch_transitions:
            self.step()
        head = self._pending.head(self.cfg.batch_transitions)
        d = self.env.observation_size
        wide_obs, wide_next = head["obs"], head["next_obs"]
        batch = {k: v.copy() for k, v in head.items() if k not in ("obs", "next_obs")}
        batch["obs"] = np.ascontiguousarray(wide_obs[:, :d])
        batch["next_obs"] = np.ascontiguousarray(wide_next[:, :d])
        batch["priority"] = self._carried_priorities(batch, wide_obs, wide_next)
        self._pending.drop(self.cfg.batch_transitions)
        return batch

    def _carried_priorities(
        self, batch: Arrays, wide_obs: NDArray[np.float32], wide_next: NDArray[np.float32]
    ) -> NDArray[np.float32]:
        """The priorities of ``batch`` from the Q-values its observations carried (the 8
        columns after the first ``observation_size`` of ``wide_obs``/``wide_next``); where
        some were taken before any parameters (NaN), from the current network."""
        if self.params is None:
            return np.ones(len(wide_obs), dtype=np.float32)
        d = self.env.observation_size
        if kernels.priorities is not None:  # the same priorities, one pass, no copies
            out = np.empty(len(wide_obs), dtype=np.float32)
            if kernels.priorities(
                wide_obs,
                wide_next,
                d,
                self.env.cfg.shield,
                batch["action"],
                batch["reward"],
                batch["discount"],
                out,
            ):
                return out
            return self.priorities(batch)
        q, q_next = wide_obs[:, d:], wide_next[:, d:]
        if np.isfinite(q).all() and np.isfinite(q_next).all():
            return self._priorities(batch, q, q_next)
        return self.priorities(batch)  # the first batch after the parameters came

    @property
    def success_rate(self) -> float:
        """Share of recent episodes that succeeded (reach) or ended without collision (keep)."""
        return float(np.mean(self._recent)) if self._recent else 0.0


def _with_q(obs: NDArray[np.float32], q: NDArray[np.float32] | None) -> NDArray[np.float32]:
    """Observations with their Q-values as 8 more columns (NaN when there are none)."""
    extra = np.full((len(obs), N_ACTIONS), np.nan, dtype=np.float32) if q is None else q
    return np.concatenate([obs, extra.astype(np.float32, copy=False)], axis=1)
