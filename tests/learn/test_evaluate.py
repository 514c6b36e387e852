"""Evaluation suites: the keep suite along a polyline file, the eval command's checks."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from swarm.config import ConfigError
from swarm.learn.config import TrainConfig
from swarm.learn.env import EnvConfig, FormationEnv, baseline_actions, heading_to_target_actions
from swarm.learn.evaluate import (
    EvalConfig,
    evaluate,
    evaluate_act,
    figures_text,
    greedy,
    load_polyline,
    model_train_config,
    run_eval,
)
from swarm.policy.escape import EscapeParams
from swarm.policy.modelio import load_model, save_model
from swarm.policy.registry import models_dir
from swarm.trajectory import load_csv

TRIANGLE = "x,y\n0.8,0.6\n1.7,0.7\n1.2,1.4\n"


def test_the_leader_runs_the_polyline_as_the_runtime_samples_it(tmp_path: Path) -> None:
    path = tmp_path / "tri.csv"
    path.write_text(TRIANGLE)
    poly = load_csv(path)
    points = tuple((float(x), float(y)) for x, y in poly.points)
    cfg = EnvConfig(
        n_envs=6, task="keep", keep_paths=("polyline",), keep_polyline=points, n_others=0, seed=2
    )
    env = FormationEnv(cfg)
    env.reset()
    lead0 = env.leader_position
    # The start is on the path: find each leader's arc length on it.
    s = np.linspace(0.0, poly.length, 20001)
    on_path = np.array([poly.sample(float(v))[0] for v in s])
    d = np.linalg.norm(lead0[:, None, :] - on_path[None], axis=-1)
    assert d.min(axis=1).max() < 1e-3
    s0 = s[np.argmin(d, axis=1)]
    for step in range(1, 120):
        _, _, terminated, _, _ = env.step(baseline_actions(env))
        assert not terminated.any()  # no reset moved a leader
        want = np.array([poly.sample(float(v) + step * 0.08 * 0.05)[0] for v in s0])
        np.testing.assert_allclose(env.leader_position, want, atol=2e-3)
        speed = np.linalg.norm(env.leader_velocity, axis=1)
        np.testing.assert_allclose(speed, 0.08, rtol=1e-9)


def test_polyline_targets_stay_inside_the_arena_all_along_the_path() -> None:
    points = ((0.4, 0.3), (2.1, 0.3), (2.1, 1.7), (0.4, 1.7))  # a wide rectangle
    cfg = EnvConfig(n_envs=200, task="keep", keep_paths=("polyline",), keep_polyline=points, seed=5)
    env = FormationEnv(cfg)
    env.reset()
    pts = np.array(points)
    lo = pts.min(axis=0) + env.offset
    hi = pts.max(axis=0) + env.offset
    assert (lo >= cfg.wall_margin - 1e-9).all()
    assert (hi <= np.array([cfg.arena_width, cfg.arena_height]) - cfg.wall_margin + 1e-9).all()
    assert (np.linalg.norm(env.offset, axis=1) >= cfg.offset_range[0] - 1e-9).mean() > 0.5


def test_keep_suite_adds_the_polyline_with_per_path_figures(tmp_path: Path) -> None:
    path = tmp_path / "tri.csv"
    path.write_text(TRIANGLE)
    polyline = load_polyline(str(path), 2.5, 2.0)
    cfg = TrainConfig(model="keep")
    figures = evaluate_act(cfg, lambda env, obs: heading_to_target_actions(env), 8, 3, polyline)
    for p in ("circle", "square", "random", "polyline"):
        assert 0.0 <= figures[f"keep_error_mean_m_{p}"] < 0.05
        assert figures[f"keep_error_p95_m_{p}"] >= figures[f"keep_error_mean_m_{p}"]
        assert 0.0 <= figures[f"collision_rate_{p}"] <= 1.0
    plain = evaluate_act(cfg, lambda env, obs: heading_to_target_actions(env), 6, 3)
    assert "keep_error_mean_m_polyline" not in plain


def _cfg(**kw: Any) -> EvalConfig:
    base: dict[str, Any] = dict(policy="baseline", suite="keep", episodes=3, seed=1)
    base.update(kw)
    return EvalConfig(**base)


def test_eval_checks_the_polyline(tmp_path: Path) -> None:
    outside = tmp_path / "big.csv"
    outside.write_text("x,y\n0,0\n3,0\n3,1\n")
    with pytest.raises(ConfigError, match="outside"):
        run_eval(_cfg(polyline=str(outside)))
    with pytest.raises(ConfigError, match="header"):
        bad = tmp_path / "bad.csv"
        bad.write_text("a,b\n1,1\n")
        run_eval(_cfg(polyline=str(bad)))
    good = tmp_path / "tri.csv"
    good.write_text(TRIANGLE)
    with pytest.raises(ConfigError, match="keep"):
        _cfg(suite="reach", polyline=str(good))
    figures = run_eval(_cfg(polyline=str(good), episodes=4))
    assert figures["polyline"] == str(good) and "keep_error_mean_m_polyline" in figures


@pytest.mark.parametrize(
    ("kwargs", "error"),
    [
        (dict(suite="walk"), "^--suite must be reach or keep"),
        (dict(env="gym"), "^--env must be numpy or bullet"),
        (dict(episodes=0), "^--episodes must be >= 1, got 0"),
        (dict(model="m.safetensors"), "exactly one of --model"),
        (dict(policy=None), "exactly one of --model"),
        (dict(policy="magic"), r"^--policy must be one of \('baseline', 'pursuit', .*'lead'\)"),
        (dict(policy="lead", env="bullet"), "^--env bullet runs"),
        (dict(policy="lead", suite="keep"), "^--policy lead predicts the reach suite's"),
        (dict(max_steps=0), "^--max-steps must be >= 1, got 0"),
        (dict(max_steps=400, suite="keep"), "^--max-steps applies to --suite reach"),
        (dict(max_steps=400, env="bullet"), "^--max-steps applies to --suite reach"),
        (dict(shield_gaps=-0.01), r"^--shield-gaps must be >= 0 \[m\], got -0.01"),
        (dict(shield_gaps=0.03, env="bullet"), "^--shield-gaps applies to --env numpy"),
        *(
            (dict(policy=p, shield_gaps=0.03), f"^--shield-gaps applies .*--policy {p} does not")
            for p in ("baseline", "pursuit", "heading")
        ),
        (dict(policy="heading", env="bullet"), "^--env bullet runs"),
        (dict(policy="tangent", env="bullet"), "^--env bullet runs"),
        (dict(suite="reach", polyline="p.csv"), "^--polyline applies to --suite keep"),
        (dict(suite="keep", episodes_out="e.csv"), "^--episodes-out applies to --suite reach"),
        (dict(suite="reach", env="bullet", paired_with=("e.csv",)), "^--paired-with applies"),
        (dict(ensemble=("m.safetensors",)), "^--ensemble applies to --model with --env numpy"),
        (
            dict(policy=None, model="m.safetensors", env="bullet", ensemble=("n.safetensors",)),
            "^--ensemble applies to --model with --env numpy",
        ),
    ],
)
def test_eval_config_errors_name_the_option(kwargs: dict[str, Any], error: str) -> None:
    with pytest.raises(ConfigError, match=error):
        _cfg(**kwargs)


def test_episodes_not_set_are_500_or_20_with_bullet() -> None:
    assert EvalConfig(policy="baseline").episode_count == 500
    assert EvalConfig(policy="baseline", env="bullet").episode_count == 20
    assert EvalConfig(policy="baseline", env="bullet", episodes=7).episode_count == 7


def test_eval_figures_match_evaluate_act_and_print_on_one_line() -> None:
    figures = run_eval(EvalConfig(policy="heading", suite="reach", episodes=16, seed=5))
    direct = evaluate_act(
        TrainConfig(model="reach"), lambda env, obs: heading_to_target_actions(env), 16, 5
    )
    assert figures == {"policy": "heading", "suite": "reach", "seed": 5, **direct}
    line = figures_text(figures)
    assert "\n" not in line and line.startswith("policy=heading suite=reach seed=5 episodes=16")
    assert f"success_rate={figures['success_rate']:.4f}" in line


def test_reach_figures_break_the_failures_down() -> None:
    from swarm.learn.evaluate import run_reach

    env = FormationEnv(EnvConfig(n_envs=64, seed=3))
    figures = run_reach(env, lambda env, obs: heading_to_target_actions(env), 3)
    bins = figures["timeout_rate_by_start_m"]
    assert list(bins) == ["0.3-0.6", "0.6-0.9", "0.9-1.2", "1.2-1.5"]
    assert all(v is None or 0.0 <= v <= 1.0 for v in bins.values())
    # Heading straight for the target: in free space it always takes the best-aligned heading.
    assert figures["free_space_best_heading_rate"] == 1.0
    assert 0.0 <= figures["heading_change_rate"] <= 1.0
    rates = figures["success_rate"] + figures["collision_rate"] + figures["timeout_rate"]
    assert rates == pytest.approx(1.0)
    assert 0.0 <= figures["timeout_unreachable_rate"] <= figures["timeout_rate"]
    # Straight for the target runs into the cylinders on its path, not into the walls.
    assert figures["wall_collision_rate"] < figures["collision_rate"]


def test_wall_collisions_are_the_collisions_that_touch_a_wall() -> None:
    """Always west, in scenes without cylinders or other robots: the episodes that do not
    reach their target first end at the west wall (or, rarely, on the leader)."""
    from swarm.learn.evaluate import run_reach

    env = FormationEnv(EnvConfig(n_envs=64, seed=3, n_obstacles=0, n_others=0))
    figures = run_reach(env, lambda env, obs: np.full(env.n_envs, 4), 3)
    assert figures["collision_rate"] > 0.5
    assert 0.8 * figures["collision_rate"] <= figures["wall_collision_rate"]
    assert figures["wall_collision_rate"] <= figures["collision_rate"]


def test_a_stalled_time_out_is_a_follower_that_ended_where_it_was_100_steps_before() -> None:
    """East and west in turn: a follower that dithers in place stalls in every time-out; one
    that drives a 0.3 m square (50 steps a side) ends 0.42 m from where it was 100 steps
    before, and no time-out of it stalls."""
    import itertools

    from swarm.learn.evaluate import run_reach

    def every_env(action_of_step: Any) -> Any:
        steps = itertools.count()
        return lambda env, obs: np.full(env.n_envs, action_of_step(next(steps)))

    scene = dict(n_envs=64, seed=3, n_obstacles=0, n_others=0, leader_speed=1e-3)
    policies = {"dither": lambda t: 4 * (t % 2), "square": lambda t: 2 * ((t // 50) % 4)}
    figures = {
        name: run_reach(FormationEnv(EnvConfig(**scene)), every_env(of_step), 3)
        for name, of_step in policies.items()
    }
    assert figures["dither"]["timeout_rate"] > 0.5
    assert figures["dither"]["timeout_stalled_rate"] == figures["dither"]["timeout_rate"]
    assert figures["square"]["timeout_rate"] > 0.1
    assert figures["square"]["timeout_stalled_rate"] == 0.0


def test_foresight_bounds_each_time_out_round_the_bodies(tmp_path: Path) -> None:
    """East and west in turn, in the full suite: the follower stays where it started, and
    nearly every episode times out. With ``--foresight`` each time-out gets the step a robot
    that knew the bodies' paths could have reached its target at, round them (the other
    episodes none); no more of them are reachable so than straight through every body, and the
    time-outs with slack are most of them. The CSV holds the steps; a table written before
    the column is read, with the steps unknown."""
    import itertools

    from swarm.learn.episodes import UNKNOWN, ReachEpisodes
    from swarm.learn.evaluate import SLACK_STEPS, reach_rollout, run_reach

    def dither() -> Any:
        steps = itertools.count()
        return lambda env, obs: np.full(env.n_envs, 4 * (next(steps) % 2))

    figures, table = reach_rollout(FormationEnv(EnvConfig(n_envs=16, seed=7)), dither(), 7, True)
    timeouts = table.outcome == 3
    assert figures["timeout_rate"] > 0.8
    assert (table.foresight_step[~timeouts] == UNKNOWN).all()
    assert (table.foresight_step[timeouts] >= -1).all()
    reached = table.foresight_step >= 0
    assert (table.reachable[reached]).all()  # round the cylinders implies straight through
    around = figures["timeout_unreachable_around_rate"]
    assert figures["timeout_unreachable_rate"] <= around <= figures["timeout_rate"]
    assert around == float((timeouts & ~reached).mean())
    slack = timeouts & reached & (table.foresight_step <= 300 - SLACK_STEPS)
    assert figures["timeout_slack_rate"] == float(slack.mean()) > 0.5
    plain = run_reach(FormationEnv(EnvConfig(n_envs=16, seed=7)), dither(), 7)
    assert "timeout_slack_rate" not in plain and "foresight_robots" not in plain
    assert isinstance(figures["foresight_robots"], bool)
    assert plain["timeout_rate"] == figures["timeout_rate"]

    out = tmp_path / "dither.csv"
    table.write_csv(out)
    back = ReachEpisodes.read_csv(out)
    assert (back.foresight_step == table.foresight_step).all()
    old = tmp_path / "old.csv"
    rows = out.read_text().splitlines()
    old.write_text("\n".join(",".join(row.split(",")[:-1]) for row in rows) + "\n")
    assert (ReachEpisodes.read_csv(old).foresight_step == UNKNOWN).all()
    with pytest.raises(
        ConfigError, match=r"^--foresight applies to --suite reach with --env numpy"
    ):
        EvalConfig(policy="heading", suite="keep", foresight=True)


def test_the_episodes_table_pairs_two_policies_episode_by_episode(tmp_path: Path) -> None:
    """Both runs meet the same 40 starts; the table holds each episode's row, the figures the
    failures shared, and a third run on other episodes is refused by name."""
    from swarm.learn.episodes import ReachEpisodes

    straight = tmp_path / "heading.csv"
    alone = run_eval(EvalConfig(policy="heading", episodes=40, seed=4, episodes_out=str(straight)))
    table = ReachEpisodes.read_csv(straight)
    assert len(table) == 40 and straight.read_text().startswith("episode,start_distance_m,")
    assert float((table.outcome == 1).mean()) == alone["success_rate"]
    assert float((table.outcome == 3).mean()) == alone["timeout_rate"]
    assert ((table.start_m >= 0.3) & (table.start_m <= 1.5)).all()
    assert (table.steps[table.outcome == 3] == 300).all()
    assert (table.closest_m[table.outcome == 1] < 0.05).all()
    assert float((~table.reachable).mean()) == alone["timeout_unreachable_rate"]

    paired = run_eval(
        EvalConfig(policy="baseline", episodes=40, seed=4, paired_with=(str(straight),))
    )
    base_out = tmp_path / "baseline.csv"
    run_eval(EvalConfig(policy="baseline", episodes=40, seed=4, episodes_out=str(base_out)))
    base = ReachEpisodes.read_csv(base_out)
    assert np.allclose(base.start_m, table.start_m)  # the same starts
    both = float((base.failed & table.failed).mean())
    assert paired["failed_by_all_rate"] == both
    assert paired["failed_here_solved_elsewhere_rate"] == float(
        (base.failed & ~table.failed).mean()
    )
    assert paired["solved_here_failed_elsewhere_rate"] == float(
        (~base.failed & table.failed).mean()
    )
    # Heading straight through every body collides where the baseline's filter does not.
    assert paired["solved_here_failed_elsewhere_rate"] > 0.0

    with pytest.raises(ConfigError, match=r"^--paired-with .*heading\.csv: not the same episodes"):
        run_eval(EvalConfig(policy="baseline", episodes=40, seed=5, paired_with=(str(straight),)))


def test_a_scene_without_parts_removes_them_from_the_reach_suite() -> None:
    """--scene draws the suite without its cylinders, its other robots or both: no such body is
    ever active, and heading straight at the target (through everything) collides far less."""
    from swarm.learn.evaluate import SCENES
    from swarm.learn.setup import make_env

    for scene, overrides in SCENES.items():
        env = make_env(TrainConfig(model="reach"), 64, 3, **overrides)
        env.reset(seed=3)
        _, _, present, static = env.bodies
        cylinders = (present & static).any()
        others = (present[:, 1:] & ~static[:, 1:]).any()
        assert cylinders == (scene in ("full", "no-others")), scene
        assert others == (scene in ("full", "no-obstacles")), scene
    full = run_eval(EvalConfig(policy="heading", episodes=200, seed=6))
    free = run_eval(EvalConfig(policy="heading", episodes=200, seed=6, scene="free"))
    assert "scene" not in full and free["scene"] == "free"
    assert free["collision_rate"] < full["collision_rate"] - 0.2
    with pytest.raises(ConfigError, match=r"^--scene must be one of \('full', 'no-obstacles'"):
        EvalConfig(policy="heading", scene="empty")
    with pytest.raises(ConfigError, match=r"^--scene applies to --suite reach"):
        EvalConfig(policy="heading", suite="keep", scene="free")


@pytest.mark.parametrize(
    ("text", "error"),
    [
        ("x,y\n1,2\n", "not an episodes table"),
        ("episode,start_distance_m,outcome,steps,closest_m,reachable\n", "not an episodes table"),
        (
            "episode,start_distance_m,outcome,steps,closest_m,reachable\n1,0.5,success,9,0.01,1\n",
            "not numbered",
        ),
        (
            "episode,start_distance_m,outcome,steps,closest_m,reachable\n0,0.5,won,9,0.01,1\n",
            "unknown outcome 'won'",
        ),
        (
            "episode,start_distance_m,outcome,steps,closest_m,reachable\n0,nan,success,9,0.01,1\n",
            "not finite",
        ),
        (
            "episode,start_distance_m,outcome,steps,closest_m,reachable\n0,0.5,success,x,0.01,1\n",
            "invalid literal",
        ),
    ],
)
def test_a_bad_episodes_table_is_an_error_naming_the_file(
    tmp_path: Path, text: str, error: str
) -> None:
    from swarm.learn.episodes import ReachEpisodes

    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(ConfigError, match=f"^--paired-with {re.escape(str(path))}: .*{error}"):
        ReachEpisodes.read_csv(path)
    with pytest.raises(ConfigError, match=r"^--paired-with .*missing\.csv: No such file"):
        ReachEpisodes.read_csv(tmp_path / "missing.csv")


def test_an_ensemble_acts_by_the_mean_of_its_models_q_values(tmp_path: Path) -> None:
    """--ensemble: the model with itself acts as the model alone; with another network of the
    same card, by the argmax of the two networks' mean Q-values; a card that differs in what
    the network reads or does is a one-line error naming --ensemble."""
    shipped = models_dir() / "reach.safetensors"
    params, card = load_model(shipped)
    rng = np.random.default_rng(0)
    other = {k: v + rng.normal(0.0, 0.5 * float(np.std(v)), v.shape) for k, v in params.items()}
    save_model(tmp_path / "other.safetensors", other, card)
    base: dict[str, Any] = dict(model=str(shipped), suite="reach", episodes=64, seed=3)
    alone = run_eval(EvalConfig(**base))
    twice = run_eval(EvalConfig(**base, ensemble=(str(shipped),)))
    assert twice.pop("policy") == f"{shipped},{shipped}"
    assert twice == {k: v for k, v in alone.items() if k != "policy"}
    pair = run_eval(EvalConfig(**base, ensemble=(str(tmp_path / "other.safetensors"),)))
    train = model_train_config(card, "reach")  # the card's shield: walls, closed gaps
    escape = EscapeParams.from_card(card["escape"])  # and its stall escape
    mean = evaluate_act(train, greedy(params, True, [other], escape), 64, 3)
    assert {k: v for k, v in pair.items() if k != "policy"} == {"suite": "reach", "seed": 3, **mean}
    lone_other = evaluate_act(train, greedy(other, True, escape=escape), 64, 3)
    lone = {k: v for k, v in alone.items() if k not in ("policy", "suite", "seed")}
    assert mean != lone_other and mean != lone  # neither network's choice alone
    save_model(tmp_path / "polar.safetensors", params, {**card, "encoding": "polar"})
    with pytest.raises(ConfigError, match=r"^--ensemble: .*polar.safetensors has encoding 'polar'"):
        run_eval(EvalConfig(**base, ensemble=(str(tmp_path / "polar.safetensors"),)))
    with pytest.raises(ConfigError, match=r"^--ensemble: "):
        run_eval(EvalConfig(**base, ensemble=(str(tmp_path / "missing.safetensors"),)))


def test_the_tangent_planner_goes_round_the_cylinders_that_straight_ahead_hits() -> None:
    """--policy tangent on the cylinders-only suite: where heading-to-target runs into the
    cylinders on the path, the planner's detours reach the target."""
    base: dict[str, Any] = dict(suite="reach", episodes=200, seed=4, scene="no-others")
    tangent = run_eval(EvalConfig(policy="tangent", **base))
    heading = run_eval(EvalConfig(policy="heading", **base))
    assert heading["collision_rate"] > 0.2
    assert tangent["collision_rate"] <= 0.02 and tangent["success_rate"] >= 0.95


