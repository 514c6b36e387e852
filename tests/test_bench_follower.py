"""swarm bench follower: option errors, a valid sense stream, and a real measurement of one
follower process (router and follower as processes, this test as the tracker)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from swarm.bench_follower import (
    FollowerBenchConfig,
    follower_table,
    run_follower_bench,
    sense_entries,
)
from swarm.config import ConfigError
from swarm.messages import Sense, decode, encode
from tests.conftest import free_port


@pytest.mark.parametrize(
    ("kwargs", "option"),
    [
        ({"control": ("poll",)}, "--control"),
        ({"control": ()}, "--control"),
        ({"sense_hz": 0.0}, "--sense-hz"),
        ({"seconds": float("nan")}, "--seconds"),
        ({"neighbours": 31}, "--neighbours"),
    ],
)
def test_bad_options_name_the_option(kwargs: dict[str, Any], option: str) -> None:
    with pytest.raises(ConfigError, match=f"^{option}"):
        FollowerBenchConfig(**kwargs)


def test_the_sense_stream_passes_the_follower_s_validation() -> None:
    for k in range(200):
        msg = Sense(seq=k, t=1.0e9, robot="f1", stamp=1.0e9, entries=sense_entries(k, 20.0, 30))
        assert decode(Sense, encode(msg)) == msg


@pytest.mark.slow
def test_one_follower_is_measured_in_both_modes(tmp_path: Path) -> None:
    cfg = FollowerBenchConfig(seconds=3.0, warmup=2.0, port=free_port(), out=str(tmp_path))
    data = run_follower_bench(cfg)
    assert [r["control"] for r in data["runs"]] == ["event", "tick"]
    for r in data["runs"]:
        assert r["cpu_ms_per_s"] > 0 and 15.0 < r["commands_per_s"] < 25.0
        assert r["latency_ms"]["samples"] > 20
        assert r["loop"]["ticks"] > 0 and r["loop"]["missed_ticks"] == 0
    event = data["runs"][0]["loop"]
    assert event["input_ticks"] > 10 * event["deadline_ticks"]  # it acts on its input
    assert (tmp_path / "follower.json").exists()
    assert "| event | 20 |" in follower_table(data)


@pytest.mark.slow
def test_the_floor_process_answers_the_same_stream(tmp_path: Path) -> None:
    cfg = FollowerBenchConfig(
        control=("event",), floor=True, seconds=3.0, warmup=2.0, port=free_port(), out=str(tmp_path)
    )
    data = run_follower_bench(cfg)
    assert [r["control"] for r in data["runs"]] == ["event", "floor"]
    floor = data["runs"][1]
    assert floor["cpu_ms_per_s"] > 0 and 15.0 < floor["commands_per_s"] < 25.0
    assert floor["latency_ms"]["samples"] > 20
    assert "| floor | 20 |" in follower_table(data)
