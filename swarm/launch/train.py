"""``swarm train``: a learner and K actors as separate processes on this machine.

The same roles run on separate machines with ``swarm agent learner|actor --connect ENDPOINT``.
The learner ends the run by itself (``--minutes``/``--steps``); an actor that dies or joins late
changes nothing but throughput.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TextIO

from swarm.launch.local import (
    Wrap,
    as_is,
    check_profile,
    child_env,
    join_router,
    run_buses,
    write_json,
)
from swarm.launch.restart import Restarter, RestartPolicy
from swarm.launch.roles import role_argv
from swarm.launch.supervisor import Exit, Supervisor
from swarm.learn.config import ActorSlot, TrainConfig
from swarm.messages import Status
from swarm.robot import RobotSpec


def plan_train(
    cfg: TrainConfig,
    listen: str,
    fleet: str = "default",
    robot: RobotSpec | None = None,
    secure: str = "",
) -> list[tuple[str, list[str]]]:
    """Process names and command lines of a training run, in start order.

    ``secure``: a profile directory (the run on TLS, each process with its certificate).
    """
    router, client = run_buses(listen, fleet, secure)
    spec = robot if robot is not None else RobotSpec()
    procs = [
        ("router/router", role_argv("router", router, {})),
        (f"learner/{cfg.run}", role_argv("learner", client, {"robot": spec, "train": cfg})),
    ]
    for i in range(cfg.actors):
        slot = ActorSlot(index=i)
        sections = {"robot": spec, "train": cfg, "slot": slot}
        procs.append((f"actor/{slot.id}", role_argv("actor", client, sections)))
    return procs


def progress_line(counters: dict[str, float], cfg: TrainConfig) -> str:
    """One line of figures that matter: steps, rates, epsilon-free success, validation."""

    def g(name: str, fmt: str) -> str:
        v = counters.get(name)
        return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, fmt)

    limit = f"/{cfg.minutes:g} min" if cfg.minutes else (f"/{cfg.steps}" if cfg.steps else "")
    val = (
        f"val success {g('val_success_rate', '.3f')} coll {g('val_collision_rate', '.3f')}"
        if cfg.model == "reach"
        else f"val keep error {g('val_keep_error_mean_m', '.4f')} m"
    )
    return (
        f"[{g('elapsed_s', '.0f')} s{limit}] env steps {g('env_steps', '.0f')} "
        f"({g('env_steps_per_s', '.0f')}/s)  updates {g('updates', '.0f')} "
        f"({g('updates_per_s', '.0f')}/s)  replay {g('replay', '.0f')}  actors' recent success "
        f"{g('actor_success', '.2f')}  {val}"
    )


def train_failure_summary(
    cfg: TrainConfig, exits: list[Exit], last: dict[str, float], out: Path
) -> dict[str, Any]:
    """``summary.json`` of a run whose learner did not write one: how each process ended, the
    learner's last reported counters, and whether a model or checkpoint was left."""
    learner = next((e for e in exits if e.name == f"learner/{cfg.run}"), None)
    rc = None if learner is None else learner.returncode
    log = out / "logs" / f"learner_{cfg.run}.log"
    model = out / "model.safetensors"
    return {
        "ok": False,
        "complete": False,
        "message": f"the learner ended with exit status {rc} without a summary; see {log}",
        "processes": {e.name: dataclasses.asdict(e) for e in exits},
        "last_status": last,
        "model": str(model) if model.exists() else None,
        "checkpoint": str(out / "checkpoint.pt") if (out / "checkpoint.pt").exists() else None,
    }


