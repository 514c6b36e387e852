"""Tests of the PyBullet world (real PyBullet, DIRECT mode)."""

from __future__ import annotations

import dataclasses
import math
import threading
import time

import numpy as np
import pytest

from agents import simulator
from swarm.bridge.config import BridgeConfig
from swarm.bus import Bus
from swarm.config import MAX_COMMAND_SPEED_M_S, ArenaConfig, BusConfig, ConfigError, SimConfig
from swarm.messages import Cmd, Status
from swarm.robot import RobotSpec
from swarm.runtime.loop import RateLoop
from swarm.sim.dynamics import velocity_loop_step
from swarm.sim.spawn import spawn_positions
from swarm.sim.world import RobotState, World

ARENA = ArenaConfig()
SIM = SimConfig()
ROBOT = RobotSpec()
R = ROBOT.radius


def _drive(world: World, commands: dict[str, tuple[float, float]], seconds: float) -> None:
    """Re-send ``commands`` at 50 Hz (well within the timeout) for ``seconds`` of sim time."""
    end = world.time + seconds - 1e-9
    while world.time < end:
        for robot, (vx, vy) in commands.items():
            world.set_command(robot, vx, vy, world.time)
        world.step(5)


def test_commanded_robot_reaches_velocity_and_moves_the_right_distance() -> None:
    with World(ARENA, SIM, {"a": (0.5, 1.0)}) as world:
        _drive(world, {"a": (0.3, 0.1)}, 2.0)
        s = world.states()["a"]
        n = round(2.0 / world.dt)
    assert (s.vx, s.vy) == pytest.approx((0.3, 0.1), abs=1e-4)
    # The same loop, integrated without physics: the world must match it.
    v = np.zeros(2)
    p = np.array([0.5, 1.0])
    for _ in range(n):
        v = velocity_loop_step(
            v, np.array([0.3, 0.1]), 1 / SIM.physics_hz, ROBOT.velocity_tau, ROBOT.accel_limit
        )
        p = p + v / SIM.physics_hz
    assert (s.x, s.y) == pytest.approx(tuple(p), abs=1e-3)
    assert s.x - 0.5 == pytest.approx(
        0.3 * (2.0 - ROBOT.velocity_tau), abs=0.02
    )  # lag of about tau


def test_speed_is_clipped_to_max_speed() -> None:
    with World(ARENA, SIM, {"a": (0.3, 0.3)}) as world:
        _drive(world, {"a": (3.0, 4.0)}, 2.0)
        s = world.states()["a"]
    assert math.hypot(s.vx, s.vy) == pytest.approx(SIM.max_speed, abs=1e-3)
    assert math.atan2(s.vy, s.vx) == pytest.approx(math.atan2(4.0, 3.0), abs=1e-3)


def test_the_robots_maximum_speed_is_one_value_for_simulator_and_bridge() -> None:
    assert SimConfig().max_speed == BridgeConfig().max_speed == MAX_COMMAND_SPEED_M_S == 0.5
    # Above what the controllers command: the leader's PID limit, a follower's action speed.
    assert MAX_COMMAND_SPEED_M_S > 0.3 and RobotSpec().speed < MAX_COMMAND_SPEED_M_S


def test_a_5_m_s_command_runs_at_max_speed_in_its_direction_and_is_counted() -> None:
    with World(ARENA, SIM, {"a": (0.5, 1.0), "b": (1.5, 1.0)}) as world:
        assert world.set_command("a", 3.0, -4.0, world.time)
        vx, vy = world.commanded_velocity("a")
        assert math.hypot(vx, vy) == pytest.approx(SIM.max_speed, rel=1e-12)
        assert (vx, vy) == pytest.approx((0.6 * SIM.max_speed, -0.8 * SIM.max_speed), rel=1e-12)
        assert world.cmd_clamped == {"a": 1, "b": 0} and world.cmd_refused == {"a": 0, "b": 0}
        world.set_command("a", SIM.max_speed, 0.0, world.time)  # at the bound: not clamped
        world.set_command("b", 0.0, 0.3, world.time)
        assert world.commanded_velocity("a") == (SIM.max_speed, 0.0)
        assert world.cmd_clamped == {"a": 1, "b": 0}
        # Components so large that their norm overflows still keep their direction.
        world.set_command("b", -1.7e308, 1.7e308, world.time)
        vx, vy = world.commanded_velocity("b")
        h = SIM.max_speed / math.sqrt(2.0)
        assert (vx, vy) == pytest.approx((-h, h), rel=1e-12)
        assert world.cmd_clamped == {"a": 1, "b": 1}
        _drive(world, {"a": (0.0, 5.0)}, 1.5)
        s = world.states()["a"]
        assert world.cmd_clamped["a"] == 1 + round(1.5 / (5 * world.dt))
    assert (s.vx, s.vy) == pytest.approx((0.0, SIM.max_speed), abs=1e-4)


