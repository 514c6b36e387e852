"""The message bus: typed publishers and latest-value subscriptions over Eclipse Zenoh.

One :class:`Bus` per process, used as a context manager: it opens the Zenoh session, declares the
process's liveliness token ``alive/<role>/<id>``, and on exit undeclares everything and closes the
session (one shutdown path; a process must leave the ``with`` block before it exits).

Subscriptions never block and never run user code inside Zenoh's threads: every subscriber is a
bounded ring channel (oldest samples are overwritten) that the process drains with ``poll()`` from
its own loop. A payload that fails :func:`swarm.messages.decode` is dropped and counted in
:attr:`Bus.stats`; it never reaches the caller.
"""

from __future__ import annotations

import json
import logging
import time
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

import zenoh

from swarm.config import BusConfig
from swarm.keys import Keys
from swarm.messages import Message, MessageError, decode, encode

log = logging.getLogger(__name__)

M = TypeVar("M", bound=Message)


class BusError(RuntimeError):
    """The Zenoh session could not be opened or used."""


def zenoh_config(cfg: BusConfig) -> zenoh.Config:
    """Build a Zenoh config: the optional file first, then the explicit options on top.

    Multicast scouting is off unless ``cfg.multicast``: processes connect to explicit endpoints.
    """
    try:
        conf = zenoh.Config.from_file(cfg.zenoh_config) if cfg.zenoh_config else zenoh.Config()
    except Exception as exc:  # zenoh raises ZError and OSError-like errors
        raise BusError(f"--zenoh-config {cfg.zenoh_config}: {exc}") from None
    conf.insert_json5("mode", json.dumps(cfg.mode))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(cfg.multicast))
    if cfg.mode == "router":
        # Read-only admin space: lets `swarm inspect` and the tests list who subscribes to what.
        conf.insert_json5("adminspace/enabled", "true")
        conf.insert_json5("adminspace/permissions/read", "true")
    if cfg.connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(cfg.connect)))
    if cfg.listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(cfg.listen)))
    return conf


@dataclass
class BusStats:
    """Per-family counts of received and dropped messages of one process."""

    received: Counter[str] = field(default_factory=Counter)
    dropped: Counter[str] = field(default_factory=Counter)
    sent: Counter[str] = field(default_factory=Counter)
    last_error: str = ""

    def counters(self) -> dict[str, float]:
        """Flat counters for a status message: rx, tx, dropped, dropped_<family>."""
        out: dict[str, float] = {
            "rx": float(sum(self.received.values())),
            "tx": float(sum(self.sent.values())),
            "dropped": float(sum(self.dropped.values())),
        }
        for family, n in self.dropped.items():
            out[f"dropped_{family}"] = float(n)
        return out


class Publisher(Generic[M]):
    """Publishes messages of one type on one key, stamping ``seq`` and ``t``."""

    def __init__(self, bus: Bus, key: str, cls: type[M], *, express: bool = True) -> None:
        self.key = key
        self.cls = cls
        self._bus = bus
        self._seq = 0
        self._pub = bus.session.declare_publisher(key, express=express)

    def send(self, **fields: Any) -> M:
        """Build a message from ``fields`` (header added), publish it and return it."""
        msg = self.cls(seq=self._seq, t=time.time(), **fields)
        self._seq += 1
        self._pub.put(encode(msg))
        self._bus.stats.sent[self.cls.family] += 1
        return msg

    def undeclare(self) -> None:
        self._pub.undeclare()


class Subscription(Generic[M]):
    """A non-blocking subscription on a key expression, drained by :meth:`drain`.

    Samples wait in a ring of ``capacity`` (the oldest overwritten when full): with capacity 1
    it is a latest-value subscription.
    """

    def __init__(self, bus: Bus, key: str, cls: type[M], capacity: int) -> None:
        self.key = key
        self.cls = cls
        self._bus = bus
        self._sub = bus.session.declare_subscriber(key, zenoh.handlers.RingChannel(capacity))

    def drain(self) -> Iterator[tuple[str, M]]:
        """Yield ``(key, message)`` for every valid sample received since the last drain."""
        stats = self._bus.stats
        family = self.cls.family
        while True:
            sample = self._sub.try_recv()
            if sample is None:
                return
            stats.received[family] += 1
            try:
                msg = decode(self.cls, sample.payload.to_bytes())
            except MessageError as exc:
                stats.dropped[family] += 1
                if stats.dropped[family] <= 3 or stats.dropped[family] % 100 == 0:
                    log.warning("dropped a malformed %s message: %s", family, exc)
                stats.last_error = str(exc)
                continue
            yield str(sample.key_expr), msg

    def poll(self) -> M | None:
        """The newest valid message received since the last call, or None."""
        newest: M | None = None
        for _, msg in self.drain():
            newest = msg
        return newest

    def poll_by_key(self) -> dict[str, M]:
        """The newest valid message of each key received since the last call."""
        return dict(self.drain())

    def undeclare(self) -> None:
        self._sub.undeclare()


