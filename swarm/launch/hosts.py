"""``swarm hosts``: one run's processes placed on several hosts, from one plan file.

A plan file (YAML or JSON) names the hosts, how to reach each (``ssh: user@host``, ``netns:
NAME`` for a Linux network namespace on this machine, or ``local: true``) and the address the
others reach it by; it places each role, or single process, on a host; and it holds the run's
options, the same as ``swarm up``'s (``run: up``) or ``swarm train``'s (``run: train``)::

    run: up
    port: 7447
    hosts:
      h1: {address: 10.77.0.1, netns: swn0h1}
      h2: {address: 192.0.2.12, ssh: pi@192.0.2.12, swarm: /opt/swarm/.venv/bin/swarm}
    place: {router: h1, simulator: h1, tracker: h1, leader: h2, follower: [h1, h2]}
    options: {followers: 4, duration: 30}

The processes are the ones ``swarm up`` or ``swarm train`` would start
(:func:`swarm.launch.up.plan`, :func:`swarm.launch.train.plan_train`, built from the role
registry), with the router listening
on ``tcp/<router host's address>:<port>`` and every other process connecting there. Each is
started as ``swarm agent ROLE ...`` on its host: through ``ip netns exec NS``, through ``ssh``
(see :func:`ssh_argv`), or here. The run itself, its supervision and its reports are
``swarm up``'s and ``swarm train``'s (:func:`~swarm.launch.up.run_up`,
:func:`~swarm.launch.train.run_train`); this launcher only says where and how each process starts,
and writes ``hosts.json`` (each process's host and command). Nothing runs on a host but the
processes themselves: no daemon.
"""

from __future__ import annotations

import dataclasses
import ipaddress
import re
import shlex
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import Any, TextIO

from swarm.config import ConfigError, from_mapping, load_file
from swarm.launch.local import Wrap, write_json
from swarm.launch.roles import ROLES
from swarm.learn.config import TrainConfig
from swarm.robot import RobotSpec

RUN_KINDS = ("up", "train")
"""What a plan runs: a formation (``swarm up``'s options) or a training (``swarm train``'s)."""
VIAS = ("ssh", "netns", "local")
"""How a host is reached."""
CHILD_ENV = {
    "PYTHONUNBUFFERED": "1",
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
}
"""Environment set for a process started over ssh (what :func:`~swarm.launch.local.child_env`
sets for a local one, which ``ip netns exec`` passes on)."""
SSH_OPTIONS = ("-tt", "-o", "BatchMode=yes", "-o", "ServerAliveInterval=5")
"""ssh options of every remote process: a terminal on the remote side, so that the process
learns when ssh ends (SIGHUP, turned into SIGINT by :data:`REMOTE_WRAPPER`), no password
prompts, and a dead connection noticed within about 15 s."""


def remote_wrapper(sigint_timeout: float = 5.0, sigterm_timeout: float = 3.0) -> str:
    """``sh -c`` script around a remote process (its arguments are the command).

    It runs the process with SIGHUP ignored. When ssh ends (the supervisor's SIGINT, SIGTERM or
    SIGKILL to the local ssh hangs up the remote terminal) or the script gets SIGINT/SIGTERM,
    it sends the process SIGINT, the roles' clean stop, then SIGTERM after ``sigint_timeout``
    [s] and SIGKILL ``sigterm_timeout`` [s] later if it is still there: the supervisor's own
    escalation, done on the remote host. It exits with the process's status.
    """
    escalate = (
        f"kill -INT $p 2>/dev/null; (sleep {sigint_timeout:g}; kill -TERM $p 2>/dev/null; "
        f'sleep {sigterm_timeout:g}; kill -KILL $p 2>/dev/null) & trap "" HUP INT TERM'
    )
    return (
        f"trap '' HUP; \"$@\" & p=$!; trap '{escalate}' HUP INT TERM; s=0; "
        "while kill -0 $p 2>/dev/null; do wait $p; s=$?; done; exit $s"
    )


