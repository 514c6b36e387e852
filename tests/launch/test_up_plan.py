"""Planning a run: the processes, their arguments, and a leader path that fits the arena."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

from swarm import formations, trajectory
from swarm.camera.model import CameraModel
from swarm.config import ArenaConfig, ConfigError, LeaderConfig, RenderConfig
from swarm.launch.local import connect_endpoint
from swarm.launch.up import (
    ARENA_MARGIN_M,
    UpConfig,
    camera_model,
    fit_leader,
    plan,
    render_config,
)


def _target_box(cfg: UpConfig) -> tuple[float, float, float, float]:
    form, _ = plan(cfg)
    leader = fit_leader(cfg, form)
    path = trajectory.make(cfg.trajectory, leader.size, (leader.center[0], leader.center[1]))
    offsets = np.array([(0.0, 0.0), *formations.nominal_offsets(form).values()])
    points = np.array([path.sample(s)[0] for s in np.linspace(0, path.length, 400)])
    targets = points[:, None, :] + offsets[None, :, :]
    return (
        float(targets[..., 0].min()),
        float(targets[..., 1].min()),
        float(targets[..., 0].max()),
        float(targets[..., 1].max()),
    )


@pytest.mark.parametrize("trajectory_name", ["circle", "square"])
@pytest.mark.parametrize(
    ("formation", "n"),
    [("triangle", 3), ("triangle", 6), ("wedge", 8), ("line", 5), ("column", 4), ("grid", 12)],
)
def test_default_path_keeps_every_target_in_the_arena(
    formation: str, n: int, trajectory_name: str
) -> None:
    cfg = UpConfig(followers=n, formation=formation, trajectory=trajectory_name)
    xmin, ymin, xmax, ymax = _target_box(cfg)
    eps = 1e-9
    assert xmin >= ARENA_MARGIN_M - eps and ymin >= ARENA_MARGIN_M - eps
    assert xmax <= cfg.arena.arena_width - ARENA_MARGIN_M + eps
    assert ymax <= cfg.arena.arena_height - ARENA_MARGIN_M + eps


def test_explicit_leader_path_is_left_alone() -> None:
    cfg = UpConfig(followers=6, leader=LeaderConfig(size=0.4, center=(1.0, 1.2)))
    form, _ = plan(cfg)
    assert fit_leader(cfg, form) == cfg.leader


def test_chained_followers_count_with_their_chain(tmp_path) -> None:
    path = tmp_path / "chain.json"
    path.write_text(
        '{"offsets": [[0, -0.3], [0, -0.3], [0, -0.3]], "follow": ["leader", "f1", "f2"]}'
    )
    cfg = UpConfig(followers=3, formation=str(path))
    form, _ = plan(cfg)
    nominal = sorted(formations.nominal_offsets(form).values(), key=lambda o: o[1])
    assert nominal[0] == pytest.approx((0.0, -0.9))  # the end of the chain, whoever holds it
    assert _target_box(cfg)[1] >= ARENA_MARGIN_M - 1e-9


def test_a_formation_too_large_for_the_arena_is_a_clear_error() -> None:
    with pytest.raises(ConfigError, match="does not fit"):
        plan(UpConfig(followers=12, formation="line", spacing=0.3))


def test_processes_and_their_arguments() -> None:
    cfg = UpConfig(followers=2, listen="tcp/0.0.0.0:7999", fleet="lab")
    form, procs = plan(cfg)
    names = [p.name for p in procs]
    assert names == [
        "router/router",
        "simulator/sim",
        "tracker/tracker",
        "leader/leader",
        "follower/f1",
        "follower/f2",
    ]
    router = procs[0].argv
    assert "--listen=tcp/0.0.0.0:7999" in router and "--mode=router" in router
    f2 = procs[-1].argv
    assert "--connect=tcp/127.0.0.1:7999" in f2 and "--fleet=lab" in f2
    assert "--id=f2" in f2
    off = dict(zip(form.ids, form.offsets, strict=True))["f2"]
    assert f"--offset={off[0]!r},{off[1]!r}" in f2
    # A follower is told only about itself and its reference: no other robot appears.
    assert not any("f1" in a for a in f2)
    sim = procs[1].argv
    assert "--robots=leader,f1,f2" in sim


def test_connect_endpoint_maps_wildcard_addresses_to_loopback() -> None:
    assert connect_endpoint("tcp/0.0.0.0:7447") == "tcp/127.0.0.1:7447"
    assert connect_endpoint("tcp/[::]:7447") == "tcp/[::1]:7447"
    assert connect_endpoint("tcp/127.0.0.1:7447") == "tcp/127.0.0.1:7447"


def test_leader_start_is_the_trajectory_start() -> None:
    cfg = UpConfig(followers=3, trajectory="square")
    form, procs = plan(cfg)
    leader = fit_leader(cfg, form)
    start = trajectory.make("square", leader.size, (leader.center[0], leader.center[1]))
    x, y = (float(v) for v in start.reference(0.0, 0.1)[0])
    assert f"--leader-start={x!r},{y!r}" in procs[1].argv


def test_a_leader_path_set_to_the_old_default_values_is_left_alone() -> None:
    # Not set (None) is fitted; a value the user set is theirs, even 0.5 m around (1.25, 1.0).
    cfg = UpConfig(followers=6, arena=ArenaConfig(arena_width=3.0))
    form, _ = plan(cfg)
    fitted = fit_leader(cfg, form)
    assert fitted.size is not None and fitted.size < 0.5 and fitted.center != (1.25, 1.0)
    explicit = dataclasses.replace(cfg, leader=LeaderConfig(size=0.5, center=(1.25, 1.0)))
    assert fit_leader(explicit, form) == explicit.leader


def test_a_csv_leader_path_keeps_its_size_and_centre_unset() -> None:
    cfg = UpConfig(followers=2, trajectory="tests/data/none.csv")
    assert fit_leader(cfg, formations.resolve("triangle", 2, 0.3, "leader")) == cfg.leader


def test_the_camera_is_centred_on_the_arena_unless_set() -> None:
    arena = ArenaConfig(arena_width=3.0, arena_height=1.5)
    assert camera_model(UpConfig()).center == (1.25, 1.0)
    assert camera_model(UpConfig(arena=arena)).center == (1.5, 0.75)
    aimed = CameraModel(center=(1.25, 1.0))
    assert camera_model(UpConfig(arena=arena, camera_model=aimed)) == aimed


def test_the_render_seed_is_the_run_seed_unless_set() -> None:
    assert render_config(UpConfig(seed=5)).seed == 5
    assert render_config(UpConfig(seed=5, render=RenderConfig(seed=0))).seed == 0
    _, procs = plan(UpConfig(followers=1, seed=5, arena=ArenaConfig(arena_width=3.0)))
    sim = procs[1].argv
    assert "--render-seed=5" in sim and "--camera-center=1.5,1.0" in sim


def test_a_run_with_a_collision_or_an_unreached_follower_is_a_failed_run() -> None:
    from swarm.launch.up import measured_interval, run_problems

    good = {"collisions": 0, "wall_contacts": 0, "reach_time_s": {"f1": 8.0}, "sim_time_s": 30.0}
    good["interval"] = measured_interval(good, 30.0)
    assert good["interval"] == {"from_s": 0.0, "to_s": 30.0, "duration_s": 30.0,
                                "ended_early": None}  # fmt: skip
    assert run_problems(good) == []
    bad = {"collisions": 1, "wall_contacts": 2, "reach_time_s": {"f1": None, "f2": 3.0, "f3": None},
           "sim_time_s": 15.2}  # fmt: skip
    bad["interval"] = measured_interval(bad, 30.0)
    assert "simulator was lost before the end" in bad["interval"]["ended_early"]
    assert run_problems(bad) == [
        "1 collision",
        "2 wall contacts",
        "never reached its target: f1, f3",
        bad["interval"]["ended_early"],
    ]
    # Stopped by the user: only what happened counts, not what there was no time for.
    bad["interval"] = measured_interval(bad, 30.0, interrupted=True)
    assert bad["interval"]["ended_early"].startswith("stopped by a signal")
    assert run_problems(bad, interrupted=True) == ["1 collision", "2 wall contacts"]


def _argv(procs: list, name: str) -> list[str]:
    return list(next(p for p in procs if p.name == name).argv)


def _value(argv: list[str], option: str) -> str:
    return next(a.split("=", 1)[1] for a in argv if a.startswith(option + "="))


def test_emulated_robots_put_the_bridge_and_the_emulator_before_the_simulator() -> None:
    cfg = UpConfig(robots="emulated", emulator_serve="127.0.0.1:50123", seed=4)
    _, procs = plan(cfg, inventory="/run/inventory.yaml")
    names = [p.name for p in procs]
    assert names[:5] == [
        "router/router",
        "sphero-emulator/emulator",
        "simulator/sim",
        "bridge/bridge",
        "tracker/tracker",
    ]
    sim = _argv(procs, "simulator/sim")
    assert _value(sim, "--hardware") == "True"
    emu = _argv(procs, "sphero-emulator/emulator")
    assert _value(emu, "--serve") == "127.0.0.1:50123"
    assert _value(emu, "--robots") == "leader,f1,f2,f3"
    bridge = _argv(procs, "bridge/bridge")
    assert _value(bridge, "--inventory") == "/run/inventory.yaml"
    assert _value(bridge, "--robots") == "leader,f1,f2,f3"
    # The plain simulator run has neither, and its simulator reads cmd/* itself.
    _, plain = plan(UpConfig())
    assert [p.name for p in plain if p.name.startswith(("bridge", "sphero"))] == []
    assert not any(a.startswith("--hardware") for a in _argv(plain, "simulator/sim"))


def test_real_robots_have_no_simulator_and_a_camera_tracker() -> None:
    cfg = UpConfig(
        robots="lab.yaml",
        camera="0",
        tracker=dataclasses.replace(UpConfig().tracker, calibration="cal.json"),
    )
    _, procs = plan(cfg)
    names = [p.name for p in procs]
    assert "simulator/sim" not in names and "sphero-emulator/emulator" not in names
    assert _value(_argv(procs, "bridge/bridge"), "--inventory") == "lab.yaml"
    tracker = _argv(procs, "tracker/tracker")
    assert _value(tracker, "--camera") == "0"
    assert _value(tracker, "--calibration") == "cal.json"
    assert _value(tracker, "--robots") == "leader,f1,f2,f3"


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"robots": "drones"}, "--robots must be sim, emulated or an inventory file"),
        ({"robots": "lab.yaml"}, "--camera truth needs a simulator"),
        ({"robots": "lab.yaml", "camera": "0"}, "--tracker-calibration must name"),
        ({"robots": "emulated", "camera": "0"}, "--camera must be truth or synthetic"),
        ({"robots": "emulated", "emulator_serve": "nowhere"}, "--emulator-serve must be"),
    ],
)
def test_bad_robot_options_are_one_line_naming_the_option(kwargs: dict, needle: str) -> None:
    with pytest.raises(ConfigError, match=needle):
        UpConfig(**kwargs)


def test_record_and_view_run_in_the_router_by_default(tmp_path: Any) -> None:
    _, plain = plan(UpConfig(followers=1))
    assert not any(p.name.startswith("recorder/") for p in plain)
    assert not any(a.startswith("--record-") for a in plain[0].argv)
    out = tmp_path / "run.mcap"
    _, procs = plan(UpConfig(followers=1, record=str(out), view="127.0.0.1:9999"))
    assert not any(p.name.startswith("recorder/") for p in procs)
    argv = procs[0].argv
    assert procs[0].name == "router/router" and argv[1:3] == ("-m", "agents.router")
    assert f"--record-out={out.resolve()}" in argv and "--record-view=127.0.0.1:9999" in argv
    assert any(a.startswith("--record-formation=") for a in argv)  # drawn with its targets
    _, viewed = plan(UpConfig(followers=1, view="8765"))
    assert "--record-view=8765" in viewed[0].argv
    assert not any(a.startswith("--record-out=") for a in viewed[0].argv)


def test_record_in_process_adds_a_recorder_after_the_router(tmp_path: Any) -> None:
    out = tmp_path / "run.mcap"
    cfg = UpConfig(followers=1, record=str(out), view="127.0.0.1:9999", record_in="process")
    _, procs = plan(cfg)
    assert [p.name for p in procs[:2]] == ["router/router", "recorder/recorder"]
    assert not any(a.startswith("--record-") for a in procs[0].argv)
    argv = procs[1].argv
    assert argv[1:3] == ("-m", "agents.recorder")
    assert f"--out={out.resolve()}" in argv and "--view=127.0.0.1:9999" in argv
    _, viewed = plan(UpConfig(followers=1, view="8765", record_in="process"))
    assert "--out=" in viewed[1].argv and "--view=8765" in viewed[1].argv


def test_record_in_must_be_router_or_process() -> None:
    with pytest.raises(ConfigError, match="--record-in must be one of router, process"):
        UpConfig(record_in="thread")


def test_the_recording_process_is_the_one_that_writes_the_file() -> None:
    from swarm.launch.up import recording_process

    assert recording_process(UpConfig()) == ""
    assert recording_process(UpConfig(view="8765")) == ""  # nothing to write
    assert recording_process(UpConfig(record="r.mcap")) == "router/router"
    assert recording_process(UpConfig(record="r.mcap", record_in="process")) == "recorder/recorder"


def test_a_restarted_recording_process_writes_its_next_part() -> None:
    from swarm.launch.up import restart_options

    parts: dict[str, int] = {}
    cfg = UpConfig(record="r.mcap")
    assert restart_options(cfg, "follower/f1", parts) == ()
    assert restart_options(cfg, "router/router", parts) == ("--record-part=1",)
    assert restart_options(cfg, "router/router", parts) == ("--record-part=2",)
    own = UpConfig(record="r.mcap", record_in="process")
    assert restart_options(own, "router/router", {}) == ()
    assert restart_options(own, "recorder/recorder", {}) == ("--part=1",)
    assert restart_options(UpConfig(view="8765"), "router/router", {}) == ()  # no file


def _slots(procs: list[Any]) -> dict[str, tuple[float, float]]:
    from swarm.config import FollowerConfig

    out = {}
    default = ",".join(map(str, FollowerConfig().offset))  # an option left at its default
    for p in procs:
        if p.name.startswith("follower/"):
            given = [a.split("=", 1)[1] for a in p.argv if a.startswith("--offset=")]
            x, y = (given[0] if given else default).split(",")
            out[p.name.split("/")[1]] = (float(x), float(y))
    return out


def test_the_slots_go_to_the_followers_by_their_simulated_starts() -> None:
    from swarm.sim.spawn import simulator_spawn

    cfg = UpConfig(followers=12, formation="grid", spacing=0.15, seed=4)
    listed_form, listed = plan(dataclasses.replace(cfg, slots="listed"))
    form, procs = plan(cfg)
    sim = _argv(procs, "simulator/sim")
    starts = simulator_spawn(
        dataclasses.replace(
            cfg.sim,
            robots=tuple(_value(sim, "--robots").split(",")),
            leader="leader",
            leader_start=tuple(float(v) for v in _value(sim, "--leader-start").split(",")),
            seed=cfg.seed,
        ),
        cfg.arena,
        cfg.robot,
    )
    lead = starts["leader"]

    def cost(slots: dict[str, tuple[float, float]]) -> float:
        return sum(
            (starts[f][0] - lead[0] - dx) ** 2 + (starts[f][1] - lead[1] - dy) ** 2
            for f, (dx, dy) in slots.items()
        )

    assigned, as_listed = _slots(procs), _slots(listed)
    assert sorted(assigned.values()) == sorted(as_listed.values())  # the same slots
    assert assigned != as_listed  # given to other followers
    assert cost(assigned) < cost(as_listed)
    assert form == formations.assign_slots(listed_form, starts, lead)  # from the same starts
    assert as_listed == dict(zip(listed_form.ids, listed_form.offsets, strict=True))
    assert assigned == dict(zip(form.ids, form.offsets, strict=True))  # the report's formation


def test_a_recording_of_assigned_slots_draws_them(tmp_path: Any) -> None:
    from swarm.config import RecordConfig
    from swarm.runtime.record import recorded_formation

    cfg = UpConfig(followers=6, formation="grid", seed=2, record=str(tmp_path / "r.mcap"))
    form, procs = plan(cfg)
    ids = _value(procs[0].argv, "--record-slot-ids").split(",")
    assert tuple(ids) == form.ids
    rec = RecordConfig(formation="grid", followers=6, slot_ids=tuple(ids))
    assert recorded_formation(rec) == form


def test_real_robots_and_listed_slots_keep_the_formation_s_order() -> None:
    real = UpConfig(
        robots="lab.yaml",
        camera="0",
        followers=5,
        formation="grid",
        tracker=dataclasses.replace(UpConfig().tracker, calibration="cal.json"),
    )
    form, _ = plan(real)
    assert form.ids == formations.default_ids(5)
    form, _ = plan(UpConfig(followers=5, formation="grid", slots="listed"))
    assert form.ids == formations.default_ids(5)
    with pytest.raises(ConfigError, match=r"^--slots must be one of assigned, listed"):
        UpConfig(slots="random")
