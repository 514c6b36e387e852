"""``swarm record`` and ``swarm view``: every message of a fleet, as it arrives, into an MCAP
file and/or served live over Foxglove's WebSocket protocol (foxglove SDK). The same recorder
runs in a process of its own (``agents/recorder.py``) or in a thread of the router's process
(``agents/router.py``, what ``swarm up --record`` starts), subscribed in its session.

One Zenoh subscription on the fleet's whole key space (``swarm/<fleet>/**``) keeps what arrives
in Zenoh's own ring channel (no Python callback per message); :meth:`Recorder.pump`, on the
caller's thread every :data:`PUMP_S`, decodes and writes all of it. Channels, all readable by
Foxglove without set-up:

- ``/<key>`` per message key, JSON (``message_encoding`` ``json``): the message's fields as sent
  (a sense message's entries as a list of objects); a camera frame's JSON leaves out its pixels;
- ``/<key>/image`` per camera, ``foxglove.CompressedImage`` (JPEG; a raw or PNG frame is
  re-encoded), and with the camera's calibration ``/<key>/annotations``,
  ``foxglove.ImageAnnotations`` of the same stamp: a circle of the robot's size and its id at
  each robot's newest tracked pose (``pose/<robot>``, at most ``POSE_AGE_S`` older than the
  frame), projected into the image;
- ``/scene``, ``foxglove.SceneUpdate`` at ``scene_hz``: the arena's floor, its obstacles as
  cylinders, and every robot as a sphere at its newest ground truth (or, with no truth on the
  bus, its newest pose), with a small sphere on top in the colour of its newest LED command
  (``led/<robot>``; an LED that is off is dark grey); given the formation, each follower's
  target point as a flat translucent disc and a line from its reference robot to it;
- ``/formation`` (JSON, at ``scene_hz``, given the formation): each follower's formation error
  [m] (distance to its target point: its reference robot's position plus its offset) and their
  mean and max, for Foxglove's Plot panel (``/formation.max_m``);
- ``/latency`` (JSON, every ``LATENCY_WINDOW_S``): the sense-to-command latencies [ms] that the
  leader's and followers' statuses carried in that window: p50, p99, max, the sample count,
  and each robot's p99;
- ``/log``, ``foxglove.Log``: every process's log lines (``log/<role>/<id>``, see
  :mod:`swarm.runtime.logs`), named ``<role>/<id>``, for Foxglove's Log panel.

The same channels go to every sink of the recorder: the MCAP file, and with ``view`` a Foxglove
WebSocket server (Foxglove: open a connection to ``ws://HOST:PORT``), which sends each channel
to the clients that subscribe to it. Every message is logged at its send time ``t`` (ns). A
payload that does not decode as its key's schema is counted (``dropped``) and not written. The
file is written in chunks of ``CHUNK_BYTES`` and flushed every ``FLUSH_S``: a recorder that is
killed loses about its last second, and the file is read back up to there by a streaming
reader; one stopped with Ctrl-C finishes the file (summary and index).
"""

from __future__ import annotations

import json
import logging
import math
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import cv2
import foxglove
import foxglove.channels
import foxglove.messages as fm
import msgspec
import numpy as np
import zenoh
from foxglove.mcap import MCAPWriteOptions

from swarm import formations
from swarm.bus import Bus
from swarm.camera.frames import FrameError, frame_image
from swarm.config import ArenaConfig, ConfigError, RecordConfig, parse_obstacles, parse_view
from swarm.formations import Formation
from swarm.messages import (
    Cmd,
    Frame,
    Led,
    Log,
    Message,
    MessageError,
    Pose,
    Sense,
    Status,
    Stop,
    Truth,
    decode_wire,
    validate_wire,
)
from swarm.metrics import latency_summary

log = logging.getLogger(__name__)

FAMILIES: dict[str, type[Message]] = {
    "truth": Truth,
    "pose": Pose,
    "sense": Sense,
    "cmd": Cmd,
    "led": Led,
    "hw/cmd": Cmd,
    "hw/led": Led,
    "stop": Stop,
    "camera": Frame,
    "status": Status,
    "log": Log,
}
"""The message class of each key family under a fleet's root (training keys are not recorded:
experience batches are large and say nothing a person watches)."""

