"""Evaluation on scenario sets fixed by a seed: ``swarm eval`` and the learner's validation.

The learner validates on :data:`VALIDATION_SEED` to pick the model it exports; ``swarm eval``
defaults to other seeds (the test set), so the exported model is never chosen on its test.

- reach: each of N episodes starts a follower 0.3-1.5 m from its target among moving robots
  and static obstacles; success = within 0.05 m of the target within the step limit without a
  collision. Figures: ``success_rate``, ``collision_rate``, ``timeout_rate``,
  ``mean_steps_to_reach`` (over successes).
- keep: each run starts the follower at its target and follows the leader for 60 s (1 200
  steps at 20 Hz) on a circle, a square or a random path, and with ``--polyline FILE.csv``
  (header ``x,y``, metres, world frame: the runtime's trajectory file,
  :func:`swarm.trajectory.load_csv`) also along that closed polyline, from a random point of it.
  Figures: ``keep_error_mean_m``, ``keep_error_p95_m`` (distance to the target over every step
  of every run), ``collision_rate``, and per path kind (``keep_error_mean_m_circle``,
  ``keep_error_p95_m_circle``, ``collision_rate_circle``, ..., ``..._polyline``), each path on
  ``episodes // (number of paths)`` runs of its own.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm.config import ConfigError, non_negative_metres, opt
from swarm.geometry import HEADINGS
from swarm.learn.config import TrainConfig
from swarm.learn.env import (
    KEEP_PATHS,
    FormationEnv,
    baseline_actions,
    heading_to_target_actions,
    lead_actions,
    tangent_actions,
)
from swarm.learn.episodes import UNKNOWN, ReachEpisodes, paired_figures
from swarm.learn.foresight import ROBOTS_IN_BOUND, ForesightGrid, straight_steps
from swarm.policy.baseline import BaselineParams, BaselinePolicy
from swarm.policy.dqn import mlp_forward
from swarm.policy.escape import EscapeParams, StallEscapes
from swarm.policy.shield import ShieldParams, mask_of_obs, masked_argmax
from swarm.robot import RobotSpec

Polyline = tuple[tuple[float, float], ...]
"""Vertices of a closed polyline path [m, world frame]."""

VALIDATION_SEED = 987_654
"""Seed of the validation scenarios (never the default test seed of ``swarm eval``)."""

DEFAULT_EPISODES = 500
"""Default episodes (runs) of ``swarm eval``."""

BULLET_EPISODES = 20
"""Default episodes (runs) of ``--env bullet``, about a second per reach episode."""

KEEP_STEPS = 1200
"""Length of a keeping evaluation run: 60 s at 20 Hz."""

ActFn = Callable[[FormationEnv, NDArray[np.float32]], NDArray[np.int64]]


def greedy(
    params: dict[str, NDArray[Any]],
    shield: bool = False,
    more: Sequence[dict[str, NDArray[Any]]] = (),
    escape: EscapeParams | None = None,
) -> ActFn:
    """Acting function of a Q-network: argmax of its Q-values (numpy inference); with
    ``shield`` the best action the shield allows (the mask at the end of each observation).
    ``more``: further networks of the same input; the argmax is then of the mean of all their
    Q-values (an ensemble). ``escape``: the stall escape (:mod:`swarm.policy.escape`) on the
    sensed target of a reach env, each env's forgotten where its episode begins, as a
    follower's policy acts with a card that names one."""
    escapes: list[StallEscapes] = []

    def act(env: FormationEnv, obs: NDArray[np.float32]) -> NDArray[np.int64]:
        q = mlp_forward(params, obs)
        if more:
            q = np.mean([q, *(mlp_forward(other, obs) for other in more)], axis=0)
        mask = mask_of_obs(obs) if shield else np.ones(q.shape, dtype=bool)
        if escape is None or env.cfg.task != "reach":
            return masked_argmax(q, mask)
        if not escapes or escapes[0].n != env.n_envs:
            escapes[:] = [StallEscapes(escape, env.n_envs)]
        escapes[0].reset(env.episode_steps == 0)
        return escapes[0].choose(env.raw_features[:, 2:4], q, mask)

    return act


