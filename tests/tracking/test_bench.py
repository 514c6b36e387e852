"""The tracker benchmark: sequences, scoring against truth, the report."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from swarm.cli import main
from swarm.config import ArenaConfig, ConfigError, SortConfig
from swarm.tracking.bench import TrackerBenchConfig, Walkers, run_sequence, sequences
from swarm.tracking.pipeline import CameraSettings


def test_walkers_keep_their_distance_and_stay_in_the_arena() -> None:
    arena = ArenaConfig()
    walkers = Walkers(10, arena, speed=0.3, min_gap=0.08, seed=1)
    closest = np.inf
    for _ in range(600):
        pos = walkers.step(1 / 30)
        d = np.linalg.norm(pos[:, None] - pos[None], axis=2) + np.eye(10)
        closest = min(closest, float(d.min()))
        assert (pos >= 0.14).all() and (pos[:, 0] <= 2.36).all() and (pos[:, 1] <= 1.86).all()
    assert 0.073 < closest < 0.1  # they do pass close, but never overlap


def test_a_short_sequence_is_scored_against_truth() -> None:
    seq = dataclasses.replace(sequences(seconds=2.0)[0], robots=3)
    result, wall, cpu = run_sequence(seq)
    assert result["frames"] == 60 == len(wall) == len(cpu)
    assert result["identify_s"] is not None and result["identify_s"] < 1.5
    assert result["mota"] > 0.9 and result["idf1"] > 0.9 and result["id_switches"] == 0
    assert result["rmse_m"] < 0.01
    assert set(result["frame_ms"]) == {"median", "p99", "max"}


def test_a_tracker_that_cannot_follow_scores_badly() -> None:
    # The score can fail: with a gate far below one frame's motion no track survives a frame.
    seq = dataclasses.replace(sequences(seconds=2.0)[0], robots=3, speed=0.3)
    blind = CameraSettings(sort=SortConfig(gate_px=0.5))
    result, _, _ = run_sequence(seq, settings=blind)
    assert result["identify_s"] is None or result["mota"] < 0.5, result


def test_cli_report(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["bench", "tracker", "--sequences", "lens-4", "--seconds", "1.5", "--out", str(tmp_path)]
    assert main([*argv, "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert list(report["sequences"]) == ["lens-4"]
    overall = report["overall"]
    assert {"mota", "idf1", "id_switches", "rmse_m", "p95_m", "frame_ms"} <= set(overall)
    assert set(overall["frame_ms"]) >= {"median", "p99"}
    assert report["encodings"]["raw"]["bytes"] == 1280 * 960
    assert report["encodings"]["jpeg"]["bytes"] < report["encodings"]["raw"]["bytes"]
    assert report["sequences"]["lens-4"]["render_cpu_ms"]["median"] > 0
    fanout = report["fanout"]
    assert list(fanout) == ["20", "50", "100"]
    for n, f in fanout.items():  # each robot: at most the 12 nearest bodies and the leader
        assert int(n) * 12 <= f["entries_per_frame"] <= int(n) * 13
        assert f["measure_cpu_ms"] > 0 and f["bytes_per_frame"] > 0
    assert json.loads((tmp_path / "tracker.json").read_text()) == report


def test_tracker_bench_config_defaults_and_errors() -> None:
    cfg = TrackerBenchConfig()
    assert (cfg.sequences, cfg.seconds, cfg.seed, cfg.out, cfg.debug_dir) == (
        None,
        20.0,
        0,
        "runs/bench",
        None,
    )
    assert TrackerBenchConfig(sequences=("lens-4", "crowd-10")).sequences == ("lens-4", "crowd-10")
    with pytest.raises(ConfigError, match=r"^--sequences: unknown nope \(known: close-passes-4"):
        TrackerBenchConfig(sequences=("lens-4", "nope"))
    with pytest.raises(ConfigError, match=r"^--sequences: no sequence named"):
        TrackerBenchConfig(sequences=())
    with pytest.raises(ConfigError, match=r"^--seconds must be positive, got 0\.0"):
        TrackerBenchConfig(seconds=0.0)


def test_an_empty_sequences_option_runs_them_all() -> None:
    from swarm.cli import build_parser
    from swarm.config import from_args

    ns = build_parser().parse_args(["bench", "tracker", "--sequences", "", "--debug-dir="])
    assert from_args(TrackerBenchConfig, ns) == TrackerBenchConfig()
