"""The codec at its boundaries and in its error paths (what mutation testing found unguarded).

Exactly-at-the-limit inputs (60 data bytes, 65-byte frames, 10 ids, byte values 0 and 255), the
heartbeat packets' bytes, the reader's counts over several bad frames, and the error messages
that tell a user what was wrong and what is allowed.
"""

from __future__ import annotations

import pytest
from cobs import cobs

from alpha5_planner.bridge.protocol import (
    MAX_DATA_SIZE, MAX_FRAME_SIZE, MAX_PACKET_SIZE, MAX_REQUEST_IDS, Packet, PacketID, PacketReader, crc8,
    decode_packet, encode_floats, encode_packet, heartbeat_frequency_packet, heartbeat_set_packet, mode_packet,
    request_packet,
)
from alpha5_planner.exceptions import CobsError, CrcError, LengthError, PacketError


def _frame(raw: bytes) -> bytes:
    return cobs.encode(raw) + b"\x00"


def test_limits_are_the_protocol_s():
    assert (MAX_PACKET_SIZE, MAX_DATA_SIZE, MAX_FRAME_SIZE, MAX_REQUEST_IDS) == (64, 60, 65, 10)


def test_sixty_data_bytes_pass_and_sixty_one_are_refused():
    data = bytes(range(1, 61))
    p = decode_packet(encode_packet(0x02, 0x03, data))
    assert p.data == data and len(Packet(0x02, 0x03, data).data) == 60
    with pytest.raises(PacketError, match="payload of 61 bytes is too long; at most 60 allowed"):
        encode_packet(0x02, 0x03, data + b"\x01")
    with pytest.raises(PacketError, match="payload of 61 bytes is too long; at most 60 allowed"):
        Packet(0x02, 0x03, data + b"\x01")


def test_packet_data_is_stored_as_bytes():
    p = Packet(0x01, 0x03, bytearray(b"\x01\x02"))
    assert type(p.data) is bytes and p.data == b"\x01\x02"
    assert repr(p) == "Packet(device=0x01, POSITION, data='01 02')"
    assert repr(Packet(0x01, 0x77, b"")) == "Packet(device=0x01, 0x77, data='')"


@pytest.mark.parametrize("device, packet, what", [
    (256, 0x03, "device id must be an integer 0..255"), (-1, 0x03, "device id"), (True, 0x03, "device id"),
    (1.0, 0x03, "device id"), (0x01, 256, "packet id must be an integer 0..255"), (0x01, False, "packet id"),
])
def test_ids_outside_one_byte_are_refused_by_name(device, packet, what):
    with pytest.raises(PacketError, match=what):
        encode_packet(device, packet)
    with pytest.raises(PacketError, match=what):
        Packet(device, packet)


def test_a_packet_without_data_by_default():
    assert decode_packet(encode_packet(0x01, 0x60)) == Packet(0x01, 0x60, b"")
    assert encode_packet(0x01, 0x60) == Packet(0x01, 0x60).encode()


def test_ids_at_the_byte_boundaries_are_accepted():
    for d, p in ((0, 0), (0xFF, 0xFF)):
        assert decode_packet(encode_packet(d, p, b"\x07")) == Packet(d, p, b"\x07")


def test_frame_and_packet_length_boundaries_and_messages():
    body = bytes(range(1, 61)) + bytes((0x03, 0x02, 64))
    raw = body + bytes((crc8(body),))
    frame = _frame(raw)
    assert len(raw) == 64 and len(frame) - 1 == 65  # the largest packet, the largest frame
    assert decode_packet(frame).data == bytes(range(1, 61))
    with pytest.raises(LengthError, match="frame of 66 bytes is too long; at most 65 allowed"):
        decode_packet(b"\x01" * 66)
    body = bytes(range(1, 62)) + bytes((0x03, 0x02, 65 & 0x7F))
    long_raw = body + bytes((crc8(body),))  # 65 bytes: a frame of 66 would be refused first; decode directly
    with pytest.raises(LengthError, match="too long"):
        decode_packet(_frame(long_raw))
    with pytest.raises(LengthError) as e:
        decode_packet(b"\x00")
    assert str(e.value) == "empty frame; a packet has at least the 4 footer bytes"
    with pytest.raises(CobsError, match=r"invalid COBS frame 05 01"):
        decode_packet(b"\x05\x01")


def test_crc_error_names_the_received_and_expected_crc():
    good = encode_packet(0x01, 0x03, encode_floats(4.123))
    raw = bytearray(cobs.decode(good[:-1]))
    expected = raw[-1]
    raw[-1] ^= 0x5A
    with pytest.raises(CrcError, match=f"CRC 0x{raw[-1]:02X} does not match the contents \\(expected 0x{expected:02X}\\)"):
        decode_packet(_frame(bytes(raw)))


def test_encode_floats_error_says_what_could_not_be_encoded():
    with pytest.raises(PacketError, match=r"cannot encode \(1e\+300,\) as float32"):
        encode_floats(1e300)


