"""Tests of swarm.learn.schedule: the actors' transition budget, the learner's parameter
publication schedule and its rate window (all driven by a hand-made clock)."""

from __future__ import annotations

import math

import pytest

from swarm.learn.config import TrainConfig
from swarm.learn.schedule import (
    PARAMS_REFRESH_S,
    RATE_WINDOW_S,
    ParamsSchedule,
    RateWindow,
    transition_budget,
)


def test_actor_ids() -> None:
    from swarm.learn.config import ActorSlot

    assert [ActorSlot(index=i).id for i in range(3)] == ["actor0", "actor1", "actor2"]


# --------------------------------------------------------------------------------------------
# Transition budget
# --------------------------------------------------------------------------------------------


def test_no_replay_ratio_means_no_budget() -> None:
    cfg = TrainConfig(replay_ratio=0.0)
    assert transition_budget(cfg, 0) == math.inf
    assert transition_budget(cfg, 10**6) == math.inf


def test_budget_grows_with_the_learners_updates() -> None:
    cfg = TrainConfig(replay_ratio=4.0, learning_starts=5_000, batch_size=64, actors=2)
    # Before parameters (version -1) and at 0 updates: the warm-up, split between the actors.
    assert transition_budget(cfg, -1) == 2_500.0
    assert transition_budget(cfg, 0) == 2_500.0
    # Each update samples 64; at ratio 4 that allows 16 new transitions, 8 per actor.
    assert transition_budget(cfg, 100) == pytest.approx(2_500.0 + 100 * 8)
    assert transition_budget(cfg, 1000) == (5_000 + 1000 * 64 / 4.0) / 2


# --------------------------------------------------------------------------------------------
# Parameter publication
# --------------------------------------------------------------------------------------------


def test_params_are_due_before_the_first_publication() -> None:
    s = ParamsSchedule(50)
    assert s.due(0, 0.0)
    assert s.refresh_s == PARAMS_REFRESH_S == 1.0


def test_params_are_due_every_n_updates() -> None:
    s = ParamsSchedule(50)
    s.published(0, 10.0)
    assert not s.due(49, 10.5)
    assert s.due(50, 10.5)
    s.published(53, 10.5)
    assert not s.due(102, 10.6)
    assert s.due(103, 10.6)


def test_params_are_due_at_least_every_refresh_period() -> None:
    s = ParamsSchedule(50)
    s.published(0, 10.0)
    assert not s.due(0, 10.0 + 0.999)
    assert s.due(0, 11.0)  # no updates (before learning starts): still refreshed
    s.published(0, 11.0)
    assert not s.due(0, 11.5)


def test_params_schedule_replays_the_learners_old_loop() -> None:
    """The publication decisions of agents/learner.py's loop before ParamsSchedule."""
    every, refresh = 7, 1.0
    updates, now = 0, 100.0
    published, published_at = updates, now  # the first publication, before the loop
    s = ParamsSchedule(every)
    s.published(updates, now)
    for k in range(500):
        updates += k % 3  # 0, 1 or 2 updates per pass
        now += 0.013 * (k % 11)  # passes of uneven length
        stale = now - published_at >= refresh
        expected = updates - published >= every or stale
        assert s.due(updates, now) == expected, k
        if expected:
            published, published_at = updates, now
            s.published(updates, now)


# --------------------------------------------------------------------------------------------
# Rates
# --------------------------------------------------------------------------------------------


def test_rates_are_zero_until_the_first_window_closes() -> None:
    w = RateWindow(0.0, (0, 0))
    assert w.span == RATE_WINDOW_S == 2.0
    assert w.update(1.0, (100, 5000)) == (0.0, 0.0)
    assert w.update(1.999, (150, 7000)) == (0.0, 0.0)


def test_rates_over_each_closed_window_are_held_until_the_next() -> None:
    w = RateWindow(10.0, (10, 1000))
    assert w.update(12.5, (60, 6000)) == (50 / 2.5, 5000 / 2.5)
    assert w.rates == (20.0, 2000.0)
    assert w.update(13.0, (1000, 10**6)) == (20.0, 2000.0)  # window open: rates held
    assert w.update(14.5, (100, 9000)) == (40 / 2.0, 3000 / 2.0)  # from 12.5, not from 10
