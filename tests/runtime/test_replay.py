"""swarm replay: a recording republished on Zenoh, into a real tracker that gives the same poses."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest

from agents.tracker import main as tracker_main
from swarm.bus import Bus
from swarm.camera.frames import frame_fields, frame_image
from swarm.cli import main
from swarm.config import ArenaConfig, BusConfig, ReplayConfig, TrackerConfig
from swarm.messages import Frame, Pose, Truth
from swarm.robot import RobotSpec
from swarm.runtime.record import Recorder
from swarm.runtime.replay import replay

ROBOTS = ("leader", "f1")


def _record(cfg: BusConfig, path: Path, frames: int = 30) -> dict[str, set[tuple[float, float]]]:
    """Record ``frames`` truth messages of each robot (30 Hz, every position distinct) and one
    camera frame; the positions recorded, per robot."""
    sent: dict[str, set[tuple[float, float]]] = {r: set() for r in ROBOTS}
    image = np.full((48, 64, 3), 30, dtype=np.uint8)
    image[10:20, 30:40] = 250
    with Bus(cfg, "test", "pub") as pub, Bus(cfg, "record", "test") as bus:
        rec = Recorder(bus, path)
        truth = {r: pub.publisher(pub.keys.truth(r), Truth) for r in ROBOTS}
        cam = pub.publisher(pub.keys.camera("cam0"), Frame)
        time.sleep(0.3)
        for k in range(frames):
            for i, (r, p) in enumerate(truth.items()):
                x, y = 0.5 + 0.01 * k, 1.0 + 0.2 * i
                p.send(robot=r, x=x, y=y, vx=0.3, vy=0.0, sim_time=k / 30)
                sent[r].add((x, y))
            rec.pump(0.0)
            time.sleep(1 / 30)
        cam.send(cam="cam0", index=0, stamp=time.time(), **frame_fields(image, "png"))
        deadline = time.monotonic() + 10.0
        while rec.stats.written < 2 * frames + 1 and time.monotonic() < deadline:
            rec.pump(0.05)
        rec.close()
    assert rec.stats.written == 2 * frames + 1
    return sent


def test_a_replayed_run_gives_the_tracker_the_same_poses(
    client_cfg: BusConfig, tmp_path: Path
) -> None:
    path = tmp_path / "run.mcap"
    sent = _record(client_cfg, path)
    stop = threading.Event()
    tracker = threading.Thread(
        target=tracker_main,
        args=(client_cfg,),
        kwargs=dict(
            arena=ArenaConfig(), robot=RobotSpec(), tracker=TrackerConfig(robots=ROBOTS), stop=stop
        ),
    )
    with Bus(client_cfg, "test", "probe") as probe:
        poses = probe.subscribe(probe.keys.pose(), Pose, capacity=4096)
        frames = probe.subscribe(probe.keys.camera(), Frame, capacity=16)
        tracker.start()
        try:
            time.sleep(1.5)  # the tracker's session is up
            started = time.time()
            st = replay(probe, path, ReplayConfig(speed=1.0))
            took = time.time() - started
            time.sleep(0.5)
        finally:
            stop.set()
            tracker.join(timeout=30)
        got = poses.drain()
        replayed = frames.drain()
    assert st.published == 61 and st.by_family == {"truth": 60, "camera": 1}
    assert 0.8 < took < 5.0  # the recorded pace: 30 frames at 30 Hz
    seen: dict[str, set[tuple[float, float]]] = {r: set() for r in ROBOTS}
    for _, p in got:
        assert (p.x, p.y) in sent[p.robot]  # exactly a recorded position, no other
        assert abs(p.stamp - time.time()) < 10.0  # stamped now, not at the recording
        seen[p.robot].add((p.x, p.y))
    for r in ROBOTS:
        assert len(seen[r]) >= 20, (r, len(seen[r]))  # the tracker at 30 Hz saw most of them
    ((_, frame),) = replayed
    assert frame.encoding == "jpeg" and frame_image(frame).shape == (48, 64, 3)


def test_replay_faster_and_by_family(client_cfg: BusConfig, tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    _record(client_cfg, path, frames=15)
    with Bus(client_cfg, "test", "probe") as probe:
        got = probe.subscribe(probe.keys.truth(), Truth, capacity=4096)
        time.sleep(0.3)
        started = time.time()
        st = replay(probe, path, ReplayConfig(speed=4.0, families=("truth",)))
        took = time.time() - started
        time.sleep(0.3)
        truths = got.drain()
    assert st.published == 30 and st.skipped == 2  # the camera frame (its JSON and its image)
    assert took < 0.5 * 15 / 30 + 0.3  # a quarter of the recorded half second, and slack
    assert len(truths) == 30
    stamps = sorted(m.t for _, m in truths)
    assert stamps[-1] - stamps[0] < 0.5 * 15 / 30  # the send times compressed 4x


def test_replay_options_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file")
    for argv, name in (
        (["replay", str(junk)], "--connect"),
        (["replay", str(tmp_path / "none.mcap"), "--connect", "tcp/127.0.0.1:1"], "no such"),
        (["replay", str(junk), "--connect", "tcp/127.0.0.1:1", "--speed", "0"], "--speed"),
    ):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert "\n" not in err and name in err and "swarm replay: error" in err, err
