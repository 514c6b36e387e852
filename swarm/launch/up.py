"""``swarm up``: a whole formation run on this machine, every role its own process.

Start order: the router; then, once this supervisor's own session has joined it, the simulator,
the tracker, the leader and the followers together. The run's clock starts when every process's
liveliness token is up. Stop order: every robot-side process together (SIGINT, then SIGTERM, then
SIGKILL with deadlines), then the router. Reports go to ``out``.
"""

from __future__ import annotations

import dataclasses
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from swarm import formations, trajectory
from swarm.bridge import inventory as inv
from swarm.bridge.config import BridgeConfig, EmulatorConfig, emulated_name, host_port
from swarm.camera.model import CameraModel
from swarm.config import (
    ArenaConfig,
    BusConfig,
    ConfigError,
    DetectorConfig,
    FollowerConfig,
    IdentifyConfig,
    LeaderConfig,
    RecordConfig,
    RenderConfig,
    RobotFilterConfig,
    RouterRecordConfig,
    SimConfig,
    SortConfig,
    TrackerConfig,
    opt,
    parse_obstacles,
    to_dict,
)
from swarm.launch.local import (
    Wrap,
    as_is,
    check_profile,
    child_env,
    join_router,
    run_buses,
    write_json,
)
from swarm.launch.monitor import RunMonitor
from swarm.launch.restart import Restarter, RestartPolicy
from swarm.launch.roles import role_argv
from swarm.launch.supervisor import Exit, Supervisor
from swarm.metrics import Recording, formation_metrics, latency_summary, sum_counter
from swarm.robot import RobotSpec
from swarm.sim.spawn import simulator_spawn

CAMERA_ID = "cam0"
"""Id of the simulated overhead camera in a ``swarm up --camera synthetic`` run."""

ROLES = ("router", "simulator", "tracker", "leader", "follower")

RECORD_IN = ("router", "process")
"""Where ``--record``/``--view`` run (``--record-in``)."""


SLOTS = ("assigned", "listed")
"""Values of ``swarm up --slots``."""


