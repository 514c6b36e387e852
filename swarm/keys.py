"""Zenoh key-expression builders: the one place where the key layout of DESIGN.md lives.

All keys of one fleet live under ``swarm/<fleet>/``; training under ``swarm/<fleet>/train/<run>/``.
"""

from __future__ import annotations

from dataclasses import dataclass

from swarm.messages import ID_PATTERN


def _check(part: str, what: str) -> str:
    if not ID_PATTERN.match(part):
        raise ValueError(f"{what} must match {ID_PATTERN.pattern}, got {part!r}")
    return part


@dataclass(frozen=True)
class Keys:
    """Key expressions of one fleet."""

    fleet: str = "default"

    def __post_init__(self) -> None:
        _check(self.fleet, "fleet")

    @property
    def root(self) -> str:
        """Prefix of every key of the fleet."""
        return f"swarm/{self.fleet}"

    def truth(self, robot: str = "*") -> str:
        """Ground truth of one robot (simulator; metrics and truth-mode tracking only)."""
        return f"{self.root}/truth/{self._part(robot, 'robot')}"

    def pose(self, robot: str = "*") -> str:
        """The tracker's estimate of one robot's own pose."""
        return f"{self.root}/pose/{self._part(robot, 'robot')}"

    def sense(self, robot: str = "*") -> str:
        """One robot's local measurements."""
        return f"{self.root}/sense/{self._part(robot, 'robot')}"

    def cmd(self, robot: str = "*") -> str:
        """Velocity command of one robot."""
        return f"{self.root}/cmd/{self._part(robot, 'robot')}"

    def led(self, robot: str = "*") -> str:
        """LED colour of one robot."""
        return f"{self.root}/led/{self._part(robot, 'robot')}"

    def hw_cmd(self, robot: str = "*") -> str:
        """The velocity an emulated robot's firmware is executing (emulator -> simulator)."""
        return f"{self.root}/hw/cmd/{self._part(robot, 'robot')}"

    def hw_led(self, robot: str = "*") -> str:
        """The LED colour an emulated robot shows (emulator -> simulator)."""
        return f"{self.root}/hw/led/{self._part(robot, 'robot')}"

    def stop(self) -> str:
        """Fleet-wide emergency stop (``swarm stop``): every bridge stops every robot."""
        return f"{self.root}/stop"

    def camera(self, cam: str = "*") -> str:
        """Frames of one camera."""
        return f"{self.root}/camera/{self._part(cam, 'camera')}"

    def alive(self, role: str = "*", ident: str = "*") -> str:
        """Liveliness token of one process."""
        return f"{self.root}/alive/{self._part(role, 'role')}/{self._part(ident, 'id')}"

    def status(self, role: str = "*", ident: str = "*") -> str:
        """Health and counters of one process."""
        return f"{self.root}/status/{self._part(role, 'role')}/{self._part(ident, 'id')}"

    def log(self, role: str = "*", ident: str = "*") -> str:
        """Log lines of one process."""
        return f"{self.root}/log/{self._part(role, 'role')}/{self._part(ident, 'id')}"

    def experience(self, run: str, actor: str = "*") -> str:
        """Experience batches of one actor of a training run."""
        return f"{self.root}/train/{_check(run, 'run')}/experience/{self._part(actor, 'actor')}"

    def params(self, run: str) -> str:
        """The newest network parameters of a training run (latest value)."""
        return f"{self.root}/train/{_check(run, 'run')}/params"

    def all(self) -> str:
        """Every key of the fleet."""
        return f"{self.root}/**"

    @staticmethod
    def _part(part: str, what: str) -> str:
        return part if part in ("*", "**") else _check(part, what)


def last_part(key: str) -> str:
    """The last chunk of a key expression (the robot id of ``.../cmd/<robot>``)."""
    return key.rsplit("/", 1)[-1]


def process_of(key: str) -> str:
    """``"<role>/<id>"`` of an ``alive`` or ``status`` key."""
    parts = key.split("/")
    return f"{parts[-2]}/{parts[-1]}"
