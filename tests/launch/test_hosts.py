"""``swarm hosts``: plan files, placement, and the exact command of every process (pure)."""

from __future__ import annotations

import copy
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import yaml

from swarm import cli
from swarm.config import ConfigError
from swarm.launch import hosts
from swarm.launch.train import plan_train
from swarm.launch.up import plan
from swarm.learn.config import TrainConfig

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "infra" / "hosts.example.yaml"


def _data() -> dict[str, Any]:
    return {
        "run": "up",
        "port": 7500,
        "hosts": {
            "a": {"address": "10.0.0.1", "netns": "nsa"},
            "b": {"address": "pi-b.lab", "ssh": "pi@pi-b.lab", "swarm": "/opt/sw/bin/swarm"},
            "c": {"address": "192.0.2.3", "local": True, "swarm": "swarm"},
        },
        "place": {
            "router": "a",
            "simulator": "a",
            "tracker": "c",
            "leader": "b",
            "follower": ["a", "b"],
            "follower/f5": "c",
        },
        "options": {"followers": 5, "formation": "wedge", "spacing": 0.25, "duration": 12},
    }


def test_the_example_plan_places_every_process_in_its_namespace() -> None:
    placed, cfg = hosts.place(hosts.load_plan(EXAMPLE), "/tmp/out")
    where = {p.name: p.host.target for p in placed}
    assert where == {
        "router/router": "swn0h1",
        "simulator/sim": "swn0h2",
        "tracker/tracker": "swn0h2",
        "leader/leader": "swn0h3",
        "follower/f1": "swn0h3",
        "follower/f2": "swn0h3",
        "follower/f3": "swn0h4",
    }
    assert cfg.listen == "tcp/10.77.0.1:7447" and cfg.out == "/tmp/out"
    for p in placed:
        role = p.name.split("/")[0]
        assert p.argv[:4] == ("ip", "netns", "exec", p.host.target)
        assert p.argv[4:] == p.agent
        assert p.agent[1:3] == ("agent", role) and p.agent[0].endswith("swarm")
        if role == "router":
            assert "--listen=tcp/10.77.0.1:7447" in p.agent and "--mode=router" in p.agent
        else:
            assert "--connect=tcp/10.77.0.1:7447" in p.agent


def test_every_command_carries_the_options_that_swarm_up_plans() -> None:
    plan_ = hosts.parse_plan(_data())
    placed, cfg = hosts.place(plan_, "runs/x")
    _, procs = plan(cfg, str(Path(cfg.out) / "calibration.json"))
    assert [p.name for p in placed] == [p.name for p in procs]
    for got, want in zip(placed, procs, strict=True):
        assert got.agent[len(got.host.swarm) + 2 :] == want.argv[3:]
    assert cfg.listen == "tcp/10.0.0.1:7500" and Path(cfg.out).is_absolute()
    assert cfg.followers == 5 and cfg.formation == "wedge" and cfg.duration == 12.0


def test_a_role_over_several_hosts_is_split_into_contiguous_groups() -> None:
    placed, _ = hosts.place(hosts.parse_plan(_data()), "out")
    host = {p.name: p.host.name for p in placed}
    # 4 followers by role over [a, b] (f5 is placed by name): f1, f2 on a; f3, f4 on b.
    assert [host[f"follower/f{i}"] for i in range(1, 6)] == ["a", "a", "b", "b", "c"]
    assert [hosts._group(i, 5, 2) for i in range(5)] == [0, 0, 0, 1, 1]
    assert [hosts._group(i, 2, 3) for i in range(2)] == [0, 1]
    assert [hosts._group(i, 7, 3) for i in range(7)] == [0, 0, 0, 1, 1, 2, 2]


def test_ssh_and_local_commands() -> None:
    placed, _ = hosts.place(hosts.parse_plan(_data()), "out")
    by = {p.name: p for p in placed}
    local = by["tracker/tracker"]
    assert local.argv == local.agent and local.agent[:3] == ("swarm", "agent", "tracker")
    remote = by["leader/leader"]
    assert remote.agent[:3] == ("/opt/sw/bin/swarm", "agent", "leader")
    assert remote.argv[:-2] == ("ssh", *hosts.SSH_OPTIONS, "pi@pi-b.lab")
    assert remote.argv[-2] == "--"
    words = shlex.split(remote.argv[-1])  # what the remote login shell runs
    assert words[:4] == ["sh", "-c", hosts.REMOTE_WRAPPER, "sh"]
    assert words[4] == "env" and "PYTHONUNBUFFERED=1" in words and "OMP_NUM_THREADS=1" in words
    assert tuple(words[4 + 1 + len(hosts.CHILD_ENV) :]) == remote.agent
    assert "--connect=tcp/10.0.0.1:7500" in remote.agent
    assert remote.launch == (sys.executable, "-m", "swarm.launch.hosts", "relay", *remote.argv)
    assert local.launch == local.argv and by["router/router"].launch == by["router/router"].argv


