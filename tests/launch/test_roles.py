"""The role registry: one table that the agents, ``swarm agent``, ``swarm up`` and ``swarm train``
all read."""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import inspect
import sys
from typing import Any

import pytest

from swarm.config import BusConfig, ConfigError, FollowerConfig
from swarm.launch.roles import ROLES, add_role_arguments, parse_role, role_argv, run_role
from swarm.robot import RobotSpec


@pytest.mark.parametrize("name", sorted(ROLES))
def test_each_roles_main_takes_exactly_its_sections(name: str) -> None:
    """The table and the entry points agree: main(bus, *, <one keyword per section>, stop)."""
    role = ROLES[name]
    module = importlib.import_module(role.module)
    params = inspect.signature(module.main).parameters
    keywords = {p for p, v in params.items() if v.kind is inspect.Parameter.KEYWORD_ONLY}
    assert keywords == {s.name for s in role.sections} | {"stop"}
    assert next(iter(params)) == "bus_cfg"
    assert "run_role" in inspect.getsource(module)  # its __main__ parses through the table


def _parse(name: str, argv: list[str]) -> tuple[BusConfig, dict[str, Any]]:
    parser = argparse.ArgumentParser()
    add_role_arguments(parser, name)
    return parse_role(name, parser.parse_args(argv))


@pytest.mark.parametrize("name", sorted(ROLES))
def test_role_argv_round_trips_through_the_roles_own_parser(name: str) -> None:
    role = ROLES[name]
    changed: dict[str, Any] = {}
    for s in role.sections:
        cfg = s.cls()
        if s.name == "robot":
            cfg = RobotSpec(speed=0.15, control_hz=25.0)
        changed[s.name] = cfg
    bus = BusConfig(connect=("tcp/127.0.0.1:7999",), fleet="lab")
    argv = role_argv(name, bus, changed)
    assert argv[:3] == [sys.executable, "-m", role.module]
    got_bus, got = _parse(name, argv[3:])
    assert got_bus == bus and got == changed


def test_follower_options_come_with_their_section_prefixes() -> None:
    argv = role_argv(
        "follower",
        BusConfig(),
        {"robot": RobotSpec(speed=0.2), "follower": FollowerConfig(id="f7", policy="baseline")},
    )
    assert "--robot-speed=0.2" in argv and "--id=f7" in argv and "--policy=baseline" in argv


def test_unknown_roles_and_sections_are_errors_naming_them() -> None:
    with pytest.raises(ConfigError, match="drone"):
        role_argv("drone", BusConfig(), {})
    with pytest.raises(ConfigError, match="'train'"):
        role_argv("follower", BusConfig(), {"train": object()})


def test_a_config_file_fills_sections_and_the_command_line_overrides(tmp_path) -> None:
    path = tmp_path / "f.yaml"
    path.write_text("bus:\n  fleet: lab\nrobot:\n  speed: 0.1\nfollower:\n  id: f3\n")
    bus, sections = _parse("follower", ["--config", str(path), "--robot-speed", "0.11"])
    assert bus.fleet == "lab"
    assert sections["robot"].speed == 0.11 and sections["follower"].id == "f3"
    path.write_text("tracker:\n  camera: truth\n")
    with pytest.raises(ConfigError, match="no section 'tracker'"):
        _parse("follower", ["--config", str(path)])


def test_run_role_reports_a_bad_option_in_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    called: list[dict[str, Any]] = []

    def main(bus_cfg: BusConfig, **sections: Any) -> int:
        called.append(sections)
        return 0

    assert run_role("follower", main, ["--offset", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith("swarm agent follower: error:") and "--offset" in err
    assert not called
    assert run_role("follower", main, ["--id", "f2", "--robot-speed", "0.1"]) == 0
    assert called[0]["follower"].id == "f2" and called[0]["robot"].speed == 0.1
    assert dataclasses.is_dataclass(called[0]["robot"])
