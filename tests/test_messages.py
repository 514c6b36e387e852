"""Tests of swarm.messages: a round trip per message and every way a payload can be invalid."""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import gc
import math
import re
import struct
from typing import Any

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import swarm.messages as messages_module
from swarm.messages import (
    MAX_COORD_M,
    MAX_ENTRIES,
    MAX_FRAME_BYTES,
    MAX_LATENCY_SAMPLES,
    MAX_LOG_CHARS,
    MAX_MESSAGE_BYTES,
    MAX_SPEED_M_S,
    MESSAGE_TYPES,
    MODES,
    SCHEMA_VERSION,
    Cmd,
    Experience,
    Frame,
    Led,
    Log,
    Message,
    MessageError,
    Params,
    Pose,
    Sense,
    SenseEntry,
    Status,
    Stop,
    Truth,
    decode,
    encode,
    entry,
    field_docs,
    to_wire,
)

T0 = 1_700_000_000.25  # a plausible Unix time [s]


def _truth() -> Truth:
    return Truth(seq=7, t=T0, robot="f1", x=1.25, y=-0.5, vx=0.1, vy=-0.2, sim_time=12.5)


def _pose() -> Pose:
    return Pose(seq=3, t=T0, robot="leader", x=0.3, y=1.7, vx=-0.05, vy=0.0, stamp=T0 - 0.01)


def _sense() -> Sense:
    entries = (
        entry("leader", 0.5, 0.42, leader=True),
        entry("f2", -2.5, 0.31),
        entry("obstacle0", math.pi, 1.1, obstacle=True, radius=0.2),
    )
    return Sense(seq=11, t=T0, robot="f1", stamp=T0 - 0.02, entries=entries)


def _cmd(source_stamp: float | None = T0 - 0.03) -> Cmd:
    return Cmd(seq=2**40, t=T0, robot="f3", vx=0.12, vy=-0.07, source_stamp=source_stamp)


def _led() -> Led:
    return Led(seq=0, t=T0, robot="f2", r=255, g=0, b=17, brightness=0.75)


def _stop() -> Stop:
    return Stop(seq=3, t=T0, engaged=True, reason="swarm stop from the rig's laptop")


def _status() -> Status:
    return Status(
        seq=5,
        t=T0,
        role="follower",
        id="f1",
        state="running",
        counters={"rx": 120.0, "dropped": 3.0, "missed_ticks": 0.0, "mean_rate.hz": 19.9},
        mode="keep",
        latency_ms=(1.5, 2.25, 0.0),
    )


def _log() -> Log:
    text = "sense stale for 0.6 s\nTraceback (most recent call last):\n\tline 3"
    return Log(
        seq=9,
        t=T0,
        role="follower",
        id="f1",
        level="WARNING",
        logger="swarm.x",
        text=text,
        stamp=T0,
    )


def _experience(n: int = 3, d: int = 8) -> Experience:
    rng = np.random.default_rng(0)
    f32 = lambda *shape: rng.normal(size=shape).astype("<f4").tobytes()  # noqa: E731
    return Experience(
        seq=4,
        t=1.5,
        actor="actor1",
        n=n,
        obs_size=d,
        mask_bits=0,
        obs=f32(n, d),
        obs_mask=b"",
        action=np.array([0, 7, 3][:n], dtype="u1").tobytes(),
        reward=f32(n),
        next_obs=f32(n, d),
        next_obs_mask=b"",
        discount=np.array([0.99, 0.0, 0.97][:n], dtype="<f4").tobytes(),
        priority=np.abs(rng.normal(size=n)).astype("<f4").tobytes(),
        params_version=50,
        env_steps=1000,
        episodes=3,
        epsilon=0.4,
        success_rate=0.5,
        instance="0123456789abcdef",
        terms='{"model": "reach"}',
    )


def _experience_with_bits(n: int = 3, d: int = 8, k: int = 3) -> Experience:
    """:func:`_experience` whose last ``k`` observation columns are 0/1, sent as bits."""
    rng = np.random.default_rng(1)
    arrays = _experience(n, d).arrays()
    for name in ("obs", "next_obs"):
        arrays[name] = arrays[name].copy()
        arrays[name][:, d - k :] = rng.integers(0, 2, (n, k))
    return dataclasses.replace(_experience(n, d), **Experience.pack(arrays, mask_bits=k))


def _params() -> Params:
    w = np.arange(6, dtype="<f4").reshape(2, 3)
    return Params(
        seq=1,
        t=2.0,
        version=50,
        names=("fc0.weight", "fc0.bias"),
        shapes=((2, 3), (2,)),
        tensors=(w.tobytes(), np.zeros(2, dtype="<f4").tobytes()),
        refused=("0123456789abcdef actor1: --encoding polar, the learner's unit",),
    )


def _frame(width: int = 4, height: int = 3, channels: int = 1) -> Frame:
    pixels = np.arange(width * height * channels, dtype=np.uint8).tobytes()
    return Frame(
        seq=7,
        t=T0,
        cam="cam0",
        index=41,
        stamp=T0 - 0.01,
        width=width,
        height=height,
        channels=channels,
        encoding="raw",
        data=pixels,
    )


VALID: dict[str, Message] = {
    "frame-mono": _frame(),
    "frame-bgr": _frame(channels=3),
    "frame-jpeg": dataclasses.replace(_frame(), encoding="jpeg", data=b"\xff\xd8 not checked here"),
    "experience": _experience(),
    "experience-bits": _experience_with_bits(),
    "params": _params(),
    "truth": _truth(),
    "pose": _pose(),
    "sense": _sense(),
    "sense-empty": Sense(seq=0, t=0.0, robot="f1", stamp=0.0, entries=()),
    "cmd": _cmd(),
    "cmd-no-source": _cmd(None),
    "led": _led(),
    "stop": _stop(),
    "status": _status(),
    "log": _log(),
    "status-no-mode": dataclasses.replace(
        _status(), role="tracker", id="tracker", mode=None, counters={}, latency_ms=()
    ),
}


