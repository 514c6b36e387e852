"""Identities and the access-control policy they get (pure)."""

from __future__ import annotations

import pytest

from swarm.keys import Keys
from swarm.security.acl import (
    AclError,
    access_control,
    check_identity,
    file_stem,
    grants,
    identity_of,
)
from swarm.security.make import default_identities

KEYS = Keys("default")


@pytest.mark.parametrize(
    ("role", "ident", "identity"),
    [
        ("follower", "f1", "follower/f1"),
        ("leader", "leader", "leader/leader"),
        ("actor", "actor3", "actor/actor3"),
        ("bridge", "bay2", "bridge/bay2"),
        ("sphero-emulator", "emulator", "sphero-emulator/emulator"),
        ("simulator", "sim", "simulator"),
        ("tracker", "tracker", "tracker"),
        ("learner", "run7", "learner"),
        ("supervisor", "up", "supervisor"),
        ("router", "router", "router"),
        ("inspect", "cli", "operator"),
        ("stop", "cli", "operator"),
        ("chaos", "injector", "operator"),
        ("record", "cli", "operator"),
        ("view", "cli", "operator"),
        ("recorder", "recorder", "operator"),
    ],
)
def test_identity_of_each_process(role: str, ident: str, identity: str) -> None:
    assert identity_of(role, ident) == identity


def test_an_auto_index_claim_and_an_unknown_role_have_no_identity() -> None:
    with pytest.raises(AclError, match="--auto-index cannot be used with --secure"):
        identity_of("claim", "abc")
    with pytest.raises(AclError, match="no identity"):
        identity_of("painter", "x")


@pytest.mark.parametrize("bad", ["follower", "robot/f1", "follower/a b", "follower/", "admin"])
def test_malformed_identities_are_refused(bad: str) -> None:
    with pytest.raises(AclError):
        check_identity(bad)


def test_file_stems_are_unambiguous() -> None:
    assert file_stem("follower/f1.a") == "follower.f1.a"
    assert file_stem("tracker") == "tracker"


def test_a_follower_may_publish_its_command_and_read_only_its_own_sense() -> None:
    g = grants("follower/f3", KEYS)
    assert g.put == (KEYS.cmd("f3"), KEYS.status("follower", "f3"), KEYS.log("follower", "f3"))
    assert g.subscribe == (KEYS.sense("f3"),)  # decentralised: nothing about any other robot
    assert g.tokens == (KEYS.alive("follower", "f3"),)
    assert g.watch == () and not g.admin


def test_only_the_tracker_publishes_poses_and_sense_and_only_the_learner_params() -> None:
    ids = default_identities(followers=3, actors=2)
    pose_writers = [i for i in ids if KEYS.pose() in grants(i, KEYS).put]
    sense_writers = [i for i in ids if KEYS.sense() in grants(i, KEYS).put]
    params = [i for i in ids if any(k.endswith("/params") for k in grants(i, KEYS).put)]
    assert pose_writers == ["tracker"] and sense_writers == ["tracker"]
    assert params == ["learner"]
    cmd_writers = {
        i: [k for k in grants(i, KEYS).put if k.startswith(f"{KEYS.root}/cmd/")] for i in ids
    }
    assert {i: c for i, c in cmd_writers.items() if c} == {
        "leader/leader": [KEYS.cmd("leader")],
        "follower/f1": [KEYS.cmd("f1")],
        "follower/f2": [KEYS.cmd("f2")],
        "follower/f3": [KEYS.cmd("f3")],
    }
    assert grants("actor/actor1", KEYS).put[0] == "swarm/default/train/*/experience/actor1"


def test_each_process_forwards_its_logs_on_its_own_key_only() -> None:
    ids = default_identities(followers=2, actors=1)
    logs = {i: [k for k in grants(i, KEYS).put if "/log/" in k] for i in ids}
    assert logs["follower/f2"] == [KEYS.log("follower", "f2")]
    assert logs["tracker"] == [KEYS.log("tracker")]
    assert logs["router"] == []
    assert KEYS.log("recorder") in logs["operator"]
    assert KEYS.status("recorder") in grants("operator", KEYS).put  # the recorder's counts
    # the operator reads every key, and so every log line, but writes no robot's key
    assert not [k for k in grants("operator", KEYS).put if "/cmd/" in k or "/log/follower" in k]


def test_the_policy_denies_by_default_and_names_every_identity_once() -> None:
    ids = default_identities(followers=2, actors=1)
    acl = access_control(ids, KEYS)
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    rule_ids = [r["id"] for r in acl["rules"]]
    assert len(rule_ids) == len(set(rule_ids))
    assert sorted(s["id"] for s in acl["subjects"]) == sorted(ids)
    for s in acl["subjects"]:
        assert s["cert_common_names"] == [s["id"]]
    for p in acl["policies"]:
        assert set(p["rules"]) <= set(rule_ids) and p["subjects"] == [p["id"]]
    assert all(r["permission"] == "allow" for r in acl["rules"])  # deny is the default
    f1 = next(p for p in acl["policies"] if p["id"] == "follower/f1")
    keys = {k for r in acl["rules"] if r["id"] in f1["rules"] for k in r["key_exprs"]}
    assert keys == {
        KEYS.all(),  # where subscribers are: egress declarations only
        KEYS.cmd("f1"),
        KEYS.status("follower", "f1"),
        KEYS.log("follower", "f1"),
        KEYS.sense("f1"),
        KEYS.alive("follower", "f1"),
    }


def test_the_policy_is_per_fleet() -> None:
    acl = access_control(["follower/f1"], Keys("lab"))
    exprs = [k for r in acl["rules"] for k in r["key_exprs"]]
    assert exprs and all(k.startswith("swarm/lab/") for k in exprs)
