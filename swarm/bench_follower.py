"""``swarm bench follower``: what one follower process costs, and how soon it answers.

A router and one follower (``python -m agents.follower``, the shipped policies) run as
processes; this process plays the tracker: it publishes ``sense/f1`` at ``--sense-hz`` (the
leader on a slow circle around the follower's target, ``--neighbours`` other robots nearby) and
reads ``cmd/f1``. For each ``--control`` mode it reports:

- ``cpu_ms_per_s``: the follower's CPU time per second of the measurement (user + system, from
  ``/proc/<pid>/stat``) [ms/s]; the issue's goal is 10 at 20 Hz;
- ``commands_per_s``, and the latency [ms] from a sense message's send stamp to the send stamp
  of the command computed from it (p50, p99; one host, one clock).

``--floor`` adds a run of the *floor*: the least a Python process can do with the same stream
(:func:`floor_main`, ``python -m swarm.bench_follower ENDPOINT``): one Zenoh subscriber
whose callback unpacks the msgpack and wakes the main thread, which runs the reach model's
network (numpy, the follower's forward pass) on the first four entries and publishes a command.
No validation, shield, filter, watchdog, pacing or status: what the follower's features cost is
its figure less the floor's.

Nothing else runs beside them, so the figure is the process's own cost, not a share of a loaded
machine's (``swarm bench scale`` gives that).
"""

from __future__ import annotations

import math
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from swarm.bus import Bus
from swarm.config import CONTROL_MODES, BusConfig, ConfigError, opt
from swarm.launch.local import child_env
from swarm.launch.supervisor import process_cpu_seconds
from swarm.messages import Cmd, Sense, SenseEntry, Status, entry
from swarm.metrics import latency_summary

LOOP_COUNTERS = (
    *("ticks", "missed_ticks", "input_ticks", "deadline_ticks"),
    *("held_ticks", "held_ms", "skipped_inputs"),
)
"""The follower's loop counters in its last status (since its start), kept in the report."""


@dataclass(frozen=True)
class FollowerBenchConfig:
    """swarm bench follower: one follower process's CPU per second and its sense-to-command
    latency, on a synthetic sense stream."""

    control: tuple[str, ...] = opt(CONTROL_MODES, "follower --control modes, comma-separated")
    sense_hz: float = opt(20.0, "rate of the sense messages [Hz]")
    neighbours: int = opt(4, "other robots in each sense message besides the leader")
    seconds: float = opt(20.0, "length of each measurement [s]")
    warmup: float = opt(3.0, "time before the measurement starts [s]")
    floor: bool = opt(False, "also measure the floor: a bare Zenoh process with the same network")
    port: int = opt(7467, "loopback port of the router")
    out: str = opt("runs/bench", "directory of follower.json")

    def __post_init__(self) -> None:
        bad = [m for m in self.control if m not in CONTROL_MODES]
        if bad or not self.control:
            raise ConfigError(f"--control must be event and/or tick, got {','.join(bad)!r}")
        for name in ("sense_hz", "seconds", "warmup"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"--{name.replace('_', '-')} must be positive, got {v}")
        if not 0 <= self.neighbours <= 30:
            raise ConfigError(f"--neighbours must be in 0..30, got {self.neighbours}")


def sense_entries(k: int, hz: float, neighbours: int) -> tuple[SenseEntry, ...]:
    """What f1 (offset (0, -0.3) from the leader) sees at message ``k``: the leader on a slow
    circle of 5 cm around the point 0.3 m ahead, and ``neighbours`` robots at rest around it."""
    phase = 2.0 * math.pi * 0.05 * k / hz
    lx, ly = 0.05 * math.cos(phase), 0.3 + 0.05 * math.sin(phase)
    out = [entry("leader", math.atan2(ly, lx), math.hypot(lx, ly), leader=True)]
    for i in range(neighbours):
        bearing = math.remainder(math.pi * (1.2 + 0.6 * i / max(1, neighbours)), 2.0 * math.pi)
        out.append(entry(f"f{i + 2}", bearing, 0.25 + 0.05 * i))
    return tuple(out)


