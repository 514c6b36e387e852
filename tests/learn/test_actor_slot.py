"""``--auto-index``: replicas started by one command take distinct actor slots."""

from __future__ import annotations

import pytest

from swarm.config import ConfigError
from swarm.learn.config import ActorSlot, claim_slot


def test_a_lone_claimant_takes_the_lowest_free_slot() -> None:
    assert claim_slot("b7", [], ["b7"], 4) == ActorSlot(index=0)
    assert claim_slot("b7", ["actor0", "actor2"], ["b7"], 4) == ActorSlot(index=1)
    # Other processes' tokens under the actor role do not hold a slot.
    assert claim_slot("b7", ["actorX", "actor9"], ["b7"], 4).index == 0


def test_claimants_that_see_each_other_take_distinct_slots() -> None:
    claims = ["c3", "a1", "b2", "d4"]
    live = ["actor1"]
    got = {c: claim_slot(c, live, claims, 6).index for c in claims}
    assert got == {"a1": 0, "b2": 2, "c3": 3, "d4": 4}


def test_a_claimant_that_came_late_sees_the_earlier_ones_live() -> None:
    # a1 took actor0 and its actor token is up; z9 (whose claim a1 never saw) takes actor1.
    assert claim_slot("z9", ["actor0"], ["z9"], 2).index == 1
    assert claim_slot("0a", ["actor0"], ["0a"], 2).index == 1


def test_no_free_slot_is_a_one_line_error() -> None:
    with pytest.raises(ConfigError, match="no free actor slot: 2 of --actors 2 are live"):
        claim_slot("a", ["actor0", "actor1"], ["a"], 2)
    with pytest.raises(ConfigError, match="1 other actors are claiming"):
        claim_slot("b", ["actor0"], ["a", "b"], 2)


def test_auto_index_is_an_option_of_the_slot() -> None:
    from swarm.config import to_argv

    assert to_argv(ActorSlot(auto_index=True)) == ["--auto-index=True"]
    assert ActorSlot().auto_index is False
