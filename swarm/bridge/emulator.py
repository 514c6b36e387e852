"""Emulated Spheros: the robot's side of the link, byte for byte, and a server for spherov2.

:class:`EmulatedSphero` is one SPRK+ as its firmware behaves on the link: it ignores commands
until the host writes the anti-DoS key, reassembles the 20-byte BLE pieces into Sphero API v1
packets (:mod:`swarm.bridge.packets`, our own parser, not spherov2's), checks their checksums,
executes roll, heading, stabilisation, LED, motion-timeout, option and power-state commands,
and answers as the robot does. Its motion is (vx, vy) in the world frame through its *true*
calibration, which the bridge only knows by calibrating; it keeps rolling when the link drops
(as a robot does unless its motion timeout is armed), and stops by itself after the motion
timeout when that is armed.

:class:`EmulatorServer` serves several such robots over spherov2's TCP adapter protocol
(``spherov2.adapter.tcp_server``: scan, find, connect, notify, write), one TCP connection per
robot link, and injects the failures users meet: robots that are not found, refused
connections, links that drop, delayed answers, corrupt bytes and bad checksums.
"""

from __future__ import annotations

import contextlib
import logging
import random
import socket
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from swarm.bridge.inventory import Calibration, roll_to_velocity
from swarm.bridge.link import (
    ANTI_DOS_KEY,
    ANTI_DOS_UUID,
    COMMAND_UUID,
    OP_END,
    OP_FIND,
    OP_INIT,
    OP_SCAN,
    OP_SET_CALLBACK,
    OP_WRITE,
    RE_ERROR,
    RE_OK,
    RE_ON_DATA,
    RESPONSE_UUID,
)
from swarm.bridge.packets import (
    OPTION_MOTION_TIMEOUT,
    Command,
    CoreCid,
    Did,
    Framer,
    Mrsp,
    Response,
    RollMode,
    SpheroCid,
    chunks,
    parse_command,
)

log = logging.getLogger(__name__)

FIRMWARE_MOTION_TIMEOUT_MS = 2000
"""A Sphero's motion timeout after waking, before a host sets one [ms]."""


@dataclass(frozen=True)
class Roll:
    """One roll command as the robot received it."""

    speed: int
    heading: int
    mode: int
    t: float
    """Arrival time [s, Unix epoch]."""


@dataclass
class RobotCounters:
    """What one emulated robot received."""

    packets: int = 0
    corrupt: int = 0
    """Command packets dropped for a bad checksum or framing."""
    ignored: int = 0
    """Command bytes written before the anti-DoS key (ignored, as a robot does)."""
    by_command: dict[str, int] = field(default_factory=dict)
    motion_timeouts: int = 0
    """Times the robot stopped by itself: no roll within its armed motion timeout."""


