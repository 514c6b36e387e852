"""compose.yaml's services, each started from its own command as a real process on loopback.

Docker is not available here: the container network is replaced by a free 127.0.0.1 port (the
router's ``--listen`` and everyone's ``--connect=tcp/router:7447`` point there), the image's
``swarm`` by this venv's. What is checked: each service comes up with its config (its
liveliness token appears), the router's healthcheck, what happens when a service starts before
the router (it fails at once, so compose's ``restart: on-failure`` retries it), distinct slots
for replicas of the actor service, and a clean stop on SIGINT and on SIGTERM.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml

from swarm.bus import Bus
from swarm.config import BusConfig
from swarm.launch.compose import CONNECT, LISTEN, PORT
from swarm.launch.roles import ROLES, add_role_arguments, parse_role
from swarm.messages import Truth

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[2]
SWARM = str(Path(sys.executable).parent / "swarm")


def services() -> dict[str, Any]:
    data: dict[str, Any] = yaml.safe_load((REPO / "compose.yaml").read_text())
    return dict(data["services"])


def local(cmd: list[str], endpoint: str) -> list[str]:
    """A service's command on this machine: this venv's swarm, the router at ``endpoint``."""
    assert cmd[0] == "swarm"
    out = [SWARM, *cmd[1:]]
    swapped = [a.replace(CONNECT, endpoint).replace(LISTEN, endpoint) for a in out]
    assert swapped != out, f"no router endpoint in {cmd}"
    return swapped


def sections(cmd: list[str]) -> dict[str, Any]:
    """A service's config sections, parsed with its role's parser (as ``swarm agent`` does)."""
    parser = argparse.ArgumentParser(exit_on_error=False)
    add_role_arguments(parser, cmd[2])
    assert cmd[2] in ROLES
    return parse_role(cmd[2], parser.parse_args(cmd[3:]))[1]


def healthcheck(endpoint: str) -> list[str]:
    test = services()["router"]["healthcheck"]["test"]
    assert test[:2] == ["CMD", "python"]
    port = endpoint.rsplit(":", 1)[1]
    return [sys.executable, *(a.replace(str(PORT), port) for a in test[2:])]


def wait_for(cond: Callable[[], bool], timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.05)
    return False


class Services:
    """Processes started from service commands, each in its own process group, logs in a folder."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.procs: dict[str, subprocess.Popen[bytes]] = {}

    def start(self, name: str, argv: list[str]) -> subprocess.Popen[bytes]:
        env = dict(os.environ, PYTHONUNBUFFERED="1", OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
        log = (self.folder / f"{name}.log").open("wb")
        proc = subprocess.Popen(
            argv,
            cwd=self.folder,
            env=env,
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        log.close()
        self.procs[name] = proc
        return proc

    def log(self, name: str) -> str:
        return (self.folder / f"{name}.log").read_text(errors="replace")

    def stop(self, name: str, sig: signal.Signals, timeout: float = 30.0) -> int:
        proc = self.procs[name]
        os.killpg(proc.pid, sig)
        try:
            return proc.wait(timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"{name} did not stop on {sig.name}:\n{self.log(name)}") from None

    def kill_all(self) -> None:
        for proc in self.procs.values():
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()


@pytest.fixture
def running(tmp_path: Path) -> Any:
    s = Services(tmp_path)
    yield s
    s.kill_all()


def alive_keys(endpoint: str, want: set[str], procs: Services, timeout: float) -> set[str]:
    """Wait until every ``<role>/<id>`` of ``want`` has its liveliness token up; the set up."""
    with Bus(BusConfig(connect=(endpoint,)), "test", "probe") as bus:
        watch = bus.watch_liveliness(bus.keys.alive())
        prefix = bus.keys.alive("x", "y").rsplit("/", 2)[0] + "/"

        def up() -> bool:
            watch.poll()
            for name, p in procs.procs.items():
                assert p.poll() is None, f"{name} exited {p.returncode}:\n{procs.log(name)}"
            return want <= {k.removeprefix(prefix) for k in watch.alive}

        ok = wait_for(up, timeout)
        seen = {k.removeprefix(prefix) for k in watch.alive}
    assert ok, f"missing {sorted(want - seen)}; up: {sorted(seen)}"
    return seen


def test_the_formation_services_start_in_any_order_and_stop_cleanly(
    running: Services, endpoint: str
) -> None:
    svc = services()
    # Before the router: the healthcheck fails, and a service fails at once with one line
    # (exit 1), which compose's restart: on-failure retries.
    assert subprocess.run(healthcheck(endpoint), capture_output=True).returncode != 0
    early = running.start("leader-early", local(svc["leader"]["command"], endpoint))
    assert early.wait(30) == 1
    assert "cannot open a Zenoh client session" in running.log("leader-early")
    del running.procs["leader-early"]

    running.start("router", local(svc["router"]["command"], endpoint))
    assert wait_for(
        lambda: subprocess.run(healthcheck(endpoint), capture_output=True).returncode == 0, 20
    ), running.log("router")
    robots = [n for n in svc if n not in ("router", "learner", "actor")]
    for name in robots:
        running.start(name, local(svc[name]["command"], endpoint))
    want = {"router/router", "simulator/sim", "tracker/tracker", "leader/leader"}
    want |= {f"follower/{f}" for f in ("f1", "f2", "f3")}
    alive_keys(endpoint, want, running, 90)

    # A sanity check of the running config: the leader drives on its fitted circle (the exact
    # agreement of --leader-start, the path and the offsets is tests/launch/test_compose.py's).
    leader = sections(svc["leader"]["command"])["leader"]
    assert leader.trajectory == "circle"
    (cx, cy), radius = leader.resolved_center, leader.resolved_size
    with Bus(BusConfig(connect=(endpoint,)), "test", "truth") as bus:
        truth = bus.latest(bus.keys.truth("leader"), Truth)
        got: list[Truth] = []

        def arrived() -> bool:
            msg = truth.poll()
            if msg is not None:
                got.append(msg)
            return bool(got)

        assert wait_for(arrived, 20), "no truth/leader from the simulator"
    assert abs(math.hypot(got[0].x - cx, got[0].y - cy) - radius) < 0.03, got[0]

    # Stop: half on SIGINT (Ctrl-C), half on SIGTERM (docker stop), the router last.
    for i, name in enumerate(robots):
        sig = signal.SIGINT if i % 2 == 0 else signal.SIGTERM
        assert running.stop(name, sig) == 0, f"{name} on {sig.name}:\n{running.log(name)}"
    assert running.stop("router", signal.SIGTERM) == 0, running.log("router")


def test_the_train_profile_replicas_take_distinct_actor_ids(
    running: Services, endpoint: str
) -> None:
    svc = services()
    running.start("router", local(svc["router"]["command"], endpoint))
    assert wait_for(
        lambda: subprocess.run(healthcheck(endpoint), capture_output=True).returncode == 0, 20
    ), running.log("router")
    running.start("learner", local(svc["learner"]["command"], endpoint))
    # Two replicas of the one actor service: the same command, started together.
    actor = local(svc["actor"]["command"], endpoint)
    running.start("actor-1", actor)
    running.start("actor-2", actor)
    want = {"router/router", "learner/train", "actor/actor0", "actor/actor1"}
    seen = alive_keys(endpoint, want, running, 90)
    assert not any(k.startswith("claim/") for k in seen), seen  # claims are gone once taken
    for name in ("actor-1", "actor-2"):
        assert running.stop(name, signal.SIGTERM) == 0, running.log(name)
    assert running.stop("learner", signal.SIGINT, timeout=120) == 0, running.log("learner")
    assert (running.folder / "runs" / "train-reach" / "summary.json").is_file()
    assert running.stop("router", signal.SIGINT) == 0, running.log("router")
