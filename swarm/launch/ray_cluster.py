"""``swarm train --cluster ray[:ADDRESS|://ADDRESS]``: the learner and actors placed by Ray.

Ray only places and watches processes; experience and parameters still travel over Zenoh. The
router runs on the launcher's host under its :class:`~swarm.launch.supervisor.Supervisor`, as in
:func:`~swarm.launch.train.run_train`. The learner and each actor are Ray actors
(:class:`RoleProcess`; 1 CPU each, and 1 GPU for the learner with ``--device cuda``) whose
:meth:`RoleProcess.run` starts the role's own process on the node Ray chose (``python -m
agents.<role>``, the command line :func:`~swarm.launch.train.plan_train` gives, dialling the
router at the address that node reaches: :func:`dial_endpoint`) and waits for it. A process that
dies with a non-zero status takes its Ray worker with it (``os._exit``), so that Ray's own restart
policy (``max_restarts``, ``max_task_retries``) starts the Ray actor again, on any node, and runs
:meth:`RoleProcess.run` again; a restarted learner resumes from its checkpoint. The learner is
placed on the launcher's node when it has a free CPU, so that its model lands in ``--out`` there
(otherwise the launcher copies the learner's files back at the end).

The launcher ends the run when the learner's process ends; at that point, on any error and on
Ctrl-C it stops every process (SIGINT, SIGTERM, SIGKILL), kills the Ray actors, stops the router
and shuts down its connection to Ray (and the Ray instance, if it started one).

``ray`` is imported only inside functions of this module (the optional extra ``cluster``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import ipaddress
import logging
import os
import re
import signal
import socket
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from swarm.config import BusConfig, ConfigError
from swarm.launch.local import check_profile, child_env, connect_endpoint, run_buses, write_json
from swarm.launch.restart import RestartPolicy
from swarm.launch.roles import role_argv
from swarm.launch.supervisor import Exit, Supervisor
from swarm.launch.train import (
    TrainProgress,
    finish_train,
    learner_ended,
    open_router,
    train_roles,
)
from swarm.learn.checkpoint import checkpoint_file
from swarm.learn.config import TrainConfig
from swarm.messages import Status
from swarm.robot import RobotSpec

RAY_INSTALL = "pip install -c constraints.txt -e '.[cluster]'"
"""How to install Ray (named by the error when it is missing)."""

CLUSTER_VALUES = "ray, ray:auto, ray:HOST:PORT or ray://HOST[:PORT]"
"""The values of ``--cluster`` besides the empty default (this machine's own supervisor)."""

LEARNER_GRACE_S = 30.0
"""How long the learner may take after SIGINT to validate, export and checkpoint before SIGTERM
[s]; an actor gets the supervisor's usual 5 s."""

STOP_WAIT_S = LEARNER_GRACE_S + 10.0
"""How long the launcher waits for the Ray actors to stop their processes [s] (each escalates
SIGINT, then SIGTERM 3 s, then SIGKILL 2 s) before it kills the actors."""

CONNECT_TIMEOUT_S = 3.0
"""How long the launcher tries to reach a Ray address before it gives up on it [s]."""

INFO_EVERY_S = 0.5
"""Period of the launcher's questions to each Ray actor: its node, worker and process [s]."""


@dataclass(frozen=True)
class ClusterSpec:
    """Where ``swarm train`` places its learner and actors (``--cluster``)."""

    engine: str = ""
    """``""``: processes of this machine (:func:`~swarm.launch.train.run_train`); ``ray``."""
    address: str = ""
    """Ray's address: ``""`` starts a local Ray instance; ``auto`` or ``HOST:PORT`` (a cluster's
    GCS) join a cluster this machine is a node of; ``ray://HOST:PORT`` connects as a Ray
    client."""

    @property
    def client(self) -> bool:
        """Whether the launcher is a Ray client (its machine is not a node of the cluster)."""
        return self.address.startswith("ray://")


_HOST_PORT = r"(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9._-]+):\d{1,5}"


def parse_cluster(value: str) -> ClusterSpec:
    """The :class:`ClusterSpec` of a ``--cluster`` value (pure).

    ``""``: this machine; ``ray``: a local Ray instance; ``ray:auto``, ``ray:HOST:PORT``: join a
    running cluster from one of its nodes; ``ray://HOST[:PORT]``: connect as a Ray client.

    Raises:
        ConfigError: any other value (one line naming ``--cluster``).
    """
    if value == "":
        return ClusterSpec()
    if value == "ray":
        return ClusterSpec("ray")
    if value.startswith("ray://"):
        if re.fullmatch(rf"ray://({_HOST_PORT}|\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9._-]+)", value):
            return ClusterSpec("ray", value)
    elif value.startswith("ray:"):
        address = value.removeprefix("ray:")
        if address == "auto" or re.fullmatch(_HOST_PORT, address):
            return ClusterSpec("ray", address)
    raise ConfigError(f"--cluster must be {CLUSTER_VALUES}, got {value!r}")


def import_ray() -> Any:
    """The ``ray`` module.

    Raises:
        ConfigError: Ray is not installed (one line naming the extra that installs it).
    """
    try:
        import ray
    except ImportError:
        raise ConfigError(f"--cluster ray needs Ray, not installed: {RAY_INSTALL}") from None
    return ray


def _split_endpoint(endpoint: str) -> tuple[str, str, str]:
    proto, slash, addr = endpoint.partition("/")
    host, colon, port = addr.rpartition(":")
    if not (slash and colon and host and port.isdigit()):
        raise ConfigError(f"--listen must be PROTO/HOST:PORT (tcp/0.0.0.0:7448), got {endpoint!r}")
    return proto, host, port


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def dial_endpoint(listen: str, router_ip: str, node_ip: str) -> str:
    """The endpoint that a process on the node at ``node_ip`` dials to reach the run's router,
    which listens on ``listen`` on the host at ``router_ip`` (pure).

    The router's own host (the same IP: every node of a one-machine cluster) dials it as a local
    process does (0.0.0.0 becomes 127.0.0.1); another host dials ``router_ip`` when the router
    listens on every address (``tcp/0.0.0.0:PORT``), or ``listen`` itself when it names one.

    Raises:
        ConfigError: a router on loopback, which another host cannot reach; a malformed
            ``listen``.
    """
    proto, host, port = _split_endpoint(listen)
    if node_ip == router_ip:
        return connect_endpoint(listen)
    if host in ("0.0.0.0", "[::]"):
        ip = f"[{router_ip}]" if ":" in router_ip else router_ip
        return f"{proto}/{ip}:{port}"
    if _is_loopback(host):
        raise ConfigError(
            f"--listen {listen}: a router on loopback is out of reach of the node at {node_ip}; "
            f"listen on every address: --listen {proto}/0.0.0.0:{port}"
        )
    return listen


class RoleProcess:
    """One process of a training, as the Ray actor that starts and watches it on its node.

    Run as ``ray.remote(RoleProcess)`` by :func:`run_ray_train`; a plain class, so that this
    module imports without Ray. Ray calls its methods from several threads
    (``max_concurrency`` > 1): :meth:`run` blocks while :meth:`info` and :meth:`stop` answer.
    """

    def __init__(
        self,
        name: str,
        role: str,
        sections: dict[str, Any],
        bus: BusConfig,
        listen: str,
        router_ip: str,
        log_dir: str,
        restart: bool,
        resume: str = "",
        grace_s: float = 5.0,
    ) -> None:
        """``name``: the process name (``actor/actor1``); ``role``, ``sections``: what
        :func:`~swarm.launch.roles.role_argv` starts; ``bus``: the processes' client config
        (its ``connect`` is replaced by :func:`dial_endpoint`'s); ``listen``, ``router_ip``: the
        router's endpoint and host; ``log_dir``: where the process's log goes on this node;
        ``restart``: a non-zero exit ends this Ray worker so that Ray restarts it; ``resume``: a
        run directory whose checkpoint, when there is one, makes a restarted actor add
        ``--resume true``;
        ``grace_s``: how long the process may take to leave after SIGINT [s]."""
        ray = import_ray()
        ctx = ray.get_runtime_context()
        self._name, self._role, self._sections = name, role, sections
        self._bus, self._listen, self._router_ip = bus, listen, router_ip
        self._log_dir, self._restart, self._resume = Path(log_dir), restart, resume
        self._grace_s = grace_s
        self._restarted = bool(ctx.was_current_actor_reconstructed)
        self._actor_id: str = ctx.get_actor_id() or ""
        self._node_id: str = ctx.get_node_id()
        self._node_ip: str = ray.util.get_node_ip_address()
        self._stop = threading.Event()
        self._pid: int | None = None

    def info(self) -> dict[str, Any]:
        """Where this Ray actor runs: ``actor_id``, ``node_id``, ``node_ip``, its Ray worker's
        ``worker_pid`` and its process's ``pid`` (None before it started)."""
        return {
            "actor_id": self._actor_id,
            "node_id": self._node_id,
            "node_ip": self._node_ip,
            "worker_pid": os.getpid(),
            "pid": self._pid,
        }

    def stop(self) -> None:
        """Ask :meth:`run` to stop the process (SIGINT, SIGTERM, SIGKILL) and return."""
        self._stop.set()

    def run(self) -> dict[str, Any]:
        """Start the role's process and wait until it exits or :meth:`stop` is called; return
        its :class:`~swarm.launch.supervisor.Exit` as a dict.

        With ``restart``, a process that exited with a non-zero status by itself ends this Ray
        worker instead (``os._exit(1)``): Ray restarts the actor and calls this again.
        """
        dial = dial_endpoint(self._listen, self._router_ip, self._node_ip)
        bus = dataclasses.replace(self._bus, connect=(dial,))
        argv = role_argv(self._role, bus, self._sections)
        if self._restarted and self._resume and checkpoint_file(Path(self._resume)) is not None:
            argv += ["--resume", "true"]
        sup = Supervisor(self._log_dir)
        if self._restarted:
            log = self._log_dir / f"{self._name.replace('/', '_')}.log"
            with open(log, "ab") as f:
                f.write(f"\n--- restarted by Ray (worker pid {os.getpid()}) ---\n".encode())
        # In this worker's process group, which Ray ends if the worker dies: no orphan.
        env = child_env()
        self._pid = sup.start(self._name, argv, env, append=self._restarted, own_group=False)
        while not self._stop.wait(0.2) and not sup.dead():
            pass
        (ended,) = sup.stop(sigint_timeout=self._grace_s)
        if ended.unexpected and ended.returncode != 0 and self._restart and not self._stop.is_set():
            os._exit(1)  # Ray's restart policy takes over
        return dataclasses.asdict(ended)

    def fetch(self, directory: str) -> dict[str, bytes]:
        """The files directly in ``directory`` on this node (the learner's ``--out``), by name."""
        return {p.name: p.read_bytes() for p in sorted(Path(directory).iterdir()) if p.is_file()}


@dataclass
class _Watched:
    """The launcher's account of one Ray actor."""

    name: str
    handle: Any
    run: Any = None
    """The object ref of its :meth:`RoleProcess.run` (retried by Ray across restarts)."""
    asked: Any = None
    """The object ref of a pending :meth:`RoleProcess.info`."""
    asked_at: float = -1e9
    info: dict[str, Any] = field(default_factory=dict)
    workers: set[tuple[str, int]] = field(default_factory=set)
    """Every (node id, worker pid) it ran in: one more than its restarts."""
    ended: Exit | None = None
    reason: str = ""
    """Why Ray gave up on it, when it did."""

    @property
    def restarts(self) -> int:
        return max(0, len(self.workers) - 1)

    def entry(self) -> dict[str, Any]:
        """Its ``ray.json`` entry: :meth:`RoleProcess.info`, restarts, state and how it ended."""
        state = "running" if self.ended is None else ("exited" if not self.reason else "dead")
        entry = self.info | {"restarts": self.restarts, "state": state}
        if self.ended is not None:
            entry |= {"returncode": self.ended.returncode, "signal_sent": self.ended.signal_sent}
        if self.reason:
            entry["reason"] = self.reason
        return entry


def _reason(exc: BaseException) -> str:
    text = str(getattr(exc, "cause", None) or exc).strip()
    return text.splitlines()[-1] if text else type(exc).__name__


class _RayRun:
    """The Ray actors of one run: started, watched, stopped."""

    def __init__(self, ray: Any, out: Path, console: TextIO) -> None:
        self.ray = ray
        self.out = out
        self.console = console
        self.watched: dict[str, _Watched] = {}
        self.meta: dict[str, Any] = {}
        """What ``ray.json`` says besides the actors: the cluster and the router."""
        self._remote = ray.remote(RoleProcess)

    def start(self, name: str, options: dict[str, Any], *args: Any) -> None:
        """Create the Ray actor of process ``name`` (Ray ``options``; ``args``: the rest of
        :class:`RoleProcess`'s) and call its :meth:`RoleProcess.run`."""
        handle = self._remote.options(**options).remote(name, *args)
        w = _Watched(name, handle)
        w.run = handle.run.remote()
        self.watched[name] = w

    def poll(self, now: float) -> bool:
        """Ask each live actor where it runs, take the answers; report restarts. Whether any
        answer changed what the report files say."""
        ray = self.ray
        for w in self.watched.values():
            if w.ended is None and w.asked is None and now - w.asked_at >= INFO_EVERY_S:
                w.asked, w.asked_at = w.handle.info.remote(), now
        asked = [w.asked for w in self.watched.values() if w.asked is not None]
        ready = set(ray.wait(asked, num_returns=len(asked), timeout=0)[0]) if asked else set()
        changed = False
        for w in self.watched.values():
            if w.asked is None or w.asked not in ready:
                continue
            try:
                info = ray.get(w.asked)
            except ray.exceptions.RayError:
                info = None  # it died: its run says how
            w.asked = None
            if info is None or info == w.info:
                continue
            changed = True
            worker = (info["node_id"], info["worker_pid"])
            if worker not in w.workers:
                w.workers.add(worker)
                if len(w.workers) > 1:
                    print(
                        f"\nswarm train: Ray restarted {w.name} (worker pid {info['worker_pid']} "
                        f"on {info['node_ip']})",
                        file=self.console,
                    )
            w.info = info
        return changed

    def finished(self) -> list[_Watched]:
        """The actors whose :meth:`RoleProcess.run` has ended since the last call."""
        ray = self.ray
        live = {w.run: w for w in self.watched.values() if w.ended is None}
        if not live:
            return []
        ready = ray.wait(list(live), num_returns=len(live), timeout=0)[0]
        return [self._collect(live[ref]) for ref in ready]

    def _collect(self, w: _Watched) -> _Watched:
        ray = self.ray
        pid = w.info.get("pid") or -1
        try:
            ended = Exit(**ray.get(w.run))
            w.ended = dataclasses.replace(ended, restarts=w.restarts)
        except ray.exceptions.RayError as exc:  # Ray gave up on it (or run raised)
            w.reason = _reason(exc)
            w.ended = Exit(w.name, pid, 1, "none", True, w.restarts)
        return w

    def stop(self) -> list[Exit]:
        """Stop every live actor's process, wait for them (:data:`STOP_WAIT_S` at most) and
        return how each process ended, in start order (a process not reported in time counts
        as killed)."""
        ray = self.ray
        live = [w for w in self.watched.values() if w.ended is None]
        for w in live:
            with contextlib.suppress(ray.exceptions.RayError):
                w.handle.stop.remote()
        refs = [w.run for w in live]
        if refs:
            ray.wait(refs, num_returns=len(refs), timeout=STOP_WAIT_S)
        for w in live:
            if ray.wait([w.run], timeout=0)[0]:
                self._collect(w)
            else:  # killed with its Ray actor
                w.reason = f"not stopped within {STOP_WAIT_S:g} s"
                w.ended = Exit(w.name, w.info.get("pid") or -1, -9, "SIGKILL", False, w.restarts)
        return [w.ended for w in self.watched.values() if w.ended is not None]

    def fetch(self, name: str, here: str) -> None:
        """Copy the files of actor ``name``'s ``--out`` into this host's when it ran on another
        host than ``here`` (an IP): the learner's model, card, checkpoint and summary."""
        w = self.watched[name]
        if w.info.get("node_ip", here) == here:
            return
        try:
            files = self.ray.get(w.handle.fetch.remote(str(self.out)), timeout=120)
        except self.ray.exceptions.RayError as exc:
            print(f"swarm train: could not copy {name}'s files: {_reason(exc)}", file=self.console)
            return
        for fname, data in files.items():
            if fname not in ("ray.json", "processes.json"):
                (self.out / fname).write_bytes(data)

    def kill(self) -> None:
        """Kill every Ray actor (no restart); Ray ends any process one still runs."""
        for w in self.watched.values():
            with contextlib.suppress(Exception):  # already gone, or Ray itself is
                self.ray.kill(w.handle, no_restart=True)

    def write(self, router_pid: int | None) -> None:
        """``ray.json`` (each Ray actor: its node, worker, process, restarts, state) and
        ``processes.json`` (``{"<role>/<id>": pid}``, pids on the nodes that ``ray.json``
        names)."""
        actors = {n: w.entry() for n, w in self.watched.items()}
        write_json(self.out / "ray.json", self.meta | {"actors": actors})
        pids = {} if router_pid is None else {"router/router": router_pid}
        pids |= {n: w.info["pid"] for n, w in self.watched.items() if w.info.get("pid")}
        write_json(self.out / "processes.json", pids)


@contextlib.contextmanager
def _interruptible() -> Iterator[None]:
    """Ctrl-C raises KeyboardInterrupt inside the block (the stop flag only notes it, and Ray
    may take minutes to give up on an address), in the main thread."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, before)


def _connect(ray: Any, spec: ClusterSpec, cpus: int) -> bool:
    """Start or join Ray as ``spec`` says, unless this process is already connected; whether
    it connected (and so must shut down). Ctrl-C meanwhile raises KeyboardInterrupt.

    Raises:
        ConfigError: Ray did not start or could not be reached (one line).
    """
    if ray.is_initialized():
        return False
    where = f"ray:{spec.address}" if spec.address and not spec.client else spec.address
    if spec.address not in ("", "auto"):  # Ray would retry a wrong address for minutes
        host, _, port = spec.address.removeprefix("ray://").rpartition(":")
        if not host or not port.isdigit():
            host, port = spec.address.removeprefix("ray://"), "10001"  # Ray client's port
        try:
            socket.create_connection(
                (host.strip("[]"), int(port)), timeout=CONNECT_TIMEOUT_S
            ).close()
        except OSError as exc:
            raise ConfigError(f"--cluster {where}: no Ray there ({exc.strerror or exc})") from None
    quiet: dict[str, Any] = {"log_to_driver": False, "logging_level": logging.WARNING}
    try:
        with _interruptible():
            if spec.address:
                ray.init(address=spec.address, **quiet)
            else:
                ray.init(num_cpus=cpus, include_dashboard=False, **quiet)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        ray.shutdown()
        raise ConfigError(
            f"--cluster {where or 'ray'}: Ray did not start: {_reason(exc)}"
        ) from None
    return True


def run_ray_train(
    cfg: TrainConfig,
    robot: RobotSpec | None = None,
    listen: str = "tcp/127.0.0.1:7448",
    stop: threading.Event | None = None,
    console: TextIO | None = None,
    cluster: ClusterSpec | None = None,
    restart: str = "on-failure",
    secure: str = "",
) -> int:
    """Run a whole training with its learner and actors placed by Ray; return 0 when the learner
    finished and exported a model (what :func:`~swarm.launch.train.run_train` returns).

    ``cluster``: where (default: a local Ray instance). ``listen``: the router's endpoint on
    this host; processes on other hosts dial this host's IP when it is ``tcp/0.0.0.0:PORT``.
    ``restart``: ``on-failure`` lets Ray restart a dead process's actor
    (:attr:`~swarm.launch.restart.RestartPolicy.burst` times at most), a dead learner from its
    checkpoint; ``no``: Ray restarts nothing, and a dead learner ends the training.
    ``secure``: a profile directory, at the same path on every node.

    ``--out`` (made absolute) is the same path on every node: the learner's model, checkpoint
    and summary, each process's ``logs/``, and this launcher's ``ray.json`` and
    ``processes.json``.

    Raises:
        ConfigError: no Ray installed, ``--device cuda:N`` (Ray assigns the GPU: use ``cuda``),
            a cluster without a GPU for ``--device cuda``, a bad ``--restart`` or profile.
    """
    spec = cluster if cluster is not None else ClusterSpec("ray")
    ray = import_ray()
    policy = RestartPolicy(restart)
    if re.fullmatch(r"cuda:\d+", cfg.device):
        raise ConfigError("--device cuda:N with --cluster: use --device cuda (Ray assigns the GPU)")
    stop = stop if stop is not None else threading.Event()
    console = console if console is not None else sys.stderr
    out = Path(cfg.out_dir).resolve()
    cfg = dataclasses.replace(cfg, out=str(out))
    roles = train_roles(cfg, robot)
    router_cfg, client_cfg = run_buses(listen, "default", secure)
    if secure:  # a profile without a process's certificate: refused before anything
        check_profile(secure, "default", ["router/router", *(name for name, _, _ in roles)])
    out.mkdir(parents=True, exist_ok=True)
    cuda = cfg.device.startswith("cuda")
    try:
        connected = _connect(ray, spec, 1 + cfg.actors)
    except KeyboardInterrupt:
        ray.shutdown()
        print("swarm train: stopped while connecting to Ray", file=console)
        return 1
    run = _RayRun(ray, out, console)
    sup = Supervisor(out / "logs")
    try:
        resources = ray.cluster_resources()
        if cuda and resources.get("GPU", 0) < 1:
            raise ConfigError("--device cuda: the Ray cluster has no GPU")
        if resources.get("CPU", 0) < 1 + cfg.actors:
            print(
                f"swarm train: warning: the Ray cluster has {resources.get('CPU', 0):g} CPUs and "
                f"the run asks for {1 + cfg.actors}; the rest waits for free CPUs",
                file=console,
            )
        router_ip: str = ray.util.get_node_ip_address()
        node_id = None if spec.client else ray.get_runtime_context().get_node_id()
        run.meta = {
            "cluster": spec.address or "local",
            "router": {"ip": router_ip, "listen": listen},
        }
        started = time.time()
        bus = open_router(sup, role_argv("router", router_cfg, {}), listen, stop, secure)
        if bus is None:
            print(f"swarm train: error: router did not start: see {out / 'logs'}", file=console)
            return 1
        again = policy.mode == "on-failure"
        for name, role, sections in roles:
            learner = role == "learner"
            options: dict[str, Any] = {
                "num_cpus": 1,
                "num_gpus": 1 if learner and cuda else 0,
                "max_restarts": policy.burst if again else 0,
                "max_task_retries": -1 if again else 0,
                "max_concurrency": 4,
            }
            if learner and node_id is not None:
                from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

                # The launcher's node if it has a free CPU, else any: a soft affinity alone waits
                # for that node's CPU, and an actor placed there first left the learner pending
                # for good (no parameters, so no experience: seen in CI). The spill option is
                # Ray's own, private in the pinned 2.61.
                options["scheduling_strategy"] = NodeAffinitySchedulingStrategy(
                    node_id, soft=True, _spill_on_unavailable=True
                )
            resume = str(out) if learner else ""
            args = (role, sections, client_cfg, router_cfg.listen[0], router_ip)
            grace = LEARNER_GRACE_S if learner else 5.0
            run.start(name, options, *args, str(out / "logs"), again, resume, grace)
        learner_name = roles[0][0]
        result = 1
        progress = TrainProgress(cfg, console)
        with bus:
            statuses = bus.subscribe(bus.keys.status("learner", cfg.run), Status, capacity=16)
            run.write(sup.pids["router/router"])
            while not stop.is_set():
                stop.wait(0.2)
                progress.feed(statuses.drain())
                if run.poll(time.monotonic()):
                    run.write(sup.pids["router/router"])
                for w in run.finished():
                    run.write(sup.pids["router/router"])
                    ended = w.ended
                    assert ended is not None
                    rc = ended.returncode
                    why = f": {w.reason}" if w.reason else f" (exit {rc})"
                    if w.name == learner_name:
                        ok = rc == 0 and not w.reason
                        result = learner_ended(cfg, out, ok, why, console)
                        stop.set()
                    else:
                        print(f"\nswarm train: {w.name} ended{why}; training goes on", file=console)
                progress.tick(time.monotonic())
            exits = run.stop()
        learner_exit = next(e for e in exits if e.name == learner_name)
        if learner_exit.unexpected is False and learner_exit.returncode == 0:
            result = 0  # stopped by Ctrl-C: the learner still exported and checkpointed
        run.fetch(learner_name, router_ip)
        run.write(sup.pids["router/router"])
        finish_train(cfg, exits, progress.last, started, console)
        return result
    finally:
        run.kill()
        sup.stop()
        if connected:
            ray.shutdown()
