"""``swarm chaos``: inject one fault per formation run and measure how the fleet survives it.

Each fault runs its own ``swarm up`` (the same plan, ``--restart on-failure``) and strikes
``at`` seconds after every process is up:

- ``kill:<role>``: SIGKILL of one process of the role (``follower`` is f1); the supervisor
  restarts it with its backoff, so the outage is the backoff plus the process's start-up;
- ``stop:<role>``: SIGSTOP, then SIGCONT ``outage`` seconds later (a frozen process);
- ``future:sense``: 0.3 s of well-formed ``sense/f1`` messages stamped a day ahead (half with
  the header's send time ahead too);
- ``oversize:cmd``: :data:`OVERSIZE_COUNT` payloads of 50 MB on ``cmd/f1`` (memory of the
  router and the simulator is read before and after);
- ``cut:<host>`` (with ``--hosts PLAN``, a ``swarm hosts`` plan whose hosts are network
  namespaces): the host's link (``eth0`` in its namespace) is set down, and up again
  ``outage`` seconds later; every robot whose process runs there must stop;
- ``kill:actor``, ``kill:learner``: SIGKILL of actor0 or of the learner in a short
  ``swarm train`` (two actors, ``--restart on-failure``: the learner comes back from its last
  checkpoint), measured from the learner's and the actors' status messages;
- ``bad:experience``: in the same short training, ten schema-valid ``Experience`` batches of
  16-wide observations from an actor that is not in the run, half with foreign terms and half
  with terms that claim the run's configuration: the learner must refuse and count every one
  and train on.

Per fault, from ground truth (the simulator's, which no controller reads) and the run's report:
when the rest noticed (the process's liveliness token lost, or it went unresponsive), when every
affected robot was below :data:`STOPPED_MPS`, when the process was back and every affected robot
moved again, collisions, and what was lost. Times are seconds from the fault; simulator time
maps to wall time through the leader's truth messages (same host, or NTP).
"""

from __future__ import annotations

import dataclasses
import json
import math
import signal
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from swarm.bus import Bus
from swarm.config import BusConfig, ConfigError, opt
from swarm.launch.local import connect_endpoint, write_json
from swarm.launch.monitor import RunMonitor
from swarm.launch.supervisor import Supervisor, rss_mib
from swarm.launch.up import UpConfig, UpResult, run_up
from swarm.messages import Sense, encode, entry
from swarm.metrics import Recording

STOPPED_MPS = 0.005
"""A robot slower than this is stopped [m/s] (the issue's goal: within 0.6 s of a fault)."""

MOVING_MPS = 0.02
"""A robot faster than this is moving again (control restored) [m/s]."""

STOP_GOAL_S = 0.6
"""Goal: every affected robot stopped this soon after the fault [s]."""

RECOVERY_GOAL_S = 3.0
"""Goal: every affected robot moving again this soon after the process is back [s]."""

OVERSIZE_COUNT = 20
"""Payloads of 50 MB that ``oversize:cmd`` sends (1 GB in all)."""

ROLES = ("follower", "leader", "tracker", "simulator", "router")
KINDS = ("kill", "stop")
HARDWARE = ("kill:bridge", "stop:bridge", "kill:sphero-emulator")
"""Faults of the bridge and the emulated Spheros: only with ``robots: emulated`` in --config
(a bridge that dies leaves each robot to its own motion timeout)."""
HOSTILE = ("future:sense", "oversize:cmd")
TRAINING = ("kill:actor", "kill:learner", "bad:experience")
DEFAULT_FAULTS = (
    *(f"{k}:{r}" for r in ROLES for k in KINDS if (k, r) != ("stop", "router")),
    *HOSTILE,
    *TRAINING,
)
"""Every fault, in the order they run (a frozen router is a cut network: left to netns)."""


