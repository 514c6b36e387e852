"""What the followers of a :class:`~swarm.learn.env.FormationEnv` sense, and their observations.

Each body is sensed as a vector from the follower [m, world frame]. With sensing errors each
vector's bearing gets Gaussian noise of std ``bearing_noise`` [rad] and its distance
``distance_noise`` [m] (``|d + noise|``); each entry but the leader's is missing with probability
``dropout``; the follower sees the measurement of ``delay_steps`` control steps ago. The
reference velocity is estimated as the runtime's :class:`~swarm.follower.FollowerController`
does with ``--reference-filter lowpass``, ``(r1 - r0 + own displacement) / dt`` low-pass
filtered with ``velocity_filter_tau``; the runtime's default Kalman filter of the reference
(:mod:`swarm.control.reference`) is not modelled here, nor its prediction of a missed
reference (the leader's entry is never dropped here).
The measurements then become the raw state (:func:`swarm.policy.features.raw_features`), the
network input (:func:`~swarm.policy.features.encode`) and, with ``shield``, the shield's mask
(:func:`swarm.policy.shield.shield_masks`, compiled by :mod:`swarm.learn.env.jit` where numba
is installed). With ``shield_walls`` the shield is also told the arena's four walls as seen
from the follower's position at the time of the measurement (the same delay, no noise: the
runtime's tracker knows the arena and the follower's pose).
"""

from __future__ import annotations

import math

import numpy as np

from swarm.geometry import N_ACTIONS
from swarm.learn.env.config import EnvConfig, FloatArray, IntArray
from swarm.learn.env.jit import observe_unit, shield_masks
from swarm.learn.env.state import WorldState
from swarm.policy.features import encode, encoded_size, raw_features, state_size
from swarm.policy.shield import arena_walls, with_mask

Rows = slice | IntArray
"""Which episodes: ``slice(None)`` (all) or an index array."""


