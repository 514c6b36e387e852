"""The ``swarm`` command line: up, chaos, hosts, compose, agent, inspect, record, view, replay,
train, eval, bench, plot, secure, fuzz.

Every option comes from a typed config dataclass (:mod:`swarm.config`); a bad value is a one-line
error naming the option, with exit status 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import os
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
    RecordConfig,
    RenderConfig,
    ReplayConfig,
    ViewConfig,
    add_arguments,
    from_args,
    from_mapping,
    load_file,
    parse_obstacles,
)
from swarm.learn.config import TrainConfig
from swarm.robot import RobotSpec


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line naming the argument."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


class UsageError(Exception):
    """A one-line error for the user (exit status 2)."""


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The whole command-line surface, or, given a command's name, the root and that command
    alone: the parsers of ``up``, ``eval`` and ``bench`` import SciPy, numba and the camera
    pipeline (about a second), which a ``swarm up`` does not need to pay for ``swarm eval``'s."""
    root = _Parser(prog="swarm", description=__doc__.splitlines()[0])
    root.add_argument("--log-level", default="WARNING", help="Python logging level")
    sub = root.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name, add in _COMMANDS.items():
        if command is None or command == name:
            add(sub)
    return root


def _add_up_options(parser: argparse.ArgumentParser) -> None:
    """:class:`~swarm.launch.up.UpConfig` and its sections' options (``up`` and ``compose``)."""
    from swarm.launch.up import UP_SECTIONS, UpConfig

    add_arguments(parser, UpConfig)
    for _, cls, prefix, exclude in UP_SECTIONS:
        add_arguments(parser, cls, prefix, exclude)


def _add_up_parser(sub: Any) -> None:
    """``swarm up``: :class:`~swarm.launch.up.UpConfig` and its sections."""
    up = sub.add_parser("up", help="start a whole simulated formation run on this machine")
    up.add_argument("--config", help="JSON/YAML file: UpConfig keys and sections arena, sim, ...")
    _add_up_options(up)


def _add_compose_parser(sub: Any) -> None:
    """``swarm compose``: ``swarm up``'s options, the train profile's actors and the output."""
    comp = sub.add_parser("compose", help="write compose.yaml: swarm up's run as Docker services")
    comp.add_argument("--config", help="JSON/YAML file, as for swarm up")
    _add_up_options(comp)
    comp.add_argument("--actors", type=int, default=4, help="actor slots of the train profile")
    comp.add_argument("--output", default="-", help="file to write (-: standard output)")


def _add_chaos_parser(sub: Any) -> None:
    """``swarm chaos``: :class:`~swarm.launch.chaos.ChaosConfig`."""
    from swarm.launch.chaos import ChaosConfig

    chaos = sub.add_parser("chaos", help="inject faults (kill, freeze, hostile input), a run each")
    chaos.add_argument("--config", help="JSON/YAML file of each run's UpConfig, as for swarm up")
    add_arguments(chaos, ChaosConfig)


def _add_agent_parser(sub: Any) -> None:
    """``swarm agent ROLE``: one subcommand per role of the registry."""
    from swarm.launch.roles import ROLES, add_role_arguments

    agent = sub.add_parser("agent", help="run one process of one role (place roles on machines)")
    roles = agent.add_subparsers(dest="role", required=True, parser_class=_Parser)
    for name, spec in ROLES.items():
        add_role_arguments(roles.add_parser(name, help=spec.help), name)


def _add_train_parser(sub: Any) -> None:
    """``swarm train``: :class:`~swarm.learn.config.TrainConfig`, the robot and the placement."""
    train = sub.add_parser("train", help="Ape-X training: a learner and K actor processes")
    train.add_argument("--config", help="JSON/YAML file of TrainConfig keys (or a model card)")
    train.add_argument("--listen", default="tcp/127.0.0.1:7448", help="embedded router endpoint")
    train.add_argument(
        "--secure", default="", help="secure profile directory (swarm secure init): mutual TLS"
    )
    train.add_argument(
        "--restart",
        default=None,
        help="no, or on-failure: restart a dead actor, and a dead learner from its checkpoint "
        "(default: no; on-failure with --cluster, by Ray)",
    )
    train.add_argument(
        "--cluster",
        default="",
        help="place the learner and actors with Ray: ray (a local Ray instance), ray:auto or "
        "ray:HOST:PORT (join a cluster this machine is a node of), ray://HOST:PORT (Ray client); "
        "default: processes of this machine",
    )
    add_arguments(train, TrainConfig)
    add_arguments(train, RobotSpec, "robot-")


def _add_calibrate_parser(sub: Any) -> None:
    """``swarm calibrate``: the camera's calibration (``calibrate bridge`` has its own parser)."""
    cal = sub.add_parser(
        "calibrate",
        help="fit and save the camera calibration (pixels -> world); swarm calibrate bridge: a "
        "robot's heading offset and speed gain",
    )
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
    for cls, prefix in ((CameraModel, "camera-"), (RenderConfig, "render-")):
        add_arguments(cal, cls, prefix)
    add_arguments(cal, DetectorConfig, "detect-")


