"""``swarm up``: a whole formation run on this machine, every role its own process.

Start order: the router; then, once this supervisor's own session has joined it, the simulator,
the tracker, the leader and the followers together. The run's clock starts when every process's
liveliness token is up. Stop order: every robot-side process together (SIGINT, then SIGTERM, then
SIGKILL with deadlines), then the router. Reports go to ``out``.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from swarm import formations, trajectory
from swarm.bus import Bus, BusError
from swarm.camera.model import CameraModel
from swarm.config import (
    ArenaConfig,
    BusConfig,
    ConfigError,
    DetectorConfig,
    FollowerConfig,
    IdentifyConfig,
    LeaderConfig,
    RenderConfig,
    RobotFilterConfig,
    SimConfig,
    SortConfig,
    TrackerConfig,
    opt,
    parse_obstacles,
    to_argv,
    to_dict,
)
from swarm.launch.monitor import RunMonitor
from swarm.launch.supervisor import Exit, Supervisor
from swarm.metrics import Recording, formation_metrics, latency_summary, sum_counter
from swarm.tracking.calibrate import calibrate_synthetic

CAMERA_ID = "cam0"
"""Id of the simulated overhead camera in a ``swarm up --camera synthetic`` run."""

ROLES = ("router", "simulator", "tracker", "leader", "follower")


@dataclass(frozen=True)
class UpConfig:
    """A whole simulated formation run."""

    followers: int = opt(3, "number of followers (ids f1..fN)")
    formation: str = opt("triangle", "triangle, line, column, wedge, grid, or a JSON/YAML file")
    spacing: float = opt(0.3, "spacing of built-in formations [m]")
    trajectory: str = opt("circle", "leader path: circle, square, or a CSV file with header x,y")
    policy: str = opt("dqn", "follower policy: dqn (the models in models/) or baseline")
    camera: str = opt(
        "truth",
        "positions from: truth (simulator ground truth plus modelled errors) or synthetic "
        "(the simulator renders the overhead camera and the tracker runs the camera pipeline)",
    )
    duration: float = opt(30.0, "run time after every process is up [s]")
    seed: int = opt(0, "seed of start positions and sensing noise")
    out: str = opt("", "report directory (default: runs/up-<time>)")
    listen: str = opt("tcp/127.0.0.1:7447", "endpoint of the embedded Zenoh router")
    fleet: str = opt("default", "fleet name: all keys live under swarm/<fleet>/")
    quiet: bool = opt(False, "no live table")
    start_timeout: float = opt(0.0, "wait this long for every process [s]; 0: 20 s + 0.5 s each")
    reach_tolerance: float = opt(0.05, "a follower has reached its target within this [m]")
    arena: ArenaConfig = field(default_factory=ArenaConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    leader: LeaderConfig = field(default_factory=LeaderConfig)
    follower: FollowerConfig = field(default_factory=FollowerConfig)
    """Template for every follower: id, offset, follow and policy are set per follower."""
    camera_model: CameraModel = field(default_factory=CameraModel)
    render: RenderConfig = field(default_factory=RenderConfig)
    detect: DetectorConfig = field(default_factory=DetectorConfig)
    sort: SortConfig = field(default_factory=SortConfig)
    kf: RobotFilterConfig = field(default_factory=RobotFilterConfig)
    identify: IdentifyConfig = field(default_factory=IdentifyConfig)

    def __post_init__(self) -> None:
        if not 1 <= self.followers <= 200:
            raise ConfigError(f"--followers must be in 1..200, got {self.followers}")
        if not self.duration > 0:
            raise ConfigError(f"--duration must be positive, got {self.duration}")
        if self.camera not in ("truth", "synthetic"):
            raise ConfigError(f"--camera must be truth or synthetic, got {self.camera!r}")
        if not self.listen.startswith(("tcp/", "udp/", "quic/", "tls/", "unixsock-stream/")):
            raise ConfigError(
                f"--listen must be a Zenoh endpoint like tcp/127.0.0.1:7447: {self.listen!r}"
            )


@dataclass(frozen=True)
class ProcessPlan:
    """One process to start: its ``"<role>/<id>"`` name and command line."""

    name: str
    argv: tuple[str, ...]


@dataclass(frozen=True)
class UpResult:
    """What a run produced."""

    exit_code: int
    out: Path
    metrics: dict[str, Any]
    message: str


def connect_endpoint(listen: str) -> str:
    """The endpoint a local process dials to reach a router listening on ``listen``."""
    return listen.replace("0.0.0.0", "127.0.0.1").replace("[::]", "[::1]")


ARENA_MARGIN_M = 0.1
"""Targets of a fitted path stay this far from the walls [m]."""


def fit_leader(cfg: UpConfig, form: formations.Formation) -> LeaderConfig:
    """The leader's config with a circle/square path that keeps every target in the arena.

    Only what the user left at its default is changed: the centre is placed so that the box of
    all target points is centred in the arena, and the size shrinks (never grows) to fit. The
    formation box spans the offsets of followers of the leader, and of chained followers added
    to their references' offsets. A CSV path is the user's own and is never changed.
    """
    leader = cfg.leader
    if cfg.trajectory not in ("circle", "square"):
        return leader
    offsets = formations.nominal_offsets(form).values()
    xs = [0.0, *(p[0] for p in offsets)]
    ys = [0.0, *(p[1] for p in offsets)]
    defaults = LeaderConfig()
    width, height = cfg.arena.arena_width, cfg.arena.arena_height
    size = leader.size
    if leader.size == defaults.size:
        room_x = (width - 2 * ARENA_MARGIN_M - (max(xs) - min(xs))) / 2
        room_y = (height - 2 * ARENA_MARGIN_M - (max(ys) - min(ys))) / 2
        size = min(leader.size, room_x, room_y)
        if size < 0.15:
            raise ConfigError(
                f"--formation {cfg.formation} with {cfg.followers} followers at --spacing "
                f"{cfg.spacing} does not fit the {width} x {height} m arena around a leader "
                "path; use a smaller --spacing or another formation"
            )
    center = leader.center
    if leader.center == defaults.center:
        center = (width / 2 - (max(xs) + min(xs)) / 2, height / 2 - (max(ys) + min(ys)) / 2)
    return dataclasses.replace(leader, size=size, center=center)


def plan(
    cfg: UpConfig, calibration: str = "calibration.json"
) -> tuple[formations.Formation, list[ProcessPlan]]:
    """The formation and every process of a run, in start order (pure).

    ``calibration``: the camera calibration file the tracker loads with ``--camera synthetic``
    (unless ``cfg.tracker.calibration`` names one).
    """
    form = formations.resolve(cfg.formation, cfg.followers, cfg.spacing, cfg.leader.id)
    cfg = dataclasses.replace(cfg, leader=fit_leader(cfg, form))
    path = trajectory.make(
        cfg.trajectory, cfg.leader.size, (cfg.leader.center[0], cfg.leader.center[1])
    )
    start, _ = path.reference(0.0, cfg.leader.speed)
    robots = (cfg.leader.id, *form.ids)
    router = BusConfig(mode="router", listen=(cfg.listen,), fleet=cfg.fleet)
    client = BusConfig(mode="client", connect=(connect_endpoint(cfg.listen),), fleet=cfg.fleet)
    sim = dataclasses.replace(
        cfg.sim,
        robots=robots,
        leader=cfg.leader.id,
        leader_start=(float(start[0]), float(start[1])),
        seed=cfg.seed,
        camera=CAMERA_ID if cfg.camera == "synthetic" else "",
    )
    tracker = dataclasses.replace(cfg.tracker, leader=cfg.leader.id, seed=cfg.seed)
    if cfg.camera == "synthetic":
        tracker = dataclasses.replace(
            tracker,
            camera="synthetic",
            cam=CAMERA_ID,
            robots=robots,
            calibration=tracker.calibration or calibration,
        )
    camera_argv = (*to_argv(camera_model(cfg), "camera-"), *to_argv(render_config(cfg), "render-"))
    pipeline_argv = (
        *to_argv(cfg.detect, "detect-"),
        *to_argv(cfg.sort, "sort-"),
        *to_argv(cfg.kf, "kf-"),
        *to_argv(cfg.identify, "identify-"),
    )
    leader = dataclasses.replace(cfg.leader, trajectory=cfg.trajectory)
    agent = [sys.executable, "-m", "swarm", "agent"]
    procs = [
        ProcessPlan("router/router", (*agent, "router", *to_argv(router))),
        ProcessPlan(
            "simulator/sim",
            (
                *agent,
                "simulator",
                *to_argv(client),
                *to_argv(cfg.arena),
                *to_argv(sim),
                *camera_argv,
            ),
        ),
        ProcessPlan(
            "tracker/tracker",
            (
                *agent,
                "tracker",
                *to_argv(client),
                *to_argv(cfg.arena),
                *to_argv(tracker),
                *pipeline_argv,
            ),
        ),
        ProcessPlan(f"leader/{leader.id}", (*agent, "leader", *to_argv(client), *to_argv(leader))),
    ]
    for fid, ref, off in zip(form.ids, form.follow, form.offsets, strict=True):
        fcfg = dataclasses.replace(
            cfg.follower,
            id=fid,
            follow=ref,
            offset=(float(off[0]), float(off[1])),
            policy=cfg.policy,
        )
        procs.append(
            ProcessPlan(f"follower/{fid}", (*agent, "follower", *to_argv(client), *to_argv(fcfg)))
        )
    return form, procs


def camera_model(cfg: UpConfig) -> CameraModel:
    """The simulated camera, centred on the arena unless its centre was set."""
    model = cfg.camera_model
    if model.center == CameraModel().center:
        arena = cfg.arena
        model = dataclasses.replace(model, center=(arena.arena_width / 2, arena.arena_height / 2))
    return model


def render_config(cfg: UpConfig) -> RenderConfig:
    """The renderer's settings, seeded by the run's seed unless its seed was set."""
    if cfg.render.seed == RenderConfig().seed:
        return dataclasses.replace(cfg.render, seed=cfg.seed)
    return cfg.render


def child_env() -> dict[str, str]:
    """Environment of every child: unbuffered output, one BLAS thread per process."""
    env = dict(os.environ)
    env.update(
        PYTHONUNBUFFERED="1", OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1"
    )
    return env


def run_up(
    cfg: UpConfig, stop: threading.Event | None = None, console: TextIO | None = None
) -> UpResult:
    """Run a formation; stop at ``cfg.duration`` or when ``stop`` is set; write the reports."""
    stop = stop if stop is not None else threading.Event()
    console = console if console is not None else sys.stderr
    out = Path(cfg.out) if cfg.out else Path("runs") / time.strftime("up-%Y%m%d-%H%M%S")
    out.mkdir(parents=True, exist_ok=True)
    calibration = out / "calibration.json"
    if cfg.camera == "synthetic" and not cfg.tracker.calibration:
        calibrate_synthetic(camera_model(cfg), render_config(cfg), cfg.detect, cfg.arena).save(
            calibration
        )
    form, procs = plan(cfg, str(calibration))
    cfg = dataclasses.replace(cfg, leader=fit_leader(cfg, form))  # as run, for the report
    sup = Supervisor(out / "logs")
    env = child_env()
    router, others = procs[0], procs[1:]
    sup.start(router.name, router.argv, env)
    monitor_cfg = BusConfig(mode="client", connect=(connect_endpoint(cfg.listen),), fleet=cfg.fleet)
    bus = join_router(monitor_cfg, sup, stop)
    if bus is None:
        exits = sup.stop()
        return _fail(
            out, exits, "router did not start: see " + str(out / "logs" / "router_router.log")
        )
    message = ""
    exit_code = 0
    with bus:
        monitor = RunMonitor(bus, form, cfg.leader.id)
        for p in others:
            sup.start(p.name, p.argv, env)
        names = {p.name for p in procs}
        timeout = cfg.start_timeout or 20.0 + 0.5 * cfg.followers
        deadline = time.monotonic() + timeout
        while not stop.is_set():
            monitor.poll()
            dead = sup.dead()
            if dead:
                message = _died(dead, out)
                break
            if names <= monitor.alive:
                break
            if time.monotonic() > deadline:
                missing = ", ".join(sorted(names - monitor.alive))
                message = f"not every process came up within {timeout:.0f} s: {missing}"
                break
            time.sleep(0.05)
        write_json(out / "processes.json", sup.pids)
        t_start = monitor.sim_time
        cpu_start, wall_start = sup.cpu_seconds(), time.monotonic()
        if not message and not stop.is_set():
            message = _run(cfg, monitor, sup, stop, console, out)
        cpu = _cpu_cores(cpu_start, sup.cpu_seconds(), time.monotonic() - wall_start)
        robots_side = [p.name for p in reversed(others)]
        exits = sup.stop(robots_side)
        settle = time.monotonic() + 0.5
        while time.monotonic() < settle:
            monitor.poll()
            time.sleep(0.05)
        metrics = _metrics(cfg, monitor, form, t_start)
        metrics["cpu_cores"] = cpu
    exits += sup.stop([router.name])
    bad = [e for e in exits if e.unexpected or e.returncode != 0]
    if message or bad:
        exit_code = 1
        if not message:
            message = "; ".join(f"{e.name} exited with status {e.returncode}" for e in bad)
    metrics["processes"] = {e.name: dataclasses.asdict(e) for e in exits}
    metrics["ok"] = exit_code == 0
    metrics["message"] = message
    metrics["config"] = _config_dict(cfg)
    write_json(out / "metrics.json", metrics)
    rec = Recording.from_rows(monitor.rows, (cfg.leader.id, *form.ids))
    rec.save(out / "truth.npz")
    write_json(out / "formation.json", formations.to_dict(form))
    _plot(rec, form, cfg, out / "run.png")
    return UpResult(exit_code, out, metrics, message)


def join_router(cfg: BusConfig, sup: Supervisor, stop: threading.Event) -> Bus | None:
    """Open the supervisor's session once the router accepts connections (10 s at most)."""
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline and not stop.is_set():
        if sup.dead():
            return None
        bus = Bus(cfg, "supervisor", "up")
        try:
            bus.open()
            return bus
        except BusError:
            time.sleep(0.2)
    return None