REMOTE_WRAPPER = remote_wrapper()
"""The script that :func:`ssh_argv` runs a remote process in (:func:`remote_wrapper`)."""

_HOSTNAME = re.compile(
    r"^(?=.{1,253}$)[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?(\.[A-Za-z0-9-]+)*$"
)
_NAME = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")
_SSH_TARGET = re.compile(r"^([A-Za-z0-9_.-]+@)?[A-Za-z0-9_.:-]+$")


@dataclass(frozen=True)
class Host:
    """One host of a plan and how to start a process on it."""

    name: str
    """The host's name in the plan file."""
    address: str
    """IP address or DNS name by which the other hosts reach it (the router's is dialled)."""
    via: str
    """How it is reached: ``ssh``, ``netns`` or ``local``."""
    target: str = ""
    """``user@host`` for ssh, the namespace's name for netns, empty for local."""
    swarm: tuple[str, ...] = ("swarm",)
    """The command that runs ``swarm`` on that host (e.g. a venv's ``bin/swarm``)."""
    ssh_options: tuple[str, ...] = ()
    """Extra ssh arguments for this host (``-i KEY``, ``-p PORT``, ``-F FILE``)."""


@dataclass(frozen=True)
class HostsPlan:
    """A parsed plan file: hosts, placement rules and the run's options."""

    run: str
    """``up`` (a formation) or ``train`` (Ape-X training)."""
    hosts: Mapping[str, Host]
    """Every host, by name."""
    place: Mapping[str, tuple[str, ...]]
    """Role or ``"<role>/<id>"`` -> host names; a role over several hosts splits its processes
    into contiguous groups, one per host (f1, f2 on the first; f3, f4 on the second)."""
    port: int
    """TCP port of the router on its host."""
    options: Any
    """:class:`~swarm.launch.up.UpConfig` (run up) or :class:`~swarm.learn.config.TrainConfig`."""
    robot: RobotSpec = dataclasses.field(default_factory=RobotSpec)
    """The robot spec of a training run (a formation run has its own in ``options.robot``)."""


@dataclass(frozen=True)
class Placed:
    """One process of a plan: where it runs and the exact commands."""

    name: str
    """``"<role>/<id>"``."""
    host: Host
    agent: tuple[str, ...]
    """``swarm agent ROLE ...`` as it runs on its host."""
    argv: tuple[str, ...]
    """The command that starts it from this machine, as typed in a terminal (``agent``,
    behind ssh or ``ip netns exec``)."""
    launch: tuple[str, ...]
    """What the launcher runs: ``argv``, through :func:`relay_ssh` for an ssh host."""


def default_swarm() -> tuple[str, ...]:
    """``swarm`` of this Python's environment when it has one (for local and netns hosts)."""
    here = Path(sys.executable).parent / "swarm"
    return (str(here),) if here.exists() else ("swarm",)


def load_plan(path: str | Path) -> HostsPlan:
    """Read and check a plan file.

    Raises:
        ConfigError: one line naming the file and the bad field (``hosts.h2.address: ...``).
    """
    data = load_file(path)
    try:
        return parse_plan(data)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def parse_plan(data: Mapping[str, Any]) -> HostsPlan:
    """A :class:`HostsPlan` from a plan file's mapping (pure).

    Raises:
        ConfigError: one line naming the bad field.
    """
    unknown = set(data) - {"run", "port", "hosts", "place", "options"}
    if unknown:
        raise ConfigError(
            f"{sorted(unknown)[0]}: unknown field (known: run, port, hosts, place, options)"
        )
    run = data.get("run", "up")
    if run not in RUN_KINDS:
        raise ConfigError(f"run: must be up or train, got {run!r}")
    port = data.get("port", 7447)
    if isinstance(port, bool) or not isinstance(port, int) or not 1 <= port <= 65535:
        raise ConfigError(f"port: must be an integer in 1..65535, got {port!r}")
    raw_hosts = data.get("hosts")
    if not isinstance(raw_hosts, dict) or not raw_hosts:
        raise ConfigError("hosts: must be a mapping of host name -> {address, ssh|netns|local}")
    hosts = {str(k): _host(str(k), v) for k, v in raw_hosts.items()}
    raw_place = data.get("place")
    if not isinstance(raw_place, dict) or not raw_place:
        raise ConfigError("place: must be a mapping of role (or role/id) -> host or [hosts]")
    place = {str(k): _placement(str(k), v, hosts) for k, v in raw_place.items()}
    raw_options = data.get("options", {})
    if not isinstance(raw_options, dict):
        raise ConfigError("options: must be a mapping of the run's options")
    options, robot = _options(run, raw_options)
    return HostsPlan(run, hosts, place, port, options, robot)