def _add_stop_parser(sub: Any) -> None:
    """``swarm stop``: the emergency stop."""
    estop = sub.add_parser("stop", help="emergency stop: every bridge stops and holds every robot")
    add_arguments(estop, BusConfig)
    estop.add_argument("--release", action="store_true", help="release a stop instead")
    estop.add_argument("--reason", default="swarm stop", help="text the bridges log")


def _add_record_parser(sub: Any) -> None:
    """``swarm record``: a running fleet into an MCAP file."""
    rec = sub.add_parser(
        "record", help="record every message of a running fleet into an MCAP file (Foxglove)"
    )
    add_arguments(rec, BusConfig)
    add_arguments(rec, RecordConfig)
    add_arguments(rec, ArenaConfig)


def _add_view_parser(sub: Any) -> None:
    """``swarm view``: a running fleet live to Foxglove."""
    view = sub.add_parser(
        "view", help="serve a running fleet live to Foxglove (its WebSocket protocol)"
    )
    add_arguments(view, BusConfig)
    add_arguments(view, ViewConfig)
    add_arguments(view, ArenaConfig)


def _add_replay_parser(sub: Any) -> None:
    """``swarm replay``: a recording republished on Zenoh."""
    rep = sub.add_parser(
        "replay", help="republish a recording (swarm record) on Zenoh, stamps moved to now"
    )
    rep.add_argument("file", help="an MCAP file written by swarm record or swarm up --record")
    add_arguments(rep, BusConfig)
    add_arguments(rep, ReplayConfig)


def _add_inspect_parser(sub: Any) -> None:
    """``swarm inspect``: a run's live processes and their subscriptions."""
    ins = sub.add_parser("inspect", help="list a run's live processes and their subscriptions")
    add_arguments(ins, BusConfig)
    ins.add_argument("--json", action="store_true", help="print JSON")


def _add_fuzz_parser(sub: Any) -> None:
    """``swarm fuzz``: :class:`~swarm.runtime.fuzz.FuzzConfig`."""
    from swarm.runtime.fuzz import FuzzConfig

    fz = sub.add_parser("fuzz", help="publish hostile payloads on every subscribed key of a fleet")
    add_arguments(fz, BusConfig)
    add_arguments(fz, FuzzConfig)


def _add_plot_parser(sub: Any) -> None:
    """``swarm plot``: the picture of a run, a training run or a chaos report."""
    plot = sub.add_parser(
        "plot",
        help="draw a run's paths, formation error and reach times from its --out, a training "
        "run's validation rates and throughput, or a swarm chaos report's stop times",
    )
    plot.add_argument(
        "run",
        help="a directory written by swarm up --out, swarm train --out or swarm chaos --out",
    )
    plot.add_argument(
        "--output",
        default="",
        help="picture path (default: RUN/run.png, RUN/training.png, RUN/faults.png, or "
        "RUN/run.gif with --animate)",
    )
    plot.add_argument(
        "--animate",
        action="store_true",
        help="an animation of a swarm up run (the robots moving, 10 frames per second of run): "
        "a GIF, or an MP4 for an --output ending in .mp4",
    )


def _add_secure_parser(sub: Any) -> None:
    """``swarm secure init|issue|revoke|show|export``: the mutual-TLS profile (docs/security.md)."""
    sec = sub.add_parser("secure", help="make the secure profile: a CA, certificates, Zenoh ACL")
    verbs = sec.add_subparsers(dest="verb", required=True, parser_class=_Parser)
    init = verbs.add_parser("init", help="make a CA and one certificate per process identity")
    init.add_argument("dir", help="profile directory to write")
    init.add_argument("--followers", type=int, default=3, help="followers f1..fN")
    init.add_argument("--robots", default="", help="follower ids a,b,c instead of f1..fN")
    init.add_argument("--leader", default="leader", help="the leader's robot id")
    init.add_argument("--actors", type=int, default=2, help="actors actor0..actor<K-1>")
    init.add_argument("--bridges", default="bridge", help="bridge ids a,b (empty: none)")
    init.add_argument("--emulators", default="emulator", help="sphero-emulator ids (empty: none)")
    init.add_argument("--fleet", default="default", help="the fleet the ACL's keys are under")
    init.add_argument(
        "--host", action="append", default=[], help="a name or address of the router's host"
    )
    init.add_argument("--days", type=int, default=365, help="certificate validity [days]")
    init.add_argument("--force", action="store_true", help="replace a profile in DIR")
    iss = verbs.add_parser("issue", help="add identities, or renew their certificates")
    iss.add_argument("dir", help="profile directory")
    iss.add_argument("identities", nargs="*", help="identities, e.g. follower/f4 actor/actor2")
    iss.add_argument("--all", action="store_true", help="renew every identity's certificate")
    iss.add_argument("--host", action="append", default=[], help="add a router host name")
    iss.add_argument("--days", type=int, default=365, help="certificate validity [days]")
    rev = verbs.add_parser("revoke", help="take identities out of the profile and its ACL")
    rev.add_argument("dir", help="profile directory")
    rev.add_argument("identities", nargs="+", help="identities, e.g. follower/f4")
    show = verbs.add_parser("show", help="list the identities and when each certificate expires")
    show.add_argument("dir", help="profile directory")
    exp = verbs.add_parser("export", help="copy what one host needs (never the CA's key)")
    exp.add_argument("dir", help="profile directory")
    exp.add_argument("out", help="directory to write")
    exp.add_argument("identities", nargs="+", help="the identities that host runs")


