"""swarm record: a fleet's messages written into MCAP as they arrive, read back with mcap."""

from __future__ import annotations

import json
import os
import struct
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader

from swarm.bus import Bus
from swarm.camera.frames import frame_fields
from swarm.cli import main
from swarm.config import BusConfig
from swarm.formations import Formation
from swarm.messages import Frame, Led, Log, Pose, Sense, Status, Truth, entry
from swarm.runtime.record import LED_OFF_COLOR, Recorder, family_of, led_colour
from tests.conftest import wait_for_port


def _read(path: Path) -> tuple[dict[str, str], dict[str, list[bytes]]]:
    """Topic -> schema name, and topic -> the messages' data, of an MCAP file."""
    schemas: dict[str, str] = {}
    data: dict[str, list[bytes]] = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            schemas[channel.topic] = schema.name if schema is not None else ""
            data.setdefault(channel.topic, []).append(message.data)
    return schemas, data


class _Pixels:
    """A camera 100 px per metre, its origin at the world's."""

    def world_to_pixel(self, xy: Any) -> Any:
        return np.asarray(xy) * 100.0


def test_family_of_keys() -> None:
    root = "swarm/default"
    assert family_of(root, f"{root}/truth/f1") == "truth"
    assert family_of(root, f"{root}/hw/cmd/f1") == "hw/cmd"
    assert family_of(root, f"{root}/status/follower/f1") == "status"
    assert family_of(root, f"{root}/stop") == "stop"
    assert family_of(root, f"{root}/camera/cam0") == "camera"
    assert family_of(root, f"{root}/train/r/experience/a0") is None
    assert family_of(root, f"{root}/alive/follower/f1") is None
    assert family_of(root, "swarm/other/truth/f1") is None


