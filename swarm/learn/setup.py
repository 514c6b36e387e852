"""Building the pieces of a training run from its :class:`~swarm.learn.config.TrainConfig`."""

from __future__ import annotations

from typing import Any

from swarm.learn.config import TrainConfig
from swarm.learn.env import EnvConfig, FormationEnv
from swarm.learn.hyper import DDQNConfig, LearnerConfig
from swarm.learn.rewards import ShapedReward
from swarm.policy.escape import EscapeParams
from swarm.policy.shield import ShieldParams
from swarm.robot import RobotSpec


def env_config(
    cfg: TrainConfig, n_envs: int, seed: int, robot: RobotSpec | None = None, **overrides: Any
) -> EnvConfig:
    """The environment of a run: ``n_envs`` episodes from ``seed``, every robot ``robot``
    (default :class:`~swarm.robot.RobotSpec`'s defaults); ``overrides`` are further
    :class:`EnvConfig` fields (evaluation suites)."""
    values: dict[str, Any] = dict(
        n_envs=n_envs,
        task=cfg.model,
        state=cfg.state,
        encoding=cfg.encoding,
        reward=cfg.reward,
        max_steps=cfg.max_steps,
        velocity_lag=cfg.velocity_lag,
        shaped=ShapedReward(collision_penalty=cfg.collision_penalty),
        shield=cfg.shield,
        shield_walls=cfg.shield_walls,
        shield_gaps=cfg.shield_gaps,
        seed=seed,
        robot=robot if robot is not None else RobotSpec(),
    )
    values.update(overrides)
    return EnvConfig(**values)


def make_env(
    cfg: TrainConfig, n_envs: int, seed: int, robot: RobotSpec | None = None, **overrides: Any
) -> FormationEnv:
    """A vector env of ``n_envs`` for this run (see :func:`env_config`)."""
    return FormationEnv(env_config(cfg, n_envs, seed, robot, **overrides))


def train_env(
    cfg: TrainConfig, n_envs: int, seed: int, robot: RobotSpec | None = None
) -> FormationEnv:
    """The vector env an actor collects experience in: :func:`make_env` with the run's
    training start range (``cfg.reach_starts``, reach only). Validation and ``swarm eval``
    build theirs with :func:`make_env`, so they keep the suites' range whatever a run trained on."""
    lo, hi = cfg.reach_starts
    return make_env(cfg, n_envs, seed, robot, reach_distance=(lo, hi))


def ddqn_config(cfg: TrainConfig, obs_size: int) -> DDQNConfig:
    """The Double-DQN hyper-parameters of a run."""
    return DDQNConfig(
        obs_size=obs_size,
        hidden=cfg.hidden,
        gamma=cfg.gamma,
        lr=cfg.lr,
        batch_size=cfg.batch_size,
        loss=cfg.loss,
        target_update=cfg.target_update,
        target_period=cfg.target_period,
        polyak=cfg.polyak,
        n_step=cfg.n_step,
        advantage=cfg.advantage,
        seed=cfg.seed,
        masked=cfg.shield,
        device=cfg.device,
    )


def learner_config(cfg: TrainConfig, obs_size: int) -> LearnerConfig:
    """Replay and schedule of the learner of a run."""
    return LearnerConfig(
        replay_capacity=cfg.replay_capacity,
        learning_starts=cfg.learning_starts,
        publish_every=cfg.publish_every,
        max_replay_ratio=cfg.max_replay_ratio,
        seed=cfg.seed,
        ddqn=ddqn_config(cfg, obs_size),
        augment=cfg.augment,
        state=cfg.state,
        encoding=cfg.encoding,
        shield=cfg.shield,
    )


def model_card_base(cfg: TrainConfig, robot: RobotSpec | None = None) -> dict[str, Any]:
    """What a follower needs to use a model: its task, state, encoding, shield and robot spec.

    ``shield`` is the safety shield's prediction (:meth:`ShieldParams.card`, its velocity loop
    that of ``robot``, default :class:`~swarm.robot.RobotSpec`'s) when the model was trained
    with it (its input then ends with the shield's 8 mask entries and it acts by the best safe
    heading), else ``False``; ``escape`` the stall escape's parameters
    (:meth:`EscapeParams.card`) for a reaching model trained with ``escape``, else ``False``.
    """
    spec = robot if robot is not None else RobotSpec()
    return {
        "model": cfg.model,
        "state": cfg.state,
        "encoding": cfg.encoding,
        "reward": cfg.reward,
        "shield": (
            ShieldParams(tau=spec.velocity_tau, walls=cfg.shield_walls, gaps=cfg.shield_gaps).card()
            if cfg.shield
            else False
        ),
        "escape": EscapeParams().card() if cfg.escape and cfg.model == "reach" else False,
        "n_actions": 8,
        "robot": spec.card(),
    }
