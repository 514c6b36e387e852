"""swarm bench: the typed configs of each kind, the summary files and the tables."""

from __future__ import annotations

import json
import threading
from pathlib import Path
from typing import Any

import pytest

from swarm.bench import (
    ActorBenchConfig,
    FormationBenchConfig,
    LearnerBenchConfig,
    ScaleBenchConfig,
    actor_table,
    learner_table,
    run_actor_bench,
    run_formation_bench,
    run_scale_bench,
    runs_table,
)
from swarm.config import ConfigError
from swarm.plot import plot_scale


def test_defaults_are_the_documented_ones() -> None:
    formation, scale = FormationBenchConfig(), ScaleBenchConfig()
    assert (formation.followers, formation.trajectory, formation.duration) == (
        (3, 6),
        ("circle", "square"),
        60.0,
    )
    assert (scale.followers, scale.trajectory, scale.duration) == ((3, 20, 50), ("circle",), 30.0)
    assert (formation.spacing, scale.spacing) == (0.3, 0.15)
    for cfg in (formation, scale):
        assert (cfg.seed, cfg.policy, cfg.camera) == (0, "dqn", ("truth",))
        assert (cfg.out, cfg.port) == ("runs/bench", 7461)
    assert LearnerBenchConfig() == LearnerBenchConfig((64, 256), 3.0, "runs/bench")
    assert ActorBenchConfig() == ActorBenchConfig((256, 1024), 3.0, "runs/bench")


@pytest.mark.parametrize(
    ("cls", "kwargs", "error"),
    [
        (FormationBenchConfig, dict(followers=()), "^--followers must be positive integers"),
        (
            ScaleBenchConfig,
            dict(followers=(3, 0)),
            "^--followers must be positive integers, got 3,0",
        ),
        (FormationBenchConfig, dict(trajectory=()), "^--trajectory must name"),
        (FormationBenchConfig, dict(camera=("usb",)), "^--camera must be truth and/or synthetic"),
        (ScaleBenchConfig, dict(duration=0.0), "^--duration must be positive"),
        (FormationBenchConfig, dict(port=70000), "^--port must be in 1..65535"),
        (LearnerBenchConfig, dict(batch_sizes=(0,)), "^--batch-sizes must be positive"),
        (LearnerBenchConfig, dict(seconds=float("nan")), "^--seconds must be positive"),
        (ActorBenchConfig, dict(n_envs=()), "^--n-envs must be positive"),
        (ActorBenchConfig, dict(seconds=-1.0), "^--seconds must be positive"),
    ],
)
def test_bad_values_name_the_option(cls: type, kwargs: dict[str, Any], error: str) -> None:
    with pytest.raises(ConfigError, match=error):
        cls(**kwargs)


@pytest.mark.parametrize("kind", ["formation", "scale"])
def test_a_stopped_bench_writes_an_empty_summary(kind: str, tmp_path: Path) -> None:
    stop = threading.Event()
    stop.set()
    if kind == "formation":
        summary = run_formation_bench(FormationBenchConfig(out=str(tmp_path)), stop)
    else:
        summary = run_scale_bench(ScaleBenchConfig(out=str(tmp_path)), stop)
    assert summary["bench"] == kind and summary["runs"] == []
    assert json.loads((tmp_path / f"{kind}.json").read_text()) == summary
    text = runs_table(summary)
    assert text.startswith("| ")
    assert ("largest count held" in text) == (kind == "scale")


def _run(**kw: Any) -> dict[str, Any]:
    row: dict[str, Any] = dict(
        followers=3,
        trajectory="circle",
        camera="truth",
        ok=True,
        formation_error_m={"mean": 0.01234, "p95": 0.05},
        reach_time_s={"f1": 1.0, "f2": 2.5, "f3": 3.25},
        collisions=0,
        min_separation_m=0.2,
        latency_ms={"p50": 1.5, "p99": 4.0},
        ticks=99,
        missed_ticks=1,
        missed_fraction=0.01,
        cpu_cores_by_role={"follower": 0.3, "router": 0.1},
    )
    row.update(kw)
    return row