def test_a_fleet_is_recorded_as_foxglove_channels(client_cfg: BusConfig, tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    image = np.full((48, 64), 40, dtype=np.uint8)
    image[20:28, 30:38] = 255
    with Bus(client_cfg, "test", "pub") as pub, Bus(client_cfg, "record", "test") as bus:
        form = Formation(offsets=((-0.3, 0.0),), follow=("leader",))
        rec = Recorder(
            bus,
            path,
            scene_hz=50.0,
            formation=form,
            obstacles=((1.5, 1.5, 0.2),),
            pixels=_Pixels(),
        )

        # Batched (not express) and paced below: on a loaded machine Zenoh drops some of a
        # burst of express messages (congestion control), and this test counts every one.
        def batched(key: str, cls: Any) -> Any:
            return pub.publisher(key, cls, express=False)

        pose = batched(pub.keys.pose("f1"), Pose)
        truth = {r: batched(pub.keys.truth(r), Truth) for r in ("leader", "f1")}
        log = batched(pub.keys.log("follower", "f1"), Log)
        sense = batched(pub.keys.sense("f1"), Sense)
        status = batched(pub.keys.status("follower", "f1"), Status)
        frames = batched(pub.keys.camera("cam0"), Frame)
        led = batched(pub.keys.led("f1"), Led)
        publishers = [*truth.values(), log, sense, status, frames, led, pose]
        deadline = time.monotonic() + 10.0
        while not all(p._pub.matching_status.matching for p in publishers):
            assert time.monotonic() < deadline, "the recorder's subscription never matched"
            time.sleep(0.05)
        for k in range(5):
            for r, p in truth.items():
                x = 0.5 + 0.1 * k - (0.3 if r == "f1" else 0.0)
                p.send(robot=r, x=x, y=1.0, vx=0.1, vy=0.0, sim_time=k / 30)
            sense.send(robot="f1", stamp=time.time(), entries=(entry("leader", 0.5, 0.3),))
            time.sleep(0.01)
        truth["leader"]._seq += 2  # two of the leader's truth messages lost on the way
        truth["leader"].send(robot="leader", x=0.9, y=1.0, vx=0.1, vy=0.0, sim_time=0.2)
        status.send(
            role="follower",
            id="f1",
            state="running",
            counters={"rx": 3.0},
            mode=None,
            latency_ms=(4.0, 6.0, 20.0),
        )
        log.send(
            role="follower",
            id="f1",
            level="WARNING",
            logger="swarm.follower",
            text="sense stale",
            stamp=time.time(),
        )
        pose.send(robot="f1", x=0.5, y=0.25, vx=0.0, vy=0.0, stamp=time.time())
        deadline = time.monotonic() + 10.0
        while "f1" not in rec._poses and time.monotonic() < deadline:
            rec.pump(0.05)  # the pose before the frame it is drawn on
        frames.send(cam="cam0", index=0, stamp=time.time(), **frame_fields(image, "raw"))
        led.send(robot="f1", r=255, g=0, b=0, brightness=1.0)
        pub.session.put(pub.keys.truth("f1"), b"\xc1 not a message")
        deadline = time.monotonic() + 10.0
        while rec.stats.written + rec.stats.dropped < 22 and time.monotonic() < deadline:
            rec.pump(0.05)
        time.sleep(0.05)
        rec.pump(0.0)  # the scene, due at 50 Hz
        rec.close()  # the latency window, written on close
    st = rec.stats
    assert (st.written, st.images, st.dropped, st.missed) == (21, 1, 1, 2)
    assert st.by_family == {
        "truth": 11,
        "sense": 5,
        "status": 1,
        "camera": 1,
        "led": 1,
        "log": 1,
        "pose": 1,
    }
    assert st.scenes >= 1
    schemas, data = _read(path)
    root = "/swarm/default"
    assert schemas[f"{root}/camera/cam0/image"] == "foxglove.CompressedImage"
    assert schemas["/scene"] == "foxglove.SceneUpdate"
    assert len(data[f"{root}/truth/f1"]) == 5 and len(data[f"{root}/sense/f1"]) == 5
    first = json.loads(data[f"{root}/truth/f1"][0])
    assert (first["family"], first["robot"], first["x"]) == ("truth", "f1", pytest.approx(0.2))
    seen = json.loads(data[f"{root}/sense/f1"][0])["entries"]
    assert seen[0]["id"] == "leader" and seen[0]["distance"] == 0.3
    assert json.loads(data[f"{root}/status/follower/f1"][0])["counters"] == {"rx": 3.0}
    assert "data" not in json.loads(data[f"{root}/camera/cam0"][0])  # the pixels: image only
    # the formation: f1 sits 0.3 m behind the leader, on its target (error 0, as both move)
    error = json.loads(data["/formation"][-1])
    assert error["followers"]["f1"] == pytest.approx(0.0, abs=1e-9)
    assert error["max_m"] == pytest.approx(0.0, abs=1e-9)
    latency = json.loads(data["/latency"][-1])
    assert (latency["samples"], latency["max_ms"], latency["p50_ms"]) == (3, 20.0, 6.0)
    assert set(latency["robots"]) == {"f1"}
    assert schemas["/log"] == "foxglove.Log"
    assert b"sense stale" in data["/log"][0] and b"follower/f1" in data["/log"][0]  # protobuf
    # the tracked pose on the image: a circle at (50, 25) px (protobuf doubles), and its id
    assert schemas[f"{root}/camera/cam0/annotations"] == "foxglove.ImageAnnotations"
    (marks,) = data[f"{root}/camera/cam0/annotations"]
    assert b"f1" in marks
    assert struct.pack("<d", 50.0) in marks and struct.pack("<d", 25.0) in marks
    scene = data["/scene"][-1]
    for marker in (b"formation", b"obstacles", b"arena", b"leader", b"f1"):
        assert marker in scene  # the entities' ids, in the protobuf SceneUpdate


def test_an_leds_colour_in_the_scene() -> None:
    def led(r: int, g: int, b: int, brightness: float) -> Led:
        return Led(seq=0, t=1.0, robot="f1", r=r, g=g, b=b, brightness=brightness)

    assert led_colour(led(255, 0, 0, 1.0)) == (1.0, 0.0, 0.0)
    assert led_colour(led(255, 255, 255, 0.5)) == (0.5, 0.5, 0.5)
    assert led_colour(led(255, 255, 255, 0.0)) == LED_OFF_COLOR  # off: dark grey, not invisible


def test_record_options_are_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    for argv, name in (
        (["record"], "--connect"),
        (["record", "--connect", "tcp/127.0.0.1:1", "--duration", "-1"], "--duration"),
        (["record", "--connect", "tcp/127.0.0.1:1", "--scene-hz", "0"], "--scene-hz"),
        (["record", "--connect", "tcp/127.0.0.1:1", "--priority", "high"], "--priority"),
        (["record", "--connect", "tcp/127.0.0.1:1", "--formation", "grid"], "--followers"),
        (["record", "--connect", "tcp/127.0.0.1:1", "--formation", "blob"], "blob"),
        (["record", "--connect", "tcp/127.0.0.1:1", "--obstacles", "1,2"], "--obstacles"),
        (
            ["record", "--connect", "tcp/127.0.0.1:1", "--calibration", "/nonexistent.json"],
            ("--calibration"),
        ),
        (["view", "--connect", "tcp/127.0.0.1:1", "--view", "localhost:http"], "--view"),
        (["view", "--connect", "tcp/127.0.0.1:1", "--view", "70000"], "--view"),
    ):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert "\n" not in err and name in err and f"swarm {argv[0]}: error" in err, err


@pytest.mark.parametrize(
    "argv",
    [
        ["up", "--record", "never.mcap", "--out", "never-run"],
        ["up", "--view", "8765", "--out", "never-run"],
        ["record", "--connect", "tcp/127.0.0.1:1"],
    ],
)
def test_recording_without_the_view_extra_is_one_line_before_anything_starts(
    argv: list[str], capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "foxglove", None)  # import foxglove fails
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "needs foxglove-sdk: pip install -e '.[view]'" in err, err
    assert f"swarm {argv[0]}" in err and (argv[1] in err or argv[0] == "record"), err
    assert not Path("never-run").exists() and not Path("never.mcap").exists()


@pytest.mark.slow
def test_a_killed_recorder_keeps_what_it_flushed(router: str, tmp_path: Path) -> None:
    import signal
    import subprocess
    import sys

    from mcap.records import Message as McapMessage
    from mcap.stream_reader import StreamReader

    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-m", "swarm", "record", "--connect", router, "--out", str(path)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        with Bus(BusConfig(connect=(router,)), "test", "pub") as pub:
            p = pub.publisher(pub.keys.truth("f1"), Truth)
            deadline = time.monotonic() + 60.0
            while not path.exists() and time.monotonic() < deadline:
                time.sleep(0.1)
            time.sleep(2.0)  # the recorder's session is up
            # it yields the CPU to the robots' processes: SCHED_IDLE, and so do the threads of
            # its Zenoh session (started after it), which receive every message
            policies = {
                Path(f"/proc/{proc.pid}/task/{task}/comm").read_text().strip(): (
                    os.sched_getscheduler(int(task))
                )
                for task in os.listdir(f"/proc/{proc.pid}/task")
            }
            zenoh_threads = [n for n in policies if n.startswith(("rx-", "tx-", "net-"))]
            assert zenoh_threads, policies
            assert os.sched_getscheduler(proc.pid) == os.SCHED_IDLE
            assert all(policies[n] == os.SCHED_IDLE for n in zenoh_threads), policies
            for k in range(300):  # 3 s at 100 Hz
                p.send(robot="f1", x=0.5, y=1.0, vx=0.0, vy=0.0, sim_time=k / 100)
                time.sleep(0.01)
            time.sleep(2.5)  # more than FLUSH_S after the last message
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    count = 0
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f).records:
                count += isinstance(record, McapMessage)
        except Exception:
            pass
    assert count >= 250, count  # the flushed messages are there, without summary or index


