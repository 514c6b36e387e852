"""The embedded Zenoh router that every process of a run connects to, optionally with the run's
recorder in a thread of its own (``--record-out``/``--record-view``, what ``swarm up --record``
starts).

A recorder inside the router subscribes in the router's own session: every message reaches it
without a second send over a socket and a second process's receive, which is what a recorder
process costs the robots (docs/runtime.md, Recording). Its thread runs at ``--record-priority``
(SCHED_IDLE by default; the router's own threads keep theirs). A recorder that fails is logged
and ends; the router goes on routing.
"""

from __future__ import annotations

import dataclasses
import logging
import sys
import threading
from typing import TYPE_CHECKING

from swarm.bus import Bus
from swarm.config import ArenaConfig, BusConfig, RouterRecordConfig
from swarm.launch.roles import run_role
from swarm.robot import RobotSpec
from swarm.runtime.shutdown import install_stop_flag

if TYPE_CHECKING:
    from swarm.runtime.record import PixelMap

log = logging.getLogger("agents.router")

JOIN_S = 10.0
"""How long the router waits at shutdown for its recorder to finish the file [s]."""


def main(
    bus_cfg: BusConfig,
    *,
    arena: ArenaConfig | None = None,
    robot: RobotSpec | None = None,
    record: RouterRecordConfig | None = None,
    stop: threading.Event | None = None,
) -> int:
    """Run a Zenoh router listening on ``bus_cfg.listen`` until stopped; with ``record`` on,
    record the fleet from its session meanwhile (the counts go out in the router's status)."""
    stop = stop if stop is not None else install_stop_flag()
    cfg = dataclasses.replace(bus_cfg, mode="router")
    record = record or RouterRecordConfig()
    pixels = None
    if record.on:
        from swarm.tracking.calibration import load_option

        pixels = load_option(record.calibration, "--record-calibration")
    with Bus(cfg, "router", "router") as bus:
        if not record.on:
            # Never an unbounded wait: a signal that the kernel hands to another thread runs
            # its Python handler only once the main thread wakes up.
            while not stop.wait(0.2):
                pass
            return 0
        arena, robot = arena or ArenaConfig(), robot or RobotSpec()
        return _route_and_record(bus, record, arena, robot, pixels, stop)


def _route_and_record(
    bus: Bus,
    record: RouterRecordConfig,
    arena: ArenaConfig,
    robot: RobotSpec,
    pixels: PixelMap | None,
    stop: threading.Event,
) -> int:
    """Route, with the recorder in a thread of its own, until ``stop``; 1 if it failed."""
    from swarm.runtime.record import RecordStats, lower_priority, run_recorder
    from swarm.runtime.status import StatusReporter

    latest = [RecordStats()]  # the recorder's own counts once it runs (read here as they grow)
    failed: list[BaseException] = []

    def recorder() -> None:
        lower_priority(record.priority)  # this thread only (Linux's policies are per thread)
        try:
            final = run_recorder(
                bus,
                record,
                stop,
                robot_radius=robot.radius,
                arena=arena,
                pixels=pixels,
                on_pump=lambda st: latest.__setitem__(0, st),
            )
            latest[0] = final
        except Exception as exc:  # the router goes on without its recorder
            failed.append(exc)
            log.exception("the recorder failed; the router goes on routing without it")

    def counts() -> dict[str, float]:
        return latest[0].counters() | {"record_failed": len(failed)}

    thread = threading.Thread(target=recorder, name="recorder", daemon=True)
    status = StatusReporter(bus)  # published from this thread, at the router's priority
    thread.start()
    while not stop.wait(0.2):
        if status.due():
            status.maybe_publish(counters=counts())
    thread.join(JOIN_S)
    if thread.is_alive():
        log.error("the recorder did not finish its file within %.0f s", JOIN_S)
    status.final(counts())
    return 1 if failed or thread.is_alive() else 0


if __name__ == "__main__":
    sys.exit(run_role("router", main))