START_BINS_M = (0.3, 0.6, 0.9, 1.2, 1.5)
"""Edges of the start-distance bins of ``timeout_rate_by_start_m`` [m]."""

FREE_CLEARANCE_M = 0.3
"""A step is in free space when every body's surface is farther than this [m] (and the target
farther than 0.1 m): the best heading there is the one best aligned with the target."""

STALL_WINDOW_STEPS = 100
"""A timed-out follower *stalled* when it ended within :data:`STALL_DISTANCE_M` of where it
was this many steps before (5 s; at full speed it covers 0.6 m in them) [steps]."""

STALL_DISTANCE_M = 0.1
"""See :data:`STALL_WINDOW_STEPS` [m]."""

SLACK_STEPS = 50
"""A time-out had *slack* when a robot that knew the leader's future could have reached its
target, round the bodies, this many steps before the limit (2.5 s) [steps]: a failure of the
policy (to within the bound's optimism, :mod:`swarm.learn.foresight`), where the time-outs
without slack are far starts that a robot which cannot see the walk's future wins only by
luck."""


def run_reach(env: FormationEnv, act: ActFn, seed: int) -> dict[str, Any]:
    """Run the first episode of every env of a reach env; its outcome figures
    (:func:`reach_rollout`'s, without the table of episodes)."""
    return reach_rollout(env, act, seed)[0]