def _run(
    cfg: UpConfig,
    monitor: RunMonitor,
    sup: Supervisor,
    stop: threading.Event,
    console: TextIO,
    out: Path,
) -> str:
    """The supervised run itself; returns an error message, or '' if it ended normally."""
    end = time.monotonic() + cfg.duration
    next_table = time.monotonic() + 1.0
    tty = console.isatty()
    deaths: list[str] = []
    while not stop.is_set() and time.monotonic() < end:
        time.sleep(0.1)
        monitor.poll()
        for name, rc in sup.dead():
            # A dead process never takes the others down: report it, run on, fail at the end.
            deaths.append(_died([(name, rc)], out))
            console.write(f"swarm up: {deaths[-1]}\n")
            console.flush()
        if not cfg.quiet and time.monotonic() >= next_table:
            next_table += 1.0 if tty else 5.0
            left = max(0.0, end - time.monotonic())
            head = f"swarm up: {cfg.followers} followers, {left:5.1f} s left"
            text = f"{head}\n{monitor.table()}\n"
            console.write(("\x1b[H\x1b[2J" + text) if tty else text)
            console.flush()
    return "; ".join(deaths)


def _cpu_cores(
    before: dict[str, float], after: dict[str, float], elapsed: float
) -> dict[str, float]:
    """CPU use of each process over the run [cores: CPU seconds per second]."""
    if elapsed <= 0:
        return {}
    return {k: (after[k] - before[k]) / elapsed for k in after if k in before}


