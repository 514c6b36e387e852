"""The recorder of a run: every message of the fleet into an MCAP file (swarm up --record)."""

from __future__ import annotations

import sys
import threading

from swarm.bus import Bus
from swarm.config import ArenaConfig, BusConfig, RecordConfig
from swarm.launch.roles import run_role
from swarm.robot import RobotSpec
from swarm.runtime.record import RecordStats, lower_priority, run_recorder
from swarm.runtime.shutdown import install_stop_flag
from swarm.runtime.status import StatusReporter
from swarm.tracking.calibration import load_option


def main(
    bus_cfg: BusConfig,
    *,
    arena: ArenaConfig | None = None,
    robot: RobotSpec | None = None,
    record: RecordConfig | None = None,
    stop: threading.Event | None = None,
) -> int:
    """Record until stopped (or ``record.duration``), then finish the file; the counts of
    :class:`~swarm.runtime.record.RecordStats` go out in the status."""
    arena = arena or ArenaConfig()
    robot = robot or RobotSpec()
    cfg = record or RecordConfig()
    stop = stop if stop is not None else install_stop_flag()
    pixels = load_option(cfg.calibration, "--calibration")
    lower_priority(cfg.priority)
    with Bus(bus_cfg, "recorder", "recorder") as bus:
        status = StatusReporter(bus)

        def report(st: RecordStats) -> None:
            if status.due():
                status.maybe_publish(counters=st.counters())

        st = run_recorder(
            bus,
            cfg,
            stop,
            robot_radius=robot.radius,
            arena=arena,
            pixels=pixels,
            on_pump=report,
        )
        status.final(st.counters())
    return 0


if __name__ == "__main__":
    sys.exit(run_role("recorder", main))
