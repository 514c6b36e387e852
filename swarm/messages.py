"""Every message of the system: one frozen dataclass per key family, one encode/decode pair.

Wire format: a msgpack map. Every message carries

- ``v``: the schema version (:data:`SCHEMA_VERSION`); a message of another version is rejected,
- ``seq``: the sender's sequence number on that key (int >= 0),
- ``t``: the sender's timestamp [s, Unix epoch, sender's clock].

:func:`decode` validates types, lengths, finiteness and ranges and raises :class:`MessageError`
on anything else; callers drop and count such messages (see :mod:`swarm.bus`). Key expressions
are built by :mod:`swarm.keys`.
"""

from __future__ import annotations

import functools
import math
import operator
import re
import weakref
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import Annotated, Any, ClassVar, Literal, TypeVar

import msgpack
import msgspec
from msgspec import Meta

SCHEMA_VERSION = 3
"""Version of every schema in this module; bump on any incompatible change (3: sense entries
say whether they are a wall). Not bumped when :class:`Experience` gained ``mask_bits``,
``obs_mask`` and ``next_obs_mask`` (2026-12-25): only the processes of one training run
exchange it, a batch from an actor of an older build is dropped and counted as "missing field
'mask_bits'", and a bump would have made every recorded run unreadable for a message that is
never recorded."""

MAX_MESSAGE_BYTES = 1 << 20
"""Larger payloads are rejected before unpacking [bytes]."""

MAX_FRAME_BYTES = 16 << 20
"""Larger camera frames are rejected before unpacking [bytes] (a raw 1920x1080 BGR frame: 6 MiB)."""

MAX_IMAGE_SIDE_PX = 8192
"""Widest and tallest camera image accepted [px]."""

MAX_SPEED_M_S = 5.0
"""Velocities beyond this are rejected as implausible for a Sphero [m/s]."""

MAX_COORD_M = 1000.0
"""Positions and distances beyond this are rejected [m]."""

MAX_ENTRIES = 512
"""Most entries in one sense message."""

MAX_LATENCY_SAMPLES = 256
"""Most latency samples in one status message."""

MAX_TERMS_CHARS = 2048
"""Longest handshake text (an actor's terms, a refusal) [characters]."""

MAX_REFUSED = 64
"""Most refused actors listed in one parameter message."""

ID_PATTERN = re.compile(r"^[A-Za-z0-9_.\-]{1,64}\Z")
"""Robot, role and process ids: letters, digits, '_', '.', '-'; 1 to 64 characters."""

MAX_LOG_CHARS = 4096
"""Longest log line (with its traceback) [characters]."""

LOG_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL")
"""Levels of a log line: Python's :mod:`logging` level names."""

MODES = ("reach", "keep", "track", "lost", "idle")
"""Control modes reported in status: a follower's ``reach``/``keep`` (the names of its two
models), the leader's ``track`` (on its trajectory), ``lost`` and ``idle``."""


class MessageError(ValueError):
    """A payload that is not a valid message of the expected schema."""


# --------------------------------------------------------------------------------------------
# Field validators
# --------------------------------------------------------------------------------------------

Check = Callable[[Any, str], Any]


def _show(x: Any) -> str:
    """A received value for an error message: short, and never recursive (the repr of a list
    nested a thousand deep raises RecursionError)."""
    if x is None or isinstance(x, str | bytes | int | float):
        text = repr(x)
        return text if len(text) <= 80 else f"{text[:77]}..."
    return f"a {type(x).__name__}"


def _fast(check: Check, kind: Any) -> Check:
    """Mark ``check`` with the msgspec type that accepts exactly what it accepts (see
    :func:`_fast_type`)."""
    check.fast = kind  # type: ignore[attr-defined]
    return check


def _real(lo: float, hi: float) -> Check:
    def check(x: Any, name: str) -> float:
        if isinstance(x, bool) or not isinstance(x, int | float):
            raise MessageError(f"{name}: expected a number, got {type(x).__name__}")
        x = float(x)
        if not math.isfinite(x):
            raise MessageError(f"{name}: not finite")
        if not lo <= x <= hi:
            raise MessageError(f"{name}: {x} outside [{lo}, {hi}]")
        return x

    # bounded: NaN and the infinities fail the bounds, as they fail the finiteness check here
    return _fast(check, Annotated[float, Meta(ge=lo, le=hi)])


def _int(lo: int, hi: int) -> Check:
    def check(x: Any, name: str) -> int:
        if isinstance(x, bool) or not isinstance(x, int):
            raise MessageError(f"{name}: expected an integer, got {type(x).__name__}")
        if not lo <= x <= hi:
            raise MessageError(f"{name}: {x} outside [{lo}, {hi}]")
        return x

    return _fast(check, Annotated[int, Meta(ge=lo, le=hi)])


def _ident(x: Any, name: str) -> str:
    if not isinstance(x, str) or not ID_PATTERN.match(x):
        raise MessageError(f"{name}: not a valid id: {_show(x)}")
    return x


_ID_TYPE = Annotated[str, Meta(pattern=ID_PATTERN.pattern)]
_fast(_ident, _ID_TYPE)