def test_the_relay_types_ctrl_c_for_the_supervisor_s_sigint() -> None:
    # A stand-in for ssh -tt: it must run with SIGINT ignored (so the supervisor's SIGINT to
    # the process group does not end it) and get Ctrl-C on its input instead.
    fake_ssh = (
        "import signal, sys\n"
        "assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN\n"
        "print('ready', flush=True)\n"
        "sys.exit(5 if sys.stdin.buffer.read(1) == b'\\x03' else 1)\n"
    )
    argv = [sys.executable, "-m", "swarm.launch.hosts", "relay", sys.executable, "-c", fake_ssh]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, start_new_session=True, cwd=REPO)
    try:
        assert proc.stdout is not None and proc.stdout.readline() == b"ready\n"
        os.killpg(proc.pid, signal.SIGINT)  # what the supervisor sends
        assert proc.wait(timeout=10) == 5
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


@pytest.mark.parametrize(
    ("on_sigint", "on_sigterm", "status"),
    [
        ("sys.exit(7)", "sys.exit(9)", 7),  # stops on SIGINT
        ("None", "sys.exit(9)", 9),  # ignores SIGINT, stops on SIGTERM
        ("None", "None", 128 + 9),  # ignores both: SIGKILL
    ],
)
def test_the_remote_wrapper_turns_a_hangup_into_sigint_then_escalates(
    on_sigint: str, on_sigterm: str, status: int
) -> None:
    # What runs behind ssh, run here: when ssh ends the remote terminal hangs up (SIGHUP); the
    # process itself must get SIGINT (its clean stop), then SIGTERM if it stays, and its exit
    # status must come back.
    child = (
        "import signal, sys, time\n"
        "assert signal.getsignal(signal.SIGHUP) == signal.SIG_IGN\n"
        f"signal.signal(signal.SIGINT, lambda *a: {on_sigint})\n"
        f"signal.signal(signal.SIGTERM, lambda *a: {on_sigterm})\n"
        "print('ready', flush=True)\n"
        "time.sleep(30)\n"
    )
    script = hosts.remote_wrapper(sigint_timeout=0.5, sigterm_timeout=0.5)
    argv = ["sh", "-c", script, "sh", sys.executable, "-c", child]
    proc = subprocess.Popen(
        argv, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, start_new_session=True
    )
    try:
        assert proc.stdout is not None and proc.stdout.readline() == b"ready\n"
        t0 = time.monotonic()
        os.kill(proc.pid, signal.SIGHUP)
        assert proc.wait(timeout=10) == status
        assert time.monotonic() - t0 < 5
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def test_a_training_plan_places_learner_and_actors() -> None:
    data = {
        "run": "train",
        "hosts": {
            "h1": {"address": "10.1.0.1", "netns": "n1"},
            "h2": {"address": "10.1.0.2", "netns": "n2"},
            "h3": {"address": "10.1.0.3", "netns": "n3"},
        },
        "place": {"router": "h1", "learner": "h1", "actor": ["h2", "h3"]},
        "options": {"actors": 2, "n_envs": 32, "steps": 1000, "robot": {"speed": 0.1}},
    }
    plan_ = hosts.parse_plan(data)
    placed, cfg = hosts.place(plan_, "/tmp/t")
    assert [(p.name, p.host.name) for p in placed] == [
        ("router/router", "h1"),
        ("learner/train", "h1"),
        ("actor/actor0", "h2"),
        ("actor/actor1", "h3"),
    ]
    assert isinstance(cfg, TrainConfig) and cfg.out == "/tmp/t" and cfg.n_envs == 32
    assert plan_.robot.speed == 0.1
    want = plan_train(cfg, "tcp/10.1.0.1:7447", robot=plan_.robot)
    for got, (name, argv) in zip(placed, want, strict=True):
        assert got.name == name and got.agent[len(got.host.swarm) + 2 :] == tuple(argv[3:])
    assert "--index=1" in placed[3].agent and "--robot-speed=0.1" in placed[3].agent