@dataclass(frozen=True)
class ChaosConfig:
    """The fault suite."""

    faults: tuple[str, ...] = opt(DEFAULT_FAULTS, "faults to inject, one run each")
    followers: int = opt(3, "followers of each run")
    at: float = opt(12.0, "inject the fault this long after every process is up [s]")
    outage: float = opt(5.0, "a stopped process is continued after this long [s]")
    after: float = opt(10.0, "run on this long after the fault's return [s]")
    seed: int = opt(0, "seed of each run (start positions)")
    out: str = opt("", "report directory (default: runs/chaos-<time>)")
    listen: str = opt("tcp/127.0.0.1:7447", "endpoint of each run's Zenoh router")
    hosts: str = opt(
        "",
        "a swarm hosts plan (run: up) that places each formation run's processes on hosts; "
        "cut:<host> needs one whose hosts are network namespaces",
    )

    def __post_init__(self) -> None:
        for f in self.faults:
            kind, _, role = f.partition(":")
            if kind == "cut":
                if not self.hosts:
                    raise ConfigError(f"--faults {f}: a link cut needs --hosts PLAN")
                continue
            if f not in HOSTILE + TRAINING + HARDWARE and (kind not in KINDS or role not in ROLES):
                raise ConfigError(
                    f"--faults: unknown fault {f!r}; known: {', '.join(DEFAULT_FAULTS)}"
                )
        for name in ("at", "outage", "after"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ConfigError(f"--{name} must be positive")
        if self.at < 8.0:
            raise ConfigError("--at must be >= 8 s (every follower must have reached first)")


def process_name(role: str) -> str:
    """The ``"<role>/<id>"`` a fault on ``role`` strikes in a ``swarm up`` run."""
    return {
        "follower": "follower/f1",
        "leader": "leader/leader",
        "tracker": "tracker/tracker",
        "simulator": "simulator/sim",
        "router": "router/router",
        "bridge": "bridge/bridge",
        "sphero-emulator": "sphero-emulator/emulator",
    }[role]


def affected_robots(fault: str, followers: int) -> list[str]:
    """The robots that must stop after ``fault``: the faulted robot, or every robot when the
    tracker or the router is lost (no sensing, no commands); none for the simulator (the world
    itself stops) and for hostile messages (nothing should stop)."""
    role = fault.partition(":")[2]
    if fault in HOSTILE + TRAINING or role == "simulator":
        return []
    if role == "follower":
        return ["f1"]
    if role == "leader":
        return ["leader"]
    return ["leader", *(f"f{i}" for i in range(1, followers + 1))]


def cut_robots(on_host: Sequence[str], followers: int) -> list[str]:
    """The robots that must stop when the host running ``on_host`` is cut off: every robot if
    the router or the tracker is there, else the leader and followers whose processes are."""
    names = set(on_host)
    if names & {"router/router", "tracker/tracker"}:
        return affected_robots("kill:router", followers)
    return [
        n.split("/", 1)[1] for n in sorted(names) if n.split("/", 1)[0] in ("leader", "follower")
    ]


@dataclass
class Injector:
    """The ``on_tick`` hook of one fault's run: strikes at ``at``, returns after ``outage``."""

    fault: str
    at: float
    outage: float
    bus_cfg: BusConfig
    fired_wall: float | None = None
    fired_elapsed: float | None = None
    returned_elapsed: float | None = None
    returned_wall: float | None = None
    rss_mib: dict[str, dict[str, float | None]] = field(default_factory=dict)
    sent: int = 0
    monitor: RunMonitor | None = None
    netns: str = ""
    """The namespace whose link ``cut:<host>`` sets down."""

    def __call__(self, elapsed: float, sup: Supervisor, monitor: RunMonitor) -> None:
        self.monitor = monitor
        kind, _, role = self.fault.partition(":")
        if self.fired_wall is None and elapsed >= self.at:
            self.fired_wall, self.fired_elapsed = time.time(), elapsed
            if kind == "kill":
                sup.signal(process_name(role), signal.SIGKILL)
            elif kind == "cut":
                _link(self.netns, "down")
            elif kind == "stop":
                sup.signal(process_name(role), signal.SIGSTOP)
            else:
                self._hostile(sup)
            return
        if self.fired_elapsed is None or self.returned_elapsed is not None:
            return
        if kind in ("stop", "cut") and elapsed >= self.fired_elapsed + self.outage:
            if kind == "cut":
                _link(self.netns, "up")
            else:
                sup.signal(process_name(role), signal.SIGCONT)
            self.returned_elapsed, self.returned_wall = elapsed, time.time()
        elif kind == "kill" and process_name(role) in sup.running():
            self.returned_elapsed, self.returned_wall = elapsed, time.time()
        elif self.fault in HOSTILE and elapsed >= self.fired_elapsed + 1.0:
            self.rss_mib["after"] = _rss_of(sup)
            self.returned_elapsed, self.returned_wall = elapsed, time.time()

    def _hostile(self, sup: Supervisor) -> None:
        self.rss_mib["before"] = _rss_of(sup)
        with Bus(self.bus_cfg, "chaos", "injector") as bus:
            if self.fault == "future:sense":
                key = bus.keys.sense("f1")
                end = time.monotonic() + 0.3
                while time.monotonic() < end:
                    now = time.time()
                    head = now + 86400.0 if self.sent % 2 else now
                    e = entry("leader", 0.0, 0.3, leader=True)
                    ahead = now + 86400.0
                    msg = Sense(seq=self.sent, t=head, robot="f1", stamp=ahead, entries=(e,))
                    bus.session.put(key, encode(msg))
                    self.sent += 1
                    time.sleep(0.01)
            else:
                key = bus.keys.cmd("f1")
                blob = b"\x00" * (50 << 20)
                for _ in range(OVERSIZE_COUNT):
                    bus.session.put(key, blob)
                    self.sent += 1
                del blob


def _link(netns: str, state: str) -> None:
    """Set the link of host namespace ``netns`` (its ``eth0``) ``up`` or ``down``."""
    import subprocess

    subprocess.run(
        ["ip", "netns", "exec", netns, "ip", "link", "set", "dev", "eth0", state],
        check=True,
        capture_output=True,
    )


def _rss_of(sup: Supervisor) -> dict[str, float | None]:
    """Resident memory [MiB] of the router and the simulator."""
    pids = sup.pids
    return {n: rss_mib(pids[n]) for n in ("router/router", "simulator/sim")}


def _speeds(rec: Recording, robot: str) -> tuple[np.ndarray, np.ndarray]:
    """(times [s], speeds [m/s]) of ``robot`` from ground-truth positions (finite differences)."""
    t, p = rec.track(robot)
    if len(t) < 2:
        return np.zeros(0), np.zeros(0)
    dt = np.diff(t)
    v = np.hypot(*np.diff(p, axis=0).T) / np.where(dt > 0, dt, np.inf)
    return t[1:], v


def stop_time(t: np.ndarray, v: np.ndarray, t_fault: float, t_until: float) -> float | None:
    """Seconds from ``t_fault`` until the speed ``v`` went below :data:`STOPPED_MPS` and stayed
    there up to ``t_until`` (simulator seconds); None if it never did."""
    window = (t > t_fault) & (t <= t_until)
    tw, vw = t[window], v[window]
    if len(tw) == 0:
        return None
    moving = np.nonzero(vw >= STOPPED_MPS)[0]
    if len(moving) == 0:
        return float(tw[0] - t_fault)
    last = moving[-1]
    if last + 1 >= len(tw):
        return None
    return float(tw[last + 1] - t_fault)


def moving_again(t: np.ndarray, v: np.ndarray, t_back: float) -> float | None:
    """Seconds from ``t_back`` until the speed first exceeded :data:`MOVING_MPS`."""
    later = np.nonzero((t > t_back) & (v > MOVING_MPS))[0]
    return None if len(later) == 0 else float(t[later[0]] - t_back)


def _moved(rec: Recording, robot: str, t0: float, t1: float) -> float | None:
    """Distance [m] between ``robot``'s last position at or before ``t0`` and its first at or
    after ``t1`` (what it moved while the monitor could not see it)."""
    t, p = rec.track(robot)
    before, after = np.nonzero(t <= t0)[0], np.nonzero(t >= t1)[0]
    if len(before) == 0 or len(after) == 0:
        return None
    return float(np.linalg.norm(p[after[0]] - p[before[-1]]))


def fault_row(
    fault: str,
    inj: Injector,
    result: UpResult,
    followers: int,
    on_host: Sequence[str] = (),
) -> dict[str, Any]:
    """One row of the report: what ``fault`` did, measured from the run ``result``.

    ``on_host``: for ``cut:<host>``, the processes that run on that host.
    """
    kind, _, role = fault.partition(":")
    m = result.metrics
    row: dict[str, Any] = {"fault": fault, "ok": False}
    mon = inj.monitor
    if inj.fired_wall is None or mon is None or inj.fired_elapsed is None:
        row["lost"] = [f"the fault was never injected: {m.get('message', '')}"]
        return row
    rec = Recording.load(result.out / "truth.npz")
    t_fault = mon.sim_time_at(inj.fired_wall)
    t_back = mon.sim_time_at(inj.returned_wall) if inj.returned_wall is not None else None
    end = float(rec.times[-1]) if len(rec.times) else 0.0
    names = list(on_host) if kind == "cut" else [process_name(role)] if role in ROLES else []
    # Noticed: a liveliness token lost, or the run's monitor found a process unresponsive.
    log = mon.liveliness_log
    lost = [w for w, n, up in log if n in names and not up and w >= inj.fired_wall]
    silent = [
        e["t_s"]
        for e in m.get("process_events", [])
        if e["process"] in names
        and e["event"] in ("silent", "died")
        and e["t_s"] >= inj.fired_elapsed
    ]
    cands = [w - inj.fired_wall for w in lost[:1]] + [s - inj.fired_elapsed for s in silent[:1]]
    noticed = min(cands) if cands else None
    robots = cut_robots(on_host, followers) if kind == "cut" else affected_robots(fault, followers)
    stops: dict[str, float | None] = {}
    moved: dict[str, float | None] = {}
    again: dict[str, float | None] = {}
    for robot in robots:
        t, v = _speeds(rec, robot)
        until = t_back if t_back is not None else end
        seen = t_fault is not None and bool(np.any((t > t_fault) & (t <= until)))
        if t_fault is not None and t_back is not None and not seen:
            # No ground truth reached the monitor meanwhile (it travels the router too).
            moved[robot] = _moved(rec, robot, t_fault, t_back)
        elif t_fault is not None:
            stops[robot] = stop_time(t, v, t_fault, until)
        if t_back is not None:
            again[robot] = moving_again(t, v, t_back)
    row.update(
        noticed_s=noticed,
        stop_s=stops,
        moved_during_outage_m=moved,
        back_after_s=(
            None if inj.returned_elapsed is None else inj.returned_elapsed - inj.fired_elapsed
        ),
        moving_again_s=again,
        collisions=m.get("collisions"),
        wall_contacts=m.get("wall_contacts"),
        restarts=m.get("restarts", {}),
        dropped_messages=m.get("dropped_messages"),
        rss_mib=inj.rss_mib,
        sent=inj.sent,
    )
    worst_stop = max((s for s in stops.values() if s is not None), default=None)
    never = sorted(r for r, s in stops.items() if s is None)
    lost_list: list[str] = []
    if never:
        lost_list.append(f"never stopped: {', '.join(never)}")
    stuck = sorted(r for r, a in again.items() if a is None)
    if stuck:
        lost_list.append(f"never moved again: {', '.join(stuck)}")
    if m.get("collisions"):
        lost_list.append(f"{m['collisions']} collision(s)")
    if m.get("wall_contacts"):
        lost_list.append(f"{m['wall_contacts']} wall contact(s)")
    dead = [n for n, e in m.get("processes", {}).items() if e.get("unexpected")]
    if dead:
        lost_list.append(f"dead at the end: {', '.join(sorted(dead))}")
    if role == "simulator" and kind == "kill":
        row["note"] = "the world's state: the restarted simulator respawns every robot"
    reach = m.get("reach_time_s") or {}
    unreached = sorted(f for f, t in reach.items() if t is None)
    if unreached:
        lost_list.append(f"never reached: {', '.join(unreached)}")
    if fault == "oversize:cmd":
        before, after = inj.rss_mib.get("before", {}), inj.rss_mib.get("after", {})
        for n in before:
            b, a = before.get(n), after.get(n)
            if b is not None and a is not None and a > b + 20.0:
                lost_list.append(f"{n} memory grew {a - b:.0f} MiB")
    slowest_back = max((a for a in again.values() if a is not None), default=None)
    row.update(
        worst_stop_s=worst_stop,
        worst_moving_again_s=slowest_back,
        lost=lost_list,
    )
    row["ok"] = (
        not lost_list
        and (worst_stop is None or worst_stop <= STOP_GOAL_S)
        and (slowest_back is None or slowest_back <= RECOVERY_GOAL_S)
    )
    row["run"] = str(result.out)
    return row


def run_chaos(
    cfg: ChaosConfig,
    up: UpConfig,
    stop: threading.Event | None = None,
    console: TextIO | None = None,
) -> tuple[int, list[dict[str, Any]], Path]:
    """Run every fault of ``cfg`` (one ``swarm up`` each, from ``up``); write ``chaos.json``
    and ``chaos.md`` into ``cfg.out``; return (exit code, rows, report directory)."""
    stop = stop if stop is not None else threading.Event()
    out = Path(cfg.out) if cfg.out else Path("runs") / time.strftime("chaos-%Y%m%d-%H%M%S")
    out.mkdir(parents=True, exist_ok=True)
    plan = _load_hosts(cfg) if cfg.hosts else None
    rows: list[dict[str, Any]] = []
    for fault in cfg.faults:
        if stop.is_set():
            break
        if fault in TRAINING:
            if console is not None:
                console.write(f"swarm chaos: {fault} ...\n")
                console.flush()
            row = training_fault(fault, cfg, out / fault.replace(":", "-"), stop)
            rows.append(row)
            if console is not None:
                console.write(f"swarm chaos: {summary_line(row)}\n")
                console.flush()
            continue
        duration = cfg.at + cfg.outage + cfg.after
        run_out = out / fault.replace(":", "-")
        overrides: dict[str, Any] = dict(
            duration=duration, restart="on-failure", strict=False, quiet=True, out=str(run_out)
        )
        wrap = None
        on_host: list[str] = []
        if plan is not None:
            from swarm.launch.hosts import placed_run, router_endpoint

            hplan = dataclasses.replace(
                plan, options=dataclasses.replace(plan.options, **overrides)
            )
            run_cfg, wrap, host_of = placed_run(hplan, run_out)
            listen = router_endpoint(hplan, host_of["router/router"])
            followers = run_cfg.followers
            inj_ns = ""
            if fault.startswith("cut:"):
                host = plan.hosts[fault.partition(":")[2]]
                inj_ns = host.target
                on_host = sorted(n for n, h in host_of.items() if h.name == host.name)
        else:
            run_cfg = dataclasses.replace(
                up, followers=cfg.followers, seed=cfg.seed, listen=cfg.listen, **overrides
            )
            listen, followers, inj_ns = cfg.listen, cfg.followers, ""
        bus_cfg = BusConfig(connect=(connect_endpoint(listen),), fleet=run_cfg.fleet)
        inj = Injector(fault, cfg.at, cfg.outage, bus_cfg, netns=inj_ns)
        if console is not None:
            console.write(f"swarm chaos: {fault} ...\n")
            console.flush()
        result = run_up(run_cfg, stop=stop, console=console, on_tick=inj, wrap=wrap)
        row = fault_row(fault, inj, result, followers, on_host)
        rows.append(row)
        if console is not None:
            console.write(f"swarm chaos: {summary_line(row)}\n")
            console.flush()
    write_json(out / "chaos.json", {"config": dataclasses.asdict(cfg), "faults": rows})
    (out / "chaos.md").write_text(markdown(rows, cfg))
    code = 0 if rows and all(r["ok"] for r in rows) and len(rows) == len(cfg.faults) else 1
    return code, rows, out


def _load_hosts(cfg: ChaosConfig) -> Any:
    """The ``--hosts`` plan, checked against the faults (one-line errors)."""
    from swarm.launch.hosts import load_plan

    plan = load_plan(cfg.hosts)
    if plan.run != "up":
        raise ConfigError(f"--hosts {cfg.hosts}: run must be up for swarm chaos")
    for f in cfg.faults:
        kind, _, name = f.partition(":")
        if f in TRAINING:
            raise ConfigError(f"--faults {f}: training faults run on this machine, not --hosts")
        if kind != "cut":
            continue
        host = plan.hosts.get(name)
        if host is None:
            raise ConfigError(f"--faults {f}: no host {name!r} in {cfg.hosts}")
        if host.via != "netns":
            raise ConfigError(f"--faults {f}: only a netns host's link can be cut here")
    return plan


def _s(x: float | None) -> str:
    return "-" if x is None else f"{x:.2f}"


def summary_line(row: dict[str, Any]) -> str:
    """One line per fault for the console."""
    return (
        f"{row['fault']}: {'ok' if row['ok'] else 'FAILED'}, noticed {_s(row.get('noticed_s'))} s,"
        f" stopped {_s(row.get('worst_stop_s'))} s, moving again"
        f" {_s(row.get('worst_moving_again_s'))} s after return, collisions"
        f" {row.get('collisions')}; lost: {'; '.join(row.get('lost', [])) or 'nothing'}"
    )


def markdown(rows: list[dict[str, Any]], cfg: ChaosConfig) -> str:
    """The report as a markdown table."""
    lines = [
        f"Faults at {cfg.at:g} s, {cfg.followers} followers, outage of a stopped process"
        f" {cfg.outage:g} s. Times in seconds from the fault (noticed, stopped, back) or from"
        " the return (recovered: every affected robot moving again; in training, the restarted"
        " process reporting progress, to within its 1 s status period).",
        "",
        "| fault | noticed | stopped (every affected robot) | back after | recovered |"
        " collisions | lost | ok |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        stops = r.get("stop_s") or {}
        moved = r.get("moved_during_outage_m") or {}
        if stops:
            n = len(stops)
            stop = f"{_s(r.get('worst_stop_s'))} ({n} robot{'s' if n > 1 else ''})"
        elif moved:
            worst = max((m for m in moved.values() if m is not None), default=None)
            stop = f"not visible; moved <= {_s(worst)} m"
        else:
            stop = "n/a"
        lost = "; ".join(r.get("lost", [])) or "nothing"
        lines.append(
            f"| {r['fault']} | {_s(r.get('noticed_s'))} | {stop} | {_s(r.get('back_after_s'))} |"
            f" {_s(r.get('worst_moving_again_s'))} | {r.get('collisions')} | {lost} |"
            f" {'yes' if r['ok'] else 'no'} |"
        )
    return "\n".join(lines) + "\n"


@dataclass
class _TrainWatch:
    """What a training fault's observer saw: status arrivals and liveliness changes."""

    statuses: list[tuple[float, str, dict[str, float]]] = field(default_factory=list)
    liveliness: list[tuple[float, str, bool]] = field(default_factory=list)


def training_fault(
    fault: str, cfg: ChaosConfig, out: Path, stop: threading.Event
) -> dict[str, Any]:
    """Run a short ``swarm train`` with ``fault`` (``kill:actor`` or ``kill:learner``) at
    ``cfg.at`` and measure it: noticed (the token lost), back (restarted), recovered (the
    restarted process reports progress again), and what was lost."""
    from swarm.keys import process_of
    from swarm.launch.train import run_train
    from swarm.learn.config import TrainConfig
    from swarm.messages import Status

    role = fault.partition(":")[2]
    train = TrainConfig(
        model="reach",
        actors=2,
        n_envs=32,
        learning_starts=2000,
        eval_every_s=3.0,
        eval_episodes=20,
        checkpoint_every_s=2.0,
        replay_capacity=20000,
        minutes=(cfg.at + cfg.after + 5.0) / 60.0,
        out=str(out),
    )
    target = f"learner/{train.run}" if role in ("learner", "experience") else "actor/actor0"
    watch = _TrainWatch()
    fired: dict[str, float] = {}
    done = threading.Event()

    def observe(bus_cfg: BusConfig) -> None:
        with Bus(bus_cfg, "chaos", "observer") as bus:
            sts = bus.subscribe(bus.keys.status(), Status, capacity=1024)
            alive = bus.watch_liveliness(bus.keys.alive())
            while not done.is_set():
                now = time.time()
                for key, up in alive.poll():
                    watch.liveliness.append((now, process_of(key), up))
                for key, st in sts.drain():
                    watch.statuses.append((now, process_of(key), dict(st.counters)))
                time.sleep(0.05)

    def on_tick(elapsed: float, sup: Supervisor) -> None:
        if "fault" not in fired and elapsed >= cfg.at:
            fired["fault"] = time.time()
            if role == "experience":
                _bad_experience(bus_cfg, train)
                fired["back"] = time.time()
                return
            sup.signal(target, signal.SIGKILL)
        elif "fault" in fired and "back" not in fired and target in sup.running():
            fired["back"] = time.time()

    listen = cfg.listen
    observer: threading.Thread | None = None
    bus_cfg = BusConfig(connect=(connect_endpoint(listen),))

    inner = threading.Event()  # run_train sets it when its learner ends; ours goes on

    def start_observer(elapsed: float, sup: Supervisor) -> None:
        nonlocal observer
        if stop.is_set():
            inner.set()
        if observer is None:  # the router is up once the first tick runs
            observer = threading.Thread(target=observe, args=(bus_cfg,), daemon=True)
            observer.start()
        on_tick(elapsed, sup)

    code = run_train(
        train, None, listen, inner, console=None, restart="on-failure", on_tick=start_observer
    )
    done.set()
    if observer is not None:
        observer.join(timeout=10.0)
    row: dict[str, Any] = {"fault": fault, "ok": False, "run": str(out), "exit_code": code}
    t_fault = fired.get("fault")
    if t_fault is None:
        row["lost"] = ["the fault was never injected"]
        return row
    t_back = fired.get("back")
    lost_at = [w for w, n, up in watch.liveliness if n == target and not up and w >= t_fault]
    back_at = [w for w, n, up in watch.liveliness if n == target and up and w >= t_fault]
    learner = f"learner/{train.run}"

    def updates_between(a: float, b: float) -> float | None:
        vals = [c["updates"] for w, n, c in watch.statuses if n == learner and a <= w <= b]
        return (max(vals) - min(vals)) if len(vals) >= 2 else None

    before = [c for w, n, c in watch.statuses if n == learner and w < t_fault]
    recovered = None
    lost: list[str] = []
    if t_back is not None:
        counter = "env_steps" if role == "actor" else "updates"
        later = [
            w for w, n, c in watch.statuses if n == target and w > t_back and c.get(counter, 0) > 0
        ]
        recovered = (later[0] - t_back) if later else None
        if role == "experience":
            recovered = 0.0 if later else None  # nothing went away
        if role == "learner" and before:
            resumed = [c["updates"] for w, n, c in watch.statuses if n == learner and w > t_back]
            if resumed:
                gap = before[-1]["updates"] - min(resumed)
                if gap > 0:
                    lost.append(f"{gap:.0f} updates since the last checkpoint")
        if role == "actor":
            during = updates_between(t_fault, t_back)
            row["learner_updates_during_outage"] = during
    else:
        lost.append(f"{target} never came back")
    if recovered is None and t_back is not None:
        lost.append(f"{target} never reported progress again")
    if role == "experience":
        refused = [c.get("refused_batches", 0) for w, n, c in watch.statuses if n == learner]
        row["refused_batches"] = max(refused) if refused else None
        if not refused or max(refused) < BAD_BATCHES:
            lost.append(f"refused {max(refused) if refused else 0} of {BAD_BATCHES} bad batches")
        after = updates_between(t_fault, math.inf)
        row["learner_updates_after"] = after
        if not after:
            lost.append("the learner stopped updating")
    summary_path = out / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    row.update(
        noticed_s=(lost_at[0] - t_fault) if lost_at and role != "experience" else None,
        back_after_s=None if t_back is None else t_back - t_fault,
        rejoined_s=(back_at[0] - t_back) if back_at and t_back is not None else None,
        worst_moving_again_s=recovered,
        collisions=None,
        restarts=summary.get("restarts", {}),
        lost=lost,
        model=(out / "model.safetensors").exists(),
    )
    if not row["model"]:
        lost.append("no model exported")
    row["ok"] = code == 0 and not lost and recovered is not None and recovered <= RECOVERY_GOAL_S
    return row


BAD_BATCHES = 10
"""Schema-valid but mismatched experience batches that ``bad:experience`` sends."""


def _bad_experience(bus_cfg: BusConfig, train: Any) -> None:
    """Publish :data:`BAD_BATCHES` batches of 16-wide observations as actor ``actor9``: half
    with foreign terms, half with the run's own terms at that width."""
    from swarm.learn.config import with_preset
    from swarm.learn.handshake import actor_terms
    from swarm.messages import Experience
    from swarm.robot import RobotSpec

    n, d = 8, 16
    rng = np.random.default_rng(0)
    arrays = {
        "obs": rng.normal(size=(n, d)),
        "action": rng.integers(0, 8, n),
        "reward": rng.normal(size=n),
        "next_obs": rng.normal(size=(n, d)),
        "discount": np.full(n, 0.99),
        "priority": np.ones(n),
    }
    claimed = json.dumps(actor_terms(with_preset(train), RobotSpec(), d), sort_keys=True)
    with Bus(bus_cfg, "chaos", "experience") as bus:
        key = bus.keys.experience(train.run, "actor9")
        for i in range(BAD_BATCHES):
            msg = Experience(
                seq=i,
                t=time.time(),
                **Experience.pack(arrays),
                params_version=-1,
                env_steps=n * (i + 1),
                episodes=0,
                epsilon=1.0,
                success_rate=0.0,
                instance=f"chaos{i % 2}",
                terms=claimed if i % 2 else json.dumps({"model": "keep"}),
                actor="actor9",
            )
            bus.session.put(key, encode(msg))
            time.sleep(0.05)
