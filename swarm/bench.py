"""``swarm bench``: measured figures for docs/, each from real ``swarm up`` runs.

- ``formation``: formation error (mean, p95 after every follower reached), reach times,
  collisions and separation for each follower count x trajectory.
  With ``--camera truth,synthetic`` each run is made with both position sources.
- ``scale``: sense-to-command latency (p50, p99) and missed control ticks against the number of
  followers, and the largest count tested whose missed ticks stay under 1 %.
- ``tracker``: the camera pipeline on simulated sequences (:mod:`swarm.tracking.bench`).
- ``learner``, ``actor``: Double-DQN updates/s (:mod:`swarm.learn.bench_learner`) and one
  actor's environment transitions/s.

Each kind has its typed config and a function that runs it and returns its figures (written to
``--out/<kind>.json``; every ``formation``/``scale`` run's full report stays under ``--out``);
the ``*_table`` functions render the figures as the Markdown tables of docs/.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

from swarm import formations
from swarm.config import ConfigError, LeaderConfig, non_negative_metres, opt
from swarm.launch.up import UpConfig, fit_leader, run_up

MISSED_TICKS_LIMIT = 0.01
"""Fraction of missed control ticks under which a follower count is 'held'."""


def _counts(values: tuple[int, ...], option: str) -> None:
    if not values or min(values) < 1:
        raise ConfigError(f"{option} must be positive integers, got {','.join(map(str, values))}")


def _seconds(value: float, option: str) -> None:
    if not (math.isfinite(value) and value > 0):
        raise ConfigError(f"{option} must be positive, got {value}")


@dataclass(frozen=True)
class _UpRunsConfig:
    """Benchmarks made of swarm up runs: one run per camera x trajectory x follower count."""

    kind: ClassVar[str]
    """The benchmark's name: its subcommand, the summary's file name and its ``bench`` key."""

    followers: tuple[int, ...] = opt((3, 6), "follower counts, comma-separated")
    trajectory: tuple[str, ...] = opt(
        ("circle", "square"), "leader trajectories, comma-separated: circle, square, CSV files"
    )
    duration: float = opt(60.0, "length of each run after start-up [s]")
    seed: int = opt(0, "seed of every run")
    policy: str = opt("dqn", "follower policy: dqn or baseline")
    camera: tuple[str, ...] = opt(
        ("truth",), "position sources, comma-separated: truth, synthetic (each makes every run)"
    )
    spacing: float = opt(0.3, "formation spacing [m]")
    out: str = opt("runs/bench", "directory of the runs and the summary")
    port: int = opt(7461, "loopback port of the routers")

    def __post_init__(self) -> None:
        _counts(self.followers, "--followers")
        if not self.trajectory:
            raise ConfigError("--trajectory must name at least one trajectory")
        if not self.camera or not set(self.camera) <= {"truth", "synthetic"}:
            raise ConfigError(
                f"--camera must be truth and/or synthetic, got {','.join(self.camera)!r}"
            )
        _seconds(self.duration, "--duration")
        if not 1 <= self.port <= 65535:
            raise ConfigError(f"--port must be in 1..65535, got {self.port}")


@dataclass(frozen=True)
class FormationBenchConfig(_UpRunsConfig):
    """swarm bench formation: formation error for follower counts x trajectories (triangle
    formations)."""

    kind: ClassVar[str] = "formation"


@dataclass(frozen=True)
class ScaleBenchConfig(_UpRunsConfig):
    """swarm bench scale: latency and missed ticks against the number of followers (grid
    formations, the leader on a 0.3 m circle so that many followers fit the arena)."""

    kind: ClassVar[str] = "scale"

    followers: tuple[int, ...] = opt((3, 20, 50), "follower counts, comma-separated")
    trajectory: tuple[str, ...] = opt(
        ("circle",), "leader trajectories, comma-separated: circle, square, CSV files"
    )
    duration: float = opt(30.0, "length of each run after start-up [s]")
    spacing: float = opt(
        0.15, "formation spacing [m] (a 100-follower grid at 0.15 m fits the arena)"
    )
    hosts: str = opt(
        "",
        "a hosts plan (swarm hosts; run: up): each run's processes on the plan's hosts, the "
        "followers split as it places them (its options other than the bench's are kept); "
        "empty: every process on this machine",
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.hosts:
            from swarm.launch.hosts import load_plan

            if load_plan(self.hosts).run != "up":
                raise ConfigError(f"--hosts {self.hosts}: run must be up for swarm bench scale")


@dataclass(frozen=True)
class LearnerBenchConfig:
    """swarm bench learner: Double-DQN updates/s, torch against a numpy reference."""

    batch_sizes: tuple[int, ...] = opt((64, 256), "batch sizes, comma-separated")
    seconds: float = opt(3.0, "length of each measurement [s]")
    out: str = opt("runs/bench", "directory of learner.json")
    replay_capacities: tuple[int, ...] = opt(
        (200_000, 2_000_000),
        "replay capacities of the experience-in measurement (decode + insert), comma-separated",
    )

    def __post_init__(self) -> None:
        _counts(self.batch_sizes, "--batch-sizes")
        _seconds(self.seconds, "--seconds")
        _counts(self.replay_capacities, "--replay-capacities")


@dataclass(frozen=True)
class ActorBenchConfig:
    """swarm bench actor: environment transitions/s of one actor's vector env."""

    n_envs: tuple[int, ...] = opt((256, 1024), "env counts, comma-separated")
    seconds: float = opt(3.0, "length of each measurement [s]")
    out: str = opt("runs/bench", "directory of actor.json")
    shield_gaps: float = opt(0.0, "the shield closes gaps narrower than this [m] (0: none)")

    def __post_init__(self) -> None:
        _counts(self.n_envs, "--n-envs")
        _seconds(self.seconds, "--seconds")
        non_negative_metres(self.shield_gaps, "--shield-gaps")