def _text(max_len: int) -> Check:
    def check(x: Any, name: str) -> str:
        if not isinstance(x, str):
            raise MessageError(f"{name}: expected a string, got {type(x).__name__}")
        if len(x) > max_len:
            raise MessageError(f"{name}: {len(x)} characters, at most {max_len}")
        if not x.isprintable():
            raise MessageError(f"{name}: not printable text")
        return x

    return check


def _lines(max_len: int) -> Check:
    """Text that may span lines (a log line and its traceback): printable, or a newline or tab."""

    def check(x: Any, name: str) -> str:
        if not isinstance(x, str):
            raise MessageError(f"{name}: expected a string, got {type(x).__name__}")
        if len(x) > max_len:
            raise MessageError(f"{name}: {len(x)} characters, at most {max_len}")
        if not x.replace("\n", "").replace("\t", "").isprintable():
            raise MessageError(f"{name}: not printable text")
        return x

    return check


def _bool(x: Any, name: str) -> bool:
    if not isinstance(x, bool):
        raise MessageError(f"{name}: expected a boolean, got {type(x).__name__}")
    return x


_fast(_bool, bool)


def _choice(options: tuple[str, ...]) -> Check:
    def check(x: Any, name: str) -> str:
        if x not in options:
            raise MessageError(f"{name}: {_show(x)} not one of {options}")
        return str(x)

    return _fast(check, Literal[options])


def _optional(inner: Check) -> Check:
    def check(x: Any, name: str) -> Any:
        return None if x is None else inner(x, name)

    check.optional = inner  # type: ignore[attr-defined]  # see _fast_type
    return check


def _list_of(inner: Check, max_len: int) -> Check:
    def check(x: Any, name: str) -> tuple[Any, ...]:
        if not isinstance(x, list | tuple):
            raise MessageError(f"{name}: expected a list, got {type(x).__name__}")
        if len(x) > max_len:
            raise MessageError(f"{name}: {len(x)} items, at most {max_len}")
        return tuple(inner(item, f"{name}[{i}]") for i, item in enumerate(x))

    check.items = (inner, max_len)  # type: ignore[attr-defined]  # see _fast_type
    return check


def _counters(x: Any, name: str) -> dict[str, float]:
    if not isinstance(x, dict) or len(x) > 64:
        raise MessageError(f"{name}: expected a map of at most 64 counters")
    out: dict[str, float] = {}
    for k, val in x.items():
        if not isinstance(k, str) or not ID_PATTERN.match(k):
            raise MessageError(f"{name}: bad counter name {_show(k)}")
        out[k] = _real(-1e15, 1e15)(val, f"{name}.{k}")
    return out


_fast(
    _counters,
    Annotated[dict[_ID_TYPE, Annotated[float, Meta(ge=-1e15, le=1e15)]], Meta(max_length=64)],
)


def _nested(cls: type[Message]) -> Check:
    def check(x: Any, name: str) -> Any:
        if not isinstance(x, dict):
            raise MessageError(f"{name}: expected a map")
        return _build(cls, x, name)

    check.nested = cls  # type: ignore[attr-defined]  # its msgspec type: _fast_struct(cls)
    return check


_COORD = _real(-MAX_COORD_M, MAX_COORD_M)
_SPEED = _real(-MAX_SPEED_M_S, MAX_SPEED_M_S)
_STAMP = _real(0.0, 1e11)


def spec(check: Check, doc: str) -> Any:
    """A message field: its validator and its documentation (units and frame)."""
    return field(metadata={"check": check, "doc": doc})


# --------------------------------------------------------------------------------------------
# Messages
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Message:
    """Base of all messages: the header every message carries."""

    seq: int = field(metadata={"check": _int(0, 2**63 - 1), "doc": "sender's sequence number"})
    t: float = field(metadata={"check": _STAMP, "doc": "send time [s, Unix epoch]"})

    family: ClassVar[str] = ""
    max_bytes: ClassVar[int] = MAX_MESSAGE_BYTES
    """Larger payloads of this type are rejected before unpacking [bytes]."""


@dataclass(frozen=True)
class Truth(Message):
    """Ground-truth state of one robot from the simulator (``truth/<robot>``)."""

    robot: str = spec(_ident, "robot id")
    x: float = spec(_COORD, "position x [m, world frame]")
    y: float = spec(_COORD, "position y [m, world frame]")
    vx: float = spec(_SPEED, "velocity x [m/s, world frame]")
    vy: float = spec(_SPEED, "velocity y [m/s, world frame]")
    sim_time: float = spec(_real(0.0, 1e9), "simulation time [s] since the world started")

    family: ClassVar[str] = "truth"


@dataclass(frozen=True)
class Pose(Message):
    """The tracker's estimate of one robot's own pose (``pose/<robot>``)."""

    robot: str = spec(_ident, "robot id")
    x: float = spec(_COORD, "position x [m, world frame]")
    y: float = spec(_COORD, "position y [m, world frame]")
    vx: float = spec(_SPEED, "velocity x [m/s, world frame]")
    vy: float = spec(_SPEED, "velocity y [m/s, world frame]")
    stamp: float = spec(_STAMP, "time the pose refers to (measurement time) [s, Unix epoch]")

    family: ClassVar[str] = "pose"