def _host(name: str, raw: Any) -> Host:
    where = f"hosts.{name}"
    if not _NAME.match(name):
        raise ConfigError(f"{where}: a host name is 1-64 letters, digits, '_', '.', '-'")
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: must be a mapping {{address, ssh|netns|local}}")
    unknown = set(raw) - {"address", "swarm", "ssh_options", *VIAS}
    if unknown:
        raise ConfigError(
            f"{where}.{sorted(unknown)[0]}: unknown field "
            "(known: address, ssh, netns, local, swarm, ssh_options)"
        )
    address = raw.get("address")
    if not isinstance(address, str) or not _is_address(address):
        raise ConfigError(f"{where}.address: an IP address or host name is needed, got {address!r}")
    vias = [v for v in VIAS if v in raw and raw[v] not in (None, False)]
    if len(vias) != 1:
        raise ConfigError(f"{where}: give exactly one of ssh, netns, local (got {len(vias)})")
    via = vias[0]
    target = raw[via]
    if via == "local":
        if target is not True:
            raise ConfigError(f"{where}.local: must be true, got {target!r}")
        target = ""
    elif not isinstance(target, str) or not target:
        raise ConfigError(f"{where}.{via}: must be a non-empty string, got {target!r}")
    elif via == "ssh" and not _SSH_TARGET.match(target):
        raise ConfigError(f"{where}.ssh: must be host or user@host, got {target!r}")
    elif via == "netns" and not _NAME.match(target):
        raise ConfigError(f"{where}.netns: not a namespace name: {target!r}")
    swarm_raw = raw.get("swarm")
    if swarm_raw is None:
        swarm = ("swarm",) if via == "ssh" else default_swarm()
    elif isinstance(swarm_raw, str) and shlex.split(swarm_raw):
        swarm = tuple(shlex.split(swarm_raw))
    else:
        raise ConfigError(f"{where}.swarm: the command that runs swarm there, got {swarm_raw!r}")
    opts_raw = raw.get("ssh_options", "")
    if not isinstance(opts_raw, str) or (opts_raw and via != "ssh"):
        raise ConfigError(f"{where}.ssh_options: a string of ssh arguments, for an ssh host only")
    return Host(name, address, via, str(target), swarm, tuple(shlex.split(opts_raw)))


def _is_address(text: str) -> bool:
    try:
        ipaddress.ip_address(text)
        return True
    except ValueError:
        return bool(_HOSTNAME.match(text))


def _placement(key: str, raw: Any, hosts: Mapping[str, Host]) -> tuple[str, ...]:
    where = f"place.{key}"
    role_name = key.split("/", 1)[0]
    if role_name not in ROLES or key.count("/") > 1:
        raise ConfigError(f"{where}: not a role ({', '.join(ROLES)}) or role/id")
    names = raw if isinstance(raw, list) else [raw]
    if not names or ("/" in key and len(names) != 1):
        raise ConfigError(f"{where}: one host{'' if '/' in key else ' or a list of hosts'}")
    for i, h in enumerate(names):
        if not isinstance(h, str) or h not in hosts:
            at = f"{where}[{i}]" if isinstance(raw, list) else where
            raise ConfigError(f"{at}: unknown host {h!r} (hosts: {', '.join(hosts)})")
    return tuple(names)


