"""A vectorised numpy formation environment for training and evaluating follower policies.

World frame (x right, y up) [m], velocities [m/s], time [s]; the arena spans
``[0, arena_width] x [0, arena_height]``. One :class:`FormationEnv` steps ``n_envs`` independent
episodes at once, each with one learning *follower*, its *leader* (the reference robot), up to
``n_others`` other robots and up to ``n_obstacles`` static cylinders. The API is Gymnasium's
vector-env API with same-step auto-reset (``info["final_obs"]``), ``terminated`` and
``truncated`` kept apart.

**Control.** Every robot is ``EnvConfig.robot``, one :class:`~swarm.robot.RobotSpec`. Every step
lasts its ``dt`` (the runtime's 20 Hz control period); the follower picks one of 8 actions, a
velocity ``speed`` at heading ``action * pi/4``. With ``velocity_lag`` the follower and the other
robots follow their commands through the robots' own velocity loop
(:func:`swarm.sim.dynamics.velocity_loop_step`, ``velocity_tau``, ``accel_limit``,
``lag_substeps`` Euler substeps per control step, positions integrated at each substep); without
it the velocity is the command. The leader moves kinematically at ``leader_speed`` (the
runtime's leader follows its reference with a PID; the reference is what moves at constant
speed).

**Observation**, computed the way the runtime's follower computes it. Each body (leader, other
robots, cylinders) is sensed as a vector from the follower; with sensing errors each vector's
bearing gets Gaussian noise of std ``bearing_noise`` [rad] and its distance ``distance_noise``
[m] (``|d + noise|``), each entry but the leader's is missing with probability ``dropout`` (the
runtime stops a follower that loses its leader, so training never sees that), and the follower
sees the measurement of ``delay_steps`` control steps ago. The measured vectors then become the
raw state of :func:`~swarm.policy.base.paper_features` / :func:`extended_features`
(:func:`swarm.policy.features.raw_features`, their vectorised twin: reference,
target = reference + offset, the two nearest bodies by surface distance, the reference
included, the far placeholder for missing ones, and for ``extended`` the reference velocity),
then :func:`swarm.policy.features.encode`; with ``shield`` the safety shield's mask of safe
headings (:func:`swarm.policy.shield.shield_masks` of the same measurements, the follower's
true velocity as its own velocity estimate) follows as 8 more entries. The reference velocity
is estimated as the runtime's :class:`~swarm.follower.FollowerController` does: from
consecutive measurements, ``(r1 - r0 + own displacement) / dt``, low-pass filtered with
``velocity_filter_tau`` (zero until the second measurement in reaching; keeping starts with
the true velocity, as a follower that has just reached its target has a settled estimate).
:meth:`FormationEnv.observations` builds the same measurements into
:class:`~swarm.policy.base.Observation` objects through
:func:`~swarm.policy.base.build_observation` (the slow path, for the classical baseline, the
shield's per-observation twin and for the test that both paths agree).

**Collisions** (they terminate the episode): with ``R = robot.radius``, the follower's centre
closer than ``2 R`` to a robot's centre, closer than ``R + r`` to a cylinder of radius ``r``, or
closer than ``R`` to a wall (touching it; the runtime's walls are at the arena border).

**Scenarios** (drawn per episode):

- *Formation offset*: with probability ``formation_offset_prob`` a random slot of one of the
  :func:`swarm.formations.builtin` shapes with ``1 + (number of others)`` followers at one of
  ``formation_spacings`` (the other robots take the remaining slots), otherwise uniform with
  ``|offset|`` in ``offset_range`` and the others' slots drawn the same way, at least
  ``min_slot_gap`` from every other slot.
- *reach*: the follower starts ``reach_distance`` from its target, at rest. The leader moves
  as in the source paper: constant speed, its heading a random walk (``leader_turn_std``), and
  it turns back (its velocity mirrored) where it, or its follower's target point, comes within
  ``wall_margin`` of a wall or close to a cylinder, so the target stays reachable. Cylinders
  (radius in ``obstacle_radius``) lie, each with probability ``obstacle_on_path_prob``, on the
  straight line from the follower to its target, elsewhere at random, never on the target.
  Success (it terminates the episode): target distance below ``reach_tolerance``.
- *keep*: the follower starts at its target, moving with the leader; the leader follows one of
  ``keep_paths``: a circle (radius in ``keep_size``), a square (half side in ``keep_size``),
  both at a random phase and direction, the random walk of *reach*, or a given closed polyline
  (``keep_polyline``, world coordinates, its own direction, a random start point; formation
  offsets are drawn again until the target stays ``wall_margin`` inside the arena all along
  the path). No cylinders. A keeping episode ends only by the step limit or a collision;
  ``info["success"]`` marks an episode that ended without collision.
- *Other robots* (0..``n_others`` per episode; in *keep* all hold their slots): each either
  holds a formation slot of its own (commanded ``v_leader + others_gain * slot error``, clipped
  to ``robot.speed``: it heads for its slot like a follower, then tracks it) or, with probability
  ``1 - others_slot_prob`` (always when no slot is left for it), random-walks at
  ``others_walk_speed`` like the leader, turning back from the walls. With ``others_yield`` they
  drop the part of their command that closes in on the follower within ``yield_radius`` (the
  runtime's followers keep a safety distance too), so the follower can always avoid them.

**Seeds**: episode starts, the motion noise (leader and walking robots) and the per-step
sensing noise come from three streams of one seed; the last two draw the same amounts every step
whatever the policy does, so two policies run from the same seed meet identical first episodes
in every env (a paired comparison, see :func:`first_episodes`).

**Rewards**: :mod:`swarm.learn.rewards`. ``paper`` uses the true (noise-free) geometry before
the step: the target vector and the two nearest bodies by surface distance; ``shaped`` the true
target distance before and after the step.

**Modules**: :mod:`~swarm.learn.env.config` (:class:`EnvConfig`, the constants),
:mod:`~swarm.learn.env.state` (the true state arrays), :mod:`~swarm.learn.env.scenarios` (episode
starts), :mod:`~swarm.learn.env.motion` (leader, other robots, velocity loop),
:mod:`~swarm.learn.env.sensing` (measurements, noise, delay, observations),
:mod:`~swarm.learn.env.core` (:class:`FormationEnv`), :mod:`~swarm.learn.env.rollout`
(:func:`first_episodes` and the heuristic actions). Importing the package starts nothing.
"""

from swarm.learn.env.config import (
    KEEP_PATHS,
    PATH_KINDS,
    REWARDS,
    TASKS,
    EnvConfig,
    RewardKind,
    Task,
)
from swarm.learn.env.core import FormationEnv
from swarm.learn.env.rollout import (
    Outcomes,
    baseline_actions,
    expected_lead,
    first_episodes,
    heading_to_target_actions,
    lead_actions,
    tangent_actions,
)

__all__ = [
    "KEEP_PATHS",
    "PATH_KINDS",
    "REWARDS",
    "TASKS",
    "EnvConfig",
    "FormationEnv",
    "Outcomes",
    "RewardKind",
    "Task",
    "baseline_actions",
    "expected_lead",
    "first_episodes",
    "heading_to_target_actions",
    "lead_actions",
    "tangent_actions",
]
