"""Pictures of a run (robot paths, formation error over time, reach times; an animation as GIF
or MP4), of a scale benchmark (latency and CPU against the number of followers), of a training
run (validation rates and throughput over time) and of a fault report (``swarm chaos``: when each
fault was noticed and every affected robot stopped and moved again); matplotlib, no display."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from swarm.formations import Formation
from swarm.metrics import Recording, follower_errors


def _pyplot() -> Any:
    """matplotlib's pyplot on the Agg backend (files only, no display), imported when a picture
    is drawn, not when the module is."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: Path) -> None:
    """Lay ``fig`` out and write it to ``path`` as a PNG (its folder made if need be)."""
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def plot_run(
    rec: Recording,
    formation: Formation,
    path: Path,
    arena: tuple[float, float] = (2.5, 2.0),
    obstacles: tuple[tuple[float, float, float], ...] = (),
    title: str = "",
    reach_s: Mapping[str, float | None] | None = None,
    start_s: float | None = None,
) -> None:
    """Write a PNG: left the paths in the arena [m], right each follower's error [m] vs time.

    With ``start_s`` (the sim time [s] when every process was up, from which a run's metrics
    count) a dashed line marks it, and with ``reach_s`` (``metrics.json``'s ``reach_time_s``,
    seconds from ``start_s``) a dot marks each follower's reach time on its error line."""
    plt = _pyplot()

    fig, (ax_path, ax_err) = plt.subplots(1, 2, figsize=(13, 5.5))
    try:
        ax_path.add_patch(
            plt.Rectangle((0, 0), arena[0], arena[1], fill=False, lw=1.5, color="0.3")
        )
        for x, y, r in obstacles:
            ax_path.add_patch(plt.Circle((x, y), r, color="0.5"))
        for i, robot in enumerate(rec.robots):
            p = rec.positions[:, i]
            ok = np.isfinite(p[:, 0])
            if not ok.any():
                continue
            style = {"lw": 2.0, "color": "k"} if robot not in formation.ids else {"lw": 1.0}
            (line,) = ax_path.plot(p[ok, 0], p[ok, 1], label=robot, **style)
            ax_path.plot(*p[ok][0], "o", ms=4, color=line.get_color())
            ax_path.plot(*p[ok][-1], "s", ms=6, color=line.get_color())
        ax_path.set_aspect("equal")
        ax_path.set_xlim(-0.05, arena[0] + 0.05)
        ax_path.set_ylim(-0.05, arena[1] + 0.05)
        ax_path.set_xlabel("x [m]")
        ax_path.set_ylabel("y [m]")
        ax_path.set_title("paths (o start, ■ end)")
        if len(rec.robots) <= 12:
            ax_path.legend(fontsize=7, loc="upper right")
        errors = follower_errors(rec, formation)
        t = rec.times - (rec.times[0] if len(rec.times) else 0.0)
        t0 = rec.times[0] if len(rec.times) else 0.0
        for j, fid in enumerate(formation.ids):
            (line,) = ax_err.plot(t, errors[:, j], lw=1.0, label=fid)
            reached = (reach_s or {}).get(fid)
            if start_s is not None and reached is not None and len(t):
                at = start_s + reached - t0
                k = min(int(np.searchsorted(t, at)), len(t) - 1)
                ax_err.plot(at, errors[k, j], "o", ms=5, color=line.get_color())
        if start_s is not None:
            ax_err.axvline(start_s - t0, color="0.4", ls="--", lw=1)
        ax_err.set_yscale("log")
        ax_err.set_xlabel("time [s]")
        ax_err.set_ylabel("formation error [m]")
        ax_err.set_title(
            "distance to target point (ground truth)"
            + ("; -- all up, o reached" if start_s is not None else "")
        )
        ax_err.grid(True, which="both", alpha=0.3)
        if len(formation.ids) <= 12:
            ax_err.legend(fontsize=7)
        if title:
            fig.suptitle(title)
        _save(fig, path)
    finally:
        plt.close(fig)