@dataclass(frozen=True)
class UpConfig:
    """A whole simulated formation run."""

    followers: int = opt(3, "number of followers (ids f1..fN)")
    formation: str = opt("triangle", "triangle, line, column, wedge, grid, or a JSON/YAML file")
    spacing: float = opt(0.3, "spacing of built-in formations [m]")
    slots: str = opt(
        "assigned",
        "which follower takes which slot of the formation: assigned (by their simulated starts, "
        "the smallest sum of squared distances to the slots' targets; with real robots, whose "
        "starts are not known beforehand: listed) or listed (follower i takes slot i)",
    )
    trajectory: str = opt("circle", "leader path: circle, square, or a CSV file with header x,y")
    policy: str = opt("dqn", "follower policy: dqn (the models in models/) or baseline")
    camera: str = opt(
        "truth",
        "positions from: truth (simulator ground truth plus modelled errors), synthetic "
        "(the simulator renders the overhead camera and the tracker runs the camera pipeline), "
        "or, with --robots INVENTORY, a camera DEVICE index or a video FILE",
    )
    robots: str = opt(
        "sim",
        "what carries the commands: sim (the simulator takes cmd/* itself), emulated "
        "(followers -> bridge -> emulated Spheros, spherov2's bytes -> simulator), or an "
        "inventory file (real Spheros through the bridge; no simulator; needs --camera DEVICE)",
    )
    emulator_serve: str = opt(
        "127.0.0.1:50004", "--robots emulated: HOST:PORT of the emulated Spheros' TCP server"
    )
    duration: float = opt(30.0, "run time after every process is up [s]")
    seed: int = opt(0, "seed of start positions and sensing noise")
    out: str = opt("", "report directory (default: runs/up-<time>)")
    listen: str = opt("tcp/127.0.0.1:7447", "endpoint of the embedded Zenoh router")
    secure: str = opt(
        "",
        "secure profile directory (swarm secure init): every process on mutual TLS with its own "
        "certificate, the router enforcing each one's access control; tcp/ --listen becomes tls/",
    )
    fleet: str = opt("default", "fleet name: all keys live under swarm/<fleet>/")
    quiet: bool = opt(False, "no live table")
    record: str = opt("", "write every message of the run into this MCAP file; empty: none")
    view: str = opt(
        "",
        "serve the run live to Foxglove on [HOST:]PORT (its WebSocket protocol); empty: none",
    )
    record_in: str = opt(
        "router",
        "where --record and --view run: router (a thread of the router's process, subscribed "
        "in its own session: no second send per message) or process (a recorder process of "
        "its own, which outlives the router)",
    )
    start_timeout: float = opt(0.0, "wait this long for every process [s]; 0: 20 s + 0.5 s each")
    reach_tolerance: float = opt(0.05, "a follower has reached its target within this [m]")
    strict: bool = opt(
        True,
        "a run with a collision, a wall contact, a follower that never reached its target or a "
        "simulator lost before the end fails (exit 1); false: report them, exit 0 (experiments)",
    )
    restart: str = opt(
        "no",
        "restart a process that dies: no, or on-failure (non-zero exit or a signal; backoff "
        "0.5 s doubling to 8 s, at most 5 restarts a minute), as systemd's Restart=",
    )
    arena: ArenaConfig = field(default_factory=ArenaConfig)
    robot: RobotSpec = field(default_factory=RobotSpec)
    """Every robot of the run (the simulator's, the tracker's, the leader's, the followers')."""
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
    bridge: BridgeConfig = field(default_factory=BridgeConfig)
    """The bridge (--robots emulated or an inventory)."""
    emulator: EmulatorConfig = field(default_factory=EmulatorConfig)
    """The emulated Spheros (--robots emulated)."""

    @property
    def real(self) -> bool:
        """Whether the run drives real robots from an inventory (no simulator)."""
        return self.robots not in ("sim", "emulated")

    def __post_init__(self) -> None:
        if not 1 <= self.followers <= 200:
            raise ConfigError(f"--followers must be in 1..200, got {self.followers}")
        if not self.duration > 0:
            raise ConfigError(f"--duration must be positive, got {self.duration}")
        if self.robots in ("sim", "emulated"):
            if self.camera not in ("truth", "synthetic"):
                raise ConfigError(f"--camera must be truth or synthetic, got {self.camera!r}")
        elif not self.robots.endswith((".yaml", ".yml", ".json")):
            raise ConfigError(
                f"--robots must be sim, emulated or an inventory file (.yaml), got {self.robots!r}"
            )
        elif self.camera in ("truth", "synthetic"):
            raise ConfigError(
                f"--camera {self.camera} needs a simulator: with --robots {self.robots} give a "
                "camera DEVICE index (such as 0) or a video FILE"
            )
        elif not self.tracker.calibration:
            raise ConfigError(
                "--tracker-calibration must name the camera's calibration file with real robots "
                "(make it with swarm calibrate --camera DEVICE)"
            )
        if host_port(self.emulator_serve) is None:
            raise ConfigError(f"--emulator-serve must be HOST:PORT, got {self.emulator_serve!r}")
        RestartPolicy(self.restart)  # validates --restart
        if self.slots not in SLOTS:
            raise ConfigError(f"--slots must be one of {', '.join(SLOTS)}, got {self.slots!r}")
        if self.record_in not in RECORD_IN:
            raise ConfigError(
                f"--record-in must be one of {', '.join(RECORD_IN)}, got {self.record_in!r}"
            )
        if not self.listen.startswith(("tcp/", "udp/", "quic/", "tls/", "unixsock-stream/")):
            raise ConfigError(
                f"--listen must be a Zenoh endpoint like tcp/127.0.0.1:7447: {self.listen!r}"
            )


