"""``swarm eval --env bullet``: the evaluation suites in the PyBullet world, in one process.

Each episode of the numpy suite (the same seed gives the same starts: leader, follower, other
robots, cylinders, formation offset) is rebuilt as a :class:`swarm.sim.world.World` (robots as
spheres on their own velocity loops, contacts counted by PyBullet). The numpy environment keeps
running alongside as the *script* of everything but the follower: its leader path and other
robots' motion are what the world's leader and robots are commanded to follow (their numpy
velocity plus a position correction towards the numpy position), and its follower is put where
the world's follower is before every step, so that the scripted robots react to the real one.

The follower is the policy under test, as in the runtime: at every control period (20 Hz) it sees an
:class:`~swarm.policy.base.Observation` built from the world's positions (true sensing; the
reference velocity estimated from consecutive measurements and low-pass filtered as the follower
does; the arena's walls, as the tracker tells them), acts, and the world runs that command for one
control period of physics steps.

Outcomes use the world: success when the follower is within the reach tolerance of the world
leader's position plus the offset, collision on any PyBullet contact of the follower (robot,
cylinder or wall; also when the numpy script itself sees one), time-out at the step limit.
Keeping errors are the world follower's distances to its target. Slower than the numpy suite
(about a second per reach episode), so the default is a small number of episodes.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

from swarm.config import ArenaConfig, SimConfig
from swarm.geometry import HEADINGS
from swarm.learn.env import FormationEnv
from swarm.policy.base import Observation, Policy, build_observation
from swarm.policy.shield import arena_walls

PHYSICS_HZ = 240.0
"""Physics rate of the evaluation worlds [Hz]: 12 physics steps per 20 Hz control period."""

TRACKING_GAIN = 1.0
"""Position correction of the scripted robots towards their numpy positions [1/s]: weak, so that
their speed stays the script's (a gain of 5 made the world's leader surge by up to 0.06 m/s
after every turn of its random walk, and doubled the keeping error on random paths)."""

FOLLOWER = "follower"


@contextlib.contextmanager
def _quiet_stdout() -> Iterator[None]:
    """Send file descriptor 1 to /dev/null meanwhile (PyBullet's C code prints ``argv[0]=``
    on every connect, which would break ``--json`` output)."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def _world_of(env: FormationEnv, i: int) -> Any:
    from swarm.sim.world import World

    cfg = env.cfg
    pos, radii, present, static = env.bodies
    cylinders = [
        f"{pos[i, j, 0]:.6f},{pos[i, j, 1]:.6f},{radii[i, j]:.6f}"
        for j in range(pos.shape[1])
        if present[i, j] and static[i, j]
    ]
    arena = ArenaConfig(
        arena_width=cfg.arena_width,
        arena_height=cfg.arena_height,
        obstacles=";".join(cylinders),
    )
    r = cfg.robot.radius
    lo, hi = np.array([r, r]), np.array([cfg.arena_width - r, cfg.arena_height - r])

    def inside(p: np.ndarray) -> bool:
        return bool(np.all(p >= lo) and np.all(p <= hi))

    spawn = {
        FOLLOWER: tuple(np.clip(env.follower_position[i], lo, hi)),
        "leader": tuple(np.clip(pos[i, 0], lo, hi)),
    }
    for j in range(1, 1 + cfg.n_others):
        if present[i, j] and inside(pos[i, j]):  # a slot beyond a wall: no robot there
            spawn[f"robot{j}"] = tuple(pos[i, j])
    sim = SimConfig(physics_hz=PHYSICS_HZ, realtime=False)
    return World(arena, sim, spawn, cfg.robot)


