"""Hostile input for a live fleet: every key some process subscribes to, with payloads it must drop.

``swarm fuzz`` reads from the router's admin space who subscribes to what
(:func:`swarm.runtime.introspect.subscriptions`), makes concrete keys from those key expressions
(a wildcard becomes an unknown id and, for robot keys, each robot of the run), and publishes on
them, round robin, payloads of each :data:`CASES` kind. Every one of them is something a process
must refuse: bytes that are not msgpack, a valid message cut short, one past the size limit, a
field of the wrong type, NaN and infinities, nesting 200 deep, arrays far past their limits, a
send time a day ahead or behind, a message for an unknown robot or for another robot than its key,
a wrong schema version, a message of another family. Nothing here is a well-formed message a
controller should act on, so a fuzzed run must behave exactly as an unfuzzed one, and each process
must count each payload it got as dropped: :class:`FuzzReport` says how many went to which key
and which process should have counted them.

Only fuzz a fleet of your own: the messages go wherever the router sends them.
"""

from __future__ import annotations

import math
import os
import random
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import msgpack
import zenoh

from swarm.bus import Bus
from swarm.config import ConfigError, opt
from swarm.keys import Keys
from swarm.messages import (
    MAX_ENTRIES,
    MAX_LATENCY_SAMPLES,
    MAX_MESSAGE_BYTES,
    Cmd,
    Experience,
    Frame,
    Led,
    Message,
    Params,
    Pose,
    Sense,
    Status,
    Stop,
    Truth,
    encode,
    entry,
)
from swarm.runtime.introspect import subscriptions

CASES = (
    "random_bytes",
    "truncated",
    "oversized",
    "wrong_type",
    "non_finite",
    "deep_nesting",
    "huge_array",
    "future_stamp",
    "past_stamp",
    "unknown_robot",
    "misaddressed",
    "bad_version",
    "other_family",
)
"""Kinds of hostile payload, in the order they are sent."""

UNKNOWN = "fuzz-unknown"
"""The id a wildcard becomes: no robot, actor or process of a run is called this."""

ROBOT_FAMILIES = ("truth", "pose", "sense", "cmd", "led", "hw/cmd", "hw/led")
"""Key families whose last chunk is a robot id (where an unknown robot id means something)."""


@dataclass(frozen=True)
class FuzzConfig:
    """``swarm fuzz``: how long, how fast and from which seed."""

    duration: float = opt(10.0, "fuzz for this long [s]")
    rate_hz: float = opt(100.0, "payloads per second, over all keys together [Hz]")
    seed: int = opt(0, "seed of the payloads")
    report: str = opt("", "write the JSON report here (default: print it)")
    settle: float = opt(1.0, "wait this long for the subscriptions to be known [s]")

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ConfigError(f"--duration must be positive, got {self.duration}")
        if not (math.isfinite(self.rate_hz) and 0 < self.rate_hz <= 10_000):
            raise ConfigError(f"--rate-hz must be in (0, 10000], got {self.rate_hz}")
        if not (math.isfinite(self.settle) and self.settle >= 0):
            raise ConfigError(f"--settle must be >= 0, got {self.settle}")


@dataclass
class FuzzTarget:
    """One concrete key to fuzz and the processes whose subscriptions match it."""

    key: str
    cls: type[Message]
    subscribers: list[str]
    """``"<role>/<id>"`` of each matching subscription (a process twice if it has two)."""


@dataclass
class FuzzReport:
    """What was sent where, and what each process should have dropped."""

    sent: dict[str, Counter[str]] = field(default_factory=dict)
    """Per key, payloads sent per case."""
    expected_drops: Counter[str] = field(default_factory=Counter)
    """Per process, payloads it received (each one it must count as dropped)."""

    def to_json(self) -> dict[str, Any]:
        return {
            "cases": list(CASES),
            "sent": {k: dict(v) for k, v in sorted(self.sent.items())},
            "sent_total": sum(sum(v.values()) for v in self.sent.values()),
            "expected_drops": dict(sorted(self.expected_drops.items())),
        }


def family_of(keys: Keys, key: str) -> type[Message] | None:
    """The message class carried on ``key`` of the fleet, None for a key of no family."""
    rel = key.removeprefix(keys.root + "/").split("/")
    head = rel[0]
    if head == "hw" and len(rel) == 3:
        return {"cmd": Cmd, "led": Led}.get(rel[1])
    if head == "train" and len(rel) >= 3:
        return {"experience": Experience, "params": Params}.get(rel[2])
    if head == "stop" and len(rel) == 1:
        return Stop
    if head == "status" and len(rel) == 3:
        return Status
    if len(rel) != 2:
        return None
    families: dict[str, type[Message]] = {
        "truth": Truth,
        "pose": Pose,
        "sense": Sense,
        "cmd": Cmd,
        "led": Led,
        "camera": Frame,
    }
    return families.get(head)