UP_SECTIONS: tuple[tuple[str, type, str, tuple[str, ...]], ...] = (
    ("arena", ArenaConfig, "", ()),
    ("robot", RobotSpec, "robot-", ()),
    ("sim", SimConfig, "sim-", ("robots", "leader", "leader_start", "seed", "camera")),
    ("tracker", TrackerConfig, "tracker-", ("leader", "seed", "camera", "robots", "cam")),
    ("leader", LeaderConfig, "leader-", ("trajectory",)),
    ("follower", FollowerConfig, "follower-", ("id", "offset", "follow", "policy")),
    ("camera_model", CameraModel, "camera-", ()),
    ("render", RenderConfig, "render-", ()),
    ("detect", DetectorConfig, "detect-", ()),
    ("sort", SortConfig, "sort-", ()),
    ("kf", RobotFilterConfig, "kf-", ()),
    ("identify", IdentifyConfig, "identify-", ()),
    ("bridge", BridgeConfig, "bridge-", ("id", "inventory", "robots", "adapter", "report")),
    ("emulator", EmulatorConfig, "emulator-", ("id", "serve", "robots", "seed")),
)
"""The sections of :class:`UpConfig` (``--config`` file section, class, option prefix, fields
that ``swarm up`` sets itself per process and so does not offer as options)."""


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


ARENA_MARGIN_M = 0.1
"""Targets of a fitted path stay this far from the walls [m]."""


def fit_leader(cfg: UpConfig, form: formations.Formation) -> LeaderConfig:
    """The leader's config with a circle/square path that keeps every target in the arena.

    Only what the user did not set (None) is filled in: the centre is placed so that the box of
    all target points is centred in the arena, and the size is the largest up to
    :data:`~swarm.config.LEADER_SIZE_M` that fits. The
    formation box spans the offsets of followers of the leader, and of chained followers added
    to their references' offsets. A CSV path is the user's own and is never changed.
    """
    leader = cfg.leader
    if cfg.trajectory not in ("circle", "square"):
        return leader
    offsets = formations.nominal_offsets(form).values()
    xs = [0.0, *(p[0] for p in offsets)]
    ys = [0.0, *(p[1] for p in offsets)]
    width, height = cfg.arena.arena_width, cfg.arena.arena_height
    size = leader.size
    if size is None:
        room_x = (width - 2 * ARENA_MARGIN_M - (max(xs) - min(xs))) / 2
        room_y = (height - 2 * ARENA_MARGIN_M - (max(ys) - min(ys))) / 2
        size = min(leader.resolved_size, room_x, room_y)
        if size < 0.15:
            raise ConfigError(
                f"--formation {cfg.formation} with {cfg.followers} followers at --spacing "
                f"{cfg.spacing} does not fit the {width} x {height} m arena around a leader "
                "path; use a smaller --spacing or another formation"
            )
    center = leader.center
    if center is None:
        center = (width / 2 - (max(xs) + min(xs)) / 2, height / 2 - (max(ys) + min(ys)) / 2)
    return dataclasses.replace(leader, size=size, center=center)


def recording_process(cfg: UpConfig) -> str:
    """The process that writes ``cfg.record`` (the router, or the recorder), or ""."""
    if not cfg.record:
        return ""
    return "router/router" if cfg.record_in == "router" else "recorder/recorder"


def restart_options(cfg: UpConfig, name: str, parts: dict[str, int]) -> tuple[str, ...]:
    """The options added to process ``name``'s command line when it is restarted: the process
    that writes ``cfg.record`` writes its next part (counted in ``parts``) into a file of its
    own, so the file it wrote before it died stays intact; none for the others."""
    if name != recording_process(cfg):
        return ()
    parts[name] = parts.get(name, 0) + 1
    flag = "--record-part" if name == "router/router" else "--part"
    return (f"{flag}={parts[name]}",)