def test_the_script_has_one_comment_and_one_command_per_process() -> None:
    placed, _ = hosts.place(hosts.load_plan(EXAMPLE), "/tmp/out")
    lines = hosts.script(placed).splitlines()
    assert len(lines) == 2 * len(placed)
    assert lines[0] == "# router/router on h1 (netns swn0h1, 10.77.0.1)"
    assert shlex.split(lines[1]) == list(placed[0].argv)


def _mutate(path: str, value: Any) -> dict[str, Any]:
    data = copy.deepcopy(_data())
    node = data
    keys = path.split(".")
    for k in keys[:-1]:
        node = node[k]
    if value is _DELETE:
        del node[keys[-1]]
    else:
        node[keys[-1]] = value
    return data


_DELETE = object()


@pytest.mark.parametrize(
    ("path", "value", "message"),
    [
        ("run", "chaos", "run: must be up or train"),
        ("port", 70000, "port: must be an integer in 1..65535"),
        ("port", True, "port: must be an integer"),
        ("colour", "red", "colour: unknown field"),
        ("hosts", [], "hosts: must be a mapping"),
        ("hosts.a.address", "not an address!", "hosts.a.address: an IP address or host name"),
        ("hosts.a.address", _DELETE, "hosts.a.address: an IP address or host name"),
        ("hosts.a.ssh", "pi@a", "hosts.a: give exactly one of ssh, netns, local (got 2)"),
        ("hosts.a.netns", _DELETE, "hosts.a: give exactly one of ssh, netns, local (got 0)"),
        ("hosts.a.netns", 3, "hosts.a.netns: must be a non-empty string"),
        ("hosts.b.ssh", "pi@b; rm -rf /", "hosts.b.ssh: must be host or user@host"),
        ("hosts.c.local", "yes", "hosts.c.local: must be true"),
        ("hosts.a.user", "pi", "hosts.a.user: unknown field"),
        ("hosts.a.swarm", "", "hosts.a.swarm: the command that runs swarm there"),
        ("place.leader", "z", "place.leader: unknown host 'z'"),
        ("place.follower", ["a", "z"], "place.follower[1]: unknown host 'z'"),
        ("place.pilot", "a", "place.pilot: not a role"),
        ("place.follower/f5", ["a", "b"], "place.follower/f5: one host"),
        ("place.tracker", _DELETE, "place: no host for tracker/tracker (add 'tracker: HOST')"),
        ("place.router", _DELETE, "place.router: no host for the router"),
        ("place.router", ["a", "b"], "place.router: the router runs on one host"),
        ("place.learner", "a", "place.learner: no such process in this up run"),
        ("place.follower/f9", "a", "place.follower/f9: no such process in this up run"),
        ("options.followers", 0, "options: --followers must be in 1..200, got 0"),
        ("options.followers", "many", "options: followers"),
        ("options.flock", 3, "options: unknown option 'flock'"),
        ("options.listen", "tcp/0.0.0.0:1", "options.listen: set by swarm hosts"),
        ("options.robot", {"speed": "fast"}, "options: robot: speed"),
    ],
)
def test_a_bad_plan_is_one_line_naming_the_field(path: str, value: Any, message: str) -> None:
    with pytest.raises(ConfigError) as info:
        hosts.place(hosts.parse_plan(_mutate(path, value)), "out")
    text = str(info.value)
    assert "\n" not in text
    assert text.startswith(message), text


def test_cli_print_and_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    good = tmp_path / "plan.yaml"
    good.write_text(yaml.safe_dump(_data()))
    assert cli.main(["hosts", str(good), "--print", "--out", str(tmp_path / "o")]) == 0
    out = capsys.readouterr().out
    assert sum(line.startswith("# ") for line in out.splitlines()) == 9  # 4 + 5 followers
    assert "ip netns exec nsa " in out
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(_mutate("hosts.b.address", "b@b")))
    assert cli.main(["hosts", str(bad), "--print"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert err.startswith(f"swarm hosts: error: {bad}: hosts.b.address: an IP address")
    missing = tmp_path / "none.yaml"
    assert cli.main(["hosts", str(missing), "--print"]) == 2
    assert "cannot read" in capsys.readouterr().err