def _options(run: str, raw: dict[str, Any]) -> tuple[Any, RobotSpec]:
    for key in ("listen", "out"):
        if key in raw:
            raise ConfigError(
                f"options.{key}: set by swarm hosts (the router's host and port, --out)"
            )
    if run == "up":
        from swarm.launch.up import UpConfig

        return _from_mapping(UpConfig, raw), RobotSpec()
    robot_raw = raw.get("robot", {})
    if not isinstance(robot_raw, dict):
        raise ConfigError("options.robot: must be a mapping of robot spec fields")
    rest = {k: v for k, v in raw.items() if k != "robot"}
    return _from_mapping(TrainConfig, rest), _from_mapping(RobotSpec, robot_raw, "options.robot")


def _from_mapping(cls: type, raw: dict[str, Any], where: str = "options") -> Any:
    try:
        return from_mapping(cls, raw, where)
    except ConfigError as exc:
        text = str(exc)
        raise ConfigError(text if text.startswith(where) else f"{where}: {text}") from None


def router_endpoint(plan: HostsPlan, router: Host) -> str:
    """``tcp/<address>:<port>`` of the router's host (an IPv6 address in brackets)."""
    address = router.address
    if ":" in address:
        address = f"[{address}]"
    return f"tcp/{address}:{plan.port}"


def processes(plan: HostsPlan, out: str | Path) -> tuple[list[tuple[str, tuple[str, ...]]], Any]:
    """Every process of the run in start order, as ``swarm up``/``swarm train`` would start it
    on this machine (``(name, argv)``), with the router on its host; and the run's config as
    run (``UpConfig`` or ``TrainConfig`` with ``listen``/``out`` set).

    Raises:
        ConfigError: no host for the router, or the options do not make a run.
    """
    router_hosts = plan.place.get("router/router") or plan.place.get("router")
    if not router_hosts:
        raise ConfigError("place.router: no host for the router")
    if len(router_hosts) != 1:
        raise ConfigError("place.router: the router runs on one host")
    listen = router_endpoint(plan, plan.hosts[router_hosts[0]])
    out = str(Path(out).resolve())
    if plan.run == "up":
        from swarm.launch.up import plan as plan_up

        cfg = dataclasses.replace(plan.options, listen=listen, out=out)
        _, procs = plan_up(cfg, str(Path(out) / "calibration.json"))
        return [(p.name, p.argv) for p in procs], cfg
    from swarm.launch.train import plan_train

    cfg = dataclasses.replace(plan.options, out=out)
    return [(n, tuple(a)) for n, a in plan_train(cfg, listen, robot=plan.robot)], cfg


def assign(plan: HostsPlan, names: Sequence[str]) -> dict[str, Host]:
    """The host of each process ``names`` (``"<role>/<id>"``), by the plan's placement rules.

    A process's own entry wins over its role's; a role placed on a list of hosts is split into
    contiguous groups in start order, as even as possible (earlier hosts take one more).

    Raises:
        ConfigError: a process with no host, or a placement that names no process of the run.
    """
    out: dict[str, Host] = {}
    by_role: dict[str, list[str]] = {}
    for name in names:
        if name in plan.place:
            out[name] = plan.hosts[plan.place[name][0]]
        else:
            by_role.setdefault(name.split("/", 1)[0], []).append(name)
    for role_name, members in by_role.items():
        hosts = plan.place.get(role_name)
        if not hosts:
            raise ConfigError(f"place: no host for {members[0]} (add '{role_name}: HOST')")
        for i, name in enumerate(members):
            out[name] = plan.hosts[hosts[_group(i, len(members), len(hosts))]]
    known = set(names) | {n.split("/", 1)[0] for n in names}
    for key in plan.place:
        if key not in known:
            raise ConfigError(f"place.{key}: no such process in this {plan.run} run")
    return out