def plan(
    cfg: UpConfig, calibration: str = "calibration.json", inventory: str = "inventory.yaml"
) -> tuple[formations.Formation, list[ProcessPlan]]:
    """The formation and every process of a run, in start order (pure).

    ``calibration``: the camera calibration file the tracker loads with ``--camera synthetic``
    (unless ``cfg.tracker.calibration`` names one). ``inventory``: the bridge's inventory with
    ``--robots emulated`` (:func:`emulated_inventory` writes it).
    """
    listed = formations.resolve(cfg.formation, cfg.followers, cfg.spacing, cfg.leader.id)
    cfg = dataclasses.replace(cfg, leader=fit_leader(cfg, listed))
    path = trajectory.make(cfg.trajectory, cfg.leader.resolved_size, cfg.leader.resolved_center)
    start, _ = path.reference(0.0, cfg.leader.speed)
    robots = (cfg.leader.id, *listed.ids)
    router, client = run_buses(cfg.listen, cfg.fleet, cfg.secure)
    sim = dataclasses.replace(
        cfg.sim,
        robots=robots,
        leader=cfg.leader.id,
        leader_start=(float(start[0]), float(start[1])),
        seed=cfg.seed,
        camera=CAMERA_ID if cfg.camera == "synthetic" else "",
        hardware=cfg.robots == "emulated",
    )
    form = listed
    if cfg.slots == "assigned" and not cfg.real:
        starts = simulator_spawn(sim, cfg.arena, cfg.robot)
        form = formations.assign_slots(listed, starts, starts[cfg.leader.id])
    tracker = dataclasses.replace(cfg.tracker, leader=cfg.leader.id, seed=cfg.seed, robots=robots)
    if cfg.real:
        tracker = dataclasses.replace(tracker, camera=cfg.camera, cam=CAMERA_ID)
    if cfg.camera == "synthetic":
        tracker = dataclasses.replace(
            tracker,
            camera="synthetic",
            cam=CAMERA_ID,
            calibration=tracker.calibration or calibration,
        )
    leader = dataclasses.replace(cfg.leader, trajectory=cfg.trajectory)
    world = {"arena": cfg.arena, "robot": cfg.robot}
    pipeline = {"detect": cfg.detect, "sort": cfg.sort, "kf": cfg.kf, "identify": cfg.identify}

    def proc(name: str, role: str, bus: BusConfig, **sections: Any) -> ProcessPlan:
        return ProcessPlan(name, tuple(role_argv(role, bus, sections)))

    procs = [proc("router/router", "router", router)]
    cal = str(Path(tracker.calibration).resolve()) if tracker.camera and tracker.calibration else ""
    if cfg.record or cfg.view:
        # Right after the router, so that the recording starts before the robots do; an
        # absolute path, since the process may start elsewhere.
        out = str(Path(cfg.record).resolve()) if cfg.record else ""
        spec = cfg.formation
        if Path(spec).is_file():
            spec = str(Path(spec).resolve())
        what: dict[str, Any] = {
            "out": out,
            "view": cfg.view,
            "leader": cfg.leader.id,
            "formation": spec,
            "followers": cfg.followers,
            "spacing": cfg.spacing,
            "slot_ids": form.ids if form.ids != listed.ids else (),
            "calibration": cal,
        }
        if cfg.record_in == "router":
            router_rec = RouterRecordConfig(**what)
            procs[0] = proc("router/router", "router", router, **world, record=router_rec)
        else:
            rec = RecordConfig(**what)
            procs.append(proc("recorder/recorder", "recorder", client, **world, record=rec))
    if cfg.robots == "emulated":
        emulator = dataclasses.replace(
            cfg.emulator, serve=cfg.emulator_serve, robots=robots, seed=cfg.seed
        )
        procs.append(proc("sphero-emulator/emulator", "sphero-emulator", client, emulator=emulator))
    if not cfg.real:
        procs.append(
            proc(
                "simulator/sim",
                "simulator",
                client,
                **world,
                sim=sim,
                camera_model=camera_model(cfg),
                render=render_config(cfg),
            )
        )
    if cfg.robots != "sim":
        bridge = dataclasses.replace(
            cfg.bridge,
            inventory=inventory if cfg.robots == "emulated" else cfg.robots,
            robots=robots,
        )
        procs.append(proc(f"bridge/{bridge.id}", "bridge", client, bridge=bridge))
    procs += [
        proc("tracker/tracker", "tracker", client, **world, tracker=tracker, **pipeline),
        proc(f"leader/{leader.id}", "leader", client, robot=cfg.robot, leader=leader),
    ]
    for fid in listed.ids:  # in the order of their ids, whichever slot each took
        ref, off = form.slot(fid)
        fcfg = dataclasses.replace(
            cfg.follower,
            id=fid,
            follow=ref,
            offset=(float(off[0]), float(off[1])),
            policy=cfg.policy,
        )
        procs.append(proc(f"follower/{fid}", "follower", client, robot=cfg.robot, follower=fcfg))
    return form, procs


