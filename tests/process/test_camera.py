"""The camera pipeline in the loop: real processes, rendered frames over Zenoh, video files."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from swarm.bus import Bus
from swarm.camera.frames import frame_fields
from swarm.camera.model import CameraModel
from swarm.camera.synthetic import LedBlob, SyntheticCamera
from swarm.config import ArenaConfig, BusConfig, DetectorConfig, RenderConfig
from swarm.messages import Frame, Pose
from swarm.tracking.calibrate import calibrate_synthetic

pytestmark = pytest.mark.slow

WRONG_FRAMES = 5
"""Valid frames of the wrong size that the test publishes among the simulator's."""

sys.path.insert(0, str(Path(__file__).parent))
from test_fuzz import run_fuzz  # noqa: E402
from test_up import finish, start_up, wait_for, wait_processes  # noqa: E402


def test_formation_runs_through_the_camera_pipeline(tmp_path: Path, endpoint: str) -> None:
    out = tmp_path / "run"
    debug = out / "debug"
    proc = start_up(
        out,
        endpoint,
        *("--camera", "synthetic", "--followers", "2", "--duration", "25", "--seed", "4"),
        *("--tracker-debug-dir", str(debug), "--tracker-debug-every", "90"),
    )
    wait_processes(out, proc)
    garbage = [b"", b"\x00\x01not msgpack", json.dumps({"width": 1e9}).encode()]
    with Bus(BusConfig(connect=(endpoint,)), "test", "probe") as bus:
        key = bus.keys.camera("cam0")
        time.sleep(8.0)
        for payload in garbage:
            bus.session.put(key, payload)
        wrong = bus.publisher(key, Frame)
        small = np.zeros((480, 640), dtype=np.uint8)
        for i in range(WRONG_FRAMES):
            wrong.send(cam="cam0", index=i, stamp=time.time(), **frame_fields(small))
            time.sleep(0.2)
    # Then hostile payloads on every key some process subscribes to, camera/cam0 and led/*
    # among them (tests/process/test_fuzz.py does the same on the other kinds of run).
    report = run_fuzz(endpoint, tmp_path / "fuzz.json", 4.0, seed=0)
    assert {"swarm/default/camera/cam0", "swarm/default/led/f1"} <= set(report["sent"])
    rc, _, stderr = finish(proc)
    assert rc == 0, stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["ok"], m["message"]
    assert m["collisions"] == 0
    assert all(v is not None for v in m["reach_time_s"].values()), m["reach_time_s"]
    assert m["formation_error_m"]["mean"] < 0.05  # generous: measured ~0.004 m
    tracker = m["tracker"]
    assert tracker["identified"] == 3 and tracker["frames"] > 300, tracker
    # Frames are latest-value: a newer frame may replace a bad one before it is read.
    assert 1 <= tracker["bad_frames"] <= WRONG_FRAMES, tracker
    expected = dict(report["expected_drops"])
    expected["tracker/tracker"] += len(garbage)  # and the fuzzed payloads, each counted
    assert {p: m["dropped_by_process"].get(p) for p in expected} == expected
    assert (out / "calibration.json").exists()
    pngs = sorted(debug.glob("frame-*.png"))
    assert pngs and cv2.imread(str(pngs[-1])).shape == (960, 1280, 3)


def test_tracker_reads_a_video_file(tmp_path: Path, router: str) -> None:
    arena = ArenaConfig()
    model = CameraModel()
    render = RenderConfig(seed=3)
    calib = tmp_path / "calib.json"
    calibrate_synthetic(model, render, DetectorConfig(), arena).save(calib)
    camera = SyntheticCamera(model, render)
    clip = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(clip), cv2.VideoWriter.fourcc(*"MJPG"), 30.0, (1280, 960))
    for _ in range(120):  # 4 s of one lit robot at rest
        writer.write(cv2.cvtColor(camera.render([LedBlob(1.0, 0.8)]), cv2.COLOR_GRAY2BGR))
    writer.release()
    with Bus(BusConfig(connect=(router,)), "test", "probe") as bus:
        poses = bus.subscribe(bus.keys.pose("r1"), Pose)
        proc = subprocess.Popen(
            [
                *(sys.executable, "-m", "swarm", "agent", "tracker", "--connect", router),
                *("--camera", str(clip), "--robots", "r1", "--calibration", str(calib)),
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
        )
        try:
            rc = proc.wait(timeout=60)  # the file ends: the tracker stops by itself
        finally:
            if proc.poll() is None:
                proc.kill()
        assert rc == 0, proc.communicate()[1].decode()
        assert wait_for(lambda: len(poses._queue) > 0, 2.0)
        got = [msg for _, msg in poses.drain()]
    assert len(got) > 30
    last = got[-1]
    assert abs(last.x - 1.0) < 0.005 and abs(last.y - 0.8) < 0.005, last
