"""swarm bench train-scale: its options, its figures from a run's validation rows, a real run."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from swarm.bench_train_scale import (
    TrainScaleBenchConfig,
    read_scalars,
    run_figures,
    run_train_scale_bench,
    train_scale_table,
)
from swarm.config import ConfigError
from tests.conftest import free_port


@pytest.mark.parametrize(
    "bad",
    [
        {"actors": ()},
        {"actors": (0,)},
        {"actors": (1, 65)},
        {"hosts": ("lan",)},
        {"minutes": 0.0},
        {"minutes": math.nan},
        {"eval_every_s": -1.0},
        {"n_envs": 0},
        {"port": 70000},
    ],
)
def test_bad_options_are_refused(bad: dict[str, object]) -> None:
    with pytest.raises(ConfigError):
        TrainScaleBenchConfig(**bad)  # type: ignore[arg-type]


def test_figures_are_the_first_crossings_and_the_rates_over_the_run(tmp_path: Path) -> None:
    csv = tmp_path / "scalars.csv"
    csv.write_text(
        "time_s,env_steps,updates,received,success_rate,collision_rate,extra\n"
        "10.0,100000,500,99000,0.80,0.05,\n"
        "20.0,250000,1200,248000,0.951,0.01,3\n"
        "30.0,400000,2000,390000,0.94,0.0,\n"
        "40.0,600000,2600,540000,0.975,0.002,\n"
    )
    rows = read_scalars(csv)
    assert rows[1]["extra"] == 3.0 and "extra" not in rows[0]
    f = run_figures(rows, {"ok": True})
    assert f["ok"] and f["validations"] == 4
    assert f["env_steps_per_s"] == pytest.approx(15000.0)
    assert f["updates_per_s"] == pytest.approx(65.0)
    assert f["taken_in"] == pytest.approx(0.9)  # the last row's received / env_steps
    older = [{k: v for k, v in r.items() if k != "received"} for r in rows]
    assert run_figures(older, {"ok": True})["taken_in"] is None  # a run from before the column
    assert f["first_at"]["0.90"] == {"time_s": 20.0, "env_steps": 250000}
    assert f["first_at"]["0.95"] == {"time_s": 20.0, "env_steps": 250000}
    assert f["first_at"]["0.97"] == {"time_s": 40.0, "env_steps": 600000}
    assert f["best"] == {"success_rate": 0.975, "collision_rate": 0.002, "time_s": 40.0}
    assert run_figures([], {})["ok"] is False


@pytest.mark.slow
def test_a_one_actor_run_reports_its_rates(tmp_path: Path) -> None:
    cfg = TrainScaleBenchConfig(
        actors=(1,),
        minutes=0.15,
        n_envs=32,
        eval_every_s=3.0,
        eval_episodes=20,
        port=free_port(),
        out=str(tmp_path),
    )
    data = run_train_scale_bench(cfg)
    (run,) = data["runs"]
    assert run["exit_code"] == 0 and run["ok"], run
    assert run["env_steps_per_s"] > 0 and run["updates"] > 0 and run["efficiency"] == 1.0
    assert run["validations"] >= 1
    assert 0.5 < run["taken_in"] <= 1.0, run  # a learner of one actor takes its batches in
    assert isinstance(run["overwritten"], int)  # from the learner's summary.json
    saved = json.loads((tmp_path / "train-scale.json").read_text())
    assert saved["runs"][0]["env_steps"] == run["env_steps"]
    assert (tmp_path / "train-scale" / "local-1" / "model.safetensors").exists()
    assert "| local | 1 |" in train_scale_table(data)