def plot_scale(summary: dict[str, Any], path: Path) -> None:
    """Write a PNG of a ``swarm bench scale`` summary against the number of followers: left the
    sense-to-command latency p50 and p99 [ms] (log scale), right the CPU of each role [cores]
    with the machine's core count as a line. Runs that failed are drawn hollow."""
    plt = _pyplot()

    rows = sorted(summary["runs"], key=lambda r: r["followers"])
    n = [r["followers"] for r in rows]
    ok = [bool(r["ok"]) for r in rows]
    fig, (ax_lat, ax_cpu) = plt.subplots(1, 2, figsize=(12, 4.5))
    try:
        for key, marker in (("p50", "o"), ("p99", "s")):
            y = [_number((r["latency_ms"] or {}).get(key)) for r in rows]
            (line,) = ax_lat.plot(n, y, marker=marker, label=f"latency {key}")
            for xi, yi, good in zip(n, y, ok, strict=True):
                if not good:
                    ax_lat.plot(xi, yi, marker=marker, mfc="white", color=line.get_color())
        ax_lat.set_yscale("log")
        ax_lat.set_xlabel("followers")
        ax_lat.set_ylabel("sense-to-command latency [ms]")
        ax_lat.grid(True, which="both", alpha=0.3)
        ax_lat.legend()
        roles = sorted({role for r in rows for role in r["cpu_cores_by_role"]})
        for role in roles:
            y = [_number(r["cpu_cores_by_role"].get(role)) for r in rows]
            ax_cpu.plot(n, y, marker="o", label=role)
        total = [sum(r["cpu_cores_by_role"].values()) for r in rows]
        ax_cpu.plot(n, total, marker="o", color="k", label="all")
        cores = summary.get("cpu_count")
        if cores:
            ax_cpu.axhline(cores, color="0.4", ls="--", lw=1, label=f"{cores} cores")
        ax_cpu.set_xlabel("followers")
        ax_cpu.set_ylabel("CPU [cores]")
        ax_cpu.grid(True, alpha=0.3)
        ax_cpu.legend()
        fig.suptitle(f"swarm bench scale, {summary['duration_s']:g} s per run")
        _save(fig, path)
    finally:
        plt.close(fig)


def _number(x: float | None) -> float:
    """A summary's figure for plotting: nan where the run gave none (matplotlib leaves a gap)."""
    return np.nan if x is None else float(x)


def plot_training(
    rows: Sequence[dict[str, float]],
    path: Path,
    title: str = "",
    train_rows: Sequence[dict[str, float]] = (),
) -> None:
    """Write a PNG of a training run against training time [min]: the validation success and
    collision rates (``scalars.csv``: ``time_s``, ``env_steps``, ``updates``, ``success_rate``,
    ``collision_rate``); the env steps/s and updates/s; and, with ``train_rows`` (``train.csv``
    of :meth:`~swarm.learn.trainer.TrainingSession.log_training`), the loss and mean Q(s, a),
    the rates then coming from those rows. Raises ValueError when there is no row at all."""
    plt = _pyplot()

    if not rows and not train_rows:
        raise ValueError("no validation or training row to draw")
    panels = 3 if train_rows else 2
    fig, axes = plt.subplots(1, panels, figsize=(6 * panels, 4.5))
    ax_val, ax_rate = axes[0], axes[1]
    try:
        t = np.array([_number(r.get("time_s")) for r in rows]) / 60.0
        for key, label in (("success_rate", "success"), ("collision_rate", "collisions")):
            ax_val.plot(t, [_number(r.get(key)) for r in rows], marker="o", ms=3, label=label)
        ax_val.set_ylabel("validation rate [-]")
        ax_val.set_ylim(-0.02, 1.02)
        if train_rows:
            tt = np.array([_number(r.get("time_s")) for r in train_rows]) / 60.0
            for key, label in (("env_steps_per_s", "env steps/s"), ("updates_per_s", "updates/s")):
                ax_rate.plot(tt, [_number(r.get(key)) for r in train_rows], label=label)
            ax_loss = axes[2]
            ax_loss.plot(tt, [_number(r.get("loss")) for r in train_rows], label="loss")
            ax_loss.set_yscale("log")
            ax_loss.set_ylabel("loss (mean per row)")
            ax_q = ax_loss.twinx()
            ax_q.plot(
                tt, [_number(r.get("q_mean")) for r in train_rows], color="C1", label="mean Q"
            )
            ax_q.set_ylabel("mean Q(s, a)")
            ax_loss.legend(loc="upper left")
            ax_q.legend(loc="upper right")
        else:
            seconds = np.diff(t * 60.0)
            for key, label in (("env_steps", "env steps/s"), ("updates", "updates/s")):
                counts = np.array([_number(r.get(key)) for r in rows])
                with np.errstate(divide="ignore", invalid="ignore"):
                    rate = np.where(seconds > 0, np.diff(counts) / seconds, np.nan)
                ax_rate.plot(t[1:], rate, marker="o", ms=3, label=label)
        ax_rate.set_yscale("log")
        ax_rate.set_ylabel("rate [1/s]")
        for ax in axes:
            ax.set_xlabel("training time [min]")
            ax.grid(True, alpha=0.3)
        ax_val.legend()
        ax_rate.legend()
        fig.suptitle(title or f"training: {len(rows)} validations")
        _save(fig, path)
    finally:
        plt.close(fig)


