"""The message bus: typed publishers and latest-value subscriptions over Eclipse Zenoh.

One :class:`Bus` per process, used as a context manager: it opens the Zenoh session, declares the
process's liveliness token ``alive/<role>/<id>``, and on exit undeclares everything and closes the
session (one shutdown path; a process must leave the ``with`` block before it exits).

Subscriptions never block: each subscriber's callback only decodes the payload and appends it to
a bounded queue (oldest overwritten) that the process drains with ``poll()``/``drain()`` from its
own loop; no Zenoh call and no user code runs inside Zenoh's threads. A payload that fails
:func:`swarm.messages.decode`, or that was sent (its ``t``) more than ``max_clock_skew`` ahead of
this process's clock or more than ``max_message_age`` ago, is dropped and counted in
:attr:`Bus.stats`; it never reaches the caller and never displaces a valid message.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

import zenoh

from swarm.config import BusConfig
from swarm.keys import Keys, last_part
from swarm.messages import (
    Experience,
    Frame,
    Log,
    Message,
    MessageError,
    Status,
    decode,
    encode,
    wire_encoding,
)
from swarm.security.acl import AclError, identity_of
from swarm.security.profile import Profile, ProfileError

log = logging.getLogger(__name__)

M = TypeVar("M", bound=Message)


class BusError(RuntimeError):
    """The Zenoh session could not be opened or used."""


def zenoh_config(cfg: BusConfig, identity: str = "") -> zenoh.Config:
    """Build a Zenoh config: the optional file first, then the explicit options on top.

    With ``cfg.secure`` the file is the profile's config of ``identity`` (its certificate, and
    the router's access control), with the certificate paths resolved under the profile as it is
    now. Multicast scouting is off unless ``cfg.multicast``: processes connect to explicit
    endpoints.
    """
    path, what = cfg.zenoh_config, "--zenoh-config"
    secure: dict[str, Any] = {}
    if cfg.secure:
        try:
            profile = Profile.load(cfg.secure, cfg.fleet)
            path, what = str(profile.files_of(identity)[2]), "--secure"
            secure = profile.settings(identity, router=cfg.mode == "router")
        except ProfileError as exc:
            raise BusError(str(exc)) from None
    try:
        conf = zenoh.Config.from_file(path) if path else zenoh.Config()
        for key, value in secure.items():
            conf.insert_json5(key, json.dumps(value))
    except Exception as exc:  # zenoh raises ZError and OSError-like errors
        raise BusError(f"{what} {path}: {exc}") from None
    conf.insert_json5("mode", json.dumps(cfg.mode))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(cfg.multicast))
    conf.insert_json5("transport/link/rx/max_message_size", json.dumps(cfg.max_message_size))
    conf.insert_json5("transport/shared_memory/enabled", json.dumps(cfg.shared_memory))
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
    """Per-family counts of received, sent and dropped messages of one process (thread-safe)."""

    received: Counter[str] = field(default_factory=Counter)
    dropped: Counter[str] = field(default_factory=Counter)
    sent: Counter[str] = field(default_factory=Counter)
    clock: Counter[str] = field(default_factory=Counter)
    """Of the dropped: sent too far ahead of this clock, or too long ago."""
    last_error: str = ""
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def count_received(self, family: str) -> None:
        with self._lock:
            self.received[family] += 1

    def count_sent(self, family: str) -> None:
        with self._lock:
            self.sent[family] += 1

    def count_dropped(self, family: str, error: str = "") -> int:
        """Count one dropped message of ``family``; return that family's total."""
        with self._lock:
            self.dropped[family] += 1
            if error:
                self.last_error = error
            return self.dropped[family]

    def count_clock(self, family: str, error: str) -> int:
        """Count one message of ``family`` dropped for its send time; return the family's drops."""
        with self._lock:
            self.clock[family] += 1
        return self.count_dropped(family, error)

    def counters(self) -> dict[str, float]:
        """Flat counters for a status message: rx, tx, dropped, dropped_<family>, dropped_clock."""
        with self._lock:
            return self._counters()

    def _counters(self) -> dict[str, float]:
        out: dict[str, float] = {
            "rx": float(sum(self.received.values())),
            "tx": float(sum(self.sent.values())),
            "dropped": float(sum(self.dropped.values())),
            "dropped_clock": float(sum(self.clock.values())),
        }
        for family, n in self.dropped.items():
            out[f"dropped_{family}"] = float(n)
        return out