def _wire(msg: Message) -> dict[str, Any]:
    """The decoded msgpack map of a valid message, to be broken by a test."""
    data = msgpack.unpackb(encode(msg), raw=False)
    assert isinstance(data, dict)
    return data


def _pack(data: Any) -> bytes:
    return msgpack.packb(data, use_bin_type=True)


# --------------------------------------------------------------------------------------------
# Round trips
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(VALID))
def test_round_trip(name: str) -> None:
    msg = VALID[name]
    payload = encode(msg)
    assert isinstance(payload, bytes)
    back = decode(type(msg), payload)
    assert back == msg
    assert type(back) is type(msg)


def _reference_wire(msg: Message) -> dict[str, Any]:
    """The wire map field by field: ``v``, then every field (a sense entry without its header)."""

    def value(v: Any) -> Any:
        if isinstance(v, tuple) and v and isinstance(v[0], SenseEntry):
            keep = [f.name for f in dataclasses.fields(SenseEntry) if f.name not in ("seq", "t")]
            return [{name: getattr(e, name) for name in keep} for e in v]
        return v

    fields = dataclasses.fields(msg)  # type: ignore[arg-type]
    return {"v": SCHEMA_VERSION} | {f.name: value(getattr(msg, f.name)) for f in fields}


@pytest.mark.parametrize("name", list(VALID))
def test_the_encoder_packs_what_msgpack_packs(name: str) -> None:
    # encode() packs with msgspec for speed, from each message's __dict__; the wire stays
    # msgpack-python's packing of the fields, byte for byte and in the same order.
    msg = VALID[name]
    wire = _reference_wire(msg)
    assert list(to_wire(msg).items()) == list(wire.items())
    assert encode(msg) == msgpack.packb(wire, use_bin_type=True)


_INTS = [0, 1, 127, 128, 255, 256, 65535, 65536, 2**32 - 1, 2**32, 2**63 - 1, 2**64 - 1]
_NEGATIVE = [-1, -32, -33, -128, -129, -32768, -32769, -(2**31), -(2**31) - 1, -(2**63)]
_OTHERS = [0.0, -0.0, 1.5, 1e300, math.inf, -math.inf, True, False, None, "", "é" * 40, b"\x00"]
_NESTED = [[1, 2.5, "x"], {"a": 1, "b": [None]}, "s" * 70_000, b"b" * 70_000]


@pytest.mark.parametrize("value", [*_INTS, *_NEGATIVE, *_OTHERS, *_NESTED])
def test_the_encoder_packs_every_wire_value_as_msgpack_does(value: Any) -> None:
    from swarm.messages import _ENCODER

    assert _ENCODER.encode({"k": value}) == msgpack.packb({"k": value}, use_bin_type=True)


def test_every_message_type_has_a_round_trip_case() -> None:
    assert {type(m) for m in VALID.values()} == set(MESSAGE_TYPES)


def test_wire_format_is_a_versioned_map() -> None:
    data = _wire(_cmd())
    assert data == {
        "v": SCHEMA_VERSION,
        "seq": 2**40,
        "t": T0,
        "robot": "f3",
        "vx": 0.12,
        "vy": -0.07,
        "source_stamp": T0 - 0.03,
    }
    # Sense entries travel without the unused header.
    entries = _wire(_sense())["entries"]
    assert entries[0] == {
        "id": "leader",
        "bearing": 0.5,
        "distance": 0.42,
        "leader": True,
        "obstacle": False,
        "radius": 0.0365,
        "wall": False,
    }


def test_decode_accepts_bytearray_and_memoryview() -> None:
    payload = encode(_truth())
    assert decode(Truth, bytearray(payload)) == _truth()
    assert decode(Truth, memoryview(payload)) == _truth()


def test_decode_converts_integer_floats() -> None:
    data = _wire(_truth())
    data.update(x=1, t=5)
    msg = decode(Truth, _pack(data))
    assert msg.x == 1.0 and isinstance(msg.x, float)
    assert msg.t == 5.0 and isinstance(msg.t, float)


def test_decode_rejects_a_message_of_another_family() -> None:
    # A Cmd payload lacks Truth's fields and has one Truth does not know.
    with pytest.raises(MessageError, match="missing field"):
        decode(Truth, encode(_cmd()))


def test_field_docs_cover_every_field() -> None:
    for cls in MESSAGE_TYPES:
        docs = field_docs(cls)
        assert set(docs) == {f.name for f in dataclasses.fields(cls)}
        assert all(docs.values())
    assert "m/s" in field_docs(Cmd)["vx"]


def test_entry_helper_zeroes_the_header() -> None:
    e = entry("f1", 0.1, 0.2)
    assert (e.seq, e.t, e.leader, e.obstacle, e.radius) == (0, 0.0, False, False, 0.0365)


# --------------------------------------------------------------------------------------------
# Invalid payloads
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "payload",
    [
        b"",
        b"\xc1",  # reserved, never valid msgpack
        b"\xff\xfe\xfd garbage",
        encode(_truth())[:-3],  # truncated
        encode(_truth()) + b"\x00",  # trailing data
        b"\x81\x01\x02",  # {1: 2}: a non-string key
    ],
    ids=["empty", "reserved-byte", "garbage", "truncated", "trailing", "int-key"],
)
def test_rejects_bytes_that_are_not_a_msgpack_map(payload: bytes) -> None:
    with pytest.raises(MessageError):
        decode(Truth, payload)


