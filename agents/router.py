"""The embedded Zenoh router that every process of a run connects to."""

from __future__ import annotations

import dataclasses
import sys
import threading

from swarm.bus import Bus
from swarm.config import BusConfig
from swarm.launch.roles import run_role
from swarm.runtime.shutdown import install_stop_flag


def main(bus_cfg: BusConfig, *, stop: threading.Event | None = None) -> int:
    """Run a Zenoh router listening on ``bus_cfg.listen`` until stopped."""
    stop = stop if stop is not None else install_stop_flag()
    cfg = dataclasses.replace(bus_cfg, mode="router")
    with Bus(cfg, "router", "router"):
        # Never an unbounded wait: a signal that the kernel hands to another thread runs its
        # Python handler only once the main thread wakes up.
        while not stop.wait(0.2):
            pass
    return 0


if __name__ == "__main__":
    sys.exit(run_role("router", main))
