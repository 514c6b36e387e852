"""The command line: one-line errors naming the argument, config files, agents by hand."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from swarm.bus import Bus
from swarm.cli import build_parser, main
from swarm.config import BusConfig
from swarm.messages import Sense


@pytest.mark.parametrize(
    ("argv", "names"),
    [
        (["up", "--followers", "0"], "--followers"),
        (["up", "--followers", "three"], "--followers"),
        (["up", "--duration", "-1"], "--duration"),
        (["up", "--listen", "localhost"], "--listen"),
        (["up", "--formation", "hexagon"], "hexagon"),
        (["up", "--trajectory", "spiral"], "spiral"),
        (["up", "--tracker-dropout", "1.5"], "--tracker-dropout"),
        (["up", "--sim-physics-hz", "100"], "--sim-physics-hz"),
        (["agent", "follower", "--offset", "1"], "--offset"),
        (["agent", "follower", "--rate-hz", "nan"], "--rate-hz"),
        (["agent", "follower", "--mode", "satellite"], "--mode"),
        (["agent", "follower", "--policy", "magic"], "--policy"),
        (["up", "--camera", "usb"], "--camera"),
        (["up", "--detect-threshold", "300"], "--detect-threshold"),
        (["up", "--render-noise-std", "-1"], "--render-noise-std"),
        (["up", "--camera-px-per-m", "0"], "--camera-px-per-m"),
        (["up", "--sort-gate-px", "0"], "--sort-gate-px"),
        (["agent", "tracker", "--camera", "synthetic"], "--robots"),
        (["agent", "tracker", "--camera", "synthetic", "--robots", "a"], "--calibration"),
        (
            [
                "agent",
                "tracker",
                "--camera",
                "synthetic",
                "--robots",
                "a",
                "--calibration",
                "no.json",
            ],
            "--calibration",
        ),
        (["agent", "simulator", "--camera-fps", "0"], "--camera-fps"),
        (["calibrate", "--camera", "no-such-video.avi"], "--camera"),
        (["calibrate", "--pairs", "no-such-pairs.csv"], "no-such-pairs.csv"),
        (["bench", "tracker", "--sequences", "nope"], "--sequences"),
        (["bench", "tracker", "--seconds", "0"], "--seconds"),
    ],
)
def test_bad_arguments_are_one_line_naming_them(
    argv: list[str], names: str, capsys: pytest.CaptureFixture[str], tmp_path
) -> None:
    argv = [*argv, "--out", str(tmp_path)] if argv[0] == "up" else argv
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and names in err and "error" in err, err


def test_unknown_option_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["up", "--bogus", "1"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "--bogus" in err


def test_config_file_sections_and_command_line_override(tmp_path) -> None:
    from swarm.cli import UP_SECTIONS, _section
    from swarm.launch.up import UpConfig

    path = tmp_path / "run.yaml"
    path.write_text("followers: 5\nleader:\n  speed: 0.05\nfollower:\n  speed: 0.1\n")
    ns = build_parser().parse_args(["up", "--config", str(path), "--follower-speed", "0.11"])
    data = {"followers": 5, "leader": {"speed": 0.05}, "follower": {"speed": 0.1}}
    nested = {n: _section(c, data, ns, n, p) for n, c, p, _ in UP_SECTIONS}
    assert nested["leader"].speed == 0.05 and nested["follower"].speed == 0.11
    from swarm.config import from_args, from_mapping

    top = from_args(UpConfig, ns, base=from_mapping(UpConfig, {"followers": 5}))
    assert top.followers == 5


def test_bad_config_file_is_one_line(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "run.yaml"
    path.write_text("leader:\n  warp: 9\n")
    assert main(["up", "--config", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "warp" in err


def test_help_lists_units() -> None:
    text = build_parser().format_help()
    assert "up" in text and "agent" in text
    up_help = subprocess.run(
        [sys.executable, "-m", "swarm", "up", "--help"], capture_output=True, text=True, check=True
    ).stdout
    assert "--tracker-bearing-noise" in up_help and "[rad]" in up_help


@pytest.mark.slow
def test_agents_by_hand_join_a_router_and_stop_on_sigterm(endpoint: str) -> None:
    agent = [sys.executable, "-m", "swarm", "agent"]
    router = subprocess.Popen([*agent, "router", "--listen", endpoint], start_new_session=True)
    follower = None
    try:
        time.sleep(1.0)
        follower = subprocess.Popen(
            [*agent, "follower", "--connect", endpoint, "--id", "f4", "--offset", "0.3,0"],
            start_new_session=True,
        )
        with Bus(BusConfig(connect=(endpoint,)), "test", "probe") as bus:
            watch = bus.watch_liveliness(bus.keys.alive("follower", "f4"))
            deadline = time.monotonic() + 20
            while not watch.alive and time.monotonic() < deadline:
                watch.poll()
                time.sleep(0.05)
            assert watch.alive, "follower never came up"
        follower.send_signal(signal.SIGTERM)
        assert follower.wait(timeout=10) == 0
    finally:
        for p in (follower, router):
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGINT)
                p.wait(timeout=10)
    assert router.returncode == 0


def test_inspect_json(router: str, capsys: pytest.CaptureFixture[str]) -> None:
    with Bus(BusConfig(connect=(router,)), "follower", "f9") as bus:
        bus.latest(bus.keys.sense("f9"), Sense)
        time.sleep(0.3)
        assert main(["inspect", "--connect", router, "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["follower/f9"] == ["swarm/default/sense/f9"]


def test_calibrate_synthetic_and_from_pairs(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    from swarm.camera.model import CameraModel
    from swarm.tracking.calibration import Calibration

    out = tmp_path / "calib.json"
    assert main(["calibrate", "--out", str(out), "--render-reflections", "2"]) == 0
    assert "20 points" in capsys.readouterr().out
    calib = Calibration.load(out)
    model = CameraModel()
    np.testing.assert_allclose(
        calib.pixel_to_world(model.project([[1.0, 0.5]])), [[1.0, 0.5]], atol=2e-3
    )
    pairs = tmp_path / "pairs.csv"
    world = [(0.2, 0.2), (2.3, 0.2), (2.3, 1.8), (0.2, 1.8), (1.2, 1.0)]
    rows = [f"{u},{v},{x},{y}" for (x, y), (u, v) in zip(world, model.project(world), strict=True)]
    pairs.write_text("u,v,x,y\n" + "\n".join(rows) + "\n")
    out2 = tmp_path / "calib2.json"
    assert main(["calibrate", "--pairs", str(pairs), "--out", str(out2)]) == 0
    assert "5 points" in capsys.readouterr().out
    np.testing.assert_allclose(
        Calibration.load(out2).pixel_to_world(model.project([[1.0, 0.5]])), [[1.0, 0.5]], atol=1e-6
    )