@pytest.mark.parametrize(
    "data", [[1, 2, 3], 42, "truth", None, 1.5, True], ids=lambda d: type(d).__name__
)
def test_rejects_a_top_level_value_other_than_a_map(data: Any) -> None:
    with pytest.raises(MessageError, match="expected a map"):
        decode(Truth, _pack(data))


@pytest.mark.parametrize("version", [0, 1, SCHEMA_VERSION + 1, "2", None, True, 2.0, -1])
def test_rejects_a_wrong_schema_version(version: Any) -> None:
    data = _wire(_truth())
    data["v"] = version
    with pytest.raises(MessageError, match="schema version"):
        decode(Truth, _pack(data))


def test_rejects_a_missing_schema_version() -> None:
    data = _wire(_truth())
    del data["v"]
    with pytest.raises(MessageError, match="schema version"):
        decode(Truth, _pack(data))


@pytest.mark.parametrize("name", list(VALID))
def test_rejects_each_missing_field(name: str) -> None:
    msg = VALID[name]
    for f in dataclasses.fields(msg):
        data = _wire(msg)
        del data[f.name]
        with pytest.raises(MessageError, match=f"missing field '{f.name}'"):
            decode(type(msg), _pack(data))


@pytest.mark.parametrize("name", list(VALID))
def test_rejects_an_unknown_extra_field(name: str) -> None:
    data = _wire(VALID[name])
    data["extra"] = 1
    with pytest.raises(MessageError, match="unknown fields"):
        decode(type(VALID[name]), _pack(data))


def test_oversize_payload_is_rejected_before_unpacking() -> None:
    with pytest.raises(MessageError, match="too large"):
        decode(Truth, b"\x00" * (MAX_MESSAGE_BYTES + 1))
    # A valid map padded to just over the limit (a long unknown string) is rejected for size.
    data = _wire(_truth())
    data["pad"] = "x" * MAX_MESSAGE_BYTES
    with pytest.raises(MessageError, match="too large"):
        decode(Truth, _pack(data))


# (message, field, bad value, part of the error) — each must be rejected on its own.
BAD_FIELDS: list[tuple[str, str, Any, str]] = [
    # wrong types
    ("truth", "x", "1.0", "expected a number"),
    ("truth", "vx", True, "expected a number"),
    ("truth", "x", None, "expected a number"),
    ("truth", "y", [1.0], "expected a number"),
    ("truth", "seq", False, "expected an integer"),
    ("truth", "seq", 1.0, "expected an integer"),
    ("truth", "seq", "1", "expected an integer"),
    ("led", "r", 1.0, "expected an integer"),
    ("led", "g", True, "expected an integer"),
    ("led", "brightness", "0.5", "expected a number"),
    ("cmd", "source_stamp", "now", "expected a number"),
    ("truth", "robot", 5, "not a valid id"),
    ("truth", "robot", None, "not a valid id"),
    ("sense", "entries", {"id": "f1"}, "expected a list"),
    ("sense", "entries", "f1", "expected a list"),
    ("status", "latency_ms", 1.0, "expected a list"),
    ("status", "counters", [1, 2], "at most 64 counters"),
    # non-finite numbers
    ("truth", "x", math.nan, "not finite"),
    ("truth", "y", math.inf, "not finite"),
    ("truth", "vx", -math.inf, "not finite"),
    ("pose", "stamp", math.nan, "not finite"),
    ("cmd", "vx", math.nan, "not finite"),
    ("cmd", "source_stamp", math.inf, "not finite"),
    ("led", "brightness", math.nan, "not finite"),
    ("status", "latency_ms", [1.0, math.nan], "not finite"),
    # out of range
    ("cmd", "vx", MAX_SPEED_M_S + 0.01, "outside"),
    ("cmd", "vy", -MAX_SPEED_M_S - 0.01, "outside"),
    ("truth", "vx", 6.0, "outside"),
    ("pose", "vy", -5.5, "outside"),
    ("truth", "x", MAX_COORD_M + 1.0, "outside"),
    ("truth", "sim_time", -0.5, "outside"),
    ("truth", "t", -1.0, "outside"),
    ("truth", "seq", -1, "outside"),
    ("truth", "seq", 2**64 - 1, "outside"),
    ("led", "r", 256, "outside"),
    ("led", "b", -1, "outside"),
    ("led", "brightness", 1.5, "outside"),
    ("led", "brightness", -0.1, "outside"),
    ("status", "latency_ms", [-1.0], "outside"),
    # bad ids
    ("truth", "robot", "", "not a valid id"),
    ("cmd", "robot", "a/b", "not a valid id"),
    ("cmd", "robot", "*", "not a valid id"),
    ("cmd", "robot", "f1*", "not a valid id"),
    ("cmd", "robot", "x" * 65, "not a valid id"),
    ("cmd", "robot", "f1\n", "not a valid id"),
    ("cmd", "robot", "f 1", "not a valid id"),
    ("status", "role", "follower/x", "not a valid id"),
    ("status", "id", "", "not a valid id"),
    ("sense", "robot", "**", "not a valid id"),
    # choices
    ("status", "state", "crashed", "not one of"),
    ("status", "state", None, "not one of"),
    ("status", "state", 1, "not one of"),
    ("status", "mode", "flying", "not one of"),
    ("status", "mode", "", "not one of"),
    ("status", "mode", ["keep"], "not one of"),
    # counters
    ("status", "counters", {"a/b": 1.0}, "bad counter name"),
    ("status", "counters", {"": 1.0}, "bad counter name"),
    ("status", "counters", {"rx": "many"}, "expected a number"),
    ("status", "counters", {"rx": None}, "expected a number"),
    ("status", "counters", {"rx": True}, "expected a number"),
    ("status", "counters", {"rx": math.nan}, "not finite"),
    ("status", "counters", {"rx": 1e16}, "outside"),
    ("status", "counters", {f"c{i}": 1.0 for i in range(65)}, "at most 64 counters"),
]