def _secure(ns: argparse.Namespace) -> int:
    from swarm.security import make
    from swarm.security.acl import AclError
    from swarm.security.pki import PkiError
    from swarm.security.profile import ProfileError

    def ids(text: str) -> tuple[str, ...]:
        return tuple(p for p in text.split(",") if p)

    try:
        if ns.verb == "init":
            if not 0 <= ns.followers <= 500 or not 0 <= ns.actors <= 500:
                raise UsageError("--followers and --actors must be in 0..500")
            identities = make.default_identities(
                ns.followers,
                ns.leader,
                ids(ns.robots),
                ns.actors,
                ids(ns.bridges),
                ids(ns.emulators),
            )
            profile = make.init(Path(ns.dir), identities, ns.fleet, ns.host, ns.days, ns.force)
            print(
                f"swarm secure: profile for fleet {profile.fleet!r} in {profile.root}: CA and "
                f"{len(profile.identities)} certificates ({ns.days} days); keep "
                f"{profile.ca_key} offline"
            )
        elif ns.verb == "issue":
            from swarm.security.profile import Profile

            wanted = list(Profile.load(ns.dir).identities) if ns.all else ns.identities
            if not wanted and not ns.host:
                raise UsageError("issue: name identities, or give --all or --host")
            profile = make.issue(Path(ns.dir), wanted, ns.days, ns.host)
            print(f"swarm secure: issued {', '.join(wanted) or 'router'} in {profile.root}")
        elif ns.verb == "revoke":
            profile = make.revoke(Path(ns.dir), ns.identities)
            print(
                f"swarm secure: revoked {', '.join(ns.identities)}; restart the router to apply "
                f"{profile.zenoh_file('router')}"
            )
        elif ns.verb == "show":
            for identity, info in make.show(Path(ns.dir)):
                hosts = f"  hosts {','.join(info.hosts)}" if info.hosts else ""
                print(
                    f"{identity:28s} expires {info.not_after:%Y-%m-%d} "
                    f"({info.days_left():.0f} days){hosts}"
                )
        else:
            part = make.export(Path(ns.dir), ns.identities, Path(ns.out))
            print(f"swarm secure: {', '.join(part.identities)} exported to {part.root}")
    except (ProfileError, PkiError, AclError) as exc:
        raise UsageError(str(exc)) from None
    return 0


def _fuzz(ns: argparse.Namespace) -> int:
    from swarm.bus import Bus
    from swarm.runtime.fuzz import FuzzConfig, fuzz
    from swarm.runtime.shutdown import install_stop_flag

    bus_cfg, cfg = from_args(BusConfig, ns), from_args(FuzzConfig, ns)
    if not (bus_cfg.connect or bus_cfg.listen):
        raise UsageError("--connect must name the fleet's router (fuzz only a fleet of your own)")
    with Bus(bus_cfg, "fuzz", "cli") as bus:
        report = fuzz(bus, cfg, install_stop_flag()).to_json()
    text = json.dumps(report, indent=2)
    if cfg.report:
        Path(cfg.report).write_text(text + "\n")
    else:
        print(text)
    keys, sent = len(report["sent"]), report["sent_total"]
    print(f"swarm fuzz: {sent} payloads on {keys} keys", file=sys.stderr)
    return 0


def _add_eval_parser(sub: Any) -> None:
    """``swarm eval``: :class:`~swarm.learn.evaluate.EvalConfig` and ``--json``."""
    from swarm.learn.evaluate import EvalConfig

    ev = sub.add_parser("eval", help="evaluate a model or the baseline on a fixed suite")
    add_arguments(ev, EvalConfig)
    ev.add_argument("--json", action="store_true", help="print JSON")


def _bench_kinds() -> dict[str, tuple[type, str]]:
    """Each ``swarm bench`` kind: its config class and its one-line help."""
    from swarm import bench
    from swarm.bench_bridge import BridgeBenchConfig
    from swarm.bench_follower import FollowerBenchConfig
    from swarm.bench_security import SecurityBenchConfig
    from swarm.bench_train_scale import TrainScaleBenchConfig
    from swarm.tracking.bench import TrackerBenchConfig

    return {
        "formation": (
            bench.FormationBenchConfig,
            "formation error for follower counts x trajectories",
        ),
        "scale": (
            bench.ScaleBenchConfig,
            "latency and missed ticks against the number of followers",
        ),
        "follower": (
            FollowerBenchConfig,
            "one follower process: CPU per second and sense-to-command latency",
        ),
        "tracker": (TrackerBenchConfig, "camera pipeline: MOTA, IDF1, error, ms per frame"),
        "learner": (bench.LearnerBenchConfig, "Double-DQN updates/s: torch vs a numpy reference"),
        "actor": (bench.ActorBenchConfig, "environment transitions/s of one actor's vector env"),
        "bridge": (
            BridgeBenchConfig,
            "bridge on emulated Spheros: command latency, stop time, formation error vs sim",
        ),
        "security": (
            SecurityBenchConfig,
            "latency and formation error plain vs mutual TLS + ACL; fuzzed runs",
        ),
        "train-scale": (
            TrainScaleBenchConfig,
            "training with 1, 2, 4 actors (here or on namespace hosts): rates, time to success",
        ),
    }


