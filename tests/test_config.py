"""Tests of swarm.config: CLI and file round trips, validation naming the option, obstacles."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from swarm.bridge.config import BridgeConfig, EmulatorConfig
from swarm.config import (
    ArenaConfig,
    BusConfig,
    ConfigError,
    FollowerConfig,
    LeaderConfig,
    SimConfig,
    TrackerConfig,
    add_arguments,
    from_args,
    from_mapping,
    load_file,
    opt,
    parse_obstacles,
    parse_value,
    to_argv,
    to_dict,
)
from swarm.robot import RobotSpec

# One config per role, every listed field away from its default.
NON_DEFAULT: list[Any] = [
    SimConfig(
        robots=("lead", "a", "b"),
        leader="lead",
        leader_start=(0.5, 1.25),
        seed=42,
        physics_hz=480.0,
        truth_hz=0.1,
        max_speed=0.7,
        cmd_timeout=1.0 / 3.0,
        realtime=False,
        camera="top",
        camera_fps=15.0,
        camera_encoding="jpeg",
        jpeg_quality=75,
        hardware=True,
    ),
    BridgeConfig(
        id="bridge2",
        inventory="lab.yaml",
        robots=("f1", "f2"),
        adapter="tcp://127.0.0.1:50005",
        cmd_timeout=0.3,
        max_speed=0.4,
        write_interval=0.06,
        response_timeout=0.4,
        op_timeout=3.0,
        scan_timeout=8.0,
        stagger=1.0,
        retry_initial=1.0,
        retry_max=20.0,
        max_attempts=4,
        motion_timeout=2.0,
        battery_every=30.0,
        report="bridge.json",
    ),
    EmulatorConfig(
        id="emu2",
        serve="127.0.0.1:50010",
        robots=("f1", "f2"),
        rate_hz=100.0,
        speed_per_mps=150.0,
        heading_spread=45.0,
        gain_spread=0.1,
        seed=4,
        battery_v=7.2,
        not_found=("f2",),
        drop_after=5.0,
        delay=0.01,
        corrupt=0.1,
        bad_checksum=0.05,
        connect_fail=0.2,
    ),
    TrackerConfig(
        leader="lead",
        rate_hz=12.5,
        sense_range=1.1,
        sense_hz=10.0,
        sense_max_entries=4,
        walls=False,
        bearing_noise=0.02,
        distance_noise=0.01,
        position_noise=0.005,
        dropout=0.1,
        message_dropout=0.05,
        delay=0.04,
        truth_timeout=0.25,
        seed=-3,
        robots=("lead", "a"),
        cam="top",
        calibration="calib.json",
        frame_timeout=0.25,
        debug_dir="dbg",
        debug_every=5,
        debug_video="dbg.avi",
    ),
    LeaderConfig(
        id="boss",
        trajectory="square",
        size=0.75,
        center=(-1.5, 2.0e-3),
        speed=0.1,
        kp=2.0,
        ki=0.0,
        kd=-0.5,
        max_speed=0.25,
        pose_timeout=0.75,
        resume_nearest=False,
        safety_gain=3.5,
        control="tick",
    ),
    FollowerConfig(
        id="f9",
        offset=(-0.3, 0.45),
        follow="f8",
        policy="baseline",
        reach_in=0.02,
        reach_out=0.4,
        sense_timeout=2.0,
        brake_after=0.25,
        velocity_filter_tau=0.3,
        reference_filter="lowpass",
        reference_coast=0.1,
        reference_noise=0.02,
        reference_accel=0.5,
        neighbour_tau=0.3,
        control="tick",
        reach_model="r.safetensors",
        keep_model="k.safetensors",
    ),
    BusConfig(
        mode="peer",
        connect=("tcp/127.0.0.1:7447", "udp/127.0.0.2:7448"),
        listen=("tcp/0.0.0.0:7450",),
        zenoh_config="/etc/zenoh.json5",
        multicast=True,
        shared_memory=True,
        fleet="lab",
        max_clock_skew=0.25,
        max_message_age=30.0,
        max_message_size=4 << 20,
    ),
    ArenaConfig(arena_width=3.5, arena_height=1.25, obstacles="1,1,0.1;2,1,0.2"),
    RobotSpec(
        radius=0.05,
        speed=0.2,
        velocity_tau=0.2,
        accel_limit=2.5,
        control_hz=40.0,
        safety_distance=0.08,
    ),
]


def _parser(cls: type, prefix: str = "", exclude: tuple[str, ...] = ()) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(exit_on_error=False)
    add_arguments(parser, cls, prefix, exclude)
    return parser


def _from_argv(cls: type, argv: list[str], prefix: str = "", base: Any = None) -> Any:
    ns = _parser(cls, prefix).parse_args(argv)
    return from_args(cls, ns, prefix, base=base)


# --------------------------------------------------------------------------------------------
# Command-line round trips
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("cfg", NON_DEFAULT, ids=lambda c: type(c).__name__)
def test_every_field_is_away_from_its_default(cfg: Any) -> None:
    default = type(cfg)()
    assert all(
        getattr(cfg, f.name) != getattr(default, f.name)
        for f in dataclasses.fields(cfg)
        # headings: 8 is the only value supported; secure excludes peer mode, a Zenoh config
        # file and multicast, which the BusConfig above has (test_a_secure_bus_round_trips)
        if f.name not in ("camera", "headings", "secure")
    )


def test_a_secure_bus_round_trips() -> None:
    cfg = BusConfig(connect=("tls/127.0.0.1:7447",), fleet="lab", secure="/etc/swarm/profile")
    assert _from_argv(BusConfig, to_argv(cfg)) == cfg


@pytest.mark.parametrize("cfg", NON_DEFAULT, ids=lambda c: type(c).__name__)
def test_cli_round_trip(cfg: Any) -> None:
    argv = to_argv(cfg)
    assert len(argv) == sum(
        getattr(cfg, f.name) != f.default for f in dataclasses.fields(cfg)
    )  # only what differs is written
    back = _from_argv(type(cfg), argv)
    assert back == cfg
    for f in dataclasses.fields(cfg):  # the types survive, not only the values
        assert type(getattr(back, f.name)) is type(getattr(cfg, f.name))


@pytest.mark.parametrize("cfg", NON_DEFAULT, ids=lambda c: type(c).__name__)
def test_cli_round_trip_with_prefix(cfg: Any) -> None:
    argv = to_argv(cfg, prefix="x-")
    assert all(a.startswith("--x-") for a in argv)
    assert _from_argv(type(cfg), argv, prefix="x-") == cfg


@pytest.mark.parametrize(
    "cls", [SimConfig, TrackerConfig, LeaderConfig, FollowerConfig, BusConfig, ArenaConfig]
)
def test_defaults_need_no_arguments(cls: type) -> None:
    assert to_argv(cls()) == []
    assert _from_argv(cls, []) == cls()


def test_float_round_trip_is_exact() -> None:
    cfg = LeaderConfig(speed=0.1 + 0.2, kp=1e-7, center=(1.0 / 3.0, -2.0 / 7.0))
    assert _from_argv(LeaderConfig, to_argv(cfg)) == cfg


def test_options_are_kebab_case() -> None:
    argv = to_argv(SimConfig(physics_hz=300.0, leader_start=(1.0, 2.0)))
    assert argv == ["--leader-start=1.0,2.0", "--physics-hz=300.0"]


def test_from_args_overrides_a_base() -> None:
    base = FollowerConfig(id="f4", reach_in=0.02)
    cfg = _from_argv(FollowerConfig, ["--reach-out", "0.3"], base=base)
    assert cfg == dataclasses.replace(base, reach_out=0.3)


def test_add_arguments_excludes_fields_and_prefixes() -> None:
    parser = _parser(FollowerConfig, "follower-", ("id", "offset"))
    ns = parser.parse_args(["--follower-reach-out", "0.3"])
    assert ns.follower_reach_out == "0.3"
    _, rest = parser.parse_known_args(["--follower-id", "f2"])
    assert rest == ["--follower-id", "f2"]  # excluded: not an option
    assert from_args(FollowerConfig, ns, "follower-") == FollowerConfig(reach_out=0.3)


def test_help_shows_field_help_and_default() -> None:
    text = " ".join(_parser(TrackerConfig).format_help().split())  # undo line wrapping
    assert "--bearing-noise" in text
    assert "std of Gaussian noise on each bearing [rad] (default: 0.0)" in text


def test_tuple_options_take_commas() -> None:
    cfg = _from_argv(BusConfig, ["--connect", "tcp/a:1, tcp/b:2,"])
    assert cfg.connect == ("tcp/a:1", "tcp/b:2")
    assert _from_argv(BusConfig, ["--connect="]).connect == ()


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["--realtime"], True),
        (["--realtime=false"], False),
        (["--realtime", "no"], False),
        (["--realtime=OFF"], False),
        (["--realtime=0"], False),
        (["--realtime=yes"], True),
        (["--realtime=1"], True),
        ([], True),
    ],
)
def test_bool_flags(argv: list[str], expected: bool) -> None:
    assert _from_argv(SimConfig, argv).realtime is expected


def test_bool_flag_without_value_means_true() -> None:
    assert _from_argv(BusConfig, ["--multicast"]).multicast is True
    assert _from_argv(BusConfig, ["--multicast", "--mode", "peer"]) == BusConfig(
        multicast=True, mode="peer"
    )


@pytest.mark.parametrize(
    ("cls", "argv", "option"),
    [
        (SimConfig, ["--physics-hz=fast"], "--physics-hz"),
        (SimConfig, ["--physics-hz=nan"], "--physics-hz"),
        (SimConfig, ["--physics-hz=inf"], "--physics-hz"),
        (SimConfig, ["--seed=1.5"], "--seed"),
        (SimConfig, ["--seed=x"], "--seed"),
        (SimConfig, ["--realtime=maybe"], "--realtime"),
        (SimConfig, ["--leader-start=1,nan"], "--leader-start"),
        (SimConfig, ["--leader-start=1,a"], "--leader-start"),
        (TrackerConfig, ["--rate-hz="], "--rate-hz"),
        (TrackerConfig, ["--dropout=10%"], "--dropout"),
        (BusConfig, ["--multicast=2"], "--multicast"),
        (FollowerConfig, ["--offset=0,-inf"], "--offset"),
    ],
)
def test_bad_types_from_the_command_line_name_the_option(
    cls: type, argv: list[str], option: str
) -> None:
    with pytest.raises(ConfigError, match=f"^{option}"):
        _from_argv(cls, argv)


def test_bad_types_with_prefix_name_the_prefixed_option() -> None:
    with pytest.raises(ConfigError, match=r"^--tracker-rate-hz"):
        _from_argv(TrackerConfig, ["--tracker-rate-hz=x"], prefix="tracker-")


def test_parse_value_types() -> None:
    assert parse_value(tuple[int, ...], "1, 2,3", "--n") == (1, 2, 3)
    assert parse_value(float, "1e-3", "--x") == 1e-3
    assert parse_value(str, " a ", "--s") == " a "
    with pytest.raises(TypeError, match=r"X \| None"):
        parse_value(int | str, "1", "--x")


# --------------------------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("cls", "kwargs", "option"),
    [
        (BusConfig, {"mode": "server"}, "--mode"),
        (BusConfig, {"fleet": ""}, "--fleet"),
        (BusConfig, {"fleet": "a/b"}, "--fleet"),
        (BusConfig, {"fleet": "a*"}, "--fleet"),
        (ArenaConfig, {"arena_width": 0.0}, "--arena-width"),
        (ArenaConfig, {"arena_height": -1.0}, "--arena-height"),
        (RobotSpec, {"radius": math.nan}, "--robot-radius"),
        (BusConfig, {"max_clock_skew": 0.0}, "--max-clock-skew"),
        (BusConfig, {"max_message_age": -1.0}, "--max-message-age"),
        (ArenaConfig, {"arena_width": math.inf}, "--arena-width"),
        (SimConfig, {"robots": ()}, "--robots"),
        (SimConfig, {"robots": ("a", "b", "a")}, "--robots"),
        (SimConfig, {"physics_hz": 239.9}, "--physics-hz"),
        (SimConfig, {"physics_hz": math.nan}, "--physics-hz"),
        (SimConfig, {"physics_hz": math.inf}, "--physics-hz"),
        (SimConfig, {"truth_hz": 0.0}, "--truth-hz"),
        (RobotSpec, {"velocity_tau": -0.1}, "--robot-velocity-tau"),
        (RobotSpec, {"accel_limit": 0.0}, "--robot-accel-limit"),
        (SimConfig, {"cmd_timeout": 0.0}, "--cmd-timeout"),
        (SimConfig, {"leader_start": (1.0,)}, "--leader-start"),
        (SimConfig, {"leader_start": (1.0, 2.0, 3.0)}, "--leader-start"),
        (TrackerConfig, {"camera": ""}, "--camera"),
        (TrackerConfig, {"camera": "synthetic"}, "--robots"),
        (TrackerConfig, {"camera": "synthetic", "robots": ("a",)}, "--calibration"),
        (TrackerConfig, {"robots": ("a", "a")}, "--robots"),
        (TrackerConfig, {"cam": "a/b"}, "--cam"),
        (TrackerConfig, {"sense_hz": -1.0}, "--sense-hz"),
        (TrackerConfig, {"sense_hz": math.nan}, "--sense-hz"),
        (TrackerConfig, {"frame_timeout": 0.0}, "--frame-timeout"),
        (TrackerConfig, {"debug_every": 0}, "--debug-every"),
        (SimConfig, {"camera": "a b"}, "--camera"),
        (SimConfig, {"camera_fps": 0.0}, "--camera-fps"),
        (SimConfig, {"camera_encoding": "bmp"}, "--camera-encoding"),
        (SimConfig, {"jpeg_quality": 0}, "--jpeg-quality"),
        (TrackerConfig, {"rate_hz": 0.0}, "--rate-hz"),
        (TrackerConfig, {"rate_hz": math.nan}, "--rate-hz"),
        (TrackerConfig, {"sense_range": -1.0}, "--sense-range"),
        (TrackerConfig, {"bearing_noise": -0.01}, "--bearing-noise"),
        (TrackerConfig, {"bearing_noise": math.nan}, "--bearing-noise"),
        (TrackerConfig, {"distance_noise": -0.01}, "--distance-noise"),
        (TrackerConfig, {"position_noise": math.inf}, "--position-noise"),
        (TrackerConfig, {"delay": -0.5}, "--delay"),
        (TrackerConfig, {"dropout": 1.0}, "--dropout"),
        (TrackerConfig, {"dropout": -0.1}, "--dropout"),
        (TrackerConfig, {"dropout": math.nan}, "--dropout"),
        (TrackerConfig, {"message_dropout": 1.5}, "--message-dropout"),
        (LeaderConfig, {"size": 0.0}, "--size"),
        (LeaderConfig, {"speed": -0.1}, "--speed"),
        (RobotSpec, {"control_hz": 0.0}, "--robot-control-hz"),
        (LeaderConfig, {"max_speed": 0.0}, "--max-speed"),
        (LeaderConfig, {"center": (1.0,)}, "--center"),
        (FollowerConfig, {"offset": (0.1,)}, "--offset"),
        (FollowerConfig, {"offset": (0.1, 0.2, 0.3)}, "--offset"),
        (RobotSpec, {"speed": 0.0}, "--robot-speed"),
        (FollowerConfig, {"policy": "ddqn"}, "--policy"),
        (FollowerConfig, {"reach_in": 0.0}, "--reach-in"),
        (FollowerConfig, {"reach_in": 0.2, "reach_out": 0.1}, "--reach-in"),
        (FollowerConfig, {"reach_in": 0.1, "reach_out": 0.1}, "--reach-in"),
        (FollowerConfig, {"sense_timeout": 0.0}, "--sense-timeout"),
        (FollowerConfig, {"id": "f2", "follow": "f2"}, "--follow"),
        (FollowerConfig, {"control": "poll"}, "--control"),
        (LeaderConfig, {"control": "fast"}, "--control"),
    ],
)
def test_validation_errors_name_the_option(cls: type, kwargs: dict[str, Any], option: str) -> None:
    with pytest.raises(ConfigError, match=f"^{option}"):
        cls(**kwargs)


def test_validation_runs_on_the_command_line_too() -> None:
    with pytest.raises(ConfigError, match=r"^--physics-hz must be >= 240"):
        _from_argv(SimConfig, ["--physics-hz", "100"])
    with pytest.raises(ConfigError, match=r"^--dropout must be in \[0, 1\)"):
        _from_argv(TrackerConfig, ["--dropout=1"])
    with pytest.raises(ConfigError, match=r"^--offset must be dx,dy"):
        _from_argv(FollowerConfig, ["--offset=1"])


def test_values_at_validation_limits_are_accepted() -> None:
    assert SimConfig(physics_hz=240.0).physics_hz == 240.0
    assert TrackerConfig(dropout=0.0, message_dropout=0.999).message_dropout == 0.999
    assert TrackerConfig(bearing_noise=0.0, delay=0.0).delay == 0.0


def test_opt_refuses_mutable_defaults() -> None:
    with pytest.raises(TypeError, match="tuples"):
        opt([1, 2], "a list")
    with pytest.raises(TypeError, match="tuples"):
        opt({}, "a dict")


def test_configs_are_frozen() -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        FollowerConfig().speed = 1.0  # type: ignore[misc]


def test_to_dict_is_json_ready() -> None:
    cfg = next(c for c in NON_DEFAULT if isinstance(c, BusConfig))  # with tuples
    data = to_dict(cfg)
    assert data["connect"] == ["tcp/127.0.0.1:7447", "udp/127.0.0.2:7448"]
    assert from_mapping(BusConfig, json.loads(json.dumps(data))) == cfg


# --------------------------------------------------------------------------------------------
# Mappings and files
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Run:
    """A config with nested sections, like swarm up's."""

    duration: float = opt(10.0, "run time [s]")
    arena: ArenaConfig = field(default_factory=ArenaConfig)
    follower: FollowerConfig = field(default_factory=FollowerConfig)


