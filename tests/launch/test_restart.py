"""The restart policy (systemd's Restart=on-failure with backoff and a start limit), by hand."""

from __future__ import annotations

import pytest

from swarm.config import ConfigError
from swarm.launch.restart import Restarter, RestartPolicy


def test_no_restart_unless_asked_or_after_a_clean_exit() -> None:
    assert Restarter(RestartPolicy("no")).died("follower/f1", -9, 0.0) is None
    r = Restarter(RestartPolicy("on-failure"))
    assert r.died("follower/f1", 0, 0.0) is None  # exited 0 on its own: not a failure
    assert r.due(100.0) == []


def test_backoff_doubles_to_its_cap_and_resets_after_a_healthy_run() -> None:
    p = RestartPolicy("on-failure", delay=0.5, max_delay=2.0, reset_after=10.0, burst=100)
    r = Restarter(p)
    now = 0.0
    waits = []
    for _ in range(4):  # dies at once after every restart
        at = r.died("a/x", 1, now)
        assert at is not None
        waits.append(at - now)
        assert r.due(at - 1e-6) == [] and r.due(at) == ["a/x"] and r.due(at) == []
        r.started("a/x", at)
        now = at + 0.1
    assert waits == pytest.approx([0.5, 1.0, 2.0, 2.0])
    # Up for longer than reset_after: the next failure starts from the first delay again.
    at = r.died("a/x", -9, now + 10.0)
    assert at == pytest.approx(now + 10.5)


def test_the_start_limit_gives_up() -> None:
    r = Restarter(RestartPolicy("on-failure", burst=2, interval=60.0, delay=0.5))
    t = 0.0
    for _ in range(2):
        at = r.died("a/x", 1, t)
        assert at is not None
        r.started("a/x", at)
        t = at + 0.1
    assert r.died("a/x", 1, t) is None and r.gave_up == {"a/x"}
    assert r.died("a/x", 1, t + 1000.0) is None  # given up for good
    assert r.died("a/y", 1, t) is not None  # others are not affected


def test_rejects_a_bad_mode() -> None:
    with pytest.raises(ConfigError, match="--restart"):
        RestartPolicy("always")