class Sensing:
    """Measurements, their delay line and the observations of ``n`` followers.

    Attributes (read them, never write):
        observation_size: length of one observation (the encoded state, then with ``shield``
            its 8 mask entries).
        mask_columns: how many of its last columns are the mask (8 with ``shield``, else 0).
        cur_rel, cur_vis, cur_vel: the measurement each follower sees now (delayed): vectors
            to the bodies (n, B, 2) [m, world frame], which are sensed (n, B), the reference
            velocity estimate (n, 2) [m/s].
        raw: the raw states, (n, 8 | 10) [m, m/s].
        mask: the shield's safe headings, (n, 8) bool (all True without ``shield``).
        obs: the observations, (n, observation_size) float32.
    """

    def __init__(self, cfg: EnvConfig, n: int, n_bodies: int) -> None:
        self.cfg = cfg
        b = n_bodies
        self.mask_columns = N_ACTIONS if cfg.shield else 0
        self.observation_size = encoded_size(cfg.state, cfg.encoding) + self.mask_columns
        self.bearing_std = np.full(n, cfg.bearing_noise)
        self.distance_std = np.full(n, cfg.distance_noise)
        self.dropout = np.full(n, cfg.dropout)
        self.delay = np.full(n, cfg.delay_steps, dtype=np.int64)
        self._noisy = cfg.bearing_noise > 0 or cfg.distance_noise > 0
        depth = cfg.delay_steps + 1
        self._buf_rel = np.zeros((depth, n, b, 2))
        self._buf_vis = np.zeros((depth, n, b), dtype=bool)
        self._buf_vel = np.zeros((depth, n, 2))
        self._buf_pos = np.zeros((depth, n, 2))  # the follower's position when measured
        self._ptr = 0
        self._ref_prev = np.zeros((n, 2))
        self._follower_prev = np.zeros((n, 2))
        self._vel_est = np.zeros((n, 2))
        self._vel_init = np.zeros(n, dtype=bool)
        self._beta = 1.0 - math.exp(-cfg.robot.dt / cfg.velocity_filter_tau)
        self._n = n
        self.cur_rel = np.zeros((n, b, 2))
        self.cur_vis = np.zeros((n, b), dtype=bool)
        self.cur_vel = np.zeros((n, 2))
        self.cur_walls = np.zeros((n, 4, 2))
        self.raw = np.zeros((n, state_size(cfg.state)))
        self.mask = np.ones((n, N_ACTIONS), dtype=bool)
        self.obs = np.zeros((n, self.observation_size), dtype=np.float32)

    def rewind(self) -> None:
        """Restart the delay line's write pointer (a reset of every episode)."""
        self._ptr = 0

    def randomize(self, idx: IntArray, rng: np.random.Generator) -> None:
        """With ``randomize_sensing``, draw the noise stds, dropout and delay of the new
        episodes ``idx`` from ``rng`` (the episode-start stream); else nothing."""
        cfg = self.cfg
        if cfg.randomize_sensing:
            count = len(idx)
            self.bearing_std[idx] = rng.uniform(0.0, cfg.bearing_noise, size=count)
            self.distance_std[idx] = rng.uniform(0.0, cfg.distance_noise, size=count)
            self.dropout[idx] = rng.uniform(0.0, cfg.dropout, size=count)
            self.delay[idx] = rng.integers(0, cfg.delay_steps + 1, size=count)

    def start(self, idx: Rows, leader_vel: FloatArray, keep: bool) -> None:
        """New episodes in ``idx``: the reference-velocity estimate starts settled at
        ``leader_vel`` (k, 2) [m/s] when ``keep`` (a follower that has just reached its
        target), else at zero until the second measurement."""
        self._vel_est[idx] = leader_vel if keep else 0.0
        self._vel_init[idx] = keep

    def sense(
        self,
        idx: Rows,
        rel: FloatArray,
        w: WorldState,
        rng: np.random.Generator,
        fill: bool = False,
    ) -> None:
        """Measure the true vectors ``rel`` (k, B, 2) [m] of envs ``idx``, update the reference
        velocity estimate and push the measurement into the delay line (all slots when
        ``fill``: a new episode, whose noise comes from the episode-start stream ``rng``; else
        ``rng`` is the per-step sensing stream)."""
        if self._noisy:
            dist = np.hypot(rel[..., 0], rel[..., 1])
            bearing = np.arctan2(rel[..., 1], rel[..., 0])
            bs = self.bearing_std[idx][:, None]
            ds = self.distance_std[idx][:, None]
            bearing = bearing + bs * rng.standard_normal(bearing.shape)
            dist = np.abs(dist + ds * rng.standard_normal(dist.shape))
            rel = np.stack([dist * np.cos(bearing), dist * np.sin(bearing)], axis=-1)
        vis = w.active[idx].copy()
        if self.cfg.dropout > 0:
            keep = rng.random((vis.shape[0], vis.shape[1] - 1)) >= self.dropout[idx][:, None]
            vis[:, 1:] &= keep
        ref = rel[:, 0]
        if not fill:
            own = w.follower[idx] - self._follower_prev[idx]
            raw = (ref - self._ref_prev[idx] + own) / self.cfg.robot.dt
            est = self._vel_est[idx]
            init = self._vel_init[idx][:, None]
            self._vel_est[idx] = np.where(init, est + self._beta * (raw - est), raw)
            self._vel_init[idx] = True
        self._ref_prev[idx] = ref
        self._follower_prev[idx] = w.follower[idx]
        if fill:
            self._buf_rel[:, idx] = rel
            self._buf_vis[:, idx] = vis
            self._buf_vel[:, idx] = self._vel_est[idx]
            self._buf_pos[:, idx] = w.follower[idx]
        else:
            depth = self.cfg.delay_steps + 1
            self._ptr = (self._ptr + 1) % depth
            self._buf_rel[self._ptr] = rel
            self._buf_vis[self._ptr] = vis
            self._buf_vel[self._ptr] = self._vel_est
            self._buf_pos[self._ptr] = w.follower

    def observe(self, idx: Rows, w: WorldState) -> None:
        """Set what envs ``idx`` see (the delayed measurement), their raw features, shield
        mask and observation."""
        cfg = self.cfg
        depth = cfg.delay_steps + 1
        if depth == 1:
            rel, vis, vel = self._buf_rel[0, idx], self._buf_vis[0, idx], self._buf_vel[0, idx]
            pos = self._buf_pos[0, idx]
        elif not cfg.randomize_sensing:
            slot = (self._ptr - cfg.delay_steps) % depth
            rel, vis, vel, pos = (
                self._buf_rel[slot, idx],
                self._buf_vis[slot, idx],
                self._buf_vel[slot, idx],
                self._buf_pos[slot, idx],
            )
        else:
            envs = np.arange(self._n)[idx]
            slots = (self._ptr - self.delay[envs]) % depth
            rel, vis, vel, pos = (
                self._buf_rel[slots, envs],
                self._buf_vis[slots, envs],
                self._buf_vel[slots, envs],
                self._buf_pos[slots, envs],
            )
        self.cur_rel[idx] = rel
        self.cur_vis[idx] = vis
        self.cur_vel[idx] = vel
        mask = None
        if cfg.shield:
            robot = cfg.robot
            walls = None
            if cfg.shield_walls:
                walls = arena_walls(pos, cfg.arena_width, cfg.arena_height)
                self.cur_walls[idx] = walls
            mask = shield_masks(
                rel,
                w.radii[idx],
                vis,
                w.static[idx],
                vel,
                w.vel[idx, 0],
                dt=robot.dt,
                speed=robot.speed,
                safety_distance=robot.safety_distance,
                robot_radius=robot.radius,
                params=cfg.shield_params,
                walls=walls,
                target=rel[:, 0] + w.offset[idx] if cfg.shield_gaps > 0 else None,
            )
            self.mask[idx] = mask
        fast = (
            observe_unit(rel, vis, w.radii[idx], w.offset[idx], vel, cfg.state, mask)
            if cfg.encoding == "unit"
            else None
        )
        if fast is not None:
            self.raw[idx], self.obs[idx] = fast
            return
        raw = raw_features(rel, vis, w.radii[idx], w.offset[idx], vel, cfg.state)
        self.raw[idx] = raw
        if mask is not None:
            self.obs[idx] = with_mask(encode(raw, cfg.encoding), mask)
        else:
            self.obs[idx] = encode(raw, cfg.encoding)