@dataclass(frozen=True)
class SenseEntry(Message):
    """One thing a robot senses: a robot, a static obstacle or a wall (inside :class:`Sense`).

    A wall's entry gives the bearing and distance from the robot's centre to the nearest point
    of the wall (the wall is the line through that point normal to the bearing); a reader
    ignores a wall's ``leader``, ``obstacle`` and ``radius`` (a sender sets them false, false,
    0). The header fields are unused (0) inside a sense message.
    """

    id: str = spec(_ident, "id of the sensed robot or obstacle")
    bearing: float = spec(_real(-math.pi, math.pi), "bearing [rad, world frame, -pi..pi]")
    distance: float = spec(_real(0.0, MAX_COORD_M), "centre-to-centre distance [m]")
    leader: bool = spec(_bool, "whether the sensed robot is the leader")
    obstacle: bool = spec(_bool, "whether this is a static obstacle rather than a robot")
    radius: float = spec(_real(0.0, 10.0), "radius of the sensed body [m]")
    wall: bool = spec(_bool, "whether this is a wall: bearing and distance to its nearest point")


@dataclass(frozen=True)
class Sense(Message):
    """One robot's local measurements (``sense/<robot>``): what it sees, relative to itself."""

    robot: str = spec(_ident, "id of the sensing robot")
    stamp: float = spec(_STAMP, "measurement time [s, Unix epoch]")
    entries: tuple[SenseEntry, ...] = spec(
        _list_of(_nested(SenseEntry), MAX_ENTRIES),
        "everything seen within sensing range",
    )

    family: ClassVar[str] = "sense"


@dataclass(frozen=True)
class Cmd(Message):
    """A velocity command to one robot (``cmd/<robot>``)."""

    robot: str = spec(_ident, "id of the commanded robot")
    vx: float = spec(_SPEED, "commanded velocity x [m/s, world frame]")
    vy: float = spec(_SPEED, "commanded velocity y [m/s, world frame]")
    source_stamp: float | None = spec(
        _optional(_STAMP), "stamp of the sense/pose message this command was computed from [s]"
    )

    family: ClassVar[str] = "cmd"


@dataclass(frozen=True)
class Led(Message):
    """LED colour and brightness of one robot (``led/<robot>``)."""

    robot: str = spec(_ident, "robot id")
    r: int = spec(_int(0, 255), "red [0..255]")
    g: int = spec(_int(0, 255), "green [0..255]")
    b: int = spec(_int(0, 255), "blue [0..255]")
    brightness: float = spec(_real(0.0, 1.0), "brightness [0..1]")

    family: ClassVar[str] = "led"


@dataclass(frozen=True)
class Stop(Message):
    """Fleet-wide emergency stop (``stop``, sent by ``swarm stop``).

    Engaged, every bridge stops every robot and ignores commands until a release.
    """

    engaged: bool = spec(_bool, "true: stop every robot and hold it; false: release the hold")
    reason: str = spec(_text(256), "who stopped the fleet, and why")

    family: ClassVar[str] = "stop"


@dataclass(frozen=True)
class Status(Message):
    """Health and counters of one process (``status/<role>/<id>``), about once a second."""

    role: str = spec(_ident, "process role")
    id: str = spec(_ident, "process id")
    state: str = spec(_choice(("starting", "running", "stopping")), "life-cycle state")
    counters: dict[str, float] = spec(  # noqa: RUF009 - a field() with metadata
        _counters,
        "cumulative counters since start: rx, dropped, ticks, missed_ticks, ... (see docs)",
    )
    mode: str | None = spec(_optional(_choice(MODES)), "follower mode, None for other roles")
    latency_ms: tuple[float, ...] = spec(
        _list_of(_real(0.0, 1e6), MAX_LATENCY_SAMPLES),
        "sense-to-command latencies [ms] measured since the previous status",
    )

    family: ClassVar[str] = "status"


@dataclass(frozen=True)
class Log(Message):
    """One log line of one process (``log/<role>/<id>``), at the process's ``--log-level``."""

    role: str = spec(_ident, "process role")
    id: str = spec(_ident, "process id")
    level: str = spec(_choice(LOG_LEVELS), "logging level name")
    logger: str = spec(_text(256), "name of the Python logger")
    text: str = spec(_lines(MAX_LOG_CHARS), "the formatted line, with its traceback if any")
    stamp: float = spec(_STAMP, "when the line was logged [s, Unix epoch, sender's clock]")

    family: ClassVar[str] = "log"


MAX_TRANSITIONS = 1 << 16
"""Most transitions in one experience message."""

MAX_OBS_SIZE = 64
"""Largest observation vector in experience messages."""

MAX_MASK_BYTES = MAX_TRANSITIONS * MAX_OBS_SIZE // 8
"""Largest block of observation bits in an experience message."""

MAX_TENSOR_ELEMENTS = 1 << 20
"""Largest single tensor in a parameter message (elements)."""


