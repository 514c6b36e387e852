"""``swarm bench``: measured figures for docs/, each from real ``swarm up`` runs.

- ``formation``: formation error (mean, p95 after every follower reached), reach times,
  collisions and separation for each follower count x trajectory.
  With ``--camera truth,synthetic`` each run is made with both position sources.
- ``scale``: sense-to-command latency (p50, p99) and missed control ticks against the number of
  followers, and the largest count tested whose missed ticks stay under 1 %.
- ``tracker``: the camera pipeline on simulated sequences (:mod:`swarm.tracking.bench`).

Every run's full report stays under ``--out``; the summary is ``--out/<kind>.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import threading
from pathlib import Path
from typing import Any

from swarm.config import ConfigError, LeaderConfig
from swarm.launch.up import UpConfig, run_up

MISSED_TICKS_LIMIT = 0.01
"""Fraction of missed control ticks under which a follower count is 'held'."""


def _counts(text: str, name: str) -> list[int]:
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ConfigError(f"{name}: expected comma-separated integers, got {text!r}") from None
    if not values or min(values) < 1:
        raise ConfigError(f"{name}: expected positive integers, got {text!r}")
    return values


def _one(cfg: UpConfig, stop: threading.Event) -> dict[str, Any]:
    result = run_up(cfg, stop)
    m = result.metrics
    ticks = m.get("ticks") or 0
    missed = m.get("missed_ticks") or 0
    return {
        "followers": cfg.followers,
        "trajectory": cfg.trajectory,
        "camera": cfg.camera,
        "policy": cfg.policy,
        "formation": cfg.formation,
        "ok": m.get("ok"),
        "message": m.get("message"),
        "formation_error_m": m.get("formation_error_m"),
        "reach_time_s": m.get("reach_time_s"),
        "collisions": m.get("collisions"),
        "min_separation_m": m.get("min_separation_m"),
        "latency_ms": m.get("latency_ms"),
        "ticks": ticks,
        "missed_ticks": missed,
        "missed_fraction": missed / (ticks + missed) if ticks + missed else None,
        "dropped_messages": m.get("dropped_messages"),
        "cpu_cores_by_role": _by_role(m.get("cpu_cores") or {}),
        "report": str(result.out),
    }


def _by_role(cpu: dict[str, float]) -> dict[str, float]:
    out: dict[str, float] = {}
    for name, cores in cpu.items():
        role = name.split("/", 1)[0]
        out[role] = out.get(role, 0.0) + cores
    return out


def run_bench(ns: argparse.Namespace) -> int:
    """Run the benchmark named by ``ns.bench``; print a table (or JSON); 0 if every run was ok."""
    from swarm.runtime.shutdown import install_stop_flag

    if ns.bench == "learner":
        return _bench_learner(ns)
    if ns.bench == "actor":
        return _bench_actor(ns)
    if ns.bench == "tracker":
        return _bench_tracker(ns)
    stop = install_stop_flag()
    counts = _counts(ns.followers, "--followers")
    trajectories = [t for t in ns.trajectory.split(",") if t]
    cameras = [c for c in ns.camera.split(",") if c]
    out = Path(ns.out)
    rows: list[dict[str, Any]] = []
    for camera in cameras:
        for traj in trajectories:
            for n in counts:
                if stop.is_set():
                    break
                name = f"{traj}-{n}" if camera == "truth" else f"{traj}-{n}-{camera}"
                cfg = UpConfig(
                    followers=n,
                    trajectory=traj,
                    camera=camera,
                    policy=ns.policy,
                    duration=ns.duration,
                    seed=ns.seed,
                    spacing=ns.spacing,
                    formation="triangle" if ns.bench == "formation" else "grid",
                    out=str(out / ns.bench / name),
                    listen=f"tcp/127.0.0.1:{ns.port}",
                    quiet=True,
                )
                if ns.bench == "scale":
                    # Dense formations on a smaller circle so that many followers fit the arena.
                    cfg = dataclasses.replace(cfg, leader=LeaderConfig(size=0.3))
                print(
                    f"swarm bench {ns.bench}: {traj}, {n} followers, {camera} ...",
                    file=sys.stderr,
                )
                rows.append(_one(cfg, stop))
    summary: dict[str, Any] = {"bench": ns.bench, "duration_s": ns.duration, "runs": rows}
    if ns.bench == "scale":
        held = [
            r["followers"]
            for r in rows
            if r["ok"]
            and r["missed_fraction"] is not None
            and r["missed_fraction"] < MISSED_TICKS_LIMIT
        ]
        summary["max_followers_under_1pct_missed"] = max(held) if held else None
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{ns.bench}.json").write_text(json.dumps(summary, indent=2) + "\n")
    if ns.json:
        print(json.dumps(summary, indent=2))
    else:
        print(_table(ns.bench, rows))
        if ns.bench == "scale":
            print(f"largest count held (< 1% missed): {summary['max_followers_under_1pct_missed']}")
    return 0 if all(r["ok"] for r in rows) else 1


def _f(x: float | None, fmt: str) -> str:
    return "-" if x is None else format(x, fmt)


def _table(kind: str, rows: list[dict[str, Any]]) -> str:
    if kind == "formation":
        lines = [
            "| camera | trajectory | followers | error mean [m] | error p95 [m] | last reach [s] "
            "| collisions | min separation [m] |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for r in rows:
            err = r["formation_error_m"] or {}
            reach = [v for v in (r["reach_time_s"] or {}).values() if v is not None]
            last = max(reach) if reach and len(reach) == r["followers"] else None
            lines.append(
                f"| {r['camera']} | {r['trajectory']} | {r['followers']} "
                f"| {_f(err.get('mean'), '.4f')} "
                f"| {_f(err.get('p95'), '.4f')} | {_f(last, '.1f')} | {r['collisions']} "
                f"| {_f(r['min_separation_m'], '.3f')} |"
            )
        return "\n".join(lines)
    lines = [
        "| followers | latency p50 [ms] | latency p99 [ms] | ticks | missed | missed [%] "
        "| CPU followers [cores] | CPU tracker | CPU simulator | CPU router |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lat = r["latency_ms"] or {}
        frac = r["missed_fraction"]
        pct = None if frac is None else 100 * frac
        cpu = r["cpu_cores_by_role"]
        roles = ("follower", "tracker", "simulator", "router")
        lines.append(
            f"| {r['followers']} | {_f(lat.get('p50'), '.1f')} | {_f(lat.get('p99'), '.1f')} "
            f"| {r['ticks']} | {r['missed_ticks']} | {_f(pct, '.2f')} "
            + "".join(f"| {_f(cpu.get(role), '.2f')} " for role in roles)
            + "|"
        )
    return "\n".join(lines)


def _write(out: Path, name: str, data: dict[str, Any]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{name}.json").write_text(json.dumps(data, indent=2) + "\n")


def _bench_tracker(ns: argparse.Namespace) -> int:
    try:
        from swarm.tracking.bench import run_tracker_bench
    except ImportError as exc:
        raise ConfigError(
            f"swarm bench tracker needs py-motmetrics: pip install -e '.[bench]' ({exc})"
        ) from None
    names = [n for n in ns.sequences.split(",") if n] if ns.sequences else None
    if not ns.seconds > 0:
        raise ConfigError(f"--seconds must be positive, got {ns.seconds}")
    try:
        report = run_tracker_bench(names, ns.seconds, ns.seed, Path(ns.out), ns.debug_dir)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    if ns.json:
        print(json.dumps(report, indent=2))
        return 0
    print(
        "| sequence | robots | identify [s] | MOTA | IDF1 | ID switches | RMSE [mm] | p95 [mm] "
        "| frame median [ms] | frame p99 [ms] | CPU median [ms] | CPU p99 [ms] |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    rows = {**report["sequences"], "overall": report["overall"]}
    for name, r in rows.items():
        ms, cpu = r["frame_ms"], r["frame_cpu_ms"]
        rmse = None if r.get("rmse_m") is None else 1e3 * r["rmse_m"]
        p95 = None if r.get("p95_m") is None else 1e3 * r["p95_m"]
        print(
            f"| {name} | {r.get('robots', '')} | {_f(r.get('identify_s'), '.2f')} "
            f"| {_f(r.get('mota'), '.3f')} | {_f(r.get('idf1'), '.3f')} | {r.get('id_switches')} "
            f"| {_f(rmse, '.1f')} | {_f(p95, '.1f')} | {ms['median']:.2f} | {ms['p99']:.2f} "
            f"| {cpu['median']:.2f} | {cpu['p99']:.2f} |"
        )
    print("\n| encoding | bytes per frame | encode CPU [ms] | decode CPU [ms] |")
    print("|---|---|---|---|")
    for name, e in report["encodings"].items():
        print(f"| {name} | {e['bytes']} | {e['encode_cpu_ms']:.2f} | {e['decode_cpu_ms']:.2f} |")
    render = {k: r["render_cpu_ms"]["median"] for k, r in report["sequences"].items()}
    print(f"\nrendering, CPU median per frame [ms]: {render}")
    print(f"report: {Path(ns.out) / 'tracker.json'}")
    return 0


def _bench_learner(ns: argparse.Namespace) -> int:
    from swarm.learn.bench_learner import bench_learner

    sizes = _counts(ns.batch_sizes, "--batch-sizes")
    data = bench_learner(tuple(sizes), ns.seconds)
    _write(Path(ns.out), "learner", data)
    print("| batch | torch (fused) | torch (autograd, Adam foreach) | numpy reference |")
    print("|---|---|---|---|")
    for size, row in data["batch"].items():
        cells = [
            f"{row[k]['update']:.0f} ({row[k]['with_replay']:.0f})"
            for k in ("torch_fused", "torch_autograd", "numpy")
        ]
        print(f"| {size} | " + " | ".join(cells) + " |")
    print("updates/s alone (with prioritized replay sampling and priority updates)")
    return 0


def _bench_actor(ns: argparse.Namespace) -> int:
    import time

    import numpy as np

    from swarm.learn.apex import Actor, ActorConfig
    from swarm.learn.config import TrainConfig
    from swarm.learn.setup import make_env

    rows = []
    for n in _counts(ns.n_envs, "--n-envs"):
        env = make_env(TrainConfig(), n, seed=0)
        rng = np.random.default_rng(0)
        env.reset(seed=0)
        steps, start = 0, time.perf_counter()
        while time.perf_counter() - start < ns.seconds:
            env.step(rng.integers(0, 8, n))
            steps += n
        env_rate = steps / (time.perf_counter() - start)
        actor = Actor(make_env(TrainConfig(), n, seed=1), ActorConfig(batch_transitions=4096))
        from swarm.learn.numpy_mlp import init_params

        actor.set_params(init_params(env.observation_size, (64, 64), 8, seed=0), 0)
        done, start = 0, time.perf_counter()
        while time.perf_counter() - start < ns.seconds:
            done += len(actor.collect()["obs"])
        rows.append(
            {
                "n_envs": n,
                "env_random_per_s": env_rate,
                "actor_per_s": done / (time.perf_counter() - start),
            }
        )
    _write(Path(ns.out), "actor", {"runs": rows})
    print(
        "| envs | env steps/s (random actions) | actor transitions/s (eps-greedy, 3-step, "
        "priorities) |"
    )
    print("|---|---|---|")
    for r in rows:
        print(f"| {r['n_envs']} | {r['env_random_per_s']:.0f} | {r['actor_per_s']:.0f} |")
    return 0
