"""Typed, frozen configuration for every process role.

Each role has one frozen dataclass. Every field carries its help text (with units and frame) in
``metadata["help"]``; :func:`add_arguments` turns a dataclass into ``--kebab-case`` options and
:func:`from_args` builds it back, so the same class is filled from the command line, from a JSON or
YAML file (:func:`load_file`), or from Python. :func:`to_argv` renders a config as the arguments
that reproduce it, which is how ``swarm up`` launches each process.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import re
import types
import typing
from collections.abc import Collection, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import yaml

from swarm.messages import ID_PATTERN

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration value is invalid; the message names the option."""


def opt(default: Any, help: str) -> Any:
    """A dataclass field with a default and its help text (state units and frame)."""
    if isinstance(default, list | dict):
        raise TypeError("use tuples for sequence defaults: configs are frozen")
    return field(default=default, metadata={"help": help})


# --------------------------------------------------------------------------------------------
# Role configurations
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BusConfig:
    """How a process joins the Zenoh network."""

    mode: str = opt("client", "Zenoh mode of this process: client, peer or router")
    connect: tuple[str, ...] = opt((), "Zenoh endpoints to connect to, e.g. tcp/127.0.0.1:7447")
    listen: tuple[str, ...] = opt((), "Zenoh endpoints to listen on, e.g. tcp/0.0.0.0:7447")
    zenoh_config: str = opt("", "path of a Zenoh JSON5 config file applied before the options")
    multicast: bool = opt(False, "enable multicast scouting (off: connect to explicit endpoints)")
    fleet: str = opt("default", "fleet name: all keys live under swarm/<fleet>/")
    max_clock_skew: float = opt(
        0.5,
        "a message sent, or a measurement stamped, more than this ahead of this process's clock "
        "is dropped and counted [s] (hosts must agree on time to this, e.g. by NTP)",
    )
    max_message_age: float = opt(
        10.0, "a message sent more than this before it arrives is dropped and counted [s]"
    )
    max_message_size: int = opt(
        17 << 20,
        "Zenoh drops a message larger than this on receipt, before reassembling it, so an "
        "oversized payload costs no memory [bytes] (the largest valid message, a camera frame, "
        "is 16 MiB)",
    )
    shared_memory: bool = opt(
        False,
        "Zenoh's shared-memory transport between processes of one host (off by default: a "
        "receiver keeps each sending process's 16 MiB pool mapped for its whole life, "
        "eclipse-zenoh/zenoh#2787, so restarted or hostile senders grow every receiver)",
    )
    secure: str = opt(
        "",
        "secure profile directory (swarm secure init): mutual TLS with this process's "
        "certificate, tls/ endpoints only, the router enforcing each identity's access control",
    )

    def __post_init__(self) -> None:
        if not 1 << 16 <= self.max_message_size <= 1 << 30:
            raise ConfigError(
                f"--max-message-size must be in 65536..{1 << 30} bytes, got {self.max_message_size}"
            )
        _positive(self.max_clock_skew, "--max-clock-skew")
        _positive(self.max_message_age, "--max-message-age")
        if self.mode not in ("client", "peer", "router"):
            raise ConfigError(f"--mode must be client, peer or router, got {self.mode!r}")
        if not self.fleet or "/" in self.fleet or "*" in self.fleet:
            raise ConfigError(
                f"--fleet must be a non-empty name without '/' or '*': {self.fleet!r}"
            )
        if self.secure:
            self._check_secure()

    def _check_secure(self) -> None:
        if self.zenoh_config:
            raise ConfigError("--zenoh-config cannot be combined with --secure (the profile's)")
        if self.mode == "peer":
            raise ConfigError(
                "--mode peer cannot be used with --secure: clients reach each other only "
                "through the router, which enforces the access control"
            )
        if self.multicast:
            raise ConfigError("--multicast cannot be used with --secure: connect to the router")
        for name, endpoints in (("--connect", self.connect), ("--listen", self.listen)):
            for e in endpoints:
                if not e.startswith("tls/"):
                    raise ConfigError(f"{name} must be a tls/ endpoint with --secure, got {e!r}")


@dataclass(frozen=True)
class ArenaConfig:
    """The world shared by the simulator and the tracker."""

    arena_width: float = opt(2.5, "arena size along x [m]; the arena spans [0, width]")
    arena_height: float = opt(2.0, "arena size along y [m]; the arena spans [0, height]")
    obstacles: str = opt(
        "", "static cylinders 'x,y,r;x,y,r' [m, world frame] or a JSON/YAML file path"
    )

    def __post_init__(self) -> None:
        _positive(self.arena_width, "--arena-width")
        _positive(self.arena_height, "--arena-height")


MAX_COMMAND_SPEED_M_S = 0.5
"""A robot's maximum commanded speed [m/s]: the default of the simulator's and the bridge's
``--max-speed``, above the leader's PID limit (``LeaderConfig.max_speed``, 0.3) and a follower's
action speed (``RobotSpec.speed``, 0.12)."""


