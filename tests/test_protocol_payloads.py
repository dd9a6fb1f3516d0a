"""The protocol's frames and payloads byte for byte, against hardware/PROTOCOL.md's tables.

Pure Python (no firmware, no emulator): the layouts are written out here from the document,
so a change in the codec that the firmware would not share is caught without avr-gcc.
"""
from __future__ import annotations

import struct

import pytest

from hardware import protocol as P


def cobs_reference(raw: bytes) -> bytes:
    """COBS as the 1999 paper defines it, written independently of the codec."""
    out, block = bytearray(), bytearray()
    for b in raw:
        if b == 0:
            out += bytes([len(block) + 1]) + block
            block.clear()
        else:
            block.append(b)
            if len(block) == 254:
                out += bytes([255]) + block
                block.clear()
    out += bytes([len(block) + 1]) + block
    return bytes(out)


def crc_reference(data: bytes) -> int:
    crc = 0xFFFF  # CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, no final xor
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


@pytest.mark.parametrize("data", [b"", b"\x00", b"\xff" * 7, bytes(range(40)), b"123456789"])
def test_crc16_matches_the_reference_bit_by_bit(data):
    assert P.crc16(data) == crc_reference(data)


@pytest.mark.parametrize("raw", [b"", b"\x00", b"\x00\x00", b"\x11\x22\x00\x33", b"\x01" * 253,
                                 b"\x01" * 254, b"\x01" * 255, bytes(range(256)) * 2])
def test_cobs_matches_the_reference(raw):
    assert P.cobs_encode(raw) == cobs_reference(raw)
    assert P.cobs_decode(cobs_reference(raw)) == raw


@pytest.mark.parametrize("bad", [b"\x05\x11", b"\x00", b"\x01\x00", b"\x03\x11"])
def test_cobs_decode_refuses_a_code_past_the_end_or_a_zero_code(bad):
    # (the parser splits the stream at 0x00, so a block never holds one: a zero can only be a code)
    assert P.cobs_decode(bad) is None


def test_a_frame_on_the_line_byte_for_byte():
    # body := type u8, session u8, seq u16le, payload, crc u16le over type..payload; then COBS, 0x00
    line = P.encode(P.SET, 0x1A5, 0x12345, b"\x80\x00\x01")  # session and seq wrap to 8 / 16 bits
    body = bytes([0x02, 0xA5, 0x45, 0x23, 0x80, 0x00, 0x01])
    body += struct.pack("<H", crc_reference(body))
    assert line == cobs_reference(body) + b"\x00"
    (frame,) = P.FrameParser().feed(line)
    assert (frame.type, frame.session, frame.seq, frame.payload) == (P.SET, 0xA5, 0x2345, b"\x80\x00\x01")
    assert frame.name == "SET" and P.Frame(0x42, 0, 0, b"").name == "0x42"


def test_the_largest_frame_fits_and_one_more_byte_does_not():
    payload = bytes(range(1, P.MAX_FRAME - 6 + 1))  # 4 header + 26 payload + 2 CRC = 32
    (frame,) = P.FrameParser().feed(P.encode(P.STATUS, 1, 2, payload))
    assert frame.payload == payload
    with pytest.raises(ValueError, match="frame of 33 bytes exceeds MAX_FRAME=32"):
        P.encode(P.STATUS, 1, 2, payload + b"\x01")


def test_parser_counts_each_fault_and_the_bytes_it_drops():
    good = P.encode(P.SAMPLE, 3, 7, b"\x01\x02")
    bad_crc = bytearray(P.cobs_decode(good[:-1]))
    bad_crc[-1] ^= 0x01
    bad_crc_line = P.cobs_encode(bytes(bad_crc)) + b"\x00"
    short = P.cobs_encode(b"\x01\x02\x03\x04\x05") + b"\x00"  # 5 < HEADER + 2
    parser = P.FrameParser()
    assert parser.feed(b"\x00\x00" + bad_crc_line + short + b"\x05\x11\x00" + good) != []
    st = parser.stats
    assert (st.frames, st.crc_errors, st.too_short, st.cobs_errors, st.oversize) == (1, 1, 1, 1, 0)
    assert st.garbage_bytes == (len(bad_crc_line) - 1) + (len(short) - 1) + 2
    assert st.rejected == 3
    runaway = P.FrameParser()
    assert runaway.feed(b"\x01" * (P.MAX_ENCODED + 5) + b"\x00" + good) != []
    assert runaway.stats.oversize == 1 and runaway.stats.garbage_bytes == P.MAX_ENCODED + 5
    half = P.FrameParser()
    half.feed(good[:4])
    half.resync()  # the port was reopened: the half frame is dropped and counted
    assert half.stats.garbage_bytes == 4 and half.feed(good)[0].seq == 7
    half.resync()
    assert half.stats.garbage_bytes == 4  # nothing held: nothing counted


