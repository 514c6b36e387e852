"""The fuzzer's payloads: each one is refused by decoding, by its key or by its clock (pure)."""

from __future__ import annotations

import random
import time

import pytest

from swarm.bus import check_addressing
from swarm.config import ConfigError
from swarm.keys import Keys
from swarm.messages import Cmd, Experience, Frame, MessageError, Pose, Status, decode
from swarm.runtime.fuzz import CASES, UNKNOWN, FuzzConfig, family_of, hostile, targets

KEYS = Keys("default")

FUZZED_KEYS = [
    KEYS.cmd("f1"),
    KEYS.cmd(UNKNOWN),
    KEYS.led("f2"),
    KEYS.hw_cmd("f1"),
    KEYS.hw_led(UNKNOWN),
    KEYS.truth("leader"),
    KEYS.truth(UNKNOWN),
    KEYS.pose("leader"),
    KEYS.sense("f1"),
    KEYS.stop(),
    KEYS.status(UNKNOWN, UNKNOWN),
    KEYS.status("follower", "f1"),
    KEYS.camera("cam0"),
    KEYS.experience("run1", "actor0"),
    KEYS.experience("run1", UNKNOWN),
    KEYS.params("run1"),
]


def fate(key: str, payload: bytes, now: float) -> str:
    """How a subscriber of ``key`` disposes of ``payload``: the reason it drops it."""
    cls = family_of(KEYS, key)
    assert cls is not None
    try:
        msg = decode(cls, payload)
        check_addressing(key, msg)
    except MessageError:
        return "malformed"
    if abs(msg.t - now) > 60:
        return "clock"
    robot = getattr(msg, "robot", None)
    if robot == UNKNOWN:
        return "unknown robot"  # well formed, for no robot of any run: the consumer drops it
    return "accepted"


@pytest.mark.parametrize("key", FUZZED_KEYS)
@pytest.mark.parametrize("case", CASES)
def test_every_payload_is_dropped(key: str, case: str) -> None:
    rng = random.Random(hash((key, case)) & 0xFFFF)
    cls = family_of(KEYS, key)
    assert cls is not None
    for _ in range(5):
        now = time.time()
        payload = hostile(case, cls, key, rng, now)
        assert fate(key, payload, now) != "accepted", f"{case} on {key} would be acted on"


def test_only_an_unknown_robots_own_key_gets_a_well_formed_message() -> None:
    rng = random.Random(0)
    now = time.time()
    assert fate(KEYS.cmd(UNKNOWN), hostile("unknown_robot", Cmd, KEYS.cmd(UNKNOWN), rng, now), now)
    assert fate(KEYS.cmd("f1"), hostile("unknown_robot", Cmd, KEYS.cmd("f1"), rng, now), now) == (
        "malformed"  # another robot's id on f1's key
    )
    payload = hostile("future_stamp", Pose, KEYS.pose("leader"), rng, now)
    assert fate(KEYS.pose("leader"), payload, now) == "clock"


def test_families_of_keys() -> None:
    assert family_of(KEYS, KEYS.cmd("f1")) is Cmd
    assert family_of(KEYS, KEYS.hw_cmd("f1")) is Cmd
    assert family_of(KEYS, KEYS.status("a", "b")) is Status
    assert family_of(KEYS, KEYS.camera("c")) is Frame
    assert family_of(KEYS, KEYS.experience("r", "a")) is Experience
    assert family_of(KEYS, f"{KEYS.root}/alive/x/y") is None
    assert family_of(KEYS, f"{KEYS.root}/cmd") is None


def test_targets_from_subscriptions() -> None:
    subs = {
        "simulator/sim": {KEYS.cmd(), KEYS.led()},
        "follower/f1": {KEYS.sense("f1")},
        "leader/leader": {KEYS.pose("leader")},
        "learner/run1": {KEYS.experience("run1")},
        "actor/actor0": {KEYS.params("run1")},
        "fuzz/me": {KEYS.all()},
    }
    found = {t.key: t.subscribers for t in targets(subs, KEYS, exclude="fuzz/me")}
    assert found[KEYS.cmd(UNKNOWN)] == ["simulator/sim"]
    assert found[KEYS.cmd("f1")] == ["simulator/sim"] and KEYS.cmd("leader") in found
    assert found[KEYS.sense("f1")] == ["follower/f1"]
    assert found[KEYS.experience("run1", "actor0")] == ["learner/run1"]
    assert found[KEYS.experience("run1", UNKNOWN)] == ["learner/run1"]
    assert found[KEYS.params("run1")] == ["actor/actor0"]
    assert all("fuzz/me" not in s for s in found.values())


def test_fuzz_config_errors() -> None:
    with pytest.raises(ConfigError, match="--rate-hz"):
        FuzzConfig(rate_hz=0)
    with pytest.raises(ConfigError, match="--duration"):
        FuzzConfig(duration=float("nan"))