DRAWN = frozenset({"truth", "pose", "led", "camera", "status", "log"})
"""The families whose messages the recorder reads beyond their JSON (the scene, images,
latency, log lines); the others (sense, commands, stops: most of the traffic) are validated and
written without being built into messages."""

CHUNK_BYTES = 256 * 1024
"""MCAP chunk size [bytes]: a chunk is written when it is full ..."""

ZSTD_LEVEL = 1
"""zstd level of the chunks: at 1, a 20-follower run's 36 MB of JSON compresses to 8.4 MB in
0.20 s of CPU; the writer's default (3, on every core) takes 0.32 s for 8.7 MB."""

FLUSH_S = 1.0
"""... or this long after the last write [s], so a killed recorder loses about a second."""

LEADER_COLOR = (0.9, 0.3, 0.1)
FOLLOWER_COLOR = (0.2, 0.4, 0.9)
"""Colours (r, g, b in 0..1) of the robots' spheres in the scene."""

TARGET_COLOR = (0.2, 0.8, 0.3)
LINK_COLOR = (0.4, 0.4, 0.4)
OBSTACLE_COLOR = (0.45, 0.45, 0.45)
"""Colours of the targets, the formation links and the obstacles in the scene."""

POSE_AGE_S = 0.5
"""Poses older than this before a frame are not drawn on it [s]."""

ANNOTATION_COLOR = (1.0, 0.85, 0.1)
"""Colour of the tracked robots' circles and ids on the camera image."""


class PixelMap(Protocol):
    """A camera's map from the world to its image (:class:`swarm.tracking.calibration.
    Calibration` is one)."""

    def world_to_pixel(self, xy: Any) -> Any:
        """Image pixels (..., 2) of world positions ``xy`` (..., 2) [m]."""
        ...


LATENCY_WINDOW_S = 1.0
"""Period of the ``/latency`` channel: the statuses' samples of this long in one message [s]."""

LOG_LEVELS = {
    "DEBUG": fm.LogLevel.Debug,
    "INFO": fm.LogLevel.Info,
    "WARNING": fm.LogLevel.Warning,
    "ERROR": fm.LogLevel.Error,
    "CRITICAL": fm.LogLevel.Fatal,
}
"""Foxglove's level of each Python level name."""

QUEUE_LIMIT = 20_000
"""Samples waiting in Zenoh's ring channel to be written (seconds of a 100-robot fleet); beyond,
the oldest are lost, and counted as ``missed`` from the gap in their key's sequence numbers."""

PUMP_S = 0.05
"""Period of :func:`run_recorder`'s pumps [s]: what arrived meanwhile is written in one go, so
that recording wakes 20 times a second, not once per message."""


def family_of(root: str, key: str) -> str | None:
    """The family (``truth``, ``hw/cmd``, ...) of ``key`` under the fleet root ``root``, or None
    for a key the recorder does not write."""
    if not key.startswith(root + "/"):
        return None
    rest = key[len(root) + 1 :].split("/")
    for n in (2, 1):
        family = "/".join(rest[:n])
        if family in FAMILIES and len(rest) > n - (family == "stop"):
            return family
    return None


LED_OFF_COLOR = (0.15, 0.15, 0.15)


def led_colour(msg: Led) -> tuple[float, float, float]:
    """The colour (r, g, b in 0..1) an LED command shows: its colour times its brightness,
    dark grey when that is black."""
    k = msg.brightness / 255.0
    colour = (msg.r * k, msg.g * k, msg.b * k)
    return colour if max(colour) > 0.02 else LED_OFF_COLOR


def _timestamp(ns: int) -> fm.Timestamp:
    return fm.Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)


def _color(rgb: tuple[float, float, float], a: float) -> fm.Color:
    return fm.Color(r=rgb[0], g=rgb[1], b=rgb[2], a=a)


def formation_errors(
    formation: Formation, positions: dict[str, tuple[float, float]]
) -> dict[str, float]:
    """Each follower's formation error [m]: its distance to its target point, its reference
    robot's position plus its offset (world frame); followers whose own or reference position
    is unknown are left out."""
    targets = formations.targets(formation, positions)
    return {
        fid: math.dist(positions[fid], target)
        for fid, target in targets.items()
        if fid in positions
    }