def _add_bench_parsers(sub: Any) -> None:
    """``swarm bench KIND``: one subcommand per kind, options from its config class."""
    bench = sub.add_parser("bench", help="benchmarks (figures for docs/)")
    kinds = bench.add_subparsers(dest="bench", required=True, parser_class=_Parser)
    for name, (cls, text) in _bench_kinds().items():
        b = kinds.add_parser(name, help=text)
        add_arguments(b, cls)
        if name in ("formation", "scale", "tracker", "bridge", "security", "train-scale"):
            what = "report" if name == "tracker" else "summary"
            b.add_argument("--json", action="store_true", help=f"print the {what} as JSON")


def _sections_from_file(path: str | None) -> dict[str, Any]:
    return load_file(path) if path else {}


def _up_config(ns: argparse.Namespace) -> Any:
    """The :class:`~swarm.launch.up.UpConfig` of ``swarm up``'s (or ``swarm compose``'s) options."""
    from swarm.launch.roles import config_section
    from swarm.launch.up import UP_SECTIONS, UpConfig

    data = _sections_from_file(ns.config)
    nested = {
        name: config_section(cls, data, ns, name, prefix) for name, cls, prefix, _ in UP_SECTIONS
    }
    top = {k: v for k, v in data.items() if k not in nested}
    base = from_mapping(UpConfig, top, "--config")
    return dataclasses.replace(from_args(UpConfig, ns, base=base), **nested)


def _up(ns: argparse.Namespace) -> int:
    from swarm.launch.up import run_up
    from swarm.runtime.shutdown import install_stop_flag

    cfg = _up_config(ns)
    if cfg.record or cfg.view:  # before any process starts: the router would fail without it
        _need_foxglove("swarm up --record" if cfg.record else "swarm up --view")
    stop = install_stop_flag()
    result = run_up(cfg, stop)
    print(up_summary(cfg.followers, result.metrics, str(result.out)))
    if result.exit_code:
        print(f"swarm up: error: {result.message}", file=sys.stderr)
    return result.exit_code


def _compose(ns: argparse.Namespace) -> int:
    from swarm.launch.compose import compose_yaml

    if not 1 <= ns.actors <= 64:
        raise UsageError(f"--actors must be in 1..64, got {ns.actors}")
    text = compose_yaml(_up_config(ns), ns.actors)
    if ns.output == "-":
        sys.stdout.write(text)
    else:
        Path(ns.output).write_text(text)
    return 0


def _chaos(ns: argparse.Namespace) -> int:
    from swarm.launch.chaos import ChaosConfig, run_chaos
    from swarm.launch.up import UpConfig
    from swarm.runtime.shutdown import install_stop_flag

    cfg = from_args(ChaosConfig, ns)
    up = from_mapping(UpConfig, _sections_from_file(ns.config), "--config")
    code, _, out = run_chaos(cfg, up, install_stop_flag(), sys.stderr)
    print(f"swarm chaos: report in {out / 'chaos.md'} and {out / 'chaos.json'}")
    return code


def up_summary(followers: int, m: dict[str, Any], out: str) -> str:
    """The one line ``swarm up`` prints at the end, with the interval when the run ended early."""
    err = m.get("formation_error_m") or {}
    lat = m.get("latency_ms") or {}
    line = (
        f"swarm up: {followers} followers, formation error mean "
        f"{_fmt(err.get('mean'))} m p95 {_fmt(err.get('p95'))} m, collisions "
        f"{m.get('collisions')}, latency p50 {_fmt(lat.get('p50'), 1)} ms p99 "
        f"{_fmt(lat.get('p99'), 1)} ms, missed ticks {m.get('missed_ticks')}/{m.get('ticks')}, "
        f"dropped {m.get('dropped_messages')}"
    )
    links = m.get("bridge")
    if links:
        up = sum(1 for c in links.values() if c.get("connects", 0) > 0)
        bridge = m.get("bridge_latency_ms") or {}
        line += (
            f", bridge: {up}/{len(links)} robots connected, cmd -> packet p99 "
            f"{_fmt(bridge.get('p99'), 1)} ms"
        )
    interval = m.get("interval") or {}
    if interval.get("ended_early"):
        to_s = interval.get("to_s")
        over = "no time" if to_s is None else f"{to_s:.1f} s"
        line += f"; measured over {over} of {interval.get('duration_s'):g} s only"
    return f"{line}; report in {out}"


def _fmt(x: float | None, digits: int = 3) -> str:
    return "n/a" if x is None else f"{x:.{digits}f}"


