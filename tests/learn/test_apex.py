"""The Ape-X exchange: actors and learner in one process, over messages, and over Zenoh."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest

from swarm.learn.apex import Actor, ActorConfig, LearnerConfig, LearnerCore, apex_epsilon
from swarm.learn.checkpoint import CHECKPOINT
from swarm.learn.config import ActorSlot, TrainConfig
from swarm.learn.ddqn import DDQNConfig
from swarm.learn.setup import learner_config, make_env
from swarm.messages import Experience, MessageError, Params, decode, encode
from swarm.robot import RobotSpec


def test_apex_epsilons() -> None:
    assert apex_epsilon(0, 1) == pytest.approx(0.4)
    assert apex_epsilon(0, 8) == pytest.approx(0.4)
    assert apex_epsilon(7, 8) == pytest.approx(0.4**8)
    eps = [apex_epsilon(i, 8) for i in range(8)]
    assert eps == sorted(eps, reverse=True)
    with pytest.raises(ValueError):
        apex_epsilon(8, 8)


def test_apex_env_spreads_the_law_over_every_env_of_every_actor() -> None:
    """Two actors of 4 envs explore as 8 Ape-X actors: together the 8 rates of
    ``apex_epsilon(i, 8)``, the first actor's the larger; a lone actor of 4 envs spans 0.4 to
    0.4^8 where ``apex`` gives all its envs 0.4; the actor acts by it, env by env."""
    from swarm.learn.actor import env_epsilons
    from swarm.policy.shield import mask_of_obs, masked_argmax

    both = np.concatenate([env_epsilons(0, 2, 4), env_epsilons(1, 2, 4)])
    assert both == pytest.approx([apex_epsilon(i, 8) for i in range(8)])
    lone = env_epsilons(0, 1, 4)
    assert lone[0] == pytest.approx(0.4) and lone[-1] == pytest.approx(0.4**8)
    assert env_epsilons(0, 1, 1) == pytest.approx([0.4])

    cfg = TrainConfig(n_envs=4, epsilon="apex-env")
    env = make_env(cfg, 4, seed=3)
    per_env = Actor(env, ActorConfig(n_actors=1, epsilon="apex-env"), seed=3)
    per_actor = Actor(make_env(cfg, 4, seed=3), ActorConfig(n_actors=1), seed=3)
    assert (per_actor.epsilon() == 1.0).all()  # no parameters yet: every action random
    core = LearnerCore(learner_config(cfg, env.observation_size))
    per_env.set_params(core.params(), 0)
    per_actor.set_params(core.params(), 0)
    assert per_env.epsilon() == pytest.approx(lone)
    assert per_actor.epsilon() == pytest.approx([0.4] * 4)
    # Env 3 (eps 0.4^8) acts greedily in every one of 300 steps; env 0 (0.4) does not.
    obs = env.last_obs
    greedy = masked_argmax(per_env._q(obs), mask_of_obs(obs))  # the shield's greedy action
    acts = np.stack([per_env.act(obs) for _ in range(300)])
    assert (acts[:, 3] == greedy[3]).all()
    assert (acts[:, 0] != greedy[0]).mean() > 0.2


def _experience_msg(actor: Actor, t: dict[str, np.ndarray]) -> bytes:
    return encode(
        Experience(
            seq=0,
            t=time.time(),
            actor="actor0",
            **Experience.pack(t, mask_bits=actor.env.mask_columns),  # as agents/actor.py sends
            params_version=actor.params_version,
            env_steps=actor.env_steps,
            episodes=actor.episodes,
            epsilon=float(actor.epsilon().mean()),
            success_rate=actor.success_rate,
            instance="test",
            terms="{}",
        )
    )


def _params_msg(core: LearnerCore) -> bytes:
    return encode(
        Params(seq=0, t=time.time(), version=core.updates, **Params.pack(core.params()), refused=())
    )


def test_a_shielded_actor_takes_only_safe_actions_and_the_learner_masks() -> None:
    from swarm.learn.setup import learner_config
    from swarm.policy.shield import mask_of_obs

    cfg = TrainConfig(n_envs=64, shield=True, encoding="polar", learning_starts=256)
    env = make_env(cfg, 64, seed=2)
    assert env.observation_size == 16
    actor = Actor(env, ActorConfig(index=0, n_actors=1, batch_transitions=256), seed=2)
    core = LearnerCore(learner_config(cfg, env.observation_size))
    assert core.learner.cfg.masked
    for with_params in (False, True):
        if with_params:
            actor.set_params(core.params(), 0)
        for _ in range(30):
            obs = env.last_obs
            for _ in range(4):  # epsilon 0.4: random and greedy actions both
                a = actor.act(obs)
                assert mask_of_obs(obs)[np.arange(64), a].all()
            actor.step()
    batch = actor.collect()
    assert batch["obs"].shape == (256, 16)
    assert mask_of_obs(batch["obs"])[np.arange(256), batch["action"]].all()
    core.ingest(batch)
    assert core.can_update()
    assert np.isfinite(core.update())


def test_actor_and_learner_exchange_through_messages() -> None:
    cfg = TrainConfig(n_envs=32)
    env = make_env(cfg, 32, seed=1)
    actor = Actor(env, ActorConfig(index=0, n_actors=2, batch_transitions=256), seed=1)
    core = LearnerCore(
        LearnerConfig(
            replay_capacity=10_000,
            learning_starts=500,
            publish_every=10,
            ddqn=DDQNConfig(obs_size=env.observation_size),
        )
    )
    # Before any parameters the actor explores uniformly and sends priority 1.
    first = actor.collect()
    assert actor.params_version == -1 and np.all(first["priority"] == 1.0)
    assert env.mask_columns == 8  # the default shield's mask travels as bits
    for _ in range(3):
        sent = actor.collect()
        msg = decode(Experience, _experience_msg(actor, sent))
        assert msg.mask_bits == 8 and len(msg.obs) == 4 * 256 * (env.observation_size - 8)
        got = msg.arrays()
        for name in ("obs", "next_obs", "reward", "discount", "priority", "action"):
            np.testing.assert_array_equal(got[name], sent[name].astype(got[name].dtype))
        core.ingest(got)
    assert core.received == 768 and len(core.replay) == 768
    n = 0
    while core.can_update() and n < 50:
        core.update()
        n += 1
    assert n > 0 and core.updates == n
    params = decode(Params, _params_msg(core))
    actor.set_params(params.arrays(), params.version)
    batch = actor.collect()
    assert actor.params_version == n
    # With parameters the priorities are |TD errors| of the actor's own copy.
    assert batch["priority"].dtype == np.float32 and not np.all(batch["priority"] == 1.0)
    assert (batch["priority"] >= 0).all()
    q = core.learner.q_values(batch["obs"][:4])
    from swarm.policy.dqn import mlp_forward

    assert np.allclose(mlp_forward(params.arrays(), batch["obs"][:4]), q, atol=1e-5)


def test_replay_ratio_caps_updates() -> None:
    env = make_env(TrainConfig(), 8, seed=2)
    core = LearnerCore(
        LearnerConfig(
            replay_capacity=5_000,
            learning_starts=100,
            max_replay_ratio=2.0,
            ddqn=DDQNConfig(obs_size=env.observation_size, batch_size=32),
        )
    )
    actor = Actor(env, ActorConfig(batch_transitions=320), seed=2)
    core.ingest(actor.collect())
    n = 0
    while core.can_update():
        core.update()
        n += 1
    assert n == 320 * 2 // 32


def test_malformed_experience_is_rejected() -> None:
    env = make_env(TrainConfig(), 8, seed=3)
    actor = Actor(env, ActorConfig(batch_transitions=64), seed=3)
    t = actor.collect()
    good = decode(Experience, _experience_msg(actor, t))
    assert good.n == 64
    bad = dict(t)
    bad["reward"] = t["reward"].copy()
    bad["reward"][0] = np.nan
    with pytest.raises(MessageError, match="not finite"):
        decode(Experience, _experience_msg(actor, bad))
    bad = dict(t)
    bad["action"] = t["action"].copy()
    bad["action"][0] = 9
    with pytest.raises(MessageError, match="action"):
        decode(Experience, _experience_msg(actor, bad))


def test_learner_and_actor_agents_over_loopback_zenoh(router: str, tmp_path: Path) -> None:
    from agents import actor as actor_agent
    from agents import learner as learner_agent
    from swarm.config import BusConfig
    from swarm.policy.modelio import load_model

    cfg = TrainConfig(
        n_envs=32,
        learning_starts=1000,
        steps=12_000,
        eval_every_s=1.0,
        eval_episodes=20,
        out=str(tmp_path / "run"),
        actors=2,
    )
    bus = BusConfig(connect=(router,))
    stop = threading.Event()
    results: dict[str, int] = {}

    def run(name: str, fn: object) -> None:
        results[name] = fn()  # type: ignore[operator]

    threads = [
        threading.Thread(
            target=run,
            args=(
                "learner",
                lambda: learner_agent.main(bus, robot=RobotSpec(), train=cfg, stop=stop),
            ),
        ),
        *[
            threading.Thread(
                target=run,
                args=(
                    f"a{i}",
                    lambda i=i: actor_agent.main(
                        bus, robot=RobotSpec(), train=cfg, slot=ActorSlot(index=i), stop=stop
                    ),
                ),
            )
            for i in range(2)
        ],
    ]
    for t in threads:
        t.start()
    threads[0].join(timeout=120)
    stop.set()
    for t in threads:
        t.join(timeout=30)
    assert results.get("learner") == 0, results
    params, card = load_model(tmp_path / "run" / "model.safetensors")
    assert card["model"] == "reach" and card["env_steps"] >= 1000
    assert (tmp_path / "run" / CHECKPOINT).exists()
    assert set(params) and all(np.isfinite(v).all() for v in params.values())


def test_an_actor_that_joins_after_the_first_parameters_still_gets_them(
    router: str, tmp_path: Path
) -> None:
    # Before its first updates the learner has only its initial parameters to publish; an actor
    # that subscribes after that publication must not wait for ever (nor the learner for it).
    from agents import actor as actor_agent
    from agents import learner as learner_agent
    from swarm.config import BusConfig

    cfg = TrainConfig(
        n_envs=32, learning_starts=500, steps=4_000, eval_every_s=60.0, eval_episodes=5,
        out=str(tmp_path / "run"), actors=1,
    )  # fmt: skip
    bus = BusConfig(connect=(router,))
    stop = threading.Event()
    results: dict[str, int] = {}
    learner = threading.Thread(
        target=lambda: results.update(
            learner=learner_agent.main(bus, robot=RobotSpec(), train=cfg, stop=stop)
        )
    )
    learner.start()
    time.sleep(2.0)  # the learner's first publication has long gone
    actor = threading.Thread(
        target=lambda: results.update(
            actor=actor_agent.main(
                bus, robot=RobotSpec(), train=cfg, slot=ActorSlot(index=0), stop=stop
            )
        )
    )
    actor.start()
    learner.join(timeout=60)
    finished = not learner.is_alive()
    stop.set()
    learner.join(timeout=30)
    actor.join(timeout=30)
    assert finished and results.get("learner") == 0, results


def test_paper_preset() -> None:
    from swarm.learn.config import PAPER_PRESET, with_preset

    p = PAPER_PRESET
    assert (p.batch_size, p.replay_capacity, p.learning_starts, p.max_steps) == (
        64,
        200_000,
        100_000,
        300,
    )
    assert (p.eps_start, p.eps_end, p.eps_decay, p.gamma, p.lr) == (1.0, 0.05, 0.9975, 0.99, 3e-4)
    assert p.epsilon(0) == 1.0 and p.epsilon(10) == pytest.approx(0.9975**10)
    assert p.epsilon(10_000) == 0.05
    cfg = with_preset(TrainConfig(preset="paper", batch_size=256, reward="shaped"))
    assert (cfg.batch_size, cfg.learning_starts, cfg.reward, cfg.epsilon) == (
        64,
        100_000,
        "paper",
        "paper",
    )
    assert with_preset(TrainConfig(batch_size=256)).batch_size == 256
    paper = with_preset(TrainConfig(preset="paper", shield=True, augment=True, encoding="unit"))
    assert not paper.shield and not paper.augment  # the paper had neither
    assert paper.encoding == "polar"  # its 8-number state: bearing and distance of 4 vectors


def test_priorities_from_the_carried_q_values_are_those_of_a_forward_pass() -> None:
    """The actor computes each observation's Q-values once and carries them with the
    transition: the initial priorities equal a fresh forward pass over the batch, and the
    batch holds plain observations."""
    from swarm.learn.numpy_mlp import init_params

    env = make_env(TrainConfig(n_envs=64), 64, seed=4)
    actor = Actor(env, ActorConfig(batch_transitions=512), seed=4)
    first = actor.collect()  # no parameters: priority 1
    assert np.all(first["priority"] == 1.0)
    actor.set_params(init_params(env.observation_size, (64, 64), 8, seed=1), 1)
    mixed = actor.collect()  # holds steps taken before the parameters came
    assert mixed["obs"].shape == (512, env.observation_size)
    np.testing.assert_allclose(mixed["priority"], actor.priorities(mixed), rtol=1e-5, atol=1e-6)
    for _ in range(3):
        batch = actor.collect()
        assert batch["obs"].shape[1] == env.observation_size == batch["next_obs"].shape[1]
        assert np.isfinite(batch["obs"]).all()
        np.testing.assert_allclose(batch["priority"], actor.priorities(batch), rtol=1e-5, atol=1e-6)
