"""Tests of swarm.formations: built-in shapes, validation, files, target points."""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest

from swarm import formations
from swarm.config import ConfigError
from swarm.formations import (
    BUILTIN,
    Formation,
    builtin,
    load,
    resolve,
    targets,
    to_dict,
)
from swarm.geometry import pairwise_min_distance


def slots(f: Formation) -> np.ndarray:
    """All slots of a leader-only formation, the leader's (0, 0) first."""
    return np.array([(0.0, 0.0), *f.offsets])


@pytest.mark.parametrize("name", BUILTIN)
@pytest.mark.parametrize("n", range(1, 13))
@pytest.mark.parametrize("spacing", [0.3, 0.17])
def test_builtin_has_n_offsets_and_respects_spacing(name: str, n: int, spacing: float) -> None:
    f = builtin(name, n, spacing=spacing)
    assert f.n == n
    assert len(f.offsets) == len(f.follow) == len(f.ids) == n
    assert f.ids == tuple(f"f{i}" for i in range(1, n + 1))
    assert set(f.follow) == {"leader"}
    assert pairwise_min_distance(slots(f)) >= spacing * (1 - 1e-9)
    # Compact: the nearest slot to the leader is exactly one spacing away.
    assert min(math.hypot(dx, dy) for dx, dy in f.offsets) == pytest.approx(spacing)


@pytest.mark.parametrize("name", BUILTIN)
def test_builtin_behind_or_abreast_never_ahead(name: str) -> None:
    f = builtin(name, 12)
    assert all(dy <= 1e-12 for _, dy in f.offsets)


def test_line_alternates_right_left() -> None:
    f = builtin("line", 5, spacing=0.5)
    assert f.offsets == ((0.5, 0.0), (-0.5, 0.0), (1.0, 0.0), (-1.0, 0.0), (1.5, 0.0))


def test_column_is_single_file_behind() -> None:
    f = builtin("column", 3, spacing=0.2)
    assert np.allclose(f.offsets, [(0, -0.2), (0, -0.4), (0, -0.6)])


def test_wedge_arms_at_45_degrees() -> None:
    f = builtin("wedge", 4, spacing=0.3)
    d = 0.3 / math.sqrt(2)
    assert np.allclose(f.offsets, [(d, -d), (-d, -d), (2 * d, -2 * d), (-2 * d, -2 * d)])


def test_triangle_rows_are_centred() -> None:
    f = builtin("triangle", 5, spacing=1.0)
    h = math.sqrt(3) / 2
    assert np.allclose(f.offsets, [(-0.5, -h), (0.5, -h), (-1, -2 * h), (0, -2 * h), (1, -2 * h)])
    for n in range(1, 13):
        rows: dict[float, list[float]] = {}
        for dx, dy in builtin("triangle", n).offsets:
            rows.setdefault(round(dy, 9), []).append(dx)
        assert all(abs(sum(xs)) < 1e-9 for xs in rows.values()), n
        sizes = [len(rows[y]) for y in sorted(rows, reverse=True)]
        assert sizes[:-1] == list(range(2, len(sizes) + 1)), n


def test_grid_is_near_square_with_leader_top_centre() -> None:
    f = builtin("grid", 8, spacing=1.0)
    expected = [(-1, 0), (1, 0), (-1, -1), (0, -1), (1, -1), (-1, -2), (0, -2), (1, -2)]
    assert np.allclose(f.offsets, expected)
    f = builtin("grid", 5, spacing=1.0)  # 6 cells -> 3 columns, 2 rows
    assert np.allclose(f.offsets, [(-1, 0), (1, 0), (-1, -1), (0, -1), (1, -1)])