@dataclass(frozen=True)
class SimConfig:
    """The PyBullet simulator process."""

    robots: tuple[str, ...] = opt(("leader", "f1", "f2", "f3"), "ids of the simulated robots")
    leader: str = opt("leader", "id of the leader (placed on the trajectory's start)")
    leader_start: tuple[float, ...] = opt((), "leader start x,y [m]; empty: arena centre")
    seed: int = opt(0, "seed of the followers' random start positions")
    physics_hz: float = opt(250.0, "physics rate [Hz] (>= 240)")
    truth_hz: float = opt(50.0, "ground-truth publish rate [Hz]")
    max_speed: float = opt(
        MAX_COMMAND_SPEED_M_S,
        "the robot's maximum commanded speed: a faster command is scaled down to it, keeping "
        "its direction, and counted (cmd_clamped) [m/s]",
    )
    cmd_timeout: float = opt(
        0.1, "a robot with no valid command for this long brakes to a stop [s] (2 control periods)"
    )
    realtime: bool = opt(True, "pace the physics to wall-clock time")
    camera: str = opt("", "id of the overhead camera to render on camera/<cam>; empty: none")
    camera_fps: float = opt(30.0, "frame rate of the rendered camera [Hz]")
    camera_encoding: str = opt("raw", "frame encoding on the bus: raw, jpeg or png")
    jpeg_quality: int = opt(90, "JPEG quality of camera frames [1..100]")
    hardware: bool = opt(
        False,
        "drive the robots from hw/cmd/* and hw/led/* (what emulated Spheros execute: swarm up "
        "--robots emulated) instead of cmd/* and led/*",
    )

    def __post_init__(self) -> None:
        if not self.robots:
            raise ConfigError("--robots must name at least one robot")
        if len(set(self.robots)) != len(self.robots):
            raise ConfigError(f"--robots has duplicate ids: {','.join(self.robots)}")
        if not (math.isfinite(self.physics_hz) and self.physics_hz >= 240):
            raise ConfigError(f"--physics-hz must be >= 240, got {self.physics_hz}")
        _positive(self.truth_hz, "--truth-hz")
        _positive(self.max_speed, "--max-speed")
        _positive(self.cmd_timeout, "--cmd-timeout")
        if self.leader_start and len(self.leader_start) != 2:
            raise ConfigError("--leader-start must be x,y")
        _positive(self.camera_fps, "--camera-fps")
        if self.camera_encoding not in ("raw", "jpeg", "png"):
            raise ConfigError(
                f"--camera-encoding must be raw, jpeg or png: {self.camera_encoding!r}"
            )
        if not 1 <= self.jpeg_quality <= 100:
            raise ConfigError(f"--jpeg-quality must be in 1..100, got {self.jpeg_quality}")
        if self.camera and not ID_PATTERN.match(self.camera):
            raise ConfigError(f"--camera must match {ID_PATTERN.pattern}: {self.camera!r}")


CAMERA_HELP = (
    "input: truth (simulator ground truth), synthetic (the simulator's rendered camera on "
    "camera/<cam>), a video FILE (LEDs cannot be switched: tracks are bound to --robots in "
    "order of appearance), or a camera DEVICE index such as 0"
)


def parse_view(view: str) -> tuple[str, int]:
    """``[HOST:]PORT`` of a live view: (host, default 127.0.0.1; port, 0 for any free one).
    ConfigError naming ``--view`` otherwise."""
    host, _, port = view.rpartition(":")
    if not (port.isdigit() and int(port) <= 65535):
        raise ConfigError(f"--view must be [HOST:]PORT with a port in 0..65535, got {view!r}")
    return host or "127.0.0.1", int(port)


RECORD_PRIORITIES = ("idle", "low", "normal")
"""The recorder's ``--priority`` choices (see :func:`swarm.runtime.record.lower_priority`)."""


@dataclass(frozen=True)
class RecordConfig:
    """The recorder (``swarm record``, ``swarm up --record``): the fleet's messages into MCAP."""

    out: str = opt("run.mcap", "MCAP file to write; empty: none (with --view)")
    view: str = opt(
        "",
        "also serve the channels live to Foxglove (its WebSocket protocol) on [HOST:]PORT, "
        "host 127.0.0.1 unless given; empty: none",
    )
    duration: float = opt(0.0, "seconds to record; 0: until stopped (Ctrl-C, SIGTERM)")
    scene_hz: float = opt(10.0, "scene updates (robots as spheres) per second [Hz]")
    leader: str = opt("leader", "the robot drawn in the leader's colour")
    formation: str = opt(
        "",
        "the run's formation, to draw each follower's target and link and plot its error: "
        "triangle, line, column, wedge, grid or a JSON/YAML file; empty: none",
    )
    followers: int = opt(0, "followers of a built-in --formation")
    spacing: float = opt(0.3, "spacing of a built-in --formation [m]")
    slot_ids: tuple[str, ...] = opt(
        (),
        "the followers in the order of the formation's slots, as swarm up --slots assigned gave "
        "them, comma-separated; empty: the formation's own order",
    )
    calibration: str = opt(
        "",
        "the camera's calibration file (the tracker's --tracker-calibration), to draw each "
        "tracked robot and its id on the camera images; empty: none",
    )
    priority: str = opt(
        "idle",
        "CPU priority of the recorder (its process, or its thread in the router): idle (Linux "
        "SCHED_IDLE: it runs only on CPU that the robots' processes leave free, and queues "
        "meanwhile), low (nice +10) or normal",
    )
    part: int = opt(
        0,
        "the recording's part: 0 writes --out as named; a recorder restarted after a crash "
        "writes part N into <stem>.N.mcap beside it, the earlier parts intact",
    )

    def __post_init__(self) -> None:
        if self.part < 0:
            raise ConfigError(f"--part must be >= 0, got {self.part}")
        if self.priority not in RECORD_PRIORITIES:
            raise ConfigError(
                f"--priority must be one of {', '.join(RECORD_PRIORITIES)}, got {self.priority!r}"
            )
        if self.followers < 0:
            raise ConfigError(f"--followers must be >= 0, got {self.followers}")
        _positive(self.spacing, "--spacing")
        if not self.out and not self.view:
            raise ConfigError("--out must name the MCAP file to write (or --view a port)")
        if self.view:
            parse_view(self.view)
        if not (math.isfinite(self.duration) and self.duration >= 0):
            raise ConfigError(f"--duration must be a number of seconds >= 0, got {self.duration}")
        _positive(self.scene_hz, "--scene-hz")