def test_a_non_finite_command_is_refused_counted_and_does_not_reset_the_timeout() -> None:
    with World(ARENA, SIM, {"a": (0.5, 1.0), "b": (1.5, 1.0)}) as world:
        assert world.set_command("a", 0.3, 0.0, world.time)
        steps = round(SIM.cmd_timeout / world.dt)
        world.step(steps - 5)
        for vx, vy in ((math.nan, 0.0), (0.0, math.inf), (-math.inf, math.nan)):
            assert not world.set_command("a", vx, vy, world.time)
        assert not world.set_command("b", math.nan, math.nan, world.time)
        assert world.cmd_refused == {"a": 3, "b": 1} and world.cmd_clamped == {"a": 0, "b": 0}
        assert world.commanded_velocity("a") == (0.3, 0.0)  # the previous command holds
        assert world.commanded_velocity("b") == (0.0, 0.0)  # never commanded: still zero
        world.step(10)  # past the timeout of the last valid command, not of the refused ones
        assert world.stopped_by_timeout("a") and world.cmd_timeouts == 1
        assert world.commanded_velocity("a") == (0.0, 0.0)
        assert not world.stopped_by_timeout("b")
        s = world.states()
    assert all(math.isfinite(v) for st in s.values() for v in (st.x, st.y, st.vx, st.vy))


def test_clamped_and_refused_commands_are_in_the_simulators_counters() -> None:
    with World(ARENA, SIM, {"a": (0.5, 1.0), "b": (1.5, 1.0)}) as world:
        world.set_command("a", 5.0, 0.0, world.time)
        world.set_command("b", 0.0, -5.0, world.time)
        world.set_command("b", math.inf, 0.0, world.time)
        counters = simulator._counters(world, RateLoop(1.0, threading.Event()), 0, None)
    assert counters["cmd_clamped"] == 2 and counters["cmd_refused"] == 1


@pytest.mark.timeout(60)
@pytest.mark.parametrize("hardware", [False, True])
def test_a_clamped_command_reaches_the_simulators_status(
    client_cfg: BusConfig, hardware: bool
) -> None:
    """The real simulator loop on a real bus: cmd/* (hw/cmd/* with --hardware) is bounded."""
    sim = SimConfig(robots=("leader", "f1"), truth_hz=50.0, hardware=hardware)
    stop = threading.Event()
    run = threading.Thread(
        target=simulator.main,
        args=(client_cfg,),
        kwargs={"arena": ARENA, "robot": ROBOT, "sim": sim, "stop": stop},
    )
    with Bus(client_cfg, "test", "probe") as bus:
        status = bus.latest(bus.keys.status("simulator", "sim"), Status)
        key = bus.keys.hw_cmd("f1") if hardware else bus.keys.cmd("f1")
        cmd = bus.publisher(key, Cmd)
        run.start()
        try:
            end = time.monotonic() + 20.0
            seen: Status | None = None
            while time.monotonic() < end:
                cmd.send(robot="f1", vx=5.0, vy=0.0, source_stamp=None)
                m = status.poll()
                if m is not None and m.counters.get("cmd_clamped", 0.0) >= 1.0:
                    seen = m
                    break
                time.sleep(0.05)
        finally:
            stop.set()
            run.join(timeout=10.0)
    assert not run.is_alive()
    assert seen is not None, "no status counted a clamped command"
    assert seen.counters["cmd_refused"] == 0.0  # the decoder lets no non-finite value through


def test_zero_command_does_not_drift_over_10_s() -> None:
    spawn = {"a": (0.5, 0.5), "b": (2.0, 1.5), "c": (1.25, 1.0), "d": (0.3, 1.7)}
    with World(ARENA, SIM, spawn) as world:
        before = world.positions()
        _drive(world, dict.fromkeys(spawn, (0.0, 0.0)), 5.0)
        world.step(round(5.0 / world.dt))  # and 5 s with no command at all
        after = world.positions()
        states = world.states()
        z = [world._live().getBasePositionAndOrientation(b)[0][2] for b in world._bodies]
    assert np.max(np.abs(after - before)) < 1e-6
    assert all(abs(s.vx) < 1e-9 and abs(s.vy) < 1e-9 for s in states.values())
    assert z == pytest.approx([R] * 4, abs=1e-4)  # on the ground
    assert world.collisions == 0 and world.wall_contacts == 0


