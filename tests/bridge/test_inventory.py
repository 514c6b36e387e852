"""Tests of the fleet inventory: loading and checking the file, and the velocity <-> roll maps."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm.bridge.inventory import (
    MAX_SPEED_UNITS,
    NOMINAL_SPEED_PER_MPS,
    Calibration,
    Inventory,
    RobotEntry,
    dither,
    load,
    parse,
    roll_to_velocity,
    tcp_endpoint,
    velocity_to_roll,
)
from swarm.config import ConfigError

VALID = """\
adapter: tcp://127.0.0.1:50004
robots:
  leader: SK-1A2B
  f1:
    name: SK-3C4D
    heading_offset_deg: 12.5
    speed_per_mps: 131
  f2:
    address: C4:7E:11:22:33:44
"""


def write(tmp_path: Path, text: str, name: str = "fleet.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def load_error(path: Path) -> str:
    """The message of the ConfigError that loading ``path`` raises (checked to be one line)."""
    with pytest.raises(ConfigError) as info:
        load(path)
    message = str(info.value)
    assert "\n" not in message, message
    assert str(path) in message, message
    return message


# ---- loading ----


def test_load_a_valid_inventory(tmp_path: Path) -> None:
    inv = load(write(tmp_path, VALID))
    assert inv.adapter == "tcp://127.0.0.1:50004"
    assert inv.ids == ("leader", "f1", "f2")
    assert inv.entry("leader") == RobotEntry("leader", name="SK-1A2B")
    assert inv.entry("leader").calibration == Calibration(0.0, NOMINAL_SPEED_PER_MPS)
    f1 = inv.entry("f1")
    assert f1.name == "SK-3C4D" and f1.address == ""
    assert f1.calibration == Calibration(12.5, 131.0)
    assert isinstance(f1.calibration.speed_per_mps, float)
    f2 = inv.entry("f2")
    assert f2.address == "C4:7E:11:22:33:44" and f2.name == ""
    assert f2.label == "C4:7E:11:22:33:44"
    assert tcp_endpoint(inv.adapter) == ("127.0.0.1", 50004)


def test_adapter_defaults_to_ble(tmp_path: Path) -> None:
    inv = load(write(tmp_path, "robots:\n  a: SK-1\n"))
    assert inv.adapter == "ble"
    assert tcp_endpoint(inv.adapter) is None


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("robots:\n  a: SK-1\nrobot:\n  b: SK-2\n", "unknown key 'robot'"),
        ("robots:\n  a:\n    name: SK-1\n    heading: 3\n", "robot a: unknown key 'heading'"),
        ("robots:\n  a: SK-1\n  b: SK-2\n  a: SK-3\n", "'a' given twice (line 4)"),
        ("robots:\n  a: SK-1\n  b: SK-1\n", "SK-1 is listed as both a and b"),
        ("robots:\n  a: SK-1a\n  b:\n    name: sk-1A\n", "listed as both a and b"),
        ("robots:\n  a:\n    address: EE:01\n  b:\n    address: EE:01\n", "both a and b"),
        (
            "robots:\n  a:\n    name: SK-1\n    address: EE:01\n",
            "robot a: give exactly one of name or address",
        ),
        (
            "robots:\n  a:\n    heading_offset_deg: 3\n",
            "robot a: give exactly one of name or address",
        ),
        ("robots:\n  a: {}\n", "give exactly one of name or address"),
        (
            "robots:\n  a:\n    name: SK-1\n    heading_offset_deg: north\n",
            "robot a: heading_offset_deg must be a number, got 'north'",
        ),
        (
            "robots:\n  a:\n    name: SK-1\n    speed_per_mps: true\n",
            "speed_per_mps must be a number, got True",
        ),
        (
            "robots:\n  a:\n    name: SK-1\n    speed_per_mps: 0.5\n",
            "robot a: speed_per_mps must be in 1..2550",
        ),
        (
            "robots:\n  a:\n    name: SK-1\n    heading_offset_deg: .nan\n",
            "heading_offset_deg must be finite",
        ),
        ("adapter: usb\nrobots:\n  a: SK-1\n", "adapter must be ble or tcp://HOST:PORT, got 'usb'"),
        ("adapter: tcp://localhost\nrobots:\n  a: SK-1\n", "got 'tcp://localhost'"),
        ("adapter: tcp://h:0\nrobots:\n  a: SK-1\n", "adapter must be ble or tcp://HOST:PORT"),
        ("adapter: tcp://h:70000\nrobots:\n  a: SK-1\n", "adapter must be ble"),
        ("adapter: tcp://:80\nrobots:\n  a: SK-1\n", "adapter must be ble"),
        ("adapter: 7\nrobots:\n  a: SK-1\n", "adapter must be ble or tcp://HOST:PORT"),
        ("robots:\n  a: [unclosed\n", "not valid YAML (line 3)"),
        ("robots: {a: SK-1\n", "not valid YAML"),
        ("- a\n- b\n", "expected a mapping with 'robots'"),
        ("", "expected a mapping with 'robots'"),
        ("adapter: ble\n", "'robots' must map robot ids to Spheros"),
        ("robots: {}\n", "'robots' must map robot ids to Spheros"),
        ("robots:\n  bad id: SK-1\n", "robot id 'bad id' must match"),
        ("robots:\n  a: 12\n", "robot a: expected a Sphero name or a mapping"),
        ("robots:\n  a:\n    name: 12\n", "robot a: name and address must be text"),
    ],
)
def test_every_mistake_is_one_line_naming_it(tmp_path: Path, text: str, problem: str) -> None:
    message = load_error(write(tmp_path, text))
    assert problem in message, message


def test_an_adapter_mistake_names_a_file_called_inventory(tmp_path: Path) -> None:
    message = load_error(write(tmp_path, "adapter: usb\nrobots:\n  a: SK-1\n", "inventory"))
    assert f"{tmp_path / 'inventory'}: adapter must be ble" in message


def test_a_missing_file_is_one_line(tmp_path: Path) -> None:
    message = load_error(tmp_path / "nowhere.yaml")
    assert "cannot read" in message and "No such file" in message


def test_a_binary_file_is_one_line(tmp_path: Path) -> None:
    p = tmp_path / "fleet.yaml"
    p.write_bytes(b"\xff\xfe\x00robots")
    assert "not a text file" in load_error(p)


def test_parse_checks_contents_without_a_file() -> None:
    inv = parse({"robots": {"a": "SK-1", "b": {"address": "EE:02", "speed_per_mps": 100}}})
    assert inv.entry("b").calibration.speed_per_mps == 100.0
    with pytest.raises(ConfigError, match="unknown key 'x'"):
        parse({"robots": {"a": "SK-1"}, "x": 1})


# ---- the inventory object ----


def test_require_names_the_missing_robot(tmp_path: Path) -> None:
    inv = load(write(tmp_path, VALID))
    inv.require(["leader", "f2"])  # all there: no error
    with pytest.raises(ConfigError) as info:
        inv.require(("leader", "f7", "f8"), where="formation line")
    message = str(info.value)
    assert message == "formation line: no robot 'f7' for this run (it lists leader, f1, f2)"
    with pytest.raises(ConfigError, match="no robot 'f9'"):
        inv.entry("f9")


def test_with_calibration_replaces_one_robot(tmp_path: Path) -> None:
    inv = load(write(tmp_path, VALID))
    cal = Calibration(-20.0, 140.0)
    new = inv.with_calibration("f2", cal)
    assert new.entry("f2").calibration == cal
    assert new.entry("f1") == inv.entry("f1")
    assert inv.entry("f2").calibration == Calibration()  # the original is unchanged
    with pytest.raises(ConfigError, match="no robot 'zz'"):
        inv.with_calibration("zz", cal)


@pytest.mark.parametrize("name", ["fleet.yaml", "fleet.json"])
def test_save_and_load_round_trip(tmp_path: Path, name: str) -> None:
    inv = Inventory(
        (
            RobotEntry("leader", name="SK-1A2B"),
            RobotEntry("f1", name="SK-3C4D", calibration=Calibration(12.5, 131.25)),
            RobotEntry("f2", address="EE:00:00:00:00:01", calibration=Calibration(-7.125, 99.0)),
        ),
        adapter="tcp://[::1]:50004",
    )
    path = tmp_path / name
    inv.save(path)
    assert load(path) == inv
    assert sorted(p.name for p in tmp_path.iterdir()) == [name]  # no temporary file left
    text = path.read_text()
    assert text.lstrip().startswith("{") == name.endswith(".json")
    assert tcp_endpoint(inv.adapter) == ("::1", 50004)


def test_save_leaves_out_a_default_calibration(tmp_path: Path) -> None:
    inv = Inventory((RobotEntry("a", name="SK-1"),))
    assert inv.to_dict() == {"adapter": "ble", "robots": {"a": {"name": "SK-1"}}}


# ---- velocity <-> roll ----

NOMINAL = Calibration(0.0, 127.5)


def test_velocity_along_x_is_heading_zero() -> None:
    assert velocity_to_roll(0.12, 0.0, NOMINAL, 1.0) == (round(0.12 * 127.5), 0)
    assert velocity_to_roll(0.12, 0.0, NOMINAL, 1.0) == (15, 0)


def test_headings_grow_clockwise() -> None:
    assert velocity_to_roll(0.0, 0.12, NOMINAL, 1.0) == (15, 270)  # world +y: a left turn
    assert velocity_to_roll(0.0, -0.12, NOMINAL, 1.0) == (15, 90)
    assert velocity_to_roll(-0.12, 0.0, NOMINAL, 1.0) == (15, 180)


def test_the_heading_offset_rotates() -> None:
    cal = Calibration(30.0, 127.5)
    assert velocity_to_roll(0.12, 0.0, cal, 1.0) == (15, 30)
    assert velocity_to_roll(0.0, 0.12, cal, 1.0) == (15, 300)
    assert velocity_to_roll(0.1, 0.1, Calibration(-45.0, 127.5), 1.0)[1] == 270


def test_speed_units_are_gain_times_speed_rounded_and_clamped() -> None:
    assert velocity_to_roll(0.3, 0.4, Calibration(0.0, 100.0), 1.0)[0] == 50
    assert velocity_to_roll(0.3, 0.4, Calibration(0.0, 130.0), 1.0)[0] == 65
    assert velocity_to_roll(0.1, 0.0, Calibration(0.0, 131.0), 1.0)[0] == 13  # 13.1 rounds down
    assert velocity_to_roll(0.1, 0.0, Calibration(0.0, 137.0), 1.0)[0] == 14  # 13.7 rounds up
    assert velocity_to_roll(3.0, 0.0, Calibration(0.0, 100.0), 1.0) == (100, 0)  # max_speed
    assert velocity_to_roll(3.0, 0.0, Calibration(0.0, 100.0), 0.2) == (20, 0)
    assert velocity_to_roll(3.0, 0.0, Calibration(0.0, 400.0), 1.0) == (MAX_SPEED_UNITS, 0)


def test_zero_and_tiny_velocities_are_a_stop() -> None:
    assert velocity_to_roll(0.0, 0.0, NOMINAL, 1.0) == (0, 0)
    assert velocity_to_roll(0.0, -0.003, Calibration(40.0, 127.5), 1.0) == (0, 0)
    assert velocity_to_roll(0.5, 0.5, NOMINAL, 0.0) == (0, 0)


@pytest.mark.parametrize(
    ("vx", "vy"), [(math.nan, 0.0), (0.0, math.inf), (math.inf, math.nan), (-math.inf, 0.0)]
)
def test_a_non_finite_velocity_has_no_roll(vx: float, vy: float) -> None:
    # math.hypot(inf, nan) is inf: without the check, a NaN heading would reach round().
    with pytest.raises(ValueError, match="not finite"):
        velocity_to_roll(vx, vy, NOMINAL, 0.5)


def test_a_huge_velocity_is_clamped_in_its_direction() -> None:
    assert velocity_to_roll(1.7e308, -1.7e308, NOMINAL, 0.5) == (round(0.5 * 127.5), 45)


def test_roll_to_velocity_of_known_rolls() -> None:
    assert roll_to_velocity(0, 123, NOMINAL) == (0.0, 0.0)
    vx, vy = roll_to_velocity(60, 90, NOMINAL)
    assert (vx, vy) == pytest.approx((0.0, -60 / 127.5))
    vx, vy = roll_to_velocity(51, 0, Calibration(30.0, 102.0))
    assert (vx, vy) == pytest.approx((0.5 * math.cos(math.radians(30)), 0.25))


calibrations = st.builds(
    Calibration,
    st.floats(-720.0, 720.0, allow_nan=False),
    st.floats(20.0, 400.0, allow_nan=False),
)


@given(
    cal=calibrations,
    speed=st.floats(0.0, 2.0, allow_nan=False),
    angle=st.floats(-math.pi, math.pi, allow_nan=False),
)
@settings(max_examples=200, deadline=None)
def test_roll_to_velocity_inverts_velocity_to_roll(
    cal: Calibration, speed: float, angle: float
) -> None:
    speed = min(speed, (MAX_SPEED_UNITS - 0.5) / cal.speed_per_mps)  # below the 255 clamp
    vx, vy = speed * math.cos(angle), speed * math.sin(angle)
    units, heading = velocity_to_roll(vx, vy, cal, 10.0)
    assert 0 <= units <= MAX_SPEED_UNITS and 0 <= heading < 360
    if units == 0:
        assert speed * cal.speed_per_mps <= 0.5 + 1e-9
        return
    bx, by = roll_to_velocity(units, heading, cal)
    # Quantisation: half a speed unit, and half a degree of heading at this speed.
    bound = 0.5 / cal.speed_per_mps + speed * math.radians(0.5) + 1e-9
    assert math.hypot(bx - vx, by - vy) <= bound


@given(cal=calibrations, units=st.integers(1, MAX_SPEED_UNITS), heading=st.integers(0, 359))
@settings(max_examples=200, deadline=None)
def test_velocity_to_roll_inverts_roll_to_velocity_exactly(
    cal: Calibration, units: int, heading: int
) -> None:
    vx, vy = roll_to_velocity(units, heading, cal)
    assert velocity_to_roll(vx, vy, cal, math.inf) == (units, heading)


@given(st.floats(0.0, 255.0))
def test_dithered_units_average_to_the_wanted_speed(exact: float) -> None:
    residual, total, n = 0.0, 0, 200
    for _ in range(n):
        units, residual = dither(exact, residual)
        assert abs(units - exact) < 1.0 and -0.5 <= residual <= 0.5
        total += units
    assert abs(total / n - exact) <= 0.5 / n + 1e-9


def test_dither_of_no_motion_is_a_stop_and_forgets_its_residual() -> None:
    assert dither(0.0, 0.4) == (0, 0.0)
    assert dither(15.3, 0.0)[0] == 15
    units = [u for u, _ in _run_dither(15.3, 10)]
    assert units.count(16) == 3 and units.count(15) == 7


def _run_dither(exact: float, n: int) -> list[tuple[int, float]]:
    out, residual = [], 0.0
    for _ in range(n):
        units, residual = dither(exact, residual)
        out.append((units, residual))
    return out