@dataclass(frozen=True)
class ViewConfig(RecordConfig):
    """``swarm view``: a running fleet served live to Foxglove (optionally recorded as well)."""

    out: str = opt("", "also write the channels into this MCAP file; empty: none")
    view: str = opt(
        "127.0.0.1:8765",
        "[HOST:]PORT of the Foxglove WebSocket server (Foxglove: open ws://HOST:PORT)",
    )


@dataclass(frozen=True)
class RouterRecordConfig(RecordConfig):
    """The router's own recorder (``swarm agent router --record-out F``; what ``swarm up
    --record`` starts): every message from the router's session, with no second hop over a
    socket for each one. Off unless ``--record-out`` or ``--record-view`` is given."""

    out: str = opt(
        "", "MCAP file that the router writes every message into, from its own session; empty: none"
    )

    @property
    def on(self) -> bool:
        """Whether the router records or serves a view at all."""
        return bool(self.out or self.view)

    def __post_init__(self) -> None:
        if not self.on:
            return
        try:
            super().__post_init__()
        except ConfigError as exc:  # its options carry the section's prefix here
            raise ConfigError(str(exc).replace("--", "--record-", 1)) from None


@dataclass(frozen=True)
class ReplayConfig:
    """``swarm replay``: a recording (``swarm record``) republished on the bus."""

    speed: float = opt(1.0, "replay speed: 1 the recorded pace, 2 twice as fast [x]")
    families: tuple[str, ...] = opt(
        (),
        "message families to republish, comma-separated (truth, pose, sense, cmd, led, camera, "
        "status, ...); empty: all",
    )

    def __post_init__(self) -> None:
        _positive(self.speed, "--speed")