def test_command_timeout_stops_the_robot() -> None:
    with World(ARENA, SIM, {"a": (0.5, 1.0), "b": (1.5, 1.0)}) as world:
        assert not world.stopped_by_timeout("a")  # never commanded: zero command, no timeout
        for _ in range(20):  # 1 s of commands at 20 Hz: up to speed
            world.set_command("a", 0.3, 0.0, world.time)
            world.step(round(0.05 / world.dt))
        assert world.states()["a"].vx == pytest.approx(0.3, abs=0.02)
        world.set_command("a", 0.3, 0.0, world.time)  # the last command
        world.step(round(SIM.cmd_timeout / world.dt) - 1)
        assert not world.stopped_by_timeout("a")
        assert world.cmd_timeouts == 0
        assert world.states()["a"].vx == pytest.approx(0.3, abs=0.02)
        world.step(round((5 * ROBOT.velocity_tau) / world.dt) + 1)
        s = world.states()["a"]
        assert world.stopped_by_timeout("a")
        assert world.cmd_timeouts == 1  # one trip of the watchdog, counted once
        assert world.commanded_velocity("a") == (0.0, 0.0)
        # The loop decays exponentially after its accel-limited part: < 1 cm/s after 5 tau.
        assert math.hypot(s.vx, s.vy) < 0.01
        world.step(250)
        assert (
            world.states()["a"].x - s.x < s.vx * ROBOT.velocity_tau + 1e-6
        )  # what is left to coast
        assert math.hypot(world.states()["a"].vx, world.states()["a"].vy) < 1e-4
        assert not world.stopped_by_timeout("b")
        assert world.cmd_timeouts == 1


def test_a_stale_command_is_ignored() -> None:
    with World(ARENA, SIM, {"a": (0.5, 1.0)}) as world:
        world.step(250)
        world.set_command("a", 0.3, 0.0, t=world.time - 2 * SIM.cmd_timeout)
        world.step(50)
        assert world.stopped_by_timeout("a")
        assert world.states()["a"].x == 0.5


def test_head_on_robots_collide_once_and_do_not_pass() -> None:
    with World(ARENA, SIM, {"a": (0.8, 1.0), "b": (1.6, 1.0)}) as world:
        min_gap = math.inf
        end = 6.0
        while world.time < end:
            world.set_command("a", 0.3, 0.0, world.time)
            world.set_command("b", -0.3, 0.0, world.time)
            world.step()
            p = world.positions()
            assert p[0, 0] < p[1, 0]
            min_gap = min(min_gap, float(np.linalg.norm(p[1] - p[0])) - 2 * R)
        s = world.states()
        assert world.collisions == 1
        assert world.wall_contacts == 0
        ((t, a, b),) = world.collision_log
    assert (a, b) == ("a", "b")
    assert t == pytest.approx((0.8 - 2 * R) / 0.6 + ROBOT.velocity_tau, abs=0.1)
    # Bullet makes sphere-sphere contacts only once they overlap, so the first contact step
    # may overlap by up to one step of closing travel (0.6 m/s * 4 ms); it is resolved at once.
    assert min_gap > -(0.6 / SIM.physics_hz + 5e-4)
    assert abs(s["a"].vx) < 1e-3 and abs(s["b"].vx) < 1e-3  # pressed together, at rest


def test_wall_keeps_the_robot_inside() -> None:
    with World(ARENA, SIM, {"a": (2.2, 1.0), "b": (0.3, 0.3)}) as world:
        max_x, min_xy = 0.0, math.inf
        for _ in range(100):
            _drive(world, {"a": (1.0, 0.0), "b": (-0.7, -0.7)}, 0.05)
            p = world.positions()
            max_x = max(max_x, float(p[0, 0]))
            min_xy = min(min_xy, float(p[1].min()))
        s = world.states()
        assert world.wall_contacts == 3  # a: east; b: west and south (the corner)
        assert world.collisions == 0
        names = sorted(b for _, _, b in world.collision_log)
    assert names == ["wall:east", "wall:south", "wall:west"]
    assert max_x <= ARENA.arena_width - R + 1e-3
    assert min_xy >= R - 1e-3
    assert s["a"].x == pytest.approx(ARENA.arena_width - R, abs=1e-3)
    assert abs(s["a"].vx) < 1e-3  # the wall took the normal velocity