@pytest.mark.parametrize("cfg", NON_DEFAULT, ids=lambda c: type(c).__name__)
def test_from_mapping_round_trip(cfg: Any) -> None:
    assert from_mapping(type(cfg), to_dict(cfg)) == cfg


def test_from_mapping_accepts_kebab_keys_and_strings() -> None:
    cfg = from_mapping(
        SimConfig, {"physics-hz": "300", "leader_start": "1,2", "realtime": "off", "seed": 3}
    )
    assert cfg == SimConfig(physics_hz=300.0, leader_start=(1.0, 2.0), realtime=False, seed=3)


def test_from_mapping_converts_integers_for_float_fields() -> None:
    cfg = from_mapping(LeaderConfig, {"speed": 1, "center": [0, 2]})
    assert cfg.speed == 1.0 and isinstance(cfg.speed, float)
    assert cfg.center == (0.0, 2.0) and all(isinstance(v, float) for v in cfg.center)


def test_from_mapping_unknown_key_is_an_error() -> None:
    with pytest.raises(ConfigError, match=r"myfile: unknown option 'rate' for TrackerConfig"):
        from_mapping(TrackerConfig, {"rate": 10.0}, "myfile")


@pytest.mark.parametrize(
    ("cls", "data", "key"),
    [
        (SimConfig, {"seed": 1.5}, "seed"),
        (SimConfig, {"seed": True}, "seed"),
        (SimConfig, {"realtime": 1}, "realtime"),
        (SimConfig, {"physics_hz": True}, "physics_hz"),
        (SimConfig, {"physics_hz": [300.0]}, "physics_hz"),
        (SimConfig, {"physics_hz": math.nan}, "physics_hz"),
        (SimConfig, {"robots": 5}, "robots"),
        (SimConfig, {"robots": ["a", 1]}, "robots"),
        (SimConfig, {"leader_start": [0.5, "x"]}, "leader_start"),
        (TrackerConfig, {"rate_hz": [1]}, "rate_hz"),
        (TrackerConfig, {"rate_hz": None}, "rate_hz"),
        (TrackerConfig, {"dropout": {"p": 0.1}}, "dropout"),
        (ArenaConfig, {"obstacles": None}, "obstacles"),
        (BusConfig, {"fleet": 7}, "fleet"),
    ],
)
def test_from_mapping_wrong_types_name_the_option(
    cls: type, data: dict[str, Any], key: str
) -> None:
    with pytest.raises(ConfigError, match=f"^cfg.yaml: {key}"):
        from_mapping(cls, data, "cfg.yaml")


