"""The role registry: every process role, its entry point and its config sections, in one table.

A role is one OS process kind (router, simulator, tracker, leader, follower, recorder, learner,
actor, ...).
Its entry point is a module of ``agents/`` run as ``python -m agents.<role>``, whose ``main``
takes the Zenoh options and one keyword argument per config section:
``main(bus, *, <section>=<config>, ..., stop=None)``. Everything that starts a role reads this
table: ``swarm agent ROLE`` (:func:`add_role_arguments`, :func:`parse_role`), the agents' own
``__main__`` (:func:`run_role`), and the launchers ``swarm up`` and ``swarm train``
(:func:`role_argv`), so a role's options are spelled out once. Adding a role is one
:data:`ROLES` entry plus its module in ``agents/``.

Section classes are named by import path and loaded when first needed, so that a robot process
(a follower) loads only its own sections and never the training package.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NoReturn

from swarm.config import (
    BusConfig,
    ConfigError,
    add_arguments,
    from_args,
    from_mapping,
    load_file,
    to_argv,
)


@dataclass(frozen=True)
class Section:
    """One config section of a role: a config-file section, a dataclass and an option prefix."""

    name: str
    """Section name in a ``--config`` file, and the keyword of the role's ``main``."""
    path: str
    """``"module:Class"`` of the frozen config dataclass."""
    prefix: str = ""
    """Prefix of its command-line options (``robot-``: ``--robot-speed``)."""

    @property
    def cls(self) -> type:
        """The config dataclass (imported on first use)."""
        module, _, name = self.path.partition(":")
        cls: type = getattr(importlib.import_module(module), name)
        return cls


@dataclass(frozen=True)
class Role:
    """One process role."""

    name: str
    """Role name: ``swarm agent <name>``, ``alive/<name>/<id>``, ``status/<name>/<id>``."""
    module: str
    """Entry-point module, run as ``python -m <module>``."""
    sections: tuple[Section, ...]
    """Config sections, in the order of the role's options."""
    help: str
    """One line for ``swarm agent --help``."""


_ARENA = Section("arena", "swarm.config:ArenaConfig")
_ROBOT = Section("robot", "swarm.robot:RobotSpec", "robot-")
_TRAIN = Section("train", "swarm.learn.config:TrainConfig")

ROLES: dict[str, Role] = {
    r.name: r
    for r in (
        Role(
            "router",
            "agents.router",
            (_ARENA, _ROBOT, Section("record", "swarm.config:RouterRecordConfig", "record-")),
            "the Zenoh router that a run's processes connect to (and optionally its recorder)",
        ),
        Role(
            "simulator",
            "agents.simulator",
            (
                _ARENA,
                _ROBOT,
                Section("sim", "swarm.config:SimConfig"),
                Section("camera_model", "swarm.camera.model:CameraModel", "camera-"),
                Section("render", "swarm.config:RenderConfig", "render-"),
            ),
            "the PyBullet simulator: commands in, ground truth (and camera frames) out",
        ),
        Role(
            "tracker",
            "agents.tracker",
            (
                _ARENA,
                _ROBOT,
                Section("tracker", "swarm.config:TrackerConfig"),
                Section("detect", "swarm.config:DetectorConfig", "detect-"),
                Section("sort", "swarm.config:SortConfig", "sort-"),
                Section("kf", "swarm.config:RobotFilterConfig", "kf-"),
                Section("identify", "swarm.config:IdentifyConfig", "identify-"),
            ),
            "the tracker: each robot's pose and local measurements, from truth or a camera",
        ),
        Role(
            "leader",
            "agents.leader",
            (_ROBOT, Section("leader", "swarm.config:LeaderConfig")),
            "the leader: a PID position controller on its trajectory",
        ),
        Role(
            "follower",
            "agents.follower",
            (_ROBOT, Section("follower", "swarm.config:FollowerConfig")),
            "one follower: its own sense message in, one of 8 headings out",
        ),
        Role(
            "bridge",
            "agents.bridge",
            (Section("bridge", "swarm.bridge.config:BridgeConfig"),),
            "the Sphero bridge: cmd/led in, Sphero API packets out over Bluetooth LE or TCP",
        ),
        Role(
            "sphero-emulator",
            "agents.sphero_emulator",
            (Section("emulator", "swarm.bridge.config:EmulatorConfig"),),
            "emulated Spheros: spherov2's TCP adapter protocol in, robot motion to the simulator",
        ),
        Role(
            "recorder",
            "agents.recorder",
            (_ARENA, _ROBOT, Section("record", "swarm.config:RecordConfig")),
            "the recorder: every message of the fleet into an MCAP file that Foxglove opens",
        ),
        Role(
            "learner",
            "agents.learner",
            (_ROBOT, _TRAIN),
            "the Ape-X learner: experience in, Double-DQN updates, parameters out",
        ),
        Role(
            "actor",
            "agents.actor",
            (_ROBOT, _TRAIN, Section("slot", "swarm.learn.config:ActorSlot")),
            "an Ape-X actor: its own vector env, prioritized experience out",
        ),
    )
}
"""Every role, by name."""