def test_obstacle_collision_is_counted_and_blocks() -> None:
    arena = dataclasses.replace(ARENA, obstacles="1.25,1.0,0.1")
    with World(arena, SIM, {"a": (0.6, 1.02)}) as world:
        min_clear = math.inf
        for _ in range(60):
            _drive(world, {"a": (0.3, 0.0)}, 0.05)
            x, y = world.positions()[0]
            min_clear = min(min_clear, math.hypot(x - 1.25, y - 1.0) - 0.1 - R)
        assert world.collisions == 1
        assert world.wall_contacts == 0
        ((_, a, b),) = world.collision_log
    assert (a, b) == ("a", "obstacle:0")
    assert min_clear > -1e-3


def test_states_keys_and_types() -> None:
    spawn = {"leader": (1.25, 1.0), "f2": (0.5, 0.5), "f1": (2.0, 1.5)}
    with World(ARENA, SIM, spawn) as world:
        world.step()
        states = world.states()
        assert world.robots == ("leader", "f2", "f1")
        assert world.positions().shape == (3, 2)
    assert list(states) == ["leader", "f2", "f1"]
    for name, s in states.items():
        assert isinstance(s, RobotState)
        assert all(isinstance(v, float) for v in (s.x, s.y, s.vx, s.vy))
        assert (s.x, s.y) == pytest.approx(spawn[name], abs=1e-9)
    with pytest.raises(dataclasses.FrozenInstanceError):
        states["leader"].x = 0.0  # type: ignore[misc]


def test_unknown_robot_and_bad_commands() -> None:
    with World(ARENA, SIM, {"a": (0.5, 1.0)}) as world:
        with pytest.raises(KeyError):
            world.set_command("nobody", 0.1, 0.0, 0.0)
        with pytest.raises(KeyError):
            world.stopped_by_timeout("nobody")
        with pytest.raises(ValueError):
            world.set_command("a", 0.1, 0.0, math.nan)  # the caller's clock, not a sender's
        assert not world.set_command("a", math.nan, 0.0, 0.0)  # refused, counted, no raise
        assert world.cmd_refused == {"a": 1}


def test_spawn_outside_the_arena_raises() -> None:
    with pytest.raises(ConfigError):
        World(ARENA, SIM, {"a": (0.01, 1.0)})
    with pytest.raises(ConfigError):
        World(ARENA, SIM, {})


def test_time_advances_by_physics_steps() -> None:
    sim = dataclasses.replace(SIM, physics_hz=500.0)
    with World(ARENA, sim, {"a": (0.5, 1.0)}) as world:
        assert world.time == 0.0
        world.step(250)
        assert world.time == pytest.approx(0.5)
        world.step()
        assert world.time == pytest.approx(0.502)


def test_close_is_clean_and_two_worlds_coexist() -> None:
    one = World(ARENA, SIM, {"a": (0.5, 1.0)})
    two = World(ARENA, SIM, {"a": (0.5, 1.0)})
    try:
        _drive(one, {"a": (0.3, 0.0)}, 1.0)
        two.step(250)
        assert one.states()["a"].x > 0.7
        assert two.states()["a"].x == 0.5
    finally:
        one.close()
    one.close()  # idempotent
    with pytest.raises(RuntimeError):
        one.step()
    two.step()  # unaffected by the other's close
    assert two.states()["a"].x == 0.5
    two.close()
    with World(ARENA, SIM, {"a": (0.5, 1.0)}) as three:
        three.step()
    with pytest.raises(RuntimeError):
        three.states()


@pytest.mark.parametrize("n_followers", [3, 50])
def test_throughput(n_followers: int) -> None:
    """Physics steps per second of wall time (printed; not asserted: machines differ)."""
    robots = ["leader", *(f"f{i}" for i in range(1, n_followers + 1))]
    spawn = spawn_positions(robots, "leader", ARENA, None, seed=0)
    rng = np.random.default_rng(0)
    with World(ARENA, SIM, spawn) as world:
        steps = 1000
        t0 = time.perf_counter()
        for k in range(steps // 5):
            if k % 10 == 0:  # a new random command every 0.2 s
                cmds = rng.uniform(-0.3, 0.3, size=(len(robots), 2))
            for name, (vx, vy) in zip(robots, cmds, strict=True):
                world.set_command(name, float(vx), float(vy), world.time)
            world.step(5)
        rate = steps / (time.perf_counter() - t0)
    print(
        f"\n{len(robots)} robots: {rate:.0f} physics steps/s "
        f"({rate / SIM.physics_hz:.1f}x real time at {SIM.physics_hz:.0f} Hz), "
        f"{world.collisions} collisions, {world.wall_contacts} wall contacts"
    )