class EmulatedSphero:
    """One emulated SPRK+ (thread-safe: the server's link thread and the publish loop use it)."""

    def __init__(
        self,
        robot: str,
        name: str,
        address: str,
        truth: Calibration,
        battery_v: float = 7.9,
        clock: Callable[[], float] = time.time,
    ) -> None:
        self.robot = robot
        self.name = name
        self.address = address
        self.truth = truth
        self.battery_v = battery_v
        self._clock = clock
        self._lock = threading.Lock()
        self.counters = RobotCounters()
        self.rolls: list[Roll] = []
        """Every roll received, newest last (bounded)."""
        self.connected = False
        self._framer = Framer("command")
        self._unlocked = False
        self._speed = 0
        self._heading = 0
        self._facing = 0
        self._last_roll = 0.0
        self._motion_timeout_ms = FIRMWARE_MOTION_TIMEOUT_MS
        self._persistent = 0
        self._temporary = 0
        self.stabilized = True
        self.led = (0, 0, 0)
        self.back_led = 0

    # ---- the link ----

    def link_up(self) -> None:
        """A host connected: the anti-DoS key must be written again, a new byte stream starts."""
        with self._lock:
            self.connected = True
            self._unlocked = False
            self._framer = Framer("command")

    def link_down(self) -> None:
        """The link dropped. The robot keeps doing what it was told (see the module's doc)."""
        with self._lock:
            self.connected = False

    def write(self, uuid: str, data: bytes) -> list[bytes]:
        """The host wrote ``data`` to characteristic ``uuid``; return the response packets."""
        uuid = uuid.lower()
        with self._lock:
            if uuid == ANTI_DOS_UUID:
                self._unlocked = bytes(data) == ANTI_DOS_KEY
                return []
            if uuid != COMMAND_UUID:
                return []  # TX power, wake: accepted, no answer
            if not self._unlocked:
                self.counters.ignored += len(data)
                return []
            packets = self._framer.feed(data)
            self.counters.corrupt += self._framer.corrupt
            self._framer.corrupt = 0
            out: list[bytes] = []
            for raw in packets:
                cmd = parse_command(raw)
                self.counters.packets += 1
                reply = self._execute(cmd)
                if cmd.answer:
                    out.append(reply.build())
            return out

    def _execute(self, cmd: Command) -> Response:
        name = _command_name(cmd)
        self.counters.by_command[name] = self.counters.by_command.get(name, 0) + 1
        d = cmd.data

        def ok(data: bytes = b"") -> Response:
            return Response(Mrsp.OK, cmd.seq, data)

        def bad(code: int = Mrsp.BAD_FORMAT) -> Response:
            return Response(code, cmd.seq)

        if cmd.did == Did.CORE:
            if cmd.cid == CoreCid.PING:
                return ok()
            if cmd.cid == CoreCid.GET_VERSIONS:
                return ok(bytes([2, 3, 1, 7, 3, 4, 0x33, 0x44]))  # a SPRK+'s record
            if cmd.cid == CoreCid.GET_POWER_STATE:
                v = round(self.battery_v * 100)
                state = 2 if self.battery_v >= 7.0 else 3 if self.battery_v >= 6.6 else 4
                return ok(struct.pack(">2B3H", 1, state, v, 12, 600))
            if cmd.cid == CoreCid.SLEEP:
                self._speed = 0
                return ok()
            return bad(Mrsp.UNKNOWN_COMMAND)
        if cmd.did != Did.SPHERO:
            return bad(Mrsp.UNKNOWN_COMMAND)
        cid = cmd.cid
        if cid == SpheroCid.ROLL:
            if len(d) not in (4, 5):
                return bad()
            speed, heading, mode = d[0], (d[1] << 8) | d[2], d[3]
            if heading > 359 or mode > 2:
                return bad(Mrsp.BAD_PARAMETER)
            if len(d) == 5 and d[4]:  # reverse flag: drive backwards
                heading = (heading + 180) % 360
            now = self._clock()
            self.rolls.append(Roll(speed, heading, mode, now))
            if len(self.rolls) > 10_000:
                del self.rolls[:5_000]
            self._last_roll = now
            self._facing = heading
            self._heading = heading
            self._speed = speed if mode == RollMode.GO else 0
            return ok()
        if cid == SpheroCid.SET_HEADING:
            if len(d) != 2:
                return bad()
            # Where the robot faces now is called heading h from here on.
            h = ((d[0] << 8) | d[1]) % 360
            offset = self.truth.heading_offset_deg - self._facing + h
            self.truth = Calibration(offset % 360.0, self.truth.speed_per_mps)
            self._facing = self._heading = h
            return ok()
        if cid == SpheroCid.SET_STABILIZATION and len(d) == 1:
            self.stabilized = bool(d[0])
            return ok()
        if cid == SpheroCid.SET_ROTATION_RATE and len(d) == 1:
            return ok()
        if cid == SpheroCid.SET_MAIN_LED and len(d) in (3, 4):
            self.led = (d[0], d[1], d[2])
            return ok()
        if cid == SpheroCid.SET_BACK_LED and len(d) == 1:
            self.back_led = d[0]
            return ok()
        if cid == SpheroCid.SET_MOTION_TIMEOUT and len(d) == 2:
            self._motion_timeout_ms = (d[0] << 8) | d[1]
            return ok()
        if cid == SpheroCid.SET_PERSISTENT_OPTIONS and len(d) == 4:
            self._persistent = int.from_bytes(d, "big")
            return ok()
        if cid == SpheroCid.GET_PERSISTENT_OPTIONS:
            return ok(self._persistent.to_bytes(4, "big"))
        if cid == SpheroCid.SET_TEMPORARY_OPTIONS and len(d) == 4:
            self._temporary = int.from_bytes(d, "big")
            return ok()
        if cid in {c.value for c in SpheroCid}:
            return bad()
        return bad(Mrsp.UNKNOWN_COMMAND)

    # ---- the robot's motion ----

    @property
    def motion_timeout_armed(self) -> bool:
        """Whether the firmware stops the robot by itself (option bit set, timeout > 0)."""
        flags = self._persistent | self._temporary
        return bool(flags & OPTION_MOTION_TIMEOUT) and self._motion_timeout_ms > 0

    def velocity(self) -> tuple[float, float]:
        """The ground velocity the robot drives at now [m/s, world frame]."""
        with self._lock:
            late = self._clock() - self._last_roll > self._motion_timeout_ms / 1000.0
            if self._speed and self.motion_timeout_armed and late:
                self._speed = 0
                self.counters.motion_timeouts += 1
            if not self._speed or not self.stabilized:
                return 0.0, 0.0
            return roll_to_velocity(self._speed, self._heading, self.truth)

    def last_roll(self) -> Roll | None:
        """The newest roll received."""
        with self._lock:
            return self.rolls[-1] if self.rolls else None