def test_from_mapping_nested_sections() -> None:
    cfg = from_mapping(
        _Run,
        {"duration": 5, "arena": {"arena-width": 4.0}, "follower": {"id": "f3", "offset": [1, 0]}},
    )
    assert cfg == _Run(
        duration=5.0,
        arena=ArenaConfig(arena_width=4.0),
        follower=FollowerConfig(id="f3", offset=(1.0, 0.0)),
    )


def test_from_mapping_nested_errors_name_the_section() -> None:
    with pytest.raises(ConfigError, match="section 'arena' must be a mapping"):
        from_mapping(_Run, {"arena": [1, 2]})
    with pytest.raises(ConfigError, match="config: arena: unknown option 'width'"):
        from_mapping(_Run, {"arena": {"width": 1.0}})
    with pytest.raises(ConfigError, match=r"^--arena-width"):
        from_mapping(_Run, {"arena": {"arena_width": -1.0}})


def test_add_arguments_skips_nested_sections() -> None:
    ns = _parser(_Run).parse_args(["--duration", "3"])
    assert not hasattr(ns, "arena")
    assert from_args(_Run, ns) == _Run(duration=3.0)


def test_load_file_json_and_yaml(tmp_path: Path) -> None:
    data = {"sim": {"physics_hz": 300.0, "robots": ["leader", "f1"]}, "duration": 5}
    (tmp_path / "run.json").write_text(json.dumps(data))
    (tmp_path / "run.yaml").write_text(
        "sim:\n  physics_hz: 300.0\n  robots: [leader, f1]\nduration: 5\n"
    )
    (tmp_path / "run.yml").write_text("sim: {physics_hz: 300.0, robots: [leader, f1]}\nduration: 5")
    for name in ("run.json", "run.yaml", "run.yml"):
        assert load_file(tmp_path / name) == data
    assert load_file(str(tmp_path / "run.json")) == data
    sim = from_mapping(SimConfig, load_file(tmp_path / "run.yaml")["sim"])
    assert sim == SimConfig(physics_hz=300.0, robots=("leader", "f1"))


