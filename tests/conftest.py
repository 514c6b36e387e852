"""Shared fixtures: a free loopback port per test and a real Zenoh router on it.

Under pytest-xdist (the README's test command runs ``-n auto --dist loadgroup``) every test
marked ``slow`` or under ``tests/process`` joins one group, so the real multi-process runs go
one at a time on one worker while the in-process tests share out the others: two process
runs at once would share the cores that their timeouts were sized for."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import time
from collections.abc import Iterator
from typing import Any

import pytest

from swarm.bus import Bus
from swarm.config import BusConfig

PROCESS_GROUP = "processes"
"""The xdist group of the tests that start real processes (see the module docstring)."""


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Put each multi-process test in :data:`PROCESS_GROUP` (serial under ``--dist loadgroup``)."""
    for item in items:
        if item.get_closest_marker("slow") or "process" in item.path.parts:
            item.add_marker(pytest.mark.xdist_group(PROCESS_GROUP))


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _text(data: str | bytes | None) -> str:
    return data.decode(errors="replace") if isinstance(data, bytes) else (data or "")


def wait_for_port(endpoint: str, proc: subprocess.Popen[Any], timeout: float = 60.0) -> None:
    """Wait until ``endpoint`` (``tcp/HOST:PORT``) takes a TCP connection, failing the test
    with ``proc``'s stderr if ``proc`` (what listens there, or starts it) exits first."""
    host, port = endpoint.removeprefix("tcp/").rsplit(":", 1)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, _text(proc.communicate()[1])[-3000:]
        with socket.socket() as s:
            if s.connect_ex((host, int(port))) == 0:
                return
        time.sleep(0.1)
    raise AssertionError(f"nothing listened on {endpoint} in {timeout:.0f} s")


def finish(proc: subprocess.Popen[Any], timeout: float = 60.0) -> tuple[int, str, str]:
    """``proc``'s exit status, stdout and stderr once it exits; if it has not within
    ``timeout`` seconds, its process group is killed and the test fails with its stderr."""
    try:
        stdout, stderr = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        _, stderr = proc.communicate()
        raise AssertionError(f"{proc.args!r} did not exit:\n{_text(stderr)[-3000:]}") from None
    return proc.returncode, _text(stdout), _text(stderr)


@pytest.fixture
def endpoint() -> str:
    """A fresh loopback endpoint for this test."""
    return f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture
def router(endpoint: str) -> Iterator[str]:
    """A real Zenoh router listening on ``endpoint`` (multicast off); yields the endpoint."""
    with Bus(BusConfig(mode="router", listen=(endpoint,)), "router", "test"):
        yield endpoint


@pytest.fixture
def client_cfg(router: str) -> BusConfig:
    """Config of a client session connected to the test router."""
    return BusConfig(mode="client", connect=(router,))
