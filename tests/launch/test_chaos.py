"""The pure parts of ``swarm chaos``: fault names, affected robots, stop and recovery times."""

from __future__ import annotations

import numpy as np
import pytest

from swarm.config import ConfigError
from swarm.launch.chaos import (
    DEFAULT_FAULTS,
    ChaosConfig,
    affected_robots,
    markdown,
    moving_again,
    stop_time,
)


def test_every_role_is_killed_and_frozen_and_bad_names_are_refused() -> None:
    for role in ("follower", "leader", "tracker", "simulator", "router"):
        assert f"kill:{role}" in DEFAULT_FAULTS
    assert "stop:follower" in DEFAULT_FAULTS and "future:sense" in DEFAULT_FAULTS
    assert "kill:actor" in DEFAULT_FAULTS and "kill:learner" in DEFAULT_FAULTS
    assert "bad:experience" in DEFAULT_FAULTS
    with pytest.raises(ConfigError, match="--faults cut:h2: a link cut needs --hosts PLAN"):
        ChaosConfig(faults=("cut:h2",))
    with pytest.raises(ConfigError, match="--faults: unknown fault 'kill:drone'"):
        ChaosConfig(faults=("kill:drone",))
    with pytest.raises(ConfigError, match="--at"):
        ChaosConfig(at=3.0)


def test_affected_robots() -> None:
    assert affected_robots("kill:follower", 3) == ["f1"]
    assert affected_robots("stop:leader", 3) == ["leader"]
    assert affected_robots("kill:tracker", 2) == ["leader", "f1", "f2"]
    assert affected_robots("kill:router", 1) == ["leader", "f1"]
    assert affected_robots("kill:simulator", 3) == [] and affected_robots("future:sense", 3) == []


def test_stop_time_is_when_it_fell_below_and_stayed_below() -> None:
    t = np.arange(0.0, 3.0, 0.02)
    v = np.where(t < 1.3, 0.1, 0.001)
    v[(t > 1.5) & (t < 1.55)] = 0.01  # a bump after the first dip: not yet stopped
    assert stop_time(t, v, 1.0, 2.5) == pytest.approx(0.56, abs=0.021)
    assert stop_time(t, np.full_like(t, 0.1), 1.0, 2.5) is None  # never stopped
    assert stop_time(t, np.full_like(t, 0.0), 1.0, 2.5) == pytest.approx(0.02, abs=1e-9)
    assert moving_again(t, np.where(t > 2.2, 0.05, 0.0), 2.0) == pytest.approx(0.22, abs=0.021)
    assert moving_again(t, np.zeros_like(t), 2.0) is None


def test_markdown_has_a_row_per_fault() -> None:
    rows = [
        {
            "fault": "kill:follower",
            "ok": True,
            "noticed_s": 0.1,
            "stop_s": {"f1": 0.5},
            "worst_stop_s": 0.5,
            "back_after_s": 0.7,
            "worst_moving_again_s": 0.3,
            "collisions": 0,
            "lost": [],
        },
        {"fault": "kill:router", "ok": False, "lost": ["never moved again: f1"]},
    ]
    text = markdown(rows, ChaosConfig())
    assert "| kill:follower | 0.10 | 0.50 (1 robot) | 0.70 | 0.30 | 0 | nothing | yes |" in text
    assert "| kill:router | - | n/a | - | - | None | never moved again: f1 | no |" in text