def test_host_payload_layouts():
    assert P.set_payload(200, 7, True) == bytes([200, 7, 1]) and P.set_payload(0, 255, False) == bytes([0, 255, 0])
    assert P.setpoint_payload(-15.0, True) == struct.pack("<f", -15.0) + b"\x01"
    assert P.setpoint_payload(3.0, False) == bytes([0x00, 0x00, 0x40, 0x40, 0x00])
    pi = P.pi_config_payload(0.125, 0.0004, 0.0032, 512.5, 2.8444, -1)
    assert len(pi) == 21 and struct.unpack("<fffffb", pi) == pytest.approx((0.125, 0.0004, 0.0032, 512.5, 2.8444, -1))
    cfg = P.SafetyConfig()
    assert (cfg.watchdog_ms, cfg.max_duty_left, cfg.max_duty_right, cfg.fp_threshold, cfg.max_full_ms,
            cfg.cooldown_ms) == (250, 255, 255, 242, 1000, 2000)  # PROTOCOL.md "Safety" defaults
    assert cfg.pack() == bytes([0xFA, 0x00, 0xFF, 0xFF, 0xF2, 0xE8, 0x03, 0xD0, 0x07])
    assert P.SafetyConfig.parse(cfg.pack()) == cfg


def test_board_payload_layouts():
    raw = struct.pack("<IHBBBHh", 123456, 513, 10, 20, P.F_CONNECTED | P.F_FAN, 77, -250)
    s = P.SamplePayload.parse(raw)
    assert (s.time_ms, s.counts, s.duty_left, s.duty_right, s.flags, s.ack_seq, s.ref_cdeg) == (
        123456, 513, 10, 20, 33, 77, -250)
    assert len(raw) == 13  # + 4 header + 2 CRC = 19 decoded, 21 on the line (PROTOCOL.md "Timing")
    assert len(P.encode(P.SAMPLE, 1, 1, raw)) == 21
    ack = P.HelloAck.parse(bytes([2, 3, 10, 0, 250, 0, 64, 255, 10]))
    assert (ack.proto_version, ack.fw_version, ack.sample_period_ms, ack.watchdog_ms, ack.rx_buffer,
            ack.pwm_levels, ack.adc_bits) == (2, 3, 10, 250, 64, 255, 10)
    err = P.ErrorPayload.parse(bytes([8, 2, 1]))
    assert (err.code, err.dropped, err.name) == (8, 258, "BAD_SESSION")
    assert P.ErrorPayload(99, 0).name == "code 99"
    status = P.parse_status(struct.pack("<12H", *range(1, 13)))
    assert status == {"rx_frames": 1, "crc_errors": 2, "cobs_errors": 3, "oversize": 4, "too_short": 5,
                      "bad_session": 6, "wdt_trips": 7, "fp_trips": 8, "tick_overruns": 9, "errors_sent": 10,
                      "ctrl_us_max": 11, "ctrl_us_mean": 12}


def test_type_codes_and_flags_are_the_documents():
    assert (P.HELLO, P.SET, P.CONFIG, P.PI_CONFIG, P.SETPOINT, P.MODE, P.STATUS_REQ, P.BYE) == tuple(range(1, 9))
    assert (P.HELLO_ACK, P.SAMPLE, P.ACK, P.CONFIG_ACK, P.STATUS, P.ERROR) == (0x81, 0x82, 0x83, 0x84, 0x85, 0x8F)
    assert [P.ERROR_NAMES[i] for i in range(1, 12)] == [
        "BAD_CRC", "BAD_COBS", "OVERSIZE", "TOO_SHORT", "UNKNOWN_TYPE", "BAD_LENGTH", "NOT_CONNECTED",
        "BAD_SESSION", "BAD_VERSION", "WRONG_MODE", "BAD_VALUE"]
    assert [P.F_CONNECTED, P.F_WATCHDOG, P.F_TRIP_LEFT, P.F_TRIP_RIGHT, P.F_ONBOARD, P.F_FAN, P.F_OVERRUN,
            P.F_CLAMPED] == [1 << i for i in range(8)]


@pytest.mark.parametrize("new, old, delta", [(5, 3, 2), (3, 5, -2), (0, 0xFFFF, 1), (0xFFFF, 0, -1),
                                             (0x8000, 0, -0x8000), (0x7FFF, 0, 0x7FFF)])
def test_seq_delta_on_the_16_bit_circle(new, old, delta):
    assert P.seq_delta(new, old) == delta


def test_a_frame_without_payload_is_six_bytes_and_valid():
    line = P.encode(P.STATUS_REQ, 9, 4)  # the shortest frame: header + CRC (HEADER + 2 = 6)
    assert len(P.cobs_decode(line[:-1])) == 6
    (frame,) = P.FrameParser().feed(line)
    assert (frame.type, frame.seq, frame.payload) == (P.STATUS_REQ, 4, b"")