def _blob(max_bytes: int) -> Check:
    def check(x: Any, name: str) -> bytes:
        if not isinstance(x, bytes | bytearray):
            raise MessageError(f"{name}: expected bytes, got {type(x).__name__}")
        if len(x) > max_bytes:
            raise MessageError(f"{name}: {len(x)} bytes, at most {max_bytes}")
        return bytes(x)

    return check


def _shape(x: Any, name: str) -> tuple[int, ...]:
    if not isinstance(x, list | tuple) or not 1 <= len(x) <= 4:
        raise MessageError(f"{name}: expected a shape of 1 to 4 dimensions")
    return tuple(_int(1, MAX_TENSOR_ELEMENTS)(d, f"{name}[{i}]") for i, d in enumerate(x))


def _finite_array(blob: bytes, dtype: str, count: int, name: str) -> Any:
    import numpy as np

    itemsize = np.dtype(dtype).itemsize
    if len(blob) != count * itemsize:
        raise MessageError(f"{name}: {len(blob)} bytes, expected {count} x {itemsize}")
    arr = np.frombuffer(blob, dtype=dtype)
    if arr.dtype.kind == "f" and not np.isfinite(arr).all():
        raise MessageError(f"{name}: not finite")
    return arr


@dataclass(frozen=True)
class Experience(Message):
    """A batch of n-step transitions from one actor (``train/<run>/experience/<actor>``).

    Arrays are little-endian bytes: ``obs``/``next_obs`` float32 (n, obs_size - mask_bits),
    ``action`` uint8 (n,) in 0..7, ``reward`` float32 (n,) (the n-step return), ``discount``
    float32 (n,) (gamma^k, 0 after termination), ``priority`` float32 (n,) (initial priorities,
    >= 0). The last ``mask_bits`` columns of each observation (the shield's mask of safe
    headings: 0 or 1) travel as bits, ``obs_mask``/``next_obs_mask`` (n, ceil(mask_bits / 8))
    bytes, the first column in the lowest bit (``np.packbits(..., bitorder="little")``), so that
    a transition of the training env costs 111.6 bytes instead of 173.5; :meth:`arrays` gives
    the whole (n, obs_size) float32 observations back.
    """

    actor: str = spec(_ident, "actor id")
    n: int = spec(_int(1, MAX_TRANSITIONS), "number of transitions")
    obs_size: int = spec(_int(1, MAX_OBS_SIZE), "length of one observation")
    mask_bits: int = spec(
        _int(0, MAX_OBS_SIZE), "the observations' last columns (0 or 1) sent as bits [-]"
    )
    obs: bytes = spec(_blob(MAX_MESSAGE_BYTES), "float32 (n, obs_size - mask_bits): states")
    obs_mask: bytes = spec(_blob(MAX_MASK_BYTES), "(n, ceil(mask_bits / 8)) bytes: their bits")
    action: bytes = spec(_blob(MAX_TRANSITIONS), "uint8 (n,): actions")
    reward: bytes = spec(_blob(4 * MAX_TRANSITIONS), "float32 (n,): n-step returns")
    next_obs: bytes = spec(
        _blob(MAX_MESSAGE_BYTES), "float32 (n, obs_size - mask_bits): states k steps on"
    )
    next_obs_mask: bytes = spec(_blob(MAX_MASK_BYTES), "(n, ceil(mask_bits / 8)) bytes: their bits")
    discount: bytes = spec(_blob(4 * MAX_TRANSITIONS), "float32 (n,): gamma^k, 0 if terminated")
    priority: bytes = spec(_blob(4 * MAX_TRANSITIONS), "float32 (n,): initial priorities")
    params_version: int = spec(_int(-1, 2**62), "version of the parameters acting (-1: none)")
    env_steps: int = spec(_int(0, 2**62), "environment steps of this actor so far")
    episodes: int = spec(_int(0, 2**62), "episodes this actor has finished so far")
    epsilon: float = spec(_real(0.0, 1.0), "exploration rate of this actor")
    success_rate: float = spec(_real(0.0, 1.0), "success rate over its recent episodes")
    instance: str = spec(_ident, "random id of this actor process (tells a restart from a twin)")
    terms: str = spec(
        _text(MAX_TERMS_CHARS),
        "JSON of what the experience depends on (swarm.learn.handshake.actor_terms): the learner "
        "refuses an actor whose terms are not its own",
    )

    family: ClassVar[str] = "experience"

    @staticmethod
    def pack(arrays: dict[str, Any], mask_bits: int = 0) -> dict[str, Any]:
        """The array fields (n, obs_size, mask_bits, obs, obs_mask, ..., priority) of a batch of
        transitions; the last ``mask_bits`` columns of ``obs`` and ``next_obs`` as bits (a
        ValueError where one of them is not 0 or 1)."""
        import numpy as np

        n, d = np.shape(arrays["obs"])
        if not 0 <= mask_bits <= d:
            raise ValueError(f"mask_bits: {mask_bits} columns of observations {d} wide")
        out: dict[str, Any] = {"n": n, "obs_size": d, "mask_bits": mask_bits}
        for name in ("obs", "next_obs"):
            values = np.asarray(arrays[name], dtype="<f4")
            head, tail = values[:, : d - mask_bits], values[:, d - mask_bits :]
            if not ((tail == 0.0) | (tail == 1.0)).all():
                raise ValueError(f"{name}: its last {mask_bits} columns are not all 0 or 1")
            out[name] = np.ascontiguousarray(head).tobytes()
            bits = np.packbits(tail != 0.0, axis=1, bitorder="little") if mask_bits else b""
            out[f"{name}_mask"] = bytes(bits)
        for name, dtype in (
            ("action", "u1"),
            ("reward", "<f4"),
            ("discount", "<f4"),
            ("priority", "<f4"),
        ):
            out[name] = np.ascontiguousarray(arrays[name], dtype=dtype).tobytes()
        return out

    def arrays(self) -> dict[str, Any]:
        """The transitions as validated numpy arrays, read-only (views of the payload, except
        the observations where ``mask_bits`` > 0: new arrays, floats and bits put together)."""
        out = self._checked()
        for name in ("obs", "next_obs"):
            head, bits = out[name], out.pop(f"{name}_mask")
            if bits is not None:
                out[name] = _with_bits(head, bits, self.mask_bits)
        return out

    def _checked(self) -> dict[str, Any]:
        """Every field's array, checked: the observations' floats (n, obs_size - mask_bits)
        and their bits (n, ceil(mask_bits / 8)) uint8, or None without bits, apart. The
        arrays are checked once per message: :func:`decode` checks them (on the subscriber's
        thread) and :meth:`arrays` reads the same views, however many messages came between;
        a new dict of them each call."""
        key = id(self)
        done = _checked_arrays.get(key)
        if done is None:
            done = self._check_arrays()
            _checked_arrays[key] = done
            weakref.finalize(self, _checked_arrays.pop, key, None)  # gone with the message
        return dict(done)

    def _check_arrays(self) -> dict[str, Any]:
        n, d, k = self.n, self.obs_size, self.mask_bits
        if k > d:
            raise MessageError(f"mask_bits: {k}, more than the obs_size of {d}")
        width = (k + 7) // 8
        out: dict[str, Any] = {}
        for name in ("obs", "next_obs"):
            head = _finite_array(getattr(self, name), "<f4", n * (d - k), name)
            out[name] = head.reshape(n, d - k)
            bits = _finite_array(getattr(self, f"{name}_mask"), "u1", n * width, f"{name}_mask")
            out[f"{name}_mask"] = bits.reshape(n, width) if k else None
        out["action"] = _finite_array(self.action, "u1", n, "action")
        out["reward"] = _finite_array(self.reward, "<f4", n, "reward")
        out["discount"] = _finite_array(self.discount, "<f4", n, "discount")
        out["priority"] = _finite_array(self.priority, "<f4", n, "priority")
        if (out["action"] >= 8).any():
            raise MessageError("action: values outside 0..7")
        if ((out["discount"] < 0) | (out["discount"] > 1)).any():
            raise MessageError("discount: values outside [0, 1]")
        if (out["priority"] < 0).any():
            raise MessageError("priority: negative values")
        return out

    def validate(self) -> None:
        """Cross-field checks, run by :func:`decode` (the observations are not put together)."""
        self._checked()