@pytest.mark.parametrize(
    ("name", "text", "error"),
    [
        ("a.json", "[1, 2]", "expected a mapping"),
        ("a.json", '"text"', "expected a mapping"),
        ("a.yaml", "- 1\n- 2\n", "expected a mapping"),
        ("a.yaml", "", "expected a mapping"),
        ("a.yaml", "just a string", "expected a mapping"),
        ("a.json", "{not json", "not valid JSON"),
        ("a.json", "", "not valid JSON"),
        ("a.yaml", "a: [1, 2\n", "not valid YAML"),
        ("a.yaml", "a: b: c", "not valid YAML"),
    ],
)
def test_load_file_errors(tmp_path: Path, name: str, text: str, error: str) -> None:
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(ConfigError, match=error) as info:
        load_file(path)
    assert str(path) in str(info.value)


def test_load_file_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        load_file(tmp_path / "nope.yaml")
    with pytest.raises(ConfigError, match="cannot read"):
        load_file(tmp_path)  # a directory


# --------------------------------------------------------------------------------------------
# Obstacles
# --------------------------------------------------------------------------------------------


def test_parse_obstacles_inline() -> None:
    assert parse_obstacles("") == []
    assert parse_obstacles("   ") == []
    assert parse_obstacles("1,2,0.1") == [(1.0, 2.0, 0.1)]
    assert parse_obstacles(" 1, 2 ,0.1 ; -0.5,3e-1,0.25; ") == [(1.0, 2.0, 0.1), (-0.5, 0.3, 0.25)]