@pytest.mark.parametrize(
    ("name", "field", "value", "error"),
    BAD_FIELDS,
    ids=[f"{n}.{f}={v!r:.20}" for n, f, v, _ in BAD_FIELDS],
)
def test_rejects_a_bad_field(name: str, field: str, value: Any, error: str) -> None:
    msg = VALID[name]
    data = _wire(msg)
    assert field in data
    data[field] = value
    with pytest.raises(MessageError, match=error) as info:
        decode(type(msg), _pack(data))
    assert field in str(info.value)  # the error names the field


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("seq", 2**63 - 1),
        ("vx", MAX_SPEED_M_S),
        ("vy", -MAX_SPEED_M_S),
        ("robot", "x" * 64),
        ("robot", "A-z_0.9"),
        ("source_stamp", 0.0),
    ],
)
def test_accepts_values_at_the_limits(field: str, value: Any) -> None:
    data = _wire(_cmd())
    data[field] = value
    assert getattr(decode(Cmd, _pack(data)), field) == value


def test_led_colour_limits() -> None:
    data = _wire(_led())
    data.update(r=0, g=255, b=255, brightness=1.0)
    assert decode(Led, _pack(data)).brightness == 1.0
    data["brightness"] = 0.0
    assert decode(Led, _pack(data)).brightness == 0.0


def test_every_mode_is_accepted() -> None:
    for mode in (*MODES, None):
        data = _wire(_status())
        data["mode"] = mode
        assert decode(Status, _pack(data)).mode == mode


# (entry field, bad value, part of the error)
BAD_ENTRY_FIELDS: list[tuple[str, Any, str]] = [
    ("bearing", math.pi + 1e-9, "outside"),
    ("bearing", -4.0, "outside"),
    ("bearing", math.nan, "not finite"),
    ("distance", -0.001, "outside"),
    ("distance", MAX_COORD_M + 1, "outside"),
    ("distance", "near", "expected a number"),
    ("leader", 1, "expected a boolean"),
    ("leader", "true", "expected a boolean"),
    ("obstacle", None, "expected a boolean"),
    ("radius", -0.1, "outside"),
    ("radius", math.inf, "not finite"),
    ("id", "f/1", "not a valid id"),
    ("id", 3, "not a valid id"),
]


@pytest.mark.parametrize(("field", "value", "error"), BAD_ENTRY_FIELDS)
def test_rejects_a_sense_entry_with_a_bad_field(field: str, value: Any, error: str) -> None:
    data = _wire(_sense())
    data["entries"][1][field] = value
    with pytest.raises(MessageError, match=error) as info:
        decode(Sense, _pack(data))
    assert f"entries[1].{field}" in str(info.value)  # the error points at the entry


def test_rejects_a_sense_entry_with_a_missing_or_unknown_field() -> None:
    data = _wire(_sense())
    del data["entries"][0]["distance"]
    with pytest.raises(MessageError, match=r"entries\[0\]: missing field 'distance'"):
        decode(Sense, _pack(data))
    data = _wire(_sense())
    data["entries"][2]["colour"] = "red"
    with pytest.raises(MessageError, match=r"entries\[2\]: unknown fields \['colour'\]"):
        decode(Sense, _pack(data))


@pytest.mark.parametrize("key", ["seq", "t", "v"])
def test_rejects_a_header_inside_a_sense_entry(key: str) -> None:
    # Entries carry no header on the wire (see encode), so one is an unknown field.
    data = _wire(_sense())
    data["entries"][0][key] = 1
    with pytest.raises(MessageError, match=rf"entries\[0\]: unknown fields \['{key}'\]"):
        decode(Sense, _pack(data))


@pytest.mark.parametrize("item", [5, "f1", None, [0.1, 0.2]], ids=repr)
def test_rejects_a_sense_entry_that_is_not_a_map(item: Any) -> None:
    data = _wire(_sense())
    data["entries"][0] = item
    with pytest.raises(MessageError, match="expected a map"):
        decode(Sense, _pack(data))


def test_sense_entry_count_limit() -> None:
    one = _wire(_sense())["entries"][1]
    data = _wire(_sense())
    data["entries"] = [one] * MAX_ENTRIES
    assert len(decode(Sense, _pack(data)).entries) == MAX_ENTRIES
    data["entries"] = [one] * (MAX_ENTRIES + 1)
    with pytest.raises(MessageError, match=f"{MAX_ENTRIES + 1} items, at most {MAX_ENTRIES}"):
        decode(Sense, _pack(data))


def test_latency_sample_count_limit() -> None:
    data = _wire(_status())
    data["latency_ms"] = [1.0] * MAX_LATENCY_SAMPLES
    assert len(decode(Status, _pack(data)).latency_ms) == MAX_LATENCY_SAMPLES
    data["latency_ms"] = [1.0] * (MAX_LATENCY_SAMPLES + 1)
    with pytest.raises(MessageError, match="at most"):
        decode(Status, _pack(data))


def test_log_lines_may_span_lines_but_hold_only_text() -> None:
    data = _wire(_log())
    for bad, error in (
        ("a\x1b[31mred", "not printable"),
        ("x" * (MAX_LOG_CHARS + 1), "at most"),
        (b"bytes", "expected a string"),
    ):
        data["text"] = bad
        with pytest.raises(MessageError, match=error):
            decode(Log, _pack(data))
    for bad_level in ("warning", "NOTICE", 30):
        data = _wire(_log()) | {"level": bad_level}
        with pytest.raises(MessageError, match="level"):
            decode(Log, _pack(data))
    data = _wire(_log()) | {"text": "x" * MAX_LOG_CHARS}
    assert len(decode(Log, _pack(data)).text) == MAX_LOG_CHARS


