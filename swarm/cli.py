"""The ``swarm`` command line: up, agent, inspect, bench, plot.

Every option comes from a typed config dataclass (:mod:`swarm.config`); a bad value is a one-line
error naming the option, with exit status 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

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
    add_arguments,
    from_args,
    from_mapping,
    load_file,
)
from swarm.learn.config import TrainConfig


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line naming the argument."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


class UsageError(Exception):
    """A one-line error for the user (exit status 2)."""


# The camera's sections (config-file section, class, option prefix), shared by agents and up.
CAMERA_SECTIONS: tuple[tuple[str, type, str], ...] = (
    ("camera_model", CameraModel, "camera-"),
    ("render", RenderConfig, "render-"),
)
PIPELINE_SECTIONS: tuple[tuple[str, type, str], ...] = (
    ("detect", DetectorConfig, "detect-"),
    ("sort", SortConfig, "sort-"),
    ("kf", RobotFilterConfig, "kf-"),
    ("identify", IdentifyConfig, "identify-"),
)

# Sections of a config file and the options of each agent role: (section, class, prefix).
AGENT_SECTIONS: dict[str, tuple[tuple[str, type, str], ...]] = {
    "router": (),
    "simulator": (("arena", ArenaConfig, ""), ("sim", SimConfig, ""), *CAMERA_SECTIONS),
    "tracker": (("arena", ArenaConfig, ""), ("tracker", TrackerConfig, ""), *PIPELINE_SECTIONS),
    "leader": (("leader", LeaderConfig, ""),),
    "follower": (("follower", FollowerConfig, ""),),
    "learner": (("train", TrainConfig, ""),),
    "actor": (("train", TrainConfig, ""),),
}

UP_SECTIONS: tuple[tuple[str, type, str, tuple[str, ...]], ...] = (
    ("arena", ArenaConfig, "", ()),
    ("sim", SimConfig, "sim-", ("robots", "leader", "leader_start", "seed", "camera")),
    ("tracker", TrackerConfig, "tracker-", ("leader", "seed", "camera", "robots", "cam")),
    ("leader", LeaderConfig, "leader-", ("trajectory",)),
    ("follower", FollowerConfig, "follower-", ("id", "offset", "follow", "policy")),
    *((name, cls, prefix, ()) for name, cls, prefix in CAMERA_SECTIONS + PIPELINE_SECTIONS),
)


def build_parser() -> argparse.ArgumentParser:
    """The whole command-line surface."""
    from swarm.launch.up import UpConfig

    root = _Parser(prog="swarm", description=__doc__.splitlines()[0])
    root.add_argument("--log-level", default="WARNING", help="Python logging level")
    sub = root.add_subparsers(dest="command", required=True, parser_class=_Parser)

    up = sub.add_parser("up", help="start a whole simulated formation run on this machine")
    up.add_argument("--config", help="JSON/YAML file: UpConfig keys and sections arena, sim, ...")
    add_arguments(up, UpConfig)
    for _, cls, prefix, exclude in UP_SECTIONS:
        add_arguments(up, cls, prefix, exclude)

    agent = sub.add_parser("agent", help="run one process of one role (place roles on machines)")
    roles = agent.add_subparsers(dest="role", required=True, parser_class=_Parser)
    for role, sections in AGENT_SECTIONS.items():
        p = roles.add_parser(role, help=f"run the {role} process")
        p.add_argument(
            "--config",
            help="JSON/YAML file with sections bus, " + ", ".join(name for name, _, _ in sections)
            if sections
            else "JSON/YAML file with section bus",
        )
        add_arguments(p, BusConfig)
        for _, cls, prefix in sections:
            add_arguments(p, cls, prefix)
        if role == "actor":
            p.add_argument("--index", type=int, default=0, help="this actor's index, 0..actors-1")

    train = sub.add_parser("train", help="Ape-X training: a learner and K actor processes")
    train.add_argument("--config", help="JSON/YAML file of TrainConfig keys (or a model card)")
    train.add_argument("--listen", default="tcp/127.0.0.1:7448", help="embedded router endpoint")
    add_arguments(train, TrainConfig)

    ev = sub.add_parser("eval", help="evaluate a model or the baseline on a fixed suite")
    ev.add_argument("--model", default="", help="a model .safetensors (its card beside it)")
    ev.add_argument("--policy", default="", help="baseline, pursuit or heading instead of --model")
    ev.add_argument("--suite", default="reach", help="reach or keep")
    ev.add_argument(
        "--episodes",
        type=int,
        default=0,
        help="episodes (reach) or runs (keep); 0: 500, or 20 with --env bullet",
    )
    ev.add_argument("--seed", type=int, default=1, help="seed of the scenario set")
    ev.add_argument("--env", default="numpy", help="numpy (vector env) or bullet (PyBullet)")
    ev.add_argument(
        "--polyline",
        default="",
        help="keep suite: also follow this closed path (CSV, header x,y, metres)",
    )
    ev.add_argument("--json", action="store_true", help="print JSON")

    cal = sub.add_parser("calibrate", help="fit and save the camera calibration (pixels -> world)")
    cal.add_argument(
        "--camera", default="synthetic", help="synthetic, a video FILE, or a camera DEVICE index"
    )
    cal.add_argument("--pairs", default="", help="CSV u,v,x,y [px, m]: fit these, no camera")
    cal.add_argument(
        "--points", default="", help="CSV x,y [m]: where to place a lit robot (default: a grid)"
    )
    cal.add_argument("--out", default="calibration.json", help="calibration file to write")
    cal.add_argument("--yes", action="store_true", help="don't wait for Enter at each point")
    add_arguments(cal, ArenaConfig)
    for _, cls, prefix in (*CAMERA_SECTIONS, PIPELINE_SECTIONS[0]):
        add_arguments(cal, cls, prefix)

    ins = sub.add_parser("inspect", help="list a run's live processes and their subscriptions")
    add_arguments(ins, BusConfig)
    ins.add_argument("--json", action="store_true", help="print JSON")

    bench = sub.add_parser("bench", help="benchmarks (figures for docs/)")
    kinds = bench.add_subparsers(dest="bench", required=True, parser_class=_Parser)
    for name, text in (
        ("formation", "formation error for follower counts x trajectories"),
        ("scale", "latency and missed ticks against the number of followers"),
    ):
        b = kinds.add_parser(name, help=text)
        b.add_argument(
            "--followers",
            default="3,6" if name == "formation" else "3,20,50",
            help="comma-separated follower counts",
        )
        b.add_argument(
            "--trajectory",
            default="circle,square" if name == "formation" else "circle",
            help="comma-separated trajectories",
        )
        b.add_argument(
            "--duration",
            type=float,
            default=60.0 if name == "formation" else 30.0,
            help="seconds of each run after start-up",
        )
        b.add_argument("--seed", type=int, default=0, help="seed of every run")
        b.add_argument("--policy", default="dqn", help="follower policy: dqn or baseline")
        b.add_argument(
            "--camera", default="truth", help="comma-separated position sources: truth, synthetic"
        )
        b.add_argument("--spacing", type=float, default=0.3, help="formation spacing [m]")
        b.add_argument("--out", default="runs/bench", help="directory of the runs and the summary")
        b.add_argument("--port", type=int, default=7461, help="loopback port of the routers")
        b.add_argument("--json", action="store_true", help="print the summary as JSON")

    tb = kinds.add_parser("tracker", help="camera pipeline: MOTA, IDF1, error, ms per frame")
    tb.add_argument("--sequences", default="", help="comma-separated sequence names (all)")
    tb.add_argument("--seconds", type=float, default=20.0, help="length of each sequence [s]")
    tb.add_argument("--seed", type=int, default=0, help="seed of paths and image noise")
    tb.add_argument("--out", default="runs/bench", help="directory of tracker.json")
    tb.add_argument("--debug-dir", default="", help="save annotated frames per sequence here")
    tb.add_argument("--json", action="store_true", help="print the report as JSON")

    lb = kinds.add_parser("learner", help="Double-DQN updates/s: torch vs a numpy reference")
    lb.add_argument("--batch-sizes", default="64,256", help="comma-separated batch sizes")
    lb.add_argument("--seconds", type=float, default=3.0, help="seconds per measurement")
    lb.add_argument("--out", default="runs/bench", help="directory of learner.json")
    ab = kinds.add_parser("actor", help="environment transitions/s of one actor's vector env")
    ab.add_argument("--n-envs", default="256,1024", help="comma-separated env counts")
    ab.add_argument("--seconds", type=float, default=3.0, help="seconds per measurement")
    ab.add_argument("--out", default="runs/bench", help="directory of actor.json")

    plot = sub.add_parser("plot", help="draw a run's paths and formation error from its --out")
    plot.add_argument("run", help="a run directory written by swarm up --out")
    plot.add_argument("--output", default="", help="PNG path (default: RUN/run.png)")
    return root


def _sections_from_file(path: str | None) -> dict[str, Any]:
    return load_file(path) if path else {}


def _section(
    cls: type, data: dict[str, Any], ns: argparse.Namespace, name: str, prefix: str = ""
) -> Any:
    raw = data.get(name, {})
    if not isinstance(raw, dict):
        raise ConfigError(f"--config: section {name!r} must be a mapping")
    base: Any = from_mapping(cls, raw, f"--config [{name}]")
    return from_args(cls, ns, prefix, base=base)


def _up(ns: argparse.Namespace) -> int:
    from swarm.launch.up import UpConfig, run_up
    from swarm.runtime.shutdown import install_stop_flag

    data = _sections_from_file(ns.config)
    nested = {name: _section(cls, data, ns, name, prefix) for name, cls, prefix, _ in UP_SECTIONS}
    top = {k: v for k, v in data.items() if k not in nested}
    base = from_mapping(UpConfig, top, "--config")
    cfg = dataclasses.replace(from_args(UpConfig, ns, base=base), **nested)
    stop = install_stop_flag()
    result = run_up(cfg, stop)
    m = result.metrics
    err = m.get("formation_error_m") or {}
    lat = m.get("latency_ms") or {}
    summary = (
        f"swarm up: {cfg.followers} followers, formation error mean "
        f"{_fmt(err.get('mean'))} m p95 {_fmt(err.get('p95'))} m, collisions "
        f"{m.get('collisions')}, latency p50 {_fmt(lat.get('p50'), 1)} ms p99 "
        f"{_fmt(lat.get('p99'), 1)} ms, missed ticks {m.get('missed_ticks')}/{m.get('ticks')}, "
        f"dropped {m.get('dropped_messages')}; report in {result.out}"
    )
    print(summary)
    if result.exit_code:
        print(f"swarm up: error: {result.message}", file=sys.stderr)
    return result.exit_code


def _fmt(x: float | None, digits: int = 3) -> str:
    return "n/a" if x is None else f"{x:.{digits}f}"


def _agent(ns: argparse.Namespace) -> int:
    data = _sections_from_file(ns.config)
    bus = _section(BusConfig, data, ns, "bus")
    sections = {
        name: _section(cls, data, ns, name, prefix) for name, cls, prefix in AGENT_SECTIONS[ns.role]
    }
    runners: dict[str, Callable[[], int]] = {}
    if ns.role == "router":
        from agents import router

        runners["router"] = lambda: router.main(bus)
    elif ns.role == "simulator":
        from agents import simulator

        runners["simulator"] = lambda: simulator.main(
            bus,
            sections["arena"],
            sections["sim"],
            camera=sections["camera_model"],
            render=sections["render"],
        )
    elif ns.role == "tracker":
        from agents import tracker
        from swarm.tracking.pipeline import CameraSettings

        settings = CameraSettings(
            sections["detect"], sections["sort"], sections["kf"], sections["identify"]
        )
        runners["tracker"] = lambda: tracker.main(
            bus, sections["arena"], sections["tracker"], settings=settings
        )
    elif ns.role == "leader":
        from agents import leader

        runners["leader"] = lambda: leader.main(bus, sections["leader"])
    elif ns.role == "follower":
        from agents import follower

        runners["follower"] = lambda: follower.main(bus, sections["follower"])
    elif ns.role == "learner":
        from agents import learner

        runners["learner"] = lambda: learner.main(bus, sections["train"])
    else:
        from agents import actor

        if not 0 <= ns.index < sections["train"].actors:
            raise ConfigError(f"--index must be in 0..{sections['train'].actors - 1}")
        runners["actor"] = lambda: actor.main(bus, sections["train"], ns.index)
    return runners[ns.role]()


def _train(ns: argparse.Namespace) -> int:
    from swarm.launch.train import run_train
    from swarm.runtime.shutdown import install_stop_flag

    data = _sections_from_file(ns.config)
    data = data.get("train", data)  # a model card holds the config in its "train" section
    data = {k: v for k, v in data.items() if k != "resume"}
    cfg = from_args(TrainConfig, ns, base=from_mapping(TrainConfig, data, "--config"))
    return run_train(cfg, ns.listen, install_stop_flag())


def _eval(ns: argparse.Namespace) -> int:
    from swarm.learn.evaluate import run_eval

    return run_eval(ns)


def _calibrate(ns: argparse.Namespace) -> int:
    from swarm.camera.frames import FrameError
    from swarm.tracking import calibrate
    from swarm.tracking.calibration import CalibrationError, fit_homography, read_pairs
    from swarm.tracking.sources import CaptureSource

    arena = from_args(ArenaConfig, ns)
    model = from_args(CameraModel, ns, "camera-")
    detector = from_args(DetectorConfig, ns, "detect-")
    try:
        if ns.pairs:
            pixels, world = read_pairs(ns.pairs)
            calib = fit_homography(pixels, world, (model.width, model.height))
        elif ns.camera == "synthetic":
            render = from_args(RenderConfig, ns, "render-")
            points = calibrate.read_points(ns.points) if ns.points else None
            calib = calibrate.calibrate_synthetic(model, render, detector, arena, points)
        else:
            points = (
                calibrate.read_points(ns.points)
                if ns.points
                else calibrate.grid_points(arena, 3, 3)
            )
            try:
                source = CaptureSource(ns.camera, (model.width, model.height), pace=False)
            except FrameError as exc:
                raise UsageError(f"--camera: {exc}") from None

            def confirm(i: int, point: tuple[float, float]) -> bool:
                where = f"({point[0]:.3f}, {point[1]:.3f}) m"
                if ns.yes:
                    print(f"point {i + 1}/{len(points)}: {where}", file=sys.stderr)
                    return True
                answer = input(f"place one lit robot at {where}, then Enter (s: skip) ")
                return answer.strip().lower() != "s"

            try:
                calib = calibrate.calibrate_source(
                    source, [(float(x), float(y)) for x, y in points], detector, model, confirm
                )
            finally:
                source.close()
    except CalibrationError as exc:
        raise UsageError(str(exc)) from None
    calib.save(ns.out)
    print(
        f"{ns.out}: {calib.points} points, {calib.image_size[0]}x{calib.image_size[1]} px, "
        f"rms error {1e3 * calib.rms_error_m:.2f} mm"
    )
    return 0


def _inspect(ns: argparse.Namespace) -> int:
    from swarm.bus import Bus
    from swarm.runtime.introspect import subscriptions

    bus_cfg = from_args(BusConfig, ns)
    with Bus(bus_cfg, "inspect", "cli") as bus:
        subs = subscriptions(bus.session, bus.keys)
    subs.pop("inspect/cli", None)
    if ns.json:
        print(json.dumps({k: sorted(v) for k, v in subs.items()}, indent=2, sort_keys=True))
    else:
        for proc in sorted(subs):
            print(f"{proc}: {', '.join(sorted(subs[proc])) or '(no subscriptions)'}")
    return 0


def _bench(ns: argparse.Namespace) -> int:
    from swarm.bench import run_bench

    return run_bench(ns)


def _plot(ns: argparse.Namespace) -> int:
    from swarm import formations
    from swarm.metrics import Recording
    from swarm.plot import plot_run

    run = Path(ns.run)
    try:
        rec = Recording.load(run / "truth.npz")
        metrics = load_file(run / "metrics.json")
    except (OSError, ValueError) as exc:
        raise UsageError(f"{run}: not a run directory written by swarm up --out ({exc})") from None
    form = formations.load(run / "formation.json")
    arena = metrics.get("config", {}).get("arena", {})
    out = Path(ns.output) if ns.output else run / "run.png"
    plot_run(rec, form, out, (arena.get("arena_width", 2.5), arena.get("arena_height", 2.0)))
    print(out)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``swarm`` console script."""
    parser = build_parser()
    ns = parser.parse_args(argv)
    logging.basicConfig(level=ns.log_level.upper(), format="%(asctime)s %(name)s: %(message)s")
    handlers: dict[str, Callable[[argparse.Namespace], int]] = {
        "up": _up,
        "agent": _agent,
        "inspect": _inspect,
        "calibrate": _calibrate,
        "bench": _bench,
        "train": _train,
        "eval": _eval,
        "plot": _plot,
    }
    prog = f"swarm {ns.command}" + (f" {ns.role}" if ns.command == "agent" else "")
    try:
        return handlers[ns.command](ns)
    except (ConfigError, UsageError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:
        from swarm.bus import BusError

        if isinstance(exc, BusError):
            print(f"{prog}: error: {exc}", file=sys.stderr)
            return 1
        raise


if __name__ == "__main__":
    sys.exit(main())