def latency_window(samples: dict[str, list[float]]) -> dict[str, Any] | None:
    """The ``/latency`` message of one window: ``samples`` are each robot's latencies [ms];
    None when there are none."""
    every = [x for xs in samples.values() for x in xs]
    if not every:
        return None
    all_of = latency_summary(every)
    return {
        "p50_ms": all_of["p50"],
        "p99_ms": all_of["p99"],
        "max_ms": max(every),
        "samples": all_of["samples"],
        "robots": {r: latency_summary(xs)["p99"] for r, xs in sorted(samples.items()) if xs},
    }


def wire_json(wire: Any, family: str) -> bytes:
    """The JSON of a *validated* wire map (:func:`~swarm.messages.decode_wire`'s: a msgspec
    Struct or a dict) with its ``family`` first; bytes (a frame's pixels) left out. It is what
    :func:`~swarm.messages.to_wire` gives for the message, up to ints where floats are meant.
    Validation leaves no non-finite number in it."""
    head = b'{"family":' + msgspec.json.encode(family)
    if isinstance(wire, msgspec.Struct):
        body = msgspec.json.encode(wire)
    else:
        body = msgspec.json.encode({k: v for k, v in wire.items() if not isinstance(v, bytes)})
    return head + (b"," + body[1:] if len(body) > 2 else b"}")


@dataclass
class RecordStats:
    """Counts of one recording."""

    written: int = 0
    """messages written (each on its key's channel)"""
    images: int = 0
    """camera frames written as images"""
    scenes: int = 0
    """scene updates written"""
    dropped: int = 0
    """payloads that did not decode as their key's schema"""
    missed: int = 0
    """messages never seen: gaps in a key's sequence numbers (lost on the way, or in the
    recorder's queue when it fell more than :data:`QUEUE_LIMIT` behind)"""
    by_family: dict[str, int] = field(default_factory=dict)

    def counters(self) -> dict[str, float]:
        """The counts for a process's status (``by_family`` left out)."""
        return {
            "written": self.written,
            "images": self.images,
            "scenes": self.scenes,
            "dropped": self.dropped,
            "missed": self.missed,
        }