_checked_arrays: dict[int, dict[str, Any]] = {}
"""Each live :class:`Experience`'s checked arrays, by ``id``: an entry leaves when its message
is collected (so no other message can take its ``id`` while it is here). A message keeps no
extra attribute (:func:`to_wire` copies its ``__dict__``)."""


@functools.cache
def _bit_table() -> Any:
    """Each byte's 8 bits as float32 0.0/1.0, lowest bit first: (256, 8)."""
    import numpy as np

    codes = np.arange(256, dtype=np.uint8)[:, None]
    return np.unpackbits(codes, axis=1, bitorder="little").astype(np.float32)


def _with_bits(head: Any, bits: Any, k: int) -> Any:
    """Observations (n, d - k + k) float32, read-only: the floats ``head`` (n, d - k), then the
    first ``k`` bits of each row of ``bits`` (n, ceil(k / 8)) uint8, lowest bit first."""
    import numpy as np

    n, width = bits.shape
    full = np.empty((n, head.shape[1] + k), dtype=np.float32)
    full[:, : head.shape[1]] = head
    full[:, head.shape[1] :] = _bit_table().take(bits, axis=0).reshape(n, 8 * width)[:, :k]
    full.flags.writeable = False
    return full


@dataclass(frozen=True)
class Params(Message):
    """Network parameters from the learner (``train/<run>/params``), newest version wins.

    ``tensors`` maps names (``fc0.weight``, ...) to little-endian float32 bytes of ``shapes``.
    """

    version: int = spec(_int(0, 2**62), "parameter version (learner updates so far)")
    names: tuple[str, ...] = spec(_list_of(_ident, 32), "tensor names, in layer order")
    shapes: tuple[tuple[int, ...], ...] = spec(_list_of(_shape, 32), "tensor shapes")
    tensors: tuple[bytes, ...] = spec(
        _list_of(_blob(4 * MAX_TENSOR_ELEMENTS), 32), "float32 tensor bytes"
    )
    refused: tuple[str, ...] = spec(
        _list_of(_text(MAX_TERMS_CHARS), MAX_REFUSED),
        "actors the learner refuses, each '<instance> <one-line reason>'",
    )

    family: ClassVar[str] = "params"

    @staticmethod
    def pack(tensors: dict[str, Any]) -> dict[str, Any]:
        """The names, shapes and tensors fields of named float32 arrays (in their order)."""
        import numpy as np

        arrays = {k: np.ascontiguousarray(v, dtype="<f4") for k, v in tensors.items()}
        return {
            "names": tuple(arrays),
            "shapes": tuple(tuple(int(d) for d in v.shape) for v in arrays.values()),
            "tensors": tuple(v.tobytes() for v in arrays.values()),
        }

    def arrays(self) -> dict[str, Any]:
        """The tensors as validated float32 numpy arrays, by name."""
        if not len(self.names) == len(self.shapes) == len(self.tensors):
            raise MessageError("params: names, shapes and tensors differ in length")
        out: dict[str, Any] = {}
        for name, shape, blob in zip(self.names, self.shapes, self.tensors, strict=True):
            count = math.prod(shape)  # exact: np.prod wraps around past 2**63
            out[name] = _finite_array(blob, "<f4", count, f"params.{name}").reshape(shape)
        return out

    def validate(self) -> None:
        """Cross-field checks, run by :func:`decode`."""
        self.arrays()