def reach_rollout(
    env: FormationEnv, act: ActFn, seed: int, foresight: bool = False
) -> tuple[dict[str, Any], ReachEpisodes]:
    """Run the first episode of every env of a reach env; its outcome figures, and each
    episode's row (:class:`~swarm.learn.episodes.ReachEpisodes`).

    Besides the outcome rates: ``timeout_rate_by_start_m`` (time-outs per bin of the initial
    target distance, :data:`START_BINS_M`) and ``free_space_best_heading_rate`` (how often, in
    free space, the action is the heading best aligned with the sensed target vector),
    ``heading_change_rate`` (steps whose action differs from the previous one) and
    ``timeout_closest_median_m`` (median closest approach to the target of the timed-out
    episodes), which show whether failures come from slow approaches or from hovering, and
    ``timeout_unreachable_rate``: the share of episodes that timed out and that not even a robot
    knowing the leader's future could have ended in time, heading straight for it through every
    body at full speed (:func:`~swarm.learn.foresight.straight_steps`), so that
    ``1 - timeout_unreachable_rate`` bounds the success any policy can have on the suite, and
    ``wall_collision_rate``: the share of episodes ended by touching a wall (part of
    ``collision_rate``; a shield without walls predicts only the sensed bodies), and
    ``timeout_stalled_rate``: the share of episodes that timed out with the follower stalled
    (:data:`STALL_WINDOW_STEPS`), caught at a body or a gap rather than chasing its target.

    With ``foresight`` (about 0.4 s for each time-out) also, from the same robot that knows the
    leader's future but goes round the cylinders inside the walls and out of the moving robots'
    way (:class:`~swarm.learn.foresight.ForesightGrid`): ``timeout_unreachable_around_rate``
    (the time-outs it could not have ended in time either: a tighter bound) and
    ``timeout_slack_rate`` (those it could have ended :data:`SLACK_STEPS` steps early),
    ``foresight_robots`` (whether that robot kept out of the moving robots' way: with numba),
    and each time-out's ``foresight_step`` in the table.
    """
    n = env.cfg.n_envs
    obs, info = env.reset(seed=seed)
    start = np.asarray(info["target_distance"], dtype=np.float64)
    origin = env.follower_position.copy()
    layout = env.bodies  # the first episodes' cylinders, static until their episodes end
    moving = [layout[0]] if foresight else []  # every body after each step (foresight)
    targets = [env.target_position]  # the targets' path, before any reset
    followers = [origin]  # the followers' path, valid while an episode runs
    outcome = np.zeros(n, dtype=np.int8)  # 0 running, 1 success, 2 collision, 3 timeout
    wall = np.zeros(n, dtype=bool)  # the collision touched a wall
    steps = np.zeros(n, dtype=np.int64)
    free_steps = free_best = 0
    closest = np.full(n, np.inf)
    prev = np.full(n, -1, dtype=np.int64)
    live_steps = changes = 0
    for _ in range(env.cfg.max_steps + 1):
        action = act(env, obs)
        live = outcome == 0
        live_steps += int((live & (prev >= 0)).sum())
        changes += int((live & (prev >= 0) & (action != prev)).sum())
        prev = np.asarray(action, dtype=np.int64)
        target = env.raw_features[:, 2:4]
        pos, radii, present, _ = env.bodies
        rel = pos - env.follower_position[:, None, :]
        surface = np.where(present, np.hypot(rel[..., 0], rel[..., 1]) - radii, np.inf)
        free = (
            (outcome == 0)
            & (surface.min(axis=1) > FREE_CLEARANCE_M)
            & (np.hypot(target[:, 0], target[:, 1]) > 0.1)
        )
        best = np.argmax(target @ HEADINGS.T, axis=1)
        free_steps += int(free.sum())
        free_best += int((free & (action == best)).sum())
        obs, _, terminated, truncated, info = env.step(action)
        targets.append(info["target_position"])
        followers.append(env.follower_position.copy())
        if foresight:
            moving.append(env.bodies[0])  # the next episode's where one ended: not read
        closest = np.where(live, np.minimum(closest, info["target_distance"]), closest)
        ended = (terminated | truncated) & (outcome == 0)
        if ended.any():
            kind = np.where(info["success"], 1, np.where(info["collision"], 2, 3))
            outcome[ended] = kind[ended]
            wall[ended] = info["wall_collision"][ended]  # a wall contact is a collision
            steps[ended] = info["episode_steps"][ended]
        if (outcome != 0).all():
            break
    steps[outcome == 0] = env.cfg.max_steps
    outcome[outcome == 0] = 3
    success = outcome == 1
    path = np.stack(targets)[: env.cfg.max_steps + 1]
    straight = straight_steps(env.cfg.robot, origin, path, env.cfg.reach_tolerance)
    unreachable = (outcome == 3) & (straight < 0)
    stalled = (outcome == 3) & _stalled(np.stack(followers), env.cfg.max_steps)
    by_start: dict[str, float | None] = {}
    for lo, hi in itertools.pairwise(START_BINS_M):
        rows = (start >= lo) & (start < hi) if hi < START_BINS_M[-1] else (start >= lo)
        key = f"{lo:g}-{hi:g}"
        by_start[key] = float((outcome[rows] == 3).mean()) if rows.any() else None
    figures = {
        "episodes": n,
        "success_rate": float(success.mean()),
        "collision_rate": float((outcome == 2).mean()),
        "timeout_rate": float((outcome == 3).mean()),
        "mean_steps_to_reach": float(steps[success].mean()) if success.any() else None,
        "timeout_rate_by_start_m": by_start,
        "free_space_best_heading_rate": free_best / free_steps if free_steps else None,
        "heading_change_rate": changes / live_steps if live_steps else None,
        "timeout_closest_median_m": (
            float(np.median(closest[outcome == 3])) if (outcome == 3).any() else None
        ),
        "timeout_unreachable_rate": float(unreachable.mean()),
        "wall_collision_rate": float(wall.mean()),
        "timeout_stalled_rate": float(stalled.mean()),
    }
    ahead = np.full(n, UNKNOWN, dtype=np.int64)
    if foresight:
        timeouts = np.flatnonzero(outcome == 3)
        bodies = np.stack(moving)[: env.cfg.max_steps]  # a time-out's last step resets it
        bodies = np.concatenate([bodies, bodies[-1:]])  # held at its last position
        ahead[timeouts] = _foresight_steps(env, origin, path, layout, bodies, straight, timeouts)
        early = (ahead >= 0) & (ahead <= env.cfg.max_steps - SLACK_STEPS)
        figures["timeout_unreachable_around_rate"] = float(((outcome == 3) & (ahead < 0)).mean())
        figures["timeout_slack_rate"] = float(((outcome == 3) & early).mean())
        figures["foresight_robots"] = ROBOTS_IN_BOUND
    table = ReachEpisodes(start, outcome, steps, closest, ~unreachable, ahead)
    return figures, table


