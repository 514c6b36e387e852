"""A follower's control logic, without any network: sense messages in, velocity commands out.

World frame (x right, y up), metres, seconds. ``now`` is the follower's clock [s]; it is compared
with sense stamps (the tracker's measurement time), so the two clocks must agree (same host or
NTP), as the system's latency metric already assumes.

Per control tick the process calls :meth:`FollowerController.observe` for every sense message
that arrived and then :meth:`FollowerController.decide`. The controller

- keeps the newest valid sense message of its own robot (others and out-of-order or stale stamps
  are dropped and counted),
- estimates its *own* velocity from its own commands with a first-order model
  (:class:`FirstOrderVelocityModel`, the robot's velocity loop), and the *reference's* velocity
  from its own stream of sense messages: between consecutive messages with stamps s0 < s1 that
  both see the reference,

      v_ref_raw = (r(s1) - r(s0)) / (s1 - s0) + (D(s1) - D(s0)) / (s1 - s0)

  where r is the vector to the reference and D the follower's own modelled displacement (so the
  own-motion term is the model's mean velocity over exactly that interval); v_ref_raw is
  low-pass filtered with time constant ``velocity_filter_tau`` (exponential smoothing with
  ``1 - exp(-(s1 - s0) / velocity_filter_tau)``),
- estimates the velocity of every other robot within ``safety_distance + 2 * speed *``
  :data:`NEIGHBOUR_LEAD_S` the same way (its sensed vector plus the own displacement,
  differenced between messages and low-pass filtered with ``neighbour_tau``; zero at first
  sight, none with ``neighbour_tau`` 0), for the shield to predict it moving,
- builds the :class:`~swarm.policy.base.Scene` of the tick, plain floats (optionally predicted
  from the sense stamp to ``now``: the reference and the other robots move with their
  estimated velocities, static bodies stay, the follower moves by its modelled displacement),
  switches modes with hysteresis and asks the mode's policy for an action (on the scene, or on
  its :class:`~swarm.policy.base.Observation` for a policy without ``act_scene``).

Braking: no sense message accepted for ``brake_after`` (measured from its *arrival*, so a
constant sensing latency does not count; the arrival is the send time clipped to the interval
since the previous tick, :func:`~swarm.runtime.loop.arrival_time`): the command is zero at
once, while the mode, the estimates and the policies are kept, so the next message resumes
where it left off.

Lost: no accepted sense message yet, the newest one is older than ``sense_timeout`` (measured
from its stamp, i.e. the measurement time; a message older than that on arrival is dropped as
stale), or it does not contain the reference. Then the command is zero and the next valid sense
resumes in ``reach``.
"""

from __future__ import annotations

import bisect
import dataclasses
import math
from collections import Counter
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from swarm.config import FollowerConfig
from swarm.control.reference import ReferenceKalman
from swarm.geometry import MIN_WALL_DISTANCE_M, action_velocity, from_polar
from swarm.messages import Sense
from swarm.policy.base import FloatArray, Observation, Policy, PolicyMode, Scene, scene_actor
from swarm.robot import RobotSpec
from swarm.runtime.loop import arrival_time

FollowerMode = Literal["reach", "keep", "lost"]


@dataclass(frozen=True)
class Decision:
    """The outcome of one control tick."""

    vx: float
    """Commanded velocity x [m/s, world frame]."""
    vy: float
    """Commanded velocity y [m/s, world frame]."""
    action: int | None
    """Action index 0..7 (heading ``action * pi/4``), None when lost."""
    mode: FollowerMode
    """Mode the command was computed in."""
    target_distance: float | None
    """Distance to the target point at ``now`` [m], None when lost without a reference."""
    source_stamp: float | None
    """Stamp of the sense message the command was computed from [s], None if none."""


