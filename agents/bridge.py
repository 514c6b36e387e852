"""The bridge: ``cmd/<id>`` and ``led/<id>`` in, Sphero packets out, one worker per robot."""

from __future__ import annotations

import json
import logging
import sys
import threading
import time
from pathlib import Path
from typing import Any

from swarm.bridge import inventory as inv
from swarm.bridge.config import BridgeConfig
from swarm.bridge.link import LinkStats, ble_adapter, tcp_adapter
from swarm.bridge.sphero import SpheroRobot
from swarm.bridge.worker import RobotWorker, WorkerSettings
from swarm.bus import Bus, Publisher
from swarm.config import BusConfig, ConfigError
from swarm.keys import last_part
from swarm.launch.roles import run_role
from swarm.messages import MAX_LATENCY_SAMPLES, Cmd, Led, Status, Stop
from swarm.runtime.loop import RateLoop
from swarm.runtime.shutdown import install_stop_flag
from swarm.runtime.status import StatusReporter

log = logging.getLogger("swarm.bridge")

JOIN_S = 3.0
"""Each worker gets this long to stop its robot and close its link at exit [s]."""


def main(bus_cfg: BusConfig, *, bridge: BridgeConfig, stop: threading.Event | None = None) -> int:
    """Drive the inventory's robots from ``cmd/<id>`` and ``led/<id>`` (see :mod:`swarm.bridge`).

    Per robot: ``status/bridge/<id>`` (link state, battery, command age) every second. A
    ``stop`` broadcast stops and holds every robot until released. At exit (SIGINT/SIGTERM or
    ``stop``) every robot is stopped and its link closed; the exit report names robots that
    never connected. Exit status 0 even then: the others ran (the report says which did not).
    """
    cfg = bridge
    stop = stop if stop is not None else install_stop_flag()
    if not cfg.inventory:
        raise ConfigError("--inventory must name the fleet's inventory file")
    fleet = inv.load(cfg.inventory)
    robots = cfg.robots or fleet.ids
    fleet.require(robots, f"--inventory {cfg.inventory}")
    endpoint = inv.tcp_endpoint(cfg.adapter or fleet.adapter)
    workers: dict[str, RobotWorker] = {}
    stats: dict[str, LinkStats] = {}
    for i, rid in enumerate(robots):
        entry = fleet.entry(rid)
        stats[rid] = LinkStats()
        adapter = (
            tcp_adapter(*endpoint, stats=stats[rid], op_timeout=cfg.op_timeout)
            if endpoint is not None
            else ble_adapter(stats=stats[rid], op_timeout=cfg.op_timeout)
        )
        settings = WorkerSettings(
            cmd_timeout=cfg.cmd_timeout,
            max_speed=cfg.max_speed,
            start_delay=i * cfg.stagger,
            retry_initial=cfg.retry_initial,
            retry_max=cfg.retry_max,
            max_attempts=cfg.max_attempts,
            battery_every=cfg.battery_every,
        )
        workers[rid] = RobotWorker(
            rid, entry.calibration, _connector(entry, adapter, stats[rid], cfg), settings
        )
    with Bus(bus_cfg, "bridge", cfg.id) as bus:
        unknown = [0]

        def on_cmd(key: str, msg: Cmd) -> None:
            w = workers.get(last_part(key))
            if w is None:
                unknown[0] += 1
                bus.stats.count_dropped("cmd", f"{key}: no such robot on this bridge")
                return
            w.command(msg.vx, msg.vy, msg.t)

        def on_led(key: str, msg: Led) -> None:
            w = workers.get(last_part(key))
            if w is None:
                bus.stats.count_dropped("led", f"{key}: no such robot on this bridge")
                return
            s = msg.brightness
            w.set_led(round(msg.r * s), round(msg.g * s), round(msg.b * s))

        def on_stop(key: str, msg: Stop) -> None:
            log.warning(
                "stop broadcast (%s): %s", "engaged" if msg.engaged else "released", msg.reason
            )
            for w in workers.values():
                w.emergency_stop(msg.engaged)

        bus.latest(bus.keys.cmd(), Cmd, on_message=on_cmd)
        bus.latest(bus.keys.led(), Led, on_message=on_led)
        bus.latest(bus.keys.stop(), Stop, on_message=on_stop)
        links = {
            rid: bus.publisher(bus.keys.status("bridge", rid), Status, express=False)
            for rid in robots
        }
        status = StatusReporter(bus)
        for w in workers.values():
            w.start()
        loop = RateLoop(1.0, stop)
        while loop.wait():
            for rid, w in workers.items():
                _send_link(links[rid], w, stats[rid], _state(w))
            status.maybe_publish(counters=_counters(workers, unknown[0]))
        for w in workers.values():
            w.stop()
        deadline = time.monotonic() + JOIN_S
        for w in workers.values():
            w.join(timeout=max(0.0, deadline - time.monotonic()))
        for rid, w in workers.items():
            _send_link(links[rid], w, stats[rid], "stopping")
        status.final(_counters(workers, unknown[0]))
    report = exit_report(workers, stats)
    for line in report["lines"]:
        print(f"swarm agent bridge: {line}", file=sys.stderr)
    if cfg.report:
        Path(cfg.report).write_text(json.dumps(report, indent=2) + "\n")
    return 0


