"""Formations: where each follower should be, relative to the robot it follows.

A :class:`Formation` gives every follower one offset (dx, dy) [m, world frame: x right, y up]
from its *reference* robot: the leader, or another follower (a chain). The offsets do not rotate
with the leader's heading: a follower's target point is simply the reference's position plus the
offset, as in the design (target = leader + offset).

Formations come from :func:`builtin` (a named shape scaled by a spacing), from a JSON/YAML file
(:func:`load`), or from either by name (:func:`resolve`). :func:`targets` computes the target
points from robot positions.

A formation's *slots* are its (reference, offset) entries; which follower takes which slot is
its ``ids`` order. :func:`assign_slots` gives the slots to the followers by their start
positions, so that the sum of squared distances from each start to its slot's target is the
smallest (the assignment of CAPT, Turpin, Michael and Kumar 2014: with it, straight paths to
the targets at one speed keep robots apart; without it, in a dense grid, followers that settle
first wall in those whose slots lie behind them). :func:`with_slots` applies an assignment.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from swarm.config import ConfigError, load_file

BUILTIN = ("triangle", "line", "column", "wedge", "grid")
"""Names accepted by :func:`builtin`."""

_FILE_KEYS = ("offsets", "follow", "ids", "leader")
_FORBIDDEN_ID_CHARS = "/*?#$ "


def default_ids(n: int) -> tuple[str, ...]:
    """The default follower ids ``f1`` .. ``fn``."""
    return tuple(f"f{i + 1}" for i in range(n))


def _check_id(robot_id: object, what: str) -> None:
    if not isinstance(robot_id, str) or not robot_id:
        raise ConfigError(f"{what} must be a non-empty string, got {robot_id!r}")
    bad = [c for c in _FORBIDDEN_ID_CHARS if c in robot_id]
    if bad:
        raise ConfigError(f"{what} {robot_id!r} must not contain {''.join(bad)!r}")


@dataclass(frozen=True)
class Formation:
    """Offsets of the followers from their reference robots.

    Sequences given at construction are normalised to tuples (offsets to pairs of floats), so
    a formation can be built from parsed JSON directly.
    """

    offsets: tuple[tuple[float, float], ...]
    """Per follower: (dx, dy) [m, world frame] from its reference robot to its target point."""
    follow: tuple[str, ...]
    """Per follower: the id of its reference robot, the leader or another follower."""
    ids: tuple[str, ...] = ()
    """Follower ids, in the order of ``offsets``; empty means ``f1`` .. ``fN``."""
    leader: str = "leader"
    """Id of the leader, the root of every follow chain."""

    def __post_init__(self) -> None:
        try:
            offsets = tuple((float(dx), float(dy)) for dx, dy in self.offsets)
        except (TypeError, ValueError):
            raise ConfigError(
                f"formation offsets must be pairs of numbers [dx, dy], got {self.offsets!r}"
            ) from None
        n = len(offsets)
        ids = tuple(self.ids) if len(self.ids) else default_ids(n)
        follow = tuple(self.follow)
        object.__setattr__(self, "offsets", offsets)
        object.__setattr__(self, "follow", follow)
        object.__setattr__(self, "ids", ids)
        self._validate()

    def _validate(self) -> None:
        n = len(self.offsets)
        if n == 0:
            raise ConfigError("a formation needs at least one follower offset")
        if len(self.follow) != n or len(self.ids) != n:
            raise ConfigError(
                f"formation lengths differ: {n} offsets, {len(self.follow)} follow entries, "
                f"{len(self.ids)} ids"
            )
        _check_id(self.leader, "leader id")
        for fid in self.ids:
            _check_id(fid, "follower id")
        duplicates = sorted({fid for fid in self.ids if self.ids.count(fid) > 1})
        if duplicates:
            raise ConfigError(f"formation has duplicate follower ids: {', '.join(duplicates)}")
        if self.leader in self.ids:
            raise ConfigError(f"follower ids must not include the leader id {self.leader!r}")
        for fid, (dx, dy) in zip(self.ids, self.offsets, strict=True):
            if not (math.isfinite(dx) and math.isfinite(dy)):
                raise ConfigError(f"offset of {fid} must be finite, got ({dx}, {dy})")
        known = {self.leader, *self.ids}
        for fid, ref in zip(self.ids, self.follow, strict=True):
            if ref == fid:
                raise ConfigError(f"follower {fid} must not follow itself")
            if ref not in known:
                raise ConfigError(
                    f"follower {fid} follows unknown robot {ref!r}: expected the leader "
                    f"{self.leader!r} or one of {', '.join(self.ids)}"
                )
        reference = dict(zip(self.ids, self.follow, strict=True))
        for start in self.ids:
            chain = [start]
            while (ref := reference[chain[-1]]) != self.leader:
                if ref in chain:
                    loop = [*chain[chain.index(ref) :], ref]
                    raise ConfigError(f"follow chain has a cycle: {' -> '.join(loop)}")
                chain.append(ref)

    @property
    def n(self) -> int:
        """Number of followers."""
        return len(self.offsets)

    def slot(self, robot_id: str) -> tuple[str, tuple[float, float]]:
        """(reference id, offset [m, world frame]) of follower ``robot_id``."""
        try:
            i = self.ids.index(robot_id)
        except ValueError:
            raise ConfigError(
                f"{robot_id!r} is not a follower of this formation ({', '.join(self.ids)})"
            ) from None
        return self.follow[i], self.offsets[i]


# --------------------------------------------------------------------------------------------
# Built-in shapes (unit spacing; builtin() scales them)
# --------------------------------------------------------------------------------------------

_ROW_DY = math.sqrt(3.0) / 2.0
_ARM = 1.0 / math.sqrt(2.0)


def _triangle(n: int) -> list[tuple[float, float]]:
    out: list[tuple[float, float]] = []
    y, prev, k = 0.0, 1, 1
    while len(out) < n:
        m = min(k + 1, n - len(out))
        # Rows of staggered parity nest at sqrt(3)/2 (an equilateral lattice); a short last row
        # with the previous row's parity would sit straight behind it, so it keeps a full step.
        y -= _ROW_DY if (m - prev) % 2 else 1.0
        out.extend((j - (m - 1) / 2.0, y) for j in range(m))
        prev, k = m, k + 1
    return out


def _line(n: int) -> list[tuple[float, float]]:
    return [((i // 2 + 1) * (1.0 if i % 2 == 0 else -1.0), 0.0) for i in range(n)]


def _column(n: int) -> list[tuple[float, float]]:
    return [(0.0, -float(i + 1)) for i in range(n)]


def _wedge(n: int) -> list[tuple[float, float]]:
    out: list[tuple[float, float]] = []
    for i in range(n):
        k = i // 2 + 1
        side = 1.0 if i % 2 == 0 else -1.0
        out.append((side * k * _ARM, -k * _ARM))
    return out


def _grid(n: int) -> list[tuple[float, float]]:
    cells = n + 1
    cols = math.isqrt(cells - 1) + 1  # ceil(sqrt(cells))
    leader_col = (cols - 1) // 2
    out: list[tuple[float, float]] = []
    row = 0
    while len(out) < n:
        for col in range(cols):
            if (row, col) != (0, leader_col) and len(out) < n:
                out.append((float(col - leader_col), -float(row)))
        row += 1
    return out


_SHAPES = {
    "triangle": _triangle,
    "line": _line,
    "column": _column,
    "wedge": _wedge,
    "grid": _grid,
}


def builtin(
    name: str,
    n: int,
    spacing: float = 0.3,
    leader: str = "leader",
    ids: Sequence[str] | None = None,
) -> Formation:
    """A named formation of ``n`` followers, all following the leader.

    Offsets are in metres, world frame (x right, y up), from the leader at (0, 0); every two
    slots, the leader's included, are at least ``spacing`` [m] apart (up to rounding). Shapes,
    with s = ``spacing``:

    - ``triangle``: the leader at the apex, rows of 2, 3, 4, ... followers behind it (-y), each
      row centred on the leader, slots s apart in a row, rows sqrt(3)/2 * s apart (an
      equilateral lattice); a short last row is centred too, one s behind when it would
      otherwise sit straight behind the row before.
    - ``line``: abreast of the leader along x, alternating right and left: +s, -s, +2s, -2s, ...
    - ``column``: single file behind the leader: (0, -s), (0, -2s), ...
    - ``wedge``: a V opening to -y with the leader at its tip, alternating right and left arm at
      45 degrees, s apart along each arm: (+k, -k) * s/sqrt(2), (-k, -k) * s/sqrt(2), k = 1, 2, ..
    - ``grid``: a near-square grid of n + 1 cells s apart (ceil(sqrt(n + 1)) columns), the
      leader in the top row at the centre column (left of centre for an even count), followers
      filling the other cells row by row, left to right, rows going to -y.

    ``ids`` names the followers (default ``f1`` .. ``fn``).
    """
    if name not in _SHAPES:
        raise ConfigError(f"unknown formation {name!r}: expected one of {', '.join(BUILTIN)}")
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ConfigError(f"formation needs n >= 1 followers, got {n!r}")
    if not (math.isfinite(spacing) and spacing > 0):
        raise ConfigError(f"formation spacing must be a positive number [m], got {spacing}")
    offsets = tuple((dx * spacing, dy * spacing) for dx, dy in _SHAPES[name](n))
    return Formation(
        offsets=offsets,
        follow=(leader,) * n,
        ids=tuple(ids) if ids is not None else default_ids(n),
        leader=leader,
    )


# --------------------------------------------------------------------------------------------
# Files
# --------------------------------------------------------------------------------------------


def _string_list(data: Mapping[str, Any], key: str, where: Path) -> tuple[str, ...] | None:
    value = data.get(key)
    if value is None:
        return None
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise ConfigError(f"{where}: {key!r} must be a list of robot ids")
    return tuple(value)


def load(path: str | Path, n: int | None = None, leader: str = "leader") -> Formation:
    """Read a formation from a JSON (``.json``) or YAML file.

    The file holds ``{"offsets": [[dx, dy], ...], "follow": [...], "ids": [...]}`` with offsets
    in metres, world frame; ``follow`` (default: every follower follows the leader) and ``ids``
    (default ``f1`` .. ``fN``) are optional. An optional ``"leader"`` entry must equal
    ``leader``. If ``n`` is given, the file must hold exactly ``n`` offsets.
    """
    p = Path(path)
    data = load_file(p)
    unknown = sorted(set(data) - set(_FILE_KEYS))
    if unknown:
        raise ConfigError(
            f"{p}: unknown formation key(s) {', '.join(map(repr, unknown))}; "
            f"expected {', '.join(_FILE_KEYS)}"
        )
    raw = data.get("offsets")
    if not isinstance(raw, list) or not raw:
        raise ConfigError(f"{p}: 'offsets' must be a non-empty list of [dx, dy] pairs [m]")
    offsets: list[tuple[float, float]] = []
    for i, pair in enumerate(raw):
        if (
            not isinstance(pair, list | tuple)
            or len(pair) != 2
            or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in pair)
        ):
            raise ConfigError(f"{p}: offsets[{i}] must be a pair of numbers [dx, dy], got {pair!r}")
        offsets.append((float(pair[0]), float(pair[1])))
    if n is not None and len(offsets) != n:
        raise ConfigError(f"{p}: formation has {len(offsets)} offsets but {n} followers are needed")
    file_leader = data.get("leader", leader)
    if file_leader != leader:
        raise ConfigError(f"{p}: file names leader {file_leader!r} but the leader is {leader!r}")
    follow = _string_list(data, "follow", p)
    ids = _string_list(data, "ids", p)
    try:
        return Formation(
            offsets=tuple(offsets),
            follow=follow if follow is not None else (leader,) * len(offsets),
            ids=ids if ids is not None else default_ids(len(offsets)),
            leader=leader,
        )
    except ConfigError as exc:
        raise ConfigError(f"{p}: {exc}") from None


def resolve(spec: str, n: int, spacing: float = 0.3, leader: str = "leader") -> Formation:
    """A built-in formation by name (see :func:`builtin`) or a formation file (see :func:`load`).

    ``spacing`` [m] applies to built-ins only; a file must hold exactly ``n`` offsets.
    """
    if spec in BUILTIN:
        return builtin(spec, n, spacing=spacing, leader=leader)
    if Path(spec).is_file():
        return load(spec, n=n, leader=leader)
    raise ConfigError(f"unknown formation {spec!r}: not a file and not one of {', '.join(BUILTIN)}")


def targets(
    formation: Formation,
    positions: Mapping[str, tuple[float, float]],
    leader: str | None = None,
) -> dict[str, tuple[float, float]]:
    """Target point [m, world frame] of each follower: its reference's position + its offset.

    ``positions`` maps robot ids to (x, y) [m, world frame]. The reference's *actual* position
    is used (as the follower sees it), not the reference's own target. ``leader`` is the key of
    the leader's position in ``positions`` (default: ``formation.leader``). Followers whose
    reference has no position are left out.
    """
    leader_key = formation.leader if leader is None else leader
    out: dict[str, tuple[float, float]] = {}
    for fid, ref, (dx, dy) in zip(formation.ids, formation.follow, formation.offsets, strict=True):
        key = leader_key if ref == formation.leader else ref
        if key in positions:
            x, y = positions[key]
            out[fid] = (float(x) + dx, float(y) + dy)
    return out


def nominal_offsets(formation: Formation) -> dict[str, tuple[float, float]]:
    """Each follower's target offset from the *leader* when every follower sits on its target.

    Chains are resolved: a follower of ``f1`` gets ``f1``'s offset plus its own [m, world].
    """
    own = dict(zip(formation.ids, formation.offsets, strict=True))
    follow = dict(zip(formation.ids, formation.follow, strict=True))
    out: dict[str, tuple[float, float]] = {}
    for fid in formation.ids:
        x = y = 0.0
        node = fid
        while node != formation.leader:  # acyclic: checked by Formation
            x, y = x + own[node][0], y + own[node][1]
            node = follow[node]
        out[fid] = (x, y)
    return out


def to_dict(formation: Formation) -> dict[str, Any]:
    """A JSON-ready mapping of a formation, in the file format that :func:`load` reads."""
    return {
        "leader": formation.leader,
        "ids": list(formation.ids),
        "follow": list(formation.follow),
        "offsets": [[dx, dy] for dx, dy in formation.offsets],
    }


def with_slots(formation: Formation, ids: Sequence[str]) -> Formation:
    """The formation with its slots taken by ``ids`` (slot ``i`` by ``ids[i]``): a permutation
    of ``formation.ids``. A slot that follows a follower's slot follows whoever takes that slot.

    Raises:
        ConfigError: ``ids`` is not a permutation of the formation's followers.
    """
    ids = tuple(ids)
    if sorted(ids) != sorted(formation.ids):
        raise ConfigError(
            f"slot ids {', '.join(ids)} are not the formation's followers "
            f"{', '.join(formation.ids)}"
        )
    taker = dict(zip(formation.ids, ids, strict=True))  # listed id of a slot -> who takes it
    follow = tuple(ref if ref == formation.leader else taker[ref] for ref in formation.follow)
    return Formation(offsets=formation.offsets, follow=follow, ids=ids, leader=formation.leader)


def assign_slots(
    formation: Formation,
    starts: Mapping[str, tuple[float, float]],
    leader_start: tuple[float, float],
) -> Formation:
    """The formation with each slot given to a follower so that the sum over followers of the
    squared distance [m^2] from its start to its slot's target at the start (``leader_start``
    plus the slot's :func:`nominal_offsets`) is the smallest (see the module docstring).

    Args:
        formation: the formation as listed.
        starts: start position of every follower (x, y) [m, world frame].
        leader_start: the leader's start (x, y) [m, world frame].

    Raises:
        ConfigError: a follower without a start.
    """
    import numpy as np
    from scipy.optimize import linear_sum_assignment

    missing = [fid for fid in formation.ids if fid not in starts]
    if missing:
        raise ConfigError(f"no start position for {', '.join(missing)}")
    nominal = nominal_offsets(formation)
    slots = np.array(
        [(leader_start[0] + nominal[f][0], leader_start[1] + nominal[f][1]) for f in formation.ids]
    )
    robots = np.array([starts[f] for f in formation.ids], dtype=np.float64)
    cost = ((robots[:, None, :] - slots[None, :, :]) ** 2).sum(axis=-1)  # (robot, slot)
    rows, cols = linear_sum_assignment(cost)
    by_slot = [""] * formation.n
    for robot, slot in zip(rows.tolist(), cols.tolist(), strict=True):
        by_slot[slot] = formation.ids[robot]
    return with_slots(formation, by_slot)