def _foresight_steps(
    env: FormationEnv,
    origin: NDArray[np.float64],
    path: NDArray[np.float64],
    layout: tuple[NDArray[Any], ...],
    bodies: NDArray[np.float64],
    straight: NDArray[np.int64],
    episodes: NDArray[np.int64],
) -> NDArray[np.int64]:
    """For the ``episodes`` (indices), the first step at which a robot from ``origin`` (n, 2)
    [m] knowing the target path ``path`` (steps + 1, n, 2) [m] and the bodies' paths
    ``bodies`` (steps + 1, n, B, 2) [m] could have reached the target round the static
    cylinders of ``layout`` (:attr:`FormationEnv.bodies` at the episodes' start) inside the
    walls and out of the way of the leader and the other robots; -1 where at no step.
    ``straight``: :func:`straight_steps` of every episode, where no step is -1 here too."""
    cfg = env.cfg
    positions, radii, present, static = layout
    grid: ForesightGrid | None = None
    out = np.empty(len(episodes), dtype=np.int64)
    for row, i in enumerate(episodes):
        k = int(straight[i])
        if k < 0:
            out[row] = k  # not even straight through every body in time
            continue
        cylinders = present[i] & static[i]
        robots = present[i] & ~static[i]
        if grid is None:
            grid = ForesightGrid(cfg.arena_width, cfg.arena_height, cfg.robot)
        around = grid.earliest_step(
            origin[i],
            positions[i][cylinders],
            radii[i][cylinders],
            path[:, i],
            cfg.reach_tolerance,
            robots=bodies[:, i][:, robots],
            robot_radii=radii[i][robots],
        )
        # Both are bounds from below of the true step; the straight one is exact for itself.
        out[row] = max(around, k) if around >= 0 else -1
    return out


def _stalled(followers: NDArray[np.float64], max_steps: int) -> Any:
    """Per episode, whether the follower stalled before its time-out: it was within
    :data:`STALL_DISTANCE_M` after step ``max_steps - 1`` (its last position before the
    auto-reset) of where it was :data:`STALL_WINDOW_STEPS` steps before (the episode's start if
    shorter), from the followers' path ``followers`` (steps + 1, n, 2) [m] (``followers[k]``:
    after ``k`` steps). Meaningful for the episodes that ran to the limit."""
    end = min(max_steps - 1, len(followers) - 1)
    moved = followers[end] - followers[max(0, end - STALL_WINDOW_STEPS)]
    return np.hypot(moved[:, 0], moved[:, 1]) < STALL_DISTANCE_M


def run_keep(env: FormationEnv, act: ActFn, seed: int) -> dict[str, Any]:
    """Run one episode of every env of a keep env; its error figures."""
    n = env.cfg.n_envs
    obs, _ = env.reset(seed=seed)
    alive = np.ones(n, dtype=bool)
    collided = np.zeros(n, dtype=bool)
    errors: list[NDArray[np.float64]] = []
    for _ in range(env.cfg.max_steps):
        obs, _, terminated, truncated, info = env.step(act(env, obs))
        errors.append(np.asarray(info["target_distance"], dtype=np.float64)[alive])
        collided |= alive & np.asarray(info["collision"], dtype=bool)
        alive &= ~(terminated | truncated)
        if not alive.any():
            break
    e = np.concatenate(errors) if errors else np.zeros(0)
    return {
        "runs": n,
        "keep_error_mean_m": float(e.mean()) if len(e) else None,
        "keep_error_p95_m": float(np.percentile(e, 95)) if len(e) else None,
        "collision_rate": float(collided.mean()),
    }


