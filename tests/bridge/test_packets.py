"""Tests of the Sphero API v1 codec: checksums, layouts, the framer, and agreement with spherov2."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from spherov2.controls.v1 import Packet as SpheroV2Packet

from swarm.bridge.packets import (
    MAX_DATA,
    AsyncMessage,
    Command,
    CoreCid,
    Did,
    Framer,
    Mrsp,
    PacketError,
    Response,
    SpheroCid,
    checksum,
    chunks,
    parse_command,
    parse_response,
)

ROLL = Command(Did.SPHERO, SpheroCid.ROLL, 7, bytes([60, 0, 90, 1, 0]))


def pieces(data: bytes, sizes: list[int]) -> list[bytes]:
    """``data`` cut into pieces of the given sizes, cycling through them."""
    out, i, k = [], 0, 0
    while i < len(data):
        n = sizes[k % len(sizes)]
        out.append(data[i : i + n])
        i, k = i + n, k + 1
    return out


def feed_all(framer: Framer, parts: list[bytes]) -> list[bytes]:
    out: list[bytes] = []
    for part in parts:
        out += framer.feed(part)
    return out


# ---- checksums and layouts ----


def test_checksum_is_the_complement_of_the_low_byte_of_the_sum() -> None:
    assert checksum(b"") == 0xFF
    assert checksum(bytes([0x00, 0x01, 0x52, 0x01])) == 0xAB
    assert checksum(bytes([0xFF, 0x02])) == 0xFF - 0x01  # the sum wraps at 256
    assert checksum(bytearray([0x80, 0x80])) == 0xFF


def test_ping_has_the_layout_of_the_api_document() -> None:
    # The Sphero API 1.20 document's ping with sequence number 0x52.
    ping = Command(Did.CORE, CoreCid.PING, 0x52).build()
    assert ping == bytes([0xFF, 0xFF, 0x00, 0x01, 0x52, 0x01, 0xAB])


def test_roll_command_layout() -> None:
    packet = ROLL.build()
    body = [0x02, 0x30, 0x07, 0x06, 60, 0, 90, 1, 0]
    assert packet == bytes([0xFF, 0xFF, *body, 0xFF - (sum(body) & 0xFF)])
    assert packet[-1] == 0x29
    assert packet[5] == len(ROLL.data) + 1  # DLEN counts the data and the checksum


def test_a_command_that_asks_for_no_answer_has_sop2_fe() -> None:
    packet = Command(Did.CORE, CoreCid.PING, 1, answer=False).build()
    assert packet[:2] == b"\xff\xfe"
    assert packet[-1] == checksum(packet[2:-1])


def test_command_data_is_at_most_max_data() -> None:
    assert len(Command(0, 0, 0, bytes(MAX_DATA)).build()) == 7 + MAX_DATA
    with pytest.raises(PacketError, match="at most"):
        Command(0, 0, 0, bytes(MAX_DATA + 1)).build()


def test_response_and_async_layouts() -> None:
    assert Response(Mrsp.OK, 9, b"\x01").build() == bytes(
        [0xFF, 0xFF, 0x00, 0x09, 0x02, 0x01, 0xFF - 0x0C]
    )
    bad = Response(Mrsp.OK, 9, b"\x01").build(bad_checksum=True)
    assert bad[-1] == (0xFF - 0x0C) ^ 0xFF
    msg = AsyncMessage(0x01, b"\x02").build()
    assert msg == bytes([0xFF, 0xFE, 0x01, 0x00, 0x02, 0x02, 0xFF - 0x05])


# ---- parse_command ----


@given(
    did=st.integers(0, 255),
    cid=st.integers(0, 255),
    seq=st.integers(0, 255),
    data=st.binary(max_size=MAX_DATA),
    answer=st.booleans(),
)
@settings(max_examples=200, deadline=None)
def test_parse_command_inverts_build(
    did: int, cid: int, seq: int, data: bytes, answer: bool
) -> None:
    cmd = Command(did, cid, seq, data, answer)
    assert parse_command(cmd.build()) == cmd
    assert parse_command(bytearray(cmd.build())) == cmd


@pytest.mark.parametrize(
    ("packet", "problem"),
    [
        (ROLL.build()[:-1] + bytes([ROLL.build()[-1] ^ 0x01]), "checksum"),
        (ROLL.build()[:5] + bytes([7]) + ROLL.build()[6:], "DLEN"),  # DLEN one too many
        (ROLL.build()[:5] + bytes([5]) + ROLL.build()[6:], "DLEN"),  # DLEN one too few
        (ROLL.build()[:-1], "DLEN"),  # the checksum missing
        (ROLL.build() + b"\x00", "DLEN"),  # a byte too many
        (b"\xff\xff\x00\x01\x52\x01", "at least 7"),
        (b"", "at least 7"),
        (b"\xfe" + ROLL.build()[1:], "start bytes"),
        (b"\xff\x00" + ROLL.build()[2:], "start bytes"),
    ],
)
def test_parse_command_rejects_bad_packets(packet: bytes, problem: str) -> None:
    with pytest.raises(PacketError, match=problem):
        parse_command(packet)


def test_parse_response_rejects_an_async_message() -> None:
    with pytest.raises(PacketError):
        parse_response(AsyncMessage(0x01, b"\x02\x03").build())
    assert parse_response(Response(Mrsp.BAD_PARAMETER, 4, b"ab").build()) == Response(
        Mrsp.BAD_PARAMETER, 4, b"ab"
    )


# ---- the framer ----


def test_framer_kind_is_checked() -> None:
    with pytest.raises(ValueError, match="kind"):
        Framer("host")


packet_lists = st.lists(
    st.one_of(
        st.builds(
            lambda m, s, d: Response(m, s, d).build(),
            st.integers(0, 255),
            st.integers(0, 255),
            st.binary(max_size=40),
        ),
        st.builds(
            lambda i, d: AsyncMessage(i, d).build(), st.integers(0, 255), st.binary(max_size=60)
        ),
    ),
    min_size=1,
    max_size=6,
)


@given(packets=packet_lists, sizes=st.lists(st.integers(1, 20), min_size=1, max_size=8))
@settings(max_examples=150, deadline=None)
def test_framer_reassembles_robot_packets_cut_anywhere(
    packets: list[bytes], sizes: list[int]
) -> None:
    framer = Framer("robot")
    assert feed_all(framer, pieces(b"".join(packets), sizes)) == packets
    assert framer.corrupt == 0 and framer.skipped_bytes == 0


@given(
    cmds=st.lists(
        st.builds(
            Command,
            st.integers(0, 255),
            st.integers(0, 255),
            st.integers(0, 255),
            st.binary(max_size=40),
            st.booleans(),
        ),
        min_size=1,
        max_size=6,
    ),
    sizes=st.lists(st.integers(1, 20), min_size=1, max_size=8),
)
@settings(max_examples=150, deadline=None)
def test_framer_reassembles_commands_cut_anywhere(cmds: list[Command], sizes: list[int]) -> None:
    framer = Framer("command")
    packets = [c.build() for c in cmds]
    out = feed_all(framer, pieces(b"".join(packets), sizes))
    assert [parse_command(p) for p in out] == cmds
    assert framer.corrupt == 0


def test_framer_drops_a_corrupt_packet_and_keeps_the_next() -> None:
    bad = Response(Mrsp.OK, 5, b"\x01\x02").build(bad_checksum=True)
    good = Response(Mrsp.OK, 6, b"\x03\x04").build()
    framer = Framer("robot")
    assert framer.feed(bad + good) == [good]
    assert framer.corrupt == 1
    # The same, arriving in BLE-sized pieces, and for a flipped data byte instead.
    flipped = bytearray(Response(Mrsp.OK, 7, b"\x10\x20\x30").build())
    flipped[6] ^= 0x04
    framer = Framer("robot")
    assert feed_all(framer, chunks(bytes(flipped) + good, 3)) == [good]
    assert framer.corrupt == 1
    assert framer.feed(good) == [good]  # and the framer is in step afterwards


def test_framer_drops_a_corrupt_command_and_keeps_the_next() -> None:
    bad = bytearray(ROLL.build())
    bad[-1] ^= 0x01
    good = Command(Did.CORE, CoreCid.PING, 8).build()
    framer = Framer("command")
    assert feed_all(framer, chunks(bytes(bad) + good, 4)) == [good]
    assert framer.corrupt == 1


def inflated_length() -> bytes:
    """A response whose DLEN byte has one bit flipped upwards (2 -> 18), as a noisy link does."""
    bad = bytearray(Response(Mrsp.OK, 5, b"\x01").build())
    bad[4] ^= 0x10
    return bytes(bad)


def test_framer_recovers_from_an_inflated_length_byte() -> None:
    goods = [Response(Mrsp.OK, seq).build() for seq in (6, 7, 8)]
    framer = Framer("robot")
    out = feed_all(framer, [inflated_length(), *goods])
    assert out == goods  # nothing valid is lost for good
    assert framer.corrupt == 1


def test_an_inflated_length_byte_costs_only_its_own_packet() -> None:
    good = Response(Mrsp.OK, 6).build()
    framer = Framer("robot")
    assert framer.feed(inflated_length() + good) == [good]


def test_framer_skips_junk_before_a_packet() -> None:
    good = Response(Mrsp.OK, 1, b"\x05").build()
    framer = Framer("robot")
    assert framer.feed(b"\x00\x12\xff\x34" + good) == [good]
    assert framer.skipped_bytes == 4 and framer.corrupt == 0
    # Junk in a piece of its own, and a lone start byte that is not followed by a second one.
    framer = Framer("robot")
    assert framer.feed(b"\x01\x02\x03") == []
    assert framer.feed(b"\xff") == []
    assert framer.feed(b"\x00" + good) == [good]
    assert framer.skipped_bytes == 5


def test_framer_finds_a_packet_behind_a_false_start() -> None:
    # Junk that ends in SOP1 makes FF FF look like a start one byte early.
    good = Response(Mrsp.OK, 2, b"\x07\x08").build()
    framer = Framer("robot")
    assert framer.feed(b"\x00\xff" + good) == [good]


def test_framer_frames_async_messages_between_responses() -> None:
    power = AsyncMessage(0x01, b"\x02").build()
    long_msg = AsyncMessage(0x03, bytes(range(1, 50))).build()  # longer than one BLE piece
    reply = Response(Mrsp.OK, 3).build()
    framer = Framer("robot")
    assert feed_all(framer, chunks(power + long_msg + reply)) == [power, long_msg, reply]
    assert framer.corrupt == 0


def test_framer_drops_an_oversized_buffer() -> None:
    framer = Framer("robot", max_buffer=64)
    # An async header announcing 1000 bytes that never come: the buffer is thrown away.
    assert framer.feed(b"\xff\xfe\x01\x03\xe8" + bytes(100)) == []
    assert framer.skipped_bytes == 105
    good = Response(Mrsp.OK, 1).build()
    assert framer.feed(good) == [good]


def test_chunks_cut_into_ble_pieces() -> None:
    data = bytes(range(45))
    assert chunks(data) == [data[:20], data[20:40], data[40:]]
    assert chunks(b"") == [b""]
    assert b"".join(chunks(data, 7)) == data


# ---- agreement with spherov2 ----


@pytest.mark.parametrize(
    ("did", "cid", "seq", "data"),
    [
        (Did.SPHERO, SpheroCid.ROLL, 0, [60, 0, 90, 1, 0]),
        (Did.SPHERO, SpheroCid.ROLL, 255, [255, 1, 103, 2, 1]),  # heading 359
        (Did.SPHERO, SpheroCid.SET_MAIN_LED, 17, [255, 0, 0]),
        (Did.SPHERO, SpheroCid.SET_MOTION_TIMEOUT, 3, [0x03, 0xE8]),
        (Did.CORE, CoreCid.GET_POWER_STATE, 200, []),
        (Did.CORE, CoreCid.PING, 0x52, []),
    ],
)
def test_commands_agree_with_spherov2_byte_for_byte(
    did: int, cid: int, seq: int, data: list[int]
) -> None:
    theirs = SpheroV2Packet.Request(did, cid, seq, bytearray(data)).build()
    ours = Command(did, cid, seq, bytes(data)).build()
    assert ours == bytes(theirs)
    assert parse_command(theirs) == Command(did, cid, seq, bytes(data))


@given(
    seq=st.integers(0, 255),
    speed=st.integers(0, 255),
    heading=st.integers(0, 359),
    mode=st.integers(0, 2),
)
@settings(max_examples=100, deadline=None)
def test_every_roll_agrees_with_spherov2(seq: int, speed: int, heading: int, mode: int) -> None:
    data = [speed, heading >> 8, heading & 0xFF, mode, 0]
    theirs = SpheroV2Packet.Request(Did.SPHERO, SpheroCid.ROLL, seq, bytearray(data)).build()
    assert Command(Did.SPHERO, SpheroCid.ROLL, seq, bytes(data)).build() == bytes(theirs)


@pytest.mark.parametrize(
    ("mrsp", "seq", "data"),
    [(0, 0, b""), (0, 41, b"\x01\x02\x03\x12\x00\x0c\x02\x58"), (7, 255, b""), (4, 3, b"\xff")],
)
def test_spherov2_responses_parse(mrsp: int, seq: int, data: bytes) -> None:
    theirs = bytes(
        SpheroV2Packet.Response(SpheroV2Packet.Error(mrsp), seq, bytearray(data)).build()
    )
    assert Response(mrsp, seq, data).build() == theirs
    framer = Framer("robot")
    out = feed_all(framer, chunks(theirs, 3))
    assert out == [theirs]
    assert parse_response(out[0]) == Response(mrsp, seq, data)


def test_spherov2_async_messages_frame_and_spherov2_parses_ours() -> None:
    theirs = bytes(SpheroV2Packet.Async(0x01, bytearray(b"\x03")).build())
    assert AsyncMessage(0x01, b"\x03").build() == theirs
    assert Framer("robot").feed(theirs) == [theirs]
    # spherov2's own collector decodes our packets, as the bridge relies on.
    got: list[object] = []
    collector = SpheroV2Packet.Collector(got.append)
    collector.add(bytearray(Response(Mrsp.OK, 12, b"\x05\x06").build()))
    collector.add(bytearray(AsyncMessage(0x01, b"\x03").build()))
    assert got == [
        SpheroV2Packet.Response(SpheroV2Packet.Error(0), 12, bytearray(b"\x05\x06")),
        SpheroV2Packet.Async(0x01, bytearray(b"\x03")),
    ]