FRAME_ENCODINGS = ("raw", "jpeg", "png")
"""How a frame's pixels travel: raw row-major uint8, or a JPEG/PNG file's bytes."""


@dataclass(frozen=True)
class Frame(Message):
    """One image of an overhead camera (``camera/<cam>``).

    ``data`` holds the pixels: with ``raw`` encoding ``height * width * channels`` uint8 bytes,
    row-major, channels in BGR order (OpenCV's); with ``jpeg``/``png`` the compressed file,
    decoded (and checked against the stated size) by the receiver, not on the bus's thread.
    Pixel frame: u to the right, v down, (0, 0) the top-left pixel's centre.
    """

    cam: str = spec(_ident, "camera id")
    index: int = spec(_int(0, 2**62), "frame number since the camera started")
    stamp: float = spec(_STAMP, "capture time [s, Unix epoch]")
    width: int = spec(_int(1, MAX_IMAGE_SIDE_PX), "image width [px]")
    height: int = spec(_int(1, MAX_IMAGE_SIDE_PX), "image height [px]")
    channels: int = spec(_int(1, 3), "1 (mono) or 3 (BGR)")
    encoding: str = spec(_choice(FRAME_ENCODINGS), "raw, jpeg or png")
    data: bytes = spec(_blob(MAX_FRAME_BYTES), "the pixels (see the class documentation)")

    family: ClassVar[str] = "camera"
    max_bytes: ClassVar[int] = MAX_FRAME_BYTES

    def validate(self) -> None:
        """Cross-field checks, run by :func:`decode` (compressed data is checked on decoding)."""
        if self.channels == 2:
            raise MessageError("camera.channels: must be 1 or 3")
        if self.encoding == "raw":
            expected = self.width * self.height * self.channels
            if len(self.data) != expected:
                raise MessageError(
                    f"camera.data: {len(self.data)} bytes, expected {self.width}x{self.height}"
                    f"x{self.channels} = {expected}"
                )
        elif not self.data:
            raise MessageError(f"camera.data: empty {self.encoding} image")


MESSAGE_TYPES: tuple[type[Message], ...] = (
    Truth,
    Pose,
    Sense,
    Cmd,
    Led,
    Stop,
    Frame,
    Status,
    Log,
    Experience,
    Params,
)
"""Every top-level message class."""

M = TypeVar("M", bound=Message)


@functools.cache
def _wire_names(cls: type[Message]) -> tuple[str, ...]:
    """The fields of ``cls`` on the wire, in order: :func:`_schema`'s names, computed once per
    class (``dataclasses.fields`` per message was most of encoding's cost)."""
    return tuple(name for name, _ in _schema(cls)[0])  # type: ignore[arg-type]


@functools.cache
def _off_wire(cls: type[Message]) -> tuple[str, ...]:
    """The fields of ``cls`` that are not on the wire: a nested entry's unused header."""
    wired = set(_wire_names(cls))  # type: ignore[arg-type]
    return tuple(f.name for f in fields(cls) if f.name not in wired)


def to_wire(msg: Message) -> dict[str, Any]:
    """The map that :func:`encode` packs: ``v`` and the fields on the wire (nested entries as
    maps without their unused header); :func:`from_wire` is its inverse.

    A message is a frozen dataclass without ``__slots__`` or extra attributes, so its
    ``__dict__`` is its fields in order: copying it is several times faster than a ``getattr``
    per field (tests/test_messages.py checks the map against the fields on every message type).
    """
    out: dict[str, Any] = {"v": SCHEMA_VERSION}
    out.update(msg.__dict__)
    for name, value in out.items():
        if type(value) is tuple and value and isinstance(value[0], Message):
            out[name] = [_entry_to_wire(v) for v in value]
    return out