def test_a_step_limit_runs_the_same_episodes_shorter_or_longer(tmp_path: Path) -> None:
    """--max-steps: the same starts and the same walk step for step, so a deterministic policy
    reaches, in as many steps, every target it reached under the shorter limit, and more of
    the far ones under the longer; the figures name the limit."""
    from swarm.learn.episodes import ReachEpisodes

    base: dict[str, Any] = dict(policy="tangent", suite="reach", episodes=200, seed=5)
    runs = {}
    for limit in (120, None):
        out = tmp_path / f"{limit}.csv"
        figures = run_eval(EvalConfig(**base, max_steps=limit, episodes_out=str(out)))
        assert figures.get("max_steps") == limit
        runs[limit] = ReachEpisodes.read_csv(out)
    short, suite = runs[120], runs[None]
    np.testing.assert_array_equal(short.start_m, suite.start_m)
    reached = short.outcome == 1
    assert (suite.outcome[reached] == 1).all()
    np.testing.assert_array_equal(short.steps[reached], suite.steps[reached])
    assert (short.steps <= 120).all() and suite.steps.max() > 120
    assert (suite.outcome == 1).sum() > reached.sum()


def test_a_model_is_evaluated_with_the_shield_its_card_names() -> None:
    """Walls in the env's shield where the card's shield has them, closed gaps where it names
    them; a card from before walls (no ``walls`` entry) gets the bodies-only shield it was
    trained with; a bad entry is a one-line error naming the card's shield."""
    from swarm.config import ConfigError

    base = {"state": "paper", "encoding": "unit"}
    old = {"tau": 0.15, "lookahead_steps": 4, "substeps": 2}
    walls = model_train_config({**base, "shield": {**old, "walls": True}}, "reach")
    assert walls.shield and walls.shield_walls and walls.shield_gaps == 0.0
    gaps = model_train_config({**base, "shield": {**old, "walls": True, "gaps": 0.03}}, "reach")
    assert gaps.shield_gaps == 0.03
    before = model_train_config({**base, "shield": old}, "reach")
    assert before.shield and not before.shield_walls
    bare = model_train_config({**base, "shield": False}, "keep")
    assert not bare.shield and not bare.shield_walls and bare.model == "keep"
    with pytest.raises(ConfigError, match="card 'shield'"):
        model_train_config({**base, "shield": {**old, "walls": 1}}, "reach")


