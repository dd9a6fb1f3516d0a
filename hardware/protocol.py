"""The wire protocol between the PC and the UNO firmware (hardware/PROTOCOL.md), PC side.

A frame on the line is ``COBS(type, session, seq_lo, seq_hi, payload..., crc_lo, crc_hi) 0x00``
with CRC-16/CCITT-FALSE over everything before the CRC. COBS makes 0x00 a pure
delimiter, so after any garbage the parser is back in step at the next 0x00 and at
most the frame the garbage touched is lost (and counted).

:class:`FrameParser` is the streaming decoder: feed it bytes as they come, it yields
:class:`Frame` objects and counts every byte it had to throw away.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field
from enum import IntEnum

# v2: host sequence numbers 0 and 0xFFFF are refused (BAD_SEQ), PI_CONFIG refuses
# non-finite values, a decoded body of more than 32 bytes is OVERSIZE, HELLO_ACK also
# reports the board's PWM levels and ADC bits.
# v3: PARAM (one value of an on-board law), MODE 2 and 3 (signed-pi, safe-bias-pi: hardware/onboard.py),
# PI_CONFIG refuses gains outside the registry's bounds, STATUS reports the longest control computation,
# SETPOINT carries the reference as f32 degrees (SAMPLE still echoes it in 0.01 deg).
PROTO_VERSION = 3
HEADER = 4
MAX_FRAME = 32  # decoded bytes including the CRC (firmware MAX_FRAME)
# COBS adds exactly one byte to a block shorter than 254 bytes: a 32-byte body is 33 on
# the line (without its delimiter). A longer block is OVERSIZE.
MAX_ENCODED = MAX_FRAME + 1
NO_SEQ = 0xFFFF  # "no sequence number": error replies to undecodable blocks
SEQ_MIN, SEQ_MAX = 1, 0xFFFE  # the host's sequence numbers (0 and 0xFFFF are reserved)


class MsgType(IntEnum):
    """Frame types (firmware: the T_* enum)."""

    # host -> board
    HELLO = 0x01
    SET = 0x02
    CONFIG = 0x03
    PI_CONFIG = 0x04
    SETPOINT = 0x05
    MODE = 0x06
    STATUS_REQ = 0x07
    BYE = 0x08
    PARAM = 0x09
    # board -> host
    HELLO_ACK = 0x81
    SAMPLE = 0x82
    ACK = 0x83
    CONFIG_ACK = 0x84
    STATUS = 0x85
    ERROR = 0x8F


class ErrorCode(IntEnum):
    """ERROR frame codes (firmware: the E_* enum)."""

    BAD_CRC = 1
    BAD_COBS = 2
    OVERSIZE = 3
    TOO_SHORT = 4
    UNKNOWN_TYPE = 5
    BAD_LENGTH = 6
    NOT_CONNECTED = 7
    BAD_SESSION = 8
    BAD_VERSION = 9
    WRONG_MODE = 10
    BAD_VALUE = 11
    BAD_SEQ = 12


class Flag(IntEnum):
    """SAMPLE flag bits (firmware: the F_* enum)."""

    CONNECTED = 1 << 0
    WATCHDOG = 1 << 1
    TRIP_LEFT = 1 << 2
    TRIP_RIGHT = 1 << 3
    ONBOARD = 1 << 4
    FAN = 1 << 5
    OVERRUN = 1 << 6
    CLAMPED = 1 << 7


# Module-level names (P.SET, P.ERROR, P.F_WATCHDOG ...), the same IntEnum members.
HELLO, SET, CONFIG, PI_CONFIG, SETPOINT, MODE, STATUS_REQ, BYE, PARAM = (
    MsgType.HELLO, MsgType.SET, MsgType.CONFIG, MsgType.PI_CONFIG, MsgType.SETPOINT, MsgType.MODE,
    MsgType.STATUS_REQ, MsgType.BYE, MsgType.PARAM)
HELLO_ACK, SAMPLE, ACK, CONFIG_ACK, STATUS, ERROR = (
    MsgType.HELLO_ACK, MsgType.SAMPLE, MsgType.ACK, MsgType.CONFIG_ACK, MsgType.STATUS, MsgType.ERROR)
F_CONNECTED, F_WATCHDOG, F_TRIP_LEFT, F_TRIP_RIGHT = Flag.CONNECTED, Flag.WATCHDOG, Flag.TRIP_LEFT, Flag.TRIP_RIGHT
F_ONBOARD, F_FAN, F_OVERRUN, F_CLAMPED = Flag.ONBOARD, Flag.FAN, Flag.OVERRUN, Flag.CLAMPED

TYPE_NAMES = {int(t): t.name for t in MsgType}
ERROR_NAMES = {int(e): e.name for e in ErrorCode}

STATUS_FIELDS = (
    "rx_frames", "crc_errors", "cobs_errors", "oversize", "too_short", "bad_session",
    "wdt_trips", "fp_trips", "tick_overruns", "errors_sent",
    "ctrl_us_max",  # the longest on-board control computation since HELLO, us
    "ctrl_us_mean",  # their mean, us
)


def crc16(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection): check('123456789') = 0x29B1."""
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def cobs_encode(raw: bytes) -> bytes:
    out = bytearray([0])
    code_at, code = 0, 1
    for b in raw:
        if b == 0:
            out[code_at] = code
            code_at, code = len(out), 1
            out.append(0)
        else:
            out.append(b)
            code += 1
            if code == 0xFF:  # never reached by our short frames, kept for correctness
                out[code_at] = code
                code_at, code = len(out), 1
                out.append(0)
    out[code_at] = code
    return bytes(out)