def test_parser_counters_add_up_over_many_faults():
    good = P.encode(P.SAMPLE, 3, 7, b"\x01\x02")
    body = bytearray(P.cobs_decode(good[:-1]))
    body[-1] ^= 0x01
    bad_crc = P.cobs_encode(bytes(body)) + b"\x00"
    short = P.cobs_encode(b"\x01\x02\x03") + b"\x00"
    runaway = b"\x01" * (P.MAX_ENCODED + 1) + b"\x00"  # one byte more than the longest frame
    parser = P.FrameParser()
    parser.feed(bad_crc * 2 + short * 2 + runaway * 2 + good)
    st = parser.stats
    assert (st.crc_errors, st.too_short, st.oversize, st.frames) == (2, 2, 2, 1)
    assert st.garbage_bytes == 2 * (len(bad_crc) - 1) + 2 * (len(short) - 1) + 2 * (P.MAX_ENCODED + 1)
    parser.feed(good[:5])
    parser.resync()  # adds to the count, does not restart it
    assert parser.stats.garbage_bytes == st.garbage_bytes and st.garbage_bytes == (
        2 * (len(bad_crc) - 1) + 2 * (len(short) - 1) + 2 * (P.MAX_ENCODED + 1) + 5)
    exact = P.FrameParser()  # a block of exactly MAX_ENCODED bytes is held, not oversize
    exact.feed(b"\x01" * P.MAX_ENCODED + b"\x00")
    assert exact.stats.oversize == 0 and exact.stats.rejected == 1


def test_board_payloads_are_unsigned_where_the_document_says_u8_u16():
    ack = P.HelloAck.parse(struct.pack("<BBHHBBB", 200, 129, 40000, 50000, 255, 255, 10))
    assert (ack.proto_version, ack.fw_version, ack.sample_period_ms, ack.watchdog_ms, ack.rx_buffer) == (
        200, 129, 40000, 50000, 255)
    err = P.ErrorPayload.parse(bytes([200, 0x40, 0x9C]))
    assert (err.code, err.dropped) == (200, 40000)
    assert P.parse_status(struct.pack("<12H", *([65535] * 12)))["errors_sent"] == 65535


# --- protocol v2 (issue 13): sequence numbers, frame sizes, the HELLO_ACK of an older board ---
def test_next_seq_counts_up_and_skips_the_reserved_numbers():
    assert (P.SEQ_MIN, P.SEQ_MAX) == (1, 0xFFFE)  # PROTOCOL.md: 0 and 0xFFFF are reserved
    assert P.next_seq(1) == 2 and P.next_seq(0x1234) == 0x1235 and P.next_seq(0xFFFD) == 0xFFFE
    assert P.next_seq(0xFFFE) == 1  # the wrap goes round the reserved 0xFFFF and 0
    assert P.next_seq(0) == 1 and P.next_seq(0xFFFF) == 1 and P.next_seq(-3) == 1
    seq, seen = 0xFFF0, set()
    for _ in range(40):  # across the wrap: never a reserved number
        seq = P.next_seq(seq)
        seen.add(seq)
    assert not seen & {0, 0xFFFF} and len(seen) == 40


@pytest.mark.parametrize("n", [0, 1, 7, 16, P.MAX_FRAME - P.HEADER - 2])
def test_encoded_size_is_the_length_of_the_encoded_frame(n):
    payload = bytes(range(1, n + 1))
    assert P.encoded_size(n) == len(P.encode(P.MsgType.SET, 3, 7, payload))
    assert P.encoded_size(n) == len(P.encode(1, 3, 7, bytes(n)))  # zeros in the payload: the same length


def test_hello_ack_of_an_older_board_keeps_only_its_version():
    v1 = bytes([1, 7, 10, 0, 250, 0, 64])  # a version 1 HELLO_ACK (fw 7): 7 bytes, a different layout
    h = P.HelloAck.parse(v1)
    assert h.proto_version == 1 and (h.fw_version, h.sample_period_ms, h.watchdog_ms, h.rx_buffer,
                                     h.pwm_levels, h.adc_bits) == (0, 0, 0, 0, 0, 0)
    assert P.HelloAck.parse(b"").proto_version == 0
    full = struct.pack(P.HelloAck.FORMAT, 2, 1, 10, 250, 64, 255, 10)
    assert P.HelloAck.parse(full) == P.HelloAck(2, 1, 10, 250, 64, 255, 10)


def test_a_block_one_byte_over_the_limit_is_oversize_even_when_it_is_not_valid_cobs():
    # MAX_ENCODED + 1 bytes before the delimiter, with a first code byte pointing past the end:
    # counted as oversize (the length is checked first), never as a COBS error
    p = P.FrameParser()
    block = bytes([0xFF] + [0x11] * P.MAX_ENCODED)
    assert p.feed(block + b"\x00") == []
    assert (p.stats.oversize, p.stats.cobs_errors, p.stats.garbage_bytes) == (1, 0, len(block))
    q = P.FrameParser()  # exactly MAX_ENCODED bytes of the same kind: a COBS error, not oversize
    assert q.feed(block[:P.MAX_ENCODED] + b"\x00") == []
    assert (q.stats.oversize, q.stats.cobs_errors) == (0, 1)