def emulated_inventory(cfg: UpConfig, robots: tuple[str, ...]) -> inv.Inventory:
    """The bridge's inventory of a ``--robots emulated`` run: every robot by its emulated name,
    calibrated as the emulator's robots nominally are (true calibrations differ only with
    ``--emulator-heading-spread`` or ``--emulator-gain-spread``: then run swarm calibrate
    bridge, as on a real rig)."""
    cal = inv.Calibration(0.0, cfg.emulator.speed_per_mps)
    return inv.Inventory(
        tuple(inv.RobotEntry(r, name=emulated_name(r), calibration=cal) for r in robots),
        adapter=f"tcp://{cfg.emulator_serve}",
    )


def camera_model(cfg: UpConfig) -> CameraModel:
    """The simulated camera, centred on the arena unless its centre was set."""
    return cfg.camera_model.over_arena(cfg.arena)


def render_config(cfg: UpConfig) -> RenderConfig:
    """The renderer's settings, seeded by the run's seed unless its seed was set."""
    return cfg.render.seeded(cfg.seed)


TickHook = Callable[[float, Supervisor, RunMonitor], None]
"""Called about every 0.1 s of the run with (seconds since every process was up, the supervisor,
the monitor): how ``swarm chaos`` injects its faults."""

SILENT_AFTER_S = 3.0
"""A running process without a status for this long is unresponsive (frozen, starved or cut
off): a problem of the run [s]. Statuses come about once a second."""


@dataclass
class RunEvents:
    """What happened to the processes during a run (times: seconds since all were up)."""

    events: list[dict[str, Any]] = field(default_factory=list)
    """``{"t_s", "process", "event": died|restarted|gave_up|silent|responsive, ...}``."""
    silent_s: dict[str, float] = field(default_factory=dict)
    """Longest time each process was unresponsive [s] (only those that ever were)."""

    def add(self, t: float, process: str, event: str, **extra: Any) -> None:
        self.events.append({"t_s": round(t, 3), "process": process, "event": event} | extra)


