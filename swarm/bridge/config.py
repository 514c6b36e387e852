"""Configuration of the bridge and of the emulated Sphero (frozen, typed, one help line a field)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from swarm.config import MAX_COMMAND_SPEED_M_S, ConfigError, opt
from swarm.messages import ID_PATTERN

EMULATOR_PORT = 50004
"""spherov2's default TCP adapter port, which the emulator listens on by default."""


def host_port(text: str, allow_zero: bool = False) -> tuple[str, int] | None:
    """(host, port) of ``HOST:PORT`` (brackets of an IPv6 host removed); None if it is not one.
    Port 0 (any free port) only with ``allow_zero``."""
    host, sep, port = text.rpartition(":")
    if not (sep and host and port.isdigit()):
        return None
    n = int(port)
    return (host.strip("[]"), n) if (allow_zero or n > 0) and n < 65536 else None


def _positive(value: float, name: str, zero_ok: bool = False) -> None:
    ok = math.isfinite(value) and (value >= 0 if zero_ok else value > 0)
    if not ok:
        kind = "non-negative" if zero_ok else "positive"
        raise ConfigError(f"--{name} must be a {kind} number, got {value}")


def _probability(value: float, name: str) -> None:
    if not (math.isfinite(value) and 0.0 <= value <= 1.0):
        raise ConfigError(f"--{name} must be a probability in [0, 1], got {value}")


@dataclass(frozen=True)
class BridgeConfig:
    """The bridge: ``cmd/<id>`` and ``led/<id>`` in, Sphero packets out, one worker per robot."""

    id: str = opt("bridge", "process id (status/bridge/<id>, alive/bridge/<id>)")
    inventory: str = opt("", "inventory file (YAML): robot id -> Sphero name or address")
    robots: tuple[str, ...] = opt((), "ids of the robots to drive (default: every inventory robot)")
    adapter: str = opt("", "override the inventory's adapter: ble or tcp://HOST:PORT")
    cmd_timeout: float = opt(0.5, "stop a robot whose newest command is this old [s]")
    max_speed: float = opt(
        MAX_COMMAND_SPEED_M_S,
        "the robot's maximum commanded speed: a faster command is driven at it, in its "
        "direction, and counted (cmd_clamped); the roll is also clamped to 255 units [m/s]",
    )
    write_interval: float = opt(
        0.02,
        "pause after each packet written to one robot [s] (spherov2's default: 0.06; the "
        "bridge sends only the newest command, so a slower link drops stale ones)",
    )
    response_timeout: float = opt(0.25, "a command unanswered this long counts as a timeout [s]")
    op_timeout: float = opt(2.0, "deadline of one link operation (connect, write) [s]")
    scan_timeout: float = opt(5.0, "scan this long for a Sphero found by name [s]")
    stagger: float = opt(
        0.3, "start each robot's first connection this long after the previous [s]"
    )
    retry_initial: float = opt(0.5, "first wait after a failed connection [s]; doubles")
    retry_max: float = opt(8.0, "longest wait between connection attempts [s]")
    max_attempts: int = opt(0, "give a robot up after this many failed attempts in a row; 0: never")
    motion_timeout: float = opt(
        0.5,
        "arm the robot's own motion timeout: it stops by itself this long after the last "
        "roll, even if the bridge dies [s]; 0: leave the robot's setting",
    )
    battery_every: float = opt(10.0, "read each robot's battery this often [s]")
    report: str = opt("", "write the exit report (JSON) to this file")

    def __post_init__(self) -> None:
        if not ID_PATTERN.match(self.id):
            raise ConfigError(f"--id must match {ID_PATTERN.pattern}: {self.id!r}")
        for r in self.robots:
            if not ID_PATTERN.match(r):
                raise ConfigError(f"--robots: {r!r} must match {ID_PATTERN.pattern}")
        if len(set(self.robots)) != len(self.robots):
            raise ConfigError("--robots: a robot id is given twice")
        for name in ("cmd_timeout", "max_speed", "response_timeout", "op_timeout", "scan_timeout"):
            _positive(getattr(self, name), name.replace("_", "-"))
        for name in ("write_interval", "stagger", "retry_initial", "motion_timeout"):
            _positive(getattr(self, name), name.replace("_", "-"), zero_ok=True)
        _positive(self.retry_max, "retry-max")
        _positive(self.battery_every, "battery-every")
        if self.max_attempts < 0:
            raise ConfigError(f"--max-attempts must be >= 0, got {self.max_attempts}")
        if self.motion_timeout and not 0.1 <= self.motion_timeout <= 65.0:
            raise ConfigError(
                f"--motion-timeout must be 0 or in 0.1..65 s, got {self.motion_timeout}"
            )