BENCH_OPTIONS = (
    *("followers", "trajectory", "camera", "policy", "duration", "seed", "spacing"),
    *("formation", "leader", "out", "quiet"),
)
"""The swarm up options a bench sets; on --hosts the plan's other options stand."""


def _one(cfg: UpConfig, stop: threading.Event, hosts: str = "") -> dict[str, Any]:
    wrap = None
    if hosts:  # the same run, each process started on its host of the plan
        from swarm.launch.hosts import load_plan, placed_run

        plan = load_plan(hosts)
        options = {name: getattr(cfg, name) for name in BENCH_OPTIONS}
        plan = dataclasses.replace(plan, options=dataclasses.replace(plan.options, **options))
        cfg, wrap, _ = placed_run(plan, cfg.out)
    result = run_up(cfg, stop, wrap=wrap)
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
        "hosts": hosts or None,
    }


def _by_role(cpu: dict[str, float]) -> dict[str, float]:
    out: dict[str, float] = {}
    for name, cores in cpu.items():
        role = name.split("/", 1)[0]
        out[role] = out.get(role, 0.0) + cores
    return out


def run_formation_bench(
    cfg: FormationBenchConfig, stop: threading.Event | None = None
) -> dict[str, Any]:
    """Every run of ``cfg`` (until ``stop`` is set); the summary, also in ``cfg.out``."""
    return _run_up_bench(cfg, stop)


def run_scale_bench(cfg: ScaleBenchConfig, stop: threading.Event | None = None) -> dict[str, Any]:
    """Every run of ``cfg`` (until ``stop`` is set) and the largest follower count held (missed
    ticks under :data:`MISSED_TICKS_LIMIT`); the summary, also in ``cfg.out``."""
    return _run_up_bench(cfg, stop)


def _run_up_bench(cfg: _UpRunsConfig, stop: threading.Event | None) -> dict[str, Any]:
    """The summary ``{"bench", "duration_s", "runs": [...]}`` (``scale``: also
    ``max_followers_under_1pct_missed``), written to ``cfg.out/<kind>.json``."""
    stop = stop if stop is not None else threading.Event()
    out = Path(cfg.out)
    rows: list[dict[str, Any]] = []
    for camera in cfg.camera:
        for traj in cfg.trajectory:
            for n in cfg.followers:
                if stop.is_set():
                    break
                name = f"{traj}-{n}" if camera == "truth" else f"{traj}-{n}-{camera}"
                up = UpConfig(
                    followers=n,
                    trajectory=traj,
                    camera=camera,
                    policy=cfg.policy,
                    duration=cfg.duration,
                    seed=cfg.seed,
                    spacing=cfg.spacing,
                    formation="triangle" if cfg.kind == "formation" else "grid",
                    out=str(out / cfg.kind / name),
                    listen=f"tcp/127.0.0.1:{cfg.port}",
                    quiet=True,
                )
                if cfg.kind == "scale":
                    # Dense formations on a circle of 0.3 m, or the largest that keeps every
                    # target in the arena (a 100-follower grid).
                    form = formations.resolve(up.formation, n, up.spacing, up.leader.id)
                    size = fit_leader(up, form).resolved_size
                    up = dataclasses.replace(up, leader=LeaderConfig(size=min(0.3, size)))
                print(
                    f"swarm bench {cfg.kind}: {traj}, {n} followers, {camera} ...",
                    file=sys.stderr,
                )
                rows.append(_one(up, stop, getattr(cfg, "hosts", "")))
    summary: dict[str, Any] = {"bench": cfg.kind, "duration_s": cfg.duration, "runs": rows}
    if cfg.kind == "scale":
        held = [
            r["followers"]
            for r in rows
            if r["ok"]
            and r["missed_fraction"] is not None
            and r["missed_fraction"] < MISSED_TICKS_LIMIT
        ]
        summary["max_followers_under_1pct_missed"] = max(held) if held else None
        summary["cpu_count"] = os.cpu_count()
    _write(out, cfg.kind, summary)
    if cfg.kind == "scale" and rows:
        from swarm.plot import plot_scale  # matplotlib: only when there is something to draw

        plot_scale(summary, out / "scale.png")
    return summary