class Recorder:
    """Writes a fleet's messages into ``path`` and/or serves them on ``view`` (see the module
    docstring); a context manager."""

    def __init__(
        self,
        bus: Bus,
        path: str | Path | None,
        *,
        view: str = "",
        scene_hz: float = 10.0,
        robot_radius: float = 0.0365,
        arena: tuple[float, float] = (2.5, 2.0),
        leader: str = "leader",
        formation: Formation | None = None,
        obstacles: tuple[tuple[float, float, float], ...] = (),
        pixels: PixelMap | None = None,
    ) -> None:
        """``path``: the MCAP file (None: no file); ``view``: ``[HOST:]PORT`` of a live
        Foxglove WebSocket server ("": none); ``scene_hz``: scene updates per second;
        ``robot_radius`` [m] and ``arena`` (width, height) [m] as drawn; ``leader``: the robot
        drawn in the leader's colour (the formation's leader when one is given);
        ``formation``: the followers' targets, links and errors (None: not drawn nor measured);
        ``obstacles``: (x, y, r) [m, world frame] drawn as cylinders; ``pixels``: the
        camera's calibration, to draw the tracked poses on its images (None: not drawn)."""
        if path is None and not view:
            raise ValueError("a recorder needs a file, a view or both")
        if not (math.isfinite(scene_hz) and scene_hz > 0):
            raise ValueError(f"scene_hz must be positive, got {scene_hz}")
        self.path = Path(path) if path is not None else None
        self.stats = RecordStats()
        self._bus = bus
        self._root = bus.keys.root
        self._scene_period = 1.0 / scene_hz
        self._radius = robot_radius
        self._arena = arena
        self._leader = formation.leader if formation is not None else leader
        self._formation = formation
        self._obstacles = obstacles
        self._pixels = pixels
        self._annotations: dict[str, foxglove.channels.ImageAnnotationsChannel] = {}
        self._seq: dict[str, int] = {}  # key -> newest sequence number seen
        self._context = foxglove.Context()
        self._writer: foxglove.MCAPWriter | None = None
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._writer = foxglove.open_mcap(
                str(self.path),
                allow_overwrite=True,
                context=self._context,
                writer_options=MCAPWriteOptions(
                    chunk_size=CHUNK_BYTES,
                    compression_level=ZSTD_LEVEL,
                    compression_threads=0,  # no compression threads beside the robots'
                ),
            )
        self.server: foxglove.WebSocketServer | None = None
        """The live view's server (its ``port`` is the one bound), or None."""
        if view:
            host, port = parse_view(view)
            self.server = foxglove.start_server(
                name=f"swarm/{bus.cfg.fleet}", host=host, port=port, context=self._context
            )
        self._json: dict[str, foxglove.Channel] = {}
        self._images: dict[str, foxglove.channels.CompressedImageChannel] = {}
        self._scene = foxglove.channels.SceneUpdateChannel("/scene", context=self._context)
        self._errors = self._json_channel("/formation")
        self._latency = self._json_channel("/latency")
        self._log = foxglove.channels.LogChannel("/log", context=self._context)
        self._latency_samples: dict[str, list[float]] = {}
        self._next_latency = time.monotonic() + LATENCY_WINDOW_S
        self._last_stamp = 0
        self._truth: dict[str, tuple[float, float, int]] = {}  # robot -> (x, y, t ns)
        self._poses: dict[str, tuple[float, float, int]] = {}
        self._leds: dict[str, tuple[float, float, float]] = {}  # robot -> LED colour (0..1)
        self._next_scene = 0.0
        self._next_flush = time.monotonic() + FLUSH_S
        # Zenoh's own ring channel, drained by pump: no Python callback per message.
        self._sub = bus.session.declare_subscriber(
            bus.keys.all(), zenoh.handlers.RingChannel(QUEUE_LIMIT)
        )
        self._closed = False

    def _json_channel(self, topic: str) -> foxglove.Channel:
        return foxglove.Channel(topic, message_encoding="json", context=self._context)

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _drain(self) -> int:
        n = 0
        while (sample := self._sub.try_recv()) is not None:
            self._write(str(sample.key_expr), sample.payload.to_bytes())
            n += 1
        return n

    def pump(self, timeout: float = 0.0) -> int:
        """Write every message that arrived (waiting up to ``timeout`` [s], in steps of
        :data:`PUMP_S`, while none has), and the scene, the latency window and a flush when
        they are due; the number of payloads handled."""
        n = self._drain()
        end = time.monotonic() + timeout
        while not n and time.monotonic() < end:
            time.sleep(min(PUMP_S, max(0.0, end - time.monotonic())))
            n = self._drain()
        now = time.monotonic()
        if now >= self._next_scene:
            self._next_scene = now + self._scene_period
            self._write_scene()
        if now >= self._next_latency:
            self._next_latency = now + LATENCY_WINDOW_S
            self._write_latency()
        if now >= self._next_flush:
            self._next_flush = now + FLUSH_S
            if self._writer is not None:
                self._writer.flush()
        return n

    def _write(self, key: str, payload: bytes) -> None:
        family = family_of(self._root, key)
        if family is None:
            return
        cls = FAMILIES[family]
        msg: Message | None = None
        try:
            if family in DRAWN:
                msg, wire = decode_wire(cls, payload)
                seq, t = msg.seq, msg.t
            else:
                wire = validate_wire(cls, payload)
                seq, t = (wire["seq"], wire["t"]) if isinstance(wire, dict) else (wire.seq, wire.t)
        except MessageError:
            self.stats.dropped += 1
            return
        last = self._seq.get(key)
        if last is not None and seq > last + 1:
            self.stats.missed += seq - last - 1
        self._seq[key] = seq  # a lower one: its sender restarted
        stamp = int(t * 1e9)
        channel = self._json.get(key)
        if channel is None:
            channel = self._json[key] = self._json_channel("/" + key)
        channel.log(wire_json(wire, cls.family), log_time=stamp)
        self.stats.written += 1
        self.stats.by_family[family] = self.stats.by_family.get(family, 0) + 1
        if msg is not None:
            self._take(key, family, msg, stamp)
        self._last_stamp = max(self._last_stamp, stamp)

    def _take(self, key: str, family: str, msg: Message, stamp: int) -> None:
        """What a message of a :data:`DRAWN` family adds beyond its JSON: the newest truth,
        pose and LED colour of its robot, an image, latency samples or a log line."""
        if isinstance(msg, Truth):
            self._truth[msg.robot] = (msg.x, msg.y, stamp)
        elif isinstance(msg, Pose):
            self._poses[msg.robot] = (msg.x, msg.y, stamp)
        elif isinstance(msg, Led) and family == "led":
            self._leds[msg.robot] = led_colour(msg)
        elif isinstance(msg, Frame):
            self._write_image(key, msg, stamp)
        elif isinstance(msg, Status) and msg.role in ("leader", "follower") and msg.latency_ms:
            self._latency_samples.setdefault(msg.id, []).extend(msg.latency_ms)
        elif isinstance(msg, Log):
            self._write_log(msg, stamp)

    def _write_log(self, msg: Log, stamp: int) -> None:
        logged = int(msg.stamp * 1e9)
        self._log.log(
            fm.Log(
                timestamp=_timestamp(logged),
                level=LOG_LEVELS[msg.level],
                message=msg.text,
                name=f"{msg.role}/{msg.id}",
                file=msg.logger,
                line=0,
            ),
            log_time=stamp,
        )

    def _write_latency(self) -> None:
        summary = latency_window(self._latency_samples)
        self._latency_samples = {}
        if summary is not None:
            self._latency.log(json.dumps(summary), log_time=self._last_stamp)

    def _write_image(self, key: str, msg: Frame, stamp: int) -> None:
        if msg.encoding == "jpeg":
            data = bytes(msg.data)
        else:
            try:
                image = frame_image(msg)
            except FrameError:
                self.stats.dropped += 1
                return
            ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 85])
            if not ok:
                self.stats.dropped += 1
                return
            data = jpeg.tobytes()
        channel = self._images.get(key)
        if channel is None:
            channel = foxglove.channels.CompressedImageChannel(
                f"/{key}/image", context=self._context
            )
            self._images[key] = channel
        ts = _timestamp(stamp)
        channel.log(
            fm.CompressedImage(timestamp=ts, frame_id=msg.cam, data=data, format="jpeg"),
            log_time=stamp,
        )
        self.stats.images += 1
        if self._pixels is not None:
            self._write_annotations(key, ts, stamp)

    def _write_annotations(self, key: str, ts: fm.Timestamp, stamp: int) -> None:
        """The tracked robots on the image of ``key`` logged at ``stamp`` [ns]."""
        assert self._pixels is not None
        recent = [
            (robot, x, y)
            for robot, (x, y, t) in sorted(self._poses.items())
            if stamp - t <= POSE_AGE_S * 1e9
        ]
        circles, texts = [], []
        if recent:
            xy = np.array([(x, y) for _, x, y in recent], dtype=np.float64)
            edge = xy + np.array([self._radius, 0.0])
            centre = np.asarray(self._pixels.world_to_pixel(xy), dtype=np.float64)
            rim = np.asarray(self._pixels.world_to_pixel(edge), dtype=np.float64)
            diameters = 2.0 * np.hypot(*(rim - centre).T)
            colour = _color(ANNOTATION_COLOR, a=1.0)
            for (robot, _, _), (u, v), d in zip(recent, centre, diameters, strict=True):
                if not (np.isfinite(u) and np.isfinite(v) and np.isfinite(d)):
                    continue
                circles.append(
                    fm.CircleAnnotation(
                        timestamp=ts,
                        position=fm.Point2(x=float(u), y=float(v)),
                        diameter=float(d),
                        thickness=2.0,
                        outline_color=colour,
                    )
                )
                texts.append(
                    fm.TextAnnotation(
                        timestamp=ts,
                        position=fm.Point2(x=float(u + d / 2), y=float(v - d / 2)),
                        text=robot,
                        font_size=12.0,
                        text_color=colour,
                    )
                )
        channel = self._annotations.get(key)
        if channel is None:
            channel = foxglove.channels.ImageAnnotationsChannel(
                f"/{key}/annotations", context=self._context
            )
            self._annotations[key] = channel
        channel.log(fm.ImageAnnotations(timestamp=ts, circles=circles, texts=texts), log_time=stamp)

    def _write_scene(self) -> None:
        robots = self._truth or self._poses
        if not robots:
            return
        stamp = max(t for _, _, t in robots.values())
        ts = _timestamp(stamp)
        w, h = self._arena
        floor = fm.SceneEntity(
            timestamp=ts,
            frame_id="world",
            id="arena",
            cubes=[
                fm.CubePrimitive(
                    pose=fm.Pose(position=fm.Vector3(x=w / 2, y=h / 2, z=-0.005)),
                    size=fm.Vector3(x=w, y=h, z=0.01),
                    color=fm.Color(r=0.85, g=0.85, b=0.85, a=1.0),
                )
            ],
        )
        d = 2 * self._radius
        entities = [floor]
        if self._obstacles:
            entities.append(
                fm.SceneEntity(
                    timestamp=ts,
                    frame_id="world",
                    id="obstacles",
                    cylinders=[
                        fm.CylinderPrimitive(
                            pose=fm.Pose(position=fm.Vector3(x=x, y=y, z=0.05)),
                            size=fm.Vector3(x=2 * r, y=2 * r, z=0.1),
                            bottom_scale=1.0,
                            top_scale=1.0,
                            color=_color(OBSTACLE_COLOR, a=1.0),
                        )
                        for x, y, r in self._obstacles
                    ],
                )
            )
        if self._formation is not None:
            entities.append(self._formation_entity(robots, ts, stamp))
        for robot, (x, y, _) in sorted(robots.items()):
            color = LEADER_COLOR if robot == self._leader else FOLLOWER_COLOR
            spheres = [
                fm.SpherePrimitive(
                    pose=fm.Pose(position=fm.Vector3(x=x, y=y, z=self._radius)),
                    size=fm.Vector3(x=d, y=d, z=d),
                    color=fm.Color(r=color[0], g=color[1], b=color[2], a=1.0),
                )
            ]
            led = self._leds.get(robot)
            if led is not None:
                spheres.append(
                    fm.SpherePrimitive(
                        pose=fm.Pose(position=fm.Vector3(x=x, y=y, z=2.2 * self._radius)),
                        size=fm.Vector3(x=d / 2, y=d / 2, z=d / 2),
                        color=fm.Color(r=led[0], g=led[1], b=led[2], a=1.0),
                    )
                )
            entities.append(
                fm.SceneEntity(timestamp=ts, frame_id="world", id=robot, spheres=spheres)
            )
        self._scene.log(fm.SceneUpdate(entities=entities), log_time=stamp)
        self.stats.scenes += 1

    def _formation_entity(
        self, robots: dict[str, tuple[float, float, int]], ts: fm.Timestamp, stamp: int
    ) -> fm.SceneEntity:
        """The targets and links of the formation as one entity; logs ``/formation``."""
        assert self._formation is not None
        positions = {r: (x, y) for r, (x, y, _) in robots.items()}
        targets = formations.targets(self._formation, positions)
        d = 2 * self._radius
        discs = [
            fm.CylinderPrimitive(
                pose=fm.Pose(position=fm.Vector3(x=x, y=y, z=0.001)),
                size=fm.Vector3(x=d, y=d, z=0.002),
                bottom_scale=1.0,
                top_scale=1.0,
                color=_color(TARGET_COLOR, a=0.5),
            )
            for x, y in targets.values()
        ]
        points = []
        for fid, ref in zip(self._formation.ids, self._formation.follow, strict=True):
            if fid in positions and ref in positions:
                for x, y in (positions[ref], positions[fid]):
                    points.append(fm.Point3(x=x, y=y, z=self._radius))
        links = fm.LinePrimitive(
            type=fm.LinePrimitiveLineType.LineList,
            thickness=0.005,
            points=points,
            color=_color(LINK_COLOR, a=1.0),
        )
        errors = formation_errors(self._formation, positions)
        if errors:
            values = list(errors.values())
            row = {"mean_m": sum(values) / len(values), "max_m": max(values)}
            self._errors.log(json.dumps(row | {"followers": errors}), log_time=stamp)
        return fm.SceneEntity(
            timestamp=ts, frame_id="world", id="formation", cylinders=discs, lines=[links]
        )

    def close(self) -> None:
        """Write what is queued and the last latency window, then finish the file (summary
        and index)."""
        if self._closed:
            return
        self._closed = True
        self.pump()
        self._sub.undeclare()
        self._write_latency()  # the last, partial window
        if self._writer is not None:
            self._writer.close()
        if self.server is not None:
            self.server.stop()