def _agent(ns: argparse.Namespace) -> int:
    """Check the options of ``swarm agent ROLE``, then become the role's process.

    The process image is replaced by ``python -m agents.<role>`` with the same options (same
    pid, so signals and supervisors reach the role itself); a bad option is reported here first.
    """
    from swarm.launch.roles import parse_role, role

    parse_role(ns.role, ns)  # raises ConfigError with a one-line message
    raw: list[str] = ns.raw_argv
    rest = raw[raw.index("agent") + 2 :]  # the role's own options
    argv = [sys.executable, "-m", role(ns.role).module, "--log-level", ns.log_level, *rest]
    sys.stdout.flush()
    sys.stderr.flush()
    os.execv(sys.executable, argv)


def _agent_fast(name: str, rest: list[str]) -> int:
    """``swarm agent ROLE ...`` without building the whole command line (whose ``up`` and
    ``bench`` parsers import the camera pipeline and SciPy, about a second): only the role's own
    parser, from the registry, then :func:`_agent`. Same options, help and errors."""
    from swarm.launch.roles import ROLES, add_role_arguments

    parser = _Parser(prog=f"swarm agent {name}", description=ROLES[name].help)
    parser.add_argument("--log-level", default="WARNING", help="Python logging level")
    add_role_arguments(parser, name)
    ns = parser.parse_args(rest)
    ns.role, ns.raw_argv = name, ["agent", name, *rest]
    try:
        return _agent(ns)
    except ConfigError as exc:
        print(f"swarm agent {name}: error: {exc}", file=sys.stderr)
        return 2


def _train(ns: argparse.Namespace) -> int:
    from swarm.launch.ray_cluster import parse_cluster
    from swarm.launch.restart import RestartPolicy
    from swarm.launch.train import run_train
    from swarm.learn.config import upgrade_train_section
    from swarm.runtime.shutdown import install_stop_flag

    data = _sections_from_file(ns.config)
    # A model card holds the config in its "train" section and the robot in "robot".
    robot_data = data.get("robot", {}) if "train" in data else {}
    data = upgrade_train_section(data.get("train", data))
    data = {k: v for k, v in data.items() if k not in ("resume", "robot")}
    cfg = from_args(TrainConfig, ns, base=from_mapping(TrainConfig, data, "--config"))
    robot = from_args(RobotSpec, ns, "robot-", base=from_mapping(RobotSpec, robot_data, "--config"))
    spec = parse_cluster(ns.cluster)  # a bad --cluster: one line, before anything starts
    restart = ns.restart or ("on-failure" if spec.engine else "no")
    RestartPolicy(restart)  # a bad --restart: one line, before anything starts
    if spec.engine:  # the learner's node checks its own device; Ray says whether it has a GPU
        from swarm.launch.ray_cluster import import_ray, run_ray_train

        import_ray()  # no Ray: one line naming the extra, before anything starts
        return run_ray_train(
            cfg, robot, ns.listen, install_stop_flag(), None, spec, restart, ns.secure
        )
    if cfg.device != "cpu":  # no such GPU: one line, before anything starts
        from swarm.learn.ddqn import check_device

        check_device(cfg.device)
    return run_train(cfg, robot, ns.listen, install_stop_flag(), restart=restart, secure=ns.secure)


def _eval(ns: argparse.Namespace) -> int:
    from swarm.learn.evaluate import EvalConfig, figures_text, run_eval

    figures = run_eval(from_args(EvalConfig, ns))
    print(json.dumps(figures, indent=2) if ns.json else figures_text(figures))
    return 0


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


def _need_router(bus_cfg: BusConfig) -> None:
    """A command that joins a running fleet needs an endpoint (or multicast scouting)."""
    if not (bus_cfg.connect or bus_cfg.listen or bus_cfg.multicast):
        raise UsageError("--connect must name the fleet's router, e.g. tcp/127.0.0.1:7447")


def _need_foxglove(what: str) -> None:
    """UsageError naming ``what`` (a command or its option) unless the view extra is there."""
    try:
        import foxglove  # noqa: F401
    except ImportError as exc:
        raise UsageError(f"{what} needs foxglove-sdk: pip install -e '.[view]' ({exc})") from None


def _record(ns: argparse.Namespace) -> int:
    bus_cfg = from_args(BusConfig, ns)
    cfg: RecordConfig = from_args(ViewConfig if ns.command == "view" else RecordConfig, ns)
    arena = from_args(ArenaConfig, ns)
    _need_router(bus_cfg)
    _need_foxglove(f"swarm {ns.command}")
    from swarm.bus import Bus
    from swarm.runtime.record import lower_priority, recorded_formation, run_recorder
    from swarm.runtime.shutdown import install_stop_flag
    from swarm.tracking.calibration import load_option

    recorded_formation(cfg)  # a bad --formation, --obstacles or --calibration: one line
    parse_obstacles(arena.obstacles)
    pixels = load_option(cfg.calibration, "--calibration")
    lower_priority(cfg.priority)
    stop = install_stop_flag()
    with Bus(bus_cfg, ns.command, "cli") as bus:
        if cfg.view:
            print(
                f"swarm {ns.command}: serving the fleet to Foxglove at ws://{cfg.view}", flush=True
            )
        st = run_recorder(bus, cfg, stop, arena=arena, pixels=pixels)
    print(
        f"swarm {ns.command}: {st.written} messages, {st.images} images, {st.scenes} scene "
        f"updates, {st.dropped} malformed dropped, {st.missed} missed (gaps in sequence numbers)"
        + (f" -> {cfg.out}" if cfg.out else "")
    )
    return 0