def _entry_to_wire(msg: Message) -> dict[str, Any]:
    out = msg.__dict__.copy()
    for name in _off_wire(type(msg)):  # type: ignore[arg-type]
        del out[name]
    return out


def wire_encoding(cls: type[Message]) -> str:
    """The Zenoh encoding a message of ``cls`` is published with, so that other Zenoh tools can
    tell what a payload holds: ``application/msgpack;swarm/<family>/v<schema version>``."""
    return f"application/msgpack;swarm/{cls.family}/v{SCHEMA_VERSION}"


_ENCODER = msgspec.msgpack.Encoder()
"""Packs a wire map to the bytes ``msgpack.packb(..., use_bin_type=True)`` gives (the same
smallest int forms, float64, str and bin), about three times faster (tests/test_messages.py
compares the two on every kind of message)."""


def encode(msg: Message) -> bytes:
    """Serialise ``msg`` to msgpack bytes."""
    return _ENCODER.encode(to_wire(msg))


@functools.cache
def _schema(cls: type[Message]) -> tuple[tuple[tuple[str, Check], ...], frozenset[str]]:
    """The (name, validator) pairs of a message class on the wire, and its allowed keys."""
    nested = cls is SenseEntry
    checks = tuple(
        (f.name, f.metadata["check"])
        for f in fields(cls)
        if not (nested and f.name in ("seq", "t"))
    )
    known = frozenset(name for name, _ in checks) | ({"v"} if not nested else set())
    return checks, known


def _build(cls: type[M], data: dict[Any, Any], where: str) -> M:
    checks, known = _schema(cls)  # type: ignore[arg-type]
    values: dict[str, Any] = {"seq": 0, "t": 0.0} if cls is SenseEntry else {}
    for name, check in checks:
        if name not in data:
            raise MessageError(f"{where}: missing field {name!r}")
        values[name] = check(data[name], f"{where}.{name}")
    if len(data) > len(known) or not known.issuperset(data):
        extra = set(data) - known
        raise MessageError(f"{where}: unknown fields {sorted(map(str, extra))}")
    msg = cls(**values)
    validate = getattr(msg, "validate", None)
    if validate is not None:
        validate()
    return msg


def _check_version(cls: type[Message], data: dict[Any, Any]) -> None:
    version = data.get("v")
    if type(version) is not int or version != SCHEMA_VERSION:  # True == 1 == 1.0 in Python
        raise MessageError(
            f"{cls.family}: schema version {_show(version)}, expected {SCHEMA_VERSION}"
        )


def from_wire(cls: type[M], data: dict[str, Any]) -> M:
    """Validate a wire map (what :func:`encode` packs: the fields and ``v``) as message type
    ``cls``; raise :class:`MessageError` as :func:`decode` does."""
    _check_version(cls, data)
    return _build(cls, data, cls.family)


# --------------------------------------------------------------------------------------------
# The fast path: msgspec validates a payload in C against a Struct made from the same checks
# --------------------------------------------------------------------------------------------
#
# Each check above that msgspec can state exactly carries its msgspec type (``fast``), and the
# combinators say what they combine (``optional``, ``items``, ``nested``). A class all of whose
# checks have a type, and that has no ``validate``, gets a Struct of its wire map; a payload
# that passes it is a valid message, built without a Python check per field. A payload that
# fails it goes through the Python checks, which raise the error named field by field (and
# decide, should the two ever disagree). tests/test_messages.py runs every case both ways.


def _fast_type(check: Check) -> Any | None:
    """The msgspec type accepting what ``check`` accepts, or None if there is none."""
    if hasattr(check, "fast"):
        return check.fast
    if hasattr(check, "optional"):
        inner = _fast_type(check.optional)
        return None if inner is None else inner | None
    if hasattr(check, "items"):
        item, max_len = check.items
        inner = _fast_type(item)
        if inner is None:
            return None
        return Annotated[list[inner], Meta(max_length=max_len)]  # type: ignore[valid-type]
    if hasattr(check, "nested"):
        return _fast_struct(check.nested)
    return None


@functools.cache
def _fast_struct(cls: type[Message]) -> Any | None:
    """The msgspec Struct of ``cls``'s wire map (with ``v`` at the top level), or None."""
    if hasattr(cls, "validate"):
        return None
    checks, _ = _schema(cls)  # type: ignore[arg-type]
    kinds: list[tuple[str, Any]] = [] if cls is SenseEntry else [("v", Literal[SCHEMA_VERSION])]
    for name, check in checks:
        kind = _fast_type(check)
        if kind is None:
            return None
        kinds.append((name, kind))
    return msgspec.defstruct(f"{cls.__name__}Wire", kinds, forbid_unknown_fields=True, frozen=True)


