"""The Reach protocol codec against the published frames, and the stream reader under fuzzing."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from alpha5_planner.bridge import protocol as pr
from alpha5_planner.bridge.protocol import Packet, PacketID, PacketReader, decode_packet, encode_packet
from alpha5_planner.exceptions import CobsError, CrcError, LengthError, PacketError, ProtocolError

# The two frames published in the protocol document (its worked examples of POSITION and REQUEST).
POSITION_4_123_TO_JAWS = bytes.fromhex("09 9E EF 83 40 03 01 08 B8 00")
REQUEST_POSITION_FROM_JAWS = bytes.fromhex("06 03 60 01 05 52 00")


def _crc8_reference(data: bytes) -> int:
    """CRC-8, polynomial 0x4D reflected (0xB2), init 0, final XOR 0xFF: bit by bit, no library."""
    crc = 0x00
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xB2 if crc & 1 else crc >> 1
    return crc ^ 0xFF


def test_crc8_check_value():
    assert pr.crc8(b"123456789") == 0x7B
    assert _crc8_reference(b"123456789") == 0x7B


@given(st.binary(max_size=64))
def test_crc8_matches_a_bitwise_reference(data):
    assert pr.crc8(data) == _crc8_reference(data)


def test_published_position_frame_encodes_byte_for_byte():
    assert encode_packet(0x01, PacketID.POSITION, struct.pack("<f", 4.123)) == POSITION_4_123_TO_JAWS
    assert pr.position_packet(0x01, 4.123).encode() == POSITION_4_123_TO_JAWS


def test_published_request_frame_encodes_byte_for_byte():
    assert encode_packet(0x01, PacketID.REQUEST, bytes([PacketID.POSITION])) == REQUEST_POSITION_FROM_JAWS
    assert pr.request_packet(0x01, PacketID.POSITION).encode() == REQUEST_POSITION_FROM_JAWS


@pytest.mark.parametrize("frame", [POSITION_4_123_TO_JAWS, POSITION_4_123_TO_JAWS[:-1]])
def test_published_position_frame_decodes_with_or_without_terminator(frame):
    p = decode_packet(frame)
    assert (p.device_id, p.packet_id) == (0x01, PacketID.POSITION)
    (x,) = p.floats()
    assert x == pytest.approx(4.123, abs=1e-6)


def test_published_request_frame_decodes():
    p = decode_packet(REQUEST_POSITION_FROM_JAWS)
    assert p == Packet(0x01, PacketID.REQUEST, bytes([0x03]))


def test_derived_frames():
    # Worked by hand from the packet layout: MODE standby to the base (0x05): body 00 01 05 05,
    # CRC 0xBD over it (the bitwise reference below agrees), then COBS: the leading 0x00 becomes
    # the code byte 01, the four non-zero bytes after it get the code byte 05.
    body = bytes([0x00, 0x01, 0x05, 0x05])
    assert _crc8_reference(body) == 0xBD
    assert pr.mode_packet(0x05, pr.Mode.STANDBY).encode() == bytes.fromhex("01 05 01 05 05 BD 00")
    # A float with a zero byte inside: 0.0 is four zeros, so COBS emits a code byte per zero.
    wire = pr.velocity_packet(0x02, 0.0).encode()
    assert wire.count(0) == 1 and wire.endswith(b"\x00")
    assert decode_packet(wire).floats() == (0.0,)
    # Limits carry [max, min].
    p = decode_packet(encode_packet(0x04, PacketID.POSITION_LIMITS, pr.encode_floats(3.49, 0.0)))
    assert p.floats() == pytest.approx((3.49, 0.0), abs=1e-6)


@given(
    device=st.integers(0, 255),
    pid=st.integers(0, 255),
    data=st.binary(max_size=pr.MAX_DATA_SIZE),
)
def test_round_trip(device, pid, data):
    wire = encode_packet(device, pid, data)
    assert wire.endswith(b"\x00") and wire.count(0) == 1
    assert len(wire) <= pr.MAX_FRAME_SIZE + 1
    assert decode_packet(wire) == Packet(device, pid, data)


@given(st.lists(st.floats(allow_nan=False, width=32), min_size=1, max_size=15))
def test_floats_round_trip(values):
    assert pr.decode_floats(pr.encode_floats(*values)) == tuple(values)


def test_encode_rejects_bad_input_with_what_is_allowed():
    with pytest.raises(PacketError, match="0..255"):
        encode_packet(256, 3, b"")
    with pytest.raises(PacketError, match="0..255"):
        encode_packet(1, -1, b"")
    with pytest.raises(PacketError, match="at most 60"):
        encode_packet(1, 3, bytes(61))
    with pytest.raises(PacketError, match="1 to 10"):
        pr.request_packet(1)
    with pytest.raises(PacketError, match="1 to 10"):
        pr.request_packet(1, *range(11))
    with pytest.raises(PacketError, match="multiple of 4"):
        pr.decode_floats(b"\x00\x01\x02")


def test_decode_errors_name_the_fault():
    good = bytearray(POSITION_4_123_TO_JAWS[:-1])
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0x01
    with pytest.raises(CrcError, match="CRC"):
        decode_packet(bytes(bad_crc))
    # LENGTH byte wrong but CRC recomputed: a length error, not a CRC error.
    raw = bytearray(struct.pack("<f", 4.123) + bytes([0x03, 0x01, 0x09]))
    raw.append(pr.crc8(raw))
    from cobs import cobs

    with pytest.raises(LengthError, match="says 9 but the packet has 8"):
        decode_packet(cobs.encode(bytes(raw)))
    with pytest.raises(CobsError):
        decode_packet(bytes([0x05, 0x01, 0x02]))  # code byte points past the end
    with pytest.raises(CobsError):
        decode_packet(bytes([0x03, 0x00, 0x01, 0x02]))  # a zero inside a frame
    with pytest.raises(LengthError, match="shorter"):
        decode_packet(bytes([0x03, 0x01, 0x02]))
    with pytest.raises(LengthError, match="empty"):
        decode_packet(b"\x00")
    v2 = bytearray(bytes([0x03, 0x01, 0x05 | 0x80]))
    v2.append(pr.crc8(v2))
    with pytest.raises(LengthError, match="version-2"):
        decode_packet(cobs.encode(bytes(v2)))
    assert issubclass(CrcError, ProtocolError) and issubclass(LengthError, ProtocolError)


# --- the stream reader, fuzzed ---------------------------------------------------------------

packets = st.builds(
    Packet,
    device_id=st.integers(0, 255),
    packet_id=st.integers(0, 255),
    data=st.binary(max_size=pr.MAX_DATA_SIZE),
)


@st.composite
def pieces(draw):
    """One piece of a byte stream: (wire bytes, the packet if it is an intact frame)."""
    kind = draw(st.sampled_from(["good", "good", "garbage", "truncated", "corrupted", "zeros"]))
    p = draw(packets)
    wire = p.encode()
    if kind == "good":
        return wire, p
    if kind == "garbage":
        return draw(st.binary(min_size=1, max_size=100)), None
    if kind == "zeros":
        return b"\x00" * draw(st.integers(1, 3)), None
    if kind == "truncated":
        cut = draw(st.integers(0, len(wire) - 2))
        return wire[:cut] + b"\x00", None  # the frame ends early
    body = bytearray(wire[:-1])  # corrupted: change one byte (keep it non-zero)
    i = draw(st.integers(0, len(body) - 1))
    body[i] = (body[i] + draw(st.integers(1, 254))) % 256 or 1
    return bytes(body) + b"\x00", None


def _is_consistent(p: Packet) -> bool:
    raw = p.encode()
    return decode_packet(raw) == p and len(p.data) <= pr.MAX_DATA_SIZE


@settings(max_examples=300, deadline=None)
@given(parts=st.lists(pieces(), max_size=25), cuts=st.lists(st.integers(0, 3000), max_size=20))
def test_reader_fuzz_never_raises_and_returns_every_intact_frame(parts, cuts):
    stream = b"".join(w for w, _ in parts)
    # A good frame is intact if the byte before it ends a frame (or it starts the stream):
    # garbage without a terminator in front merges with it, as it would on the wire.
    expected, pos = [], 0
    for wire, p in parts:
        if p is not None and (pos == 0 or stream[pos - 1] == 0):
            expected.append(p)
        pos += len(wire)
    reader = PacketReader()
    got: list[Packet] = []
    edges = sorted({0, len(stream), *(c for c in cuts if c <= len(stream))})
    for a, b in zip(edges, edges[1:]):
        got += reader.feed(stream[a:b])
    # nothing but frames that decode to themselves (right CRC, right length)
    assert all(_is_consistent(p) for p in got)
    # every intact frame, in order (a chance-valid garbage frame may sit in between)
    it = iter(got)
    assert all(any(g == e for g in it) for e in expected), (expected, got)
    s = reader.stats
    assert s.packets == len(got)


def test_reader_splits_byte_by_byte_and_counts_rejects():
    good = [pr.position_packet(d, 0.1 * d) for d in (2, 3, 4, 5)]
    bad = bytearray(good[0].encode())
    bad[2] ^= 0x10
    stream = b"\x13\x37garbage-before-sync\x00" + good[0].encode() + bytes(bad) + b"".join(p.encode() for p in good[1:])
    reader = PacketReader()
    got = []
    for b in stream:
        got += reader.feed(bytes([b]))
    assert got == good
    assert reader.stats.rejected == 2  # the leading garbage and the corrupted copy
    assert reader.stats.packets == 4


def test_reader_discards_an_overlong_run_until_the_next_terminator():
    p = pr.request_packet(5, PacketID.POSITION)
    reader = PacketReader()
    assert reader.feed(b"\x01" * 500) == []
    assert reader.stats.overflows == 1
    # the rest of the long run, then a terminator, then a good frame
    assert reader.feed(b"\x02" * 10 + b"\x00" + p.encode()) == [p]


def test_float_helpers_reject_what_float32_cannot_hold():
    with pytest.raises(PacketError):
        pr.encode_floats(1e300)
    assert math.isinf(pr.decode_floats(pr.encode_floats(math.inf))[0])
