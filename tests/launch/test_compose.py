"""compose.yaml: generated from swarm up's plan, every service a valid ``swarm agent`` command."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from swarm import cli, trajectory
from swarm.config import ConfigError
from swarm.launch.compose import CONNECT, LISTEN, agent_command, compose_yaml, services
from swarm.launch.roles import ROLES, add_role_arguments, parse_role
from swarm.launch.up import ARENA_MARGIN_M, UpConfig, plan

REPO = Path(__file__).resolve().parents[2]
COMPOSE = REPO / "compose.yaml"


def load() -> dict[str, Any]:
    data: dict[str, Any] = yaml.safe_load(COMPOSE.read_text())
    return data


def parse(cmd: list[str]) -> tuple[str, Any, dict[str, Any]]:
    """Parse a service's command with its role's own parser (as ``swarm agent ROLE`` does)."""
    assert cmd[:2] == ["swarm", "agent"], cmd
    role = cmd[2]
    assert role in ROLES, cmd
    parser = argparse.ArgumentParser(prog=f"swarm agent {role}", exit_on_error=False)
    parser.add_argument("--log-level", default="WARNING")
    add_role_arguments(parser, role)
    ns = parser.parse_args(cmd[3:])
    bus, sections = parse_role(role, ns)
    return role, bus, sections


def test_the_committed_compose_yaml_is_the_generated_one() -> None:
    # Regenerate with: swarm compose --output compose.yaml
    assert COMPOSE.read_text() == compose_yaml(UpConfig())


def test_swarm_compose_writes_it(tmp_path: Path) -> None:
    out = tmp_path / "compose.yaml"
    assert cli.main(["compose", "--output", str(out)]) == 0
    assert out.read_text() == COMPOSE.read_text()
    assert cli.main(["compose", "--camera", "synthetic", "--output", str(out)]) == 2
    assert cli.main(["compose", "--actors", "0", "--output", str(out)]) == 2


def test_every_service_is_a_valid_swarm_agent_command() -> None:
    data = load()
    svc = data["services"]
    assert set(svc) == {"router", "simulator", "tracker", "leader", "f1", "f2", "f3"} | {
        "learner",
        "actor",
    }
    roles = {}
    for name, s in svc.items():
        role, bus, _ = parse(s["command"])
        roles[name] = role
        if role == "router":
            assert bus.mode == "router" and bus.listen == (LISTEN,)
        else:
            assert bus.mode == "client" and bus.connect == (CONNECT,), name
    assert roles["f1"] == roles["f2"] == roles["f3"] == "follower"
    assert roles["learner"] == "learner" and roles["actor"] == "actor"


def test_commands_are_the_plan_of_swarm_up() -> None:
    # Same options as swarm up's processes, only the router endpoint differs.
    _, procs = plan(UpConfig(listen=LISTEN))
    svc = services(UpConfig())
    for p in procs:
        role, ident = p.name.split("/")
        name = ident if role == "follower" else role
        local = agent_command(p.argv)
        assert [a.replace(CONNECT, "tcp/127.0.0.1:7447") for a in svc[name]] == local, name


def test_leader_path_start_and_offsets_agree() -> None:
    svc = load()["services"]
    _, _, sim = parse(svc["simulator"]["command"])
    _, _, lead = parse(svc["leader"]["command"])
    leader = lead["leader"]
    path = trajectory.make(leader.trajectory, leader.resolved_size, leader.resolved_center)
    start, _ = path.reference(0.0, leader.speed)
    np.testing.assert_allclose(sim["sim"].leader_start, start, atol=1e-12)
    assert sim["sim"].robots == ("leader", "f1", "f2", "f3")
    form, _ = plan(UpConfig())  # its slots as assigned by the simulated starts
    offsets = {}
    for fid in ("f1", "f2", "f3"):
        _, _, f = parse(svc[fid]["command"])
        assert f["follower"].id == fid and f["follower"].follow == "leader"
        offsets[fid] = f["follower"].offset
    nominal = zip(form.ids, form.offsets, strict=True)
    assert offsets == {fid: (float(o[0]), float(o[1])) for fid, o in nominal}
    # Every target point stays in the arena on the whole path.
    arena = sim["arena"]
    pts = np.array([path.sample(s)[0] for s in np.linspace(0, path.length, 400)])
    targets = pts[:, None, :] + np.array([(0.0, 0.0), *offsets.values()])[None]
    assert targets[..., 0].min() >= ARENA_MARGIN_M - 1e-9
    assert targets[..., 1].min() >= ARENA_MARGIN_M - 1e-9
    assert targets[..., 0].max() <= arena.arena_width - ARENA_MARGIN_M + 1e-9
    assert targets[..., 1].max() <= arena.arena_height - ARENA_MARGIN_M + 1e-9


def test_start_order_healthcheck_and_restart() -> None:
    svc = load()["services"]
    router = svc["router"]
    assert router["healthcheck"]["test"][0] == "CMD"
    assert router["ports"] == ["7447:7447"]
    for name, s in svc.items():
        assert s["restart"] == "on-failure", name
        if name != "router":
            assert s["depends_on"] == {"router": {"condition": "service_healthy"}}, name


def test_train_profile_and_scalable_actor() -> None:
    svc = load()["services"]
    for name in ("learner", "actor"):
        assert svc[name]["profiles"] == ["train"], name
        assert svc[name]["build"]["args"] == {"EXTRAS": "[train]"}
        assert svc[name]["image"] == "swarm-train:latest"
    for name in ("router", "simulator", "tracker", "leader", "f1"):
        assert "profiles" not in svc[name] and svc[name]["image"] == "swarm:latest"
        assert "args" not in svc[name]["build"]
    _, _, learner = parse(svc["learner"]["command"])
    _, _, actor = parse(svc["actor"]["command"])
    assert actor["slot"].auto_index  # replicas of one command take distinct slots
    assert actor["train"] == learner["train"] and actor["train"].actors == 4
    assert actor["robot"] == learner["robot"]
    assert svc["learner"]["volumes"] == ["./runs:/opt/swarm/runs"]


def test_other_runs_follow_their_options() -> None:
    svc = services(UpConfig(followers=5, formation="wedge", trajectory="square"), actors=2)
    assert [n for n in svc if n.startswith("f")] == ["f1", "f2", "f3", "f4", "f5"]
    _, _, sim = parse(svc["simulator"])
    _, _, lead = parse(svc["leader"])
    leader = lead["leader"]
    assert leader.trajectory == "square"
    path = trajectory.make("square", leader.resolved_size, leader.resolved_center)
    np.testing.assert_allclose(sim["sim"].leader_start, path.reference(0.0, leader.speed)[0])
    assert parse(svc["actor"])[2]["train"].actors == 2
    with pytest.raises(ConfigError, match="camera truth"):
        services(UpConfig(camera="synthetic"))