def test_parse_obstacles_files(tmp_path: Path) -> None:
    expected = [(1.0, 2.0, 0.1), (0.5, 0.5, 0.2)]
    (tmp_path / "o.json").write_text(json.dumps({"obstacles": [[1, 2, 0.1], [0.5, 0.5, 0.2]]}))
    (tmp_path / "o.yaml").write_text("obstacles:\n  - [1, 2, 0.1]\n  - [0.5, 0.5, 0.2]\n")
    (tmp_path / "o.yml").write_text("obstacles: [[1, 2, 0.1], [0.5, 0.5, 0.2]]\n")
    for name in ("o.json", "o.yaml", "o.yml"):
        assert parse_obstacles(str(tmp_path / name)) == expected
    (tmp_path / "none.json").write_text(json.dumps({"obstacles": []}))
    assert parse_obstacles(str(tmp_path / "none.json")) == []


@pytest.mark.parametrize(
    ("spec", "error"),
    [
        ("1,2", "each obstacle is x,y,r"),
        ("1,2,3,4", "each obstacle is x,y,r"),
        ("1,2,r", "each obstacle is x,y,r"),
        ("1,2,0.1;3,4", "each obstacle is x,y,r"),
        ("1,2,0", "r > 0"),
        ("1,2,-0.1", "r > 0"),
        ("nan,2,0.1", "finite"),
        ("1,inf,0.1", "finite"),
        ("1,2,nan", "r > 0"),
    ],
)
def test_parse_obstacles_inline_errors(spec: str, error: str) -> None:
    with pytest.raises(ConfigError, match=f"^--obstacles: .*{error}"):
        parse_obstacles(spec)