def run_train(
    cfg: TrainConfig,
    robot: RobotSpec | None = None,
    listen: str = "tcp/127.0.0.1:7448",
    stop: threading.Event | None = None,
    console: TextIO | None = None,
    wrap: Wrap | None = None,
    restart: str = "no",
    on_tick: Callable[[float, Supervisor], None] | None = None,
    secure: str = "",
) -> int:
    """Run a whole training; return 0 when the learner finished and exported a model.

    ``secure``: a profile directory (``swarm secure init``): every process on mutual TLS with
    its own certificate; a profile without the run's certificates is refused before anything
    starts (ConfigError).

    ``wrap``: how each process is started (:data:`~swarm.launch.local.Wrap`; default as is).
    ``restart``: ``on-failure`` restarts a dead actor, and a dead learner from its last
    checkpoint (``--resume``), with :class:`~swarm.launch.restart.Restarter`'s backoff; ``no``:
    a dead learner ends the training. ``on_tick(seconds since start, supervisor)`` is called
    about every 0.2 s (``swarm chaos``'s faults).
    """
    restarter = Restarter(RestartPolicy(restart))
    wrap = wrap if wrap is not None else as_is
    stop = stop if stop is not None else threading.Event()
    console = console if console is not None else sys.stderr
    procs = plan_train(cfg, listen, robot=robot, secure=secure)
    if secure:  # a profile without a process's certificate: refused before anything
        check_profile(secure, "default", [name for name, _ in procs])
    out = Path(cfg.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    sup = Supervisor(out / "logs")
    started = time.time()
    env = child_env()
    sup.start(procs[0][0], wrap(*procs[0]), env=env)
    bus = join_router(run_buses(listen, "default", secure)[1], sup, stop)
    if bus is None:
        sup.stop()
        print(f"swarm train: error: router did not start: see {out / 'logs'}", file=console)
        return 1
    learner_name = procs[1][0]
    result = 1
    with bus:
        statuses = bus.subscribe(bus.keys.status("learner", cfg.run), Status, capacity=16)
        for name, argv in procs[1:]:
            sup.start(name, wrap(name, argv), env=env)
        write_json(out / "processes.json", sup.pids)
        tty = console.isatty()
        last: dict[str, float] = {}
        next_line = time.monotonic() + 2.0
        t0 = time.monotonic()
        while not stop.is_set():
            time.sleep(0.2)
            now = time.monotonic()
            if on_tick is not None:
                on_tick(now - t0, sup)
            for _, st in statuses.drain():
                last = dict(st.counters)
            for name in restarter.due(now):
                resume = name == learner_name and (out / "checkpoint.pt").exists()
                pid = sup.restart(name, extra=("--resume", "true") if resume else ())
                restarter.started(name, now)
                write_json(out / "processes.json", sup.pids)
                how = " from its checkpoint" if resume else ""
                print(f"\nswarm train: restarted {name}{how} (pid {pid})", file=console)
            for name, rc in sup.dead():
                at = restarter.died(name, rc, now)
                if at is not None:
                    print(
                        f"\nswarm train: {name} died (exit {rc}); restarting in {at - now:.1f} s",
                        file=console,
                    )
                    continue
                if name == learner_name:
                    result = 0 if rc == 0 else 1
                    if rc != 0:
                        log = out / "logs" / f"learner_{cfg.run}.log"
                        print(
                            f"\nswarm train: error: the learner died (exit {rc}); see {log}",
                            file=console,
                        )
                    stop.set()
                else:
                    print(f"\nswarm train: {name} died (exit {rc}); training goes on", file=console)
            if time.monotonic() >= next_line and last:
                next_line += 1.0 if tty else 10.0
                line = progress_line(last, cfg)
                console.write(("\r\x1b[K" + line) if tty else line + "\n")
                console.flush()
        exits = sup.stop([n for n, _ in reversed(procs[1:])])
    sup.stop([procs[0][0]])
    learner_exit = next(e for e in exits if e.name == learner_name)
    if learner_exit.unexpected is False and learner_exit.returncode == 0:
        result = 0  # stopped by Ctrl-C: the learner still exported and checkpointed
    summary = out / "summary.json"
    if not summary.exists() or summary.stat().st_mtime < started:
        # The learner did not write it (it died): the supervisor's account, whatever happened.
        write_json(summary, train_failure_summary(cfg, exits, last, out))
    restarted = {e.name: e.restarts for e in exits if e.restarts}
    if restarted:
        data = json.loads(summary.read_text())
        write_json(summary, data | {"restarts": restarted})
    model = out / "model.safetensors"
    print(
        f"\nswarm train: {'model ' + str(model) if model.exists() else 'no model yet'}; "
        f"summary in {out / 'summary.json'}",
        file=console,
    )
    return result