class Bus:
    """One process's Zenoh session with its liveliness token; use as a context manager."""

    def __init__(self, cfg: BusConfig, role: str, ident: str) -> None:
        self.cfg = cfg
        self.role = role
        self.ident = ident
        self.keys = Keys(cfg.fleet)
        self.stats = BusStats()
        self._session: zenoh.Session | None = None
        self._token: Any = None
        self._declared: list[Any] = []

    @property
    def session(self) -> zenoh.Session:
        """The open Zenoh session (raises if the bus is not open)."""
        if self._session is None:
            raise BusError("bus is not open")
        return self._session

    def __enter__(self) -> Bus:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def open(self) -> None:
        """Open the session and declare ``alive/<role>/<id>``."""
        conf = zenoh_config(self.cfg)
        try:
            self._session = zenoh.open(conf)
        except Exception as exc:
            where = ",".join(self.cfg.connect or self.cfg.listen) or "(no endpoint)"
            raise BusError(f"cannot open a Zenoh {self.cfg.mode} session at {where}: {exc}") from None
        self._token = self.session.liveliness().declare_token(
            self.keys.alive(self.role, self.ident)
        )

    def publisher(self, key: str, cls: type[M], *, express: bool = True) -> Publisher[M]:
        """Declare a typed publisher on ``key``."""
        pub = Publisher(self, key, cls, express=express)
        self._declared.append(pub)
        return pub

    def latest(self, key: str, cls: type[M]) -> Subscription[M]:
        """Latest-value subscription: only the newest sample waits."""
        return self.subscribe(key, cls, capacity=1)

    def subscribe(self, key: str, cls: type[M], capacity: int = 1024) -> Subscription[M]:
        """Subscription keeping up to ``capacity`` samples between drains."""
        sub = Subscription(self, key, cls, capacity)
        self._declared.append(sub)
        return sub

    def watch_liveliness(self, key: str) -> LivelinessWatch:
        """Track which liveliness tokens matching ``key`` are alive (history included)."""
        watch = LivelinessWatch(self.session, key)
        self._declared.append(watch)
        return watch

    def close(self) -> None:
        """Undeclare everything and close the session; safe to call twice."""
        if self._session is None:
            return
        for item in reversed(self._declared):
            try:
                item.undeclare()
            except Exception as exc:  # pragma: no cover - best effort on shutdown
                log.debug("undeclare failed: %s", exc)
        self._declared.clear()
        if self._token is not None:
            try:
                self._token.undeclare()
            except Exception as exc:  # pragma: no cover
                log.debug("token undeclare failed: %s", exc)
            self._token = None
        session, self._session = self._session, None
        session.close()


class LivelinessWatch:
    """The set of live tokens under a key expression, updated by :meth:`poll`."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self.alive: set[str] = set()
        self.ever: set[str] = set()
        self._sub = session.liveliness().declare_subscriber(
            key, history=True, handler=zenoh.handlers.RingChannel(4096)
        )

    def poll(self) -> list[tuple[str, bool]]:
        """Apply and return the changes since the last call: ``(key, alive)`` pairs."""
        changes: list[tuple[str, bool]] = []
        while True:
            sample = self._sub.try_recv()
            if sample is None:
                return changes
            key = str(sample.key_expr)
            up = sample.kind == zenoh.SampleKind.PUT
            if up:
                self.alive.add(key)
                self.ever.add(key)
            else:
                self.alive.discard(key)
            changes.append((key, up))

    def undeclare(self) -> None:
        self._sub.undeclare()