@dataclass(frozen=True)
class EmulatorConfig:
    """Emulated Spheros: spherov2's TCP adapter protocol in, Sphero API v1 answers out, and
    each robot's motion to the simulator on ``hw/cmd/<id>``."""

    id: str = opt("emulator", "process id")
    serve: str = opt(f"127.0.0.1:{EMULATOR_PORT}", "HOST:PORT of the TCP adapter server")
    robots: tuple[str, ...] = opt((), "robot ids to emulate (names SK-<id>)")
    rate_hz: float = opt(
        50.0, "publish each robot's motion at this rate [Hz], and at once when a write changes it"
    )
    speed_per_mps: float = opt(127.5, "true speed units per m/s of every emulated robot")
    heading_spread: float = opt(
        0.0, "each robot's true heading 0 is drawn from [-spread, spread] world degrees"
    )
    gain_spread: float = opt(0.0, "each robot's true speed gain is off by up to this fraction")
    seed: int = opt(0, "seed of the true headings and gains, and of injected faults")
    battery_v: float = opt(7.9, "battery voltage each robot reports [V]")
    not_found: tuple[str, ...] = opt((), "fault: robots that no scan finds and no connect reaches")
    drop_after: float = opt(0.0, "fault: drop each link this long after it connects [s]; 0: never")
    delay: float = opt(0.0, "fault: delay every answer by this much [s]")
    corrupt: float = opt(0.0, "fault: probability that an answer has one byte flipped")
    bad_checksum: float = opt(0.0, "fault: probability that an answer's checksum is wrong")
    connect_fail: float = opt(0.0, "fault: probability that a connection attempt is refused")

    def __post_init__(self) -> None:
        if not ID_PATTERN.match(self.id):
            raise ConfigError(f"--id must match {ID_PATTERN.pattern}: {self.id!r}")
        if host_port(self.serve, allow_zero=True) is None:
            raise ConfigError(f"--serve must be HOST:PORT, got {self.serve!r}")
        for r in (*self.robots, *self.not_found):
            if not ID_PATTERN.match(r):
                raise ConfigError(f"--robots: {r!r} must match {ID_PATTERN.pattern}")
        unknown = set(self.not_found) - set(self.robots)
        if unknown:
            raise ConfigError(f"--not-found: {sorted(unknown)[0]!r} is not an emulated robot")
        _positive(self.rate_hz, "rate-hz")
        _positive(self.speed_per_mps, "speed-per-mps")
        _positive(self.battery_v, "battery-v")
        for name in ("heading_spread", "gain_spread", "drop_after", "delay"):
            _positive(getattr(self, name), name.replace("_", "-"), zero_ok=True)
        if self.gain_spread >= 0.9:
            raise ConfigError(f"--gain-spread must be below 0.9, got {self.gain_spread}")
        for name in ("corrupt", "bad_checksum", "connect_fail"):
            _probability(getattr(self, name), name.replace("_", "-"))

    @property
    def host_port(self) -> tuple[str, int]:
        """(host, port) to listen on."""
        where = host_port(self.serve, allow_zero=True)
        assert where is not None  # checked in __post_init__
        return where


def emulated_name(robot: str) -> str:
    """The Bluetooth name of emulated robot ``robot`` (a SPRK+ name starts with ``SK-``)."""
    return f"SK-{robot}"