LOW_NICE = 10
"""The nice value ``--priority low`` adds."""


def lower_priority(priority: str) -> None:
    """Lower this process's CPU priority (before its Zenoh session, whose threads inherit it):
    ``idle`` puts it under Linux's SCHED_IDLE policy (it runs only when no normal process
    wants the CPU, and a robot's process that wakes takes the CPU from it at once), ``low``
    adds :data:`LOW_NICE` to its nice value, ``normal`` does nothing. A system that refuses is
    logged, not an error (recording then competes with control at normal priority)."""
    try:
        if priority == "idle":
            os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
        elif priority == "low":
            os.nice(LOW_NICE)
    except (OSError, AttributeError) as exc:  # AttributeError: no SCHED_IDLE (not Linux)
        log.warning("could not lower the recorder's priority (%s): %s", priority, exc)


def recorded_formation(cfg: RecordConfig) -> Formation | None:
    """The formation ``cfg`` names (``--formation``, ``--followers``, ``--spacing``, its slots
    taken as ``--slot-ids`` says), or None.

    Raises:
        ConfigError: a formation that does not resolve (an unknown name, a bad file).
    """
    if not cfg.formation:
        return None
    if cfg.formation in formations.BUILTIN and cfg.followers < 1:
        raise ConfigError(f"--formation {cfg.formation} needs --followers N (N >= 1)")
    form = formations.resolve(cfg.formation, cfg.followers, cfg.spacing, cfg.leader)
    return formations.with_slots(form, cfg.slot_ids) if cfg.slot_ids else form


