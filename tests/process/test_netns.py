"""Several hosts on one machine: network namespaces (infra/netns.py) and ``swarm hosts``.

Each namespace is a host with its own address; every process is started by ``swarm hosts`` as
``ip netns exec <host> swarm agent ROLE ... --connect tcp/<router host>:<port>``, so the run's
traffic crosses veths and a bridge between hosts, as between machines. Needs root.
"""

from __future__ import annotations

import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest
import yaml

from swarm.bus import Bus
from swarm.config import BusConfig
from swarm.keys import process_of
from swarm.messages import Status
from swarm.policy.modelio import load_model
from tests.conftest import finish

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[2]


def _load_netns() -> ModuleType:
    spec = importlib.util.spec_from_file_location("infra_netns", REPO / "infra" / "netns.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


netns = _load_netns()
_reason = netns.unavailable()
if _reason:
    pytest.skip(f"no network namespaces: {_reason}", allow_module_level=True)


def _leftovers(prefix: str) -> list[str]:
    namespaces, links = netns._leftovers(prefix)
    return [*namespaces, *links]


@pytest.fixture
def net4() -> Iterator[Any]:
    with netns.hosts(4) as net:
        yield net
    assert _leftovers(net.prefix) == []


def _swarm_hosts(plan: dict[str, Any], tmp_path: Path) -> tuple[subprocess.Popen[bytes], Path]:
    path = tmp_path / "plan.yaml"
    path.write_text(yaml.safe_dump(plan))
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "swarm", "hosts", str(path), "--out", str(out)]
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True
    )
    return proc, out


def _wait_processes(out: Path, proc: subprocess.Popen[bytes], timeout: float) -> dict[str, int]:
    path = out / "processes.json"
    deadline = time.monotonic() + timeout
    while not path.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.1)
    assert path.exists(), "the run never came up"
    return dict(json.loads(path.read_text()))