def test_counter_limits() -> None:
    data = _wire(_status())
    data["counters"] = {f"c{i}": float(i) for i in range(64)}
    assert len(decode(Status, _pack(data)).counters) == 64
    data["counters"] = {"rx": 7}
    counters = decode(Status, _pack(data)).counters
    assert counters == {"rx": 7.0} and isinstance(counters["rx"], float)


def test_message_error_is_a_value_error() -> None:
    assert issubclass(MessageError, ValueError)


# --------------------------------------------------------------------------------------------
# Properties
# --------------------------------------------------------------------------------------------


@settings(max_examples=400, deadline=None)
@given(payload=st.binary(max_size=256), cls=st.sampled_from([*MESSAGE_TYPES, SenseEntry]))
def test_arbitrary_bytes_raise_only_message_error(payload: bytes, cls: type[Message]) -> None:
    with contextlib.suppress(MessageError):  # anything else fails the test
        decode(cls, payload)


_json = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(min_value=-(2**63), max_value=2**64 - 1)
    | st.floats()
    | st.text(max_size=8)
    | st.binary(max_size=8),
    lambda children: (
        st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=8), children, max_size=4)
    ),
    max_leaves=12,
)


@settings(max_examples=300, deadline=None)
@given(
    cls=st.sampled_from(MESSAGE_TYPES),
    extra=st.dictionaries(st.sampled_from(["v", "seq", "t", "robot", "entries", "x"]), _json),
)
def test_arbitrary_maps_raise_only_message_error(cls: type[Message], extra: dict[str, Any]) -> None:
    # Start from a valid message and overwrite some fields with arbitrary msgpack values.
    base = _wire(next(m for m in VALID.values() if type(m) is cls))
    base.update(extra)
    with contextlib.suppress(MessageError):  # anything else fails the test
        decode(cls, _pack(base))


# --------------------------------------------------------------------------------------------
# Mutation fuzzing: a valid message of every type, broken one way at a time
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class _Raw:
    """msgpack bytes spliced into a payload as they are: what msgpack's packer will not write
    (nesting past its limit, a float32 NaN) or what is cheaper to pack once."""

    data: bytes


def _header(n: int, small: int, short: bytes, long: bytes) -> bytes:
    if n < 16:
        return bytes([small | n])
    return short + n.to_bytes(2, "big") if n < 1 << 16 else long + n.to_bytes(4, "big")


def _pack_tree(x: Any) -> bytes:
    """msgpack of ``x`` with any :class:`_Raw` inside it spliced in."""
    if isinstance(x, _Raw):
        return x.data
    if isinstance(x, dict):
        body = b"".join(_pack_tree(k) + _pack_tree(v) for k, v in x.items())
        return _header(len(x), 0x80, b"\xde", b"\xdf") + body
    if isinstance(x, list):
        return _header(len(x), 0x90, b"\xdc", b"\xdd") + b"".join(_pack_tree(v) for v in x)
    return _pack(x)


_DEEP = 1000
"""Nesting the unpacker still accepts (at 1024 it raises StackError, which decode reports)."""

_HOSTILE: tuple[Any, ...] = (
    math.nan,
    math.inf,
    -math.inf,
    _Raw(b"\xca" + struct.pack(">f", math.nan)),  # float32 NaN and inf: packb writes float64
    _Raw(b"\xca" + struct.pack(">f", -math.inf)),
    2**63,
    2**64 - 1,
    -(2**63),  # -2**70 and beyond have no msgpack encoding: packb raises OverflowError
    _Raw(b"\x91" * 100 + b"\xc0"),
    _Raw(b"\x91" * _DEEP + b"\xc0"),
    _Raw(b"\x91" * 100_000 + b"\xc0"),
    _Raw(b"\x81\xa1k" * 100 + b"\xc0"),
    _Raw(b"\x81\xa1k" * _DEEP + b"\xc0"),
    _Raw(b"\x81\xa3f1x" * _DEEP + b"\xc0"),  # nested maps under a valid id as key
    "x" * 100_000,
    "f1\x00",
    "",
    _Raw(_pack([0.0] * 100_000)),
    _Raw(_pack([math.nan] * 100_000)),
    _Raw(_pack(list(range(100_000)))),
    _Raw(_pack({f"c{i}": 0 for i in range(5_000)})),  # a long map: slow to unpack, so shorter
    b"\x00" * 16,
    b"",
    None,
    True,
    False,
    [],
    {},
    [math.nan],
    {"rx": math.inf},
    [[2**63]],
    msgpack.ExtType(5, b"x"),
    msgpack.Timestamp(0),
)
"""Values that a hostile or broken sender may put in any field."""


