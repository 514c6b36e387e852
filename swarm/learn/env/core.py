""":class:`FormationEnv`: n formation episodes stepped at once (see :mod:`swarm.learn.env`).

The env owns the episodes' true state (:class:`~swarm.learn.env.state.WorldState`), its three
random streams and the episode bookkeeping; it delegates the episode starts to
:mod:`~swarm.learn.env.scenarios`, the motion to :mod:`~swarm.learn.env.motion` and what the
followers sense to :mod:`~swarm.learn.env.sensing`. The step applies the collision and success
rules and the rewards (:mod:`swarm.learn.rewards`).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm.geometry import HEADINGS, N_ACTIONS
from swarm.learn.env.config import (
    OUTSIDE,
    WALK,
    BoolArray,
    EnvConfig,
    FloatArray,
    IntArray,
)
from swarm.learn.env.motion import LeaderPaths, move_leader, move_robots, others_command
from swarm.learn.env.scenarios import ScenarioSampler
from swarm.learn.env.sensing import Sensing
from swarm.learn.env.state import WorldState
from swarm.learn.rewards import (
    paper_keeping_reward,
    paper_reaching_reward,
    shaped_keeping_reward,
    shaped_reward,
)
from swarm.policy.base import Observation, PolicyMode, build_observation
from swarm.policy.features import two_nearest
from swarm.trajectory import PolylineBatch

__all__ = ["FormationEnv"]

_START_FIELDS = dataclasses.fields(WorldState)
"""Every field of an episode start: arrays whose first axis is the episode."""


class FormationEnv:
    """Vectorised formation environment (see :mod:`swarm.learn.env`).

    Attributes:
        cfg: the configuration.
        n_envs, num_envs: number of parallel episodes.
        observation_size: length of one observation (8 or 10, 12 or 14 in the ``unit``
            encoding; 8 more with ``cfg.shield``).
        n_actions: number of actions (8).
        mask_columns: the observation's last columns that are the shield's mask, each 0.0 or
            1.0 (8 with ``cfg.shield``, else 0): an actor sends them as bits.
    """

    def __init__(self, cfg: EnvConfig) -> None:
        self.cfg = cfg
        self.n_envs = cfg.n_envs
        self.num_envs = cfg.n_envs
        self.n_actions = N_ACTIONS
        self.mode: PolicyMode = cfg.task
        self._seed(cfg.seed)
        n, m, k = self.n_envs, cfg.n_others, cfg.n_obstacles
        polyline = PolylineBatch(cfg.keep_polyline) if "polyline" in cfg.keep_paths else None
        self._paths = LeaderPaths(cfg.leader_speed, polyline)
        self._scenarios = ScenarioSampler(cfg, self._paths)
        self._cmd_table = HEADINGS * cfg.robot.speed
        self._w = WorldState.empty(n, m, k, cfg.robot.radius)
        self._steps = np.zeros(n, dtype=np.int64)
        self._return = np.zeros(n)
        self._sensing = Sensing(cfg, n, 1 + m + k)
        self.observation_size = self._sensing.observation_size
        self.mask_columns = self._sensing.mask_columns
        self._started = False

    # -------------------------------------------------------------------------------------------
    # Read-only views of the true state (world frame) and of what the follower sees
    # -------------------------------------------------------------------------------------------

    @property
    def leader_position(self) -> FloatArray:
        """Leader positions, (n, 2) [m, world frame]."""
        return self._w.bodies[:, 0].copy()

    @property
    def leader_velocity(self) -> FloatArray:
        """Leader velocities, (n, 2) [m/s, world frame]."""
        return self._w.leader_vel.copy()

    @property
    def follower_position(self) -> FloatArray:
        """Follower positions, (n, 2) [m, world frame]."""
        return self._w.follower.copy()

    @property
    def follower_velocity(self) -> FloatArray:
        """Follower velocities, (n, 2) [m/s, world frame]."""
        return self._w.vel[:, 0].copy()

    @property
    def offset(self) -> FloatArray:
        """Formation offsets of the followers from their leaders, (n, 2) [m, world frame]."""
        return self._w.offset.copy()

    @property
    def episode_steps(self) -> NDArray[np.int64]:
        """Steps taken so far in each env's current episode, (n,) (0: it has just begun)."""
        return self._steps.copy()

    @property
    def target_position(self) -> FloatArray:
        """Target points (leader + offset), (n, 2) [m, world frame]."""
        return self._w.bodies[:, 0] + self._w.offset

    @property
    def target_distance(self) -> FloatArray:
        """True follower-to-target distances, (n,) [m]."""
        t = self._w.bodies[:, 0] + self._w.offset - self._w.follower
        return np.hypot(t[:, 0], t[:, 1])

    @property
    def bodies(self) -> tuple[FloatArray, FloatArray, BoolArray, BoolArray]:
        """Every body but the follower: ``(positions (n, B, 2) [m], radii (n, B) [m],
        present (n, B), static (n, B))``; row 0 is the leader, then ``n_others`` robots, then
        ``n_obstacles`` cylinders (absent ones are not ``present``)."""
        w = self._w
        return w.bodies.copy(), w.radii.copy(), w.active.copy(), w.static.copy()

    @property
    def raw_features(self) -> FloatArray:
        """The current raw states (before :func:`encode`), (n, 8 | 10) [m, m/s, world frame]."""
        return self._sensing.raw.copy()

    @property
    def others_velocity(self) -> FloatArray:
        """Velocities of the other robots, (n, n_others, 2) [m/s, world frame]."""
        return self._w.vel[:, 1:].copy()

    def place_follower(self, i: int, position: ArrayLike, velocity: ArrayLike) -> None:
        """Put follower ``i`` at ``position`` [m] with ``velocity`` [m/s] (world frame) before
        the next step: the env then scripts the other bodies around a follower simulated
        elsewhere (:mod:`swarm.learn.bullet_eval`). Its observation is not recomputed."""
        self._w.follower[i] = np.asarray(position, dtype=np.float64).reshape(2)
        self._w.vel[i, 0] = np.asarray(velocity, dtype=np.float64).reshape(2)

    @property
    def action_mask(self) -> BoolArray:
        """The shield's safe headings now, (n, 8) bool (all True without ``cfg.shield``)."""
        return self._sensing.mask.copy()

    @property
    def last_obs(self) -> NDArray[np.float32]:
        """The latest observation returned by :meth:`reset` or :meth:`step`, (n, d)."""
        return self._sensing.obs.copy()

    # -------------------------------------------------------------------------------------------
    # Gymnasium vector-env API
    # -------------------------------------------------------------------------------------------

    def reset(self, seed: int | None = None) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Start a new episode in every environment.

        Args:
            seed: reseeds the environment's generator (None: continue its stream; the first
                stream comes from ``cfg.seed``).

        Returns:
            ``(obs (n, d) float32, info)`` with ``info["target_distance"]`` (n,) [m] and
            ``info["episode_steps"]`` (n,) zeros.
        """
        if seed is not None:
            self._seed(seed)
        self._sensing.rewind()
        self._reset_envs(np.arange(self.n_envs))
        self._started = True
        info: dict[str, Any] = {
            "target_distance": self.target_distance,
            "episode_steps": self._steps.copy(),
        }
        return self._sensing.obs.copy(), info

    def close(self) -> None:
        """Nothing to release (Gymnasium compatibility)."""

    def _seed(self, seed: int) -> None:
        """Three independent streams: episode starts, motion noise (leader and walking robots)
        and per-step sensing noise. The last two draw the same amounts every step whatever the
        policy does, so two policies run from the same seed meet identical first episodes."""
        starts, motion, sensing = np.random.SeedSequence(seed).spawn(3)
        self._rng = np.random.default_rng(starts)
        self._rng_motion = np.random.default_rng(motion)
        self._rng_sense = np.random.default_rng(sensing)
        self._pool: WorldState | None = None
        self._pool_at = 0

    def step(
        self, actions: ArrayLike
    ) -> tuple[NDArray[np.float32], NDArray[np.float32], BoolArray, BoolArray, dict[str, Any]]:
        """Apply one action per environment for ``cfg.robot.dt`` seconds.

        Args:
            actions: (n,) integer action indices 0..7 (heading ``action * pi/4``).

        Returns:
            ``(obs, reward, terminated, truncated, info)``: ``obs`` (n, d) float32, the first
            observation of the next episode where one ended (auto-reset); ``reward`` (n,)
            float32; ``terminated`` (n,) bool (reached or collided); ``truncated`` (n,) bool
            (step limit, not terminated). ``info``: ``final_obs`` (n, d) float32, the
            observation after this step before any reset (equal to ``obs`` where nothing
            ended; bootstrap from it), ``_final_obs`` (n,) bool (the episode ended),
            ``target_position`` and ``follower_position`` (n, 2) [m, world frame] after this
            step, before any reset (where an episode ended, the properties of the same names
            already hold the next episode's), ``success``, ``collision`` (n,) bool,
            ``wall_collision`` (n,) bool (the collisions in which the follower touched a
            wall; a shield without
            ``shield_walls`` predicts only the sensed bodies), ``episode_steps`` (n,) int
            (steps of the episode this step belonged to), ``episode_return`` (n,) float, and
            ``target_distance`` (n,) [m] after this step, before any reset.
        """
        if not self._started:
            raise RuntimeError("call reset() before step()")
        cfg, w = self.cfg, self._w
        a = np.asarray(actions)
        if a.shape != (self.n_envs,) or not np.issubdtype(a.dtype, np.integer):
            raise ValueError(f"actions must be ({self.n_envs},) integers, got {a.shape} {a.dtype}")
        if a.min() < 0 or a.max() >= N_ACTIONS:
            raise ValueError(f"actions must be in 0..{N_ACTIONS - 1}")
        leader = w.bodies[:, 0]
        pre_target = leader + w.offset - w.follower
        prev_d = np.hypot(pre_target[:, 0], pre_target[:, 1])
        paper: FloatArray | None = None
        if cfg.reward == "paper":
            if cfg.task == "reach":
                near, near_ok = self._true_nearest()
                paper = paper_reaching_reward(pre_target, near, a, near_ok)
            else:
                paper = paper_keeping_reward(pre_target, a)

        move_leader(cfg, w, self._paths, self._rng_motion)
        follower_cmd = self._cmd_table[a]
        move_robots(cfg, w, follower_cmd, others_command(cfg, w, self._rng_motion))

        leader = w.bodies[:, 0]
        f = w.follower
        target = leader + w.offset - f
        d = np.hypot(target[:, 0], target[:, 1])
        rel = w.bodies - f[:, None, :]
        centre = np.hypot(rel[..., 0], rel[..., 1])
        r = cfg.robot.radius
        hit = np.any(w.active & (centre < w.radii + r), axis=1)
        wall = (
            (f[:, 0] < r)
            | (f[:, 0] > cfg.arena_width - r)
            | (f[:, 1] < r)
            | (f[:, 1] > cfg.arena_height - r)
        )
        collided = hit | wall
        if cfg.task == "reach":
            reached = (d < cfg.reach_tolerance) & ~collided
            terminated = collided | reached
        else:
            reached = np.zeros(self.n_envs, dtype=bool)
            terminated = collided
        if paper is not None:
            reward = paper
        elif cfg.task == "reach":
            reward = shaped_reward(prev_d, d, collided, reached, cfg.shaped)
        else:
            reward = shaped_keeping_reward(prev_d, d, collided, cfg.shaped)
        self._steps += 1
        self._return += reward
        truncated = (self._steps >= cfg.max_steps) & ~terminated
        done = terminated | truncated
        success = reached if cfg.task == "reach" else truncated

        self._sensing.sense(slice(None), rel, w, self._rng_sense)
        self._sensing.observe(slice(None), w)
        final_obs = self._sensing.obs.copy()
        info: dict[str, Any] = {
            "final_obs": final_obs,
            "_final_obs": done,
            "success": success,
            "collision": collided,
            "wall_collision": wall,
            "episode_steps": self._steps.copy(),
            "episode_return": self._return.copy(),
            "target_distance": d,
            "target_position": leader + w.offset,
            "follower_position": f.copy(),
        }
        if done.any():
            self._reset_envs(np.flatnonzero(done))
        return self._sensing.obs.copy(), reward.astype(np.float32), terminated, truncated, info

    def set_layout(
        self,
        i: int,
        *,
        leader: ArrayLike,
        offset: ArrayLike,
        follower: ArrayLike,
        others: ArrayLike = (),
        obstacles: ArrayLike = (),
        leader_heading: float = 0.0,
        follower_velocity: ArrayLike = (0.0, 0.0),
    ) -> NDArray[np.float32]:
        """Restart episode ``i`` from a hand-made layout (tests, scenario files).

        Args:
            i: environment index.
            leader: leader position, (2,) [m, world frame]; it then random-walks from heading
                ``leader_heading`` [rad] (also in ``keep``).
            offset: formation offset of the follower, (2,) [m].
            follower: follower position, (2,) [m].
            others: other robots' positions, (j, 2) [m], j <= n_others; each holds its place
                relative to the leader as its slot.
            obstacles: cylinders, rows (x, y, radius), (k, 3) [m], k <= n_obstacles.
            follower_velocity: the follower's initial velocity, (2,) [m/s].

        Returns:
            The episode's first observation, (d,) float32 (also in :attr:`last_obs`).
        """
        if not self._started:
            raise RuntimeError("call reset() before set_layout()")
        cfg, w = self.cfg, self._w
        m, k = w.n_others, w.n_obstacles
        lead = np.asarray(leader, dtype=np.float64).reshape(2)
        oth = np.asarray(others, dtype=np.float64).reshape(-1, 2)
        obst = np.asarray(obstacles, dtype=np.float64).reshape(-1, 3)
        if len(oth) > m or len(obst) > k:
            raise ValueError(f"at most {m} other robots and {k} obstacles")
        w.bodies[i] = OUTSIDE
        w.radii[i] = cfg.robot.radius
        w.active[i] = False
        w.active[i, 0] = True
        w.bodies[i, 0] = lead
        w.bodies[i, 1 : 1 + len(oth)] = oth
        w.active[i, 1 : 1 + len(oth)] = True
        w.others_slot[i] = np.arange(m) < len(oth)
        w.others_offset[i] = 0.0
        w.others_offset[i, : len(oth)] = oth - lead
        k0 = 1 + m
        w.bodies[i, k0 : k0 + len(obst)] = obst[:, :2]
        w.radii[i, k0 : k0 + len(obst)] = obst[:, 2]
        w.active[i, k0 : k0 + len(obst)] = True
        off = np.asarray(offset, dtype=np.float64).reshape(2)
        w.offset[i] = off
        w.follower[i] = np.asarray(follower, dtype=np.float64).reshape(2)
        w.vel[i] = 0.0
        w.vel[i, 0] = np.asarray(follower_velocity, dtype=np.float64).reshape(2)
        lvel = cfg.leader_speed * np.array([math.cos(leader_heading), math.sin(leader_heading)])
        w.leader_vel[i] = lvel
        w.leader_heading[i] = leader_heading
        arena = np.array([cfg.arena_width, cfg.arena_height])
        lo = cfg.wall_margin + np.maximum(0.0, -off)
        w.leader_lo[i] = lo
        w.leader_hi[i] = np.maximum(arena - cfg.wall_margin - np.maximum(0.0, off), lo)
        w.path_kind[i] = WALK
        self._steps[i] = 0
        self._return[i] = 0.0
        rows = np.array([i])
        self._sensing.start(rows, lvel, cfg.task == "keep")
        self._sensing.sense(
            rows, w.bodies[rows] - w.follower[rows][:, None, :], w, self._rng, fill=True
        )
        self._sensing.observe(rows, w)
        return self._sensing.obs[i].copy()

    # -------------------------------------------------------------------------------------------
    # The runtime's slow path
    # -------------------------------------------------------------------------------------------

    def observations(self) -> list[Observation]:
        """What every follower sees now, as runtime :class:`Observation` objects.

        Built with :func:`build_observation` from the same (noisy, delayed) measurements as the
        observation vector: bodies in the order leader, other robots, cylinders (missing ones
        left out), the leader as ``reference_index`` 0 with the estimated reference velocity,
        the follower's true velocity as its own velocity (the runtime models it from its
        commands), mode ``reach`` or ``keep`` (the task), the env's robot spec, and with the
        shield's walls the arena's walls as the shield saw them.
        """
        w, s = self._w, self._sensing
        walls = self.cfg.shield and self.cfg.shield_walls
        out: list[Observation] = []
        for i in range(self.n_envs):
            vis = s.cur_vis[i]
            rel = s.cur_rel[i]
            out.append(
                build_observation(
                    rel[0],
                    w.offset[i],
                    rel[vis],
                    w.radii[i][vis],
                    static=w.static[i][vis],
                    reference_index=0,
                    reference_velocity=s.cur_vel[i],
                    own_velocity=w.vel[i, 0],
                    mode=self.mode,
                    robot=self.cfg.robot,
                    walls=s.cur_walls[i] if walls else None,
                )
            )
        return out

    # -------------------------------------------------------------------------------------------
    # Internals
    # -------------------------------------------------------------------------------------------

    def _true_nearest(self) -> tuple[FloatArray, BoolArray]:
        """The two nearest bodies by true surface distance: vectors (n, 2, 2) [m] and whether
        they exist (n, 2)."""
        w = self._w
        rel = w.bodies - w.follower[:, None, :]
        idx, ok = two_nearest(rel, w.radii, w.active)
        near = np.take_along_axis(rel, idx[..., None], axis=1)
        return near, ok

    def _starts(self, count: int) -> WorldState:
        """The next ``count`` episode starts: from the pool (refilled ``n_envs`` at a time from
        the episode-start stream) with ``cfg.start_pool``, else drawn now."""
        if not self.cfg.start_pool:
            return self._scenarios.draw(self._rng, count)
        parts, left = [], count
        while left:
            if self._pool is None or self._pool_at >= self.n_envs:
                self._pool, self._pool_at = self._scenarios.draw(self._rng, self.n_envs), 0
            take = min(left, self.n_envs - self._pool_at)
            rows = slice(self._pool_at, self._pool_at + take)
            parts.append({f.name: getattr(self._pool, f.name)[rows] for f in _START_FIELDS})
            self._pool_at += take
            left -= take
        if len(parts) == 1:
            return WorldState(**{k: v.copy() for k, v in parts[0].items()})
        return WorldState(**{k: np.concatenate([p[k] for p in parts]) for k in parts[0]})

    def _reset_envs(self, idx: IntArray) -> None:
        """Start new episodes in envs ``idx`` (state, sensing, delay line, observation); every
        draw comes from the episode-start stream."""
        w, start = self._w, self._starts(len(idx))
        for f in dataclasses.fields(start):  # the new episodes' rows of the world state
            getattr(w, f.name)[idx] = getattr(start, f.name)
        self._steps[idx] = 0
        self._return[idx] = 0.0
        self._sensing.randomize(idx, self._rng)
        self._sensing.start(idx, start.leader_vel, self.cfg.task == "keep")
        rel = start.bodies - start.follower[:, None, :]
        self._sensing.sense(idx, rel, w, self._rng, fill=True)
        self._sensing.observe(idx, w)