@functools.cache
def _fast_decoder(cls: type[Message]) -> msgspec.msgpack.Decoder[Any] | None:
    struct = _fast_struct(cls)  # type: ignore[arg-type]
    return None if struct is None else msgspec.msgpack.Decoder(struct)


@functools.cache
def _layout(cls: type[Message]) -> tuple[tuple[str, ...], Any, tuple[str, ...]]:
    """How :func:`_from_struct` fills ``cls``: its wire names, a getter of all of them, and the
    names holding lists (tuples in the message)."""
    names = _wire_names(cls)  # type: ignore[arg-type]
    checks = dict(_schema(cls)[0])  # type: ignore[arg-type]
    lists = tuple(n for n in names if hasattr(checks[n], "items"))
    return names, operator.attrgetter(*names), lists


def _entries(items: list[Any]) -> tuple[Any, ...]:
    """Sense entries from their validated Structs (their unused header zero)."""
    names, get, _ = _layout(SenseEntry)
    new = object.__new__
    out = []
    for item in items:
        msg = new(SenseEntry)
        d = msg.__dict__
        d["seq"] = 0
        d["t"] = 0.0
        d.update(zip(names, get(item), strict=True))
        out.append(msg)
    return tuple(out)


def _from_struct(cls: type[M], wire: Any) -> M:
    """The message of a validated Struct: the frozen dataclass filled in directly (its checks
    passed already), lists as tuples and nested Structs as their messages."""
    if cls is SenseEntry:
        return _entries([wire])[0]
    names, get, lists = _layout(cls)  # type: ignore[arg-type]
    msg = object.__new__(cls)
    values = msg.__dict__
    values.update(zip(names, get(wire), strict=True))
    for name in lists:
        items = values[name]
        nested = bool(items) and isinstance(items[0], msgspec.Struct)
        values[name] = _entries(items) if nested else tuple(items)
    return msg


def decode(cls: type[M], payload: bytes | bytearray | memoryview) -> M:
    """Parse and validate a payload as message type ``cls``; raise :class:`MessageError`."""
    return decode_wire(cls, payload)[0]


def decode_wire(cls: type[M], payload: bytes | bytearray | memoryview) -> tuple[M, Any]:
    """:func:`decode`, and the validated wire map: a msgspec Struct on the fast path (see
    above; ``msgspec.json.encode`` writes it as JSON), else the map as unpacked."""
    wire = _fast_wire(cls, payload)
    if wire is not None:
        return _from_struct(cls, wire), wire
    data = unpack(cls, payload)
    return _build(cls, data, cls.family), data


def _fast_wire(cls: type[Message], payload: bytes | bytearray | memoryview) -> Any | None:
    """The payload's validated msgspec Struct on the fast path, or None: no fast path for
    ``cls``, a payload too large, or one msgspec refuses (the Python checks then say what is
    wrong)."""
    decoder = _fast_decoder(cls)  # type: ignore[arg-type]
    if decoder is None or len(payload) > cls.max_bytes:
        return None
    try:
        return decoder.decode(payload)
    except (msgspec.ValidationError, msgspec.DecodeError):
        return None


def validate_wire(cls: type[Message], payload: bytes | bytearray | memoryview) -> Any:
    """The validated wire map of a payload for message type ``cls``, as :func:`decode_wire`
    gives it, without building the message (for a reader that needs only its map, and
    ``seq`` and ``t``: ``wire.seq`` of a Struct, ``wire["seq"]`` of a map); raise
    :class:`MessageError` as :func:`decode` does."""
    wire = _fast_wire(cls, payload)
    return wire if wire is not None else decode_wire(cls, payload)[1]


def unpack(cls: type[Message], payload: bytes | bytearray | memoryview) -> dict[str, Any]:
    """The wire map of a payload for message type ``cls``: its size, msgpack, map and schema
    version checked, its fields not (:func:`_build` validates them): the Python path of
    :func:`decode_wire`."""
    if len(payload) > cls.max_bytes:
        raise MessageError(f"{cls.family}: payload of {len(payload)} bytes is too large")
    try:
        data = msgpack.unpackb(bytes(payload), raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises several unrelated types on garbage
        raise MessageError(f"{cls.family}: not msgpack: {type(exc).__name__}") from None
    if not isinstance(data, dict):
        raise MessageError(f"{cls.family}: expected a map, got {type(data).__name__}")
    _check_version(cls, data)
    return data


def entry(
    id: str,
    bearing: float,
    distance: float,
    *,
    leader: bool = False,
    obstacle: bool = False,
    radius: float = 0.0365,
    wall: bool = False,
) -> SenseEntry:
    """Build a :class:`SenseEntry` (its unused header set to zero; a ``wall`` has radius 0)."""
    return SenseEntry(
        seq=0,
        t=0.0,
        id=id,
        bearing=bearing,
        distance=distance,
        leader=leader,
        obstacle=obstacle,
        radius=0.0 if wall else radius,
        wall=wall,
    )


def field_docs(cls: type[Message]) -> dict[str, str]:
    """Each field's documentation (units and frame), for docs and ``--help``."""
    return {f.name: f.metadata["doc"] for f in fields(cls)}
