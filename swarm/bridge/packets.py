"""Sphero API v1 packets (SPRK+, BB-8, Ollie): build, parse and frame them, checksums included.

Our own codec of the packets that a host and a Sphero exchange over the robot's BLE command
and response characteristics, after the public *Sphero API 1.20* document:

- command (host -> robot): ``FF FF|FE DID CID SEQ DLEN <data> CHK``; SOP2 ``FF`` asks for a
  reply, ``FE`` does not; ``DLEN`` counts the data and the checksum;
- response (robot -> host): ``FF FF MRSP SEQ DLEN <data> CHK``;
- asynchronous message (robot -> host): ``FF FE ID DLEN_MSB DLEN_LSB <data> CHK``;
- ``CHK``: the bitwise complement of the low byte of the sum of every byte after the two SOPs.

The emulated Sphero (:mod:`swarm.bridge.emulator`) parses commands with it; the bridge's link
(:mod:`swarm.bridge.link`) frames the robot's notifications with it and drops, and counts,
any packet whose checksum or framing is wrong before spherov2 sees it. spherov2 itself builds
the bridge's commands; the tests check that the two agree byte for byte.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

SOP1 = 0xFF
SOP2_ANSWER = 0xFF
"""Second start byte of a command that asks for a response, and of every response."""
SOP2_ASYNC = 0xFE
"""Second start byte of an asynchronous message (and of a command that asks for none)."""

BLE_CHUNK = 20
"""Bytes per BLE write or notification: packets longer than this travel in pieces."""

MAX_DATA = 0xFE
"""Most data bytes of a command or response (DLEN is one byte and counts the checksum)."""


class Did(IntEnum):
    """Virtual device ids."""

    CORE = 0x00
    SPHERO = 0x02


class CoreCid(IntEnum):
    """Core device commands used here."""

    PING = 0x01
    GET_VERSIONS = 0x02
    GET_POWER_STATE = 0x20
    SLEEP = 0x22


class SpheroCid(IntEnum):
    """Sphero device commands used here."""

    SET_HEADING = 0x01
    SET_STABILIZATION = 0x02
    SET_ROTATION_RATE = 0x03
    SET_MAIN_LED = 0x20
    SET_BACK_LED = 0x21
    ROLL = 0x30
    SET_MOTION_TIMEOUT = 0x34
    SET_PERSISTENT_OPTIONS = 0x35
    GET_PERSISTENT_OPTIONS = 0x36
    SET_TEMPORARY_OPTIONS = 0x37


class Mrsp(IntEnum):
    """Response codes (``MRSP``)."""

    OK = 0x00
    ERROR = 0x01
    BAD_CHECKSUM = 0x02
    FRAGMENT = 0x03
    UNKNOWN_COMMAND = 0x04
    UNSUPPORTED = 0x05
    BAD_FORMAT = 0x06
    BAD_PARAMETER = 0x07


class RollMode(IntEnum):
    """The roll command's state byte."""

    STOP = 0
    GO = 1
    CALIBRATE = 2
    """Turn in place to the heading, speed ignored (how apps aim a robot)."""


OPTION_MOTION_TIMEOUT = 1 << 4
"""Option flag bit (persistent or temporary, as spherov2 encodes both) that arms the firmware's
motion timeout: with it set, a robot stops by itself when no roll arrives within the timeout."""


class PacketError(ValueError):
    """Bytes that are not a valid packet: framing, length or checksum."""


def checksum(body: bytes | bytearray) -> int:
    """The API v1 checksum of ``body`` (every byte after the two start bytes, before CHK)."""
    return 0xFF - (sum(body) & 0xFF)


@dataclass(frozen=True)
class Command:
    """A command packet from the host."""

    did: int
    cid: int
    seq: int
    data: bytes = b""
    answer: bool = True
    """Whether the host asked for a response (SOP2 ``FF``)."""

    def build(self) -> bytes:
        """The packet's bytes."""
        if len(self.data) > MAX_DATA:
            raise PacketError(f"command data of {len(self.data)} bytes, at most {MAX_DATA}")
        body = bytes([self.did, self.cid, self.seq, len(self.data) + 1]) + self.data
        sop2 = SOP2_ANSWER if self.answer else SOP2_ASYNC
        return bytes([SOP1, sop2]) + body + bytes([checksum(body)])


@dataclass(frozen=True)
class Response:
    """A response packet from the robot."""

    mrsp: int
    seq: int
    data: bytes = b""

    def build(self, *, bad_checksum: bool = False) -> bytes:
        """The packet's bytes (``bad_checksum``: with a wrong checksum, as a fault)."""
        body = bytes([self.mrsp, self.seq, len(self.data) + 1]) + self.data
        chk = checksum(body) ^ (0xFF if bad_checksum else 0)
        return bytes([SOP1, SOP2_ANSWER]) + body + bytes([chk])


@dataclass(frozen=True)
class AsyncMessage:
    """An asynchronous packet from the robot (power notifications, sensor streaming...)."""

    id_code: int
    data: bytes = b""

    def build(self) -> bytes:
        """The packet's bytes."""
        n = len(self.data) + 1
        body = bytes([self.id_code, n >> 8, n & 0xFF]) + self.data
        return bytes([SOP1, SOP2_ASYNC]) + body + bytes([checksum(body)])