def test_tables_render_each_run() -> None:
    formation = runs_table({"bench": "formation", "runs": [_run()]})
    assert "| truth | circle | 3 | 0.0123 | 0.0500 | 3.2 | 0 | 0.200 |" in formation
    scale = runs_table(
        {"bench": "scale", "runs": [_run()], "max_followers_under_1pct_missed": None}
    )
    assert "| 3 | 1.5 | 4.0 | 99 | 1 | 1.00 | 12.3 | 0 | 0.30 | - | - | 0.10 |" in scale
    assert scale.endswith("largest count held (< 1% missed): None")
    learner = {
        "batch": {
            "64": {
                k: {"update": 10.4, "with_replay": 5.0}
                for k in ("torch_fused", "torch_autograd", "numpy")
            }
            | {"replay": {"sample_update": 15671.4}}
        }
    }
    assert "| 64 | 10 (5) | 10 (5) | 10 (5) |" in learner_table(learner)
    assert "the replay alone, batch 64: 15671 samples and priority updates/s" in learner_table(
        learner
    )
    learner["ingest"] = {
        "bytes_per_transition": 173.46,
        "batch_transitions": 1024,
        "obs_size": 20,
        "mask_bits": 8,
        "decode_per_s": 1.5e7,
        "checked_twice_decode_per_s": 1.1e7,
        "floats": {"bytes_per_transition": 235.46, "decode_per_s": 2e7},
        "decode_insert_per_s": {"200000": 2.5e6},
        "checkpoint": {"200000": {"seconds": 0.0214, "megabytes": 54.5}},
    }
    table = learner_table(learner)
    assert "173.5 bytes per transition (batches of 1024, observations of 20, 8 of them as" in table
    assert "checked twice (the intake before 2026-12-25): decoded 11000000" in table
    assert "with the mask as floats: 235.5 bytes per transition, decoded 20000000" in table
    assert "decoded and inserted, replay of 200000: 2500000 transitions/s\n" in table
    assert table.endswith("checkpoint with a full replay of 200000: 21 ms (54 MB)")
    actor = {"runs": [{"n_envs": 8, "env_random_per_s": 1e4, "actor_per_s": 5e3}]}
    assert "| 8 | 10000 | 5000 |" in actor_table(actor)


def test_the_scale_plot_draws_each_run(tmp_path: Path) -> None:
    import matplotlib.image

    summary = {
        "bench": "scale",
        "duration_s": 30.0,
        "cpu_count": 2,
        "runs": [
            _run(),
            _run(followers=20, ok=False, latency_ms={"p50": 6.0, "p99": 20.0}),
            _run(followers=100, ok=False, latency_ms={"p50": None, "p99": None}),
        ],
    }
    path = tmp_path / "plots" / "scale.png"
    plot_scale(summary, path)
    image = matplotlib.image.imread(path)
    assert image.shape[0] > 300 and image.shape[1] > 800
    assert image[..., :3].std() > 0.05  # drawn, not blank


def test_actor_bench_measures_each_env_count(tmp_path: Path) -> None:
    data = run_actor_bench(ActorBenchConfig(n_envs=(4, 8), seconds=0.05, out=str(tmp_path)))
    assert [r["n_envs"] for r in data["runs"]] == [4, 8]
    assert all(r["env_random_per_s"] > 0 and r["actor_per_s"] > 0 for r in data["runs"])
    assert json.loads((tmp_path / "actor.json").read_text()) == data
    assert data["shield_gaps"] == 0.0
    gaps = run_actor_bench(
        ActorBenchConfig(n_envs=(8,), seconds=0.05, out=str(tmp_path), shield_gaps=0.03)
    )
    assert gaps["shield_gaps"] == 0.03 and gaps["runs"][0]["actor_per_s"] > 0
    with pytest.raises(ConfigError, match=r"^--shield-gaps must be >= 0"):
        ActorBenchConfig(shield_gaps=-1.0)


def test_experience_in_is_measured_on_the_wire_format_and_a_filled_replay() -> None:
    """bench_ingest: one actor batch's bytes per transition (the arrays, float32 and uint8, the
    shield's mask as bits, and a header shared by its 1 024 transitions) and decode/insert rates
    for each replay."""
    from swarm.learn.bench_learner import bench_ingest

    got = bench_ingest(capacities=(5_000, 20_000), seconds=0.2)
    obs, bits = got["obs_size"], got["mask_bits"]
    # obs and next_obs (floats, then one byte of bits each), action, reward, discount, priority
    raw = 2 * (4 * (obs - bits) + 1) + 1 + 3 * 4
    assert got["batch_transitions"] == 1024 and obs == 20 and bits == 8
    assert raw < got["bytes_per_transition"] < raw + 2  # the header: under 2 kB a batch
    as_floats = 2 * 4 * obs + 1 + 3 * 4
    assert as_floats < got["floats"]["bytes_per_transition"] < as_floats + 2
    assert got["floats"]["decode_per_s"] > 0 and got["checked_twice_decode_per_s"] > 0
    assert list(got["decode_insert_per_s"]) == ["5000", "20000"]
    for rate in got["decode_insert_per_s"].values():
        assert 0 < rate < got["decode_per_s"]  # inserting costs more than decoding alone
    small, large = (got["checkpoint"][c] for c in ("5000", "20000"))
    assert small["seconds"] > 0 and 0 < small["megabytes"] < large["megabytes"]
    # the file holds the replay's observations and next observations, 4 bytes each
    assert large["megabytes"] > 20_000 * 2 * 4 * obs / 1e6