class FirstOrderVelocityModel:
    """Own velocity and displacement predicted from one's own commands.

    The robot's velocity loop is modelled as ``dv/dt = (u - v) / tau`` with the command ``u``
    piecewise constant from each :meth:`command` call on; velocity and cumulative displacement
    (since the first command) have closed forms per segment. A short history of segments
    (``history`` seconds) answers queries at past times, e.g. the stamp of a delayed sense
    message. Before the first command the robot is assumed at rest. World frame, m, m/s, s.
    """

    def __init__(self, tau: float = RobotSpec().velocity_tau, history: float = 2.0) -> None:
        if not (math.isfinite(tau) and tau > 0):
            raise ValueError(f"tau must be positive, got {tau}")
        self.tau = tau
        self.history = history
        self._t: list[float] = []
        # (v0x, v0y, d0x, d0y, ux, uy): plain floats, as a tick asks five times (numpy's
        # overhead on 2-vectors was a tenth of a follower's CPU); the same operations in the
        # same order as on arrays, so the same numbers.
        self._seg: list[tuple[float, float, float, float, float, float]] = []

    def reset(self) -> None:
        """Forget all commands (the robot is assumed at rest)."""
        self._t.clear()
        self._seg.clear()

    def at(self, t: float) -> tuple[float, float, float, float]:
        """``(vx, vy, dx, dy)`` at time ``t`` [s]: :meth:`velocity` [m/s] and
        :meth:`displacement` [m] as plain floats, in one lookup."""
        if not self._t:
            return 0.0, 0.0, 0.0, 0.0
        i = max(bisect.bisect_right(self._t, t) - 1, 0)
        v0x, v0y, d0x, d0y, ux, uy = self._seg[i]
        h = max(t - self._t[i], 0.0)
        decay = math.exp(-h / self.tau)
        lag = 1.0 - decay
        vx = ux + (v0x - ux) * decay
        vy = uy + (v0y - uy) * decay
        dx = d0x + ux * h + (v0x - ux) * self.tau * lag
        dy = d0y + uy * h + (v0y - uy) * self.tau * lag
        return vx, vy, dx, dy

    def _state(self, t: float) -> tuple[FloatArray, FloatArray]:
        vx, vy, dx, dy = self.at(t)
        return np.array((vx, vy)), np.array((dx, dy))

    def command(self, t: float, u: ArrayLike) -> None:
        """Command velocity ``u`` (2,) [m/s] from time ``t`` [s] on (clamped to be monotonic)."""
        if self._t:
            t = max(t, self._t[-1])
        vx, vy, dx, dy = self.at(t)
        if isinstance(u, tuple) and len(u) == 2:  # the controller's own, every tick
            ux, uy = float(u[0]), float(u[1])
        else:
            cmd = np.asarray(u, dtype=np.float64).reshape(2)
            ux, uy = float(cmd[0]), float(cmd[1])
        self._t.append(t)
        self._seg.append((vx, vy, dx, dy, ux, uy))
        while len(self._t) > 2 and self._t[1] < t - self.history:
            del self._t[0]
            del self._seg[0]

    def velocity(self, t: float) -> FloatArray:
        """Modelled velocity at time ``t``, (2,) [m/s, world frame]."""
        return self._state(t)[0]

    def displacement(self, t: float) -> FloatArray:
        """Modelled cumulative displacement at time ``t`` since the first command, (2,) [m]."""
        return self._state(t)[1]


Vec = tuple[float, float]


@dataclass(frozen=True, slots=True)
class _Snapshot:
    """The parts of one accepted sense message the controller keeps (plain floats: a tick
    reads them a few times, and numpy's cost per call on 2-vectors was most of the tick's)."""

    stamp: float
    arrival: float
    reference: Vec | None  # vector to the reference [m]
    bodies: tuple[Vec, ...]  # vectors to every sensed body [m]
    radii: tuple[float, ...]  # [m]
    static: tuple[bool, ...]
    reference_index: int | None
    reference_seen: float | None = None  # stamp of the reference's last measurement [s]
    predicted: bool = False  # the reference is predicted: this message missed it
    velocities: tuple[Vec, ...] = ()  # estimated velocity of each body [m/s]; (): all at rest
    walls: tuple[Vec, ...] = ()  # vectors to the nearest point of each wall [m]