def runs_table(summary: dict[str, Any]) -> str:
    """A ``formation`` or ``scale`` summary as a Markdown table (``scale``: and the largest
    count held)."""
    kind = summary["bench"]
    text = _table(kind, summary["runs"])
    if kind == "scale":
        text += f"\nlargest count held (< 1% missed): {summary['max_followers_under_1pct_missed']}"
    return text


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
        "| error mean [mm] | collisions "
        "| CPU followers [cores] | CPU tracker | CPU simulator | CPU router |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lat = r["latency_ms"] or {}
        frac = r["missed_fraction"]
        pct = None if frac is None else 100 * frac
        cpu = r["cpu_cores_by_role"]
        mean_err = (r["formation_error_m"] or {}).get("mean")
        err_mm = None if mean_err is None else 1e3 * mean_err
        roles = ("follower", "tracker", "simulator", "router")
        lines.append(
            f"| {r['followers']} | {_f(lat.get('p50'), '.1f')} | {_f(lat.get('p99'), '.1f')} "
            f"| {r['ticks']} | {r['missed_ticks']} | {_f(pct, '.2f')} "
            f"| {_f(err_mm, '.1f')} | {r['collisions']} "
            + "".join(f"| {_f(cpu.get(role), '.2f')} " for role in roles)
            + "|"
        )
    return "\n".join(lines)