def _stop(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()


def _namespace_of(pid: int) -> str:
    return subprocess.run(
        ["ip", "netns", "identify", str(pid)], capture_output=True, text=True
    ).stdout.strip()


def _hosts(net: Any, n: int) -> dict[str, Any]:
    return {f"h{i}": {"address": net.address(i), "netns": net.ns(i)} for i in range(1, n + 1)}


def _four_host_formation(net: Any, options: dict[str, Any]) -> dict[str, Any]:
    """Router on h1, simulator and tracker on h2, the leader and the first followers on h3, the
    rest on h4."""
    return {
        "run": "up",
        "hosts": _hosts(net, 4),
        "place": {
            "router": "h1",
            "simulator": "h2",
            "tracker": "h2",
            "leader": "h3",
            "follower": ["h3", "h4"],
        },
        "options": options,
    }


def test_a_formation_on_four_hosts(tmp_path: Path, net4: Any) -> None:
    plan = _four_host_formation(net4, {"followers": 3, "duration": 20, "seed": 1, "quiet": True})
    proc, out = _swarm_hosts(plan, tmp_path)
    try:
        pids = _wait_processes(out, proc, 60)
        where = {name: _namespace_of(pid) for name, pid in pids.items()}
        assert where == {
            "router/router": net4.ns(1),
            "simulator/sim": net4.ns(2),
            "tracker/tracker": net4.ns(2),
            "leader/leader": net4.ns(3),
            "follower/f1": net4.ns(3),
            "follower/f2": net4.ns(3),
            "follower/f3": net4.ns(4),
        }
        rc, stdout, stderr = finish(proc, 60)
    finally:
        _stop(proc)
    assert rc == 0, stderr[-3000:]
    router = f"tcp/{net4.address(1)}:7447"
    placed = json.loads((out / "hosts.json").read_text())
    for name, p in placed.items():
        assert p["argv"][:4] == ["ip", "netns", "exec", where[name]]
        assert p["agent"][1:3] == ["agent", name.split("/")[0]]
        assert (f"--listen={router}" if name == "router/router" else f"--connect={router}") in (
            p["agent"]
        )
    m = json.loads((out / "metrics.json").read_text())
    assert m["ok"], m["message"]
    for name, e in m["processes"].items():
        assert e["returncode"] == 0 and e["signal_sent"] == "SIGINT", (name, e)
    # The same bound as one host's (tests/process/test_up.py).
    assert m["collisions"] == 0
    assert all(m["reach_time_s"][f] is not None for f in ("f1", "f2", "f3")), m["reach_time_s"]
    assert m["formation_error_m"]["mean"] < 0.05
    assert m["min_separation_m"] > 2 * 0.0365
    assert m["ticks"] > 0 and m["latency_ms"]["samples"] > 0 and m["dropped_messages"] == 0
    assert m["interval"]["ended_early"] is None
    print(f"formation error on 4 hosts: {m['formation_error_m']}")  # shown with pytest -s
    assert "formation error" in stdout


def test_training_on_three_hosts(tmp_path: Path, net4: Any) -> None:
    plan = {
        "run": "train",
        "hosts": _hosts(net4, 3),
        "place": {"router": "h1", "learner": "h1", "actor": ["h2", "h3"]},
        "options": {
            "model": "reach",
            "actors": 2,
            "n_envs": 32,
            "learning_starts": 2000,
            "eval_every_s": 3,
            "eval_episodes": 20,
            "checkpoint_every_s": 2,
            "replay_capacity": 20000,
            "steps": 60000,
        },
    }
    proc, out = _swarm_hosts(plan, tmp_path)
    steps: dict[str, float] = {}
    try:
        pids = _wait_processes(out, proc, 60)
        assert {name: _namespace_of(pid) for name, pid in pids.items()} == {
            "router/router": net4.ns(1),
            "learner/train": net4.ns(1),
            "actor/actor0": net4.ns(2),
            "actor/actor1": net4.ns(3),
        }
        # Each actor's experience comes from its own host: watch their statuses to the end.
        probe = BusConfig(connect=(f"tcp/{net4.address(1)}:7447",))
        with Bus(probe, "test", "probe") as bus:
            statuses = bus.subscribe(bus.keys.status("actor"), Status, capacity=256)
            while proc.poll() is None:
                time.sleep(0.2)
                for key, st in statuses.drain():
                    steps[process_of(key)] = st.counters.get("env_steps", 0.0)
        rc, _, stderr = finish(proc, 60)
    finally:
        _stop(proc)
    assert rc == 0, stderr[-3000:]
    assert steps.get("actor/actor0", 0) > 0 and steps.get("actor/actor1", 0) > 0, steps
    summary = json.loads((out / "summary.json").read_text())
    assert summary["env_steps"] >= 60000 and summary["updates"] > 0
    _, card = load_model(out / "model.safetensors")
    assert card["train"]["actors"] == 2 and card["env_steps"] >= 2000
    assert json.loads((out / "hosts.json").read_text())["actor/actor1"]["host"] == "h3"


SSHD = Path("/usr/sbin/sshd")


@pytest.fixture
def sshd(tmp_path: Path, net4: Any) -> Iterator[tuple[str, str]]:
    """An sshd in host 4 (key login as root, its own keys and config in ``tmp_path``); yields
    the ssh target and the ssh options that reach it."""
    if not SSHD.exists():
        pytest.skip("no sshd (openssh-server) on this machine")
    keys = tmp_path / "ssh"
    keys.mkdir(mode=0o700)
    for name in ("host", "id"):
        subprocess.run(
            ["ssh-keygen", "-q", "-t", "ed25519", "-N", "", "-f", str(keys / name)], check=True
        )
    (keys / "authorized_keys").write_text((keys / "id.pub").read_text())
    config = keys / "sshd_config"
    config.write_text(
        f"ListenAddress {net4.address(4)}\nHostKey {keys / 'host'}\n"
        f"AuthorizedKeysFile {keys / 'authorized_keys'}\nPermitRootLogin prohibit-password\n"
        "PasswordAuthentication no\nStrictModes no\nUsePAM no\nPidFile none\n"
    )
    Path("/run/sshd").mkdir(exist_ok=True)  # sshd's privilege separation directory
    argv = net4.exec_argv(4, [str(SSHD), "-D", "-e", "-f", str(config)])
    proc = subprocess.Popen(argv, stderr=subprocess.DEVNULL, start_new_session=True)
    options = (
        f"-i {keys / 'id'} -o StrictHostKeyChecking=no -o UserKnownHostsFile=/dev/null "
        "-o LogLevel=ERROR"
    )
    try:
        target = f"root@{net4.address(4)}"
        probe = ["ssh", "-o", "BatchMode=yes", "-o", "ConnectTimeout=2", *options.split()]
        deadline = time.monotonic() + 10
        while subprocess.run([*probe, target, "true"], capture_output=True).returncode != 0:
            assert time.monotonic() < deadline and proc.poll() is None, "sshd did not start"
            time.sleep(0.2)
        yield target, options
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=10)


