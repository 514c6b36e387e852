"""The robot and its control loop, as every side sees it: one spec, read everywhere.

The simulator's robots, the follower's controller and policies, the training environment, the
safety shield and the classical baseline all read one :class:`RobotSpec`. A trained model's card
records the spec it was trained with (``"robot"``), and a follower whose spec differs from its
model's refuses to start (:func:`check_model_spec`): a policy trained at 20 Hz and 0.12 m/s does
not silently run at 10 Hz.

Units: metres, seconds, world frame. Importing this module starts nothing.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm.config import ConfigError, opt
from swarm.geometry import N_ACTIONS

SPHERO_RADIUS_M = 0.0365
"""Radius of a Sphero SPRK+ [m]."""


class SpecError(ConfigError):
    """A robot spec is invalid, or differs from the one a model was trained with."""


@dataclass(frozen=True)
class RobotSpec:
    """A robot and its control loop (Sphero SPRK+ defaults; options ``--robot-*``)."""

    radius: float = opt(SPHERO_RADIUS_M, "robot radius [m] (Sphero SPRK+: 0.0365)")
    speed: float = opt(0.12, "a follower's speed: every action's velocity magnitude [m/s]")
    headings: int = opt(
        N_ACTIONS, "number of action headings j*2pi/headings [-] (8: the only one supported)"
    )
    velocity_tau: float = opt(0.15, "time constant of the robot's first-order velocity loop [s]")
    accel_limit: float = opt(1.5, "acceleration limit of the robot's velocity loop [m/s^2]")
    control_hz: float = opt(20.0, "rate of the control loops (leader and followers) [Hz]")
    safety_distance: float = opt(
        0.1, "centre-to-centre distance below which a heading is unsafe [m]"
    )

    def __post_init__(self) -> None:
        for name in ("radius", "speed", "velocity_tau", "accel_limit", "control_hz"):
            value = getattr(self, name)
            if isinstance(value, bool) or not (math.isfinite(value) and value > 0):
                raise SpecError(f"--robot-{_kebab(name)} must be a positive number, got {value}")
        if not (math.isfinite(self.safety_distance) and self.safety_distance > 0):
            raise SpecError(
                f"--robot-safety-distance must be a positive number, got {self.safety_distance}"
            )
        if self.headings != N_ACTIONS:
            raise SpecError(
                f"--robot-headings must be {N_ACTIONS} (the networks, the shield and the D8 "
                f"augmentation assume pi/4 steps), got {self.headings}"
            )

    @property
    def dt(self) -> float:
        """The control period [s]: an action is held this long."""
        return 1.0 / self.control_hz

    def card(self) -> dict[str, Any]:
        """The spec as a model card's ``robot`` entry (plain JSON values)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_card(cls, entry: Any) -> RobotSpec:
        """Inverse of :meth:`card`; ``None`` (an older card without it) gives the defaults.

        Raises:
            SpecError: not a mapping, an unknown key, or a value of the wrong type.
        """
        if entry is None:
            return cls()
        if not isinstance(entry, Mapping):
            raise SpecError(f"'robot' must be a mapping, got {entry!r}")
        names = {f.name: f for f in dataclasses.fields(cls)}
        values: dict[str, Any] = {}
        for key, raw in entry.items():
            if key not in names:
                raise SpecError(f"'robot' has an unknown entry {key!r}")
            number = isinstance(raw, int | float) and not isinstance(raw, bool)
            if not number or (key == "headings" and not isinstance(raw, int)):
                raise SpecError(f"'robot.{key}' must be a number, got {raw!r}")
            values[key] = int(raw) if key == "headings" else float(raw)
        return cls(**values)


def safe_distances(
    radii: ArrayLike, static: ArrayLike, safety_distance: float, robot_radius: float
) -> NDArray[np.float64]:
    """Per sensed body, the centre distance below which it is too close, shape of ``radii`` [m].

    A robot (``static`` False): ``safety_distance`` centre to centre; a static cylinder of
    radius r: ``r + robot_radius + margin`` with ``margin = max(safety_distance - 2 *
    robot_radius, 0)``, the same surface gap as between two robots. The followers' baseline and
    shield and the leader's safety filter all use this rule.
    """
    margin = max(safety_distance - 2.0 * robot_radius, 0.0)
    cylinder = np.asarray(radii, dtype=np.float64) + robot_radius + margin
    return np.where(np.asarray(static, dtype=bool), cylinder, safety_distance)


def safe_distance(
    radius: float, static: bool, safety_distance: float, robot_radius: float
) -> float:
    """:func:`safe_distances` of one body in plain floats (the same operations, so the same
    number) [m]: for code that runs every tick."""
    if static:
        return radius + robot_radius + max(safety_distance - 2.0 * robot_radius, 0.0)
    return safety_distance


def spec_differences(run: RobotSpec, trained: RobotSpec) -> list[str]:
    """One ``--robot-x RUN differs from the model's TRAINED`` phrase per differing field.

    Floats compare with a relative tolerance of 1e-9 (a JSON round trip keeps them exact).
    """
    out = []
    for f in dataclasses.fields(run):
        a, b = getattr(run, f.name), getattr(trained, f.name)
        if not math.isclose(a, b, rel_tol=1e-9, abs_tol=0.0):
            out.append(f"--robot-{_kebab(f.name)} {a:g} differs from the model's {b:g}")
    return out


def check_model_spec(run: RobotSpec, card: Mapping[str, Any], source: str) -> None:
    """Refuse a model whose card's robot spec is not ``run``.

    Raises:
        SpecError: one line naming the first differing option, both values and ``source``.
    """
    trained = RobotSpec.from_card(card.get("robot"))
    diffs = spec_differences(run, trained)
    if diffs:
        more = f" (and {len(diffs) - 1} more)" if len(diffs) > 1 else ""
        raise SpecError(f"{diffs[0]}{more}: {source} was trained for another robot or rate")


def _kebab(name: str) -> str:
    return name.replace("_", "-")
