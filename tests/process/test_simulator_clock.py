"""The simulator keeps wall-clock time when it wakes late: a real simulator process, frozen
(SIGSTOP) for less than its catch-up window several times, ends with its clock where the wall
clock is; the ticks it missed are in its status."""

from __future__ import annotations

import os
import signal
import subprocess
import time

import pytest

from agents.simulator import MAX_CATCH_UP_TICKS
from swarm.bus import Bus
from swarm.config import BusConfig, SimConfig
from swarm.launch.local import child_env
from swarm.launch.roles import role_argv
from swarm.messages import Status, Truth

pytestmark = [pytest.mark.slow, pytest.mark.timeout(90)]

FREEZES = 5
FREEZE_S = 0.12
"""Each freeze: 6 ticks at 50 Hz, within the catch-up window of 10."""


def test_a_frozen_simulator_steps_the_time_it_missed(client_cfg: BusConfig) -> None:
    sim = SimConfig(robots=("leader", "f1"), truth_hz=50.0)
    assert FREEZE_S * sim.truth_hz < MAX_CATCH_UP_TICKS
    argv = role_argv("simulator", client_cfg, {"sim": sim})
    proc = subprocess.Popen(argv, env=child_env(), start_new_session=True)
    try:
        with Bus(client_cfg, "test", "clock") as bus:
            truth = bus.latest(bus.keys.truth("leader"), Truth)
            status = bus.latest(bus.keys.status("simulator", "sim"), Status)
            first: Truth | None = None
            end = time.monotonic() + 30.0
            while first is None and time.monotonic() < end:
                first = truth.poll()
                time.sleep(0.01)
            assert first is not None, "no truth from the simulator"
            wall0 = time.monotonic() - (time.time() - first.t)  # when it was sent
            for _ in range(FREEZES):
                time.sleep(0.3)
                os.kill(proc.pid, signal.SIGSTOP)
                time.sleep(FREEZE_S)
                os.kill(proc.pid, signal.SIGCONT)
            time.sleep(0.5)
            last = None
            while last is None or time.time() - last.t > 0.05:  # a fresh one
                last = truth.poll() or last
                time.sleep(0.005)
            wall = time.monotonic() - (time.time() - last.t) - wall0
            lag = wall - (last.sim_time - first.sim_time)
            missed = 0.0
            end = time.monotonic() + 5.0
            while time.monotonic() < end and missed < FREEZES:
                s = status.poll()
                missed = s.counters["missed_ticks"] if s is not None else missed
                time.sleep(0.05)
    finally:
        proc.send_signal(signal.SIGCONT)
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=20)
    # Without the catch-up it would lag by the frozen time, 0.6 s.
    assert abs(lag) < 0.15, f"the simulator's clock is {lag:.3f} s behind the wall clock"
    assert missed >= FREEZES  # the late ticks are counted all the same
    assert proc.returncode == 0