def test_a_follower_over_ssh(tmp_path: Path, net4: Any, sshd: tuple[str, str]) -> None:
    target, options = sshd
    hosts = _hosts(net4, 3)
    swarm = str(Path(sys.executable).parent / "swarm")
    hosts["h4"] = {"address": net4.address(4), "ssh": target, "ssh_options": options}
    hosts["h4"]["swarm"] = swarm
    place: dict[str, Any] = {"router": "h1", "simulator": "h1", "tracker": "h1", "leader": "h2"}
    place["follower"] = ["h3", "h4"]  # f1 on h3, f2 over ssh on h4
    plan = {
        "run": "up",
        "hosts": hosts,
        "place": place,
        "options": {"followers": 2, "duration": 8, "quiet": True, "strict": False},
    }
    proc, out = _swarm_hosts(plan, tmp_path)
    try:
        _wait_processes(out, proc, 60)
        remote = subprocess.run(["ip", "netns", "pids", net4.ns(4)], capture_output=True, text=True)
        args = [Path(f"/proc/{pid}/cmdline").read_bytes() for pid in remote.stdout.split()]
        assert any(b"agents.follower" in a and b"--id=f2" in a for a in args), args
        rc, _, stderr = finish(proc, 60)
    finally:
        _stop(proc)
    assert rc == 0, stderr[-3000:]
    placed = json.loads((out / "hosts.json").read_text())["follower/f2"]
    assert placed["argv"][0] == "ssh"
    assert placed["launch"][1:] == ["-m", "swarm.launch.hosts", "relay", *placed["argv"]]
    m = json.loads((out / "metrics.json").read_text())
    # Stopped by the supervisor's SIGINT, typed as Ctrl-C on the remote terminal: a clean stop
    # whose exit status came back through ssh.
    f2 = m["processes"]["follower/f2"]
    assert (f2["returncode"], f2["signal_sent"], f2["unexpected"]) == (0, "SIGINT", False), f2
    assert "follower/f2" in m["control_processes"] and m["collisions"] == 0
    remote = subprocess.run(["ip", "netns", "pids", net4.ns(4)], capture_output=True, text=True)
    assert len(remote.stdout.split()) == 1  # only sshd's listener is left on host 4


def _owner(code: str) -> subprocess.Popen[bytes]:
    """A Python process that makes 2 hosts with netns.hosts and prints the prefix."""
    path = str(REPO / "infra" / "netns.py")
    script = (
        "import importlib.util, sys, time\n"
        f"spec = importlib.util.spec_from_file_location('n', {path!r})\n"
        "netns = importlib.util.module_from_spec(spec); sys.modules['n'] = netns\n"
        "spec.loader.exec_module(netns)\n"
        f"{code}\n"
    )
    return subprocess.Popen(
        [sys.executable, "-c", script],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,  # the SIGTERM's traceback
        start_new_session=True,
    )


def _prefix(proc: subprocess.Popen[bytes]) -> str:
    assert proc.stdout is not None
    return proc.stdout.readline().decode().strip()


def test_hosts_are_removed_on_sigterm_and_after_a_crash() -> None:
    hold = (
        "with netns.hosts(2) as net:\n"
        "    subprocess = __import__('subprocess')\n"
        "    sleeper = subprocess.Popen(net.exec_argv(2, ['sleep', '60']))\n"
        "    print(net.prefix, flush=True)\n"
        "    time.sleep(60)\n"
    )
    proc = _owner(hold)
    prefix = ""
    try:
        prefix = _prefix(proc)
        assert len(_leftovers(prefix)) >= 3  # 2 namespaces, bridge, veths
        os.kill(proc.pid, signal.SIGTERM)
        proc.wait(timeout=20)
        assert _leftovers(prefix) == []  # and the sleeper in host 2 was ended with it
        # A crash (SIGKILL): what it left is stale, and down --stale removes it.
        proc = _owner(hold)
        prefix = _prefix(proc)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        assert len(_leftovers(prefix)) >= 3 and prefix in netns.stale()
        removed = netns.down_stale()
        assert f"{prefix}h1" in removed and _leftovers(prefix) == []
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        if prefix and _leftovers(prefix):
            with netns._lock():
                netns.down(prefix)


