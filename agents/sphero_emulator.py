"""Emulated Spheros: spherov2's TCP adapter protocol in, each robot's motion to the simulator."""

from __future__ import annotations

import sys
import threading
import time

from swarm.bridge.config import EmulatorConfig
from swarm.bridge.emulator import (
    EmulatedSphero,
    EmulatorServer,
    Faults,
    emulated_fleet,
    led_fields,
)
from swarm.bus import Bus
from swarm.config import BusConfig, ConfigError
from swarm.launch.roles import run_role
from swarm.messages import Cmd, Led
from swarm.runtime.shutdown import install_stop_flag
from swarm.runtime.status import StatusReporter


def main(
    bus_cfg: BusConfig, *, emulator: EmulatorConfig, stop: threading.Event | None = None
) -> int:
    """Serve ``emulator.robots`` on ``emulator.serve``; publish each robot's motion on
    ``hw/cmd/<id>`` (when a write changes it, and at ``emulator.rate_hz``) and its LED on
    ``hw/led/<id>`` (the simulator with ``--hardware`` drives its robots from them)."""
    cfg = emulator
    if not cfg.robots:
        raise ConfigError("--robots must name the robots to emulate")
    stop = stop if stop is not None else install_stop_flag()
    fleet = emulated_fleet(
        cfg.robots, cfg.speed_per_mps, cfg.heading_spread, cfg.gain_spread, cfg.seed, cfg.battery_v
    )
    faults = Faults(
        frozenset(cfg.not_found),
        cfg.drop_after,
        cfg.delay,
        cfg.corrupt,
        cfg.bad_checksum,
        cfg.connect_fail,
    )
    host, port = cfg.host_port
    written = threading.Event()
    try:
        server = EmulatorServer(fleet, host, port, faults, cfg.seed, lambda _: written.set())
    except OSError as exc:
        print(f"swarm agent sphero-emulator: error: --serve {cfg.serve}: {exc}", file=sys.stderr)
        return 1
    period = 1.0 / cfg.rate_hz
    with server, Bus(bus_cfg, "sphero-emulator", cfg.id) as bus:
        motion = {r.robot: bus.publisher(bus.keys.hw_cmd(r.robot), Cmd) for r in fleet}
        leds = {r.robot: bus.publisher(bus.keys.hw_led(r.robot), Led) for r in fleet}
        shown: dict[str, tuple[int, int, int]] = {}
        sent: dict[str, tuple[float, float]] = {}
        status = StatusReporter(bus)
        ticks = 0
        next_all = time.monotonic()
        while not stop.is_set():
            # A robot acts on a roll when it arrives: its new motion goes out at once, and
            # every robot's motion at rate_hz besides (so the simulator's watchdog stays fed).
            written.wait(max(0.0, next_all - time.monotonic()))
            written.clear()
            every = time.monotonic() >= next_all
            if every:
                next_all = max(next_all + period, time.monotonic())
                ticks += 1
            for r in fleet:
                vx, vy = r.velocity()
                if every or sent.get(r.robot) != (vx, vy):
                    sent[r.robot] = (vx, vy)
                    motion[r.robot].send(robot=r.robot, vx=vx, vy=vy, source_stamp=None)
                if shown.get(r.robot) != r.led:
                    shown[r.robot] = r.led
                    leds[r.robot].send(robot=r.robot, **led_fields(r.led))
            status.maybe_publish(counters=_counters(server, fleet, ticks))
        status.final(_counters(server, fleet, ticks))
    return 0


def _counters(server: EmulatorServer, fleet: list[EmulatedSphero], ticks: int) -> dict[str, float]:
    c = server.counters
    return {
        "ticks": ticks,
        "links": c.links,
        "connected": sum(r.connected for r in fleet),
        "refused": c.refused,
        "dropped_links": c.dropped_links,
        "corrupted_answers": c.corrupted,
        "bad_checksum_answers": c.bad_checksums,
        "packets": sum(r.counters.packets for r in fleet),
        "corrupt_packets": sum(r.counters.corrupt for r in fleet),
        "rolls": sum(r.counters.by_command.get("roll", 0) for r in fleet),
        "motion_timeouts": sum(r.counters.motion_timeouts for r in fleet),
    }


if __name__ == "__main__":
    sys.exit(run_role("sphero-emulator", main))