def _connector(entry: inv.RobotEntry, adapter: type, stats: LinkStats, cfg: BridgeConfig) -> Any:
    def connect() -> SpheroRobot:
        return SpheroRobot(
            entry,
            adapter,
            stats,
            write_interval=cfg.write_interval,
            response_timeout=cfg.response_timeout,
            scan_timeout=cfg.scan_timeout,
            motion_timeout=cfg.motion_timeout,
        )

    return connect


def _send_link(pub: Publisher[Status], w: RobotWorker, stats: LinkStats, state: str) -> None:
    """One robot's status on ``status/bridge/<robot>``, with the latencies since the last."""
    pub.send(
        role="bridge",
        id=w.robot,
        state=state,
        counters=w.snapshot() | _link_counters(stats),
        mode=None,
        latency_ms=tuple(w.take_latencies()[-MAX_LATENCY_SAMPLES:]),
    )


def _state(w: RobotWorker) -> str:
    return {"connected": "running", "closed": "stopping"}.get(w.state, "starting")


def _link_counters(s: LinkStats) -> dict[str, float]:
    with s.lock:
        return {
            "corrupt_packets": float(s.corrupt_packets),
            "skipped_bytes": float(s.skipped_bytes),
            "decoder_errors": float(s.callback_errors),
            "writes": float(s.writes),
        }


def _counters(workers: dict[str, RobotWorker], unknown: int) -> dict[str, float]:
    return {
        "robots": float(len(workers)),
        "connected": float(sum(w.state == "connected" for w in workers.values())),
        "never_connected": float(sum(not w.ever_connected for w in workers.values())),
        "watchdog_stops": float(sum(w.watchdog_stops for w in workers.values())),
        "cmd_clamped": float(sum(w.cmd_clamped for w in workers.values())),
        "cmd_refused": float(sum(w.cmd_refused for w in workers.values())),
        "unknown_robot_cmd": float(unknown),
    }


def exit_report(workers: dict[str, RobotWorker], stats: dict[str, LinkStats]) -> dict[str, Any]:
    """Per robot: connections, drops, final state, why it failed; and one line per robot."""
    robots: dict[str, Any] = {}
    lines: list[str] = []
    for rid, w in workers.items():
        snap = w.snapshot() | _link_counters(stats[rid])
        robots[rid] = {
            "ever_connected": w.ever_connected,
            "state": w.state,
            "last_error": w.detail,
            "battery_v": snap.get("battery_v"),
        } | {k: int(v) for k, v in snap.items() if k not in ("battery_v", "cmd_age_s", "link")}
        if not w.ever_connected:
            why = f": {w.detail}" if w.detail else ""
            lines.append(f"{rid} never connected ({w.attempts} attempts){why}")
        else:
            lines.append(
                f"{rid}: {w.connects} connection(s), {w.drops} drop(s), {w.rolls} rolls, "
                f"{w.watchdog_stops} watchdog stop(s), "
                f"{snap['corrupt_packets']:.0f} corrupt packets"
            )
    never = sorted(r for r, w in workers.items() if not w.ever_connected)
    return {"robots": robots, "never_connected": never, "lines": lines}


if __name__ == "__main__":
    sys.exit(run_role("bridge", main))
