"""``swarm bench bridge``: the bridge's figures on emulated Spheros, from real processes.

1. **Link**: a router, the emulator and the bridge as processes; this process publishes
   ``cmd/<id>`` for every robot at the control rate (a new velocity each time) and reads
   ``hw/cmd/<id>``, what the emulated robots execute.
   - *latency*: from a command's send stamp to the link's acknowledgement of the roll packet it
     became (the bridge measures it per roll and reports it in ``status/bridge/<id>``);
   - *stop after a follower's death*: one robot at a time, its commands stop (to the bridge, a
     follower that died); the time from its last command's send to the first stop the emulated
     robot executes (``hw/cmd`` zero), the others driving on.
2. **Formation**: ``swarm up`` on the simulator alone, then ``--robots emulated``, same seed,
   formation and duration: the formation errors and their ratio.
"""

from __future__ import annotations

import dataclasses
import math
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from swarm.bridge import inventory as inv
from swarm.bridge.config import emulated_name
from swarm.bus import Bus
from swarm.config import BusConfig, ConfigError, opt
from swarm.launch.local import child_env
from swarm.launch.up import UpConfig, run_up
from swarm.messages import Cmd, Status
from swarm.metrics import latency_summary


@dataclass(frozen=True)
class BridgeBenchConfig:
    """swarm bench bridge: command latency and stop time on the emulated link, and formation
    error through emulated Spheros against the simulator."""

    robots: int = opt(4, "robots on the link (leader and followers)")
    seconds: float = opt(20.0, "length of the latency measurement [s]")
    deaths: int = opt(12, "commands-stop events measured (robots in turn)")
    rate_hz: float = opt(20.0, "command rate per robot [Hz] (the control rate)")
    followers: int = opt(3, "followers of the two formation runs; 0: skip them")
    duration: float = opt(40.0, "length of each formation run [s]")
    seed: int = opt(0, "seed of the formation runs")
    port: int = opt(7463, "loopback port of the routers")
    out: str = opt("runs/bench", "directory of bridge.json and the runs")

    def __post_init__(self) -> None:
        if not 1 <= self.robots <= 64:
            raise ConfigError(f"--robots must be in 1..64, got {self.robots}")
        for name in ("seconds", "rate_hz", "duration"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"--{name.replace('_', '-')} must be positive, got {v}")
        if self.deaths < 0 or self.followers < 0:
            raise ConfigError("--deaths and --followers must be >= 0")


def _free_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _spawn(argv: list[str], log: Path) -> subprocess.Popen[bytes]:
    with log.open("ab") as f:
        return subprocess.Popen(
            [sys.executable, "-m", *argv],
            stdout=f,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            env=child_env(),
        )