def run_up(
    cfg: UpConfig,
    stop: threading.Event | None = None,
    console: TextIO | None = None,
    wrap: Wrap | None = None,
    on_tick: TickHook | None = None,
) -> UpResult:
    """Run a formation; stop at ``cfg.duration`` or when ``stop`` is set; write the reports.

    ``wrap(name, argv)``: the command that starts process ``name`` whose local command line is
    ``argv`` (``swarm hosts`` starts each through ssh or ``ip netns exec``); default: ``argv``.
    ``on_tick`` (fault injection, ``swarm chaos``) is called about every 0.1 s of the run.
    """
    wrap = wrap if wrap is not None else as_is
    stop = stop if stop is not None else threading.Event()
    console = console if console is not None else sys.stderr
    if cfg.secure:  # a profile without a process's certificate: refused before anything
        check_profile(cfg.secure, cfg.fleet, [p.name for p in plan(cfg)[1]])
    out = Path(cfg.out) if cfg.out else Path("runs") / time.strftime("up-%Y%m%d-%H%M%S")
    out.mkdir(parents=True, exist_ok=True)
    calibration = out / "calibration.json"
    if cfg.camera == "synthetic" and not cfg.tracker.calibration:
        from swarm.tracking.calibrate import calibrate_synthetic  # SciPy and OpenCV: camera runs

        calibrate_synthetic(camera_model(cfg), render_config(cfg), cfg.detect, cfg.arena).save(
            calibration
        )
    inventory = out / "inventory.yaml"
    form, procs = plan(cfg, str(calibration), str(inventory))
    if cfg.robots == "emulated":  # before any process starts: the bridge reads it
        emulated_inventory(cfg, (cfg.leader.id, *form.ids)).save(inventory)
    if cfg.real:
        inv.load(cfg.robots).require([cfg.leader.id, *form.ids], f"--robots {cfg.robots}")
    cfg = dataclasses.replace(  # as run, for the report
        cfg, leader=fit_leader(cfg, form), camera_model=camera_model(cfg), render=render_config(cfg)
    )
    sup = Supervisor(out / "logs")
    env = child_env()
    router, others = procs[0], procs[1:]
    sup.start(router.name, wrap(router.name, router.argv), env)
    bus = join_router(run_buses(cfg.listen, cfg.fleet, cfg.secure)[1], sup, stop)
    if bus is None:
        exits = sup.stop()
        return _fail(
            out, exits, "router did not start: see " + str(out / "logs" / "router_router.log")
        )
    message = ""
    exit_code = 0
    with bus:
        monitor = RunMonitor(bus, form, cfg.leader.id, "pose" if cfg.real else "truth")
        for p in others:
            sup.start(p.name, wrap(p.name, p.argv), env)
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
        events = RunEvents()
        if not message and not stop.is_set():
            message = _run(cfg, monitor, sup, stop, console, out, events, on_tick)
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
    metrics["interval"] = measured_interval(metrics, cfg.duration, interrupted=stop.is_set())
    metrics["unresponsive_s"] = {k: round(v, 2) for k, v in events.silent_s.items()}
    problems = run_problems(metrics, interrupted=stop.is_set())
    metrics["problems"] = problems
    if problems:
        message = "; ".join([m for m in (message,) if m] + problems)
        if cfg.strict:
            exit_code = 1
    metrics["processes"] = {e.name: dataclasses.asdict(e) for e in exits}
    metrics["restarts"] = {e.name: e.restarts for e in exits if e.restarts}
    metrics["process_events"] = events.events
    metrics["ok"] = not bad and not problems and not message
    metrics["message"] = message
    metrics["config"] = _config_dict(cfg)
    write_json(out / "metrics.json", metrics)
    rec = Recording.from_rows(monitor.rows, (cfg.leader.id, *form.ids))
    rec.save(out / "truth.npz")
    write_json(out / "formation.json", formations.to_dict(form))
    _plot(rec, form, cfg, out / "run.png", metrics)
    return UpResult(exit_code, out, metrics, message)


SIM_LAG_S = 2.0
"""A simulator whose clock ran this much short of the run's duration was lost before the end [s]."""


def measured_interval(
    metrics: dict[str, Any], duration: float, interrupted: bool = False
) -> dict[str, Any]:
    """Over which interval a run's figures were measured, and why it ended early if it did.

    Times are simulator seconds from the moment every process was up; the figures of
    ``metrics.json`` (formation error, reach times, collisions, latency, ticks) cover
    ``[0, to_s]``.
    """
    sim = metrics.get("sim_time_s")
    ended_early: str | None = None
    if interrupted:
        ended_early = "stopped by a signal (Ctrl-C) before --duration"
    elif sim is None or sim < duration - SIM_LAG_S:
        got = (
            "no simulator time" if sim is None else f"the simulator's clock stopped at {sim:.1f} s"
        )
        ended_early = f"{got} of {duration:g} s: the simulator was lost before the end"
    return {"from_s": 0.0, "to_s": sim, "duration_s": duration, "ended_early": ended_early}


def run_problems(metrics: dict[str, Any], interrupted: bool = False) -> list[str]:
    """What makes a run a failed run, one phrase each (empty: none).

    A collision, a wall contact, a follower that never reached its target (not counted when the
    user stopped the run early), a simulator lost before the end, and a process that stayed
    unresponsive (no status for :data:`SILENT_AFTER_S`) while running.
    """
    out: list[str] = []
    for key, what in (("collisions", "collision"), ("wall_contacts", "wall contact")):
        n = metrics.get(key)
        if n:
            out.append(f"{n} {what}{'s' if n != 1 else ''}")
    reach = metrics.get("reach_time_s") or {}
    never = sorted(f for f, t in reach.items() if t is None)
    if never and not interrupted:
        out.append(f"never reached its target: {', '.join(never)}")
    ended = (metrics.get("interval") or {}).get("ended_early")
    if ended and not interrupted:
        out.append(ended)
    never = sorted(r for r, c in (metrics.get("bridge") or {}).items() if not c.get("connects"))
    if never:
        out.append(f"never connected through the bridge: {', '.join(never)}")
    for name, secs in sorted((metrics.get("unresponsive_s") or {}).items()):
        out.append(f"{name} unresponsive for {secs:.1f} s")
    return out