def test_names_fit_interfaces_and_parallel_runs_get_their_own_subnets() -> None:
    with netns.hosts(1) as a, netns.hosts(1) as b:
        assert a.prefix != b.prefix and a.subnet != b.subnet
        for net in (a, b):
            assert len(f"{net.prefix}v{netns.MAX_HOSTS}") <= 15 and len(net.bridge) <= 15
            out = subprocess.run(
                net.exec_argv(1, ["ip", "-o", "addr", "show"]),
                capture_output=True,
                text=True,
                check=True,
            ).stdout
            assert f"{net.address(1)}/24" in out and "127.0.0.1/8" in out  # eth0 and lo up
            route = subprocess.run(
                net.exec_argv(1, ["ip", "route"]), capture_output=True, text=True, check=True
            ).stdout
            assert "default" not in route  # a host reaches only its own subnet
    assert _leftovers(a.prefix) == [] and _leftovers(b.prefix) == []


def test_a_host_cut_off_stops_its_robot_and_rejoins(tmp_path: Path, net4: Any) -> None:
    """swarm chaos cuts h4's link (f2 runs there) for 2 s and restores it."""
    plan = _four_host_formation(net4, {"followers": 2, "seed": 1})
    path = tmp_path / "plan.yaml"
    path.write_text(yaml.safe_dump(plan))
    out = tmp_path / "chaos"
    cmd = [sys.executable, "-m", "swarm", "chaos", "--hosts", str(path), "--out", str(out)]
    cmd += ["--faults", "cut:h4", "--at", "8", "--outage", "2", "--after", "3"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
    assert proc.returncode in (0, 1), proc.stderr[-3000:]
    (row,) = json.loads((out / "chaos.json").read_text())["faults"]
    assert row["fault"] == "cut:h4" and row["collisions"] == 0, row
    assert set(row["stop_s"]) == {"f2"}  # f2's commands stop reaching the simulator on h2
    assert row["stop_s"]["f2"] is not None and row["stop_s"]["f2"] < 1.5, row
    assert row["moving_again_s"]["f2"] is not None, row  # back once the link is
    links = subprocess.run(
        ["ip", "netns", "exec", net4.ns(4), "ip", "-br", "link", "show", "eth0"],
        capture_output=True,
        text=True,
    ).stdout
    assert "UP" in links  # restored


def test_the_scale_bench_runs_over_hosts(tmp_path: Path, net4: Any) -> None:
    """swarm bench scale --hosts: each count's processes on the plan's hosts, the followers
    split over two of them, the plan's own options kept."""
    options = {"followers": 3, "seed": 1, "tracker": {"sense_range": 2.5}}
    plan = _four_host_formation(net4, options)
    path = tmp_path / "plan.yaml"
    path.write_text(yaml.safe_dump(plan))
    out = tmp_path / "bench"
    cmd = [sys.executable, "-m", "swarm", "bench", "scale", "--hosts", str(path)]
    cmd += ["--followers", "2,4", "--duration", "6", "--out", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    # 1: no count "held" (6 s is too short for every follower to reach): the runs are the point
    assert proc.returncode in (0, 1), proc.stderr[-3000:]
    summary = json.loads((out / "scale.json").read_text())
    assert [r["followers"] for r in summary["runs"]] == [2, 4]
    for row in summary["runs"]:
        assert row["hosts"] == str(path)
        assert row["ticks"] > 0 and row["latency_ms"]["samples"] > 0, row
        placed = json.loads((Path(row["report"]) / "hosts.json").read_text())
        where = {name: p["argv"][3] for name, p in placed.items()}
        n = row["followers"]
        followers = [where[f"follower/f{i}"] for i in range(1, n + 1)]
        assert followers == [net4.ns(3)] * (n // 2) + [net4.ns(4)] * (n - n // 2)
        assert where["router/router"] == net4.ns(1) and where["tracker/tracker"] == net4.ns(2)
        config = json.loads((Path(row["report"]) / "metrics.json").read_text())["config"]
        assert config["followers"] == n and config["formation"] == "grid"
        assert config["tracker"]["sense_range"] == 2.5  # the plan's option stands