class Publisher(Generic[M]):
    """Publishes messages of one type on one key, stamping ``seq`` and ``t``; every payload
    carries the Zenoh encoding of its type (:func:`~swarm.messages.wire_encoding`).

    ``express``: each message leaves in a batch of its own (the default: a lone message at the
    lowest latency); False lets Zenoh batch a burst (a message per robot at once), which would
    otherwise overflow a router's queue. ``high_priority``: Zenoh's ``DATA_HIGH`` instead of
    ``DATA``, so that the message passes a link congested by data (statuses, which tell a
    process alive).
    """

    def __init__(
        self,
        bus: Bus,
        key: str,
        cls: type[M],
        *,
        express: bool = True,
        high_priority: bool = False,
    ) -> None:
        self.key = key
        self.cls = cls
        self._bus = bus
        self._seq = 0
        self._pub = bus.session.declare_publisher(
            key,
            express=express,
            encoding=zenoh.Encoding(wire_encoding(cls)),
            priority=zenoh.Priority.DATA_HIGH if high_priority else zenoh.Priority.DATA,
        )

    def send(self, **fields: Any) -> M:
        """Build a message from ``fields`` (header added), publish it and return it."""
        msg = self.cls(seq=self._seq, t=time.time(), **fields)
        self._seq += 1
        self._pub.put(encode(msg))
        self._bus.stats.count_sent(self.cls.family)
        return msg

    def undeclare(self) -> None:
        self._pub.undeclare()


def check_addressing(key: str, msg: Message) -> None:
    """Raise :class:`MessageError` unless the message belongs to the key it arrived on.

    A robot-keyed message (``.../<family>/<robot>``) must name that robot; a status message
    (``.../status/<role>/<id>``) that role and id; a frame (``.../camera/<cam>``) that camera;
    an experience batch (``.../experience/<actor>``) that actor.
    """
    parts = key.split("/")
    robot = getattr(msg, "robot", None)
    if isinstance(msg, Frame) and parts[-1] != msg.cam:
        raise MessageError(f"{key}: frame of camera {msg.cam!r} on another camera's key")
    if isinstance(msg, Experience) and parts[-1] != msg.actor:
        raise MessageError(f"{key}: experience of actor {msg.actor!r} on another actor's key")
    if isinstance(msg, Status | Log):
        if parts[-2:] != [msg.role, msg.id]:
            raise MessageError(f"{key}: {msg.family} of {msg.role}/{msg.id} on another key")
    elif robot is not None and parts[-1] != robot:
        raise MessageError(f"{key}: message for robot {robot!r} on another robot's key")