def run_bullet(
    env: FormationEnv, policies: Sequence[Policy], seed: int, reach_tolerance: float = 0.05
) -> dict[str, Any]:
    """Run the first episode of every env of ``env`` in its own PyBullet world.

    ``policies``: one per episode (they may keep state). ``reach_tolerance`` [m]: success
    radius in the world (give ``env`` a tiny one of its own, so that the script does not end an
    episode by reaching). Returns the figures of the numpy suite
    (:func:`swarm.learn.evaluate.run_reach` / :func:`~swarm.learn.evaluate.run_keep`: rates,
    steps, keeping errors) and ``env: "bullet"``.
    """
    cfg = env.cfg
    keep = cfg.task == "keep"
    n = env.n_envs
    env.reset(seed=seed)
    offset = env.offset
    _, radii, present, static = env.bodies
    with _quiet_stdout():
        worlds = [_world_of(env, i) for i in range(n)]
    substeps = max(1, round(cfg.robot.dt * PHYSICS_HZ))
    outcome = np.zeros(n, dtype=np.int8)  # 0 running, 1 success, 2 collision, 3 time-out
    steps = np.zeros(n, dtype=np.int64)
    walls = np.zeros(n, dtype=bool)  # the follower touched a wall
    errors: list[float] = []
    beta = 1.0 - math.exp(-cfg.robot.dt / cfg.velocity_filter_tau)
    vel_est = env.leader_velocity if keep else np.zeros((n, 2))
    est_init = np.full(n, keep)
    ref_prev = np.zeros((n, 2))
    own_prev = np.zeros((n, 2))
    mode = "keep" if keep else "reach"
    try:
        for t in range(cfg.max_steps):
            actions = np.zeros(n, dtype=np.int64)
            f_pos = np.zeros((n, 2))
            f_vel = np.zeros((n, 2))
            for i in np.flatnonzero(outcome == 0):
                world = worlds[i]
                states = world.states()
                me = states[FOLLOWER]
                f_pos[i], f_vel[i] = (me.x, me.y), (me.vx, me.vy)
                names = [r for r in world.robots if r != FOLLOWER]  # leader first
                robots = np.array([(states[r].x, states[r].y) for r in names]) - f_pos[i]
                cols = [0] + [int(r[5:]) for r in names[1:]]
                k0 = 1 + cfg.n_others
                cyl = [j for j in range(k0, radii.shape[1]) if present[i, j]]
                cyl_rel = env.bodies[0][i, cyl] - f_pos[i] if cyl else np.zeros((0, 2))
                ref = robots[0]
                if t > 0:
                    raw = (ref - ref_prev[i] + f_pos[i] - own_prev[i]) / cfg.robot.dt
                    est = vel_est[i]
                    vel_est[i] = est + beta * (raw - est) if est_init[i] else raw
                    est_init[i] = True
                ref_prev[i], own_prev[i] = ref, f_pos[i]
                obs: Observation = build_observation(
                    ref,
                    offset[i],
                    np.concatenate([robots, cyl_rel]),
                    np.concatenate([radii[i, cols], radii[i, cyl]]),
                    static=np.concatenate([static[i, cols], static[i, cyl]]),
                    reference_index=0,
                    reference_velocity=vel_est[i],
                    own_velocity=f_vel[i],
                    mode=mode,  # type: ignore[arg-type]
                    robot=cfg.robot,
                    walls=arena_walls(f_pos[i], cfg.arena_width, cfg.arena_height)[0],
                )
                actions[i] = policies[int(i)].act(obs)
                env.place_follower(int(i), f_pos[i], f_vel[i])
            _, _, terminated, _, _ = env.step(actions)
            lead_p, lead_v = env.leader_position, env.leader_velocity
            pos_np = env.bodies[0]
            vel_np = env.others_velocity
            for i in np.flatnonzero(outcome == 0):
                world = worlds[i]
                now = world.time
                u = HEADINGS[actions[i]] * cfg.robot.speed
                world.set_command(FOLLOWER, float(u[0]), float(u[1]), now)
                states = world.states()
                for name in world.robots:
                    if name == FOLLOWER:
                        continue
                    j = 0 if name == "leader" else int(name[5:])
                    want_p = lead_p[i] if j == 0 else pos_np[i, j]
                    want_v = lead_v[i] if j == 0 else vel_np[i, j - 1]
                    here = np.array([states[name].x, states[name].y])
                    v = want_v + TRACKING_GAIN * (want_p - here)
                    world.set_command(name, float(v[0]), float(v[1]), now)
                world.step(substeps)
                after = world.states()
                me, lead = after[FOLLOWER], after["leader"]
                d = math.hypot(lead.x + offset[i, 0] - me.x, lead.y + offset[i, 1] - me.y)
                mine = [  # what the follower touched: a robot, a cylinder or "wall:<side>"
                    b if a == FOLLOWER else a
                    for _, a, b in world.collision_log
                    if FOLLOWER in (a, b)
                ]
                hit = bool(mine)
                walls[i] = any(o.startswith("wall:") for o in mine)
                if keep:
                    errors.append(d)
                if hit or terminated[i]:
                    outcome[i] = 2
                elif not keep and d < reach_tolerance:
                    outcome[i] = 1
                if outcome[i]:
                    steps[i] = t + 1
            if (outcome != 0).all():
                break
    finally:
        for w in worlds:
            w.close()
    ended = outcome == 0
    outcome[ended] = 3 if not keep else 0
    steps[ended] = cfg.max_steps
    if keep:
        e = np.asarray(errors)
        return {
            "env": "bullet",
            "runs": n,
            "keep_error_mean_m": float(e.mean()) if len(e) else None,
            "keep_error_p95_m": float(np.percentile(e, 95)) if len(e) else None,
            "collision_rate": float((outcome == 2).mean()),
        }
    success = outcome == 1
    return {
        "env": "bullet",
        "episodes": n,
        "success_rate": float(success.mean()),
        "collision_rate": float((outcome == 2).mean()),
        "wall_collision_rate": float(((outcome == 2) & walls).mean()),
        "timeout_rate": float((outcome == 3).mean()),
        "mean_steps_to_reach": float(steps[success].mean()) if success.any() else None,
    }