def _replay(ns: argparse.Namespace) -> int:
    bus_cfg = from_args(BusConfig, ns)
    cfg = from_args(ReplayConfig, ns)
    _need_router(bus_cfg)
    if not Path(ns.file).is_file():
        raise UsageError(f"{ns.file}: no such recording")
    try:
        from swarm.runtime.replay import replay
    except ImportError as exc:
        raise UsageError(
            f"swarm replay needs the view extra: pip install -e '.[view]' ({exc})"
        ) from None
    from swarm.bus import Bus
    from swarm.runtime.shutdown import install_stop_flag

    stop = install_stop_flag()
    from mcap.exceptions import McapError

    with Bus(bus_cfg, "replay", "cli") as bus:
        try:
            st = replay(bus, ns.file, cfg, stop)
        except (McapError, OSError) as exc:  # not MCAP, or not readable
            raise UsageError(
                f"{ns.file}: not a readable recording ({type(exc).__name__}: {exc})"
            ) from None
    print(f"swarm replay: {st.published} messages published, {st.skipped} skipped")
    return 0


STOP_REPEATS = 5
"""``swarm stop`` sends its message this many times, 50 ms apart (a bridge that joins late or a
lost sample still gets one)."""


def _stop(ns: argparse.Namespace) -> int:
    import time

    from swarm.bus import Bus
    from swarm.messages import Stop

    bus_cfg = from_args(BusConfig, ns)
    _need_router(bus_cfg)
    with Bus(bus_cfg, "stop", "cli") as bus:
        pub = bus.publisher(bus.keys.stop(), Stop)
        bridges = bus.live_ids("bridge", timeout=1.0)
        for _ in range(STOP_REPEATS):
            pub.send(engaged=not ns.release, reason=ns.reason[:256])
            time.sleep(0.05)
    what = "released" if ns.release else "engaged"
    print(f"swarm stop: {what}; bridges listening: {', '.join(sorted(bridges)) or 'none'}")
    return 0 if bridges else 1


def _bench(ns: argparse.Namespace) -> int:
    from swarm import bench

    cfg: Any = from_args(_bench_kinds()[ns.bench][0], ns)
    if ns.bench == "bridge":
        from swarm.bench_bridge import bridge_table, run_bridge_bench
        from swarm.runtime.shutdown import install_stop_flag

        summary = run_bridge_bench(cfg, install_stop_flag())
        print(json.dumps(summary, indent=2) if ns.json else bridge_table(summary))
        return 0
    if ns.bench == "security":
        from swarm.bench_security import run_security_bench, security_table
        from swarm.runtime.shutdown import install_stop_flag

        summary = run_security_bench(cfg, install_stop_flag())
        print(json.dumps(summary, indent=2) if ns.json else security_table(summary))
        return 0
    if ns.bench == "follower":
        from swarm.bench_follower import follower_table, run_follower_bench

        data = run_follower_bench(cfg)
        print(follower_table(data))
        return 0
    if ns.bench == "train-scale":
        from swarm.bench_train_scale import run_train_scale_bench, train_scale_table
        from swarm.runtime.shutdown import install_stop_flag

        data = run_train_scale_bench(cfg, install_stop_flag())
        print(json.dumps(data, indent=2) if ns.json else train_scale_table(data))
        return 0 if all(r["ok"] and r["exit_code"] == 0 for r in data["runs"]) else 1
    if isinstance(cfg, bench.FormationBenchConfig | bench.ScaleBenchConfig):
        from swarm.runtime.shutdown import install_stop_flag

        stop = install_stop_flag()
        if isinstance(cfg, bench.FormationBenchConfig):
            summary = bench.run_formation_bench(cfg, stop)
        else:
            summary = bench.run_scale_bench(cfg, stop)
        print(json.dumps(summary, indent=2) if ns.json else bench.runs_table(summary))
        return 0 if all(r["ok"] for r in summary["runs"]) else 1
    if isinstance(cfg, bench.LearnerBenchConfig):
        print(bench.learner_table(bench.run_learner_bench(cfg)))
        return 0
    if isinstance(cfg, bench.ActorBenchConfig):
        print(bench.actor_table(bench.run_actor_bench(cfg)))
        return 0
    from swarm.tracking.bench import run_tracker_bench

    report = run_tracker_bench(cfg)
    if ns.json:
        print(json.dumps(report, indent=2))
    else:
        print(bench.tracker_table(report))
        print(f"report: {Path(cfg.out) / 'tracker.json'}")
    return 0


# ---- swarm hosts: one run's processes on several hosts (swarm/launch/hosts.py) ----