def _died(dead: list[tuple[str, int]], out: Path) -> str:
    return "; ".join(
        f"process {name} died (exit {rc}); see {out / 'logs' / (name.replace('/', '_') + '.log')}"
        for name, rc in dead
    )


def _metrics(
    cfg: UpConfig, monitor: RunMonitor, form: formations.Formation, t_start: float
) -> dict[str, Any]:
    rec = Recording.from_rows(monitor.rows, (cfg.leader.id, *form.ids))
    m = formation_metrics(rec, form, t_start, cfg.reach_tolerance)
    counters = monitor.counters()
    sim = counters.get("simulator/sim", {})
    control = ("follower", "leader")
    m.update(
        collisions=int(sim.get("collisions", 0)) if sim else None,
        wall_contacts=int(sim.get("wall_contacts", 0)) if sim else None,
        ticks=sum_counter(counters, "ticks", ("follower",)),
        missed_ticks=sum_counter(counters, "missed_ticks", ("follower",)),
        leader_ticks=sum_counter(counters, "ticks", ("leader",)),
        leader_missed_ticks=sum_counter(counters, "missed_ticks", ("leader",)),
        latency_ms=latency_summary(monitor.latencies("follower")),
        leader_latency_ms=latency_summary(monitor.latencies("leader")),
        dropped_messages=sum_counter(counters, "dropped"),
        dropped_by_process={k: int(v.get("dropped", 0)) for k, v in counters.items()},
        tracker=counters.get("tracker/tracker", {}),
        control_processes=sorted(k for k in counters if k.split("/", 1)[0] in control),
        duration_s=cfg.duration,
        sim_time_s=monitor.sim_time - t_start,
    )
    return m


def _config_dict(cfg: UpConfig) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        out[f.name] = to_dict(value) if dataclasses.is_dataclass(value) else value
    return out


def _plot(rec: Recording, form: formations.Formation, cfg: UpConfig, path: Path) -> None:
    from swarm.plot import plot_run

    if len(rec.times):
        plot_run(
            rec,
            form,
            path,
            (cfg.arena.arena_width, cfg.arena.arena_height),
            tuple(parse_obstacles(cfg.arena.obstacles)),
            title=f"{cfg.followers} followers, {cfg.formation}, {cfg.trajectory}",
        )


def _fail(out: Path, exits: list[Exit], message: str) -> UpResult:
    metrics = {
        "ok": False,
        "message": message,
        "processes": {e.name: dataclasses.asdict(e) for e in exits},
    }
    write_json(out / "metrics.json", metrics)
    return UpResult(1, out, metrics, message)


def write_json(path: Path, data: Any) -> None:
    """Write JSON atomically (a reader never sees half a file)."""
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")
    tmp.replace(path)
