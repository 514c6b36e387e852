"""The learner's hyper-parameters: Double DQN (:class:`DDQNConfig`) and replay and schedule
(:class:`LearnerConfig`), as plain dataclasses that need no torch.

A run's pieces are built from its :class:`~swarm.learn.config.TrainConfig` in
:mod:`swarm.learn.setup`, which an actor imports too: keeping these here lets an actor, which runs
the network with numpy only (:mod:`swarm.learn.actor`), start without torch installed.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class DDQNConfig:
    """Network, loss and optimisation of the Double-DQN learner."""

    obs_size: int
    """Length of the state vector (8 for the paper's state, 10 for the extended one)."""
    hidden: tuple[int, ...] = (64, 64)
    """Widths of the ReLU hidden layers."""
    n_actions: int = 8
    """Number of discrete actions (headings j * pi/4)."""
    gamma: float = 0.99
    """Discount per step. The learner itself uses each transition's ``discount`` (gamma^k, from
    the n-step accumulator); this value documents what the experience was built with."""
    lr: float = 3e-4
    """Adam learning rate."""
    batch_size: int = 64
    """Transitions per update."""
    loss: str = "mse"
    """Loss of the TD error: squared error or Huber (``huber_delta``)."""
    huber_delta: float = 1.0
    """Where the Huber loss turns from quadratic to linear [Q units]."""
    grad_clip: float = 10.0
    """Largest global gradient 2-norm (0: no clipping)."""
    target_update: str = "hard"
    """hard: copy the online net every ``target_period`` updates; soft: Polyak every update."""
    target_period: int = 1000
    """Updates between hard target copies."""
    polyak: float = 0.005
    """Soft update: ``target += polyak * (online - target)`` after every update [-]."""
    advantage: float = 0.0
    """Advantage learning's coefficient alpha in [0, 1) (Baird 1999; Bellemare et al. 2016,
    "Increasing the Action Gap"): the target loses ``alpha * (max_b Q_target(s, b) -
    Q_target(s, a))``, which widens the gap between the best action and the others so that a
    greedy policy survives the network's errors (0: plain Double DQN)."""
    n_step: int = 1
    """Steps per return of the experience (recorded; the discount carries it)."""
    seed: int = 0
    """Seed of the initial weights (numpy generator; torch's global RNG is not used)."""
    engine: str = "fused"
    """fused: hand-written forward/backward and flat Adam (fast); autograd: plain torch."""
    masked: bool = False
    """The last ``n_actions`` entries of every state are the shield's mask (1.0 allowed): the
    target's argmax runs over the allowed next actions."""
    device: str = "cpu"
    """Torch device of the networks, the replay's batches on their way in and the update
    (``cpu``, ``cuda``, ``cuda:N``); checked when the learner is built."""

    def __post_init__(self) -> None:
        if self.obs_size < 1 or self.n_actions < 1 or not self.hidden:
            raise ValueError("obs_size, n_actions and at least one hidden layer are required")
        if any(h < 1 for h in self.hidden):
            raise ValueError(f"hidden widths must be >= 1, got {self.hidden}")
        if self.loss not in ("mse", "huber"):
            raise ValueError(f"loss must be mse or huber, got {self.loss!r}")
        if self.target_update not in ("hard", "soft"):
            raise ValueError(f"target_update must be hard or soft, got {self.target_update!r}")
        if self.engine not in ("fused", "autograd"):
            raise ValueError(f"engine must be fused or autograd, got {self.engine!r}")
        if self.masked and self.obs_size <= self.n_actions:
            raise ValueError("a masked state holds the state and then n_actions mask entries")
        if self.target_period < 1 or self.batch_size < 1 or self.n_step < 1:
            raise ValueError("target_period, batch_size and n_step must be >= 1")
        if not (0 < self.polyak <= 1 and 0 < self.gamma <= 1):
            raise ValueError("polyak and gamma must be in (0, 1]")
        if not 0.0 <= self.advantage < 1.0:
            raise ValueError(f"advantage must be in [0, 1), got {self.advantage}")
        if not (self.lr > 0 and self.grad_clip >= 0 and self.huber_delta > 0):
            raise ValueError("lr and huber_delta must be > 0, grad_clip >= 0")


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