@dataclass(frozen=True)
class TrackerConfig:
    """The tracker process: truth mode (ground truth plus modelled errors) or camera mode."""

    camera: str = opt("truth", CAMERA_HELP)
    leader: str = opt("leader", "id of the leader, marked as such in sense messages")
    rate_hz: float = opt(30.0, "truth mode: pose/sense publish rate [Hz] (a camera's frame rate)")
    sense_range: float = opt(3.0, "robots and obstacles within this distance are sensed [m]")
    sense_hz: float = opt(
        0.0,
        "most sense messages a robot gets per second, at the frames of a token bucket spread "
        "over the robots (swarm/tracking/gate.py) [Hz]; 0: the robots' control rate "
        "(--robot-control-hz), the most each decides on; at or above --rate-hz: every frame's",
    )
    sense_max_entries: int = opt(
        12,
        "at most this many bodies per sense message, the nearest by surface distance (the "
        "leader in addition); 0: every body within --sense-range [count]",
    )
    walls: bool = opt(
        True,
        "tell each robot the arena's walls within --sense-range (bearing and distance to each "
        "wall's nearest point, as sense entries marked wall) for the followers' shield",
    )
    bearing_noise: float = opt(0.0, "std of Gaussian noise on each bearing [rad]")
    distance_noise: float = opt(0.0, "std of Gaussian noise on each distance [m]")
    position_noise: float = opt(0.0, "std of Gaussian noise on each pose coordinate [m]")
    dropout: float = opt(0.0, "probability that one sensed entry is missing from a message")
    message_dropout: float = opt(0.0, "probability that a whole pose/sense message is not sent")
    delay: float = opt(0.0, "sensing latency added before publishing [s]")
    truth_timeout: float = opt(0.5, "a robot whose truth is older than this is not seen [s]")
    seed: int = opt(0, "seed of the sensing noise")
    robots: tuple[str, ...] = opt(
        (),
        "ids of the run's robots: camera mode identifies and tracks them; truth mode drops (and "
        "counts) the truth of any other robot (empty: every robot that has truth)",
    )
    cam: str = opt("cam0", "camera mode: camera id (frames on camera/<cam>, status id)")
    calibration: str = opt("", "camera mode: calibration JSON file (swarm calibrate)")
    frame_timeout: float = opt(0.5, "camera mode: with no frame for this long, stop publishing [s]")
    debug_dir: str = opt("", "camera mode: save annotated frames (PNG) into this directory")
    debug_every: int = opt(30, "camera mode: save every N-th frame as PNG")
    debug_video: str = opt("", "camera mode: also write every annotated frame to this .avi file")

    def __post_init__(self) -> None:
        if not self.camera:
            raise ConfigError("--camera must be truth, synthetic, a video file or a device index")
        _positive(self.rate_hz, "--rate-hz")
        _positive(self.sense_range, "--sense-range")
        if not (math.isfinite(self.sense_hz) and self.sense_hz >= 0):
            raise ConfigError("--sense-hz must be >= 0 (0: the robots' control rate)")
        _int_in(self.sense_max_entries, 0, 511, "--sense-max-entries")
        _positive(self.truth_timeout, "--truth-timeout")
        _positive(self.frame_timeout, "--frame-timeout")
        for name in ("bearing_noise", "distance_noise", "position_noise", "delay"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ConfigError(f"--{_kebab(name)} must be >= 0")
        for name in ("dropout", "message_dropout"):
            if not 0 <= getattr(self, name) < 1:
                raise ConfigError(f"--{_kebab(name)} must be in [0, 1)")
        if self.debug_every < 1:
            raise ConfigError(f"--debug-every must be >= 1, got {self.debug_every}")
        if len(set(self.robots)) != len(self.robots):
            raise ConfigError(f"--robots has duplicate ids: {','.join(self.robots)}")
        if not ID_PATTERN.match(self.cam):
            raise ConfigError(f"--cam must match {ID_PATTERN.pattern}: {self.cam!r}")
        if self.camera_mode:
            if not self.robots:
                raise ConfigError(
                    f"--robots must name the robots to track with --camera {self.camera}"
                )
            if not self.calibration:
                raise ConfigError(
                    f"--calibration must name a calibration file with --camera {self.camera} "
                    "(make one with swarm calibrate)"
                )

    @property
    def camera_mode(self) -> bool:
        """Whether positions come from camera images rather than from ground truth."""
        return self.camera != "truth"


LEADER_SIZE_M = 0.5
"""Radius of a circle, half the side of a square, of a leader path whose size is not set [m]."""


@dataclass(frozen=True)
class LeaderConfig:
    """The leader process: a PID position controller on a moving reference."""

    id: str = opt("leader", "robot id of the leader")
    trajectory: str = opt("circle", "circle, square, or a CSV file with header x,y [m]")
    size: float | None = opt(
        None,
        "circle radius or half the square's side [m]; not set: swarm up fits it to the arena "
        f"and the formation (at most {LEADER_SIZE_M}), a leader run alone uses {LEADER_SIZE_M}",
    )
    center: tuple[float, ...] | None = opt(
        None,
        "centre x,y of circle/square [m, world frame]; not set: swarm up fits it to the arena "
        "and the formation, a leader run alone uses the default arena's centre (1.25, 1.0)",
    )
    speed: float = opt(0.08, "speed of the reference along the trajectory [m/s]")
    kp: float = opt(1.5, "PID proportional gain [1/s]")
    ki: float = opt(0.1, "PID integral gain [1/s^2]")
    kd: float = opt(0.05, "PID derivative gain [-]")
    max_speed: float = opt(0.3, "command speed limit [m/s]")
    pose_timeout: float = opt(
        0.1, "with no pose (or, filtering, no sense message) for this long the leader stops [s]"
    )
    resume_nearest: bool = opt(
        True,
        "on the first pose, start the reference at the path's point nearest the robot (a "
        "restarted leader resumes where it is); false: at the path's start",
    )
    safety_gain: float = opt(
        2.0,
        "safety filter on sense/<id>: approach speed allowed per metre of clearance to any "
        "sensed body [1/s]; 0: no filter (the leader then ignores what it sees)",
    )
    control: str = opt(
        "event",
        "event: decide on each new pose message (at most at --robot-control-hz, a deadline "
        "tick after two periods without one); tick: at a fixed --robot-control-hz",
    )

    def __post_init__(self) -> None:
        _control_mode(self.control)
        if self.size is not None:
            _positive(self.size, "--size")
        _positive(self.speed, "--speed")
        _positive(self.max_speed, "--max-speed")
        _positive(self.pose_timeout, "--pose-timeout")
        if not (math.isfinite(self.safety_gain) and self.safety_gain >= 0):
            raise ConfigError(f"--safety-gain must be >= 0, got {self.safety_gain}")
        if self.center is not None and len(self.center) != 2:
            raise ConfigError("--center must be x,y")

    @property
    def resolved_size(self) -> float:
        """The path's radius or half side [m]: ``size``, or :data:`LEADER_SIZE_M` if not set."""
        return self.size if self.size is not None else LEADER_SIZE_M

    @property
    def resolved_center(self) -> tuple[float, float]:
        """The path's centre x, y [m, world frame]: ``center``, or if not set the centre of the
        default arena (:class:`ArenaConfig`, 2.5 x 2.0 m: (1.25, 1.0))."""
        if self.center is not None:
            return (self.center[0], self.center[1])
        arena = ArenaConfig()
        return (arena.arena_width / 2, arena.arena_height / 2)


@dataclass(frozen=True)
class FollowerConfig:
    """One follower process: local sensing in, one of 8 headings out.

    The robot and its control loop (speed, control rate, safety distance, velocity loop) are the
    :class:`~swarm.robot.RobotSpec` (``--robot-*``), which a learned model must match.
    """

    id: str = opt("f1", "robot id of this follower")
    offset: tuple[float, ...] = opt((0.0, -0.3), "formation offset dx,dy from its reference [m]")
    follow: str = opt("leader", "id of the robot whose position + offset is the target")
    policy: str = opt("dqn", "policy: dqn (the trained models) or baseline (classical)")
    reach_model: str = opt("", "reach model for --policy dqn (default: the shipped reach model)")
    keep_model: str = opt("", "keep model for --policy dqn (default: the shipped keep model)")
    reach_in: float = opt(0.05, "switch mode reach -> keep within this target distance [m]")
    reach_out: float = opt(0.15, "switch mode keep -> reach beyond this target distance [m]")
    sense_timeout: float = opt(
        0.5, "with no sight of the reference for this long, lost: stop and reset the mode [s]"
    )
    brake_after: float = opt(
        0.1,
        "with no new sense message for this long, command zero until one arrives; the mode "
        "and estimates are kept until --sense-timeout [s]",
    )
    velocity_filter_tau: float = opt(
        0.5, "lowpass: time constant of the reference-velocity estimate [s]"
    )
    reference_filter: str = opt(
        "kalman",
        "reference estimate: kalman (constant-velocity Kalman filter of its position and "
        "velocity) or lowpass (raw vector, low-pass velocity)",
    )
    reference_coast: float = opt(
        0.25,
        "a sense message that misses the reference: predict it from its last sight for up to "
        "this long, then lost (0: lost at once) [s]",
    )
    reference_noise: float = opt(0.01, "kalman: std of one sensed reference position [m]")
    reference_accel: float = opt(0.1, "kalman: std of the reference's acceleration [m/s^2]")
    neighbour_tau: float = opt(
        0.2,
        "time constant of the estimated velocities of the other robots near it (their sensed "
        "positions differenced and low-pass filtered), with which the shield predicts them "
        "moving [s]; 0: every robot but the reference at rest, as in training",
    )
    control: str = opt(
        "event",
        "event: decide on each new sense message (at most at --robot-control-hz, a deadline "
        "tick after two periods without one); tick: at a fixed --robot-control-hz",
    )

    def __post_init__(self) -> None:
        if len(self.offset) != 2:
            raise ConfigError("--offset must be dx,dy")
        if self.policy not in ("dqn", "baseline"):
            raise ConfigError(f"--policy must be one of baseline, dqn, got {self.policy!r}")
        if not 0 < self.reach_in < self.reach_out:
            raise ConfigError("--reach-in must be positive and below --reach-out")
        _positive(self.sense_timeout, "--sense-timeout")
        _positive(self.brake_after, "--brake-after")
        if self.brake_after > self.sense_timeout:
            raise ConfigError("--brake-after must not exceed --sense-timeout")
        _positive(self.velocity_filter_tau, "--velocity-filter-tau")
        if self.reference_filter not in ("kalman", "lowpass"):
            raise ConfigError(
                f"--reference-filter must be kalman or lowpass, got {self.reference_filter!r}"
            )
        if not (math.isfinite(self.reference_coast) and self.reference_coast >= 0):
            raise ConfigError(f"--reference-coast must be >= 0, got {self.reference_coast}")
        if self.reference_coast > self.sense_timeout:
            raise ConfigError("--reference-coast must not exceed --sense-timeout")
        _positive(self.reference_noise, "--reference-noise")
        _positive(self.reference_accel, "--reference-accel")
        if not (math.isfinite(self.neighbour_tau) and self.neighbour_tau >= 0):
            raise ConfigError(f"--neighbour-tau must be >= 0, got {self.neighbour_tau}")
        _control_mode(self.control)
        if self.follow == self.id:
            raise ConfigError("--follow must name another robot than --id")


# --------------------------------------------------------------------------------------------
# The camera: the synthetic camera's rendering and each stage of the tracker's camera pipeline
# (the camera's geometry is swarm.camera.model.CameraModel)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RenderConfig:
    """How the synthetic overhead camera renders a frame."""

    colour: bool = opt(False, "render BGR uint8 (H,W,3); off: mono uint8 (H,W)")
    floor_level: float = opt(35.0, "mean floor brightness [DN, 0..255]")
    lighting: float = opt(
        0.35,
        "uneven lighting: relative floor brightness fall-off toward the corners "
        "(vignette + a linear gradient) [0..1)",
    )
    noise_std: float = opt(3.0, "sensor noise std [DN]")
    blur_px: float = opt(1.2, "Gaussian blur sigma [px]")
    led_gain: float = opt(255.0, "peak brightness of a fully lit LED [DN] (saturates at 255)")
    glow_px: float = opt(4.0, "width (sigma) of the halo around each lit ball [px]")
    reflections: int = opt(0, "static false blobs (floor reflections), dimmer/smaller than a robot")
    flicker: float = opt(0.0, "expected number of transient false blobs per frame (Poisson)")
    led_dropout: float = opt(0.0, "probability that a lit LED is not visible in one frame")
    seed: int | None = opt(
        None,
        "seed of the reflections, the lighting gradient, noise, flicker, dropout; not set: the "
        "run's seed (swarm up --seed), else 0",
    )

    def __post_init__(self) -> None:
        _in_range(self.floor_level, "--floor-level", 0.0, 255.0)
        if not (math.isfinite(self.lighting) and 0.0 <= self.lighting < 1.0):
            raise ConfigError(f"--lighting must be in [0, 1), got {self.lighting}")
        _in_range(self.noise_std, "--noise-std", 0.0, 40.0)
        _in_range(self.blur_px, "--blur-px", 0.0, 10.0)
        if not (math.isfinite(self.led_gain) and 0.0 < self.led_gain <= 2550.0):
            raise ConfigError(f"--led-gain must be in (0, 2550], got {self.led_gain}")
        _in_range(self.glow_px, "--glow-px", 0.0, 50.0)
        if isinstance(self.reflections, bool) or not 0 <= self.reflections <= 1000:
            raise ConfigError(
                f"--reflections must be an integer in 0..1000, got {self.reflections}"
            )
        _in_range(self.flicker, "--flicker", 0.0, 100.0)
        _in_range(self.led_dropout, "--led-dropout", 0.0, 1.0)
        if self.seed is not None and (isinstance(self.seed, bool) or self.seed < 0):
            raise ConfigError(f"--seed must be an integer >= 0, got {self.seed}")

    @property
    def resolved_seed(self) -> int:
        """The seed the camera renders with: ``seed``, or 0 if not set."""
        return self.seed if self.seed is not None else 0

    def seeded(self, seed: int) -> RenderConfig:
        """This config with ``seed`` (a run's seed) in place of a seed that is not set."""
        return self if self.seed is not None else dataclasses.replace(self, seed=seed)


@dataclass(frozen=True)
class DetectorConfig:
    """Parameters of the LED blob detector."""

    threshold: int = opt(180, "brightness threshold: pixels above it are LED [DN, 0..254]")
    erode: int = opt(1, "erosion iterations with a 3x3 ellipse kernel (removes specks) [count]")
    dilate: int = opt(1, "dilation iterations with a 3x3 ellipse kernel, after erosion [count]")
    min_area: float = opt(30.0, "smallest blob kept: contour area [px^2]")
    max_area: float = opt(4000.0, "largest blob kept: contour area [px^2]")
    min_circularity: float = opt(
        0.55, "smallest circularity 4*pi*area/perimeter^2 of a kept contour [0..1]"
    )
    max_detections: int | None = opt(
        None,
        "only this many of the largest kept contours are reported; not set: no cap in the "
        "detector, 2 x robots + 12 in the tracker",
    )
    split: bool = opt(True, "split a blob of touching LEDs at the cores of its distance transform")
    split_core: float = opt(
        0.6, "a split blob's cores: farther from its edge than this x the largest distance [0..1]"
    )

    def __post_init__(self) -> None:
        _int_in(self.threshold, 0, 254, "--threshold")
        _int_in(self.erode, 0, 100, "--erode")
        _int_in(self.dilate, 0, 100, "--dilate")
        if self.max_detections is not None:
            _int_in(self.max_detections, 1, 1_000_000, "--max-detections")
        if not (math.isfinite(self.min_area) and self.min_area >= 0):
            raise ConfigError(f"--min-area must be a finite number >= 0, got {self.min_area}")
        if not (math.isfinite(self.max_area) and self.max_area > self.min_area):
            raise ConfigError(
                f"--max-area must be finite and above --min-area ({self.min_area}), "
                f"got {self.max_area}"
            )
        if not (math.isfinite(self.min_circularity) and 0 <= self.min_circularity <= 1):
            raise ConfigError(f"--min-circularity must be in [0, 1], got {self.min_circularity}")
        if not (math.isfinite(self.split_core) and 0 < self.split_core < 1):
            raise ConfigError(f"--split-core must be in (0, 1), got {self.split_core}")


@dataclass(frozen=True)
class SortConfig:
    """Parameters of the SORT tracker (pixel frame)."""

    max_misses: int = opt(10, "a track missed in this many consecutive frames is deleted [frames]")
    min_hits: int = opt(3, "a track is confirmed after this many matched frames [frames]")
    gate_px: float = opt(
        25.0,
        "no association farther than this from the prediction; keep it below the centre "
        "distance of two robots in contact (about 32 px at the default camera) [px]",
    )
    accel_noise: float = opt(2000.0, "process noise: std of the acceleration [px/s^2]")
    measurement_noise: float = opt(1.0, "std of a detection's position [px]")
    velocity_std: float = opt(500.0, "std of a new track's (zero) velocity [px/s]")
    area_ratio: float = opt(
        1.8,
        "no association of a detection whose blob area differs from the track's mean area by "
        "more than this factor (a floor reflection, two merged LEDs); 0 disables [ratio]",
    )

    def __post_init__(self) -> None:
        if not (math.isfinite(self.area_ratio) and (self.area_ratio == 0 or self.area_ratio > 1)):
            raise ConfigError(f"--area-ratio must be 0 or above 1, got {self.area_ratio}")
        _int_in(self.max_misses, 1, 1_000_000, "--max-misses")
        _int_in(self.min_hits, 1, 1_000_000, "--min-hits")
        for name in ("gate_px", "accel_noise", "measurement_noise", "velocity_std"):
            _positive(getattr(self, name), f"--{_kebab(name)}")


@dataclass(frozen=True)
class RobotFilterConfig:
    """Parameters of the per-robot world-frame filter."""

    accel_noise: float = opt(1.0, "process noise: std of the robot's acceleration [m/s^2]")
    measurement_noise: float = opt(0.002, "std of one camera position measurement [m]")
    max_coast: float = opt(
        0.5, "predict through missing detections for at most this long, then lost [s]"
    )
    velocity_std: float = opt(1.0, "std of the initial (zero) velocity estimate [m/s]")

    def __post_init__(self) -> None:
        for name in ("accel_noise", "measurement_noise", "max_coast", "velocity_std"):
            _positive(getattr(self, name), f"--{_kebab(name)}")


@dataclass(frozen=True)
class IdentifyConfig:
    """Parameters of LED identification (all waits in processed frames)."""

    settle_frames: int = opt(4, "frames to wait after an LED change before judging [frames]")
    attempts: int = opt(3, "tries of one robot (or one blink) before it is given up [count]")
    blink_distance_px: float = opt(
        30.0, "two bound tracks closer than this become ambiguous; 0 disables [px]"
    )
    retry_frames: int = opt(
        90, "frames spent tracking before a robot that was not found is tried again [frames]"
    )
    jump_px: float = opt(
        60.0, "a new track this close to an identified robot gone dark may be it: judge again [px]"
    )

    def __post_init__(self) -> None:
        _int_in(self.settle_frames, 1, 1_000_000, "--settle-frames")
        _int_in(self.attempts, 1, 1_000_000, "--attempts")
        _int_in(self.retry_frames, 0, 1_000_000, "--retry-frames")
        _positive(self.jump_px, "--jump-px")
        if not (math.isfinite(self.blink_distance_px) and self.blink_distance_px >= 0):
            raise ConfigError(
                f"--blink-distance-px must be a finite number >= 0, got {self.blink_distance_px}"
            )


def _in_range(value: float, name: str, low: float, high: float) -> None:
    if not (math.isfinite(value) and low <= value <= high):
        raise ConfigError(f"{name} must be in [{low:g}, {high:g}], got {value}")


def _int_in(value: int, low: int, high: int, name: str) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ConfigError(f"{name} must be an integer in [{low}, {high}], got {value!r}")


# --------------------------------------------------------------------------------------------
# Generic dataclass <-> argparse / file mapping
# --------------------------------------------------------------------------------------------


CONTROL_MODES = ("event", "tick")
"""How a robot's control loop is paced (``--control``): see :mod:`swarm.runtime.loop`."""


def _control_mode(value: str) -> None:
    if value not in CONTROL_MODES:
        raise ConfigError(f"--control must be event or tick, got {value!r}")


def non_negative_metres(value: float, option: str) -> None:
    """A one-line :class:`ConfigError` naming ``option`` unless ``value`` is a finite length
    >= 0 [m]."""
    if not (math.isfinite(value) and value >= 0):
        raise ConfigError(f"{option} must be >= 0 [m], got {value}")


def _positive(value: float, name: str) -> None:
    if not (math.isfinite(value) and value > 0):
        raise ConfigError(f"{name} must be a positive number, got {value}")


def _kebab(name: str) -> str:
    return name.replace("_", "-")


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _parse_scalar(kind: type, text: str, option: str) -> Any:
    try:
        if kind is bool:
            low = text.strip().lower()
            if low in ("1", "true", "yes", "on"):
                return True
            if low in ("0", "false", "no", "off"):
                return False
            raise ValueError(text)
        return kind(text)
    except ValueError:
        raise ConfigError(f"{option}: expected {kind.__name__}, got {text!r}") from None


NOT_SET = "none"
"""The text that sets an optional field (``X | None``) to None, "not set" (any case; an empty
text does too): ``--camera-center none`` undoes a centre that a config file set."""


def _optional(hint: Any) -> Any:
    """The ``X`` of an optional field's type ``X | None`` (or ``Optional[X]``); None otherwise."""
    if typing.get_origin(hint) not in (typing.Union, types.UnionType):
        return None
    args = typing.get_args(hint)
    inner = [a for a in args if a is not type(None)]
    if len(inner) != 1 or len(args) != 2:
        raise TypeError(f"unsupported field type {hint}: the only union is 'X | None'")
    return inner[0]


def parse_value(hint: Any, text: str, option: str) -> Any:
    """Parse ``text`` for a field of type ``hint``; tuples are comma-separated.

    An optional field (``X | None``) parses ``text`` as an ``X``, except that :data:`NOT_SET`
    (``none``, any case) or an empty text is None (not set).
    """
    inner = _optional(hint)
    if inner is not None:
        if text.strip().lower() in ("", NOT_SET):
            return None
        return parse_value(inner, text, option)
    origin = typing.get_origin(hint)
    if origin is tuple:
        (item,) = {a for a in typing.get_args(hint) if a is not Ellipsis}
        parts = [p for p in (s.strip() for s in text.split(",")) if p]
        values = tuple(_parse_scalar(item, p, option) for p in parts)
        if item is float and not all(math.isfinite(v) for v in values):
            raise ConfigError(f"{option}: values must be finite, got {text!r}")
        return values
    value = _parse_scalar(hint, text, option)
    if hint is float and not math.isfinite(value):
        raise ConfigError(f"{option}: value must be finite, got {text!r}")
    return value


def add_arguments(
    parser: argparse.ArgumentParser,
    cls: type,
    prefix: str = "",
    exclude: Collection[str] = (),
) -> None:
    """Add one ``--option`` per field of dataclass ``cls`` (defaults left unset: None).

    Fields named in ``exclude`` and fields that are themselves dataclasses are skipped. An
    optional field takes its inner type's values or ``none`` (see :func:`parse_value`); its help
    shows a default of None as ``not set``.
    """
    hints = _hints(cls)
    group = parser.add_argument_group(cls.__name__, (cls.__doc__ or "").strip())
    for f in dataclasses.fields(cls):
        if f.name in exclude or dataclasses.is_dataclass(hints[f.name]):
            continue
        default = f.default
        shown = ",".join(map(str, default)) if isinstance(default, tuple) else default
        shown = "not set" if default is None else shown
        flag = hints[f.name] is bool
        group.add_argument(
            f"--{prefix}{_kebab(f.name)}",
            dest=f"{prefix.replace('-', '_')}{f.name}",
            metavar="BOOL" if flag else _metavar(hints[f.name]),
            nargs="?" if flag else None,
            const="true" if flag else None,
            default=None,
            help=f"{f.metadata.get('help', '')} (default: {shown})",
        )


def _metavar(hint: Any) -> str:
    inner = _optional(hint)
    if inner is not None:
        return _metavar(inner)
    if typing.get_origin(hint) is tuple:
        (item,) = {a for a in typing.get_args(hint) if a is not Ellipsis}
        return f"{item.__name__.upper()},..."
    return str(hint.__name__).upper()


def from_args(cls: type[T], ns: argparse.Namespace, prefix: str = "", base: T | None = None) -> T:
    """Build ``cls`` from parsed options, starting from ``base`` (or the defaults)."""
    hints = _hints(cls)
    values: dict[str, Any] = {}
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        if dataclasses.is_dataclass(hints[f.name]):
            continue
        raw = getattr(ns, f"{prefix.replace('-', '_')}{f.name}", None)
        if raw is not None:
            values[f.name] = parse_value(hints[f.name], raw, f"--{prefix}{_kebab(f.name)}")
    try:
        if base is not None:
            return dataclasses.replace(base, **values)  # type: ignore[type-var]
        return cls(**values)
    except ConfigError as exc:
        if not prefix:
            raise
        # Name the option as the user typed it: --speed of the follower is --follower-speed.
        names = "|".join(_kebab(f.name) for f in dataclasses.fields(cls))  # type: ignore[arg-type]
        raise ConfigError(re.sub(rf"--({names})\b", rf"--{prefix}\1", str(exc))) from None


def from_mapping(cls: type[T], data: dict[str, Any], where: str = "config") -> T:
    """Build ``cls`` from a mapping (file contents); unknown keys are an error.

    A null value (YAML ``null`` or ``~``, JSON ``null``) sets an optional field to None.
    """
    hints = _hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    values: dict[str, Any] = {}
    for key, raw in data.items():
        name = key.replace("-", "_")
        if name not in names:
            raise ConfigError(f"{where}: unknown option {key!r} for {cls.__name__}")
        if dataclasses.is_dataclass(hints[name]):
            if not isinstance(raw, dict):
                raise ConfigError(f"{where}: section {key!r} must be a mapping")
            values[name] = from_mapping(hints[name], raw, f"{where}: {key}")
        elif isinstance(raw, str):
            values[name] = parse_value(hints[name], raw, f"{where}: {key}")
        else:
            values[name] = _file_value(hints[name], raw, f"{where}: {key}")
    return cls(**values)


def _file_value(hint: Any, raw: Any, option: str) -> Any:
    """Check a value that a file gave as a number, boolean, list or null against field type
    ``hint`` (null: None, for an optional field only)."""
    inner = _optional(hint)
    if inner is not None:
        return None if raw is None else _file_value(inner, raw, option)
    if typing.get_origin(hint) is tuple:
        if not isinstance(raw, list | tuple):
            raise ConfigError(f"{option}: expected a list, got {raw!r}")
        (item,) = {a for a in typing.get_args(hint) if a is not Ellipsis}
        return tuple(_file_scalar(item, v, option) for v in raw)
    return _file_scalar(hint, raw, option)


def _file_scalar(kind: type, raw: Any, option: str) -> Any:
    if isinstance(raw, str):
        return parse_value(kind, raw, option)
    number = isinstance(raw, int | float) and not isinstance(raw, bool)
    if kind is float and number:
        if not math.isfinite(raw):
            raise ConfigError(f"{option}: value must be finite, got {raw!r}")
        return float(raw)
    if kind is int and number and isinstance(raw, int):
        return raw
    if kind is bool and isinstance(raw, bool):
        return raw
    raise ConfigError(f"{option}: expected {kind.__name__}, got {raw!r}")


def load_file(path: str | Path) -> dict[str, Any]:
    """Read a JSON or YAML mapping from ``path``."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ConfigError(f"cannot read {p}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{p}: not a text file") from None
    try:
        data = json.loads(text) if p.suffix == ".json" else yaml.safe_load(text)
    except (json.JSONDecodeError, yaml.YAMLError) as exc:
        kind = "JSON" if p.suffix == ".json" else "YAML"
        raise ConfigError(f"{p}: not valid {kind}: {exc}") from None
    if not isinstance(data, dict) or not all(isinstance(k, str) for k in data):
        raise ConfigError(f"{p}: expected a mapping with string keys at the top level")
    return data


def to_argv(cfg: Any, prefix: str = "") -> list[str]:
    """Arguments that rebuild ``cfg`` through :func:`add_arguments`/:func:`from_args`.

    Only fields that differ from the defaults are written: an optional field left at a default
    of None writes nothing; one set to None away from its default writes ``none``.
    """
    argv: list[str] = []
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if value == f.default:
            continue
        if value is None:
            text = NOT_SET
        elif isinstance(value, tuple):
            text = ",".join(repr(v) if isinstance(v, float) else str(v) for v in value)
        elif isinstance(value, float):
            text = repr(value)
        else:
            text = str(value)
        argv.append(f"--{prefix}{_kebab(f.name)}={text}")
    return argv


def to_dict(cfg: Any) -> dict[str, Any]:
    """A JSON-ready mapping of a config (tuples become lists)."""
    return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(cfg).items()}


def parse_obstacles(spec: str) -> list[tuple[float, float, float]]:
    """Static cylinders (x, y, r) [m, world frame] from ``'x,y,r;...'`` or a JSON/YAML file.

    A file holds ``{"obstacles": [[x, y, r], ...]}``.
    """
    spec = spec.strip()
    if not spec:
        return []
    rows: list[Sequence[Any]]
    if spec.endswith((".json", ".yaml", ".yml")):
        data = load_file(spec)
        if "obstacles" not in data:
            raise ConfigError(f"{spec}: expected a key 'obstacles' with a list of [x, y, r]")
        rows = data["obstacles"]
        if not isinstance(rows, list) or not all(isinstance(r, list) for r in rows):
            raise ConfigError(f"{spec}: 'obstacles' must be a list of [x, y, r]")
    else:
        rows = [part.split(",") for part in spec.split(";") if part.strip()]
    out: list[tuple[float, float, float]] = []
    for row in rows:
        try:
            x, y, r = (float(v) for v in row)
        except (TypeError, ValueError):
            raise ConfigError(f"--obstacles: each obstacle is x,y,r; got {row!r}") from None
        if not all(math.isfinite(v) for v in (x, y, r)) or r <= 0:
            raise ConfigError(f"--obstacles: need finite x,y and r > 0; got {row!r}")
        out.append((x, y, r))
    return out