def role(name: str) -> Role:
    """The role called ``name``; ConfigError naming the known ones otherwise."""
    try:
        return ROLES[name]
    except KeyError:
        raise ConfigError(f"unknown role {name!r}: one of {', '.join(ROLES)}") from None


def role_argv(name: str, bus: BusConfig, sections: Mapping[str, Any]) -> list[str]:
    """The command line that starts role ``name`` with ``bus`` and ``sections`` (pure).

    Only values that differ from each dataclass's defaults are written; a section left out of
    ``sections`` runs with its defaults.

    Raises:
        ConfigError: an unknown role, or a section the role does not have.
    """
    r = role(name)
    known = {s.name for s in r.sections}
    unknown = set(sections) - known
    if unknown:
        raise ConfigError(f"role {name} has no section {sorted(unknown)[0]!r}")
    argv = [sys.executable, "-m", r.module, *to_argv(bus)]
    for s in r.sections:
        if s.name in sections:
            argv += to_argv(sections[s.name], s.prefix)
    return argv


def add_role_arguments(parser: argparse.ArgumentParser, name: str) -> None:
    """Add ``--config``, the Zenoh options and every section's options of role ``name``."""
    r = role(name)
    names = ", ".join(["bus", *(s.name for s in r.sections)])
    parser.add_argument("--config", help=f"JSON/YAML file with sections {names}")
    add_arguments(parser, BusConfig)
    for s in r.sections:
        add_arguments(parser, s.cls, s.prefix)


def config_section(
    cls: type, data: Mapping[str, Any], ns: argparse.Namespace, name: str, prefix: str = ""
) -> Any:
    """Section ``name`` of a config file (``data``), overridden by the command line ``ns``."""
    raw = data.get(name, {})
    if not isinstance(raw, dict):
        raise ConfigError(f"--config: section {name!r} must be a mapping")
    base: Any = from_mapping(cls, raw, f"--config [{name}]")
    return from_args(cls, ns, prefix, base=base)


def parse_role(name: str, ns: argparse.Namespace) -> tuple[BusConfig, dict[str, Any]]:
    """The Zenoh options and the sections of role ``name`` from parsed options ``ns``.

    Raises:
        ConfigError: a bad value or file (one line naming the option).
    """
    r = role(name)
    path = getattr(ns, "config", None)
    data = load_file(path) if path else {}
    unknown = set(data) - {"bus", *(s.name for s in r.sections)}
    if unknown:
        raise ConfigError(f"--config: role {name} has no section {sorted(unknown)[0]!r}")
    bus = config_section(BusConfig, data, ns, "bus")
    sections = {s.name: config_section(s.cls, data, ns, s.name, s.prefix) for s in r.sections}
    return bus, sections


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


def run_role(name: str, main: Callable[..., int], argv: Sequence[str] | None = None) -> int:
    """Parse the command line of role ``name`` and run its ``main``: the agents' ``__main__``.

    A bad option or file is one line on stderr naming it, exit status 2; a Zenoh error that
    prevents joining the network is one line, exit status 1.
    """
    import logging

    from swarm.bus import BusError

    prog = f"swarm agent {name}"
    parser = _Parser(prog=prog, description=role(name).help)
    parser.add_argument("--log-level", default="WARNING", help="Python logging level")
    add_role_arguments(parser, name)
    ns = parser.parse_args(argv)
    logging.basicConfig(level=ns.log_level.upper(), format="%(asctime)s %(name)s: %(message)s")
    try:
        bus, sections = parse_role(name, ns)
        return main(bus, **sections)
    except ConfigError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except BusError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 1
