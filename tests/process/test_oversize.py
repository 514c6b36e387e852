"""A flood of oversized payloads costs a router no memory: Zenoh drops each message over
``--max-message-size`` on receipt, before reassembling it (swarm/bus.py sets the limit)."""

from __future__ import annotations

import socket
import subprocess
import sys
import time

import pytest

from swarm.bus import Bus
from swarm.config import BusConfig
from swarm.messages import Cmd

pytestmark = pytest.mark.slow


def _rss_mib(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        line = next(x for x in f if x.startswith("VmRSS:"))
    return int(line.split()[1]) / 1024.0


def test_a_gigabyte_of_oversized_payloads_leaves_the_router_and_traffic_alone(
    endpoint: str,
) -> None:
    router = subprocess.Popen(
        [sys.executable, "-m", "agents.router", "--listen", endpoint],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        cfg = BusConfig(connect=(endpoint,))
        host, port = endpoint.removeprefix("tcp/").rsplit(":", 1)
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline:  # the router listens once it has started
            try:
                socket.create_connection((host, int(port)), timeout=0.5).close()
                break
            except OSError:
                time.sleep(0.1)
        with Bus(cfg, "test", "sink") as sink, Bus(cfg, "test", "flood") as flood:
            cmds = sink.subscribe(sink.keys.cmd(), Cmd, capacity=64)
            time.sleep(1.0)
            before = _rss_mib(router.pid)
            blob = b"\x00" * (50 << 20)
            for _ in range(20):  # 1 GB in 50 MB messages
                flood.session.put(flood.keys.cmd("f1"), blob)
            del blob
            good = flood.publisher(flood.keys.cmd("f1"), Cmd)
            deadline = time.monotonic() + 10.0
            got = []
            while not got and time.monotonic() < deadline:
                good.send(robot="f1", vx=0.1, vy=0.0, source_stamp=None)
                time.sleep(0.1)
                got = cmds.drain()
            after = _rss_mib(router.pid)
        assert got and got[-1][1].vx == 0.1  # valid traffic still flows
        assert sink.stats.counters()["dropped"] == 0  # none reached the subscriber at all
        assert after - before < 30.0, (before, after)  # it did not hold on to 1 GB
    finally:
        router.terminate()
        router.wait(timeout=10)
