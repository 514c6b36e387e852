"""``swarm replay``: a recording of ``swarm record`` republished on Zenoh, at its pace or faster.

Each JSON message of the recording (topic ``/swarm/<fleet>/<key>``, the message's wire map) is
rebuilt into its message type and validated (:func:`swarm.messages.from_wire`), then published
on the same key under this bus's fleet, in the order and at the pace it was recorded (``speed``
times faster). Every time in it (``t``, ``stamp``, ``source_stamp``) is moved to the replay's
clock: ``now + (x - first) / speed``, where ``first`` is the recording's first send time, so
that receivers, which drop stale messages, take the replay as live. A camera frame is rebuilt
from its JSON and its JPEG image (``/<key>/image``). The scene and anything that does not
validate are skipped (counted).
"""

from __future__ import annotations

import json
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh
from mcap.reader import make_reader

from swarm.bus import Bus
from swarm.config import ReplayConfig
from swarm.messages import (
    Frame,
    Message,
    MessageError,
    encode,
    from_wire,
    wire_encoding,
)
from swarm.runtime.record import FAMILIES, family_of

SHIFTED = ("t", "stamp", "source_stamp")
"""The fields that hold a time of the recording [s, Unix epoch]."""


@dataclass
class ReplayStats:
    """Counts of one replay."""

    published: int = 0
    skipped: int = 0
    """messages of the recording that were not republished (invalid, or another family)"""
    by_family: dict[str, int] = field(default_factory=dict)


def wire_of(data: dict[str, Any], clock: Any) -> dict[str, Any]:
    """The wire map of a recorded message's JSON ``data`` (:func:`~swarm.runtime.record.
    wire_json`), its times mapped by ``clock``."""
    out = {k: v for k, v in data.items() if k != "family"}
    for k in SHIFTED:
        if out.get(k) is not None:
            out[k] = clock(out[k])
    return out


def replay(
    bus: Bus, path: str | Path, cfg: ReplayConfig, stop: threading.Event | None = None
) -> ReplayStats:
    """Republish the recording ``path`` on ``bus`` (see the module docstring) until its end or
    ``stop``; the counts."""
    stop = stop if stop is not None else threading.Event()
    stats = ReplayStats()
    wanted = set(cfg.families)
    pubs: dict[str, zenoh.Publisher] = {}
    pending: dict[str, tuple[dict[str, Any], int]] = {}  # camera key -> (frame JSON, log time)
    first: float | None = None
    start = time.time()

    def clock(x: float) -> float:
        assert first is not None
        return start + (x - first) / cfg.speed

    def publish(key: str, msg: Message, family: str) -> None:
        pub = pubs.get(key)
        if pub is None:
            encoding = zenoh.Encoding(wire_encoding(type(msg)))
            pub = bus.session.declare_publisher(key, express=False, encoding=encoding)
            pubs[key] = pub
        pub.put(encode(msg))
        stats.published += 1
        stats.by_family[family] = stats.by_family.get(family, 0) + 1

    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=True):
            if stop.is_set():
                break
            topic = channel.topic
            image = topic.endswith("/image")
            parts = topic.lstrip("/").split("/")
            if len(parts) < 3 or parts[0] != "swarm":
                continue  # the scene
            recorded_root = "/".join(parts[:2])
            key = "/".join(parts[: -1 if image else None])
            family = family_of(recorded_root, key)
            if family is None:
                continue
            if wanted and family not in wanted:
                stats.skipped += 1
                continue
            live_key = bus.keys.root + key[len(recorded_root) :]
            if first is None:
                first = message.log_time / 1e9
            due = clock(message.log_time / 1e9)
            while not stop.is_set() and (wait := due - time.time()) > 0:
                stop.wait(min(wait, 0.1))
            try:
                if image:
                    meta = pending.pop(key, None)
                    if meta is None or meta[1] != message.log_time:
                        raise MessageError(f"{key}: an image without its frame")
                    msg: Message = _frame(meta[0], message.data, clock)
                else:
                    data = json.loads(message.data)
                    if FAMILIES[family] is Frame:
                        pending[key] = (data, message.log_time)
                        continue
                    msg = from_wire(FAMILIES[family], wire_of(data, clock))
            except (MessageError, ValueError, KeyError, TypeError):
                stats.skipped += 1
                continue
            publish(live_key, msg, family)
    for pub in pubs.values():
        pub.undeclare()
    return stats


def _frame(meta: dict[str, Any], image_record: bytes, clock: Any) -> Frame:
    """A camera frame from its recorded JSON and its CompressedImage record (JPEG)."""
    wire = wire_of(meta, clock)
    wire.update(encoding="jpeg", data=compressed_image_data(image_record))
    return from_wire(Frame, wire)


def _varint(buf: bytes, i: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        if i >= len(buf) or shift > 63:
            raise ValueError("truncated protobuf varint")
        b = buf[i]
        i += 1
        value |= (b & 0x7F) << shift
        shift += 7
        if not b & 0x80:
            return value, i


def compressed_image_data(record: bytes) -> bytes:
    """The ``data`` field (number 2, the image bytes) of a protobuf ``foxglove.CompressedImage``
    (the foxglove SDK writes it; its Python package encodes, but does not decode)."""
    i = 0
    while i < len(record):
        key, i = _varint(record, i)
        number, kind = key >> 3, key & 7
        if kind == 0:
            _, i = _varint(record, i)
        elif kind == 2:
            n, i = _varint(record, i)
            if i + n > len(record):
                raise ValueError("truncated protobuf field")
            if number == 2:
                return record[i : i + n]
            i += n
        elif kind in (1, 5):
            i += 8 if kind == 1 else 4
        else:
            raise ValueError(f"protobuf wire type {kind} not expected")
    raise ValueError("a CompressedImage without data")