def test_the_target_path_of_a_time_out_ends_before_the_auto_reset() -> None:
    """In 20 steps (1 s) no robot covers the 0.25 m that a start of >= 0.3 m leaves outside
    the tolerance, less what the target at 0.08 m/s comes closer: every time-out is
    unreachable. The path read after the reset would hold the next episode's target, closer
    to some of the old origins."""
    from swarm.learn.evaluate import run_reach

    env = FormationEnv(EnvConfig(n_envs=400, max_steps=20))
    figures = run_reach(env, lambda env, obs: np.full(env.n_envs, 4), 5)
    assert figures["timeout_rate"] > 0.5
    assert figures["timeout_unreachable_rate"] == figures["timeout_rate"]


def test_the_step_info_holds_the_positions_before_the_auto_reset() -> None:
    """``info``'s target and follower positions are those the step's distance was measured
    between; where no episode ended they are the env's, where one ended the env holds the
    next episode's."""
    env = FormationEnv(EnvConfig(n_envs=64, max_steps=15))
    env.reset(seed=2)
    ended_seen = False
    for t in range(40):
        _, _, terminated, truncated, info = env.step(np.full(64, t % 8))
        done = terminated | truncated
        gap = info["target_position"] - info["follower_position"]
        assert np.allclose(np.hypot(gap[:, 0], gap[:, 1]), info["target_distance"])
        assert np.allclose(info["target_position"][~done], env.target_position[~done])
        assert np.allclose(info["follower_position"][~done], env.follower_position[~done])
        if done.any():
            ended_seen = True
            assert not np.allclose(info["follower_position"][done], env.follower_position[done])
    assert ended_seen


def test_a_hook_between_the_validation_steps_leaves_the_figures_as_they_were() -> None:
    """evaluate(between=...): called before every step of the rollouts (the learner takes its
    waiting experience in there), the figures those without it."""
    params, card = load_model(models_dir() / "reach.safetensors")
    cfg = model_train_config(card, "reach")
    calls = []
    plain = evaluate(cfg, params, 40, 5)
    hooked = evaluate(cfg, params, 40, 5, between=lambda: calls.append(1))
    assert hooked == plain
    assert 1 < len(calls) <= cfg.max_steps + 1  # once a step, until every episode has ended