def targets(subs: dict[str, set[str]], keys: Keys, exclude: str = "") -> list[FuzzTarget]:
    """Concrete keys to fuzz for the subscriptions ``subs`` (``{process: {key exprs}}``).

    A wildcard chunk becomes :data:`UNKNOWN`; the last chunk of a robot key also becomes each
    robot of the run (the ids of its leader and follower processes), and of an experience key
    each actor's. ``exclude`` names the fuzzer's own process.
    """
    robots = sorted(
        p.split("/", 1)[1] for p in subs if p.split("/", 1)[0] in ("leader", "follower")
    )
    actors = sorted(p.split("/", 1)[1] for p in subs if p.startswith("actor/"))
    concrete: set[str] = set()
    for proc, exprs in subs.items():
        if proc == exclude:
            continue
        for expr in exprs:
            if not expr.startswith(keys.root + "/"):
                continue
            base = "/".join(UNKNOWN if c in ("*", "**") else c for c in expr.split("/"))
            concrete.add(base)
            if expr.endswith("/*"):
                stem = expr[:-2]
                cls = family_of(keys, base)
                ids = actors if cls is Experience else robots if _robot_key(keys, base) else []
                concrete.update(f"{stem}/{i}" for i in ids)
    out = []
    for key in sorted(concrete):
        cls = family_of(keys, key)
        if cls is None:
            continue
        ke = zenoh.KeyExpr(key)
        who = [
            p
            for p, exprs in sorted(subs.items())
            if p != exclude
            for e in sorted(exprs)
            if zenoh.KeyExpr(e).intersects(ke)
        ]
        if who:
            out.append(FuzzTarget(key, cls, who))
    return out


def _robot_key(keys: Keys, key: str) -> bool:
    rel = key.removeprefix(keys.root + "/")
    return any(
        rel.startswith(f + "/") and rel.count("/") == f.count("/") + 1 for f in ROBOT_FAMILIES
    )


def template(cls: type[Message], key: str, now: float) -> Message:
    """A valid message of ``cls`` for ``key`` (its robot, camera or process), sent at ``now``."""
    last = key.rsplit("/", 1)[-1]
    h: dict[str, Any] = {"seq": 1, "t": now}
    if cls is Truth:
        return Truth(**h, robot=last, x=1.0, y=1.0, vx=0.0, vy=0.0, sim_time=1.0)
    if cls is Pose:
        return Pose(**h, robot=last, x=1.0, y=1.0, vx=0.0, vy=0.0, stamp=now)
    if cls is Sense:
        return Sense(**h, robot=last, stamp=now, entries=(entry("leader", 0.0, 0.3, leader=True),))
    if cls is Cmd:
        return Cmd(**h, robot=last, vx=0.0, vy=0.0, source_stamp=None)
    if cls is Led:
        return Led(**h, robot=last, r=0, g=0, b=0, brightness=0.0)
    if cls is Stop:
        return Stop(**h, engaged=False, reason="fuzz")
    if cls is Status:
        role, ident = key.rsplit("/", 2)[-2:]
        return Status(
            **h, role=role, id=ident, state="running", counters={}, mode=None, latency_ms=()
        )
    if cls is Frame:
        return Frame(
            **h,
            cam=last,
            index=0,
            stamp=now,
            width=2,
            height=2,
            channels=1,
            encoding="raw",
            data=b"\x00" * 4,
        )
    if cls is Params:
        return Params(**h, version=0, **Params.pack({}), refused=())
    import numpy as np

    n = 2
    arrays = {
        "obs": np.zeros((n, 4)),
        "action": np.zeros(n, dtype=np.int64),
        "reward": np.zeros(n),
        "next_obs": np.zeros((n, 4)),
        "discount": np.ones(n),
        "priority": np.ones(n),
    }
    return Experience(
        **h,
        actor=last,
        **Experience.pack(arrays),
        params_version=-1,
        env_steps=n,
        episodes=0,
        epsilon=0.1,
        success_rate=0.0,
        instance="fuzz",
        terms="{}",
    )


def _wire(msg: Message) -> dict[str, Any]:
    data: dict[str, Any] = msgpack.unpackb(encode(msg), raw=False)
    return data


def _pack(data: Any) -> bytes:
    out: bytes = msgpack.packb(data, use_bin_type=True)
    return out


def _field(data: dict[str, Any], kind: type, rng: random.Random) -> str:
    """A field of the wire map holding a value of ``kind`` (the header's ``t`` if none)."""
    names = [k for k, v in data.items() if k not in ("v", "seq") and isinstance(v, kind)]
    names = [k for k in names if not (kind is int and isinstance(data[k], bool))]
    return rng.choice(names) if names else "t"