class FollowerController:
    """One follower's decision logic (no network, no clock of its own: pass ``now``).

    Args:
        cfg: the follower's configuration (id, offset, follow, reach_in, reach_out,
            sense_timeout, brake_after, reference_coast and neighbour_tau are used).
        reach: policy of the reach mode (the reaching model).
        keep: policy of the keep mode (the keeping model; default: the reach policy).
        robot: the robot and its control loop: speed, control period, safety distance, radius
            and the velocity loop's time constant (the own-velocity model).
        velocity_filter_tau: time constant of the reference-velocity low-pass filter [s] (used
            without ``reference_filter``).
        reference_filter: a Kalman filter of the reference's position and velocity
            (:class:`~swarm.control.reference.ReferenceKalman`); None: the raw sensed vector and
            the low-pass velocity estimate.
        predict_to_now: predict the observation from the sense stamp to ``now``.
        max_clock_skew: a sense message stamped more than this ahead of ``now`` is dropped [s].
    """

    def __init__(
        self,
        cfg: FollowerConfig,
        reach: Policy,
        keep: Policy | None = None,
        *,
        robot: RobotSpec | None = None,
        velocity_filter_tau: float = 0.5,
        reference_filter: ReferenceKalman | None = None,
        predict_to_now: bool = True,
        max_clock_skew: float = 0.5,
    ) -> None:
        if not (math.isfinite(velocity_filter_tau) and velocity_filter_tau > 0):
            raise ValueError(f"velocity_filter_tau must be positive, got {velocity_filter_tau}")
        self.cfg = cfg
        self.policies: dict[PolicyMode, Policy] = {
            "reach": reach,
            "keep": keep if keep is not None else reach,
        }
        self.offset = np.asarray(cfg.offset, dtype=np.float64)
        self._offset: Vec = (float(self.offset[0]), float(self.offset[1]))
        self.robot = robot if robot is not None else RobotSpec()
        self.velocity_filter_tau = velocity_filter_tau
        self.reference_filter = reference_filter
        self.predict_to_now = predict_to_now
        if not (math.isfinite(max_clock_skew) and max_clock_skew > 0):
            raise ValueError(f"max_clock_skew must be positive, got {max_clock_skew}")
        self.max_clock_skew = max_clock_skew
        self.model = FirstOrderVelocityModel(self.robot.velocity_tau)
        self.counters: Counter[str] = Counter()
        """Cumulative counts: received, accepted, foreign, future, out_of_order, stale, ticks,
        lost_ticks, brake_ticks, mode_switches."""
        self.mode: FollowerMode = "lost"
        self._latest: _Snapshot | None = None
        self._ref_velocity: Vec | None = None
        self._last_tick: float | None = None
        self._act = {mode: scene_actor(policy) for mode, policy in self.policies.items()}
        self._neighbours: dict[str, tuple[float, float, float, float, float]] = {}
        """Robots near enough to track: id -> (stamp [s], ground-fixed position x, y [m],
        velocity x, y [m/s])."""
        self._neighbour_range = (
            self.robot.safety_distance + 2.0 * self.robot.speed * NEIGHBOUR_LEAD_S
        )

    # ---------------------------------------------------------------------------------------
    # Input
    # ---------------------------------------------------------------------------------------

    def reset(self) -> None:
        """Forget everything (sense, estimates, mode); the policies are reset too."""
        self._latest = None
        self._ref_velocity = None
        self._neighbours = {}
        if self.reference_filter is not None:
            self.reference_filter.reset()
        self.mode = "lost"
        self.model.reset()
        for policy in self.policies.values():
            policy.reset()

    def observe(self, sense: Sense, now: float) -> bool:
        """Ingest one sense message at local time ``now`` [s]; return whether it was accepted.

        Dropped (and counted): a message of another robot (``foreign``), one stamped more than
        ``max_clock_skew`` ahead of ``now`` (``future``), one whose stamp is not newer than the
        newest accepted one (``out_of_order``), one older than ``sense_timeout`` on arrival
        (``stale``). An accepted stamp that is still ahead of ``now`` (within the skew) does not
        hold back the next message: one bad stamp never locks out good ones.
        """
        self.counters["received"] += 1
        if sense.robot != self.cfg.id:
            self.counters["foreign"] += 1
            return False
        if sense.stamp - now > self.max_clock_skew:
            self.counters["future"] += 1
            return False
        prev = self._latest
        if prev is not None and sense.stamp <= prev.stamp and prev.stamp <= now:
            self.counters["out_of_order"] += 1
            return False
        if now - sense.stamp > self.cfg.sense_timeout:
            self.counters["stale"] += 1
            return False
        snap = self._snapshot(sense, now)
        if snap.reference is None:
            snap = self._coast(prev, snap)
        if self.reference_filter is not None:
            snap = self._filter_reference(prev, snap, self.reference_filter)
        else:
            self._update_reference_velocity(prev, snap)
        self._latest = snap
        self.counters["accepted"] += 1
        return True

    def _snapshot(self, sense: Sense, now: float) -> _Snapshot:
        vecs: list[Vec] = []
        radii: list[float] = []
        static: list[bool] = []
        velocities: list[Vec] = []
        walls: list[Vec] = []
        reference: Vec | None = None
        ref_index: int | None = None
        tau = self.cfg.neighbour_tau
        if tau > 0:
            dx, dy = self._displacement(sense.stamp)
            before, self._neighbours = self._neighbours, {}
        for e in sense.entries:
            if e.id == self.cfg.id:
                continue
            vec = from_polar(e.bearing, e.distance)
            if e.wall:  # for the shield only: not a body, never the reference
                walls.append(vec)
                continue
            velocity = (0.0, 0.0)  # static, far, or the reference (its estimate is its own)
            if e.id == self.cfg.follow and not e.obstacle and reference is None:
                reference = vec
                ref_index = len(vecs)
            elif tau > 0 and not e.obstacle and e.distance < self._neighbour_range:
                velocity = self._track(e.id, sense.stamp, vec[0] + dx, vec[1] + dy, before)
            velocities.append(velocity)
            vecs.append(vec)
            radii.append(e.radius)
            static.append(e.obstacle)
        if tau > 0:  # one missed message does not lose an estimate
            for rid, state in before.items():
                if rid not in self._neighbours and sense.stamp - state[0] <= self.cfg.sense_timeout:
                    self._neighbours[rid] = state
        return _Snapshot(
            stamp=sense.stamp,
            arrival=arrival_time(sense.t, now, self._last_tick),
            reference=reference,
            bodies=tuple(vecs),
            radii=tuple(radii),
            static=tuple(static),
            reference_index=ref_index,
            reference_seen=sense.stamp if reference is not None else None,
            velocities=tuple(velocities) if tau > 0 else (),
            walls=tuple(walls),
        )

    def _track(
        self,
        rid: str,
        stamp: float,
        x: float,
        y: float,
        before: dict[str, tuple[float, float, float, float, float]],
    ) -> Vec:
        """The velocity estimate [m/s] of robot ``rid`` seen at ground-fixed ``(x, y)`` [m] at
        ``stamp`` [s]: its position differenced with its previous sighting (within
        ``sense_timeout``), low-pass filtered with ``neighbour_tau``; zero at first sight."""
        vx = vy = 0.0
        prev = before.get(rid)
        if prev is not None:
            gap = stamp - prev[0]
            if 0.0 < gap <= self.cfg.sense_timeout:
                raw = ((x - prev[1]) / gap, (y - prev[2]) / gap)
                vx, vy = _low_pass((prev[3], prev[4]), raw, gap, self.cfg.neighbour_tau)
        self._neighbours[rid] = (stamp, x, y, vx, vy)
        return vx, vy

    def _displacement(self, t: float) -> Vec:
        """The own-velocity model's displacement at ``t`` [m]."""
        _, _, dx, dy = self.model.at(t)
        return dx, dy

    def _coast(self, prev: _Snapshot | None, snap: _Snapshot) -> _Snapshot:
        """A message that misses the reference: the reference predicted from its last sight
        (``reference_coast`` at most ago) by the velocity estimate, added as a body; else the
        message as it is (lost)."""
        if prev is None or prev.reference is None or prev.reference_seen is None:
            return snap
        if snap.stamp - prev.reference_seen > self.cfg.reference_coast:
            return snap
        kf = self.reference_filter
        dx, dy = self._displacement(snap.stamp)
        if kf is not None and kf.started:
            px, py = kf.predict(snap.stamp)
            reference = (px - dx, py - dy)
        else:
            dx0, dy0 = self._displacement(prev.stamp)
            vx, vy = self._ref_velocity if self._ref_velocity is not None else (0.0, 0.0)
            h = snap.stamp - prev.stamp
            rx, ry = prev.reference
            reference = (rx + vx * h - (dx - dx0), ry + vy * h - (dy - dy0))
        radius = (
            prev.radii[prev.reference_index]
            if prev.reference_index is not None
            else self.robot.radius
        )
        return dataclasses.replace(
            snap,
            reference=reference,
            bodies=(*snap.bodies, reference),
            radii=(*snap.radii, radius),
            static=(*snap.static, False),
            velocities=(*snap.velocities, (0.0, 0.0)) if snap.velocities else (),
            reference_index=len(snap.bodies),
            reference_seen=prev.reference_seen,
            predicted=True,
        )

    def _filter_reference(
        self, prev: _Snapshot | None, snap: _Snapshot, kf: ReferenceKalman
    ) -> _Snapshot:
        """The snapshot with its reference vector filtered (also as a body); the velocity
        estimate from the same filter. A gap longer than ``sense_timeout`` or a message without
        the reference restarts the filter."""
        if snap.reference is None:
            kf.reset()
            self._ref_velocity = None
            return snap
        if snap.predicted:  # nothing measured: the estimate stands
            return snap
        if prev is None or snap.stamp - prev.stamp > self.cfg.sense_timeout:
            kf.reset()
        first = not kf.started
        dx, dy = self._displacement(snap.stamp)
        px, py, vx, vy = kf.update(snap.stamp, snap.reference[0] + dx, snap.reference[1] + dy)
        self._ref_velocity = None if first else (vx, vy)
        reference = (px - dx, py - dy)
        return _Snapshot(  # not dataclasses.replace: every message comes here
            snap.stamp,
            snap.arrival,
            reference,
            _with(snap.bodies, snap.reference_index, reference),
            snap.radii,
            snap.static,
            snap.reference_index,
            snap.reference_seen,
            snap.predicted,
            snap.velocities,
        )

    def _update_reference_velocity(self, prev: _Snapshot | None, snap: _Snapshot) -> None:
        if snap.reference is None:
            self._ref_velocity = None
            return
        if snap.predicted:  # nothing measured: the estimate stands
            return
        if prev is None or prev.reference is None:
            return
        gap = snap.stamp - prev.stamp
        if gap > self.cfg.sense_timeout:
            self._ref_velocity = None
            return
        dx, dy = self._displacement(snap.stamp)
        dx0, dy0 = self._displacement(prev.stamp)
        (sx, sy), (px, py) = snap.reference, prev.reference
        raw = ((sx - px + (dx - dx0)) / gap, (sy - py + (dy - dy0)) / gap)
        if self._ref_velocity is None:
            self._ref_velocity = raw
        else:
            self._ref_velocity = _low_pass(self._ref_velocity, raw, gap, self.velocity_filter_tau)

    # ---------------------------------------------------------------------------------------
    # Estimates and observation
    # ---------------------------------------------------------------------------------------

    @property
    def reference_velocity(self) -> FloatArray:
        """Estimated reference velocity, (2,) [m/s, world frame]; zero until two samples."""
        return np.array((0.0, 0.0) if self._ref_velocity is None else self._ref_velocity)

    def own_velocity(self, now: float) -> FloatArray:
        """Modelled own velocity at ``now``, (2,) [m/s, world frame]."""
        return self.model.velocity(now)

    def is_lost(self, now: float) -> bool:
        """Whether the reference is out of sight at ``now`` (see the module docstring)."""
        snap = self._latest
        return snap is None or snap.reference is None or now - snap.stamp > self.cfg.sense_timeout

    def scene(self, now: float, mode: PolicyMode | None = None) -> Scene | None:
        """What the follower sees at ``now`` in ``mode`` (default: the current mode, or
        reaching when lost), as plain floats; None when lost."""
        snap = self._latest
        if snap is None or snap.reference is None or self.is_lost(now):
            return None
        if mode is None:
            mode = "reach" if self.mode == "lost" else self.mode
        v_ref = self._ref_velocity if self._ref_velocity is not None else (0.0, 0.0)
        reference, bodies, walls = snap.reference, snap.bodies, snap.walls
        vx, vy, dx, dy = self.model.at(now)
        if self.predict_to_now:
            h = max(now - snap.stamp, 0.0)
            _, _, dx0, dy0 = self.model.at(snap.stamp)
            ox, oy = dx - dx0, dy - dy0  # the model's displacement since the stamp
            reference = (reference[0] + v_ref[0] * h - ox, reference[1] + v_ref[1] * h - oy)
            if snap.velocities:  # every body moves with its estimate
                moved = [
                    (x + bvx * h - ox, y + bvy * h - oy)
                    for (x, y), (bvx, bvy) in zip(bodies, snap.velocities, strict=True)
                ]
            else:
                moved = [(x - ox, y - oy) for x, y in bodies]
            bodies = _with(tuple(moved), snap.reference_index, reference)
            walls = tuple(_wall_moved(w, ox, oy) for w in walls)
        return Scene(
            reference,
            self._offset,
            bodies,
            snap.radii,
            snap.static,
            snap.reference_index,
            v_ref,
            (vx, vy),
            mode,
            self.robot,
            snap.velocities,
            walls,
        )

    def observation(self, now: float, mode: PolicyMode | None = None) -> Observation | None:
        """The :class:`Observation` of :meth:`scene` at ``now`` in ``mode``; None when lost."""
        scene = self.scene(now, mode)
        return None if scene is None else scene.observation()

    # ---------------------------------------------------------------------------------------
    # Output
    # ---------------------------------------------------------------------------------------

    def _switch(self, mode: FollowerMode) -> None:
        if mode != self.mode:
            self.counters["mode_switches"] += 1
            self.mode = mode

    def decide(self, now: float) -> Decision:
        """One control tick at local time ``now`` [s]: mode switch, policy, command.

        Hysteresis: reach -> keep when the target distance < ``reach_in``, keep -> reach when
        > ``reach_out``; lost -> reach as soon as the reference is seen again.
        The command is fed to the own-velocity model.
        """
        self.counters["ticks"] += 1
        self._last_tick = now
        snap = self._latest
        stamp = None if snap is None else snap.stamp
        scene = self.scene(now, "reach")
        if scene is None:
            if self.mode != "lost":
                for policy in self.policies.values():
                    policy.reset()
            self._switch("lost")
            self.counters["lost_ticks"] += 1
            self.model.command(now, (0.0, 0.0))
            return Decision(0.0, 0.0, None, "lost", None, stamp)
        tx, ty = scene.target
        distance = math.hypot(tx, ty)
        mode: PolicyMode
        if self.mode == "keep":
            mode = "reach" if distance > self.cfg.reach_out else "keep"
        elif self.mode == "reach":
            mode = "keep" if distance < self.cfg.reach_in else "reach"
        else:
            mode = "reach"
        self._switch(mode)
        if mode != scene.mode:
            scene = scene.with_mode(mode)
        assert snap is not None  # an observation needs an accepted sense message
        if now - snap.arrival > self.cfg.brake_after:
            # The stream stopped (or stalls): stand still now, keep the mode and estimates.
            self.counters["brake_ticks"] += 1
            self.model.command(now, (0.0, 0.0))
            return Decision(0.0, 0.0, None, mode, distance, stamp)
        action = int(self._act[mode](scene))
        vx, vy = action_velocity(action, self.robot.speed)
        self.model.command(now, (vx, vy))
        return Decision(vx, vy, action, mode, distance, stamp)