def part_path(out: str, part: int) -> Path:
    """The file of part ``part`` of the recording named ``out``: ``out`` itself for part 0,
    else ``<stem>.<part><suffix>`` beside it (``run.mcap`` -> ``run.2.mcap``), what a
    recorder restarted after a crash writes, leaving the earlier parts intact."""
    path = Path(out)
    return path if part == 0 else path.with_name(f"{path.stem}.{part}{path.suffix or '.mcap'}")


def run_recorder(
    bus: Bus,
    cfg: RecordConfig,
    stop: threading.Event,
    *,
    robot_radius: float = 0.0365,
    arena: ArenaConfig | None = None,
    pixels: PixelMap | None = None,
    on_pump: Callable[[RecordStats], None] | None = None,
) -> RecordStats:
    """Record the fleet of ``bus`` into ``cfg.out`` and/or serve it on ``cfg.view`` until
    ``stop`` is set or ``cfg.duration`` has passed; the file is finished on return.
    ``arena``: its size and obstacles as drawn; ``pixels``: the camera's calibration (the
    caller loads ``cfg.calibration``); ``on_pump`` is called after each pump (a process's
    status)."""
    arena = arena or ArenaConfig()
    obstacles = tuple(parse_obstacles(arena.obstacles)) if arena.obstacles else ()
    end = time.monotonic() + cfg.duration if cfg.duration else math.inf
    with Recorder(
        bus,
        part_path(cfg.out, cfg.part) if cfg.out else None,
        view=cfg.view,
        scene_hz=cfg.scene_hz,
        robot_radius=robot_radius,
        arena=(arena.arena_width, arena.arena_height),
        leader=cfg.leader,
        formation=recorded_formation(cfg),
        obstacles=obstacles,
        pixels=pixels,
    ) as rec:
        while not stop.is_set() and time.monotonic() < end:
            rec.pump()
            if on_pump is not None:
                on_pump(rec.stats)
            stop.wait(PUMP_S)
    return rec.stats
