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
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any, TextIO

from swarm.bus import Bus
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
from swarm.learn.checkpoint import checkpoint_file
from swarm.learn.config import ActorSlot, TrainConfig
from swarm.messages import Status
from swarm.robot import RobotSpec


def train_roles(
    cfg: TrainConfig, robot: RobotSpec | None = None
) -> list[tuple[str, str, dict[str, Any]]]:
    """The learner and the actors of a training run: ``(process name, role, config sections)``,
    in start order (pure). Every launcher builds its processes from this list."""
    spec = robot if robot is not None else RobotSpec()
    roles: list[tuple[str, str, dict[str, Any]]] = [
        (f"learner/{cfg.run}", "learner", {"robot": spec, "train": cfg})
    ]
    for i in range(cfg.actors):
        slot = ActorSlot(index=i)
        roles.append((f"actor/{slot.id}", "actor", {"robot": spec, "train": cfg, "slot": slot}))
    return roles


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
    procs = [("router/router", role_argv("router", router, {}))]
    procs += [(name, role_argv(role, client, sec)) for name, role, sec in train_roles(cfg, robot)]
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
        "checkpoint": str(ckpt) if (ckpt := checkpoint_file(out)) is not None else None,
    }


class TrainProgress:
    """The learner's last counters, and the progress line on the console: every 1 s on a
    terminal (rewritten in place), every 10 s otherwise."""

    def __init__(self, cfg: TrainConfig, console: TextIO) -> None:
        self.cfg = cfg
        self.console = console
        self.last: dict[str, float] = {}
        """The learner's last reported counters."""
        self._tty = console.isatty()
        self._next = time.monotonic() + 2.0

    def feed(self, statuses: Iterable[tuple[str, Status]]) -> None:
        """Take the learner's status messages received since the last call."""
        for _, st in statuses:
            self.last = dict(st.counters)

    def tick(self, now: float) -> None:
        """Print the progress line if it is due (``now``: monotonic time [s])."""
        if now >= self._next and self.last:
            self._next += 1.0 if self._tty else 10.0
            line = progress_line(self.last, self.cfg)
            self.console.write(("\r\x1b[K" + line) if self._tty else line + "\n")
            self.console.flush()


def open_router(
    sup: Supervisor,
    argv: Sequence[str],
    listen: str,
    stop: threading.Event,
    secure: str = "",
    env: dict[str, str] | None = None,
) -> Bus | None:
    """Start the run's router (process ``router/router``, command line ``argv``) under ``sup``
    and open the launcher's own session on it; None when it did not come up (10 s at most)."""
    sup.start("router/router", argv, env=env)
    return join_router(run_buses(listen, "default", secure)[1], sup, stop)


def finish_train(
    cfg: TrainConfig,
    exits: list[Exit],
    last: dict[str, float],
    started: float,
    console: TextIO,
) -> None:
    """End a run's report: ``summary.json`` from the launcher's account when the learner wrote
    none after ``started`` (wall-clock time [s]), the restarts of each process added to it, and
    the closing line on ``console``."""
    out = Path(cfg.out_dir)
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


def learner_ended(cfg: TrainConfig, out: Path, ok: bool, why: str, console: TextIO) -> int:
    """The run's exit status once the learner's process ended (0 when ``ok``); otherwise one
    error line with ``why`` (e.g. `` (exit 1)``) and the learner's log."""
    if ok:
        return 0
    log = out / "logs" / f"learner_{cfg.run}.log"
    print(f"\nswarm train: error: the learner died{why}; see {log}", file=console)
    return 1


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
    bus = open_router(sup, wrap(*procs[0]), listen, stop, secure, env)
    if bus is None:
        sup.stop()
        print(f"swarm train: error: router did not start: see {out / 'logs'}", file=console)
        return 1
    learner_name = procs[1][0]
    result = 1
    progress = TrainProgress(cfg, console)
    with bus:
        statuses = bus.subscribe(bus.keys.status("learner", cfg.run), Status, capacity=16)
        for name, argv in procs[1:]:
            sup.start(name, wrap(name, argv), env=env)
        write_json(out / "processes.json", sup.pids)
        t0 = time.monotonic()
        while not stop.is_set():
            time.sleep(0.2)
            now = time.monotonic()
            if on_tick is not None:
                on_tick(now - t0, sup)
            progress.feed(statuses.drain())
            for name in restarter.due(now):
                resume = name == learner_name and checkpoint_file(out) is not None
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
                    result = learner_ended(cfg, out, rc == 0, f" (exit {rc})", console)
                    stop.set()
                else:
                    print(f"\nswarm train: {name} died (exit {rc}); training goes on", file=console)
            progress.tick(time.monotonic())
        exits = sup.stop([n for n, _ in reversed(procs[1:])])
    sup.stop([procs[0][0]])
    learner_exit = next(e for e in exits if e.name == learner_name)
    if learner_exit.unexpected is False and learner_exit.returncode == 0:
        result = 0  # stopped by Ctrl-C: the learner still exported and checkpointed
    finish_train(cfg, exits, progress.last, started, console)
    return result