NEIGHBOUR_LEAD_S = 1.0
"""A robot is tracked (its velocity estimated for the shield) while it could come within the
safety distance in this long, both robots at full speed [s]: from ``safety_distance + 2 * speed *
NEIGHBOUR_LEAD_S`` centre to centre (0.34 m for the default robot)."""


def _low_pass(v: Vec, raw: Vec, gap: float, tau: float) -> Vec:
    """``v`` moved towards ``raw`` by exponential smoothing over ``gap`` [s] with time constant
    ``tau`` [s]: ``v + (1 - exp(-gap / tau)) (raw - v)``, the reference's and the other robots'
    velocity estimates [m/s]."""
    beta = 1.0 - math.exp(-gap / tau)
    return v[0] + beta * (raw[0] - v[0]), v[1] + beta * (raw[1] - v[1])


def _wall_moved(wall: Vec, ox: float, oy: float) -> Vec:
    """The vector to a wall's nearest point [m] after the follower moved by ``(ox, oy)`` [m]:
    the wall is a line, so only the move along its normal changes it (a follower predicted on
    or past it is :data:`~swarm.geometry.MIN_WALL_DISTANCE_M` inside)."""
    wx, wy = wall
    d = math.sqrt(wx * wx + wy * wy)
    if d <= 0.0:
        return wall
    nx, ny = wx / d, wy / d
    gap = max(d - (ox * nx + oy * ny), MIN_WALL_DISTANCE_M)
    return gap * nx, gap * ny


def _with(bodies: tuple[Vec, ...], index: int | None, vec: Vec) -> tuple[Vec, ...]:
    """``bodies`` with entry ``index`` replaced by ``vec`` (as it is when ``index`` is None)."""
    if index is None:
        return bodies
    return (*bodies[:index], vec, *bodies[index + 1 :])


def reference_filter(cfg: FollowerConfig) -> ReferenceKalman | None:
    """The reference estimate ``cfg`` asks for: its Kalman filter, or None for ``lowpass``."""
    if cfg.reference_filter == "lowpass":
        return None
    return ReferenceKalman(cfg.reference_noise, cfg.reference_accel)
