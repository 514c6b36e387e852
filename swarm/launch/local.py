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
from swarm.config import BusConfig
from swarm.launch.supervisor import Supervisor

Wrap = Callable[[str, Sequence[str]], Sequence[str]]
"""How a launcher starts each process: ``(name, local command line) -> the command line to run``
(``swarm hosts`` puts ssh or ``ip netns exec`` in front; :func:`as_is` runs it here)."""


def as_is(name: str, argv: Sequence[str]) -> Sequence[str]:
    """The :data:`Wrap` that starts every process on this machine as planned."""
    return argv


def connect_endpoint(listen: str) -> str:
    """The endpoint a local process dials to reach a router listening on ``listen``."""
    return listen.replace("0.0.0.0", "127.0.0.1").replace("[::]", "[::1]")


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