def test_the_live_view_serves_the_channels_to_a_foxglove_client(
    client_cfg: BusConfig,
) -> None:
    import struct
    import threading

    from websockets.sync.client import connect

    from tests.conftest import free_port

    port = free_port()
    done = threading.Event()
    with Bus(client_cfg, "test", "pub") as pub, Bus(client_cfg, "view", "test") as bus:
        rec = Recorder(bus, None, view=f"127.0.0.1:{port}", scene_hz=20.0)
        assert rec.server is not None and rec.server.port == port
        truth = pub.publisher(pub.keys.truth("f1"), Truth)

        def feed() -> None:  # the bus side: truth at 20 Hz, the recorder pumping
            k = 0
            while not done.is_set():
                truth.send(robot="f1", x=0.5 + 0.001 * k, y=1.0, vx=0.0, vy=0.0, sim_time=k / 20)
                rec.pump(0.05)
                k += 1

        feeder = threading.Thread(target=feed)
        feeder.start()
        try:
            with connect(
                f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"], open_timeout=10
            ) as ws:
                topics: dict[str, int] = {}
                got: dict[str, Any] | None = None
                deadline = time.monotonic() + 20.0
                while got is None and time.monotonic() < deadline:
                    frame = ws.recv(timeout=5.0)
                    if isinstance(frame, str):
                        op = json.loads(frame)
                        if op["op"] == "advertise":
                            topics |= {c["topic"]: c["id"] for c in op["channels"]}
                            key = "/swarm/default/truth/f1"
                            if key in topics:
                                sub = {"id": 7, "channelId": topics[key]}
                                ws.send(json.dumps({"op": "subscribe", "subscriptions": [sub]}))
                    elif frame[0] == 1:  # message data: opcode, subscription, log time, payload
                        sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
                        assert sub_id == 7 and log_time > 0
                        got = json.loads(frame[13:])
        finally:
            done.set()
            feeder.join(timeout=10)
            rec.close()
    assert got is not None and got["robot"] == "f1" and got["family"] == "truth"
    assert "/scene" in topics