def _add_hosts_parser(sub: Any) -> None:
    hosts = sub.add_parser("hosts", help="run (or --print) a plan's processes on several hosts")
    hosts.add_argument(
        "plan", help="YAML/JSON plan: hosts, place, options (infra/hosts.example.yaml)"
    )
    hosts.add_argument("--print", action="store_true", help="print each process's command only")
    hosts.add_argument("--out", default="", help="report directory (default: runs/hosts-<time>)")


def _hosts(ns: argparse.Namespace) -> int:
    from swarm.launch import hosts

    plan = hosts.load_plan(ns.plan)
    out = ns.out or str(hosts.default_out(plan))
    if ns.print:
        placed, _ = hosts.place(plan, out)
        print(hosts.script(placed), end="")
        return 0
    from swarm.runtime.shutdown import install_stop_flag

    code, metrics = hosts.run_hosts(plan, out, install_stop_flag())
    if plan.run == "up":
        print(up_summary(plan.options.followers, metrics, out))
        if code:
            print(f"swarm hosts: error: {metrics.get('message')}", file=sys.stderr)
    return code


# ---- end of swarm hosts ----


def _plot(ns: argparse.Namespace) -> int:
    from swarm import formations
    from swarm.metrics import Recording
    from swarm.plot import plot_run

    run = Path(ns.run)
    if (run / "chaos.json").exists():  # swarm chaos --out
        from swarm.launch.chaos import RECOVERY_GOAL_S, STOP_GOAL_S
        from swarm.plot import plot_faults

        try:
            faults = load_file(run / "chaos.json")["faults"]
        except (OSError, ValueError, KeyError) as exc:
            raise UsageError(f"{run}/chaos.json: not a fault report ({exc})") from None
        if not faults:
            raise UsageError(f"{run}/chaos.json: no fault in the report")
        out = Path(ns.output) if ns.output else run / "faults.png"
        plot_faults(faults, out, STOP_GOAL_S, RECOVERY_GOAL_S, title=f"swarm chaos: {run.name}")
        print(out)
        return 0
    if (run / "scalars.csv").exists() or (run / "train.csv").exists():  # swarm train --out
        from swarm.bench_train_scale import read_scalars
        from swarm.plot import plot_training

        rows = read_scalars(run / "scalars.csv")
        train_rows = read_scalars(run / "train.csv")
        if not rows and not train_rows:
            raise UsageError(f"{run}/scalars.csv: no validation row yet")
        out = Path(ns.output) if ns.output else run / "training.png"
        plot_training(rows, out, title=f"swarm train: {run.name}", train_rows=train_rows)
        print(out)
        return 0
    try:
        rec = Recording.load(run / "truth.npz")
        metrics = load_file(run / "metrics.json")
    except (OSError, ValueError) as exc:
        raise UsageError(f"{run}: not a run directory written by swarm up --out ({exc})") from None
    form = formations.load(run / "formation.json")
    arena = metrics.get("config", {}).get("arena", {})
    size = (arena.get("arena_width", 2.5), arena.get("arena_height", 2.0))
    if ns.animate:
        from swarm.plot import plot_animation

        out = Path(ns.output) if ns.output else run / "run.gif"
        if out.suffix.lower() not in (".gif", ".mp4"):
            raise UsageError(f"--output: an animation is written as .gif or .mp4, got {out.name}")
        radius = metrics.get("config", {}).get("robot", {}).get("radius", 0.0365)
        cylinders = tuple(parse_obstacles(arena.get("obstacles", "")))
        plot_animation(rec, form, out, size, cylinders, radius)
    else:
        out = Path(ns.output) if ns.output else run / "run.png"
        cylinders = tuple(parse_obstacles(arena.get("obstacles", "")))
        plot_run(
            rec,
            form,
            out,
            size,
            cylinders,
            reach_s=metrics.get("reach_time_s"),
            start_s=metrics.get("start_sim_time_s"),
        )
    print(out)
    return 0


def calibrate_bridge_parser() -> argparse.ArgumentParser:
    """``swarm calibrate bridge``: a robot's heading offset and speed gain into the inventory."""
    p = _Parser(
        prog="swarm calibrate bridge",
        description="measure one robot's heading offset and speed gain (camera), or aim it by "
        "hand with its back LED; the result is written into the inventory",
    )
    p.add_argument("--inventory", required=True, help="the fleet's inventory file")
    p.add_argument("--robot", required=True, help="id of the robot to calibrate")
    p.add_argument(
        "--method",
        default="camera",
        choices=("camera", "aim"),
        help="camera (needs a tracker "
        "publishing pose/<robot>: swarm agent tracker) or aim (back LED, by eye)",
    )
    p.add_argument("--units", default="25,45", help="speed steps [Sphero speed units]")
    p.add_argument("--drive", type=float, default=1.5, help="length of each drive [s]")
    p.add_argument("--out", default="", help="inventory to write (default: --inventory)")
    p.add_argument("--log-level", default="WARNING", help="Python logging level")
    add_arguments(p, BusConfig)
    add_arguments(p, ArenaConfig)
    return p