def _group(i: int, n: int, k: int) -> int:
    """Which of ``k`` contiguous groups item ``i`` of ``n`` falls in (earlier groups larger)."""
    size, extra = divmod(n, k)
    edge = extra * (size + 1)
    return i // (size + 1) if i < edge else extra + (i - edge) // max(size, 1)


def agent_argv(host: Host, name: str, argv: Sequence[str]) -> tuple[str, ...]:
    """``swarm agent ROLE <options>`` on ``host`` for a process planned as ``argv``
    (``python -m agents.<role> <options>``, from :func:`~swarm.launch.roles.role_argv`)."""
    role_name = name.split("/", 1)[0]
    module = ROLES[role_name].module
    if list(argv[1:3]) != ["-m", module]:
        raise ValueError(f"{name}: expected a command line python -m {module} ..., got {argv!r}")
    return (*host.swarm, "agent", role_name, *argv[3:])


def ssh_argv(target: str, agent: Sequence[str], options: Sequence[str] = ()) -> tuple[str, ...]:
    """``ssh ... [OPTIONS] TARGET -- 'sh -c WRAPPER sh env K=V ... swarm agent ...'`` (see
    :func:`remote_wrapper`: the remote process gets SIGINT when ssh ends)."""
    env = [f"{k}={v}" for k, v in CHILD_ENV.items()]
    remote = shlex.join(["sh", "-c", REMOTE_WRAPPER, "sh", "env", *env, *agent])
    return ("ssh", *SSH_OPTIONS, *options, target, "--", remote)


def start_argv(host: Host, agent: Sequence[str]) -> tuple[str, ...]:
    """The command that starts ``agent`` on ``host`` from this machine (as typed)."""
    if host.via == "netns":
        return ("ip", "netns", "exec", host.target, *agent)
    if host.via == "ssh":
        return ssh_argv(host.target, agent, host.ssh_options)
    return tuple(agent)


def launch_argv(host: Host, command: Sequence[str]) -> tuple[str, ...]:
    """What the supervisor runs for ``command`` (:func:`start_argv`): an ssh command goes
    through :func:`relay_ssh`, so that the supervisor's SIGINT reaches the remote process."""
    if host.via == "ssh":
        return (sys.executable, "-m", "swarm.launch.hosts", "relay", *command)
    return tuple(command)


CTRL_C = b"\x03"
"""What a terminal sends for Ctrl-C; on the remote terminal of ``ssh -tt`` it raises SIGINT."""


def relay_ssh(ssh: Sequence[str]) -> int:
    """Run an ``ssh -tt`` command and type Ctrl-C on its remote terminal at each SIGINT that
    this process gets; return ssh's exit status (the remote process's).

    ssh alone ends on SIGINT without telling the remote side anything but a hang-up, and exits
    255 whatever the remote process did. Here ssh ignores SIGINT (started with it ignored, ssh
    keeps it so); the remote terminal turns the typed Ctrl-C into SIGINT for the remote process,
    which stops cleanly, and its status comes back through ssh. SIGTERM and SIGKILL (the
    supervisor's later steps) end ssh too; the remote side then sees the hang-up
    (:func:`remote_wrapper`). Call from the main thread.
    """
    asked = [0]  # SIGINTs received; the handler only counts (no I/O in a signal handler)

    def on_sigint(signum: int, frame: FrameType | None) -> None:
        asked[0] += 1

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # inherited by ssh, which keeps it
    try:
        proc = subprocess.Popen(list(ssh), stdin=subprocess.PIPE)
    finally:
        signal.signal(signal.SIGINT, on_sigint)
    assert proc.stdin is not None
    typed = 0
    while True:
        try:
            return proc.wait(timeout=0.05)
        except subprocess.TimeoutExpired:
            pass
        while typed < asked[0]:
            typed += 1
            try:
                proc.stdin.write(CTRL_C)
                proc.stdin.flush()
            except OSError:
                pass  # ssh is gone: wait() returns next


