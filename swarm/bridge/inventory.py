"""The fleet's inventory: which Sphero is which robot id, and each one's calibration.

A YAML (or JSON) file::

    adapter: ble                      # or tcp://HOST:PORT (spherov2's TCP adapter protocol)
    robots:
      leader: SK-1A2B                 # shorthand: the Sphero's Bluetooth name
      f1:
        name: SK-3C4D
        heading_offset_deg: 12.5      # written by swarm calibrate bridge
        speed_per_mps: 131.0
      f2:
        address: C4:7E:11:22:33:44    # or the Bluetooth address instead of the name

Every mistake is one line naming it: an unknown key, a robot id given twice, two ids on one
Sphero, a bad number, and (:meth:`Inventory.require`) a robot the run needs but the file lacks.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import yaml

from swarm.bridge.config import host_port
from swarm.config import ConfigError
from swarm.messages import ID_PATTERN

NOMINAL_SPEED_PER_MPS = 127.5
"""Sphero speed units per m/s before calibration: 255 units at about 2 m/s, a SPRK+'s top speed.
An estimate; ``swarm calibrate bridge`` measures each robot's own."""

MAX_SPEED_UNITS = 255
"""Largest speed of a roll command."""


@dataclass(frozen=True)
class Calibration:
    """How one robot's own frame and speed scale map to the world frame."""

    heading_offset_deg: float = 0.0
    """World direction of the robot's heading 0 [deg, counter-clockwise from the world's +x].
    A Sphero's headings grow clockwise from wherever it was aimed."""
    speed_per_mps: float = NOMINAL_SPEED_PER_MPS
    """Roll speed units per m/s of ground speed [1/(m/s)]."""

    def __post_init__(self) -> None:
        if not math.isfinite(self.heading_offset_deg):
            raise ConfigError(f"heading_offset_deg must be finite, got {self.heading_offset_deg}")
        if not (math.isfinite(self.speed_per_mps) and 1.0 <= self.speed_per_mps <= 2550.0):
            raise ConfigError(f"speed_per_mps must be in 1..2550, got {self.speed_per_mps}")


@dataclass(frozen=True)
class RobotEntry:
    """One robot of the inventory."""

    id: str
    name: str = ""
    """Bluetooth name (``SK-1A2B``); found by a scan."""
    address: str = ""
    """Bluetooth address (or the emulator's address); used as is, no scan."""
    calibration: Calibration = field(default_factory=Calibration)

    @property
    def label(self) -> str:
        """How messages name this Sphero."""
        return self.name or self.address


ADAPTERS = ("ble", "tcp://HOST:PORT")


@dataclass(frozen=True)
class Inventory:
    """The whole fleet."""

    robots: tuple[RobotEntry, ...]
    adapter: str = "ble"
    """``ble`` (bleak, this machine's Bluetooth) or ``tcp://HOST:PORT`` (spherov2's TCP
    adapter protocol: an emulated Sphero, or spherov2's BLE proxy on another machine)."""

    def __post_init__(self) -> None:
        tcp_endpoint(self.adapter)  # validates

    @property
    def ids(self) -> tuple[str, ...]:
        """Robot ids in file order."""
        return tuple(r.id for r in self.robots)

    def entry(self, robot: str) -> RobotEntry:
        """The entry of ``robot``; ConfigError if there is none."""
        for r in self.robots:
            if r.id == robot:
                return r
        raise ConfigError(f"inventory: no robot {robot!r} (it has {', '.join(self.ids)})")

    def require(self, robots: tuple[str, ...] | list[str], where: str = "inventory") -> None:
        """ConfigError naming the first of ``robots`` that the inventory lacks."""
        missing = [r for r in robots if r not in self.ids]
        if missing:
            raise ConfigError(
                f"{where}: no robot {missing[0]!r} for this run (it lists {', '.join(self.ids)})"
            )

    def with_calibration(self, robot: str, cal: Calibration) -> Inventory:
        """A copy with ``robot``'s calibration replaced."""
        self.entry(robot)
        return replace(
            self,
            robots=tuple(replace(r, calibration=cal) if r.id == robot else r for r in self.robots),
        )

    def to_dict(self) -> dict[str, Any]:
        """The file's contents (what :func:`load` reads back)."""
        robots: dict[str, Any] = {}
        for r in self.robots:
            item: dict[str, Any] = {"name": r.name} if r.name else {"address": r.address}
            if r.calibration != Calibration():
                item["heading_offset_deg"] = round(r.calibration.heading_offset_deg, 3)
                item["speed_per_mps"] = round(r.calibration.speed_per_mps, 3)
            robots[r.id] = item
        return {"adapter": self.adapter, "robots": robots}

    def save(self, path: str | Path) -> None:
        """Write as YAML (JSON for a ``.json`` path)."""
        p = Path(path)
        data = self.to_dict()
        text = (
            json.dumps(data, indent=2) + "\n"
            if p.suffix == ".json"
            else yaml.safe_dump(data, sort_keys=False)
        )
        tmp = p.with_name(p.name + ".tmp")
        tmp.write_text(text)
        tmp.replace(p)


