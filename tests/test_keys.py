"""Tests of swarm.keys: the key layout of DESIGN.md, wildcards, invalid parts."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from swarm.keys import Keys, last_part, process_of

ROBOT_FAMILIES: list[tuple[str, Callable[[Keys, str], str]]] = [
    ("truth", Keys.truth),
    ("pose", Keys.pose),
    ("sense", Keys.sense),
    ("cmd", Keys.cmd),
    ("led", Keys.led),
    ("camera", Keys.camera),
]


@pytest.mark.parametrize(("family", "build"), ROBOT_FAMILIES)
def test_robot_keys_layout(family: str, build: Callable[[Keys, str], str]) -> None:
    assert build(Keys(), "f1") == f"swarm/default/{family}/f1"
    assert build(Keys("lab-2"), "leader") == f"swarm/lab-2/{family}/leader"


@pytest.mark.parametrize(("family", "build"), ROBOT_FAMILIES)
def test_robot_keys_default_to_a_wildcard(family: str, build: Callable[[Keys, str], str]) -> None:
    keys = Keys("fleet_1")
    assert build(keys, "*") == f"swarm/fleet_1/{family}/*"
    assert getattr(keys, family)() == f"swarm/fleet_1/{family}/*"
    assert build(keys, "**") == f"swarm/fleet_1/{family}/**"


def test_process_keys_have_two_levels() -> None:
    keys = Keys("a.b")
    assert keys.status("follower", "f1") == "swarm/a.b/status/follower/f1"
    assert keys.alive("tracker", "tracker") == "swarm/a.b/alive/tracker/tracker"
    assert keys.status() == "swarm/a.b/status/*/*"
    assert keys.alive() == "swarm/a.b/alive/*/*"
    assert keys.status("bridge") == "swarm/a.b/status/bridge/*"
    assert keys.alive(ident="f2") == "swarm/a.b/alive/*/f2"


def test_root_and_all() -> None:
    assert Keys().root == "swarm/default"
    assert Keys("x").all() == "swarm/x/**"


def test_fleets_do_not_share_keys() -> None:
    a, b = Keys("a"), Keys("b")
    assert not a.cmd("f1").startswith(b.root + "/")
    assert a.cmd("f1").startswith(a.root + "/")


@pytest.mark.parametrize(
    "fleet", ["", "a/b", "*", "**", "a*", "x" * 65, "a b", "a?", "a#", "a$", "f\n"]
)
def test_invalid_fleet_raises(fleet: str) -> None:
    with pytest.raises(ValueError, match="fleet"):
        Keys(fleet)


@pytest.mark.parametrize("part", ["", "a/b", "f*", "*f", "a b", "x" * 65, "f1\n", "../x", "a?"])
@pytest.mark.parametrize(("family", "build"), ROBOT_FAMILIES)
def test_invalid_robot_part_raises(
    family: str, build: Callable[[Keys, str], str], part: str
) -> None:
    with pytest.raises(ValueError, match="camera" if family == "camera" else "robot"):
        build(Keys(), part)


@pytest.mark.parametrize("part", ["", "a/b", "f*", "x" * 65])
def test_invalid_process_parts_raise(part: str) -> None:
    keys = Keys()
    for build in (keys.status, keys.alive):
        with pytest.raises(ValueError, match="role"):
            build(part, "f1")
        with pytest.raises(ValueError, match="id"):
            build("follower", part)


def test_longest_valid_part_is_accepted() -> None:
    part = "x" * 64
    assert Keys(part).cmd(part) == f"swarm/{part}/cmd/{part}"


def test_last_part() -> None:
    keys = Keys("lab")
    assert last_part(keys.cmd("f7")) == "f7"
    assert last_part(keys.sense("leader")) == "leader"
    assert last_part("f1") == "f1"


def test_process_of() -> None:
    keys = Keys("lab")
    assert process_of(keys.status("follower", "f3")) == "follower/f3"
    assert process_of(keys.alive("simulator", "sim")) == "simulator/sim"


def test_keys_is_frozen() -> None:
    keys = Keys("a")
    with pytest.raises(AttributeError):
        keys.fleet = "b"  # type: ignore[misc]
