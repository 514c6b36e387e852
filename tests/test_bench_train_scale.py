"""swarm bench train-scale: its options, its figures from a run's validation rows, its table (a
real run: tests/process/test_device_script.py, through the script prepared for a device)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from swarm.bench_train_scale import (
    TrainScaleBenchConfig,
    read_scalars,
    run_figures,
    train_scale_table,
)
from swarm.config import ConfigError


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


def test_the_table_has_a_row_per_run_and_names_a_failed_one() -> None:
    rows = [
        {
            "time_s": 10.0,
            "env_steps": 1e5,
            "updates": 500.0,
            "received": 9e4,
            "success_rate": 0.96,
            "collision_rate": 0.0,
        },
        {
            "time_s": 20.0,
            "env_steps": 3e5,
            "updates": 1500.0,
            "received": 3e5,
            "success_rate": 0.98,
            "collision_rate": 0.0,
        },
    ]
    one = {"hosts": "local", "actors": 1, **run_figures(rows, {"ok": True}), "efficiency": 1.0}
    two = {"hosts": "netns", "actors": 2, "ok": False, "message": "no summary.json"}
    table = train_scale_table({"runs": [one, two]}).splitlines()
    assert table[0].startswith("| hosts | actors | env steps/s | efficiency | taken in |")
    assert table[2] == (
        "| local | 1 | 15000 | 100 % | 100 % | 75 | 10 s, 0.1 M | 10 s, 0.1 M | 20 s, 0.3 M | "
        "0.980 (20 s) |"
    )
    assert table[3] == "| netns | 2 | failed: no summary.json |"