def _run(
    cfg: UpConfig,
    monitor: RunMonitor,
    sup: Supervisor,
    stop: threading.Event,
    console: TextIO,
    out: Path,
    events: RunEvents,
    on_tick: TickHook | None = None,
) -> str:
    """The supervised run itself; returns an error message, or '' if it ended normally.

    A dead process never takes the others down: it is reported, restarted if ``cfg.restart``
    says so, and the run goes on; one still dead at the end fails the run.
    """
    start = time.monotonic()
    end = start + cfg.duration
    next_table = start + 1.0
    tty = console.isatty()
    restarter = Restarter(RestartPolicy(cfg.restart))
    parts: dict[str, int] = {}  # name -> the part its recording is in after restarts
    deaths: dict[str, str] = {}
    strangers: set[str] = set()
    silent_since: dict[str, float] = {}

    def say(text: str) -> None:
        console.write(f"swarm up: {text}\n")
        console.flush()

    while not stop.is_set() and time.monotonic() < end:
        time.sleep(0.1)
        now = time.monotonic()
        monitor.poll()
        if on_tick is not None:
            on_tick(now - start, sup, monitor)
        for name, rc in sup.dead():
            deaths[name] = _died([(name, rc)], out)
            at = restarter.died(name, rc, now)
            plan = f"; restarting in {at - now:.1f} s" if at is not None else ""
            events.add(now - start, name, "died", returncode=rc)
            if name in restarter.gave_up:
                events.add(now - start, name, "gave_up")
                plan = "; restart limit hit, not restarted"
            say(deaths[name] + plan)
        for name in restarter.due(now):
            pid = sup.restart(name, restart_options(cfg, name, parts))
            restarter.started(name, now)
            deaths.pop(name, None)
            events.add(now - start, name, "restarted", pid=pid)
            write_json(out / "processes.json", sup.pids)
            say(f"restarted {name} (pid {pid})")
        running = sup.running()
        for name in sorted((set(deaths) & monitor.alive) - running - strangers):
            # Dead here, yet its token is back: someone started it by hand. It is not ours to
            # stop at the end, so say so (once).
            strangers.add(name)
            deaths[name] += "; another process not started by swarm up took its place"
            events.add(now - start, name, "rejoined_unsupervised")
            say(f"{name} is back but was not started by swarm up: it will not be stopped")
        wall = time.time()
        quiet = set(monitor.silent(running, wall, SILENT_AFTER_S))
        for name in quiet - set(silent_since):
            silent_since[name] = wall - SILENT_AFTER_S
            events.add(now - start, name, "silent")
            say(f"{name} is unresponsive: no status for {SILENT_AFTER_S:.0f} s")
        for name in set(silent_since) - quiet:
            _end_silence(events, name, wall - silent_since.pop(name), now - start)
        if not cfg.quiet and time.monotonic() >= next_table:
            next_table += 1.0 if tty else 5.0
            left = max(0.0, end - time.monotonic())
            head = f"{cfg.followers} followers, {left:5.1f} s left"
            text = f"swarm up: {head}\n{monitor.table()}\n"
            console.write(("\x1b[H\x1b[2J" + text) if tty else text)
            console.flush()
    wall, now = time.time(), time.monotonic()
    for name, since in silent_since.items():
        _end_silence(events, name, wall - since, now - start)
    return "; ".join(deaths[n] for n in sorted(deaths))


