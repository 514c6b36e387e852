"""An Ape-X actor: steps its own vector env, streams prioritized experience to the learner."""

from __future__ import annotations

import contextlib
import os
import secrets
import sys
import threading
import time
from collections.abc import Iterator

import numpy as np

from swarm.bus import Bus
from swarm.config import BusConfig, ConfigError
from swarm.launch.roles import run_role
from swarm.learn.actor import Actor, ActorConfig
from swarm.learn.config import ActorSlot, TrainConfig, claim_slot, with_preset
from swarm.learn.handshake import actor_terms, refusal_for, terms_text
from swarm.learn.schedule import transition_budget
from swarm.learn.setup import train_env
from swarm.messages import Experience, Params
from swarm.robot import RobotSpec
from swarm.runtime.shutdown import install_stop_flag
from swarm.runtime.status import StatusReporter

MISFIT_WAIT_S = 10.0
"""How long an actor whose network does not fit the learner's waits for the learner's reason [s]."""


CLAIM_SETTLE_S = 1.0
"""An ``--auto-index`` actor waits this long after declaring its claim before it picks a slot,
so that replicas started together see each other's claims [s]."""


@contextlib.contextmanager
def actor_bus(
    bus_cfg: BusConfig, slot: ActorSlot, actors: int, instance: str, stop: threading.Event
) -> Iterator[tuple[ActorSlot, Bus]]:
    """The actor's open bus under its slot's id, and the slot.

    With ``--auto-index`` the slot is claimed first: a short session declares
    ``alive/claim/<instance>``, waits :data:`CLAIM_SETTLE_S`, reads the live actors and the other
    claimants, takes :func:`~swarm.learn.config.claim_slot`'s slot, and goes only once the
    actor's own token ``alive/actor/<id>`` is up. (Two processes that still pick one id are told
    apart by the learner, which refuses the second; restarted, it claims again.)
    """
    if slot.auto_index:
        with Bus(bus_cfg, "claim", instance) as probe:
            stop.wait(CLAIM_SETTLE_S)
            slot = claim_slot(instance, probe.live_ids("actor"), probe.live_ids("claim"), actors)
            bus = Bus(bus_cfg, "actor", slot.id)
            bus.open()
    else:
        bus = Bus(bus_cfg, "actor", slot.id)
        bus.open()
    try:
        yield slot, bus
    finally:
        bus.close()


def main(
    bus_cfg: BusConfig,
    *,
    robot: RobotSpec,
    train: TrainConfig,
    slot: ActorSlot,
    stop: threading.Event | None = None,
) -> int:
    """Collect experience until stopped; pick up the newest parameters between batches.

    The actor starts once the learner's first parameters arrive (the learner is then
    subscribed), and with ``--replay-ratio`` waits whenever it is ahead of the learner.
    """
    stop = stop if stop is not None else install_stop_flag()
    cfg = with_preset(train)
    if not slot.auto_index and slot.index >= cfg.actors:
        raise ConfigError(f"--index must be in 0..{cfg.actors - 1}, got {slot.index}")
    if cfg.actor_nice and threading.current_thread() is threading.main_thread():
        os.nice(cfg.actor_nice)  # a process of its own: lower its priority below the learner
    instance = secrets.token_hex(8)
    with actor_bus(bus_cfg, slot, cfg.actors, instance, stop) as (slot, bus):
        index, ident = slot.index, slot.id
        seed = cfg.seed * 1000 + index + 1
        env = train_env(cfg, cfg.n_envs, seed, robot=robot)
        actor = Actor(
            env,
            ActorConfig(
                index=index,
                n_actors=cfg.actors,
                epsilon=cfg.epsilon,
                n_step=cfg.n_step,
                gamma=cfg.gamma,
                batch_transitions=1024,
            ),
            seed=seed,
        )
        params = bus.latest(bus.keys.params(cfg.run), Params)
        out = bus.publisher(bus.keys.experience(cfg.run, ident), Experience, express=False)
        misfit_since: float | None = None
        terms = terms_text(actor_terms(cfg, robot, env.observation_size))
        status = StatusReporter(bus)
        sent = 0
        while not stop.is_set():
            p = params.poll()
            refusal = refusal_for(instance, p.refused) if p is not None else None
            if refusal is not None:
                print(f"swarm agent actor: error: the learner refused {refusal}", file=sys.stderr)
                status.final({"env_steps": actor.env_steps, "refused": 1})
                return 2
            if p is not None and p.version != actor.params_version:
                arrays = p.arrays()
                if actor.fits(arrays):
                    actor.set_params(arrays, p.version)
                elif misfit_since is None:
                    # Not this actor's network: act at random until the learner, which refuses
                    # the batches, says why (or give up with our own reason).
                    misfit_since = time.monotonic()
            if misfit_since is not None and time.monotonic() - misfit_since > MISFIT_WAIT_S:
                print(
                    "swarm agent actor: error: the learner's network does not take this actor's "
                    f"observations ({env.observation_size} wide): its training config differs",
                    file=sys.stderr,
                )
                return 2
            if actor.params_version < 0 and misfit_since is None:
                # The learner publishes its first parameters once it listens for experience:
                # anything sent before would be lost.
                stop.wait(0.05)
                continue
            if sent > transition_budget(cfg, actor.params_version):
                stop.wait(0.01)  # ahead of the learner's --replay-ratio: wait for updates
                continue
            t = actor.collect()
            sent += len(t["obs"])
            out.send(
                actor=ident,
                **Experience.pack(t, mask_bits=env.mask_columns),
                params_version=actor.params_version,
                env_steps=actor.env_steps,
                episodes=actor.episodes,
                epsilon=float(np.mean(actor.epsilon())),
                success_rate=actor.success_rate,
                instance=instance,
                terms=terms,
            )
            status.maybe_publish(
                counters={
                    "env_steps": actor.env_steps,
                    "episodes": actor.episodes,
                    "params_version": actor.params_version,
                    "success_rate": actor.success_rate,
                }
            )
        status.final({"env_steps": actor.env_steps})
    return 0


if __name__ == "__main__":
    sys.exit(run_role("actor", main))
