"""``swarm bench train-scale``: what more actors buy, on this machine and across hosts.

For each actor count K one ``swarm train`` of the reaching model for ``minutes`` (same seed and
recipe): env steps/s and updates/s over the run, the time and env steps to the first validation
at or above 0.90 / 0.95 / 0.97 success, the best validation, and the scaling efficiency
``steps/s(K) / (K * steps/s(1))``. ``hosts local`` runs every process here
(:func:`~swarm.launch.train.run_train`); ``hosts netns`` puts the router and the learner on one
network-namespace host and each actor on its own (``infra/netns.py`` hosts, run by
:func:`~swarm.launch.hosts.run_hosts`: the experience and parameters cross veth links and a
bridge, as between machines; needs root and iproute2).

Every figure comes from the run's own ``scalars.csv`` (one row per validation) and
``summary.json``.
"""

from __future__ import annotations

import contextlib
import csv
import importlib.util
import json
import math
import sys
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any, TextIO

from swarm.config import ConfigError, opt

LEVELS = (0.90, 0.95, 0.97)
"""Validation success levels whose first crossing is reported."""
HOST_MODES = ("local", "netns")


@dataclass(frozen=True)
class TrainScaleBenchConfig:
    """swarm bench train-scale: env steps/s, updates/s and time to validation success per
    number of actors."""

    actors: tuple[int, ...] = opt((1, 2, 4), "actor counts, comma-separated")
    minutes: float = opt(3.0, "training time of each run [min]")
    hosts: tuple[str, ...] = opt(
        ("local",), "where: local, netns (each actor on its own namespace host), comma-separated"
    )
    seed: int = opt(0, "seed of every run")
    n_envs: int = opt(128, "environments per actor")
    eval_every_s: float = opt(10.0, "seconds between validations [s]")
    eval_episodes: int = opt(500, "episodes of one validation")
    port: int = opt(7481, "router port (loopback, or the namespace host's address)")
    out: str = opt("runs/bench", "directory of train-scale.json and the runs")

    def __post_init__(self) -> None:
        if not self.actors or any(not 1 <= k <= 64 for k in self.actors):
            raise ConfigError(f"--actors must be counts in 1..64, got {self.actors}")
        if not self.hosts or any(h not in HOST_MODES for h in self.hosts):
            raise ConfigError(f"--hosts must be of {', '.join(HOST_MODES)}, got {self.hosts}")
        if not (math.isfinite(self.minutes) and self.minutes > 0):
            raise ConfigError(f"--minutes must be positive, got {self.minutes}")
        if not (math.isfinite(self.eval_every_s) and self.eval_every_s > 0):
            raise ConfigError(f"--eval-every-s must be positive, got {self.eval_every_s}")
        if self.n_envs < 1 or self.eval_episodes < 1:
            raise ConfigError("--n-envs and --eval-episodes must be >= 1")
        if not 1 <= self.port <= 65535:
            raise ConfigError(f"--port must be in 1..65535, got {self.port}")


def read_scalars(path: Path) -> list[dict[str, float]]:
    """The rows of a run's ``scalars.csv`` as numbers (empty cells left out)."""
    if not path.exists():
        return []
    with open(path, newline="") as f:
        return [
            {k: float(v) for k, v in row.items() if v not in ("", None)}
            for row in csv.DictReader(f)
        ]


def run_figures(rows: list[dict[str, float]], summary: dict[str, Any]) -> dict[str, Any]:
    """One run's figures from its validation rows (``time_s`` [s], ``env_steps``, ``updates``,
    ``received``, ``success_rate``, ``collision_rate``) and its summary. ``taken_in``: the
    share of the actors' env steps whose transitions the learner took into its replay
    (``received / env_steps``; under 1 where batches were lost on the way, or overwritten in
    the learner's channel because it fell behind; None for runs written before ``received``
    was a column). ``overwritten``: the batches the learner's experience channel overwrote
    because it fell behind (its ``summary.json``; None for older runs)."""
    if not rows:
        return {"ok": False, "message": "no validation row", "summary_ok": summary.get("ok")}
    last = rows[-1]
    t = last["time_s"]
    reach: dict[str, Any] = {}
    for level in LEVELS:
        hit = next((r for r in rows if r.get("success_rate", -1.0) >= level), None)
        reach[f"{level:.2f}"] = (
            None if hit is None else {"time_s": hit["time_s"], "env_steps": int(hit["env_steps"])}
        )
    best = max(rows, key=lambda r: (r.get("success_rate", -1.0), -r.get("collision_rate", 1.0)))
    return {
        "ok": True,
        "validations": len(rows),
        "time_s": t,
        "env_steps": int(last["env_steps"]),
        "updates": int(last["updates"]),
        "env_steps_per_s": last["env_steps"] / t if t > 0 else math.nan,
        "updates_per_s": last["updates"] / t if t > 0 else math.nan,
        "taken_in": (
            last["received"] / last["env_steps"]
            if "received" in last and last["env_steps"] > 0
            else None
        ),
        "first_at": reach,
        "best": {
            "success_rate": best.get("success_rate"),
            "collision_rate": best.get("collision_rate"),
            "time_s": best["time_s"],
        },
        "overwritten": summary.get("overwritten"),
        "summary_ok": summary.get("ok"),
    }


