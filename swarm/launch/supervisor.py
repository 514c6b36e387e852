"""Start processes in their own process groups, watch them, stop them with escalation.

Stopping sends SIGINT to a process group, waits up to ``sigint_timeout``, then SIGTERM and
``sigterm_timeout``, then SIGKILL. Every step is recorded in :class:`Exit` so that reports and
tests can see how each process ended.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO


def rss_mib(pid: int) -> float | None:
    """Resident memory [MiB] of process ``pid`` (Linux /proc), None if it is gone."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def process_cpu_seconds(pid: int) -> float:
    """User + system CPU time [s] that process ``pid`` used so far (Linux ``/proc``); OSError
    when it is gone."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@dataclass(frozen=True)
class Exit:
    """How one supervised process ended."""

    name: str
    pid: int
    returncode: int
    signal_sent: str
    """Strongest signal the supervisor had to send: none, SIGINT, SIGTERM or SIGKILL."""
    unexpected: bool
    """It exited before the supervisor asked it to (its last run, after any restart)."""
    restarts: int = 0
    """How often the supervisor started it again after it died."""


@dataclass
class _Child:
    name: str
    proc: subprocess.Popen[bytes]
    log: IO[bytes] | None
    argv: tuple[str, ...]
    env: dict[str, str] | None
    own_group: bool = True
    signal_sent: str = "none"
    unexpected: bool = False
    restarts: int = 0


class Supervisor:
    """Owns a set of child processes; each runs in its own session and process group."""

    def __init__(self, log_dir: Path | None = None) -> None:
        self._log_dir = log_dir
        self._children: dict[str, _Child] = {}
        if log_dir is not None:
            log_dir.mkdir(parents=True, exist_ok=True)

    @property
    def pids(self) -> dict[str, int]:
        """``{"<role>/<id>": pid}`` of every process started."""
        return {name: c.proc.pid for name, c in self._children.items()}

    def start(
        self,
        name: str,
        argv: Sequence[str],
        env: dict[str, str] | None = None,
        append: bool = False,
        own_group: bool = True,
    ) -> int:
        """Spawn ``argv`` as process ``name`` (fork+exec, new process group); return its pid.

        ``append``: add to the process's log instead of starting it afresh (a process that an
        earlier supervisor ran, e.g. before a Ray restart). ``own_group=False``: the process
        stays in this one's session and process group, and signals go to it alone (a Ray worker's
        child, which Ray ends with its worker's group when the worker dies)."""
        if name in self._children:
            raise ValueError(f"process {name} already started")
        log: IO[bytes] | None = None
        if self._log_dir is not None:
            path = self._log_dir / f"{name.replace('/', '_')}.log"
            log = open(path, "ab" if append else "wb")  # noqa: SIM115
        proc = _spawn(argv, log, env, own_group)
        self._children[name] = _Child(name, proc, log, tuple(argv), env, own_group)
        return proc.pid

    def restart(self, name: str, extra: Sequence[str] = ()) -> int:
        """Start process ``name`` again with its argv (plus ``extra`` arguments this time) and
        environment, appending to its log; return the new pid. Only a process that has exited
        may be restarted.

        Raises:
            KeyError: for a name never started. ValueError: if it is still running.
        """
        c = self._children[name]
        if c.proc.poll() is None:
            raise ValueError(f"process {name} is still running")
        if c.log is not None:
            c.log.write(f"\n--- restarted by the supervisor ({c.restarts + 1}) ---\n".encode())
            c.log.flush()
        c.proc = _spawn((*c.argv, *extra), c.log, c.env, c.own_group)
        c.restarts += 1
        c.unexpected = False
        c.signal_sent = "none"
        return c.proc.pid

    def signal(self, name: str, sig: signal.Signals) -> None:
        """Send ``sig`` to process ``name``'s group (fault injection; no escalation)."""
        _signal(self._children[name], sig)

    def cpu_seconds(self) -> dict[str, float]:
        """CPU time (user + system) [s] used so far by each running child (Linux /proc)."""
        out: dict[str, float] = {}
        for name, c in self._children.items():
            try:
                out[name] = process_cpu_seconds(c.proc.pid)
            except OSError:
                continue
        return out

    def running(self) -> set[str]:
        """Names of the children that have not exited."""
        return {n for n, c in self._children.items() if c.proc.poll() is None}

    def dead(self) -> list[tuple[str, int]]:
        """Processes that exited on their own since the last call: ``(name, returncode)``."""
        out = []
        for c in self._children.values():
            rc = c.proc.poll()
            if rc is not None and c.signal_sent == "none" and not c.unexpected:
                c.unexpected = True
                out.append((c.name, rc))
        return out

    def stop(
        self,
        names: Sequence[str] | None = None,
        sigint_timeout: float = 5.0,
        sigterm_timeout: float = 3.0,
        kill_timeout: float = 2.0,
    ) -> list[Exit]:
        """Stop ``names`` (default: all, in reverse start order) together, escalating."""
        order = list(names) if names is not None else list(reversed(self._children))
        group = [self._children[n] for n in order]
        for c in group:
            if c.proc.poll() is not None and c.signal_sent == "none":
                c.unexpected = True
        for sig, timeout in (
            (signal.SIGINT, sigint_timeout),
            (signal.SIGTERM, sigterm_timeout),
            (signal.SIGKILL, kill_timeout),
        ):
            running = [c for c in group if c.proc.poll() is None]
            if not running:
                break
            for c in running:
                c.signal_sent = sig.name
                _signal(c, sig)
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline and any(c.proc.poll() is None for c in running):
                time.sleep(0.02)
        exits = []
        for c in group:
            rc = c.proc.wait()
            if c.log is not None:
                c.log.close()
            exits.append(Exit(c.name, c.proc.pid, rc, c.signal_sent, c.unexpected, c.restarts))
        return exits


def _spawn(
    argv: Sequence[str], log: IO[bytes] | None, env: dict[str, str] | None, own_group: bool = True
) -> subprocess.Popen[bytes]:
    """Fork+exec ``argv`` (in a new session and process group with ``own_group``), output into
    ``log``."""
    return subprocess.Popen(
        list(argv),
        stdin=subprocess.DEVNULL,
        stdout=log if log is not None else subprocess.DEVNULL,
        stderr=subprocess.STDOUT if log is not None else subprocess.DEVNULL,
        start_new_session=own_group,
        env=env,
    )


def _signal(c: _Child, sig: signal.Signals) -> None:
    """Send ``sig`` to child ``c``'s process group, or to it alone when it has none of its own."""
    with contextlib.suppress(ProcessLookupError):
        if c.own_group:
            os.killpg(c.proc.pid, sig)
        else:
            os.kill(c.proc.pid, sig)