def place(plan: HostsPlan, out: str | Path) -> tuple[list[Placed], Any]:
    """Every process of the plan with its host and commands, in start order, and the run's
    config as run (pure: reads no host).

    Raises:
        ConfigError: a process with no host, or bad options (one line naming the field).
    """
    procs, cfg = processes(plan, out)
    hosts = assign(plan, [n for n, _ in procs])
    placed = []
    for name, argv in procs:
        agent = agent_argv(hosts[name], name, argv)
        command = start_argv(hosts[name], agent)
        placed.append(Placed(name, hosts[name], agent, command, launch_argv(hosts[name], command)))
    return placed, cfg


def script(placed: Sequence[Placed]) -> str:
    """The commands as a shell script, one comment and one command line per process."""
    lines = []
    for p in placed:
        how = f"{p.host.via} {p.host.target}".strip()
        lines.append(f"# {p.name} on {p.host.name} ({how}, {p.host.address})")
        lines.append(shlex.join(p.argv))
    return "\n".join(lines) + "\n"


def hosts_report(placed: Sequence[Placed]) -> dict[str, Any]:
    """``hosts.json``: for each process its host, address, how it was reached and commands."""
    return {
        p.name: {
            "host": p.host.name,
            "address": p.host.address,
            "via": p.host.via,
            "target": p.host.target,
            "agent": list(p.agent),
            "argv": list(p.argv),
            "launch": list(p.launch),
        }
        for p in placed
    }


def default_out(plan: HostsPlan) -> Path:
    """``runs/hosts-<run>-<time>``."""
    return Path("runs") / time.strftime(f"hosts-{plan.run}-%Y%m%d-%H%M%S")


def placed_run(plan: HostsPlan, out: str | Path) -> tuple[Any, Wrap, dict[str, Host]]:
    """The run's config as run, the :data:`~swarm.launch.local.Wrap` that starts each process
    on its host, and each process's host; writes ``hosts.json`` into the run's directory."""
    placed, cfg = place(plan, out)
    host = {p.name: p.host for p in placed}
    out_dir = Path(cfg.out) if plan.run == "up" else Path(cfg.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_json(out_dir / "hosts.json", hosts_report(placed))

    def wrap(name: str, argv: Sequence[str]) -> Sequence[str]:
        # From the command line the launcher planned (the same as place()'s: tested).
        return launch_argv(host[name], start_argv(host[name], agent_argv(host[name], name, argv)))

    return cfg, wrap, host


def run_hosts(
    plan: HostsPlan,
    out: str | Path,
    stop: threading.Event | None = None,
    console: TextIO | None = None,
) -> tuple[int, dict[str, Any]]:
    """Run the plan: every process on its host, supervised here; reports in ``out``.

    A formation run is :func:`~swarm.launch.up.run_up` (``processes.json``, ``metrics.json``,
    ``truth.npz``, ``logs/``); a training run is :func:`~swarm.launch.train.run_train`
    (``processes.json``, the learner's ``summary.json`` and model, ``logs/``). Both also get
    ``hosts.json``. This machine must reach the router's host at its address. Returns the exit
    status and, for a formation run, its metrics (empty for training).
    """
    cfg, wrap, host = placed_run(plan, out)
    listen = router_endpoint(plan, host["router/router"])
    if plan.run == "up":
        from swarm.launch.up import run_up

        result = run_up(cfg, stop, console, wrap=wrap)
        return result.exit_code, result.metrics
    from swarm.launch.train import run_train

    return run_train(cfg, plan.robot, listen, stop, console, wrap=wrap), {}


if __name__ == "__main__":
    # The launcher's own helper (see launch_argv): python -m swarm.launch.hosts relay SSH...
    if sys.argv[1:2] != ["relay"] or len(sys.argv) < 3:
        sys.exit("usage: python -m swarm.launch.hosts relay ssh ARGS...")
    sys.exit(relay_ssh(sys.argv[2:]))