def cobs_decode(enc: bytes) -> bytes | None:
    """The decoded block, or None if it is not valid COBS."""
    out = bytearray()
    i, n = 0, len(enc)
    while i < n:
        code = enc[i]
        if code == 0 or i + code > n:
            return None
        out += enc[i + 1 : i + code]
        i += code
        if code < 0xFF and i < n:
            out.append(0)
    return bytes(out)


@dataclass(frozen=True, slots=True)
class Frame:
    type: int
    session: int
    seq: int
    payload: bytes

    @property
    def name(self) -> str:
        return TYPE_NAMES.get(self.type, f"0x{self.type:02X}")


def encode(type_: int, session: int, seq: int, payload: bytes = b"") -> bytes:
    """The bytes to put on the line for one frame, delimiter included."""
    raw = struct.pack("<BBH", type_, session & 0xFF, seq & 0xFFFF) + payload
    raw += struct.pack("<H", crc16(raw))
    if len(raw) > MAX_FRAME:
        raise ValueError(f"frame of {len(raw)} bytes exceeds MAX_FRAME={MAX_FRAME}")
    return cobs_encode(raw) + b"\x00"


@dataclass
class ParserStats:
    frames: int = 0
    crc_errors: int = 0
    cobs_errors: int = 0
    oversize: int = 0  # blocks longer than any valid frame (runaway garbage)
    too_short: int = 0
    garbage_bytes: int = 0  # bytes thrown away in rejected blocks

    @property
    def rejected(self) -> int:
        return self.crc_errors + self.cobs_errors + self.oversize + self.too_short


@dataclass
class FrameParser:
    """Streaming decoder: ``feed(bytes)`` returns the complete, CRC-checked frames.

    A block that is not a whole valid frame (garbage, a frame cut by a reconnect, a bit
    error) is thrown away and counted by kind; the next delimiter starts afresh.
    """

    stats: ParserStats = field(default_factory=ParserStats)
    _buf: bytearray = field(default_factory=bytearray)
    _overflow: bool = False

    def resync(self) -> None:
        """Forget a partly received block (the port was reopened)."""
        if self._buf:
            self.stats.garbage_bytes += len(self._buf)
        self._buf.clear()
        self._overflow = False

    def feed(self, data: bytes) -> list[Frame]:
        frames: list[Frame] = []
        for b in data:
            if b != 0:
                if len(self._buf) < MAX_ENCODED:
                    self._buf.append(b)
                else:
                    self._overflow = True
                    self.stats.garbage_bytes += 1
                continue
            block, overflow = bytes(self._buf), self._overflow
            self._buf.clear()
            self._overflow = False
            if not block and not overflow:
                continue  # an empty block is a line flush, not an error
            frame = self._decode(block, overflow)
            if frame is not None:
                frames.append(frame)
        return frames

    def _decode(self, block: bytes, overflow: bool) -> Frame | None:
        st = self.stats
        if overflow:
            st.oversize += 1
            st.garbage_bytes += len(block)
            return None
        raw = cobs_decode(block)
        if raw is None:
            st.cobs_errors += 1
            st.garbage_bytes += len(block)
            return None
        if len(raw) > MAX_FRAME:  # cannot happen with MAX_ENCODED = MAX_FRAME + 1; kept as the rule
            st.oversize += 1
            st.garbage_bytes += len(block)
            return None
        if len(raw) < HEADER + 2:
            st.too_short += 1
            st.garbage_bytes += len(block)
            return None
        if crc16(raw[:-2]) != struct.unpack_from("<H", raw, len(raw) - 2)[0]:
            st.crc_errors += 1
            st.garbage_bytes += len(block)
            return None
        st.frames += 1
        type_, session, seq = struct.unpack_from("<BBH", raw)
        return Frame(type_, session, seq, raw[HEADER:-2])