def parse_command(packet: bytes | bytearray) -> Command:
    """One whole command packet; :class:`PacketError` if framing, length or checksum is bad."""
    if len(packet) < 7:
        raise PacketError(f"command of {len(packet)} bytes, at least 7")
    if packet[0] != SOP1 or packet[1] not in (SOP2_ANSWER, SOP2_ASYNC):
        raise PacketError(f"bad start bytes {packet[0]:02x} {packet[1]:02x}")
    dlen = packet[5]
    if len(packet) != 6 + dlen or dlen < 1:
        raise PacketError(f"DLEN {dlen} does not match a packet of {len(packet)} bytes")
    body = bytes(packet[2:-1])
    if checksum(body) != packet[-1]:
        raise PacketError("bad checksum")
    return Command(packet[2], packet[3], packet[4], bytes(packet[6:-1]), packet[1] == SOP2_ANSWER)


class Framer:
    """Reassembles packets from a byte stream that arrives in pieces (BLE's 20-byte chunks).

    ``kind``: ``"command"`` (the robot's side: only command packets) or ``"robot"`` (the host's
    side: responses and asynchronous messages). Complete, valid packets come out of
    :meth:`feed`; a packet with a bad checksum is dropped and counted in :attr:`corrupt`, and
    the framer resynchronises on the next start bytes, so one bad packet costs only itself.
    """

    def __init__(self, kind: str, max_buffer: int = 4096) -> None:
        if kind not in ("command", "robot"):
            raise ValueError(f"kind must be command or robot, got {kind!r}")
        self.kind = kind
        self.corrupt = 0
        """Packets dropped for a bad checksum or a bad length."""
        self.skipped_bytes = 0
        """Bytes thrown away while looking for a start of packet."""
        self._buf = bytearray()
        self._max = max_buffer

    def feed(self, data: bytes | bytearray) -> list[bytes]:
        """Add received bytes; return every complete packet whose checksum is right."""
        self._buf += data
        out: list[bytes] = []
        while True:
            start = self._find_start()
            if start is None:
                break
            if start:
                self.skipped_bytes += start
                del self._buf[:start]
            size = self._packet_size()
            if size is None:
                # The rest has not arrived yet, or this start's length byte is corrupt (too
                # big): a whole valid packet further on means the latter; resynchronise there.
                later = self._later_packet()
                if later is None:
                    break
                self.corrupt += 1
                del self._buf[:later]
                continue
            packet = bytes(self._buf[:size])
            if checksum(packet[2:-1]) == packet[-1]:
                out.append(packet)
                del self._buf[:size]
            else:
                # A wrong checksum: this start was corrupt or a false start; skip one byte and
                # look for the next start, so a valid packet behind it is not lost.
                self.corrupt += 1
                del self._buf[:1]
        if len(self._buf) > self._max:
            self.skipped_bytes += len(self._buf)
            self._buf.clear()
        return out

    def _find_start(self) -> int | None:
        second = (SOP2_ANSWER, SOP2_ASYNC)
        for i in range(len(self._buf) - 1):
            if self._buf[i] == SOP1 and self._buf[i + 1] in second:
                return i
        if self._buf and self._buf[-1] != SOP1:
            self.skipped_bytes += len(self._buf)
            self._buf.clear()
        elif len(self._buf) > 1:
            self.skipped_bytes += len(self._buf) - 1
            del self._buf[:-1]
        return None

    def _later_packet(self) -> int | None:
        """Offset of the first whole packet with a right checksum after the current start."""
        whole = self._buf
        for j in range(1, len(whole) - 1):
            if whole[j] != SOP1 or whole[j + 1] not in (SOP2_ANSWER, SOP2_ASYNC):
                continue
            self._buf = whole[j:]
            try:
                size = self._packet_size()
            finally:
                self._buf = whole
            if size is not None and checksum(whole[j + 2 : j + size - 1]) == whole[j + size - 1]:
                return j
        return None

    def _packet_size(self) -> int | None:
        b = self._buf
        if self.kind == "command":
            if len(b) < 6:
                return None
            size = 6 + b[5]
        elif b[1] == SOP2_ANSWER:
            if len(b) < 5:
                return None
            size = 5 + b[4]
        else:
            if len(b) < 5:
                return None
            size = 5 + ((b[3] << 8) | b[4])
        if len(b) < size:
            return None
        return size


def parse_response(packet: bytes) -> Response:
    """A response from :class:`Framer` (``kind="robot"``) whose SOP2 is ``FF``."""
    if len(packet) < 6 or packet[1] != SOP2_ANSWER:
        raise PacketError("not a response packet")
    return Response(packet[2], packet[3], packet[5:-1])


def chunks(packet: bytes, size: int = BLE_CHUNK) -> list[bytes]:
    """``packet`` cut into BLE-sized pieces, as a link carries it."""
    return [packet[i : i + size] for i in range(0, len(packet), size)] or [b""]
