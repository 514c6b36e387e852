"""The Ape-X learner: experience in, Double-DQN updates, parameters out."""

from __future__ import annotations

import sys
import threading
import time

from swarm.bus import Bus, Publisher
from swarm.config import BusConfig
from swarm.keys import last_part
from swarm.launch.roles import run_role
from swarm.learn.config import TrainConfig, with_preset
from swarm.learn.ddqn import check_device
from swarm.learn.handshake import ActorGate, actor_terms
from swarm.learn.schedule import ParamsSchedule, RateWindow
from swarm.learn.trainer import TrainingSession
from swarm.messages import MAX_REFUSED, Experience, MessageError, Params
from swarm.robot import RobotSpec
from swarm.runtime.shutdown import install_stop_flag
from swarm.runtime.status import StatusReporter


def publish_params(pub: Publisher[Params], session: TrainingSession, gate: ActorGate) -> None:
    """Send the online network's parameters with the learner's current version, and the actors
    it refuses."""
    pub.send(
        version=session.core.updates,
        **Params.pack(session.core.params()),
        refused=gate.refusals(MAX_REFUSED),
    )


def main(
    bus_cfg: BusConfig,
    *,
    robot: RobotSpec,
    train: TrainConfig,
    stop: threading.Event | None = None,
) -> int:
    """Train until ``--minutes``/``--steps`` or a stop signal; export the best model.

    Exits 0 by itself when the run is complete (``swarm train`` then stops the actors).
    """
    cfg = train
    check_device(cfg.device)  # no CUDA device: one line, exit 2, before joining the bus
    stop = stop if stop is not None else install_stop_flag()
    import torch

    torch.set_num_threads(1)  # per-call overhead dominates this small network
    cfg = with_preset(cfg)
    session = TrainingSession(cfg, robot)
    session.warm_up()  # before any experience is queued for us
    gate = ActorGate(actor_terms(cfg, robot, session.obs_size))
    refusals_logged = 0
    with Bus(bus_cfg, "learner", cfg.run) as bus:
        experience = bus.subscribe(bus.keys.experience(cfg.run), Experience, capacity=256)
        actors_alive = bus.watch_liveliness(bus.keys.alive("actor"))
        params = bus.publisher(bus.keys.params(cfg.run), Params, express=False)
        status = StatusReporter(bus)
        schedule = ParamsSchedule(cfg.publish_every)
        publish_params(params, session, gate)
        schedule.published(session.core.updates, time.monotonic())
        window = RateWindow(time.monotonic(), (session.core.updates, session.env_steps))
        last_val: dict[str, float] = {}
        rates: tuple[float, ...] = (0.0, 0.0)

        def counters(rates: tuple[float, ...]) -> dict[str, float]:
            return {
                "updates": session.core.updates,
                "updates_per_s": rates[0],
                "env_steps": session.env_steps,
                "env_steps_per_s": rates[1],
                "replay": len(session.core.replay),
                "received": session.core.received,
                "overwritten": experience.overwritten,
                "loss": session.core.last_loss,
                "elapsed_s": session.elapsed,
                "actor_success": _mean(session.actor_success.values()),
                "refused_actors": len(gate.refused),
                "refused_batches": gate.refused_batches,
                **{f"val_{k}": v for k, v in last_val.items() if k != "time_s"},
            }

        def take_in() -> None:
            """Every batch waiting in the experience channel into the replay (from admitted
            actors; a bad batch is dropped and counted)."""
            nonlocal refusals_logged
            for _, msg in experience.drain():
                if not gate.admit(msg.actor, msg.instance, msg.terms, msg.obs_size, time.time()):
                    reason = gate.refused[msg.instance]
                    if len(gate.refused) > refusals_logged:
                        refusals_logged = len(gate.refused)
                        print(f"swarm agent learner: refused {reason}", file=sys.stderr)
                    continue
                try:
                    arrays = msg.arrays()
                    session.ingest(msg.actor, arrays, msg.env_steps, msg.success_rate)
                except (MessageError, ValueError) as exc:  # no batch can crash the learner
                    bus.stats.count_dropped("experience", f"{msg.actor}: {exc}")
                    continue

        while not stop.is_set() and not session.done():
            for key, up in actors_alive.poll():
                if not up:  # that process is gone: a restart may take its id at once
                    gate.release(last_part(key))
            take_in()
            if session.train_for(0.05) == 0:
                time.sleep(0.01)
            if schedule.due(session.core.updates, time.monotonic()):
                publish_params(params, session, gate)
                schedule.published(session.core.updates, time.monotonic())
            evaluate_now, checkpoint_now = session.due()
            if evaluate_now and session.core.updates > 0:
                row = session.validate(between=take_in)  # no batch waits out a validation
                last_val = {k: float(v) for k, v in row.items() if isinstance(v, int | float)}
            if checkpoint_now:
                session.save_checkpoint()
            session.log_training()
            rates = window.update(time.monotonic(), (session.core.updates, session.env_steps))
            if status.due():
                status.maybe_publish(counters=counters(rates))
        # What the channel overwrote while the run trained: the batches that come while the
        # learner validates and saves for the last time are not for this run.
        overwritten = experience.overwritten
        if session.core.updates:
            session.validate()
        session.save_checkpoint()
        session.write_summary(overwritten=overwritten)
        session.close()
        # The last status carries every counter: a short run may end before a periodic one.
        status.final(counters(rates))
    return 0


def _mean(values: object) -> float:
    vals = list(values)  # type: ignore[call-overload]
    return sum(vals) / len(vals) if vals else float("nan")


if __name__ == "__main__":
    sys.exit(run_role("learner", main))