def test_request_and_heartbeat_set_take_one_to_ten_ids():
    ten = tuple(range(0x60, 0x6A))
    assert request_packet(0x02, *ten).data == bytes(ten)
    with pytest.raises(PacketError, match="a REQUEST asks for 1 to 10 packet ids; got 11"):
        request_packet(0x02, *ten, 0x6A)
    with pytest.raises(PacketError, match="got 0"):
        request_packet(0x02)
    with pytest.raises(PacketError, match="packet id must be an integer 0..255"):
        request_packet(0x02, 0x100)
    hb = heartbeat_set_packet(0x03, *ten)
    assert (hb.device_id, hb.packet_id, hb.data) == (0x03, PacketID.HEARTBEAT_SET, bytes(ten))
    assert decode_packet(hb.encode()) == hb
    assert heartbeat_set_packet(0x03).data == bytes(10)  # always 10 bytes, unused slots 0 (the SDK's way)
    assert heartbeat_set_packet(0x03, 0x03, 0x02).data == bytes((0x03, 0x02)) + bytes(8)
    with pytest.raises(PacketError, match="a HEARTBEAT_SET names at most 10 packet ids; got 11"):
        heartbeat_set_packet(0x03, *ten, 0x6A)
    with pytest.raises(PacketError, match="packet id must be an integer 0..255"):
        heartbeat_set_packet(0x03, 0x100)


@pytest.mark.parametrize("hz", [0, 1, 50, 255])
def test_heartbeat_frequency_is_one_byte_of_hz(hz):
    p = heartbeat_frequency_packet(0x04, hz)
    assert (p.device_id, p.packet_id, p.data) == (0x04, PacketID.HEARTBEAT_FREQUENCY, bytes((hz,)))
    assert decode_packet(p.encode()) == p


@pytest.mark.parametrize("hz", [-1, 256])
def test_heartbeat_frequency_outside_a_byte_is_refused(hz):
    with pytest.raises(PacketError, match=f"a heartbeat frequency is 0..255 Hz; got {hz}"):
        heartbeat_frequency_packet(0x04, hz)


def test_mode_byte_boundaries():
    assert mode_packet(0x02, 255).data == b"\xff" and mode_packet(0x02, 0).data == b"\x00"
    with pytest.raises(PacketError, match="a mode is one byte, 0..255; got 256"):
        mode_packet(0x02, 256)


def test_reader_counts_every_bad_frame_once_and_keeps_the_good_ones():
    good = [encode_packet(0x02, 0x03, encode_floats(float(k))) for k in range(3)]
    bad_crc = bytearray(cobs.decode(good[0][:-1]))
    bad_crc[-1] ^= 1
    bad_len = bytearray(cobs.decode(good[0][:-1]))
    bad_len[-2] += 1
    bad_len[-1] = crc8(bytes(bad_len[:-1]))
    stream = (good[0] + _frame(bytes(bad_crc)) + _frame(bytes(bad_crc)) + good[1] + _frame(bytes(bad_len)) * 3
              + b"\x05\x01\x00" * 2 + good[2])
    r = PacketReader()
    pk = r.feed(stream)  # all in one chunk: several frames per chunk
    assert [p.floats()[0] for p in pk] == [0.0, 1.0, 2.0]
    s = r.stats
    assert (s.packets, s.crc_errors, s.length_errors, s.cobs_errors, s.overflows) == (3, 2, 3, 2, 0)
    assert s.rejected == 7
    # byte by byte: the same
    r2 = PacketReader()
    out = [p for b in stream for p in r2.feed(bytes((b,)))]
    assert out == pk and r2.stats == s


def test_reader_overflow_is_counted_per_run_and_the_next_frame_is_read():
    r = PacketReader()
    assert r.feed(b"\x01" * (MAX_FRAME_SIZE + 1)) == []
    assert r.stats.overflows == 1
    assert r.feed(b"\x01" * 300) == []  # the same run: not counted again
    good = encode_packet(0x05, 0x03, encode_floats(1.5))
    assert r.feed(b"\x00" + good) == [decode_packet(good)]  # the terminator ends the run; then a packet
    assert r.stats.overflows == 1 and r.stats.rejected == 1
    # a terminated over-long frame in one chunk is a length error; an unterminated run, an overflow
    assert r.feed(b"\x01" * (MAX_FRAME_SIZE + 1) + b"\x00" + b"\x01" * 70) == []
    assert (r.stats.overflows, r.stats.length_errors) == (2, 1)
    # exactly a full frame without its terminator is kept, not an overflow
    r3 = PacketReader()
    body = bytes(range(1, 61)) + bytes((0x03, 0x02, 64))
    frame = _frame(body + bytes((crc8(body),)))
    assert r3.feed(frame[:-1]) == [] and r3.stats.overflows == 0
    assert r3.feed(b"\x00")[0].data == bytes(range(1, 61))


def test_reader_reset_forgets_a_partial_frame_and_an_overflow():
    good = encode_packet(0x05, 0x03, encode_floats(2.5))
    r = PacketReader()
    r.feed(good[:4])
    r.reset()
    assert r.feed(good) == [decode_packet(good)]  # the partial start did not corrupt it
    r.feed(b"\x01" * 100)  # overflowing: discarding until a terminator
    r.reset()
    assert r.feed(good) == [decode_packet(good)]  # reset ends the discarding too
