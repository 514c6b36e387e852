"""The learner's gate on its actors: same terms, one process per id, a one-line reason."""

from __future__ import annotations

import dataclasses
import json
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from swarm.learn.config import ActorSlot, TrainConfig
from swarm.learn.handshake import (
    ActorGate,
    actor_terms,
    digest,
    first_difference,
    refusal_for,
    terms_text,
)
from swarm.robot import RobotSpec

CFG = TrainConfig()
TERMS = actor_terms(CFG, RobotSpec(), 32)
TEXT = terms_text(TERMS)


def test_terms_name_what_the_experience_depends_on() -> None:
    assert TERMS["encoding"] == "unit" and TERMS["obs_size"] == 32
    assert TERMS["robot"]["control_hz"] == 20.0
    other = actor_terms(dataclasses.replace(CFG, encoding="polar"), RobotSpec(), 32)
    assert digest(other) != digest(TERMS)
    assert first_difference(TERMS, other) == "--encoding polar, the learner's unit"
    fast = actor_terms(CFG, RobotSpec(control_hz=10.0), 32)
    assert first_difference(TERMS, fast) == "--robot-control-hz 10.0, the learner's 20.0"
    assert first_difference(TERMS, TERMS) is None


def test_the_gate_takes_matching_actors_and_refuses_the_rest_with_a_reason() -> None:
    gate = ActorGate(TERMS)
    assert gate.admit("actor0", "aaaa", TEXT, 32, now=0.0)
    polar = terms_text(actor_terms(dataclasses.replace(CFG, encoding="polar"), RobotSpec(), 32))
    assert not gate.admit("actor1", "bbbb", polar, 32, now=0.1)
    assert gate.refused["bbbb"] == "actor1: --encoding polar, the learner's unit"
    assert not gate.admit("actor1", "bbbb", TEXT, 32, now=0.2)  # refused once: for good
    assert not gate.admit("actor2", "cccc", TEXT, 16, now=0.3)  # lying about its width
    assert "observation width 16" in gate.refused["cccc"]
    assert not gate.admit("actor3", "dddd", "{not json", 32, now=0.4)
    assert gate.refused_batches == 4
    assert gate.admit("actor0", "aaaa", TEXT, 32, now=0.5)  # the good one goes on
    items = gate.refusals(64)
    assert len(items) == 3 and refusal_for("bbbb", items) == gate.refused["bbbb"]
    assert refusal_for("aaaa", items) is None
    assert all("\n" not in item for item in items)


def test_a_twin_is_refused_but_a_restart_after_silence_is_taken() -> None:
    gate = ActorGate(TERMS, silence_s=5.0)
    assert gate.admit("actor0", "first", TEXT, 32, now=0.0)
    assert not gate.admit("actor0", "twin", TEXT, 32, now=1.0)
    assert gate.refused["twin"] == "actor0: another process already runs as actor0"
    assert gate.admit("actor0", "first", TEXT, 32, now=2.0)
    assert gate.admit("actor0", "restart", TEXT, 32, now=7.5)  # 5.5 s of silence: a restart


