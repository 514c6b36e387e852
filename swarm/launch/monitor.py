"""The supervisor's view of a run: liveliness, statuses, ground truth, and the live table.

The monitor is an observer: it reads ``alive/**``, ``status/**`` and ``truth/*`` (ground truth is
for metrics only and never reaches a controller) and writes nothing to the robots.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from swarm.bus import Bus
from swarm.formations import Formation
from swarm.keys import process_of
from swarm.messages import Pose, Status, Truth


@dataclass
class ProcessView:
    """What the monitor last heard from one process."""

    status: Status | None = None
    latency_ms: list[float] = field(default_factory=list)
    last_status: float = -math.inf
    """Arrival of the newest status [s, this process's wall clock]."""


SIM_RESTART_S = 1.0
"""A truth message this much older than the newest seen comes from a restarted simulator [s]."""


class RunMonitor:
    """Collects a run's liveliness, statuses and ground truth from the bus."""

    def __init__(self, bus: Bus, formation: Formation, leader: str, source: str = "truth") -> None:
        """``source``: ``truth`` (the simulator's ground truth) or ``pose`` (the tracker's
        estimates, with real robots: the run's clock is then the poses' stamps, from the first)."""
        self.formation = formation
        self.leader = leader
        self._robots = {leader, *formation.ids}
        keys = bus.keys
        self._truth = bus.subscribe(keys.truth(), Truth, capacity=1 << 16)
        self._poses = (
            bus.subscribe(keys.pose(), Pose, capacity=1 << 16) if source == "pose" else None
        )
        self._pose_t0: float | None = None
        self._status = bus.subscribe(keys.status(), Status, capacity=4096)
        self._alive = bus.watch_liveliness(keys.alive())
        self._bus = bus
        self.rows: list[tuple[float, str, float, float]] = []
        self.latest: dict[str, Truth] = {}
        self.processes: dict[str, ProcessView] = {}
        self.sim_time = 0.0
        self.clock: list[tuple[float, float]] = []
        """(send time [s, wall clock], simulator time [s]) of the leader's truth messages: maps
        a wall-clock moment (a fault) to simulator time."""
        self._sim_offset = 0.0
        self.simulator_restarts = 0
        """Times the simulator's clock started again from zero (a restarted simulator): the
        monitor's simulator time (rows, :attr:`sim_time`) then continues from where it was."""
        self.liveliness_log: list[tuple[float, str, bool]] = []
        """(arrival [s, wall clock], "<role>/<id>", alive) of every liveliness change."""
        self._errors: dict[str, deque[float]] = {f: deque(maxlen=10) for f in formation.ids}

    @property
    def dropped(self) -> int:
        """Messages this supervisor's own session dropped (malformed, or of no robot of the run)."""
        return int(self._bus.stats.counters()["dropped"])

    @property
    def alive(self) -> set[str]:
        """``"<role>/<id>"`` of every process whose liveliness token is up."""
        return {process_of(k) for k in self._alive.alive}

    def poll(self) -> None:
        """Drain everything received since the last call."""
        now = time.time()
        for key, up in self._alive.poll():
            self.liveliness_log.append((now, process_of(key), up))
        for msg in self._truth_messages():
            if msg.robot not in self._robots:
                self._bus.stats.count_dropped(
                    "truth", f"truth of {msg.robot!r}: no such robot in this run"
                )
                continue
            t = msg.sim_time + self._sim_offset
            if t < self.sim_time - SIM_RESTART_S:
                # A restarted simulator counts from zero again: keep the run's time axis going.
                self._sim_offset = self.sim_time - msg.sim_time
                self.simulator_restarts += 1
                t = msg.sim_time + self._sim_offset
            self.rows.append((t, msg.robot, msg.x, msg.y))
            self.latest[msg.robot] = msg
            self.sim_time = max(self.sim_time, t)
            if msg.robot == self.leader:
                self.clock.append((msg.t, t))
        for key, st in self._status.drain():
            view = self.processes.setdefault(process_of(key), ProcessView())
            view.status = st
            view.latency_ms.extend(st.latency_ms)
            view.last_status = now
        for fid, err in self.current_errors().items():
            self._errors[fid].append(err)

    def _truth_messages(self) -> list[Truth]:
        out = [m for _, m in self._truth.drain()]
        if self._poses is not None:
            for _, p in self._poses.drain():
                if self._pose_t0 is None:
                    self._pose_t0 = p.stamp
                t = max(0.0, p.stamp - self._pose_t0)
                out.append(Truth(p.seq, p.t, p.robot, p.x, p.y, p.vx, p.vy, t))
        return out

    def sim_time_at(self, wall: float) -> float | None:
        """Simulator time [s] at wall-clock moment ``wall`` [s], interpolated between the
        leader's truth messages; None before the first."""
        if not self.clock:
            return None
        t = np.array([c[0] for c in self.clock])
        sim = np.array([c[1] for c in self.clock])
        return float(np.interp(wall, t, sim))

    def silent(self, running: set[str], now: float, after: float) -> list[str]:
        """Of the ``running`` processes that have reported, those whose newest status is older
        than ``after`` [s] at ``now`` [s, wall clock]: frozen (SIGSTOP), starved or cut off."""
        return sorted(
            name
            for name, v in self.processes.items()
            if name in running and now - v.last_status > after
        )

    def current_errors(self) -> dict[str, float]:
        """Each follower's formation error [m] from the newest ground truth."""
        out: dict[str, float] = {}
        for fid, ref, off in zip(
            self.formation.ids, self.formation.follow, self.formation.offsets, strict=True
        ):
            me, target = self.latest.get(fid), self.latest.get(ref)
            if me is not None and target is not None:
                out[fid] = math.hypot(me.x - target.x - off[0], me.y - target.y - off[1])
        return out

    def counters(self) -> dict[str, dict[str, float]]:
        """Latest counters of every process that has reported, plus this monitor's own."""
        out = {
            name: dict(v.status.counters)
            for name, v in self.processes.items()
            if v.status is not None
        }
        out[f"{self._bus.role}/{self._bus.ident}"] = self._bus.stats.counters()
        return out

    def latencies(self, role: str) -> list[float]:
        """Every latency sample [ms] reported by processes of ``role``."""
        return [
            x
            for name, v in self.processes.items()
            if name.split("/", 1)[0] == role
            for x in v.latency_ms
        ]

    def table(self) -> str:
        """The live table: per robot its mode, formation error and control rate."""
        lines = [f"{'robot':<10} {'mode':<9} {'error [m]':>10} {'rate [Hz]':>10} {'dropped':>8}"]
        names = [("leader", self.leader), *[("follower", f) for f in self.formation.ids]]
        errors = {f: float(np.mean(e)) for f, e in self._errors.items() if e}
        for role, robot in names:
            view = self.processes.get(f"{role}/{robot}")
            st = view.status if view else None
            mode = (st.mode or "-") if st else "(none)"
            rate = st.counters.get("rate_hz", math.nan) if st else math.nan
            dropped = int(st.counters.get("dropped", 0)) if st else 0
            err = errors.get(robot, math.nan)
            err_s = "-" if math.isnan(err) else f"{err:10.3f}"
            rate_s = "-" if math.isnan(rate) else f"{rate:10.1f}"
            lines.append(f"{robot:<10} {mode:<9} {err_s:>10} {rate_s:>10} {dropped:>8}")
        return "\n".join(lines)