def test_builtin_ids_and_leader_name() -> None:
    f = builtin("line", 2, leader="boss", ids=["a", "b"])
    assert f.ids == ("a", "b")
    assert f.follow == ("boss", "boss")
    assert f.leader == "boss"


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"name": "hexagon", "n": 3}, "triangle, line, column, wedge, grid"),
        ({"name": "line", "n": 0}, "n >= 1"),
        ({"name": "line", "n": 2, "spacing": 0.0}, "spacing"),
        ({"name": "line", "n": 2, "spacing": math.nan}, "spacing"),
        ({"name": "line", "n": 2, "ids": ["a"]}, "lengths differ"),
        ({"name": "line", "n": 2, "ids": ["a", "a"]}, "duplicate"),
        ({"name": "line", "n": 2, "ids": ["leader", "b"]}, "leader id"),
    ],
)
def test_builtin_rejects_bad_arguments(kwargs: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        builtin(**kwargs)


def test_chain_is_accepted() -> None:
    f = Formation(offsets=((0, -0.3), (0, -0.3), (0.3, 0)), follow=("leader", "f1", "f2"), ids=())
    assert f.ids == ("f1", "f2", "f3")
    assert f.slot("f3") == ("f2", (0.3, 0.0))


@pytest.mark.parametrize(
    ("n", "follow", "match"),
    [
        (4, ("leader", "f3", "f2", "f2"), r"cycle: f2 -> f3 -> f2"),
        (3, ("f2", "f3", "f1"), r"cycle: f1 -> f2 -> f3 -> f1"),
        (3, ("leader", "f2", "leader"), "must not follow itself"),
        (3, ("leader", "ghost", "leader"), "unknown robot 'ghost'"),
        (3, ("leader", "leader"), "lengths differ"),
    ],
)
def test_bad_follow_is_rejected(n: int, follow: tuple[str, ...], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        Formation(offsets=((0.0, -0.3),) * n, follow=follow)


def test_non_finite_offset_is_rejected() -> None:
    with pytest.raises(ConfigError, match="offset of f2 must be finite"):
        Formation(offsets=((0, -0.3), (math.inf, 0)), follow=("leader", "leader"))
    with pytest.raises(ConfigError, match="pairs of numbers"):
        Formation(offsets=((0, -0.3, 1),), follow=("leader",))  # type: ignore[arg-type]


def test_targets_use_actual_reference_positions() -> None:
    f = Formation(
        offsets=((0.0, -0.3), (0.2, 0.0), (-0.3, 0.0)),
        follow=("leader", "f1", "leader"),
    )
    positions = {"leader": (1.0, 1.0), "f1": (1.1, 0.6), "f2": (9.0, 9.0)}
    got = targets(f, positions)
    assert got.keys() == {"f1", "f2", "f3"}
    assert got["f1"] == pytest.approx((1.0, 0.7))
    # f2 follows f1's actual position (1.1, 0.6), not f1's target (1.0, 0.7).
    assert got["f2"] == pytest.approx((1.3, 0.6))
    assert got["f3"] == pytest.approx((0.7, 1.0))


def test_targets_omit_followers_without_reference() -> None:
    f = Formation(offsets=((0.0, -0.3), (0.2, 0.0)), follow=("leader", "f1"))
    assert targets(f, {"leader": (0.0, 0.0)}) == {"f1": pytest.approx((0.0, -0.3))}
    assert targets(f, {"f1": (0.0, 0.0)}) == {"f2": pytest.approx((0.2, 0.0))}
    assert targets(f, {}) == {}


def test_targets_with_leader_key() -> None:
    f = builtin("column", 1, spacing=0.5)
    assert targets(f, {"boss": (1.0, 2.0)}, leader="boss") == {"f1": pytest.approx((1.0, 1.5))}
    assert targets(f, {"boss": (1.0, 2.0)}) == {}


def _write(path: Path, data: dict) -> Path:
    path.write_text(json.dumps(data))
    return path


def test_load_json_with_chain(tmp_path: Path) -> None:
    p = _write(
        tmp_path / "f.json",
        {"offsets": [[0, -0.3], [0.3, 0]], "follow": ["leader", "a"], "ids": ["a", "b"]},
    )
    f = load(p, n=2)
    assert f.offsets == ((0.0, -0.3), (0.3, 0.0))
    assert f.follow == ("leader", "a")
    assert f.ids == ("a", "b")


def test_load_yaml_defaults(tmp_path: Path) -> None:
    p = tmp_path / "f.yaml"
    p.write_text("offsets:\n  - [0.3, -0.3]\n  - [-0.3, -0.3]\n  - [0, -0.6]\n")
    f = load(p)
    assert f.offsets == ((0.3, -0.3), (-0.3, -0.3), (0.0, -0.6))
    assert f.follow == ("leader",) * 3
    assert f.ids == ("f1", "f2", "f3")
    g = load(p, leader="boss")
    assert g.follow == ("boss",) * 3


def test_load_count_mismatch_names_file(tmp_path: Path) -> None:
    p = _write(tmp_path / "three.json", {"offsets": [[0, -0.3], [0, -0.6], [0, -0.9]]})
    with pytest.raises(ConfigError, match=r"three\.json.*3 offsets but 4 followers"):
        load(p, n=4)


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ({"offsets": []}, "non-empty list"),
        ({"offsets": [[0, "x"]]}, r"offsets\[0\]"),
        ({"offsets": [[0, -0.3]], "shape": 1}, "unknown formation key"),
        ({"offsets": [[0, -0.3]], "follow": ["f1"]}, "must not follow itself"),
        ({"offsets": [[0, -0.3]], "follow": [1]}, "list of robot ids"),
        ({"offsets": [[0, -0.3]], "leader": "boss"}, "names leader 'boss'"),
    ],
)
def test_load_rejects_bad_files(tmp_path: Path, data: dict, match: str) -> None:
    p = _write(tmp_path / "bad.json", data)
    with pytest.raises(ConfigError, match=match) as info:
        load(p)
    assert "bad.json" in str(info.value)