def plot_faults(
    rows: Sequence[Mapping[str, Any]],
    path: Path,
    stop_goal_s: float | None = None,
    recovery_goal_s: float | None = None,
    title: str = "",
) -> None:
    """Write a PNG of a fault report (``chaos.json``'s ``faults``), one row per fault: left,
    seconds from the fault until it was noticed (diamond) and until each affected robot stopped
    (dots; the bar is the slowest); right, seconds from the fault's end until each robot moved
    again. Failed faults are red; ``stop_goal_s`` and ``recovery_goal_s`` are dashed lines."""
    plt = _pyplot()

    if not rows:
        raise ValueError("the report holds no fault")
    n = len(rows)
    fig, (ax_stop, ax_back) = plt.subplots(
        1, 2, figsize=(12, 1.2 + 0.42 * n), sharey=True, squeeze=True
    )
    try:
        y = np.arange(n)
        for i, row in enumerate(rows):
            color = "C0" if row.get("ok") else "C3"
            stops = [v for v in (row.get("stop_s") or {}).values() if v is not None]
            again = [v for v in (row.get("moving_again_s") or {}).values() if v is not None]
            if stops:
                ax_stop.barh(i, max(stops), color=color, alpha=0.35, height=0.6)
                ax_stop.plot(stops, [i] * len(stops), "o", ms=3, color=color)
            noticed = row.get("noticed_s")
            if noticed is not None:
                ax_stop.plot(noticed, i, "D", ms=6, color="k", mfc="none")
            if again:
                ax_back.barh(i, max(again), color=color, alpha=0.35, height=0.6)
                ax_back.plot(again, [i] * len(again), "o", ms=3, color=color)
            if not stops and not again and noticed is None:
                ax_stop.text(0.0, i, " nothing to time", va="center", fontsize=8, color="0.4")
        for ax, goal, label in (
            (ax_stop, stop_goal_s, "stop goal"),
            (ax_back, recovery_goal_s, "recovery goal"),
        ):
            if goal is not None:
                ax.axvline(goal, color="0.3", ls="--", lw=1, label=f"{label} {goal:g} s")
                ax.legend(loc="lower right", fontsize=8)
            ax.grid(True, axis="x", alpha=0.3)
            ax.set_xlim(left=0.0)
        ax_stop.set_yticks(y, [str(r.get("fault", "?")) for r in rows])
        ax_stop.invert_yaxis()
        ax_stop.set_xlabel("from the fault [s]: noticed (diamond), each robot stopped (dots)")
        ax_back.set_xlabel("from the fault's end [s]: each robot moving again")
        fig.suptitle(title or f"swarm chaos: {sum(bool(r.get('ok')) for r in rows)}/{n} ok")
        _save(fig, path)
    finally:
        plt.close(fig)


ANIMATION_FPS = 10
"""Frames per second of :func:`plot_animation`'s GIF (the run at its own pace)."""

MAX_ANIMATION_FRAMES = 900
"""At most this many frames (a longer run is shown faster)."""