def _wrong_type(value: Any, rng: random.Random) -> Any:
    """A value of another type than ``value``'s (no bool for a bool, no number for a number)."""
    if isinstance(value, bool):
        return rng.choice(["yes", 1.5, [True]])
    if isinstance(value, int | float):
        return rng.choice(["fast", [1, 2], {"x": 1}, b"\x01", True])
    if isinstance(value, str):
        return rng.choice([12345, 1.5, ["a"], b"a", False])
    if isinstance(value, bytes):
        return rng.choice([1.5, "AAAA", [0, 0]])
    if isinstance(value, list | dict):
        return rng.choice(["list", 7, b"\x00"])
    return rng.choice([[1], {"x": 1}, "none"])  # None: an optional field


def hostile(case: str, cls: type[Message], key: str, rng: random.Random, now: float) -> bytes:
    """One payload of kind ``case`` for ``key`` (carrying ``cls``), which decoding must refuse."""
    msg = template(cls, key, now)
    data = _wire(msg)
    if case == "random_bytes":
        return os.urandom(rng.randrange(0, 512))
    if case == "truncated":
        raw = encode(msg)
        return raw[: rng.randrange(0, len(raw))]
    if case == "oversized":
        data["pad"] = b"\x00" * (max(MAX_MESSAGE_BYTES, cls.max_bytes) + 1024)
        return _pack(data)
    if case == "wrong_type":
        name = rng.choice([k for k in data if k != "v"])
        data[name] = _wrong_type(data[name], rng)
        return _pack(data)
    if case == "non_finite":
        data[_field(data, float, rng)] = rng.choice([math.nan, math.inf, -math.inf])
        return _pack(data)
    if case == "deep_nesting":
        value: Any = 0
        for _ in range(200):
            value = [value] if rng.random() < 0.5 else {"a": value}
        data[rng.choice([k for k in data if k != "v"])] = value
        return _pack(data)
    if case == "huge_array":
        if cls is Sense:
            data["entries"] = [data["entries"][0]] * (MAX_ENTRIES + 1)
        elif cls is Status:
            data["latency_ms"] = [1.0] * (MAX_LATENCY_SAMPLES + 1)
        else:
            data[_field(data, float, rng)] = list(range(100_000))
        return _pack(data)
    if case in ("future_stamp", "past_stamp"):
        data["t"] = now + (86400.0 if case == "future_stamp" else -86400.0)
        return _pack(data)
    if case == "unknown_robot":
        if "robot" in data:  # on its own key (a wildcard's): well formed, for no robot of the run
            data["robot"] = UNKNOWN
        elif "cam" in data:
            data["cam"] = "fuzz-other"
        elif "role" in data:
            data["id"] = "fuzz-other"
        else:  # stop, params: no id; a message of another family instead
            return _pack(_wire(template(Cmd, key, now)))
        return _pack(data)
    if case == "misaddressed":
        for name in ("robot", "cam", "actor", "id"):
            if name in data:
                data[name] = "fuzz-other"
                break
        else:
            data["v"] = -1
        return _pack(data)
    if case == "bad_version":
        data["v"] = rng.choice([0, 999, "1", None, 1.5])
        return _pack(data)
    if case == "other_family":
        other = Pose if cls is not Pose else Cmd
        return _pack(_wire(template(other, key, now)))
    raise ValueError(f"unknown fuzz case {case!r}")


def fuzz(bus: Bus, cfg: FuzzConfig, stop: Any = None) -> FuzzReport:
    """Fuzz the fleet of ``bus`` (an operator session) for ``cfg.duration``; return what was sent.

    Payloads go out with reliability and congestion control BLOCK, so none is lost between here
    and the subscribers: each one a process gets, it must count.
    """
    time.sleep(cfg.settle)
    found = targets(subscriptions(bus.session, bus.keys), bus.keys, f"{bus.role}/{bus.ident}")
    report = FuzzReport()
    if not found:
        return report
    rng = random.Random(cfg.seed)
    pubs = {
        t.key: bus.session.declare_publisher(
            t.key,
            congestion_control=zenoh.CongestionControl.BLOCK,
            reliability=zenoh.Reliability.RELIABLE,
        )
        for t in found
    }
    period = 1.0 / cfg.rate_hz
    start = time.monotonic()
    i = 0
    try:
        while time.monotonic() - start < cfg.duration:
            if stop is not None and stop.is_set():
                break
            target = found[i % len(found)]
            case = CASES[(i // len(found)) % len(CASES)]
            pubs[target.key].put(hostile(case, target.cls, target.key, rng, time.time()))
            report.sent.setdefault(target.key, Counter())[case] += 1
            for proc in target.subscribers:
                report.expected_drops[proc] += 1
            i += 1
            time.sleep(max(0.0, start + i * period - time.monotonic()))
    finally:
        for p in pubs.values():
            p.undeclare()
    return report
