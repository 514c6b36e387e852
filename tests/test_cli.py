"""The command line: one-line errors naming the argument, config files, agents by hand."""

from __future__ import annotations

import ast
import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from swarm.bus import Bus
from swarm.cli import build_parser, main, up_summary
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
        (["agent", "follower", "--robot-control-hz", "nan"], "--robot-control-hz"),
        (["agent", "follower", "--robot-headings", "6"], "--robot-headings"),
        (["up", "--robot-speed", "0"], "--robot-speed"),
        (["agent", "follower", "--mode", "satellite"], "--mode"),
        (["agent", "follower", "--policy", "magic"], "--policy"),
        (["up", "--camera", "usb"], "--camera"),
        (["up", "--detect-threshold", "300"], "--detect-threshold"),
        (["up", "--render-noise-std", "-1"], "--render-noise-std"),
        (["up", "--camera-px-per-m", "0"], "--camera-px-per-m"),
        (["up", "--sort-gate-px", "0"], "--sort-gate-px"),
        (["agent", "tracker", "--camera", "synthetic"], "--robots"),
        (["agent", "tracker", "--camera", "synthetic", "--robots", "a"], "--calibration"),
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
    from swarm.launch.roles import config_section
    from swarm.launch.up import UP_SECTIONS, UpConfig

    path = tmp_path / "run.yaml"
    path.write_text("followers: 5\nleader:\n  speed: 0.05\nrobot:\n  speed: 0.1\n")
    ns = build_parser().parse_args(["up", "--config", str(path), "--robot-speed", "0.11"])
    data = {"followers": 5, "leader": {"speed": 0.05}, "robot": {"speed": 0.1}}
    nested = {n: config_section(c, data, ns, n, p) for n, c, p, _ in UP_SECTIONS}
    assert nested["leader"].speed == 0.05 and nested["robot"].speed == 0.11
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