def plot_animation(
    rec: Recording,
    formation: Formation,
    path: Path,
    arena: tuple[float, float] = (2.5, 2.0),
    obstacles: tuple[tuple[float, float, float], ...] = (),
    robot_radius: float = 0.0365,
) -> int:
    """Write an animation of a run from its ground truth, a GIF (Pillow) or, for a ``.mp4``
    path, an MP4 (MPEG-4 Part 2, OpenCV's FFmpeg): the arena, the cylinders, every robot as a
    disc of its radius (the leader black), each follower's recent trail, and the run time;
    :data:`ANIMATION_FPS` frames per second of run (faster when the run would need more than
    :data:`MAX_ANIMATION_FRAMES`). Returns the number of frames."""
    plt = _pyplot()
    from matplotlib.animation import FuncAnimation, PillowWriter

    if len(rec.times) == 0:
        raise ValueError("the recording holds no sample")
    t = rec.times - rec.times[0]
    wanted = np.arange(0.0, t[-1] + 1e-9, 1.0 / ANIMATION_FPS)
    if len(wanted) > MAX_ANIMATION_FRAMES:
        wanted = np.linspace(0.0, t[-1], MAX_ANIMATION_FRAMES)
    index = np.minimum(np.searchsorted(t, wanted), len(t) - 1)
    fig, ax = plt.subplots(figsize=(6.5, 5.5))
    try:
        ax.add_patch(plt.Rectangle((0, 0), arena[0], arena[1], fill=False, lw=1.5, color="0.3"))
        for x, y, r in obstacles:
            ax.add_patch(plt.Circle((x, y), r, color="0.5"))
        ax.set_xlim(-0.05, arena[0] + 0.05)
        ax.set_ylim(-0.05, arena[1] + 0.05)
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        discs = []
        trails = []
        for robot in rec.robots:
            leader = robot not in formation.ids
            disc = plt.Circle((np.nan, np.nan), robot_radius, color="k" if leader else "C0")
            ax.add_patch(disc)
            discs.append(disc)
            (trail,) = ax.plot([], [], lw=1.0, color="0.2" if leader else "C0", alpha=0.5)
            trails.append(trail)
        label = ax.set_title("")

        def draw(k: int) -> list[Any]:
            i = int(index[k])
            lo = int(index[max(0, k - 3 * ANIMATION_FPS)])  # a 3 s trail
            for j, (disc, trail) in enumerate(zip(discs, trails, strict=True)):
                p = rec.positions[i, j]
                disc.set_center((p[0], p[1]) if np.isfinite(p).all() else (np.nan, np.nan))
                trail.set_data(rec.positions[lo : i + 1, j, 0], rec.positions[lo : i + 1, j, 1])
            label.set_text(f"t = {t[i]:5.1f} s")
            return [*discs, *trails, label]

        path.parent.mkdir(parents=True, exist_ok=True)
        if path.suffix.lower() == ".mp4":
            _write_mp4(fig, draw, len(index), path)
        else:
            anim = FuncAnimation(fig, draw, frames=len(index), blit=False)
            anim.save(str(path), writer=PillowWriter(fps=ANIMATION_FPS), dpi=70)
    finally:
        plt.close(fig)
    return len(index)


def _write_mp4(fig: Any, draw: Any, frames: int, path: Path) -> None:
    """Draw ``frames`` frames of ``fig`` with ``draw(k)`` into an MP4 at :data:`ANIMATION_FPS`."""
    import cv2

    fig.set_dpi(100)
    fig.canvas.draw()
    w, h = fig.canvas.get_width_height()
    size = (w - w % 2, h - h % 2)  # even sides, as the codecs want
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"mp4v"), ANIMATION_FPS, size)
    if not writer.isOpened():
        raise ValueError(f"{path}: OpenCV cannot write MP4 here (no FFmpeg backend)")
    try:
        for k in range(frames):
            draw(k)
            fig.canvas.draw()
            rgba = np.asarray(fig.canvas.buffer_rgba())
            writer.write(cv2.cvtColor(rgba[: size[1], : size[0]], cv2.COLOR_RGBA2BGR))
    finally:
        writer.release()
