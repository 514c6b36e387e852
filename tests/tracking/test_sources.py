"""Frame sources: the bus (real Zenoh on loopback) and video files through OpenCV."""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from swarm.bus import Bus
from swarm.camera.frames import FrameError, frame_fields
from swarm.config import BusConfig
from swarm.messages import Frame
from swarm.tracking.sources import BusSource, CaptureSource


def _image(value: int, width: int = 80, height: int = 60) -> np.ndarray:
    img = np.full((height, width), 20, dtype=np.uint8)
    img[20:30, 20:30] = value
    return img


def _read(source: BusSource, timeout: float = 3.0):  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        cap = source.read(0.05)
        if cap is not None:
            return cap
    return None


def test_bus_source_gives_good_frames_and_counts_bad_ones(client_cfg: BusConfig) -> None:
    with Bus(client_cfg, "tracker", "t") as rx, Bus(client_cfg, "simulator", "s") as tx:
        source = BusSource(rx, "cam0", size=(80, 60))
        pub = tx.publisher(tx.keys.camera("cam0"), Frame)
        time.sleep(0.3)  # let the subscription reach the router
        pub.send(cam="cam0", index=0, stamp=123.5, **frame_fields(_image(200)))
        cap = _read(source)
        assert cap is not None and cap.index == 0 and cap.stamp == 123.5
        assert int(cap.image[25, 25]) == 200
        # A decodable frame of the wrong size, and a JPEG that does not decode.
        pub.send(cam="cam0", index=1, stamp=124.0, **frame_fields(_image(200, width=81)))
        assert _read(source, 0.5) is None
        fields = frame_fields(_image(200), "jpeg")
        fields["data"] = b"\xff\xd8" + b"\x00" * 100
        pub.send(cam="cam0", index=2, stamp=124.5, **fields)
        assert _read(source, 0.5) is None
        assert source.bad_frames == 2
        # Garbage bytes never reach the source: the bus drops and counts them.
        tx.session.put(tx.keys.camera("cam0"), b"\x00garbage")
        pub.send(cam="cam0", index=3, stamp=125.0, **frame_fields(_image(90)))
        cap = _read(source)
        assert cap is not None and cap.index == 3 and int(cap.image[25, 25]) == 90
        assert rx.stats.counters()["dropped"] == 1
        source.close()


def test_bus_source_keeps_only_the_newest_frame(client_cfg: BusConfig) -> None:
    with Bus(client_cfg, "tracker", "t") as rx, Bus(client_cfg, "simulator", "s") as tx:
        source = BusSource(rx, "cam0")
        pub = tx.publisher(tx.keys.camera("cam0"), Frame)
        time.sleep(0.3)
        for i in range(5):  # faster than the reader reads
            pub.send(cam="cam0", index=i, stamp=1.0 + i, **frame_fields(_image(100 + i)))
            time.sleep(0.02)
        time.sleep(0.5)
        cap = source.read(0.1)
        assert cap is not None and cap.index == 4
        assert source.read(0.05) is None


def _video(path: Path, frames: int, fps: float = 30.0) -> None:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), fps, (80, 60))
    assert writer.isOpened()
    for i in range(frames):
        writer.write(cv2.cvtColor(_image(100 + 10 * i), cv2.COLOR_GRAY2BGR))
    writer.release()


def test_video_file_is_played_at_its_frame_rate_then_finishes(tmp_path: Path) -> None:
    path = tmp_path / "clip.avi"
    _video(path, 6, fps=20.0)
    source = CaptureSource(str(path), size=(80, 60))
    started = time.monotonic()
    got = []
    while not source.finished and time.monotonic() - started < 5:
        cap = source.read(0.2)
        if cap is not None:
            got.append(cap)
    elapsed = time.monotonic() - started
    assert [c.index for c in got] == list(range(6))
    assert elapsed >= 5 / 20.0 * 0.9  # paced: 6 frames at 20 fps span 0.25 s
    values = [int(c.image[25, 25].max()) for c in got]
    assert values == sorted(values) and values[0] == pytest.approx(100, abs=8)
    source.close()


def test_video_of_the_wrong_size_gives_only_bad_frames(tmp_path: Path) -> None:
    path = tmp_path / "clip.avi"
    _video(path, 3)
    source = CaptureSource(str(path), size=(1280, 960), pace=False)
    while not source.finished:
        assert source.read(0.1) is None
    assert source.bad_frames == 3


def test_missing_video_file_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(FrameError, match="cannot open camera"):
        CaptureSource(str(tmp_path / "nope.avi"))