def _netns() -> ModuleType:
    """``infra/netns.py`` of this checkout (not part of an installed wheel)."""
    path = Path(__file__).resolve().parents[1] / "infra" / "netns.py"
    if not path.exists():
        raise ConfigError(f"--hosts netns needs the repository's infra/netns.py (not at {path})")
    spec = importlib.util.spec_from_file_location("swarm_infra_netns", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


@contextlib.contextmanager
def _linked(stop: threading.Event) -> Iterator[threading.Event]:
    """A run's own stop event (a training sets it when its learner ends), also set by
    ``stop`` (Ctrl-C of the bench)."""
    own, done = threading.Event(), threading.Event()

    def follow() -> None:
        while not done.is_set():
            if stop.wait(0.2):
                own.set()
                return

    watcher = threading.Thread(target=follow, name="bench-stop", daemon=True)
    watcher.start()
    try:
        yield own
    finally:
        done.set()
        watcher.join()


@contextlib.contextmanager
def _console(path: Path) -> Iterator[TextIO]:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as f:
        yield f


def _one(cfg: TrainScaleBenchConfig, mode: str, k: int, stop: threading.Event) -> dict[str, Any]:
    from swarm.learn.config import TrainConfig

    out = Path(cfg.out) / "train-scale" / f"{mode}-{k}"
    options: dict[str, Any] = {
        "model": "reach",
        "actors": k,
        "minutes": cfg.minutes,
        "seed": cfg.seed,
        "n_envs": cfg.n_envs,
        "eval_every_s": cfg.eval_every_s,
        "eval_episodes": cfg.eval_episodes,
        "out": str(out),
    }
    with _console(out / "console.log") as console, _linked(stop) as run_stop:
        if mode == "local":
            from swarm.launch.train import run_train

            rc = run_train(
                TrainConfig(**options), None, f"tcp/127.0.0.1:{cfg.port}", run_stop, console
            )
        else:
            from swarm.launch.hosts import parse_plan, run_hosts

            netns = _netns()
            reason = netns.unavailable()
            if reason:
                raise ConfigError(f"--hosts netns: {reason}")
            with netns.hosts(k + 1) as net:
                hosts = {
                    f"h{i}": {"address": net.address(i), "netns": net.ns(i)}
                    for i in range(1, k + 2)
                }
                plan = parse_plan(
                    {
                        "run": "train",
                        "port": cfg.port,
                        "hosts": hosts,
                        "place": {
                            "router": "h1",
                            "learner": "h1",
                            "actor": [f"h{i}" for i in range(2, k + 2)],
                        },
                        "options": {k: v for k, v in options.items() if k != "out"},
                    }
                )
                rc, _ = run_hosts(plan, out, run_stop, console)
    summary_path = out / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    return {
        "hosts": mode,
        "actors": k,
        "exit_code": rc,
        "out": str(out),
        **run_figures(read_scalars(out / "scalars.csv"), summary),
    }


def run_train_scale_bench(
    cfg: TrainScaleBenchConfig, stop: threading.Event | None = None
) -> dict[str, Any]:
    """Every (hosts, actors) run in turn; ``{"runs": [...]}`` with each run's figures and its
    scaling efficiency against the same hosts' one-actor run (where there is one); also
    written to ``cfg.out/train-scale.json``."""
    from swarm.learn.env import jit

    stop = stop if stop is not None else threading.Event()
    runs = []
    for mode in cfg.hosts:
        for k in cfg.actors:
            if stop.is_set():
                break
            runs.append(_one(cfg, mode, k, stop))
    for r in runs:
        one = next(
            (x for x in runs if x["hosts"] == r["hosts"] and x["actors"] == 1 and x["ok"]), None
        )
        r["efficiency"] = (
            r["env_steps_per_s"] / (r["actors"] * one["env_steps_per_s"])
            if one is not None and r["ok"]
            else None
        )
    data = {"config": {**cfg.__dict__}, "engine": jit.ENGINE, "runs": runs}
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "train-scale.json").write_text(json.dumps(data, indent=2, default=list) + "\n")
    return data


def train_scale_table(data: dict[str, Any]) -> str:
    """A :func:`run_train_scale_bench` result as a Markdown table."""

    def at(r: dict[str, Any], level: str) -> str:
        hit = (r.get("first_at") or {}).get(level)
        return "-" if hit is None else f"{hit['time_s']:.0f} s, {hit['env_steps'] / 1e6:.1f} M"

    lines = [
        "| hosts | actors | env steps/s | efficiency | taken in | updates/s | 0.90 | 0.95 "
        "| 0.97 | best (at) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in data["runs"]:
        if not r.get("ok"):
            lines.append(f"| {r['hosts']} | {r['actors']} | failed: {r.get('message')} |")
            continue
        eff = "-" if r["efficiency"] is None else f"{100 * r['efficiency']:.0f} %"
        taken = "-" if r.get("taken_in") is None else f"{100 * r['taken_in']:.0f} %"
        best = r["best"]
        lines.append(
            f"| {r['hosts']} | {r['actors']} | {r['env_steps_per_s']:.0f} | {eff} | {taken} | "
            f"{r['updates_per_s']:.0f} | {at(r, '0.90')} | {at(r, '0.95')} | {at(r, '0.97')} | "
            f"{best['success_rate']:.3f} ({best['time_s']:.0f} s) |"
        )
    return "\n".join(lines)