def tcp_endpoint(adapter: str) -> tuple[str, int] | None:
    """(host, port) of a ``tcp://HOST:PORT`` adapter; None for ``ble``; ConfigError otherwise."""
    if adapter == "ble":
        return None
    where = host_port(adapter.removeprefix("tcp://")) if adapter.startswith("tcp://") else None
    if where is not None:
        return where
    raise ConfigError(f"inventory: adapter must be ble or tcp://HOST:PORT, got {adapter!r}")


class _UniqueKeys(yaml.SafeLoader):
    """A YAML loader that refuses a key given twice in one mapping (PyYAML keeps the last)."""


def _unique_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode) -> dict[Any, Any]:
    seen: set[Any] = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node)
        if key in seen:
            raise ConfigError(
                f"robot or key {key!r} given twice (line {key_node.start_mark.line + 1})"
            )
        seen.add(key)
    return loader.construct_mapping(node)


_UniqueKeys.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _unique_mapping)


def load(path: str | Path) -> Inventory:
    """Read and check an inventory file; ConfigError (one line) on any mistake."""
    p = Path(path)
    where = f"inventory {p}"
    try:
        text = p.read_text()
    except OSError as exc:
        raise ConfigError(f"{where}: cannot read: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{where}: not a text file") from None
    try:
        data = yaml.load(text, Loader=_UniqueKeys)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f" (line {mark.line + 1})" if mark is not None else ""
        raise ConfigError(f"{where}: not valid YAML{line}") from None
    return parse(data, where)


_ROBOT_KEYS = {"name", "address", "heading_offset_deg", "speed_per_mps"}


