"""Protocol edges through the real compiled firmware in simavr (issue 13, item 11).

* PI_CONFIG with a NaN or infinite value is refused with BAD_VALUE (v1 acknowledged it);
* host sequence numbers 0 and 0xFFFF are reserved: refused with BAD_SEQ, and the host
  never sends them, also across the wrap;
* a decoded body of 33 bytes is OVERSIZE (PROTOCOL.md: 32 at most), on both sides.
"""
import math
import struct

import pytest
from hw_support import RawLink

from hardware import protocol as P
from hardware.bench import bench, hold
from hardware.emulator import Emulator

pytestmark = pytest.mark.avr  # the real firmware in simavr (tests/conftest.py)

SESSION = 9


@pytest.fixture(scope="module")
def emu():
    with Emulator() as e:
        yield e


@pytest.fixture
def link(emu):
    emu.reset()
    emu.step(1)
    link = RawLink(emu)
    link.step(5)
    link.frame(P.HELLO, SESSION, bytes([P.PROTO_VERSION]))
    link.step(15)
    assert len(link.take(P.HELLO_ACK)) == 1
    link.take()
    yield link
    link.close()


def errors(link) -> list[str]:
    return [P.ErrorPayload.parse(f.payload).name for f in link.take(P.ERROR)]


def status(link) -> dict[str, int]:
    link.frame(P.STATUS_REQ, SESSION)
    for _ in range(50):  # the reply may queue behind a sample on the wire
        link.step(1)
        got = link.take(P.STATUS)
        if got:
            return P.parse_status(got[0].payload)
    raise AssertionError("no STATUS reply within 50 ms")


GOOD_PI = (0.3, 0.1, 0.33, 512.0, 1024 / 360)


@pytest.mark.parametrize("index", range(5))
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_pi_config_with_a_non_finite_value_is_refused(link, index, bad):
    values = list(GOOD_PI)
    values[index] = bad
    seq = link.frame(P.PI_CONFIG, SESSION, P.pi_config_payload(*values, 1))
    link.step(25)  # error reports follow the next sample (one per 10 ms), ~1 ms on the wire
    (err,) = link.take(P.ERROR)
    assert err.seq == seq and P.ErrorPayload.parse(err.payload).code == P.ErrorCode.BAD_VALUE
    assert link.take(P.ACK) == []
    # The same frame with finite values is acknowledged.
    seq = link.frame(P.PI_CONFIG, SESSION, P.pi_config_payload(*GOOD_PI, 1))
    link.step(25)
    (ack,) = link.take(P.ACK)
    assert ack.seq == seq and ack.payload == bytes([P.PI_CONFIG])
    assert errors(link) == []


@pytest.mark.parametrize("seq", [0, 0xFFFF])
def test_reserved_sequence_numbers_are_refused(link, seq):
    link.frame(P.SET, SESSION, P.set_payload(200, 100, True), seq=seq)
    out = link.step(25).outputs
    (err,) = link.take(P.ERROR)
    assert P.ErrorPayload.parse(err.payload).code == P.ErrorCode.BAD_SEQ and err.seq == seq
    assert (out.pwm_left, out.pwm_right, out.fan) == (0, 0, False)  # not applied
    # ... and did not feed the watchdog or move ack_seq: the last sample still acks the HELLO's seq.
    sample = P.SamplePayload.parse(link.take(P.SAMPLE)[-1].payload)
    assert sample.ack_seq == 1
    link.frame(P.SET, SESSION, P.set_payload(200, 100, True), seq=5)
    out = link.step(25).outputs
    assert (out.pwm_left, out.pwm_right) == (200, 100) and errors(link) == []


def test_hello_with_a_reserved_sequence_number_opens_no_session(emu):
    emu.reset()
    emu.step(1)
    link = RawLink(emu)
    try:
        link.step(5)
        link.frame(P.HELLO, SESSION, bytes([P.PROTO_VERSION]), seq=0)
        out = link.step(20).outputs
        assert errors(link) == ["BAD_SEQ"] and link.take(P.HELLO_ACK) == []
        assert not out.led and link.take(P.SAMPLE) == []
    finally:
        link.close()


def _block(payload_len: int) -> bytes:
    """A CRC-valid frame body of HEADER + payload_len + 2 bytes, COBS-encoded (P.encode refuses > 32)."""
    raw = struct.pack("<BBH", P.SET, SESSION, 77) + bytes(range(1, payload_len + 1))
    raw += struct.pack("<H", P.crc16(raw))
    return P.cobs_encode(raw) + b"\x00"


def test_a_33_byte_body_is_oversize_and_32_is_a_frame(link):
    before = status(link)
    big, limit = _block(27), _block(26)  # 33 and 32 bytes decoded
    link.send(big)
    link.step(25)
    assert errors(link) == ["OVERSIZE"]
    link.send(limit)
    link.step(25)
    assert errors(link) == ["BAD_LENGTH"]  # a whole frame, of no type's length
    after = status(link)
    assert after["oversize"] - before["oversize"] == 1
    # rx_frames: the 32-byte frame and the STATUS_REQ, not the 33-byte block.
    assert after["rx_frames"] - before["rx_frames"] == 2
    # The host's parser draws the line at the same place.
    parser = P.FrameParser()
    assert parser.feed(big) == [] and parser.stats.oversize == 1
    assert len(parser.feed(limit)) == 1


def test_host_never_sends_a_reserved_sequence_number_across_the_wrap():
    with bench() as (_emu, clock, plant):
        plant.link._seq = 0xFFFA  # a long run: the next commands wrap the 16-bit counter
        plant.tx_tap = bytearray()
        hold(plant, 0.2, 0.4, 0.0)
        sent = P.FrameParser().feed(bytes(plant.tx_tap))
        seqs = [f.seq for f in sent]
        assert 0xFFFE in seqs and 1 in seqs  # it did wrap
        assert 0 not in seqs and P.NO_SEQ not in seqs
        assert clock.outputs.pwm_left == 102 and plant.stats.device_errors == 0
        assert plant.status()["errors_sent"] == 0
