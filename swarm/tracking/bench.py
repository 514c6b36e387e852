"""``swarm bench tracker``: the camera pipeline on simulated sequences, scored against truth.

Each sequence moves robots through the arena (toward random waypoints, keeping a minimum
distance, so that paths cross and robots pass close by), renders every frame with the
synthetic camera (noise, blur, uneven light, and per sequence LED dropouts, reflections,
flickering false blobs or lens distortion), and runs :class:`CameraTracker` on it exactly as
the tracker process does, LED identification included: the LEDs the identifier switches take
effect ``led_latency`` frames later, as over Bluetooth.

Scores (from the frame on which every robot is first identified; the start-up time is
reported as ``identify_s``):

- py-motmetrics with ground-truth objects = robots and hypotheses = the robot ids the tracker
  publishes, matched within ``match_m``: ``mota``, ``idf1``, ``id_switches``;
- position error of each published robot against its own truth: ``rmse_m``, ``p95_m``;
- processing time per frame (:meth:`CameraTracker.process`, one thread): ``frame_ms`` (wall
  clock) and ``frame_cpu_ms`` (the thread's CPU time, which other processes on a loaded machine
  do not inflate); the synthetic camera's rendering time ``render_cpu_ms``;
- ``encodings``: bytes, encode and decode time of one frame in each bus encoding;
- ``fanout``: the cost per frame of every robot's sense message (truth sensing and encoding)
  at 20, 50 and 100 robots (:func:`bench_fanout`).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
from numpy.typing import NDArray

from swarm.camera.model import CameraModel
from swarm.camera.synthetic import LedBlob, RenderConfig, SyntheticCamera
from swarm.config import ArenaConfig, ConfigError, opt
from swarm.tracking.calibrate import calibrate_synthetic

if TYPE_CHECKING:  # the pipeline imports filterpy and scipy.stats: not when the CLI starts
    from swarm.tracking.debug import DebugRecorder
    from swarm.tracking.pipeline import CameraSettings


@dataclass(frozen=True)
class Sequence_:
    """One benchmark sequence."""

    name: str
    robots: int
    seconds: float
    render: RenderConfig
    model: CameraModel = dataclasses.field(default_factory=CameraModel)
    speed: float = 0.15
    """Robot speed toward its waypoint [m/s]."""
    min_gap: float = 0.085
    """Centre distance the robots keep from each other [m] (2 radii = 0.073)."""


def sequences(seconds: float = 20.0, seed: int = 0) -> list[Sequence_]:
    """The standard set: crossings and close passes with 4 and 10 robots, LED dropouts, false
    blobs, lens distortion, all of them at once at twice the speed (``stress-10``), and 50
    robots with dropouts and false blobs (``crowd-50``, the cost per frame at scale)."""
    base = RenderConfig(seed=seed)
    return [
        Sequence_("crossing-4", 4, seconds, base),
        Sequence_("close-passes-4", 4, seconds, base, speed=0.2, min_gap=0.078),
        Sequence_("led-dropout-4", 4, seconds, dataclasses.replace(base, led_dropout=0.1)),
        Sequence_(
            "false-blobs-4", 4, seconds, dataclasses.replace(base, reflections=3, flicker=0.5)
        ),
        Sequence_("lens-4", 4, seconds, base, model=CameraModel(k1=-0.12, k2=0.02)),
        Sequence_("crowd-10", 10, seconds, base),
        Sequence_(
            "crowd-10-hard",
            10,
            seconds,
            dataclasses.replace(base, led_dropout=0.05, reflections=2, flicker=0.3),
        ),
        Sequence_(
            "stress-10",
            10,
            seconds,
            dataclasses.replace(
                base, led_dropout=0.2, reflections=4, flicker=2.0, noise_std=8.0, lighting=0.5
            ),
            model=CameraModel(k1=-0.12, k2=0.02),
            speed=0.3,
            min_gap=0.075,
        ),
        Sequence_(
            "crowd-50",
            50,
            seconds,
            dataclasses.replace(base, led_dropout=0.05, reflections=2, flicker=0.3),
        ),
    ]


class Walkers:
    """Robots driving toward random waypoints at a fixed speed, keeping ``min_gap`` apart."""

    def __init__(self, n: int, arena: ArenaConfig, speed: float, min_gap: float, seed: int):
        self._rng = np.random.default_rng(seed)
        self._arena = arena
        self._speed = speed
        self._gap = min_gap
        self.pos = self._spread(n)
        self._goal = self._waypoints(n)

    def _box(self) -> tuple[float, float, float, float]:
        m = 0.15
        return m, self._arena.arena_width - m, m, self._arena.arena_height - m

    def _waypoints(self, n: int) -> NDArray:
        x0, x1, y0, y1 = self._box()
        return np.column_stack([self._rng.uniform(x0, x1, n), self._rng.uniform(y0, y1, n)])

    def _spread(self, n: int) -> NDArray:
        """``n`` random start points, 3 gaps apart; a crowd that cannot be placed so (random
        placement jams near half the area) is placed at 2 gaps, then at 1.2."""
        x0, x1, y0, y1 = self._box()
        pts: list[NDArray] = []
        spacing = 3 * self._gap
        rejected = 0
        while len(pts) < n:
            p = np.array([self._rng.uniform(x0, x1), self._rng.uniform(y0, y1)])
            if all(np.linalg.norm(p - q) > spacing for q in pts):
                pts.append(p)
                rejected = 0
            elif (rejected := rejected + 1) > 2000 and spacing > 1.2 * self._gap:
                spacing = max(1.2 * self._gap, spacing - self._gap)
                rejected = 0
        return np.array(pts)

    def step(self, dt: float) -> NDArray:
        """Advance by ``dt`` [s]; the new positions [m, world frame]."""
        to_goal = self._goal - self.pos
        dist = np.linalg.norm(to_goal, axis=1)
        arrived = dist < 0.05
        if arrived.any():
            self._goal[arrived] = self._waypoints(int(arrived.sum()))
        vel = self._speed * to_goal / np.maximum(dist, 1e-9)[:, None]
        new = self.pos + vel * dt
        for _ in range(3):  # push apart any pair closer than the gap (robots can't overlap)
            d = new[:, None, :] - new[None, :, :]
            r = np.linalg.norm(d, axis=2) + np.eye(len(new))
            close = r < self._gap
            if not close.any():
                break
            push = (d / r[:, :, None]) * ((self._gap - r) * close)[:, :, None] * 0.5
            new = new + push.sum(axis=1)
        x0, x1, y0, y1 = self._box()
        new[:, 0] = np.clip(new[:, 0], x0, x1)
        new[:, 1] = np.clip(new[:, 1], y0, y1)
        self.pos = new
        return new


def run_sequence(
    seq: Sequence_,
    settings: CameraSettings | None = None,
    fps: float = 30.0,
    led_latency: int = 2,
    match_m: float = 0.1,
    seed: int = 0,
    debug: DebugRecorder | None = None,
) -> tuple[dict[str, Any], list[float], list[float]]:
    """Run one sequence: its scores (see the module documentation), and each frame's wall-clock
    and CPU time [ms]."""
    import motmetrics as mm

    from swarm.tracking.identify import LedState
    from swarm.tracking.pipeline import CameraSettings, CameraTracker

    settings = settings if settings is not None else CameraSettings()
    arena = ArenaConfig()
    ids = [f"r{i}" for i in range(seq.robots)]
    camera = SyntheticCamera(seq.model, seq.render)
    calibration = calibrate_synthetic(seq.model, seq.render, settings.detector, arena)
    tracker = CameraTracker(ids, calibration, settings)
    walkers = Walkers(seq.robots, arena, seq.speed, seq.min_gap, seed)
    on = LedState(255, 255, 255, 1.0)
    leds = dict.fromkeys(ids, on)
    pending: list[tuple[int, dict[str, LedState]]] = []
    acc = mm.MOTAccumulator(auto_id=True)
    errors: list[float] = []
    times: list[float] = []
    cpu_times: list[float] = []
    render_cpu: list[float] = []
    identified_at: int | None = None
    frames = round(seq.seconds * fps)
    dt = 1.0 / fps
    for k in range(frames):
        truth = walkers.step(dt) if k else walkers.pos
        while pending and pending[0][0] <= k:
            leds.update(pending.pop(0)[1])
        started = time.thread_time()
        image = camera.render(
            [
                LedBlob(float(x), float(y), leds[r].r, leds[r].g, leds[r].b, leds[r].brightness)
                for r, (x, y) in zip(ids, truth, strict=True)
            ]
        )
        render_cpu.append((time.thread_time() - started) * 1e3)
        step = tracker.process(image, k * dt)
        times.append(step.process_ms)
        cpu_times.append(step.cpu_ms)
        if step.leds:
            pending.append((k + led_latency, dict(step.leds)))
        if debug is not None:
            debug.record(image, step, k)
        if identified_at is None and len(step.bindings) == len(ids):
            identified_at = k
        if identified_at is None:
            continue
        hyp_ids = [i for i, r in enumerate(ids) if r in step.estimates]
        hyp = np.array([[step.estimates[ids[i]].x, step.estimates[ids[i]].y] for i in hyp_ids])
        dist = mm.distances.norm2squared_matrix(truth, hyp.reshape(-1, 2), max_d2=match_m**2)
        acc.update(list(range(len(ids))), hyp_ids, dist)
        errors.extend(float(np.hypot(*(hyp[j] - truth[i]))) for j, i in enumerate(hyp_ids))
    out: dict[str, Any] = {
        "robots": seq.robots,
        "frames": frames,
        "identify_s": None if identified_at is None else identified_at * dt,
    }
    if identified_at is not None:
        mh = mm.metrics.create()
        summary = mh.compute(acc, metrics=["mota", "idf1", "num_switches"], name=seq.name)
        out.update(
            mota=float(summary.loc[seq.name, "mota"]),
            idf1=float(summary.loc[seq.name, "idf1"]),
            id_switches=int(summary.loc[seq.name, "num_switches"]),
        )
    err = np.asarray(errors)
    out.update(
        rmse_m=float(np.sqrt(np.mean(err**2))) if len(err) else None,
        p95_m=float(np.percentile(err, 95)) if len(err) else None,
        frame_ms=_ms(times),
        frame_cpu_ms=_ms(cpu_times),
        render_cpu_ms=_ms(render_cpu),
        lost_tracks=tracker.lost_tracks,
        identify=dict(tracker.identifier.counters),
        image=f"{seq.model.width}x{seq.model.height}",
    )
    return out, times, cpu_times


def bench_encodings(robots: int = 10, frames: int = 30) -> dict[str, dict[str, float]]:
    """Bytes, encode and decode CPU time [ms] of one rendered frame in each bus encoding."""
    from swarm.camera.frames import frame_fields, frame_image
    from swarm.messages import FRAME_ENCODINGS, Frame

    camera = SyntheticCamera(CameraModel(), RenderConfig(seed=1))
    walkers = Walkers(robots, ArenaConfig(), 0.15, 0.085, seed=0)
    image = camera.render([LedBlob(float(x), float(y)) for x, y in walkers.pos])
    out: dict[str, dict[str, float]] = {}
    for encoding in FRAME_ENCODINGS:
        started = time.thread_time()
        for _ in range(frames):
            fields = frame_fields(image, encoding)
        encode = (time.thread_time() - started) / frames * 1e3
        msg = Frame(seq=0, t=0.0, cam="bench", index=0, stamp=0.0, **fields)
        started = time.thread_time()
        for _ in range(frames):
            frame_image(msg)
        decode = (time.thread_time() - started) / frames * 1e3
        out[encoding] = {
            "bytes": len(fields["data"]),
            "encode_cpu_ms": round(encode, 3),
            "decode_cpu_ms": round(decode, 3),
        }
    return out


def bench_fanout(
    robots: Sequence[int] = (20, 50, 100), frames: int = 60, seed: int = 0
) -> dict[str, dict[str, float]]:
    """The sense fan-out, per robot count: CPU time [ms] per frame of every robot's measurement
    (:meth:`TruthSensor.measure` with the default sensing, robots spread over the arena as in
    the benchmark sequences, four cylinders) and of encoding every sense message, with the
    entries and bytes sent per frame."""
    from swarm.config import TrackerConfig
    from swarm.messages import Sense, encode
    from swarm.tracking.truth import BodyState, TruthSensor

    arena = ArenaConfig()
    cylinders = [(0.6, 0.5, 0.1), (1.9, 0.5, 0.1), (0.6, 1.5, 0.1), (1.9, 1.5, 0.1)]
    out: dict[str, dict[str, float]] = {}
    for n in robots:
        walkers = Walkers(n, arena, 0.15, 0.085, seed)
        sensor = TruthSensor(TrackerConfig(), cylinders, 0.0365, np.random.default_rng(seed))
        ids = ["leader", *(f"f{i}" for i in range(1, n))]
        measure_s = encode_s = 0.0
        entries = size = 0
        for _ in range(frames):
            states = {
                r: BodyState(float(x), float(y), 0.0, 0.0)
                for r, (x, y) in zip(ids, walkers.step(1 / 30), strict=True)
            }
            started = time.thread_time()
            measurements = sensor.measure(states)
            measure_s += time.thread_time() - started
            started = time.thread_time()
            for m in measurements:
                assert m.entries is not None
                size += len(
                    encode(Sense(seq=0, t=0.0, robot=m.robot, stamp=0.0, entries=m.entries))
                )
                entries += len(m.entries)
            encode_s += time.thread_time() - started
        out[str(n)] = {
            "measure_cpu_ms": round(measure_s / frames * 1e3, 3),
            "encode_cpu_ms": round(encode_s / frames * 1e3, 3),
            "entries_per_frame": entries / frames,
            "bytes_per_frame": size / frames,
        }
    return out


def _ms(times: Sequence[float]) -> dict[str, float]:
    t = np.asarray(times)
    return {
        "median": round(float(np.median(t)), 3),
        "p99": round(float(np.percentile(t, 99)), 3),
        "max": round(float(t.max()), 3),
    }


@dataclass(frozen=True)
class TrackerBenchConfig:
    """swarm bench tracker: the camera pipeline on the simulated sequences."""

    sequences: tuple[str, ...] | None = opt(
        None, "names of the sequences to run, comma-separated; not set: all"
    )
    seconds: float = opt(20.0, "length of each sequence [s]")
    seed: int = opt(0, "seed of paths and image noise")
    out: str = opt("runs/bench", "directory of tracker.json")
    debug_dir: str | None = opt(
        None, "save annotated frames of each sequence under this directory; not set: none"
    )

    def __post_init__(self) -> None:
        if self.sequences is not None:
            known = {s.name for s in sequences()}
            unknown = [n for n in self.sequences if n not in known]
            if unknown or not self.sequences:
                what = f"unknown {', '.join(unknown)}" if unknown else "no sequence named"
                raise ConfigError(f"--sequences: {what} (known: {', '.join(sorted(known))})")
        if not (math.isfinite(self.seconds) and self.seconds > 0):
            raise ConfigError(f"--seconds must be positive, got {self.seconds}")


def run_tracker_bench(cfg: TrackerBenchConfig) -> dict[str, Any]:
    """Every (or the named) sequence and the overall figures; written to
    ``cfg.out/tracker.json``."""
    try:
        import motmetrics  # noqa: F401
    except ImportError as exc:
        raise ConfigError(
            f"swarm bench tracker needs py-motmetrics: pip install -e '.[bench]' ({exc})"
        ) from None
    from swarm.tracking.debug import DebugRecorder

    cv2.setNumThreads(1)  # figures are for one core
    chosen = sequences(cfg.seconds, cfg.seed)
    if cfg.sequences is not None:
        chosen = [s for s in chosen if s.name in cfg.sequences]
    results: dict[str, Any] = {}
    all_times: list[float] = []
    all_cpu: list[float] = []
    started = time.perf_counter()
    for seq in chosen:
        debug = (
            DebugRecorder(str(Path(cfg.debug_dir) / seq.name), every=30) if cfg.debug_dir else None
        )
        results[seq.name], times, cpu = run_sequence(seq, seed=cfg.seed, debug=debug)
        all_times.extend(times)
        all_cpu.extend(cpu)
        if debug is not None:
            debug.close()
    scored = [r for r in results.values() if "mota" in r]
    overall: dict[str, Any] = {
        "sequences": len(results),
        "identified": len(scored),
        "mota": _mean(r["mota"] for r in scored),
        "idf1": _mean(r["idf1"] for r in scored),
        "id_switches": sum(r["id_switches"] for r in scored),
        "rmse_m": _mean(r["rmse_m"] for r in results.values() if r["rmse_m"] is not None),
        "p95_m": _mean(r["p95_m"] for r in results.values() if r["p95_m"] is not None),
        "frame_ms": _ms(all_times),
        "frame_cpu_ms": _ms(all_cpu),
        "wall_s": round(time.perf_counter() - started, 1),
    }
    report = {
        "sequences": results,
        "overall": overall,
        "encodings": bench_encodings(),
        "fanout": bench_fanout(seed=cfg.seed),
        "seed": cfg.seed,
        "seconds": cfg.seconds,
    }
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "tracker.json").write_text(json.dumps(report, indent=2) + "\n")
    return report


def _mean(values: Any) -> float | None:
    v = [float(x) for x in values]
    return round(float(np.mean(v)), 6) if v else None