@pytest.mark.parametrize(
    ("content", "error"),
    [
        ({"obstacles": {"x": 1}}, "must be a list"),
        ({"obstacles": 5}, "must be a list"),
        ({"obstacles": [[1, 2]]}, "each obstacle is x,y,r"),
        ({"obstacles": [5]}, "must be a list of \\[x, y, r\\]"),
        ({"obstacles": [[1, "a", 0.1]]}, "each obstacle is x,y,r"),
        ({"obstacles": [[1, 2, None]]}, "each obstacle is x,y,r"),
        ({"obstacles": [[1, 2, -1]]}, "r > 0"),
    ],
)
def test_parse_obstacles_file_errors(tmp_path: Path, content: Any, error: str) -> None:
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(content))
    with pytest.raises(ConfigError, match=error):
        parse_obstacles(str(path))


def test_parse_obstacles_unreadable_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        parse_obstacles(str(tmp_path / "missing.yaml"))
    path = tmp_path / "list.yaml"
    path.write_text("- [1, 2, 0.1]\n")
    with pytest.raises(ConfigError, match="expected a mapping"):
        parse_obstacles(str(path))


def test_arena_obstacles_round_trip_through_the_cli() -> None:
    arena = ArenaConfig(obstacles="1,1,0.1;2,1.5,0.2")
    back = _from_argv(ArenaConfig, to_argv(arena))
    assert parse_obstacles(back.obstacles) == [(1.0, 1.0, 0.1), (2.0, 1.5, 0.2)]