def parse(data: Any, where: str = "inventory") -> Inventory:
    """An :class:`Inventory` from a file's parsed contents; ConfigError on any mistake."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping with 'robots'")
    unknown = set(data) - {"adapter", "robots"}
    if unknown:
        raise ConfigError(f"{where}: unknown key {sorted(map(str, unknown))[0]!r}")
    robots = data.get("robots")
    if not isinstance(robots, dict) or not robots:
        raise ConfigError(f"{where}: 'robots' must map robot ids to Spheros")
    adapter = data.get("adapter", "ble")
    if not isinstance(adapter, str):
        raise ConfigError(f"{where}: adapter must be ble or tcp://HOST:PORT")
    entries: list[RobotEntry] = []
    owners: dict[str, str] = {}
    for rid, raw in robots.items():
        if not isinstance(rid, str) or not ID_PATTERN.match(rid):
            raise ConfigError(f"{where}: robot id {rid!r} must match {ID_PATTERN.pattern}")
        entry = _robot(rid, raw, f"{where}: robot {rid}")
        label = entry.label.lower()
        if label in owners:
            raise ConfigError(f"{where}: {entry.label} is listed as both {owners[label]} and {rid}")
        owners[label] = rid
        entries.append(entry)
    try:
        return Inventory(tuple(entries), adapter)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {str(exc).removeprefix('inventory: ')}") from None


def _robot(rid: str, raw: Any, where: str) -> RobotEntry:
    if isinstance(raw, str):
        raw = {"name": raw}
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: expected a Sphero name or a mapping")
    unknown = set(raw) - _ROBOT_KEYS
    if unknown:
        raise ConfigError(f"{where}: unknown key {sorted(map(str, unknown))[0]!r}")
    name, address = raw.get("name", ""), raw.get("address", "")
    if not isinstance(name, str) or not isinstance(address, str):
        raise ConfigError(f"{where}: name and address must be text")
    if bool(name) == bool(address):
        raise ConfigError(f"{where}: give exactly one of name or address")
    cal: dict[str, float] = {}
    for key in ("heading_offset_deg", "speed_per_mps"):
        if key in raw:
            value = raw[key]
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ConfigError(f"{where}: {key} must be a number, got {value!r}")
            cal[key] = float(value)
    try:
        calibration = Calibration(**cal)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    return RobotEntry(rid, name, address, calibration)


def velocity_to_roll(
    vx: float, vy: float, cal: Calibration, max_speed_mps: float
) -> tuple[int, int]:
    """The roll (speed units 0..255, heading 0..359 deg) that drives at (vx, vy) [m/s, world].

    The speed is clamped to ``max_speed_mps`` [m/s]; a speed that rounds to 0 units is 0 (a
    stop), with heading 0 (the caller keeps its last heading for a stop).
    """
    exact, heading = exact_roll(vx, vy, cal, max_speed_mps)
    units = min(MAX_SPEED_UNITS, round(exact))
    return (units, heading) if units > 0 else (0, 0)


def exact_roll(vx: float, vy: float, cal: Calibration, max_speed_mps: float) -> tuple[float, int]:
    """:func:`velocity_to_roll` before the speed is rounded: (speed [units, not rounded],
    heading [deg]); (0.0, 0) for no motion. Raises ValueError for a non-finite velocity."""
    if not (math.isfinite(vx) and math.isfinite(vy)):
        raise ValueError(f"velocity ({vx}, {vy}) is not finite")
    v = min(math.hypot(vx, vy), max_speed_mps)
    exact = min(float(MAX_SPEED_UNITS), v * cal.speed_per_mps)
    if exact <= 0.0:
        return 0.0, 0
    world = math.degrees(math.atan2(vy, vx))
    return exact, round(cal.heading_offset_deg - world) % 360


def dither(exact: float, residual: float) -> tuple[int, float]:
    """Whole speed units for a wanted ``exact`` speed [units], carrying the rounding error.

    A roll's speed is a whole number of units (about 8 mm/s each): rounding alone makes a robot
    up to half a unit too slow or too fast for as long as the command holds. Carrying the
    remainder (``residual``, from the previous roll; start with 0) from roll to roll makes the
    average speed the wanted one, the robot's own velocity loop smoothing the steps
    (first-order sigma-delta). Returns (units 0..255, the new residual).
    """
    if exact <= 0.0:
        return 0, 0.0
    units = min(MAX_SPEED_UNITS, max(0, math.floor(exact + residual + 0.5)))
    return units, min(0.5, max(-0.5, residual + exact - units))


def roll_to_velocity(units: int, heading: int, cal: Calibration) -> tuple[float, float]:
    """The ground velocity (vx, vy) [m/s, world frame] of a roll, for a robot whose true
    calibration is ``cal`` (the inverse of :func:`velocity_to_roll`)."""
    v = units / cal.speed_per_mps
    a = math.radians(cal.heading_offset_deg - heading)
    return v * math.cos(a), v * math.sin(a)
