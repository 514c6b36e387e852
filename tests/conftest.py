"""Shared fixtures: a free loopback port per test and a real Zenoh router on it."""

from __future__ import annotations

import socket
from collections.abc import Iterator

import pytest

from swarm.bus import Bus
from swarm.config import BusConfig


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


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
