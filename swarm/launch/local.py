"""Starting a run's children on this machine: their environment, the router endpoint to dial,
joining the router, and report files. Shared by ``swarm up`` and ``swarm train``."""

from __future__ import annotations

import json
import os
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from swarm.bus import Bus, BusError
from swarm.config import BusConfig, ConfigError
from swarm.launch.supervisor import Supervisor
from swarm.security.acl import AclError, identity_of
from swarm.security.profile import Profile, ProfileError

Wrap = Callable[[str, Sequence[str]], Sequence[str]]
"""How a launcher starts each process: ``(name, local command line) -> the command line to run``
(``swarm hosts`` puts ssh or ``ip netns exec`` in front; :func:`as_is` runs it here)."""


def as_is(name: str, argv: Sequence[str]) -> Sequence[str]:
    """The :data:`Wrap` that starts every process on this machine as planned."""
    return argv


def connect_endpoint(listen: str) -> str:
    """The endpoint a local process dials to reach a router listening on ``listen``."""
    return listen.replace("0.0.0.0", "127.0.0.1").replace("[::]", "[::1]")


def run_buses(listen: str, fleet: str, secure: str = "") -> tuple[BusConfig, BusConfig]:
    """The router's and every other process's bus config of a run on this machine.

    With a ``secure`` profile the run is on TLS: a ``tcp/`` ``listen`` becomes ``tls/`` on the
    same address, and every process authenticates with its own certificate.

    Raises:
        ConfigError: with ``secure``, a ``listen`` that is neither tcp/ nor tls/.
    """
    if secure:
        if listen.startswith("tcp/"):
            listen = "tls/" + listen.removeprefix("tcp/")
        elif not listen.startswith("tls/"):
            raise ConfigError(f"--listen must be a tcp/ or tls/ endpoint with --secure: {listen!r}")
    router = BusConfig(mode="router", listen=(listen,), fleet=fleet, secure=secure)
    client = BusConfig(
        mode="client", connect=(connect_endpoint(listen),), fleet=fleet, secure=secure
    )
    return router, client


def check_profile(secure: str, fleet: str, processes: Sequence[str]) -> None:
    """Refuse a run whose ``secure`` profile lacks a process's certificate, before it starts.

    ``processes``: ``"<role>/<id>"`` names; the launcher's own ``supervisor`` is added.

    Raises:
        ConfigError: one line naming the profile and every missing identity.
    """
    try:
        profile = Profile.load(secure, fleet)
        needed = ["supervisor"]
        for name in processes:
            role, _, ident = name.partition("/")
            needed.append(identity_of(role, ident))
        profile.require(list(dict.fromkeys(needed)))
        for identity in dict.fromkeys(needed):
            profile.files_of(identity)
    except (ProfileError, AclError) as exc:
        raise ConfigError(str(exc)) from None


def child_env() -> dict[str, str]:
    """Environment of every child: unbuffered output, one BLAS thread per process."""
    env = dict(os.environ)
    env.update(
        PYTHONUNBUFFERED="1", OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1"
    )
    return env


def join_router(cfg: BusConfig, sup: Supervisor, stop: threading.Event) -> Bus | None:
    """Open the supervisor's session once the router accepts connections (10 s at most)."""
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline and not stop.is_set():
        if sup.dead():
            return None
        bus = Bus(cfg, "supervisor", "up")
        try:
            bus.open()
            return bus
        except BusError:
            time.sleep(0.2)
    return None


def write_json(path: Path, data: Any) -> None:
    """Write JSON atomically (a reader never sees half a file)."""
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")
    tmp.replace(path)