def _end(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def run_link_bench(cfg: BridgeBenchConfig, out: Path, stop: threading.Event) -> dict[str, Any]:
    """Part 1 of the module's doc: latency samples and stop times."""
    ids = tuple(f"r{i}" for i in range(1, cfg.robots + 1))
    emu_port = _free_port()
    endpoint = f"tcp/127.0.0.1:{cfg.port}"
    inventory = out / "inventory.yaml"
    inv.Inventory(
        tuple(inv.RobotEntry(r, name=emulated_name(r)) for r in ids),
        adapter=f"tcp://127.0.0.1:{emu_port}",
    ).save(inventory)
    router = BusConfig(mode="router", listen=(endpoint,))
    with Bus(router, "router", "bench"):
        emu = _spawn(
            ["agents.sphero_emulator", "--connect", endpoint, "--serve",
             f"127.0.0.1:{emu_port}", "--robots", ",".join(ids), "--rate-hz", "50"],
            out / "emulator.log",
        )  # fmt: skip
        bridge = _spawn(
            ["agents.bridge", "--connect", endpoint, "--inventory", str(inventory),
             "--stagger", "0.05"],
            out / "bridge.log",
        )  # fmt: skip
        try:
            return _measure(cfg, ids, endpoint, stop)
        finally:
            _end(bridge)
            _end(emu)


def _measure(
    cfg: BridgeBenchConfig, ids: tuple[str, ...], endpoint: str, stop: threading.Event
) -> dict[str, Any]:
    with Bus(BusConfig(connect=(endpoint,)), "bench", "bridge") as bus:
        statuses = bus.subscribe(bus.keys.status("bridge", "*"), Status)
        motions = bus.subscribe(bus.keys.hw_cmd(), Cmd, capacity=1 << 16)
        pubs = {r: bus.publisher(bus.keys.cmd(r), Cmd) for r in ids}
        latency: list[float] = []
        connected: set[str] = set()
        deadline = time.monotonic() + 30.0
        while connected != set(ids) and time.monotonic() < deadline and not stop.is_set():
            for key, st in statuses.drain():
                if st.counters.get("connected") == 1.0:
                    connected.add(key.rsplit("/", 1)[1])
            time.sleep(0.05)
        if connected != set(ids):
            raise RuntimeError(f"robots never connected: {sorted(set(ids) - connected)}")
        period = 1.0 / cfg.rate_hz
        silent: dict[str, float] = {}  # robot -> send time of its last command
        last_sent: dict[str, float] = {}
        stops: list[float] = []
        k, t0 = 0, time.monotonic()
        next_death = t0 + 2.0
        end = t0 + cfg.seconds
        while not stop.is_set() and (time.monotonic() < end or len(stops) < cfg.deaths):
            if time.monotonic() > end + 60.0:
                break
            now = time.monotonic()
            for i, r in enumerate(ids):
                if r in silent:
                    continue
                a = 0.3 * k + i
                sent = pubs[r].send(
                    robot=r, vx=0.12 * math.cos(a), vy=0.12 * math.sin(a), source_stamp=None
                )
                last_sent[r] = sent.t
            k += 1
            for key, m in motions.drain():
                r = key.rsplit("/", 1)[1]
                if r in silent and m.vx == 0.0 and m.vy == 0.0:
                    stops.append(m.t - silent.pop(r))
            for key, st in statuses.drain():
                if key.rsplit("/", 1)[1] in ids:
                    latency.extend(st.latency_ms)
            if now >= next_death and not silent and len(stops) < cfg.deaths:
                r = ids[len(stops) % len(ids)]
                silent[r] = last_sent[r]
                next_death = now + 2.0
            time.sleep(max(0.0, t0 + k * period - time.monotonic()))
        time.sleep(1.5)
        for key, st in statuses.drain():
            if key.rsplit("/", 1)[1] in ids:
                latency.extend(st.latency_ms)
    return {
        "robots": len(ids),
        "rate_hz": cfg.rate_hz,
        "latency_ms": latency_summary(latency),
        "stop_s": {
            "p50": _pct(stops, 50),
            "max": max(stops) if stops else None,
            "samples": len(stops),
        },
    }


def _pct(values: list[float], q: float) -> float | None:
    import numpy as np

    return float(np.percentile(values, q)) if values else None


def run_bridge_bench(cfg: BridgeBenchConfig, stop: threading.Event | None = None) -> dict[str, Any]:
    """Both parts of the module's doc; the summary, also in ``cfg.out/bridge.json``."""
    import json

    stop = stop if stop is not None else threading.Event()
    out = Path(cfg.out) / "bridge"
    out.mkdir(parents=True, exist_ok=True)
    print("swarm bench bridge: the emulated link ...", file=sys.stderr)
    summary: dict[str, Any] = {"bench": "bridge", "link": run_link_bench(cfg, out, stop)}
    runs: dict[str, Any] = {}
    if cfg.followers:
        base = UpConfig(
            followers=cfg.followers,
            duration=cfg.duration,
            seed=cfg.seed,
            listen=f"tcp/127.0.0.1:{cfg.port}",
            quiet=True,
        )
        for robots in ("sim", "emulated"):
            if stop.is_set():
                break
            print(f"swarm bench bridge: formation run, --robots {robots} ...", file=sys.stderr)
            up = dataclasses.replace(base, robots=robots, out=str(out / f"up-{robots}"))
            m = run_up(up, stop).metrics
            runs[robots] = {
                "ok": m.get("ok"),
                "message": m.get("message"),
                "formation_error_m": m.get("formation_error_m"),
                "collisions": m.get("collisions"),
                "latency_ms": m.get("latency_ms"),
                "bridge_latency_ms": m.get("bridge_latency_ms"),
            }
        sim = (runs.get("sim", {}).get("formation_error_m") or {}).get("mean")
        emu = (runs.get("emulated", {}).get("formation_error_m") or {}).get("mean")
        summary["formation"] = runs
        summary["formation_error_ratio"] = emu / sim if sim and emu else None
    (Path(cfg.out) / "bridge.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def bridge_table(summary: dict[str, Any]) -> str:
    """The summary as the Markdown tables of docs/benchmarks.md."""

    def f(x: Any, fmt: str) -> str:
        return "-" if x is None else format(x, fmt)

    link = summary["link"]
    lat, st = link["latency_ms"], link["stop_s"]
    lines = [
        "| robots | rate [Hz] | cmd -> packet p50 [ms] | p99 [ms] | samples "
        "| commands stop -> robot stops p50 [s] | max [s] | events |",
        "|---|---|---|---|---|---|---|---|",
        f"| {link['robots']} | {link['rate_hz']:g} | {f(lat['p50'], '.2f')} "
        f"| {f(lat['p99'], '.2f')} | {lat['samples']} | {f(st['p50'], '.3f')} "
        f"| {f(st['max'], '.3f')} | {st['samples']} |",
    ]
    runs = summary.get("formation") or {}
    if runs:
        lines += [
            "",
            "| robots | error mean [m] | error p95 [m] | collisions | follower latency p99 [ms] |",
            "|---|---|---|---|---|",
        ]
        for name, r in runs.items():
            err = r["formation_error_m"] or {}
            lines.append(
                f"| {name} | {f(err.get('mean'), '.4f')} | {f(err.get('p95'), '.4f')} "
                f"| {r['collisions']} | {f((r['latency_ms'] or {}).get('p99'), '.1f')} |"
            )
        lines.append(f"\nratio emulated / sim: {f(summary.get('formation_error_ratio'), '.2f')}")
    return "\n".join(lines)
