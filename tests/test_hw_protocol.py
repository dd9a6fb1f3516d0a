"""The Python side of the protocol: CRC, COBS, the streaming parser, the calibration file.

The parser is fuzzed with hypothesis (derandomized: a fixed seed, the same cases every run).
"""
import math
import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hardware import protocol as P
from hardware.calibration import Calibration, CalibrationError
from smajoint_mj.core.params import SensorParams
from smajoint_mj.core.sensor import Encoder

FUZZ = settings(derandomize=True, database=None, max_examples=300, deadline=None,
                suppress_health_check=[HealthCheck.too_slow])


def test_crc16_ccitt_false_check_value():
    assert P.crc16(b"123456789") == 0x29B1  # the catalogue's check value for CRC-16/CCITT-FALSE


@FUZZ
@given(st.binary(max_size=P.MAX_FRAME))
def test_cobs_roundtrip_and_no_zero_inside(raw):
    enc = P.cobs_encode(raw)
    assert 0 not in enc
    assert P.cobs_decode(enc) == raw


def sample_frame(seq, session=5, counts=512):
    payload = struct.pack(P.SamplePayload.FORMAT, seq * 10, counts, 0, 0, P.F_CONNECTED, 0, 0)
    return P.encode(P.SAMPLE, session, seq, payload)


def test_parser_decodes_split_stream_byte_by_byte():
    stream = b"".join(sample_frame(i) for i in range(20))
    parser = P.FrameParser()
    frames = [f for b in stream for f in parser.feed(bytes([b]))]
    assert [f.seq for f in frames] == list(range(20))
    assert parser.stats.rejected == 0


def test_each_kind_of_fault_is_counted():
    good = sample_frame(1)
    bad_crc = bytearray(P.cobs_decode(good[:-1]))
    bad_crc[6] ^= 0x40
    parser = P.FrameParser()
    stream = (good + P.cobs_encode(bytes(bad_crc)) + b"\x00"   # bad CRC
              + good[:5] + b"\x00"                            # truncated frame
              + b"\x03\x01" + b"\x00"                          # COBS code pointing past the block
              + b"\x07" * 80 + b"\x00"                         # runaway garbage, longer than any frame
              + b"\x02\x01\x00"                                # decodes to 1 byte: too short
              + good)
    frames = parser.feed(stream)
    assert len(frames) == 2
    s = parser.stats
    assert (s.crc_errors, s.oversize, s.too_short) == (1, 1, 1)
    assert s.cobs_errors + s.crc_errors + s.too_short >= 3  # the truncated frame fails one of them
    assert s.rejected == 5


@FUZZ
@given(st.lists(st.tuples(st.booleans(), st.binary(min_size=1, max_size=60)), min_size=1, max_size=40),
       st.integers(0, 2**16 - 1))
def test_parser_survives_garbage_between_frames(chunks, seq0):
    """Frames separated by garbage: every frame not touched by garbage comes out, in order,
    and every rejected block is counted (frames + rejected = delimited blocks)."""
    stream = bytearray()
    expected = []
    seq = seq0
    for is_garbage, garbage in chunks:
        if is_garbage:
            stream += garbage + b"\x00"  # garbage always ends at a delimiter here
        else:
            stream += sample_frame(seq & 0xFFFF)
            expected.append(seq & 0xFFFF)
        seq += 1
    parser = P.FrameParser()
    frames = parser.feed(bytes(stream))
    got = [f.seq for f in frames if f.type == P.SAMPLE]
    # A garbage block can only add frames if it happens to be a valid frame itself (CRC odds 2^-16).
    assert [s for s in got if s in expected] == expected
    blocks = sum(1 for b in bytes(stream).split(b"\x00")[:-1] if b)
    assert parser.stats.frames + parser.stats.rejected == blocks


@FUZZ
@given(st.binary(max_size=400), st.integers(0, 400))
def test_parser_never_raises_and_resyncs_after_any_garbage(garbage, cut):
    parser = P.FrameParser()
    parser.feed(garbage[:cut])
    parser.feed(garbage[cut:])
    # Whatever came before, a delimiter then a good frame is decoded.
    frames = parser.feed(b"\x00" + sample_frame(7))
    assert [f.seq for f in frames][-1:] == [7]


def test_seq_delta_wraps():
    assert P.seq_delta(0, 0xFFFF) == 1
    assert P.seq_delta(0xFFFF, 0) == -1
    assert P.seq_delta(10, 5) == 5


def test_encode_refuses_oversized_frame():
    with pytest.raises(ValueError):
        P.encode(P.SET, 1, 1, bytes(40))


# ---- calibration --------------------------------------------------------------------------------
def test_default_calibration_is_the_encoder_model_inverse():
    cal, enc = Calibration.from_sensor(SensorParams()), Encoder(SensorParams())
    for c in range(0, 1024, 7):
        assert cal.theta_rad(c) == pytest.approx(enc.theta_from_counts(c), abs=1e-12)


def test_calibration_from_two_points_recovers_a_reversed_encoder():
    p = SensorParams(encoder_direction=-1, encoder_zero_v=2.0)
    enc, truth = Encoder(p), Calibration.from_sensor(p)
    ca, cb = enc.counts(enc.volts(0.0)), enc.counts(enc.volts(math.radians(30)))
    cal = Calibration.from_two_points(ca, 0.0, cb, 30.0)
    assert cal.direction == -1
    assert cal.counts_per_deg == pytest.approx(truth.counts_per_deg, rel=0.05)
    assert abs(cal.theta_deg(cb) - 30.0) < 0.5


def test_calibration_rejects_a_dead_encoder():
    with pytest.raises(CalibrationError, match="barely moved"):
        Calibration.from_two_points(511.0, 0.0, 511.0, 30.0)


def test_calibration_file_roundtrip_and_one_line_errors(tmp_path):
    path = tmp_path / "cal.json"
    Calibration(500.0, 3.0, -1).save(path)
    assert Calibration.load(path) == Calibration(500.0, 3.0, -1)
    for text, match in [("{", "not valid JSON"), ('{"offset": 1}', "unknown key 'offset'"),
                        ('{"direction": 2}', "direction"), ('{"counts_per_deg": "x"}', "must be a number"),
                        ("[1]", "JSON object")]:
        path.write_text(text)
        with pytest.raises(CalibrationError, match=match) as info:
            Calibration.load(path)
        assert "\n" not in str(info.value)
    with pytest.raises(CalibrationError, match="cannot read"):
        Calibration.load(tmp_path / "missing.json")