# --------------------------------------------------------------------------------------------
# Optional fields: None is "not set"
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Optional:
    """Optional fields of every kind."""

    x: float | None = opt(None, "a length [m]; not set: derived")
    n: int | None = opt(None, "a count")
    name: str | None = opt(None, "a name")
    point: tuple[float, ...] | None = opt(None, "x,y [m]")
    k: int | None = opt(3, "set by default")


def test_optional_values_parse_as_their_inner_type() -> None:
    assert parse_value(float | None, "1", "--x") == 1.0
    assert parse_value(tuple[float, ...] | None, "1, 2", "--p") == (1.0, 2.0)
    assert parse_value(str | None, " a ", "--s") == " a "
    for text in ("none", "None", "NONE", " none ", ""):
        assert parse_value(int | None, text, "--n") is None
    with pytest.raises(ConfigError, match=r"^--n: expected int"):
        parse_value(int | None, "x", "--n")
    with pytest.raises(ConfigError, match=r"^--x: value must be finite"):
        parse_value(float | None, "nan", "--x")


def test_optional_defaults_write_nothing() -> None:
    assert to_argv(_Optional()) == []
    assert _from_argv(_Optional, []) == _Optional()


def test_optional_cli_round_trip() -> None:
    cfg = _Optional(x=0.1 + 0.2, n=0, name="a", point=(1.0 / 3.0, 2.0), k=None)
    argv = to_argv(cfg)
    point = f"--point={1 / 3!r},2.0"
    assert argv == ["--x=0.30000000000000004", "--n=0", "--name=a", point, "--k=none"]
    back = _from_argv(_Optional, argv)
    assert back == cfg and type(back.x) is float and type(back.n) is int