@pytest.mark.slow
def test_a_mismatched_actor_and_a_hostile_batch_never_stop_the_training(
    router: str, tmp_path: Path
) -> None:
    """Over a real router: a learner, a good actor, an actor with another --encoding and a
    schema-valid batch of the wrong width. The mismatched actor stops with the learner's
    one-line reason (exit 2), the bad batch is dropped and counted, the learner trains on."""
    from agents import actor as actor_agent
    from agents import learner as learner_agent
    from swarm.bus import Bus
    from swarm.config import BusConfig
    from swarm.messages import Experience, Params, Status

    # No step limit: the run goes on until the polar actor was refused and the learner has
    # updated after it (a limit raced the refusal once the actors got fast).
    cfg = TrainConfig(
        n_envs=32, learning_starts=500, steps=0, eval_every_s=60.0, eval_episodes=5,
        out=str(tmp_path / "run"), actors=2,
    )  # fmt: skip
    bus = BusConfig(connect=(router,))
    stop = threading.Event()
    results: dict[str, int] = {}

    def start(name: str, fn: object) -> threading.Thread:
        t = threading.Thread(target=lambda: results.update({name: fn()}))  # type: ignore[operator]
        t.start()
        return t

    with Bus(bus, "test", "probe") as probe:
        statuses = probe.subscribe(probe.keys.status("learner", cfg.run), Status, capacity=64)
        params = probe.latest(probe.keys.params(cfg.run), Params)
        learner = start("learner", lambda: learner_agent.main(bus, robot=RobotSpec(), train=cfg,
                                                              stop=stop))  # fmt: skip
        good = start("good", lambda: actor_agent.main(
            bus, robot=RobotSpec(), train=cfg, slot=ActorSlot(index=0), stop=stop))  # fmt: skip
        polar = dataclasses.replace(cfg, encoding="polar")
        bad = start("polar", lambda: actor_agent.main(
            bus, robot=RobotSpec(), train=polar, slot=ActorSlot(index=1), stop=stop))  # fmt: skip
        deadline = time.monotonic() + 60
        while params.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)  # the learner publishes once it listens for experience
        hostile = probe.publisher(probe.keys.experience(cfg.run, "actor9"), Experience)
        n, d = 4, 16  # a width the learner does not have, with terms copied from a good actor
        f32 = np.zeros((n, d), dtype="<f4").tobytes()
        hostile.send(
            actor="actor9", n=n, obs_size=d, mask_bits=0, obs=f32, next_obs=f32,
            obs_mask=b"", next_obs_mask=b"",
            action=bytes(n), reward=bytes(4 * n), discount=bytes(4 * n), priority=bytes(4 * n),
            params_version=0, env_steps=0, episodes=0, epsilon=0.0, success_rate=0.0,
            instance="hostile", terms=terms_text(actor_terms(cfg, RobotSpec(), 32)),
        )  # fmt: skip
        bad.join(timeout=60)
        seen: list[dict[str, float]] = []

        def newest(name: str) -> float:
            seen.extend(st.counters for _, st in statuses.drain())
            return max((c.get(name, 0.0) for c in seen), default=0.0)

        at_refusal = newest("updates")
        deadline = time.monotonic() + 120
        while newest("updates") <= at_refusal + 100 and time.monotonic() < deadline:
            time.sleep(0.2)  # the learner trains on after the refusals
        stop.set()
        for t in (learner, good, bad):
            t.join(timeout=30)
        finished = not learner.is_alive()
        refused = newest("refused_actors")
        updates = newest("updates")
    assert results.get("polar") == 2, results  # refused: it stopped with the reason
    assert finished and results.get("learner") == 0, results  # and the learner ended cleanly
    assert refused >= 2, seen[-3:]  # the polar actor and the hostile batch's sender
    assert updates > at_refusal + 100, (at_refusal, updates)  # it trained on after them


def test_a_released_id_is_free_for_a_restart_at_once() -> None:
    terms = {"model": "reach", "obs_size": 20}
    gate = ActorGate(terms, silence_s=5.0)
    text = json.dumps(terms)
    assert gate.admit("actor0", "old", text, 20, 100.0)
    assert not gate.admit("actor0", "new", text, 20, 101.0)  # a twin while the old one runs
    gate2 = ActorGate(terms, silence_s=5.0)
    assert gate2.admit("actor0", "old", text, 20, 100.0)
    gate2.release("actor0")  # its liveliness token went: the process is gone
    assert gate2.admit("actor0", "old", text, 20, 100.5)  # a late batch of it: still taken
    assert gate2.admit("actor0", "new", text, 20, 101.0)  # and the restart is not a twin
    assert not gate2.admit("actor0", "twin", text, 20, 101.5)