class Subscription(Generic[M]):
    """A non-blocking subscription on a key expression, drained by :meth:`drain`.

    Each sample is decoded as it arrives (on Zenoh's callback thread, which does nothing else):
    a malformed one is counted and dropped there, so it can never displace a valid message.
    Valid messages wait in a queue of ``capacity`` (the oldest overwritten when full): with
    capacity 1 it is a latest-value subscription.
    """

    def __init__(
        self,
        bus: Bus,
        key: str,
        cls: type[M],
        capacity: int,
        on_message: Callable[[str, M], None] | None = None,
    ) -> None:
        self.key = key
        self._on_message = on_message
        self.cls = cls
        self._stats = bus.stats
        self._skew = bus.cfg.max_clock_skew
        self._max_age = bus.cfg.max_message_age
        self._lock = threading.Lock()
        self._queue: deque[tuple[str, M]] = deque(maxlen=capacity)
        self.overwritten = 0
        """Valid messages pushed out of a full queue before a drain (capacity > 1 only)."""
        self._sub = bus.session.declare_subscriber(key, self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        family = self.cls.family
        key = str(sample.key_expr)
        try:
            msg = decode(self.cls, sample.payload.to_bytes())
            check_addressing(key, msg)
        except MessageError as exc:
            n = self._stats.count_dropped(family, str(exc))
            if n <= 3 or n % 100 == 0:
                log.warning("dropped a malformed %s message (%d so far): %s", family, n, exc)
            return
        ahead = msg.t - time.time()
        if ahead > self._skew or -ahead > self._max_age:
            when = f"{ahead:.3f} s ahead of" if ahead > 0 else f"{-ahead:.3f} s behind"
            n = self._stats.count_clock(family, f"{key}: sent {when} this clock")
            if n <= 3 or n % 100 == 0:
                log.warning("dropped a %s message sent %s this clock (%d so far)", family, when, n)
            return
        self._stats.count_received(family)
        with self._lock:
            if len(self._queue) == self._queue.maxlen and self._queue.maxlen > 1:
                self.overwritten += 1
            self._queue.append((key, msg))
        if self._on_message is not None:
            try:
                self._on_message(key, msg)
            except Exception:  # a handler's bug must not reach Zenoh's thread
                log.exception("handler of %s failed", key)

    def drain(self) -> list[tuple[str, M]]:
        """Every ``(key, message)`` received since the last drain, oldest first."""
        with self._lock:
            items = list(self._queue)
            self._queue.clear()
        return items

    def poll(self) -> M | None:
        """The newest valid message received since the last call, or None."""
        items = self.drain()
        return items[-1][1] if items else None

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

    @property
    def identity(self) -> str:
        """The certificate identity of this process under ``--secure`` (``""`` without)."""
        if not self.cfg.secure:
            return ""
        try:
            return identity_of(self.role, self.ident)
        except AclError as exc:
            raise BusError(str(exc)) from None

    def open(self) -> None:
        """Open the session and declare ``alive/<role>/<id>``."""
        conf = zenoh_config(self.cfg, self.identity)
        try:
            self._session = zenoh.open(conf)
        except Exception as exc:
            where = ",".join(self.cfg.connect or self.cfg.listen) or "(no endpoint)"
            who = f" as {self.identity}" if self.cfg.secure else ""
            raise BusError(
                f"cannot open a Zenoh {self.cfg.mode} session at {where}{who}: {exc}"
            ) from None
        self._token = self.session.liveliness().declare_token(
            self.keys.alive(self.role, self.ident)
        )

    def publisher(
        self, key: str, cls: type[M], *, express: bool = True, high_priority: bool = False
    ) -> Publisher[M]:
        """Declare a typed publisher on ``key`` (see :class:`Publisher`)."""
        pub = Publisher(self, key, cls, express=express, high_priority=high_priority)
        self._declared.append(pub)
        return pub

    def latest(
        self, key: str, cls: type[M], on_message: Callable[[str, M], None] | None = None
    ) -> Subscription[M]:
        """Latest-value subscription: only the newest sample waits.

        ``on_message(key, msg)``, if given, is called with each valid message on Zenoh's
        callback thread: it must not block nor call Zenoh (hand the message on and return).
        """
        return self.subscribe(key, cls, capacity=1, on_message=on_message)

    def subscribe(
        self,
        key: str,
        cls: type[M],
        capacity: int = 1024,
        on_message: Callable[[str, M], None] | None = None,
    ) -> Subscription[M]:
        """Subscription keeping up to ``capacity`` samples between drains (see :meth:`latest`
        for ``on_message``)."""
        sub = Subscription(self, key, cls, capacity, on_message)
        self._declared.append(sub)
        return sub

    def watch_liveliness(self, key: str) -> LivelinessWatch:
        """Track which liveliness tokens matching ``key`` are alive (history included)."""
        watch = LivelinessWatch(self.session, key)
        self._declared.append(watch)
        return watch

    def live_ids(self, role: str, timeout: float = 2.0) -> set[str]:
        """Ids of the processes of ``role`` whose liveliness tokens are up now (one query)."""
        replies = self.session.liveliness().get(self.keys.alive(role, "*"), timeout=timeout)
        return {last_part(str(r.ok.key_expr)) for r in replies if r.ok is not None}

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