def _paths(tree: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """The path (keys and indices from the root) of every value inside ``tree``."""
    if isinstance(tree, dict):
        items: Any = tree.items()
    else:
        items = enumerate(tree) if isinstance(tree, list) else ()
    out: list[tuple[Any, ...]] = []
    for k, v in items:
        out.append((*prefix, k))
        out.extend(_paths(v, (*prefix, k)))
    return out


def _containers(tree: Any) -> list[tuple[Any, ...]]:
    """The paths of ``tree`` and of every map and list inside it."""
    return [()] + [p for p in _paths(tree) if isinstance(_at(tree, p), dict | list)]


def _at(tree: Any, path: tuple[Any, ...]) -> Any:
    for k in path:
        tree = tree[k]
    return tree


def _replaced(tree: Any, path: tuple[Any, ...], value: Any) -> Any:
    out = copy.deepcopy(tree)
    _at(out, path[:-1])[path[-1]] = value
    return out


def _assert_finite(x: Any, where: str) -> None:
    if isinstance(x, float):
        assert math.isfinite(x), where
    elif isinstance(x, Message):
        for f in dataclasses.fields(x):
            _assert_finite(getattr(x, f.name), f"{where}.{f.name}")
    elif isinstance(x, tuple | list):
        for i, v in enumerate(x):
            _assert_finite(v, f"{where}[{i}]")
    elif isinstance(x, dict):
        for k, v in x.items():
            _assert_finite(v, f"{where}.{k}")


def _rejected_or_sound(cls: type[Message], payload: bytes) -> None:
    """decode raises MessageError (anything else fails the test), or returns a message whose
    every number is finite and that passes its own validation again (the documented limits)."""
    try:
        msg = decode(cls, payload)
    except MessageError:
        return
    assert type(msg) is cls
    _assert_finite(msg, cls.family)
    assert decode(cls, encode(msg)) == msg


_garbage_keys = st.text(max_size=8) | st.sampled_from(["v", "seq", "robot"])
_garbage_leaves = st.sampled_from(_HOSTILE) | st.floats() | st.integers(-(2**63), 2**64 - 1)
_garbage = st.recursive(
    _garbage_leaves | st.text(max_size=8),
    lambda children: (
        st.lists(children, max_size=4) | st.dictionaries(_garbage_keys, children, max_size=4)
    ),
    max_leaves=12,
)


@pytest.mark.timeout(60)
@settings(max_examples=200, deadline=None)
@given(data=st.data())
def test_a_truncated_message_is_rejected(data: st.DataObject) -> None:
    msg = VALID[data.draw(st.sampled_from(sorted(VALID)), label="message")]
    payload = encode(msg)
    cut = data.draw(st.integers(0, len(payload) - 1), label="cut")
    with pytest.raises(MessageError):  # a proper prefix of a map is never a whole one
        decode(type(msg), payload[:cut])


@pytest.mark.timeout(60)
@settings(max_examples=200, deadline=None)
@given(data=st.data())
def test_a_field_replaced_by_a_hostile_value_is_rejected_or_sound(data: st.DataObject) -> None:
    msg = VALID[data.draw(st.sampled_from(sorted(VALID)), label="message")]
    wire = _wire(msg)
    path = data.draw(st.sampled_from(_paths(wire)), label="path")
    value = data.draw(st.sampled_from(_HOSTILE), label="value")
    _rejected_or_sound(type(msg), _pack_tree(_replaced(wire, path, value)))


@pytest.mark.timeout(60)
def test_every_top_level_field_of_every_type_survives_every_hostile_value() -> None:
    # The exhaustive companion of the property above, for the fields a sender fills directly.
    for cls in MESSAGE_TYPES:
        msg = next(m for m in VALID.values() if type(m) is cls)
        wire = _wire(msg)
        for key in wire:
            for value in _HOSTILE:
                _rejected_or_sound(type(msg), _pack_tree(_replaced(wire, (key,), value)))


@pytest.mark.timeout(60)
@settings(max_examples=200, deadline=None)
@given(data=st.data())
def test_nested_garbage_added_anywhere_is_rejected_or_sound(data: st.DataObject) -> None:
    msg = VALID[data.draw(st.sampled_from(sorted(VALID)), label="message")]
    wire = _wire(msg)
    where = data.draw(st.sampled_from(_containers(wire)), label="where")
    garbage = data.draw(_garbage, label="garbage")
    tree = copy.deepcopy(wire)
    box = _at(tree, where)
    if isinstance(box, dict):
        keys = st.text(max_size=8) | st.sampled_from(sorted(box)) if box else st.text(max_size=8)
        box[data.draw(keys, label="key")] = garbage
    else:
        box.insert(data.draw(st.integers(0, len(box)), label="index"), garbage)
    _rejected_or_sound(type(msg), _pack_tree(tree))


@pytest.mark.parametrize(
    ("name", "key"), [("cmd", "v"), ("cmd", "robot"), ("status", "state"), ("status", "mode")]
)
def test_a_value_nested_a_thousand_deep_is_rejected(name: str, key: str) -> None:
    # Found by the fuzzing above: the error message's repr of such a value raised RecursionError.
    msg = VALID[name]
    payload = _pack_tree(_replaced(_wire(msg), (key,), _Raw(b"\x91" * _DEEP + b"\xc0")))
    with pytest.raises(MessageError, match="a list"):
        decode(type(msg), payload)


_ids = st.from_regex(r"\A[A-Za-z0-9_.\-]{1,64}\Z")
_coords = st.floats(-MAX_COORD_M, MAX_COORD_M, allow_nan=False)
_speeds = st.floats(-MAX_SPEED_M_S, MAX_SPEED_M_S, allow_nan=False)
_stamps = st.floats(0.0, 1e11, allow_nan=False)
_seqs = st.integers(0, 2**63 - 1)


@settings(max_examples=200, deadline=None)
@given(
    seq=_seqs,
    t=_stamps,
    robot=_ids,
    vx=_speeds,
    vy=_speeds,
    source_stamp=st.none() | _stamps,
)
def test_random_cmd_round_trips(
    seq: int, t: float, robot: str, vx: float, vy: float, source_stamp: float | None
) -> None:
    msg = Cmd(seq=seq, t=t, robot=robot, vx=vx, vy=vy, source_stamp=source_stamp)
    assert decode(Cmd, encode(msg)) == msg


@settings(max_examples=200, deadline=None)
@given(
    seq=_seqs,
    t=_stamps,
    robot=_ids,
    x=_coords,
    y=_coords,
    vx=_speeds,
    vy=_speeds,
    sim_time=st.floats(0.0, 1e9, allow_nan=False),
)
def test_random_truth_round_trips(
    seq: int, t: float, robot: str, x: float, y: float, vx: float, vy: float, sim_time: float
) -> None:
    msg = Truth(seq=seq, t=t, robot=robot, x=x, y=y, vx=vx, vy=vy, sim_time=sim_time)
    assert decode(Truth, encode(msg)) == msg


@pytest.mark.parametrize(
    ("change", "error"),
    [
        ({"n": 4}, "obs: "),
        ({"obs_size": 9}, "obs: "),
        ({"action": np.array([0, 8, 1], dtype="u1").tobytes()}, "action"),
        ({"discount": np.array([1.5, 0, 0], dtype="<f4").tobytes()}, "discount"),
        ({"priority": np.array([-1, 0, 0], dtype="<f4").tobytes()}, "priority"),
        ({"reward": np.array([np.nan, 0, 0], dtype="<f4").tobytes()}, "not finite"),
        ({"obs": "text"}, "expected bytes"),
        ({"epsilon": 1.5}, "epsilon"),
        ({"obs_mask": b"\x01\x00\x01"}, "obs_mask: 3 bytes, expected 0 x 1"),
        ({"mask_bits": 9}, "more than the obs_size"),
        ({"mask_bits": 65}, "mask_bits"),
    ],
)
def test_experience_cross_field_checks(change: dict[str, Any], error: str) -> None:
    data = _wire(_experience())
    data.update(change)
    with pytest.raises(MessageError, match=error):
        decode(Experience, _pack(data))


@pytest.mark.parametrize(
    ("change", "error"),
    [
        ({"obs_mask": b"\x01\x00"}, "obs_mask: 2 bytes, expected 3 x 1"),
        ({"next_obs_mask": b""}, "next_obs_mask: 0 bytes"),
        ({"mask_bits": 2}, "obs: 60 bytes, expected 18 x 4"),  # the floats no longer fit
        ({"obs": bytes(4 * 3 * 8)}, "obs: 96 bytes, expected 15 x 4"),
    ],
)
def test_experience_with_bits_cross_field_checks(change: dict[str, Any], error: str) -> None:
    data = _wire(_experience_with_bits())
    data.update(change)
    with pytest.raises(MessageError, match=error):
        decode(Experience, _pack(data))


@pytest.mark.parametrize(("d", "k"), [(8, 0), (8, 3), (20, 8), (20, 11), (9, 9)])
def test_observation_bits_round_trip_exactly(d: int, k: int) -> None:
    # An actor sends the shield's mask (the last columns, 0 or 1) as bits; the learner gets
    # every observation back, float for float.
    rng = np.random.default_rng(d * 100 + k)
    n = 37
    arrays: dict[str, Any] = {
        "action": rng.integers(0, 8, n),
        "reward": rng.normal(size=n),
        "discount": np.full(n, 0.97),
        "priority": rng.random(n),
    }
    for name in ("obs", "next_obs"):
        arrays[name] = np.hstack([rng.normal(size=(n, d - k)), rng.integers(0, 2, (n, k))])
    packed = Experience.pack(arrays, mask_bits=k)
    assert len(packed["obs"]) == 4 * n * (d - k) and len(packed["obs_mask"]) == n * -(-k // 8)
    msg = decode(Experience, encode(dataclasses.replace(_experience(), **packed)))
    got = msg.arrays()
    for name in ("obs", "next_obs"):
        assert got[name].shape == (n, d) and got[name].dtype == np.float32
        np.testing.assert_array_equal(got[name], arrays[name].astype(np.float32))
        assert not got[name].flags.writeable


def test_only_zeros_and_ones_are_sent_as_bits() -> None:
    arrays = _experience().arrays()
    with pytest.raises(ValueError, match="obs: its last 2 columns are not all 0 or 1"):
        Experience.pack(arrays, mask_bits=2)
    with pytest.raises(ValueError, match="mask_bits: 9 columns of observations 8 wide"):
        Experience.pack(arrays, mask_bits=9)


@pytest.mark.parametrize(
    ("change", "error"),
    [
        ({"shapes": [[2, 4], [2]]}, "params.fc0.weight"),
        ({"names": ["fc0.weight"]}, "differ in length"),
        ({"shapes": [[2, 3], [0]]}, "outside"),
        # 2**64 elements: np.prod wrapped around to 0, and an empty tensor passed the check.
        ({"shapes": [[2**16] * 4, [2]], "tensors": [b"", bytes(8)]}, "params.fc0.weight"),
        ({"tensors": [np.full(6, np.inf, "<f4").tobytes(), bytes(8)]}, "not finite"),
    ],
)
def test_params_cross_field_checks(change: dict[str, Any], error: str) -> None:
    data = _wire(_params())
    data.update(change)
    with pytest.raises(MessageError, match=error):
        decode(Params, _pack(data))


# --------------------------------------------------------------------------------------------
# Camera frames
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("change", "error"),
    [
        ({"data": b"\x00" * 11}, "11 bytes, expected 4x3x1 = 12"),
        ({"channels": 2}, "must be 1 or 3"),
        ({"channels": 4}, "channels"),
        ({"width": 0}, "width"),
        ({"encoding": "bmp"}, "encoding"),
        ({"cam": "cam/0"}, "cam"),
    ],
)
def test_malformed_frames_are_rejected(change: dict[str, Any], error: str) -> None:
    data = _wire(_frame())
    data.update(change)
    with pytest.raises(MessageError, match=re.escape(error)):
        decode(Frame, _pack(data))


def test_an_empty_compressed_frame_is_rejected() -> None:
    data = _wire(_frame())
    data.update(encoding="jpeg", data=b"")
    with pytest.raises(MessageError, match="empty jpeg"):
        decode(Frame, _pack(data))


def test_frames_may_exceed_the_general_size_limit_but_not_their_own() -> None:
    big = _frame(width=1280, height=960)
    payload = encode(big)
    assert MAX_MESSAGE_BYTES < len(payload) < MAX_FRAME_BYTES
    assert decode(Frame, payload) == big
    with pytest.raises(MessageError, match="too large"):
        decode(Truth, payload)
    with pytest.raises(MessageError, match="too large"):
        decode(Frame, b"\x00" * (MAX_FRAME_BYTES + 1))


# --------------------------------------------------------------------------------------------
# The fast path (msgspec) and the Python checks agree
# --------------------------------------------------------------------------------------------

FAST = (Truth, Pose, Sense, SenseEntry, Cmd, Led, Status)
"""Classes the fast path covers (every check has a msgspec type, no ``validate``)."""


def test_the_fast_path_covers_the_robot_families() -> None:
    from swarm.messages import _fast_decoder

    covered = {c for c in (*MESSAGE_TYPES, SenseEntry) if _fast_decoder(c) is not None}
    assert covered == set(FAST)
    assert _fast_decoder(Log) is None  # printable text: Python only
    assert _fast_decoder(Frame) is None and _fast_decoder(Experience) is None


@pytest.mark.parametrize("name", [n for n, m in VALID.items() if isinstance(m, FAST)])
def test_a_valid_message_takes_the_fast_path_to_the_same_message(name: str) -> None:
    from swarm.messages import _fast_decoder, _from_struct

    msg = VALID[name]
    decoder = _fast_decoder(type(msg))
    assert decoder is not None
    fast = _from_struct(type(msg), decoder.decode(encode(msg)))
    assert fast == msg and type(fast) is type(msg)
    assert {k: type(v) for k, v in vars(fast).items()} == {k: type(v) for k, v in vars(msg).items()}


def test_every_rejected_payload_is_rejected_by_both_paths() -> None:
    """Every hostile payload the fuzzer makes, for every fast family: if the Python checks
    refuse it, so does msgspec (else the fast path would let it through)."""
    import msgspec

    from swarm.messages import _build, _fast_decoder, unpack

    rng = np.random.default_rng(3)
    refused = 0
    for name, msg in VALID.items():
        cls = type(msg)
        decoder = _fast_decoder(cls)
        if decoder is None:
            continue
        base = _wire(msg)
        for _ in range(300):
            data = dict(base)
            target = data
            if data.get("entries") and rng.random() < 0.5:  # a field of a nested entry
                target = dict(data["entries"][0])
                data["entries"] = [target, *data["entries"][1:]]
            key = list(target)[int(rng.integers(len(target)))]
            target[key] = [
                None,
                True,
                -1,
                2**63,
                1e300,
                math.nan,
                -math.inf,
                "x" * 70,
                "a b",
                b"bytes",
                [],
                [1.0] * 600,
                {"k": 1},
                {"": 1.0},
                3.5,
            ][int(rng.integers(15))]
            if rng.random() < 0.2:
                target["extra"] = 1
            payload = _pack(data)
            try:
                python_ok = _build(cls, unpack(cls, payload), cls.family) is not None
            except MessageError:
                python_ok = False
            try:
                decoder.decode(payload)
                fast_ok = True
            except (msgspec.ValidationError, msgspec.DecodeError):
                fast_ok = False
            assert python_ok or not fast_ok, (name, key, target[key])
            refused += not python_ok
    assert refused > 1000  # the cases did test refusals


@pytest.mark.parametrize("name", sorted(VALID))
def test_validate_wire_accepts_and_refuses_what_decode_does(name: str) -> None:
    import msgspec

    from swarm.messages import decode_wire, validate_wire

    msg = VALID[name]
    cls = type(msg)
    wire = validate_wire(cls, encode(msg))
    seq, t = (wire["seq"], wire["t"]) if isinstance(wire, dict) else (wire.seq, wire.t)
    assert (seq, t) == (msg.seq, msg.t)
    _, want = decode_wire(cls, encode(msg))
    if isinstance(wire, dict):
        assert wire == want
    else:
        assert msgspec.json.encode(wire) == msgspec.json.encode(want)
    rng = np.random.default_rng(11)
    refusals = 0
    for _ in range(40):
        data = dict(_wire(msg))
        key = list(data)[int(rng.integers(len(data)))]
        data[key] = [None, -1, math.nan, "x" * 70, [], {"k": 1}, 2**63][int(rng.integers(7))]
        payload = _pack(data)
        try:
            decode(cls, payload)
            refused = False
        except MessageError:
            refused = True
        if refused:
            with pytest.raises(MessageError):
                validate_wire(cls, payload)
        else:
            validate_wire(cls, payload)
        refusals += refused
    assert refusals > 0  # the corruptions did test refusals


def test_experience_arrays_are_checked_once_per_message(monkeypatch: pytest.MonkeyPatch) -> None:
    # decode checks every array (on the subscriber's thread); arrays() then reads the same
    # checked views, however many batches were decoded since, not a second pass over the
    # floats (the learner's intake ran every check twice before).
    msg = decode(Experience, encode(_experience_with_bits()))
    later = [decode(Experience, encode(_experience_with_bits())) for _ in range(3)]
    calls: list[str] = []
    real = messages_module._finite_array

    def counted(blob: bytes, dtype: str, count: int, name: str) -> Any:
        calls.append(name)
        return real(blob, dtype, count, name)

    monkeypatch.setattr(messages_module, "_finite_array", counted)
    first, second = msg.arrays(), msg.arrays()
    assert calls == [] and all(m.arrays() for m in later) and calls == []
    assert all(np.array_equal(first[k], second[k]) for k in first)
    fresh = dataclasses.replace(msg, priority=np.array([-1, 0, 0], dtype="<f4").tobytes())
    with pytest.raises(MessageError, match="priority"):  # a new message is checked anew
        fresh.arrays()
    assert "priority" in calls
    # what was kept of a message goes with it
    key = id(msg)
    assert key in messages_module._checked_arrays
    del msg, first, second
    gc.collect()
    assert key not in messages_module._checked_arrays