def measure(cfg: FollowerBenchConfig, control: str) -> dict[str, Any]:
    """One follower in ``control`` mode: its CPU, command rate and latency (see the module)."""
    endpoint = f"tcp/127.0.0.1:{cfg.port}"
    py = [sys.executable, "-m"]
    env = child_env()
    router = subprocess.Popen(
        [*py, "agents.router", "--mode=router", f"--listen={endpoint}"],
        env=env,
        start_new_session=True,
    )
    follower: subprocess.Popen[bytes] | None = None
    try:
        time.sleep(0.5)
        command = (
            [*py, "swarm.bench_follower", endpoint]
            if control == "floor"
            else [*py, "agents.follower", f"--connect={endpoint}", f"--control={control}"]
        )
        follower = subprocess.Popen(command, env=env, start_new_session=True)
        with Bus(BusConfig(mode="client", connect=(endpoint,)), "tracker", "bench") as bus:
            pub = bus.publisher(bus.keys.sense("f1"), Sense)
            cmds = bus.subscribe(bus.keys.cmd("f1"), Cmd, capacity=4096)
            statuses = bus.latest(bus.keys.status("follower", "f1"), Status)
            sent: dict[float, float] = {}
            latencies: list[float] = []
            n_cmds = 0
            start = time.monotonic()
            measuring_from: float | None = None
            cpu0 = 0.0
            k = 0
            while True:
                now = time.monotonic()
                if measuring_from is None and now - start >= cfg.warmup:
                    measuring_from, cpu0 = now, process_cpu_seconds(follower.pid)
                    sent.clear()
                    cmds.drain()
                if measuring_from is not None and now - measuring_from >= cfg.seconds:
                    break
                if follower.poll() is not None:
                    raise RuntimeError(f"the follower exited ({follower.returncode})")
                stamp = time.time()
                msg = pub.send(
                    robot="f1", stamp=stamp, entries=sense_entries(k, cfg.sense_hz, cfg.neighbours)
                )
                sent[msg.stamp] = msg.t
                k += 1
                for _, c in cmds.drain():
                    if measuring_from is None:
                        continue
                    n_cmds += 1
                    if c.source_stamp is not None and c.source_stamp in sent:
                        latencies.append((c.t - sent.pop(c.source_stamp)) * 1000.0)
                time.sleep(max(0.0, start + k / cfg.sense_hz - time.monotonic()))
            assert measuring_from is not None
            elapsed = time.monotonic() - measuring_from
            if not latencies:
                raise RuntimeError("the follower computed no command from the sense messages")
            status = statuses.poll()
            counters = status.counters if status is not None else {}
            cpu = process_cpu_seconds(follower.pid) - cpu0
    finally:
        for p in (follower, router):
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGINT)
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
    return {
        "control": control,
        "sense_hz": cfg.sense_hz,
        "entries": 1 + cfg.neighbours,
        "seconds": elapsed,
        "cpu_ms_per_s": 1000.0 * cpu / elapsed,
        "commands_per_s": n_cmds / elapsed,
        "latency_ms": latency_summary(latencies),
        "loop": {k: counters[k] for k in LOOP_COUNTERS if k in counters},
    }


def run_follower_bench(cfg: FollowerBenchConfig) -> dict[str, Any]:
    """Every mode of ``cfg`` in turn: ``{"runs": [...]}``, also in ``cfg.out/follower.json``."""
    import json

    modes = (*cfg.control, "floor") if cfg.floor else cfg.control
    runs = [measure(cfg, mode) for mode in modes]
    data = {"bench": "follower", "runs": runs}
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "follower.json").write_text(json.dumps(data, indent=2) + "\n")
    return data


def follower_table(data: dict[str, Any]) -> str:
    """A :func:`run_follower_bench` result as a Markdown table."""
    lines = [
        "| control | sense [Hz] | entries | CPU [ms/s] | commands/s | latency p50 [ms] "
        "| latency p99 [ms] |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in data["runs"]:
        lat = r["latency_ms"] or {}
        p50, p99 = lat.get("p50"), lat.get("p99")
        lines.append(
            f"| {r['control']} | {r['sense_hz']:g} | {r['entries']} | {r['cpu_ms_per_s']:.1f} "
            f"| {r['commands_per_s']:.1f} | {'-' if p50 is None else f'{p50:.2f}'} "
            f"| {'-' if p99 is None else f'{p99:.2f}'} |"
        )
    return "\n".join(lines)


def floor_main(endpoint: str) -> int:
    """The floor process of ``--floor`` (see the module docstring): until SIGINT/SIGTERM,
    answer each ``sense/f1`` with a ``cmd/f1`` from the shipped reach network."""
    import threading

    import msgpack
    import numpy as np

    from swarm.geometry import HEADING_VECTORS, N_ACTIONS
    from swarm.messages import encode
    from swarm.policy.dqn import DQNPolicy, layers_forward
    from swarm.policy.registry import model_path
    from swarm.robot import RobotSpec
    from swarm.runtime.shutdown import install_stop_flag

    layers = DQNPolicy(model_path("", "reach"))._layers
    width = layers[0][0].shape[1]  # the network's input: the encoded state and the mask
    speed = RobotSpec().speed
    wake = threading.Event()
    stop = install_stop_flag(wake=wake)
    latest: list[dict[str, Any]] = []

    def on_sample(sample: Any) -> None:
        latest[:] = [msgpack.unpackb(sample.payload.to_bytes())]
        wake.set()

    with Bus(BusConfig(mode="client", connect=(endpoint,)), "follower", "f1") as bus:
        sub = bus.session.declare_subscriber(bus.keys.sense("f1"), on_sample)
        pub = bus.session.declare_publisher(bus.keys.cmd("f1"))
        seq = 0
        while not stop.is_set():
            wake.wait(0.1)
            wake.clear()
            if not latest:
                continue
            sense = latest.pop()
            x = [0.0] * width
            for i, e in enumerate(sense["entries"][:4]):
                b, d = e["bearing"], e["distance"]
                x[3 * i : 3 * i + 3] = (math.cos(b), math.sin(b), min(d, 2.0) / 2.0)
            q = layers_forward(layers, np.array(x, dtype=np.float32)).tolist()
            hx, hy = HEADING_VECTORS[max(range(N_ACTIONS), key=q.__getitem__)]
            cmd = Cmd(
                seq=seq,
                t=time.time(),
                robot="f1",
                vx=speed * hx,
                vy=speed * hy,
                source_stamp=sense["stamp"],
            )
            pub.put(encode(cmd))
            seq += 1
        sub.undeclare()
        pub.undeclare()
    return 0


if __name__ == "__main__":
    sys.exit(floor_main(sys.argv[1]))
