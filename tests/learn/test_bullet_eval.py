"""The evaluation suites in the PyBullet world (``swarm eval --env bullet``)."""

from __future__ import annotations

import json
from typing import Any

import pytest

from swarm.cli import main
from swarm.learn.bullet_eval import run_bullet
from swarm.learn.env import EnvConfig, FormationEnv
from swarm.policy.base import Observation
from swarm.policy.baseline import BaselinePolicy

pytest.importorskip("pybullet")


class East:
    """Always heading 0 (east)."""

    name = "east"

    def act(self, obs: Observation) -> int:
        return 0

    def reset(self) -> None:
        """Stateless."""


def test_reach_in_the_world_succeeds_like_the_numpy_suite() -> None:
    env = FormationEnv(EnvConfig(n_envs=6, seed=2, reach_tolerance=1e-9))
    figures = run_bullet(env, [BaselinePolicy() for _ in range(6)], 2)
    assert figures["env"] == "bullet" and figures["episodes"] == 6
    rates = figures["success_rate"] + figures["collision_rate"] + figures["timeout_rate"]
    assert rates == pytest.approx(1.0)
    assert figures["success_rate"] >= 0.5


def small_empty_arena(n_envs: int, **kw: Any) -> EnvConfig:
    """A 1 x 1 m arena with the leader and the follower alone, no reach (tolerance 1e-9)."""
    return EnvConfig(
        n_envs=n_envs,
        seed=1,
        arena_width=1.0,
        arena_height=1.0,
        reach_distance=(0.3, 0.4),
        offset_range=(0.2, 0.25),
        formation_offset_prob=0.0,
        n_others=0,
        n_obstacles=0,
        reach_tolerance=1e-9,
        **kw,
    )


def test_contacts_in_the_world_are_collisions() -> None:
    # Heading east, every follower reaches its target or the east wall.
    figures = run_bullet(FormationEnv(small_empty_arena(6)), [East() for _ in range(6)], 1)
    assert figures["timeout_rate"] == 0.0
    assert figures["collision_rate"] > 0.0
    assert 0.0 < figures["wall_collision_rate"] <= figures["collision_rate"]


def test_a_wall_aware_shield_keeps_off_the_world_s_walls() -> None:
    """The same arena, a network that values east most acting by its shield's best safe
    heading: with the walls in its card's shield it never touches a wall of the PyBullet world
    (the follower is told them, as the tracker tells it); with the bodies-only shield it does."""
    from swarm.learn.numpy_mlp import init_params
    from swarm.policy.dqn import DQNPolicy
    from swarm.policy.features import encoded_size
    from swarm.policy.shield import ShieldParams

    cfg = small_empty_arena(4, max_steps=120)
    params = init_params(encoded_size("paper", "unit") + 8, (8,), 8, seed=0)
    params = {k: v * 0.0 for k, v in params.items()}
    params["fc1.bias"][:] = [8.0, 7.0, 3.0, 1.0, 0.0, 1.0, 2.0, 7.0]
    figures = {}
    for walls in (True, False):
        card = {"state": "paper", "encoding": "unit", "shield": ShieldParams(walls=walls).card()}
        policies = [DQNPolicy((params, card)) for _ in range(4)]
        figures[walls] = run_bullet(FormationEnv(cfg), policies, 1)
    assert figures[True]["collision_rate"] == 0.0  # slides along the wall until time-out
    assert figures[True]["timeout_rate"] == 1.0
    assert figures[False]["wall_collision_rate"] > 0.5


def test_keep_in_the_world_along_a_polyline() -> None:
    points = ((0.8, 0.6), (1.7, 0.7), (1.2, 1.4))
    cfg = EnvConfig(
        n_envs=2,
        task="keep",
        keep_paths=("polyline",),
        keep_polyline=points,
        max_steps=100,
        seed=4,
        reach_tolerance=1e-9,
    )
    figures = run_bullet(FormationEnv(cfg), [BaselinePolicy(), BaselinePolicy()], 4)
    assert figures["runs"] == 2 and figures["collision_rate"] == 0.0
    assert 0.0 <= figures["keep_error_mean_m"] < 0.03


def test_eval_bullet_prints_clean_json(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["eval", "--policy", "pursuit", "--suite", "reach", "--episodes", "2", "--seed", "3"]
    assert main([*argv, "--env", "bullet", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["env"] == "bullet" and out["episodes"] == 2 and out["policy"] == "pursuit"