def _command_name(cmd: Command) -> str:
    try:
        if cmd.did == Did.CORE:
            return CoreCid(cmd.cid).name.lower()
        if cmd.did == Did.SPHERO:
            return SpheroCid(cmd.cid).name.lower()
    except ValueError:
        pass
    return f"{cmd.did:02x}:{cmd.cid:02x}"


@dataclass(frozen=True)
class Faults:
    """Failures the server injects."""

    not_found: frozenset[str] = frozenset()
    """Robot ids that no scan finds and no connection reaches."""
    drop_after: float = 0.0
    """Drop each link this long after it connects [s]; 0: never."""
    delay: float = 0.0
    """Delay every answer [s]."""
    corrupt: float = 0.0
    """Probability that an answer packet has one byte flipped."""
    bad_checksum: float = 0.0
    """Probability that an answer packet's checksum is wrong."""
    connect_fail: float = 0.0
    """Probability that a connection attempt is refused."""


@dataclass
class ServerCounters:
    """What the server did."""

    connections: int = 0
    links: int = 0
    refused: int = 0
    dropped_links: int = 0
    corrupted: int = 0
    bad_checksums: int = 0
    bad_requests: int = 0


class EmulatorServer:
    """spherov2's TCP adapter protocol over a set of :class:`EmulatedSphero` (see the module)."""

    def __init__(
        self,
        robots: list[EmulatedSphero],
        host: str = "127.0.0.1",
        port: int = 0,
        faults: Faults | None = None,
        seed: int = 0,
        on_write: Callable[[EmulatedSphero], None] | None = None,
    ) -> None:
        """``on_write(robot)``: called on the link's thread after each write to a robot (a
        robot acts on a roll when it arrives: the caller republishes its motion then)."""
        self.robots = {r.address: r for r in robots}
        self._on_write = on_write
        self.faults = faults if faults is not None else Faults()
        self.counters = ServerCounters()
        self._rng = random.Random(seed)
        self._rng_lock = threading.Lock()
        self._sock = socket.create_server((host, port), reuse_port=False)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.port = self._sock.getsockname()[1]
        self._closing = threading.Event()
        self._conns: set[socket.socket] = set()
        self._conns_lock = threading.Lock()
        self._connect_lock = threading.Lock()
        self._thread = threading.Thread(target=self._accept, name="emulator-accept", daemon=True)

    def __enter__(self) -> EmulatorServer:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Stop accepting and drop every link."""
        self._closing.set()
        with contextlib.suppress(OSError):
            self._sock.shutdown(socket.SHUT_RDWR)
        self._sock.close()
        with self._conns_lock:
            conns = list(self._conns)
        for c in conns:
            _shut(c)
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)

    def _chance(self, p: float) -> bool:
        if p <= 0:
            return False
        with self._rng_lock:
            return self._rng.random() < p

    def _accept(self) -> None:
        while not self._closing.is_set():
            try:
                conn, _ = self._sock.accept()
            except OSError:
                return
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self.counters.connections += 1
            with self._conns_lock:
                self._conns.add(conn)
            threading.Thread(target=self._serve, args=(conn,), daemon=True).start()

    def _visible(self) -> list[EmulatedSphero]:
        return [r for r in self.robots.values() if r.robot not in self.faults.not_found]

    def _serve(self, conn: socket.socket) -> None:
        robot: EmulatedSphero | None = None
        drop_timer: threading.Timer | None = None
        send_lock = threading.Lock()

        def send(data: bytes) -> None:
            with send_lock:
                conn.sendall(data)

        try:
            while not self._closing.is_set():
                op = _recv(conn, 1)[0]
                if op == OP_END:
                    break
                if op == OP_SCAN:
                    timeout = struct.unpack("!f", _recv(conn, 4))[0]
                    self._closing.wait(min(max(timeout, 0.0), 0.5))
                    found = self._visible()
                    out = bytes([RE_OK]) + len(found).to_bytes(2, "big")
                    for r in found:
                        out += _str(r.name) + _str(r.address)
                    send(out)
                elif op == OP_FIND:
                    name = _recv(conn, int.from_bytes(_recv(conn, 2), "big")).decode("utf-8")
                    timeout = struct.unpack("!f", _recv(conn, 4))[0]
                    hit = next((r for r in self._visible() if r.name == name), None)
                    if hit is None:
                        self._closing.wait(
                            min(max(timeout, 0.0), 30.0)
                        )  # a scan that finds nothing
                        send(bytes([RE_ERROR, 0, 0]))
                    else:
                        send(bytes([RE_OK]) + _str(hit.name) + _str(hit.address))
                elif op in (OP_INIT, OP_SET_CALLBACK, OP_WRITE):
                    head = _recv(conn, 3)
                    seq, size = head[0], int.from_bytes(head[1:], "big")
                    arg = _recv(conn, size).decode("ascii", "replace")
                    if op == OP_INIT:
                        robot, err = self._connect(arg)
                        if err:
                            send(bytes([RE_ERROR]) + _str(err) + bytes([seq]))
                            continue
                        if self.faults.drop_after > 0:
                            drop_timer = threading.Timer(
                                self.faults.drop_after, self._drop, (conn,)
                            )
                            drop_timer.daemon = True
                            drop_timer.start()
                        send(bytes([RE_OK, seq]))
                    elif op == OP_SET_CALLBACK:
                        send(bytes([RE_OK, seq]))
                    else:
                        data = _recv(conn, int.from_bytes(_recv(conn, 2), "big"))
                        if robot is None:
                            send(bytes([RE_ERROR]) + _str("not connected") + bytes([seq]))
                            continue
                        try:
                            answers = robot.write(arg, data)
                        except ValueError:
                            answers = []
                        if self._on_write is not None:
                            self._on_write(robot)
                        send(bytes([RE_OK, seq]))
                        for packet in answers:
                            self._notify(send, packet)
                else:
                    self.counters.bad_requests += 1
                    break
        except (OSError, EOFError):
            pass
        finally:
            if drop_timer is not None:
                drop_timer.cancel()
            if robot is not None:
                robot.link_down()
            with self._conns_lock:
                self._conns.discard(conn)
            _shut(conn)

    def _connect(self, address: str) -> tuple[EmulatedSphero | None, str]:
        with self._connect_lock:  # two hosts racing for one robot: one wins
            return self._connect_locked(address)

    def _connect_locked(self, address: str) -> tuple[EmulatedSphero | None, str]:
        robot = self.robots.get(address)
        if robot is None or robot.robot in self.faults.not_found:
            self.counters.refused += 1
            return None, f"Device with address {address} was not found."
        if robot.connected:
            self.counters.refused += 1
            return None, f"{robot.name} is already connected to another host"
        if self._chance(self.faults.connect_fail):
            self.counters.refused += 1
            return None, f"failed to connect to {robot.name} (injected)"
        robot.link_up()
        self.counters.links += 1
        return robot, ""

    def _drop(self, conn: socket.socket) -> None:
        self.counters.dropped_links += 1
        _shut(conn)

    def _notify(self, send: Callable[[bytes], None], packet: bytes) -> None:
        if self.faults.delay > 0:
            time.sleep(self.faults.delay)
        data = bytearray(packet)
        if self._chance(self.faults.bad_checksum):
            data[-1] ^= 0xFF
            self.counters.bad_checksums += 1
        if self._chance(self.faults.corrupt):
            with self._rng_lock:
                i = self._rng.randrange(len(data))
            data[i] ^= 1 << (i % 8)
            self.counters.corrupted += 1
        uuid = RESPONSE_UUID.encode("ascii")
        for piece in chunks(bytes(data)):
            send(
                bytes([RE_ON_DATA])
                + len(uuid).to_bytes(2, "big")
                + uuid
                + bytes([len(piece)])
                + piece
            )


def _recv(conn: socket.socket, n: int) -> bytes:
    data = bytearray()
    while len(data) < n:
        piece = conn.recv(n - len(data))
        if not piece:
            raise EOFError
        data += piece
    return bytes(data)


def _str(text: str) -> bytes:
    raw = text.encode("utf-8")[:0xFFFF]
    return len(raw).to_bytes(2, "big") + raw


def _shut(conn: socket.socket) -> None:
    with contextlib.suppress(OSError):
        conn.shutdown(socket.SHUT_RDWR)
    conn.close()


def emulated_fleet(
    robots: tuple[str, ...],
    speed_per_mps: float,
    heading_spread: float = 0.0,
    gain_spread: float = 0.0,
    seed: int = 0,
    battery_v: float = 7.9,
) -> list[EmulatedSphero]:
    """One emulated robot per id, named ``SK-<id>``, with true calibrations drawn from ``seed``."""
    from swarm.bridge.config import emulated_name

    rng = random.Random(seed)
    out = []
    for i, rid in enumerate(robots):
        offset = rng.uniform(-heading_spread, heading_spread) % 360.0 if heading_spread else 0.0
        gain = speed_per_mps * (1.0 + rng.uniform(-gain_spread, gain_spread))
        address = f"EE:00:00:00:{(i >> 8) & 0xFF:02X}:{i & 0xFF:02X}"
        out.append(
            EmulatedSphero(rid, emulated_name(rid), address, Calibration(offset, gain), battery_v)
        )
    return out


def led_fields(rgb: tuple[int, int, int]) -> dict[str, Any]:
    """A robot's LED bytes as a Led message's colour at full scale and brightness (the bridge
    sends colour times brightness; the renderer multiplies them back)."""
    top = max(rgb)
    if top == 0:
        return {"r": 0, "g": 0, "b": 0, "brightness": 0.0}
    r, g, b = (min(255, round(c * 255 / top)) for c in rgb)
    return {"r": r, "g": g, "b": b, "brightness": top / 255.0}