@pytest.mark.slow
def test_the_router_records_from_its_own_session(endpoint: str, tmp_path: Path) -> None:
    """``swarm agent router --record-out``: every message through the router lands in the file
    (here part 2 of it, as after two restarts: ``run.2.mcap``, ``run.mcap`` untouched), its
    counts go out in the router's status, and SIGTERM finishes the file."""
    import signal
    import subprocess
    import sys

    first = tmp_path / "run.mcap"
    first.write_bytes(b"the part written before the restarts")
    argv = [sys.executable, "-m", "agents.router", f"--listen={endpoint}"]
    argv += [f"--record-out={first}", "--record-part=2", "--record-formation=line"]
    argv += ["--record-followers=1"]
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    written = 0.0
    try:
        wait_for_port(endpoint, proc)
        with Bus(BusConfig(connect=(endpoint,)), "test", "pub") as pub:
            statuses = pub.subscribe(pub.keys.status("router", "router"), Status)
            key = pub.keys.truth("f1")
            truth = pub.publisher(key, Truth, express=False)
            deadline = time.monotonic() + 30.0
            while not truth._pub.matching_status.matching:  # the router's own subscriber
                assert time.monotonic() < deadline, "the router's recorder never subscribed"
                time.sleep(0.05)
            for k in range(200):
                truth.send(robot="f1", x=0.5, y=1.0, vx=0.0, vy=0.0, sim_time=k / 100)
                time.sleep(0.005)
            deadline = time.monotonic() + 30.0
            while written < 200 and time.monotonic() < deadline:
                for _, st in statuses.drain():
                    written = st.counters.get("written", written)
                time.sleep(0.1)
    finally:
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=60)
    assert rc == 0, proc.stderr.read() if proc.stderr else ""
    assert written >= 200  # the router's status carried the recorder's counts
    assert first.read_bytes() == b"the part written before the restarts"
    schemas, data = _read(tmp_path / "run.2.mcap")  # finished: summary and index readable
    assert len(data["/" + key]) == 200
    assert schemas["/scene"] == "foxglove.SceneUpdate"


@pytest.mark.slow
def test_a_recorder_that_fails_leaves_the_router_routing(endpoint: str, tmp_path: Path) -> None:
    import signal
    import subprocess
    import sys

    blocked = tmp_path / "a-file"
    blocked.write_text("not a directory")
    argv = [sys.executable, "-m", "agents.router", f"--listen={endpoint}"]
    argv += [f"--record-out={blocked / 'run.mcap'}"]  # its directory cannot be made
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    got: list[Truth] = []
    try:
        wait_for_port(endpoint, proc)
        cfg = BusConfig(connect=(endpoint,))
        with Bus(cfg, "test", "pub") as pub, Bus(cfg, "test", "sub") as sub:
            inbox = sub.subscribe(sub.keys.truth("f1"), Truth)
            truth = pub.publisher(pub.keys.truth("f1"), Truth, express=False)
            deadline = time.monotonic() + 30.0
            while not got and time.monotonic() < deadline:
                truth.send(robot="f1", x=0.5, y=1.0, vx=0.0, vy=0.0, sim_time=0.0)
                time.sleep(0.1)
                got += [m for _, m in inbox.drain()]
    finally:
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=60)
    assert got, "the router stopped routing when its recorder failed"
    assert rc == 1  # the failed recording is the router's exit status
    assert "the recorder failed" in (proc.stderr.read() if proc.stderr else "")


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--record-out=x.mcap", "--record-priority=bogus"], "--record-priority must be one of"),
        (["--record-view=nonsense:port"], "--record-view must be [HOST:]PORT"),
        (["--record-out=x.mcap", "--record-spacing=-1"], "--record-spacing"),
        (["--record-out=x.mcap", "--record-calibration=/no/such.json"], "--record-calibration"),
    ],
)
def test_the_routers_record_options_are_one_line_errors(
    args: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    from agents.router import main as router_main
    from swarm.launch.roles import run_role
    from tests.conftest import free_port

    rc = run_role("router", router_main, [f"--listen=tcp/127.0.0.1:{free_port()}", *args])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1, err
    assert err.startswith("swarm agent router: error: ") and message in err, err
    assert not Path("x.mcap").exists()  # refused before anything was written