def test_none_on_the_command_line_unsets_a_base_value() -> None:
    base = _Optional(x=1.0, point=(1.0, 2.0))
    assert _from_argv(_Optional, ["--x", "none", "--point="], base=base) == _Optional()


def test_optional_help_shows_not_set_and_the_inner_metavar() -> None:
    text = " ".join(_parser(_Optional).format_help().split())
    assert "--x FLOAT a length [m]; not set: derived (default: not set)" in text
    assert "--point FLOAT,..." in text and "set by default (default: 3)" in text


def test_null_in_a_file_is_not_set(tmp_path: Path) -> None:
    path = tmp_path / "c.yaml"
    path.write_text("x: null\nn: ~\nname: none\npoint: [1, 2]\nk: null\n")
    assert from_mapping(_Optional, load_file(path)) == _Optional(point=(1.0, 2.0), k=None)
    assert from_mapping(_Optional, json.loads('{"x": 2, "k": null}')) == _Optional(x=2.0, k=None)
    with pytest.raises(ConfigError, match="k: expected int"):
        from_mapping(_Optional, {"k": 1.5})
    with pytest.raises(ConfigError, match="x: expected float"):
        from_mapping(_Optional, {"x": True})


def test_optional_to_dict_round_trips_through_json() -> None:
    for cfg in (_Optional(), _Optional(x=1.5, point=(1.0, 2.0), k=None)):
        data = json.loads(json.dumps(to_dict(cfg)))
        assert from_mapping(_Optional, data) == cfg
    assert to_dict(_Optional())["x"] is None


def test_leader_size_and_centre_not_set_resolve_to_the_old_defaults() -> None:
    cfg = LeaderConfig()
    assert cfg.size is None and cfg.center is None
    assert cfg.resolved_size == 0.5 and cfg.resolved_center == (1.25, 1.0)
    set_ = LeaderConfig(size=0.3, center=(1.0, 0.5))
    assert set_.resolved_size == 0.3 and set_.resolved_center == (1.0, 0.5)
    assert to_argv(LeaderConfig()) == []
    assert to_argv(set_) == ["--size=0.3", "--center=1.0,0.5"]


def test_render_seed_not_set_is_the_run_seed() -> None:
    from swarm.config import RenderConfig

    assert RenderConfig().seed is None and RenderConfig().resolved_seed == 0
    assert RenderConfig().seeded(7).seed == 7
    assert RenderConfig(seed=0).seeded(7).seed == 0  # set, even to 0: left alone