def test_to_dict_round_trips_through_load(tmp_path: Path) -> None:
    f = Formation(offsets=((0.0, -0.3), (0.25, 0.0)), follow=("leader", "x"), ids=("x", "y"))
    p = _write(tmp_path / "f.json", to_dict(f))
    assert load(p) == f
    assert to_dict(f) == {
        "leader": "leader",
        "ids": ["x", "y"],
        "follow": ["leader", "x"],
        "offsets": [[0.0, -0.3], [0.25, 0.0]],
    }


def test_resolve_builtin_file_and_unknown(tmp_path: Path) -> None:
    assert resolve("wedge", 3, spacing=0.4) == builtin("wedge", 3, spacing=0.4)
    p = _write(tmp_path / "f.json", {"offsets": [[0, -0.3], [0, -0.6]]})
    assert resolve(str(p), 2).offsets == ((0.0, -0.3), (0.0, -0.6))
    with pytest.raises(ConfigError, match="2 offsets but 3"):
        resolve(str(p), 3)
    with pytest.raises(ConfigError, match="not one of triangle, line, column, wedge, grid"):
        resolve("diamond", 3)


def test_with_slots_moves_the_followers_and_their_chains() -> None:
    form = formations.Formation(
        offsets=((0.3, 0.0), (0.0, -0.3), (0.0, -0.3)),
        follow=("leader", "f1", "f2"),
        ids=("f1", "f2", "f3"),
    )
    moved = formations.with_slots(form, ("f3", "f1", "f2"))
    # The first slot (after the leader) is f3's now; the slot behind it follows f3.
    assert moved.slot("f3") == ("leader", (0.3, 0.0))
    assert moved.slot("f1") == ("f3", (0.0, -0.3))
    assert moved.slot("f2") == ("f1", (0.0, -0.3))
    nominal = formations.nominal_offsets(moved)
    assert nominal["f2"] == pytest.approx((0.3, -0.6))
    with pytest.raises(ConfigError, match="not the formation's followers"):
        formations.with_slots(form, ("f1", "f2", "f4"))
    with pytest.raises(ConfigError, match="not the formation's followers"):
        formations.with_slots(form, ("f1", "f1", "f2"))


def test_assign_slots_gives_the_smallest_sum_of_squared_distances() -> None:
    rng = np.random.default_rng(4)
    form = formations.builtin("grid", 6, spacing=0.2)
    leader = (1.2, 1.0)
    for _ in range(20):
        starts = {
            f: (float(x), float(y))
            for f, (x, y) in zip(form.ids, rng.uniform(0, 2, (6, 2)), strict=True)
        }
        assigned = formations.assign_slots(form, starts, leader)

        def cost(f: formations.Formation, starts: dict[str, tuple[float, float]] = starts) -> float:
            nominal = formations.nominal_offsets(f)
            return sum(
                (starts[r][0] - leader[0] - nominal[r][0]) ** 2
                + (starts[r][1] - leader[1] - nominal[r][1]) ** 2
                for r in f.ids
            )

        best = min(cost(formations.with_slots(form, p)) for p in itertools.permutations(form.ids))
        assert cost(assigned) == pytest.approx(best)
        assert sorted(assigned.offsets) == sorted(form.offsets)  # the same slots
    with pytest.raises(ConfigError, match="no start position for f6"):
        formations.assign_slots(form, {f: (0.0, 0.0) for f in form.ids[:5]}, leader)


def test_a_follower_already_on_its_slot_keeps_it() -> None:
    form = formations.builtin("line", 4, spacing=0.3)
    leader = (1.0, 1.0)
    starts = {
        f: (leader[0] + dx, leader[1] + dy)
        for f, (dx, dy) in zip(form.ids, form.offsets, strict=True)
    }
    assert formations.assign_slots(form, starts, leader) == form