def _write(out: Path, name: str, data: dict[str, Any]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{name}.json").write_text(json.dumps(data, indent=2) + "\n")


def tracker_table(report: dict[str, Any]) -> str:
    """A :func:`swarm.tracking.bench.run_tracker_bench` report as Markdown tables."""
    lines = [
        "| sequence | robots | identify [s] | MOTA | IDF1 | ID switches | RMSE [mm] | p95 [mm] "
        "| frame median [ms] | frame p99 [ms] | CPU median [ms] | CPU p99 [ms] |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    rows = {**report["sequences"], "overall": report["overall"]}
    for name, r in rows.items():
        ms, cpu = r["frame_ms"], r["frame_cpu_ms"]
        rmse = None if r.get("rmse_m") is None else 1e3 * r["rmse_m"]
        p95 = None if r.get("p95_m") is None else 1e3 * r["p95_m"]
        lines.append(
            f"| {name} | {r.get('robots', '')} | {_f(r.get('identify_s'), '.2f')} "
            f"| {_f(r.get('mota'), '.3f')} | {_f(r.get('idf1'), '.3f')} | {r.get('id_switches')} "
            f"| {_f(rmse, '.1f')} | {_f(p95, '.1f')} | {ms['median']:.2f} | {ms['p99']:.2f} "
            f"| {cpu['median']:.2f} | {cpu['p99']:.2f} |"
        )
    lines += [
        "\n| encoding | bytes per frame | encode CPU [ms] | decode CPU [ms] |",
        "|---|---|---|---|",
    ]
    for name, e in report["encodings"].items():
        lines.append(
            f"| {name} | {e['bytes']} | {e['encode_cpu_ms']:.2f} | {e['decode_cpu_ms']:.2f} |"
        )
    lines += [
        "\n| robots | sense fan-out CPU [ms/frame] | encoding CPU [ms/frame] | entries/frame "
        "| bytes/frame |",
        "|---|---|---|---|---|",
    ]
    for n, f in report["fanout"].items():
        lines.append(
            f"| {n} | {f['measure_cpu_ms']:.2f} | {f['encode_cpu_ms']:.2f} "
            f"| {f['entries_per_frame']:.0f} | {f['bytes_per_frame']:.0f} |"
        )
    render = {k: r["render_cpu_ms"]["median"] for k, r in report["sequences"].items()}
    lines.append(f"\nrendering, CPU median per frame [ms]: {render}")
    return "\n".join(lines)


def run_learner_bench(cfg: LearnerBenchConfig) -> dict[str, Any]:
    """Updates/s of the learners (:func:`swarm.learn.bench_learner.bench_learner`), also written
    to ``cfg.out/learner.json``."""
    from swarm.learn.bench_learner import bench_ingest, bench_learner

    data = bench_learner(cfg.batch_sizes, cfg.seconds)
    data["ingest"] = bench_ingest(cfg.replay_capacities, cfg.seconds)
    _write(Path(cfg.out), "learner", data)
    return data


def learner_table(data: dict[str, Any]) -> str:
    """A :func:`run_learner_bench` result as a Markdown table."""
    lines = [
        "| batch | torch (fused) | torch (autograd, Adam foreach) | numpy reference |",
        "|---|---|---|---|",
    ]
    for size, row in data["batch"].items():
        cells = [
            f"{row[k]['update']:.0f} ({row[k]['with_replay']:.0f})"
            for k in ("torch_fused", "torch_autograd", "numpy")
        ]
        lines.append(f"| {size} | " + " | ".join(cells) + " |")
    lines.append("updates/s alone (with prioritized replay sampling and priority updates)")
    for size, row in data["batch"].items():
        if "replay" in row:
            lines.append(
                f"the replay alone, batch {size}: {row['replay']['sample_update']:.0f} samples "
                "and priority updates/s"
            )
    ingest = data.get("ingest")
    if ingest:
        lines.append(
            f"\nexperience in: {ingest['bytes_per_transition']:.1f} bytes per transition "
            f"(batches of {ingest['batch_transitions']}, observations of {ingest['obs_size']}"
            f", {ingest.get('mask_bits', 0)} of them as bits); "
            f"decoded {ingest['decode_per_s']:.0f} transitions/s"
        )
        if "checked_twice_decode_per_s" in ingest:
            lines.append(
                "with every array checked twice (the intake before 2026-12-25): decoded "
                f"{ingest['checked_twice_decode_per_s']:.0f} transitions/s"
            )
        if "floats" in ingest:
            lines.append(
                f"with the mask as floats: {ingest['floats']['bytes_per_transition']:.1f} bytes "
                f"per transition, decoded {ingest['floats']['decode_per_s']:.0f} transitions/s"
            )
        for capacity, rate in ingest["decode_insert_per_s"].items():
            lines.append(f"decoded and inserted, replay of {capacity}: {rate:.0f} transitions/s")
        for capacity, ckpt in ingest.get("checkpoint", {}).items():
            lines.append(
                f"checkpoint with a full replay of {capacity}: {ckpt['seconds'] * 1e3:.0f} ms "
                f"({ckpt['megabytes']:.0f} MB)"
            )
    return "\n".join(lines)


def run_actor_bench(cfg: ActorBenchConfig) -> dict[str, Any]:
    """Transitions/s of a vector env with random actions and of an actor (eps-greedy, n-step,
    priorities) for each env count, ``{"runs": [...]}``; also written to
    ``cfg.out/actor.json``."""
    import time

    import numpy as np

    from swarm.learn.actor import Actor, ActorConfig
    from swarm.learn.config import TrainConfig
    from swarm.learn.numpy_mlp import init_params
    from swarm.learn.setup import make_env

    train = TrainConfig(shield_gaps=cfg.shield_gaps)
    rows = []
    for n in cfg.n_envs:
        env = make_env(train, n, seed=0)
        rng = np.random.default_rng(0)
        env.reset(seed=0)
        steps, start = 0, time.perf_counter()
        while time.perf_counter() - start < cfg.seconds:
            env.step(rng.integers(0, 8, n))
            steps += n
        env_rate = steps / (time.perf_counter() - start)
        actor = Actor(make_env(train, n, seed=1), ActorConfig(batch_transitions=4096))
        actor.set_params(init_params(env.observation_size, (64, 64), 8, seed=0), 0)
        done, start = 0, time.perf_counter()
        while time.perf_counter() - start < cfg.seconds:
            done += len(actor.collect()["obs"])
        rows.append(
            {
                "n_envs": n,
                "env_random_per_s": env_rate,
                "actor_per_s": done / (time.perf_counter() - start),
            }
        )
    data = {"runs": rows, "shield_gaps": cfg.shield_gaps}
    _write(Path(cfg.out), "actor", data)
    return data


def actor_table(data: dict[str, Any]) -> str:
    """A :func:`run_actor_bench` result as a Markdown table."""
    lines = [
        "| envs | env steps/s (random actions) | actor transitions/s (eps-greedy, 3-step, "
        "priorities) |",
        "|---|---|---|",
    ]
    for r in data["runs"]:
        lines.append(f"| {r['n_envs']} | {r['env_random_per_s']:.0f} | {r['actor_per_s']:.0f} |")
    return "\n".join(lines)
