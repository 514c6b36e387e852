"""The truth-mode tracker stamps each frame with the world's time (a real tracker on loopback
Zenoh): a simulator that stalls gives old stamps, and a frame with no newer truth is not sent."""

from __future__ import annotations

import threading
import time

from agents.tracker import frame_time
from agents.tracker import main as tracker_main
from swarm.bus import Bus
from swarm.config import ArenaConfig, BusConfig, TrackerConfig
from swarm.messages import Sense, Truth
from swarm.robot import RobotSpec

ROBOTS = ("leader", "f1")


def _truth(robot: str, t: float) -> Truth:
    return Truth(seq=0, t=t, robot=robot, x=1.0 if robot == "f1" else 1.5, y=1.0, vx=0, vy=0,
                 sim_time=0.0)  # fmt: skip


def test_the_frame_time_is_the_newest_truth() -> None:
    assert frame_time([]) is None
    assert frame_time([_truth("leader", 10.0), _truth("f1", 10.02)]) == 10.02


def test_a_stalled_world_is_not_sent_again_and_its_stamps_are_its_own(
    client_cfg: BusConfig,
) -> None:
    stop = threading.Event()
    cfg = TrackerConfig(robots=ROBOTS, sense_hz=30.0)  # every frame: nothing gated
    tracker = threading.Thread(
        target=tracker_main,
        args=(client_cfg,),
        kwargs=dict(arena=ArenaConfig(), robot=RobotSpec(), tracker=cfg, stop=stop),
    )
    with Bus(client_cfg, "simulator", "sim") as bus:
        pubs = {r: bus.publisher(bus.keys.truth(r), Truth) for r in ROBOTS}
        senses = bus.subscribe(bus.keys.sense("f1"), Sense, capacity=4096)
        tracker.start()
        try:
            time.sleep(1.5)  # the tracker's session is up

            sent_at = []
            for _ in range(25):  # 0.5 s of a 50 Hz world; each truth's t is its send time
                for r in ROBOTS:
                    x = 1.0 if r == "f1" else 1.5
                    pubs[r].send(robot=r, x=x, y=1.0, vx=0.0, vy=0.0, sim_time=0.0)
                sent_at.append(time.time())
                time.sleep(0.02)
            time.sleep(0.5)  # then the world stalls (no truth) within the truth timeout
            stalled = senses.drain()
        finally:
            stop.set()
            tracker.join(timeout=30)
    stamps = [m.stamp for _, m in stalled]
    assert len(stamps) >= 10
    assert stamps == sorted(set(stamps))  # each frame a newer world, none sent twice
    # Every stamp is a truth's send time, not the tracker's clock: the last one is the last
    # step's, 0.5 s before the tracker stopped, though it ran 15 frames more.
    last = max(stamps)
    assert abs(last - sent_at[-1]) < 0.01