def test_an_agent_error_at_start_is_one_line_from_the_role_process(tmp_path) -> None:
    """``swarm agent`` becomes the role's process: an error found only when it starts (a
    calibration file that is not there) is still one line naming the option, exit status 2."""
    argv = ["agent", "tracker", "--camera", "synthetic", "--robots", "a"]
    missing = str(tmp_path / "no.json")
    proc = subprocess.run(
        [sys.executable, "-m", "swarm", *argv, "--calibration", missing],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2, proc.stderr
    err = proc.stderr.strip()
    assert "\n" not in err and "--calibration" in err and "swarm agent tracker: error" in err, err
    few = [*argv[:-1], "a,b,c", "--detect-max-detections", "2", "--calibration", missing]
    proc = subprocess.run(
        [sys.executable, "-m", "swarm", *few], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 2, proc.stderr
    err = proc.stderr.strip()
    assert "\n" not in err and "--detect-max-detections (2)" in err, err


def test_a_follower_at_another_rate_than_its_model_refuses_to_start() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "swarm", "agent", "follower", "--robot-control-hz", "10"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2, proc.stderr
    err = proc.stderr.strip()
    assert "\n" not in err and "--robot-control-hz 10" in err and "model's 20" in err, err


# --------------------------------------------------------------------------------------------
# swarm eval and swarm bench: typed configs
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("argv", "names"),
    [
        (["eval"], "--model"),
        (["eval", "--policy", "baseline", "--episodes", "0"], "--episodes"),
        (["eval", "--policy", "baseline", "--episodes", "many"], "--episodes"),
        (["eval", "--policy", "baseline", "--suite", "walk"], "--suite"),
        (["eval", "--model", "no-such.safetensors"], "--model"),
        (["bench", "formation", "--followers", "0"], "--followers"),
        (["bench", "scale", "--followers", "three"], "--followers"),
        (["bench", "formation", "--camera", "usb"], "--camera"),
        (["bench", "learner", "--batch-sizes", "x"], "--batch-sizes"),
        (["bench", "learner", "--replay-capacities", "0"], "--replay-capacities"),
        (["bench", "actor", "--seconds", "0"], "--seconds"),
    ],
)
def test_eval_and_bench_errors_are_one_line_naming_them(
    argv: list[str], names: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and names in err and "error" in err, err


def test_eval_and_bench_options_keep_their_defaults() -> None:
    from swarm.bench import (
        ActorBenchConfig,
        FormationBenchConfig,
        LearnerBenchConfig,
        ScaleBenchConfig,
    )
    from swarm.config import from_args
    from swarm.learn.evaluate import EvalConfig
    from swarm.tracking.bench import TrackerBenchConfig

    parser = build_parser()
    ns = parser.parse_args(["eval", "--policy", "baseline"])
    assert from_args(EvalConfig, ns) == EvalConfig(
        policy="baseline", suite="reach", seed=1, env="numpy"
    )
    assert not ns.json
    for kind, cls in (
        ("formation", FormationBenchConfig),
        ("scale", ScaleBenchConfig),
        ("tracker", TrackerBenchConfig),
        ("learner", LearnerBenchConfig),
        ("actor", ActorBenchConfig),
    ):
        assert from_args(cls, parser.parse_args(["bench", kind])) == cls()
    ns = parser.parse_args(
        ["bench", "formation", "--followers", "3,6,9", "--camera", "truth,synthetic"]
    )
    cfg = from_args(FormationBenchConfig, ns)
    assert cfg.followers == (3, 6, 9) and cfg.camera == ("truth", "synthetic")


def test_eval_prints_one_line_or_json(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["eval", "--policy", "heading", "--episodes", "8", "--seed", "4"]
    assert main(argv) == 0
    line = capsys.readouterr().out.strip()
    assert "\n" not in line and line.startswith("policy=heading suite=reach seed=4 episodes=8")
    assert main([*argv, "--json"]) == 0
    figures = json.loads(capsys.readouterr().out)
    assert figures["policy"] == "heading" and figures["episodes"] == 8
    assert f"success_rate={figures['success_rate']:.4f}" in line


def _imported_by_the_parser(call: str, modules: set[str]) -> list[str]:
    """Which of ``modules`` a fresh interpreter has imported after ``call`` (from swarm.cli)."""
    code = (
        f"import sys; from swarm.cli import build_parser; {call}; "
        f"print(sorted(set({sorted(modules)!r}) & set(sys.modules)))"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    return list(ast.literal_eval(proc.stdout.strip()))


def test_building_the_parser_imports_neither_torch_nor_the_camera_pipeline() -> None:
    # Every process of a run starts through this parser: it must stay quick to import.
    heavy = {"torch", "filterpy", "motmetrics", "pybullet"}
    assert _imported_by_the_parser("build_parser()", heavy) == []


def test_one_command_s_parser_imports_only_what_that_command_needs() -> None:
    # swarm up (the command every formation run starts with) pays for none of eval's numba, the
    # bench's or the camera's SciPy and OpenCV; its options are the whole parser's.
    heavy = {"scipy", "numba", "cv2", "torch"}
    assert _imported_by_the_parser("build_parser('up')", heavy) == []
    assert _imported_by_the_parser("build_parser()", heavy) != []  # the whole one does
    whole, alone = build_parser(), build_parser("up")
    argv = ["up", "--followers", "4", "--robot-speed", "0.11", "--tracker-dropout", "0.1"]
    assert vars(whole.parse_args(argv)) == vars(alone.parse_args(argv))


def test_the_summary_line_says_when_the_figures_cover_less_than_the_run() -> None:
    from swarm.cli import up_summary

    m = {
        "formation_error_m": {"mean": 0.004, "p95": 0.007},
        "collisions": 0,
        "latency_ms": {"p50": 18.0, "p99": 30.0},
        "ticks": 100,
        "missed_ticks": 0,
        "dropped_messages": 0,
        "interval": {"to_s": 30.0, "duration_s": 30.0, "ended_early": None},
    }
    full = up_summary(3, m, "runs/x")
    assert "formation error mean 0.004 m" in full and "measured over" not in full
    m["interval"] = {"to_s": 15.2, "duration_s": 30.0, "ended_early": "the simulator was lost"}
    assert "measured over 15.2 s of 30 s only; report in runs/x" in up_summary(3, m, "runs/x")


def test_the_summary_line_of_a_run_through_the_bridge_names_its_links() -> None:
    m = {
        "formation_error_m": {"mean": 0.004, "p95": 0.008},
        "bridge": {"leader": {"connects": 1.0, "link": "closed"}, "f1": {"connects": 0.0}},
        "bridge_latency_ms": {"p50": 2.5, "p99": 5.25},
    }
    line = up_summary(1, m, "runs/x")
    assert "bridge: 1/2 robots connected, cmd -> packet p99 5.2 ms" in line
    assert "bridge" not in up_summary(1, {}, "runs/x").split("report")[0]