def _calibrate_bridge(argv: list[str]) -> int:
    from swarm.bridge import inventory as inv
    from swarm.bridge.calibrate import CalibrationFailed, CalibrationRun, aim, calibrate_robot
    from swarm.bridge.link import LinkError, LinkStats, ble_adapter, tcp_adapter
    from swarm.bridge.sphero import SpheroRobot
    from swarm.bus import Bus
    from swarm.messages import Pose

    ns = calibrate_bridge_parser().parse_args(argv)
    logging.basicConfig(level=ns.log_level.upper(), format="%(asctime)s %(name)s: %(message)s")
    try:
        units = tuple(int(u) for u in ns.units.split(","))
    except ValueError:
        raise UsageError(f"--units must be integers like 25,45: {ns.units!r}") from None
    if not units or not all(1 <= u <= 255 for u in units):
        raise UsageError(f"--units must be in 1..255: {ns.units!r}")
    if not (0.2 <= ns.drive <= 10.0):
        raise UsageError(f"--drive must be in 0.2..10 s, got {ns.drive}")
    fleet = inv.load(ns.inventory)
    entry = fleet.entry(ns.robot)
    arena = from_args(ArenaConfig, ns)
    stats = LinkStats()
    endpoint = inv.tcp_endpoint(fleet.adapter)
    adapter = tcp_adapter(*endpoint, stats=stats) if endpoint else ble_adapter(stats=stats)
    try:
        robot = SpheroRobot(entry, adapter, stats)
    except (LinkError, TimeoutError) as exc:
        raise UsageError(f"--robot {ns.robot}: cannot connect to {entry.label}: {exc}") from None
    info: dict[str, Any] = {}
    try:
        if ns.method == "aim":

            def ask(heading: int) -> str:
                return input(
                    f"{ns.robot} turned to {heading} deg: degrees to turn further (clockwise), "
                    "or Enter when its back LED points to the world's -x: "
                )

            cal = aim(robot, ask)
        else:
            bus_cfg = from_args(BusConfig, ns)
            run = CalibrationRun(
                units=units,
                drive_s=ns.drive,
                center=(arena.arena_width / 2, arena.arena_height / 2),
            )
            with Bus(bus_cfg, "calibrate", ns.robot) as bus:
                sub = bus.subscribe(bus.keys.pose(ns.robot), Pose, capacity=8192)

                def poses() -> list[tuple[float, float, float]]:
                    return [(p.stamp, p.x, p.y) for _, p in sub.drain()]

                try:
                    cal, info = calibrate_robot(robot, poses, run)
                except CalibrationFailed as exc:
                    raise UsageError(f"--robot {ns.robot}: {exc}") from None
    finally:
        robot.close()
    out = ns.out or ns.inventory
    fleet.with_calibration(ns.robot, cal).save(out)
    speeds = ", ".join(f"{v:.3f}" for v in info.get("speeds_mps", []))
    print(
        f"{out}: {ns.robot} heading_offset_deg {cal.heading_offset_deg:.1f}, speed_per_mps "
        f"{cal.speed_per_mps:.1f}"
        + (f" (speeds {speeds} m/s at units {ns.units})" if speeds else "")
    )
    return 0


_COMMANDS: dict[str, Callable[[Any], None]] = {
    "up": _add_up_parser,
    "compose": _add_compose_parser,
    "chaos": _add_chaos_parser,
    "agent": _add_agent_parser,
    "train": _add_train_parser,
    "eval": _add_eval_parser,
    "calibrate": _add_calibrate_parser,
    "stop": _add_stop_parser,
    "record": _add_record_parser,
    "view": _add_view_parser,
    "replay": _add_replay_parser,
    "inspect": _add_inspect_parser,
    "bench": _add_bench_parsers,
    "hosts": _add_hosts_parser,
    "secure": _add_secure_parser,
    "fuzz": _add_fuzz_parser,
    "plot": _add_plot_parser,
}
"""Each command's parser builder, in the order ``swarm --help`` lists them."""


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``swarm`` console script."""
    raw = list(sys.argv[1:] if argv is None else argv)
    if raw[:2] == ["calibrate", "bridge"]:
        try:
            return _calibrate_bridge(raw[2:])
        except (ConfigError, UsageError) as exc:
            print(f"swarm calibrate bridge: error: {exc}", file=sys.stderr)
            return 2
    if len(raw) >= 2 and raw[0] == "agent":
        from swarm.launch.roles import ROLES

        if raw[1] in ROLES:
            return _agent_fast(raw[1], raw[2:])
    known = raw[0] if raw and raw[0] in _COMMANDS else None  # else the whole help or error
    parser = build_parser(known)
    ns = parser.parse_args(raw)
    ns.raw_argv = raw
    logging.basicConfig(level=ns.log_level.upper(), format="%(asctime)s %(name)s: %(message)s")
    handlers: dict[str, Callable[[argparse.Namespace], int]] = {
        "up": _up,
        "compose": _compose,
        "chaos": _chaos,
        "agent": _agent,
        "inspect": _inspect,
        "record": _record,
        "view": _record,
        "replay": _replay,
        "stop": _stop,
        "calibrate": _calibrate,
        "bench": _bench,
        "train": _train,
        "eval": _eval,
        "plot": _plot,
        "hosts": _hosts,
        "secure": _secure,
        "fuzz": _fuzz,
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
