"""Tests of the tracker's sense gate: at most the control rate of sense messages per robot, each
one decided at once by the robot's own event loop."""

from __future__ import annotations

import collections
import sys
from pathlib import Path

import numpy as np
import pytest

from agents.tracker import sense_gate
from swarm.config import TrackerConfig
from swarm.robot import RobotSpec
from swarm.runtime.loop import EventLoop
from swarm.tracking.gate import SenseGate

sys.path.insert(0, str(Path(__file__).parents[1] / "runtime"))
from test_loop import FakeInput, FakeTime

FRAME_HZ = 30.0


def frames(seconds: float, hz: float = FRAME_HZ) -> list[float]:
    return [k / hz for k in range(round(seconds * hz))]


def test_rate_zero_lets_every_message_by() -> None:
    gate = SenseGate(0.0)
    assert all(gate.due("f1", t) for t in frames(1.0))
    assert gate.sent == 30 and gate.held_back == 0


def test_each_robot_gets_the_rate_spread_over_the_frames() -> None:
    gate = SenseGate(20.0)
    robots = [f"f{i}" for i in range(1, 101)]
    per_frame = []
    per_robot: collections.Counter[str] = collections.Counter()
    for t in frames(10.0):
        sent = [r for r in robots if gate.due(r, t)]
        per_frame.append(len(sent))
        per_robot.update(sent)
    assert all(197 <= n <= 201 for n in per_robot.values()), per_robot  # 20 Hz over 10 s
    # The first frame sends to all; after the phases' first period, about two thirds of the
    # robots each frame, not all of them on two frames in three.
    assert per_frame[0] == 100
    assert min(per_frame[3:]) >= 55 and max(per_frame[3:]) <= 78, per_frame
    assert gate.held_back == 100 * 300 - gate.sent


def test_a_gap_in_the_frames_does_not_burst_more_than_two() -> None:
    gate = SenseGate(20.0)
    assert gate.due("f1", 0.0)
    # Frames stop for 2 s, then come at 30 Hz: two messages at once at most, then the rate.
    after = [gate.due("f1", 2.0 + k / FRAME_HZ) for k in range(30)]
    assert after[:2] == [True, True] and sum(after) in (20, 21)


def test_frames_at_the_rate_itself_all_go_through_the_margin() -> None:
    # A 20 fps camera with +-3 ms of jitter into a 20 Hz gate: at most one frame is held back
    # (the margin's first wait), then every one goes, the banked tokens covering the jitter.
    rng = np.random.default_rng(1)
    stamps = [k / 20.0 + rng.uniform(-0.003, 0.003) for k in range(200)]
    gate = SenseGate(20.0)
    sent = [gate.due("f1", t) for t in stamps]
    assert gate.held_back <= 2 and all(sent[5:])


def test_a_bad_rate_is_refused() -> None:
    with pytest.raises(ValueError, match="sense rate"):
        SenseGate(-1.0)
    with pytest.raises(ValueError, match="sense rate"):
        SenseGate(float("nan"))


@pytest.mark.parametrize("robot_index", range(12))
def test_the_robot_decides_every_gated_message_at_once(robot_index: int) -> None:
    # The gate at 20 Hz on 30 Hz frames; the messages reach a 20 Hz event loop with +-4 ms of
    # jitter and a 1 ms decision: each is decided on arrival, none held or skipped, at 20 a
    # second, whatever the robot's phase. (A second message up to 100 ms after the first meets
    # the loop's deadline tick; were that tick charged a token, the loop would stay a token
    # short of the gate: some phases then skip a message, others hold every third.)
    gate = SenseGate(20.0)
    for i in range(robot_index):  # earlier robots take the first phases
        gate.due(f"r{i}", 0.0)
    rng = np.random.default_rng(robot_index)
    sent = [t for t in frames(10.0) if gate.due("me", t)]
    arrivals = sorted(t + 0.005 + rng.uniform(-0.004, 0.004) for t in sent)
    clock = FakeTime(0.0)
    loop = EventLoop(20.0, clock.stop, clock=clock, wake=FakeInput(clock, list(arrivals)))
    while clock.now < 10.0 and loop.wait():
        clock.work(0.001)
    assert 197 <= len(sent) <= 201
    assert loop.skipped == 0 and loop.held == 0
    assert loop.input_ticks == len(arrivals)


def test_the_tracker_gates_at_the_control_rate_unless_told() -> None:
    robot = RobotSpec()
    assert sense_gate(TrackerConfig(), robot).rate == robot.control_hz
    assert sense_gate(TrackerConfig(sense_hz=10.0), robot).rate == 10.0
    assert sense_gate(TrackerConfig(sense_hz=30.0), robot).rate == 0.0  # every frame's
    assert sense_gate(TrackerConfig(rate_hz=20.0), robot).rate == 0.0  # no faster than frames