# ---- payloads -----------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class SamplePayload:
    time_ms: int
    counts: int
    duty_left: int  # 0..255, as applied after the firmware's safety limits
    duty_right: int
    flags: int
    ack_seq: int  # the last valid host frame the firmware processed
    ref_cdeg: int  # on-board set-point, centidegrees

    FORMAT = "<IHBBBHh"

    @classmethod
    def parse(cls, payload: bytes) -> SamplePayload:
        return cls(*struct.unpack(cls.FORMAT, payload))


@dataclass(frozen=True, slots=True)
class HelloAck:
    proto_version: int
    fw_version: int
    sample_period_ms: int
    watchdog_ms: int
    rx_buffer: int  # the board's serial receive buffer in bytes: sizes the host's command window
    pwm_levels: int  # analogWrite's full scale (255)
    adc_bits: int  # analogRead's resolution (10)

    FORMAT = "<BBHHBBB"

    @classmethod
    def parse(cls, payload: bytes) -> HelloAck:
        if len(payload) != struct.calcsize(cls.FORMAT):
            # a v1 firmware's HELLO_ACK is 7 bytes: only its version is read, then refused
            return cls(payload[0] if payload else 0, *(0,) * 6)
        return cls(*struct.unpack(cls.FORMAT, payload))


@dataclass(frozen=True, slots=True)
class SafetyConfig:
    """The firmware's safety limits (the firmware clamps them to its hard limits)."""

    watchdog_ms: int = 250
    max_duty_left: int = 255
    max_duty_right: int = 255
    fp_threshold: int = 242  # duty counted as full power (95 %)
    max_full_ms: int = 1000  # continuous full power trips a side after this long
    cooldown_ms: int = 2000

    FORMAT = "<HBBBHH"

    def pack(self) -> bytes:
        return struct.pack(self.FORMAT, self.watchdog_ms, self.max_duty_left, self.max_duty_right,
                           self.fp_threshold, self.max_full_ms, self.cooldown_ms)

    @classmethod
    def parse(cls, payload: bytes) -> SafetyConfig:
        return cls(*struct.unpack(cls.FORMAT, payload))


@dataclass(frozen=True, slots=True)
class ErrorPayload:
    code: int
    dropped: int  # further errors the firmware folded into this report (rate limit)

    @property
    def name(self) -> str:
        return ERROR_NAMES.get(self.code, f"code {self.code}")

    @classmethod
    def parse(cls, payload: bytes) -> ErrorPayload:
        return cls(*struct.unpack("<BH", payload))


def set_payload(duty_left: int, duty_right: int, fan: bool) -> bytes:
    return struct.pack("<BBB", duty_left, duty_right, 1 if fan else 0)


def setpoint_payload(ref_deg: float, fan: bool) -> bytes:
    """SETPOINT: the on-board law's reference, degrees (f32: v2 sent 0.01 deg, and that rounding alone
    moved a closed loop as far as the board's float32 does), and the fan."""
    return struct.pack("<fB", ref_deg, 1 if fan else 0)


def pi_config_payload(kp: float, ki: float, kc: float, offset_counts: float, counts_per_deg: float,
                      direction: int) -> bytes:
    return struct.pack("<fffffb", kp, ki, kc, offset_counts, counts_per_deg, direction)


def param_payload(index: int, value: float) -> bytes:
    """PARAM: value ``index`` of hardware/onboard.py's table."""
    return struct.pack("<Bf", index, value)


def parse_status(payload: bytes) -> dict[str, int]:
    return dict(zip(STATUS_FIELDS, struct.unpack(f"<{len(STATUS_FIELDS)}H", payload)))


def encoded_size(payload_len: int) -> int:
    """Bytes on the line for a frame with this payload: COBS adds one, plus the delimiter."""
    return HEADER + payload_len + 2 + 1 + 1


def next_seq(seq: int) -> int:
    """The host's next sequence number: 1..0xFFFE, wrapping (0 and 0xFFFF are reserved)."""
    return SEQ_MIN if seq >= SEQ_MAX or seq < SEQ_MIN else seq + 1


def seq_delta(new: int, old: int) -> int:
    """new - old on the 16-bit sequence circle, in [-32768, 32767]."""
    return ((new - old + 0x8000) & 0xFFFF) - 0x8000