def evaluate(
    cfg: TrainConfig,
    params: dict[str, NDArray[Any]],
    episodes: int,
    seed: int,
    robot: RobotSpec | None = None,
    between: Callable[[], object] | None = None,
) -> dict[str, Any]:
    """Figures of a Q-network on the task of ``cfg`` over a seeded scenario set, for ``robot``
    (default: the default spec). ``between``: called before every step of the rollouts (a
    learner takes its waiting experience in, so that none is overwritten while it validates);
    it does not change the figures."""
    act = greedy(params, cfg.shield, escape=EscapeParams() if cfg.escape else None)
    if between is not None:
        policy, hook = act, between

        def act(env: FormationEnv, obs: NDArray[np.float32]) -> NDArray[np.int64]:
            hook()
            return policy(env, obs)

    return evaluate_act(cfg, act, episodes, seed, robot=robot)


def evaluate_act(
    cfg: TrainConfig,
    act: ActFn,
    episodes: int,
    seed: int,
    polyline: Polyline = (),
    robot: RobotSpec | None = None,
) -> dict[str, Any]:
    """Figures of any acting function on the task of ``cfg``, with robots of spec ``robot``.

    ``polyline``: vertices [m, world frame] of a closed path that the keep suite adds to its
    circle, square and random paths (ignored by reach).
    """
    from swarm.learn.setup import make_env  # imports torch: not when the CLI builds its parser

    if cfg.model == "reach":
        return run_reach(make_env(cfg, episodes, seed, robot=robot), act, seed)
    paths = (*KEEP_PATHS, "polyline") if polyline else KEEP_PATHS
    keep: dict[str, Any] = dict(
        max_steps=KEEP_STEPS, keep_paths=paths, keep_polyline=tuple(polyline)
    )
    out = run_keep(make_env(cfg, episodes, seed, robot=robot, **keep), act, seed)
    for path in paths:
        keep["keep_paths"] = (path,)
        env = make_env(cfg, max(1, episodes // len(paths)), seed, robot=robot, **keep)
        figures = run_keep(env, act, seed)
        out[f"keep_error_mean_m_{path}"] = figures["keep_error_mean_m"]
        out[f"keep_error_p95_m_{path}"] = figures["keep_error_p95_m"]
        out[f"collision_rate_{path}"] = figures["collision_rate"]
    return out


def load_polyline(path: str, width: float, height: float) -> Polyline:
    """The vertices of a polyline file (:func:`swarm.trajectory.load_csv`), checked to lie in
    the ``width`` x ``height`` arena [m] of the suite."""
    from swarm.trajectory import load_csv

    points = load_csv(path).points
    lo, hi = points.min(axis=0), points.max(axis=0)
    if lo.min() < 0 or hi[0] > width or hi[1] > height:
        raise ConfigError(
            f"--polyline {path}: the path spans x {lo[0]:.3f}..{hi[0]:.3f} m, y {lo[1]:.3f}.."
            f"{hi[1]:.3f} m, outside the {width:g} x {height:g} m arena of the suite"
        )
    return tuple((float(x), float(y)) for x, y in points)


@dataclass(frozen=True)
class EvalConfig:
    """swarm eval: a model (with its card) or a named policy on a suite fixed by a seed."""

    model: str | None = opt(None, "a model .safetensors (its card beside it)")
    policy: str | None = opt(
        None,
        "baseline, pursuit, heading, tangent (a planner from the world's truth) or lead (that "
        "planner aimed where the walk is expected to carry the target) instead of --model",
    )
    suite: str = opt("reach", "reach or keep")
    episodes: int | None = opt(
        None,
        f"episodes (reach) or runs (keep); not set: {DEFAULT_EPISODES}, or {BULLET_EPISODES} "
        "with --env bullet",
    )
    seed: int = opt(1, "seed of the scenario set")
    env: str = opt("numpy", "numpy (vector env) or bullet (PyBullet)")
    polyline: str | None = opt(
        None, "keep suite: also follow this closed path (CSV, header x,y, metres)"
    )
    episodes_out: str | None = opt(
        None, "reach suite: write each episode's start, outcome and steps to this CSV"
    )
    paired_with: tuple[str, ...] = opt(
        (),
        "reach suite: --episodes-out CSVs of other runs on the same episodes, comma-separated: "
        "the failures shared with them",
    )
    scene: str = opt(
        "full",
        "reach suite: full, or the same suite without its cylinders (no-obstacles), its other "
        "robots (no-others) or both (free), to see which part a policy's failures come from",
    )
    ensemble: tuple[str, ...] = opt(
        (),
        "more models (comma-separated .safetensors) of --model's card: act by the mean of all "
        "their Q-values (--env numpy)",
    )
    shield_gaps: float | None = opt(
        None,
        "close the gaps narrower than this [m] in the shield instead of as --model's card says "
        "(--policy tangent|lead: none); the planners' and the model's mask alike (--env numpy)",
    )
    max_steps: int | None = opt(
        None,
        "reach suite: a step limit instead of the suite's (300): the same episodes, run longer "
        "or shorter, to see what the limit costs (--env numpy)",
    )
    escape: bool | None = opt(
        None,
        "--model: act with the stall escape (true: the card's, or the default where the card "
        "has none) or without it (false) instead of as the card says",
    )
    foresight: bool = opt(
        False,
        "reach suite: bound each time-out by a robot that knew every body's path and went "
        "round the cylinders and robots inside the walls (about 0.4 s a time-out; --env numpy)",
    )

    def __post_init__(self) -> None:
        if self.suite not in ("reach", "keep"):
            raise ConfigError(f"--suite must be reach or keep, got {self.suite!r}")
        if self.env not in ("numpy", "bullet"):
            raise ConfigError(f"--env must be numpy or bullet, got {self.env!r}")
        if self.episodes is not None and self.episodes < 1:
            raise ConfigError(f"--episodes must be >= 1, got {self.episodes}")
        if bool(self.model) == bool(self.policy):
            raise ConfigError("give exactly one of --model PATH or --policy " + "|".join(POLICIES))
        if self.policy and self.policy not in POLICIES:
            raise ConfigError(f"--policy must be one of {POLICIES}, got {self.policy!r}")
        if self.policy in ("heading", "tangent", "lead") and self.env == "bullet":
            raise ConfigError("--env bullet runs --model, --policy baseline or pursuit")
        if self.policy == "lead" and self.suite != "reach":
            raise ConfigError("--policy lead predicts the reach suite's random walk: --suite reach")
        if self.shield_gaps is not None:
            non_negative_metres(self.shield_gaps, "--shield-gaps")
            if self.env != "numpy":
                raise ConfigError("--shield-gaps applies to --env numpy")
            if self.policy in SHIELDLESS_POLICIES:
                raise ConfigError(
                    f"--shield-gaps applies to --model and --policy tangent|lead: "
                    f"--policy {self.policy} does not use the env's shield"
                )
        if self.max_steps is not None:
            if self.max_steps < 1:
                raise ConfigError(f"--max-steps must be >= 1, got {self.max_steps}")
            if self.suite != "reach" or self.env != "numpy":
                raise ConfigError("--max-steps applies to --suite reach with --env numpy")
        if self.polyline and self.suite != "keep":
            raise ConfigError("--polyline applies to --suite keep")
        if self.scene not in SCENES:
            raise ConfigError(f"--scene must be one of {tuple(SCENES)}, got {self.scene!r}")
        if self.scene != "full" and self.suite != "reach":
            raise ConfigError("--scene applies to --suite reach")
        if self.escape is not None and not self.model:
            raise ConfigError("--escape applies to --model")
        if self.ensemble and (not self.model or self.env != "numpy"):
            raise ConfigError("--ensemble applies to --model with --env numpy")
        for name in ("episodes_out", "paired_with", "foresight"):
            if getattr(self, name) and (self.suite != "reach" or self.env != "numpy"):
                flag = name.replace("_", "-")
                raise ConfigError(f"--{flag} applies to --suite reach with --env numpy")

    @property
    def episode_count(self) -> int:
        """Episodes (reach) or runs (keep): ``episodes``, or if not set :data:`DEFAULT_EPISODES`
        (:data:`BULLET_EPISODES` with ``env`` bullet)."""
        if self.episodes is not None:
            return self.episodes
        return BULLET_EPISODES if self.env == "bullet" else DEFAULT_EPISODES


POLICIES = ("baseline", "pursuit", "heading", "tangent", "lead")
"""The named policies of ``swarm eval --policy``."""

SHIELDLESS_POLICIES = ("baseline", "pursuit", "heading")
"""The named policies that do not act through the env's shield: the classical controller runs
its own safety filter, ``heading`` none, so ``--shield-gaps`` would change nothing of theirs."""

SCENES: dict[str, dict[str, int]] = {
    "full": {},
    "no-obstacles": {"n_obstacles": 0},
    "no-others": {"n_others": 0},
    "free": {"n_obstacles": 0, "n_others": 0},
}
"""``swarm eval --scene``: the reach suite's :class:`EnvConfig` overrides of each scene. A scene
without a part draws its episodes without it, so its starts are not the full suite's (and
``--paired-with`` pairs only runs of the same scene)."""


def model_train_config(card: Mapping[str, Any], suite: str) -> TrainConfig:
    """The run whose env a model is evaluated in on ``suite``: its card's state, encoding and
    shield (with walls where the card's shield has them: a card from before walls has none;
    closing the gaps its ``gaps`` names).

    Raises:
        ConfigError: the card's shield entry is malformed.
    """
    shield = bool(card.get("shield"))
    try:
        prediction = ShieldParams.from_card(card["shield"]) if shield else None
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"--model: card 'shield': {exc}") from None
    return TrainConfig(
        model=suite,
        state=card["state"],
        encoding=card["encoding"],
        shield=shield,
        shield_walls=prediction is not None and prediction.walls,
        shield_gaps=prediction.gaps if prediction is not None else 0.0,
        escape=card.get("escape") not in (None, False),
    )


ENSEMBLE_CARD_KEYS = ("model", "state", "encoding", "shield", "n_actions", "robot")
"""Entries of a model card that every model of an ensemble must share with ``--model``'s: its
task, its input (state, encoding, shield), its actions and the robot it was trained for."""


def _ensemble(paths: Sequence[str], card: dict[str, Any]) -> list[dict[str, NDArray[Any]]]:
    """The parameters of ``swarm eval --ensemble``'s models, each checked against ``card``."""
    from swarm.policy.modelio import ModelError, load_model

    out = []
    for path in paths:
        try:
            params, other = load_model(Path(path))
        except (ModelError, OSError) as exc:
            raise ConfigError(f"--ensemble: {exc}") from None
        for key in ENSEMBLE_CARD_KEYS:
            if other.get(key) != card.get(key):
                raise ConfigError(
                    f"--ensemble: {path} has {key} {other.get(key)!r}, --model {card.get(key)!r}"
                )
        out.append(params)
    return out


def run_eval(cfg: EvalConfig) -> dict[str, Any]:
    """``swarm eval``: the figures of a model (with its card) or a named policy on a suite.

    Returns ``policy`` (the model path, with ``--ensemble`` all the paths comma-separated, or
    the policy name), ``suite``, ``seed``, ``polyline`` (with one) and the suite's figures
    (:func:`evaluate_act`, or :func:`swarm.learn.bullet_eval.run_bullet` with ``env`` bullet).
    """
    from swarm.learn.setup import make_env
    from swarm.policy.modelio import ModelError, load_model

    episodes = cfg.episode_count
    act: ActFn
    runtime: Callable[[], Any]  # the policy as a follower runs it, for --env bullet
    if cfg.model:
        try:
            params, card = load_model(Path(cfg.model))
        except (ModelError, OSError) as exc:
            raise ConfigError(f"--model: {exc}") from None

        try:
            escape = EscapeParams.from_card(card.get("escape"))
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"--model: card 'escape': {exc}") from None
        if cfg.escape is not None:
            escape = (escape or EscapeParams()) if cfg.escape else None
        card = {**card, "escape": escape.card() if escape is not None else False}

        def runtime() -> Any:
            from swarm.policy.dqn import DQNPolicy

            return DQNPolicy((params, card))

        train = model_train_config(card, cfg.suite)
        act = greedy(params, train.shield, _ensemble(cfg.ensemble, card), escape)
        name = ",".join((cfg.model, *cfg.ensemble))
        robot = RobotSpec.from_card(card.get("robot"))  # the robot it was trained for
    else:
        assert cfg.policy is not None  # EvalConfig: exactly one of model and policy
        pursuit = BaselinePolicy(BaselineParams(intercept=False))
        policies: dict[str, ActFn] = {
            "baseline": lambda env, obs: baseline_actions(env),
            "pursuit": lambda env, obs: baseline_actions(env, pursuit),
            "heading": lambda env, obs: heading_to_target_actions(env),
            "tangent": lambda env, obs: tangent_actions(env),
            "lead": lambda env, obs: lead_actions(env),
        }
        train = TrainConfig(model=cfg.suite)
        act = policies[cfg.policy]
        name = cfg.policy
        robot = RobotSpec()
        params_b = BaselineParams(intercept=cfg.policy != "pursuit")

        def runtime() -> Any:
            return BaselinePolicy(params_b)

    if cfg.shield_gaps is not None:
        train = replace(train, shield_gaps=cfg.shield_gaps)
    polyline: Polyline = ()
    if cfg.polyline:
        arena = make_env(train, 1, 0, robot=robot).cfg
        polyline = load_polyline(cfg.polyline, arena.arena_width, arena.arena_height)
    if cfg.env == "bullet":
        from swarm.learn.bullet_eval import run_bullet

        keep_kw: dict[str, Any] = {}
        if cfg.suite == "keep":
            paths = (*KEEP_PATHS, "polyline") if polyline else KEEP_PATHS
            keep_kw = dict(max_steps=KEEP_STEPS, keep_paths=paths, keep_polyline=polyline)
        env = make_env(
            train,
            episodes,
            cfg.seed,
            robot=robot,
            reach_tolerance=1e-9,
            **keep_kw,
            **SCENES[cfg.scene],
        )
        tolerance = make_env(train, 1, 0, robot=robot).cfg.reach_tolerance
        result = run_bullet(env, [runtime() for _ in range(episodes)], cfg.seed, tolerance)
    elif cfg.suite == "reach":
        others = {p: ReachEpisodes.read_csv(Path(p)) for p in cfg.paired_with}  # fail early
        steps = {} if cfg.max_steps is None else {"max_steps": cfg.max_steps}
        env = make_env(train, episodes, cfg.seed, robot=robot, **steps, **SCENES[cfg.scene])
        result, table = reach_rollout(env, act, cfg.seed, foresight=cfg.foresight)
        if others:
            result.update(paired_figures(table, others))
        if cfg.episodes_out:
            table.write_csv(Path(cfg.episodes_out))
    else:
        result = evaluate_act(train, act, episodes, cfg.seed, polyline, robot=robot)
    return {
        "policy": name,
        "suite": cfg.suite,
        "seed": cfg.seed,
        **({"polyline": cfg.polyline} if polyline else {}),
        **({"scene": cfg.scene} if cfg.scene != "full" else {}),
        **({"max_steps": cfg.max_steps} if cfg.max_steps is not None else {}),
        **({"shield_gaps": cfg.shield_gaps} if cfg.shield_gaps is not None else {}),
        **({"escape": cfg.escape} if cfg.escape is not None else {}),
        **result,
    }


def figures_text(figures: dict[str, Any]) -> str:
    """The figures of :func:`run_eval` on one line: ``key=value`` pairs, floats to 4 places."""
    return " ".join(
        f"{k}={v:.4f}" if isinstance(v, float) else f"{k}={v}" for k, v in figures.items()
    )