def _end_silence(events: RunEvents, name: str, secs: float, t: float) -> None:
    events.silent_s[name] = max(events.silent_s.get(name, 0.0), secs)
    events.add(t, name, "responsive", silent_s=round(secs, 2))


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
    m["start_sim_time_s"] = t_start  # where reach times count from
    counters = monitor.counters()
    sim = counters.get("simulator/sim", {})
    control = ("follower", "leader")
    m.update(
        collisions=int(sim.get("collisions", 0)) if sim else None,
        wall_contacts=int(sim.get("wall_contacts", 0)) if sim else None,
        cmd_timeouts=int(sim.get("cmd_timeouts", 0)) if sim else None,
        cmd_clamped=int(sim.get("cmd_clamped", 0)) if sim else None,
        cmd_refused=int(sim.get("cmd_refused", 0)) if sim else None,
        brake_ticks=sum_counter(counters, "brake_ticks", ("follower",)),
        escape_ticks=sum_counter(counters, "escape_ticks", ("follower",)),
        leader_filtered_ticks=sum_counter(counters, "safety_filtered_ticks", ("leader",)),
        ticks=sum_counter(counters, "ticks", ("follower",)),
        missed_ticks=sum_counter(counters, "missed_ticks", ("follower",)),
        deadline_ticks=sum_counter(counters, "deadline_ticks", ("follower",)),
        held_ticks=sum_counter(counters, "held_ticks", ("follower",)),
        leader_ticks=sum_counter(counters, "ticks", ("leader",)),
        leader_missed_ticks=sum_counter(counters, "missed_ticks", ("leader",)),
        latency_ms=latency_summary(monitor.latencies("follower")),
        leader_latency_ms=latency_summary(monitor.latencies("leader")),
        bridge_latency_ms=latency_summary(monitor.latencies("bridge")),
        bridge=bridge_links(counters, cfg.bridge.id) if cfg.robots != "sim" else None,
        dropped_messages=sum_counter(counters, "dropped") + monitor.dropped,
        dropped_by_process={k: int(v.get("dropped", 0)) for k, v in counters.items()}
        | {"supervisor/up": monitor.dropped},
        tracker=counters.get("tracker/tracker", {}),
        control_processes=sorted(k for k in counters if k.split("/", 1)[0] in control),
        duration_s=cfg.duration,
        sim_time_s=monitor.sim_time - t_start,
    )
    return m


def bridge_links(counters: dict[str, dict[str, float]], bridge_id: str) -> dict[str, Any]:
    """Each robot's newest link counters from ``status/bridge/<robot>`` (the bridge's own
    process status left out), with ``link`` as its state's name."""
    from swarm.bridge.worker import LINK_STATES

    out: dict[str, Any] = {}
    for name, c in counters.items():
        role, _, robot = name.partition("/")
        if role != "bridge" or robot == bridge_id:
            continue
        link = int(c.get("link", 0))
        out[robot] = {k: v for k, v in c.items() if k != "link"} | {
            "link": LINK_STATES[link] if 0 <= link < len(LINK_STATES) else "unknown"
        }
    return out


def _config_dict(cfg: UpConfig) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        out[f.name] = to_dict(value) if dataclasses.is_dataclass(value) else value
    return out


def _plot(
    rec: Recording,
    form: formations.Formation,
    cfg: UpConfig,
    path: Path,
    metrics: dict[str, Any],
) -> None:
    from swarm.plot import plot_run

    if len(rec.times):
        plot_run(
            rec,
            form,
            path,
            (cfg.arena.arena_width, cfg.arena.arena_height),
            tuple(parse_obstacles(cfg.arena.obstacles)),
            title=f"{cfg.followers} followers, {cfg.formation}, {cfg.trajectory}",
            reach_s=metrics.get("reach_time_s"),
            start_s=metrics.get("start_sim_time_s"),
        )


def _fail(out: Path, exits: list[Exit], message: str) -> UpResult:
    metrics = {
        "ok": False,
        "message": message,
        "processes": {e.name: dataclasses.asdict(e) for e in exits},
    }
    write_json(out / "metrics.json", metrics)
    return UpResult(1, out, metrics, message)
