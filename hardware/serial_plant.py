"""The serial plant: the UNO (real or emulated) behind the same Plant interface as the simulation.

One code path for both: the port is any pyserial device or URL, and time moves only
through ``clock.advance`` (real time for a board, lockstep co-simulation with
``--emulate``). See hardware/PROTOCOL.md for the frames.

What it guarantees:

* every sample frame received is kept in :attr:`SerialPlant.samples`; lost (sequence
  gaps), repeated, corrupt, stale (other session) and late frames are counted;
* commands are paced for the UNO's 64-byte receive buffer: at most ``window_bytes``
  unacknowledged bytes in flight; if the window is full the newest command waits and
  replaces an older waiting one (counted as ``commands_coalesced``);
* a silent or lost port is reopened and the session re-established (``reconnects``);
* ``close()`` (also via ``with``, atexit and the run loop's ``finally``) sends BYE, which
  zeroes both duties; if the port is gone, the firmware's watchdog zeroes them within
  its bound (250 ms by default).
"""
from __future__ import annotations

import atexit
import dataclasses
import math
import random
import sys
from collections import deque
from dataclasses import dataclass
from typing import Callable

import serial

from smajoint_mj.plant import Sample

from . import protocol as P
from .calibration import Calibration
from .clocks import Clock, WallClock

BAUD = 115200
UNO_RX_BUFFER = 64


class ProtocolError(OSError):
    """The board answered, but not as the protocol says (wrong version, error reply, no reply).

    An OSError so that the run loop treats it like a lost port: the run stops, data is kept.
    """


@dataclass(frozen=True, slots=True)
class SampleRecord:
    """One received sample, as it came (nothing is dropped from this list)."""

    host_time_s: float  # plant time when it arrived
    time_s: float  # the board's sample time on the plant's time base
    session: int
    seq: int
    time_ms: int
    counts: int
    theta_rad: float
    duty_left: int
    duty_right: int
    flags: int
    ack_seq: int
    ref_cdeg: int


@dataclass
class LinkStats:
    """Counters of everything that went wrong (and right) on the link."""

    frames: int = 0
    samples: int = 0
    samples_lost: int = 0  # sequence gaps
    samples_repeated: int = 0  # sequence numbers seen before (not re-used as new)
    late: int = 0  # a read() found no sample newer than late_after_s
    stale_frames: int = 0  # frames of another session (before a reconnect, or someone else's)
    device_errors: int = 0  # malformed frames the firmware reported (ERROR count + dropped)
    commands_sent: int = 0
    commands_coalesced: int = 0
    commands_unacked: int = 0  # sent but never acknowledged (lost on the way in)
    reconnects: int = 0
    rx_sync_timeouts: int = 0
    watchdog_trips: int = 0  # rising edges of the sample's watchdog flag
    full_power_trips: int = 0  # rising edges of either side's trip flag


@dataclass
class _InFlight:
    seq: int
    size: int
    sent_s: float


class SerialPlant:
    """The Plant protocol over a serial link to the smajoint firmware."""

    def __init__(
        self,
        port: str,
        calibration: Calibration | None = None,
        clock: Clock | None = None,
        baud: int = BAUD,
        safety: P.SafetyConfig | None = None,
        onboard_pi: tuple[float, float, float] | None = None,
        period_s: float = 0.01,
        timeout_s: float = 0.5,
        connect_timeout_s: float = 3.0,
        max_reconnects: int = 3,
        window_bytes: int = 48,
        ack_timeout_s: float = 0.03,
        late_after_s: float | None = None,
        read_margin_s: float = 0.002,
        session_seed: int | None = None,
        log: Callable[[str], None] | None = None,
    ) -> None:
        self.port = port
        self.calibration = calibration or Calibration.from_sensor()
        self.clock = clock or WallClock()
        self.baud = baud
        self.safety = safety or P.SafetyConfig()
        self.onboard_pi = onboard_pi  # (kp, ki, kc): the firmware runs the PI loop
        self.period_s = period_s
        self.timeout_s = timeout_s
        self.connect_timeout_s = connect_timeout_s
        self.max_reconnects = max_reconnects
        self.window_bytes = min(window_bytes, UNO_RX_BUFFER - 8)
        self.ack_timeout_s = ack_timeout_s  # > a sample period + the command's time on the wire
        self.late_after_s = late_after_s if late_after_s is not None else 1.5 * period_s
        self.read_margin_s = read_margin_s
        self._rng = random.Random(session_seed)
        self._log = log or (lambda msg: (sys.stderr.write(f"smajoint: {msg}\n"), sys.stderr.flush()))

        self.stats = LinkStats()
        self.samples: list[SampleRecord] = []
        self.parser = P.FrameParser()
        self.tx_bytes = 0
        self.rx_bytes = 0
        self.last_tx_s = 0.0  # clock time of the last frame sent
        self.tx_tap: bytearray | None = None  # set to a bytearray to record every byte sent
        self.rx_tap: bytearray | None = None  # ... and every byte received
        self.session = 0
        self.hello: P.HelloAck | None = None
        self.applied_safety: P.SafetyConfig | None = None
        self.ser: serial.SerialBase | None = None
        self._seq = 0
        self._replies: dict[int, P.Frame] = {}
        self._inflight: deque[_InFlight] = deque()
        self._waiting: tuple[int, bytes] | None = None
        self._last_sample: SampleRecord | None = None
        self._last_seq: int | None = None
        self._last_flags = 0
        self._last_read_seq: int | None = None
        self._last_rx_s = 0.0
        self._session_time_base = 0.0
        self._session_first_ms: int | None = None
        self._ref_cdeg = 0
        self._fan = False
        self._lost: BaseException | None = None
        self._closed = False
        self.t0 = 0.0

        atexit.register(self.close)
        self.t0 = self.clock.now()
        try:
            self._open()
            self._start_session()
        except BaseException:
            self.close()
            raise
        # Plant time 0: the first sample has just arrived (plus read_margin_s). Re-express
        # what was received during the handshake on that time base.
        shift = self.clock.now() - self.t0
        self.t0 += shift
        self.samples = [dataclasses.replace(r, host_time_s=r.host_time_s - shift) for r in self.samples]
        self._last_sample = self.samples[-1] if self.samples else None

    # ---- the link (used by the clock) -------------------------------------------------------
    def _open(self) -> None:
        try:
            self.ser = serial.serial_for_url(self.port, baudrate=self.baud, timeout=0.05, write_timeout=1.0)
        except (serial.SerialException, ValueError) as err:
            raise serial.SerialException(f"cannot open {self.port}: {_one_line(err)}") from None
        self.parser.resync()  # a block cut by the close is not completed by new bytes
        self.clock.port_opened(self)
        self._lost = None

    def _close_port(self) -> None:
        if self.ser is not None:
            try:
                self.ser.close()
            except (OSError, serial.SerialException):
                pass
        self.ser = None

    def pump(self, min_rx_total: int | None = None) -> None:
        """Read and parse what arrived; with min_rx_total, wait (bounded) until that many bytes came."""
        if self.ser is None or self._lost is not None:
            return
        try:
            waited = 0
            while True:
                n = self.ser.in_waiting
                if n == 0 and min_rx_total is not None and self.rx_bytes < min_rx_total:
                    n = min_rx_total - self.rx_bytes  # blocking read, bounded by the port timeout
                    waited += 1
                data = self.ser.read(n) if n else b""
                if data:
                    self.rx_bytes += len(data)
                    if self.rx_tap is not None:
                        self.rx_tap += data
                    self._last_rx_s = self.clock.now()
                    for frame in self.parser.feed(data):
                        self._on_frame(frame)
                if min_rx_total is None or self.rx_bytes >= min_rx_total:
                    if not data or min_rx_total is not None:
                        break
                elif waited > 20:  # ~1 s: the bytes the emulator wrote never came
                    self.stats.rx_sync_timeouts += 1
                    self.rx_bytes = min_rx_total
                    break
        except (serial.SerialException, OSError) as err:
            self._mark_lost(err)

    def _write(self, data: bytes) -> None:
        if self.ser is None or self._lost is not None:
            return
        try:
            self.ser.write(data)
            self.tx_bytes += len(data)
            if self.tx_tap is not None:
                self.tx_tap += data
        except (serial.SerialException, OSError) as err:
            self._mark_lost(err)

    def inject(self, data: bytes) -> None:
        """Put raw bytes on the line (fault injection in tests; they count as host bytes)."""
        self._write(data)

    def _mark_lost(self, err: BaseException) -> None:
        if self._lost is None:
            self._lost = err
            self._log(f"serial link lost: {_one_line(err)}")

    # ---- frames ------------------------------------------------------------------------------
    def _next_seq(self) -> int:
        self._seq = (self._seq + 1) & 0xFFFF
        if self._seq == P.NO_SEQ:  # reserved for "no sequence" in error replies
            self._seq = 0
        return self._seq

    def _send(self, type_: int, payload: bytes = b"", session: int | None = None) -> int:
        seq = self._next_seq()
        frame = P.encode(type_, self.session if session is None else session, seq, payload)
        self._write(frame)
        self.last_tx_s = self.clock.now()
        return seq

    def _on_frame(self, f: P.Frame) -> None:
        self.stats.frames += 1
        if f.session != self.session or self.session == 0:
            # The reply to the HELLO being sent is the one frame taken outside a session.
            if f.type in (P.HELLO_ACK, P.ERROR) and f.session == self._opening_session:
                self._replies[f.seq] = f
            else:
                self.stats.stale_frames += 1
            return
        if f.type == P.SAMPLE:
            self._on_sample(f)
        elif f.type == P.ERROR:
            e = P.ErrorPayload.parse(f.payload)
            self.stats.device_errors += 1 + e.dropped
            if f.seq != P.NO_SEQ:
                self._replies[f.seq] = f
        else:
            self._replies[f.seq] = f

    _opening_session = -1
    _previous_session = 0

    def _on_sample(self, f: P.Frame) -> None:
        s = P.SamplePayload.parse(f.payload)
        st = self.stats
        if self._last_seq is not None:
            d = P.seq_delta(f.seq, self._last_seq)
            if d <= 0:
                st.samples_repeated += 1
                return
            st.samples_lost += d - 1
        if self._session_first_ms is None:
            self._session_first_ms = s.time_ms
            # The first session starts the plant's clock; a later one continues it.
            self._session_time_base = 0.0 if not self.samples else self.clock.now() - self.t0
        self._last_seq = f.seq
        st.samples += 1
        rec = SampleRecord(
            host_time_s=self.clock.now() - self.t0,
            time_s=self._session_time_base + (s.time_ms - self._session_first_ms) * 1e-3,
            session=f.session, seq=f.seq, time_ms=s.time_ms, counts=s.counts,
            theta_rad=self.calibration.theta_rad(s.counts), duty_left=s.duty_left, duty_right=s.duty_right,
            flags=s.flags, ack_seq=s.ack_seq, ref_cdeg=s.ref_cdeg,
        )
        self.samples.append(rec)
        self._last_sample = rec
        rising = s.flags & ~self._last_flags
        if rising & P.F_WATCHDOG:
            st.watchdog_trips += 1
        if rising & (P.F_TRIP_LEFT | P.F_TRIP_RIGHT):
            st.full_power_trips += bin(rising & (P.F_TRIP_LEFT | P.F_TRIP_RIGHT)).count("1")
        self._last_flags = s.flags
        self._acked(s.ack_seq)

    # ---- pacing --------------------------------------------------------------------------------
    def _acked(self, ack_seq: int) -> None:
        """A sample says which host frame the board processed last (it processes in order)."""
        while self._inflight and P.seq_delta(ack_seq, self._inflight[0].seq) >= 0:
            self._inflight.popleft()
        # Older commands still unacknowledged by a fresh sample were lost on the way in
        # (garbage merged with them, a bit error): free their room in the window now, or
        # one lost command would stall every later one and let the watchdog trip.
        now = self.clock.now()
        while self._inflight and now - self._inflight[0].sent_s > self.ack_timeout_s:
            self._inflight.popleft()
            self.stats.commands_unacked += 1
        self._send_waiting()

    def _expire_inflight(self) -> None:
        now = self.clock.now()
        while self._inflight and now - self._inflight[0].sent_s > self.timeout_s:
            self._inflight.popleft()
            self.stats.commands_unacked += 1

    def _send_paced(self, type_: int, payload: bytes) -> None:
        if self._waiting is not None:
            self.stats.commands_coalesced += 1
        self._waiting = (type_, payload)
        self._expire_inflight()
        self._send_waiting()

    def _send_waiting(self) -> None:
        if self._waiting is None:
            return
        type_, payload = self._waiting
        size = len(P.encode(type_, self.session, 0, payload))
        if sum(c.size for c in self._inflight) + size > self.window_bytes:
            return
        self._waiting = None
        seq = self._send(type_, payload)
        self._inflight.append(_InFlight(seq, size, self.clock.now()))
        self.stats.commands_sent += 1

    # ---- requests --------------------------------------------------------------------------
    def _request(self, type_: int, payload: bytes, expect: int, timeout_s: float = 0.3,
                 session: int | None = None) -> P.Frame:
        seq = self._send(type_, payload, session)
        deadline = self.clock.now() + timeout_s
        while seq not in self._replies:
            if self._lost is not None:
                raise serial.SerialException(f"{self.port}: {_one_line(self._lost)}")
            if self.clock.now() >= deadline:
                raise ProtocolError(f"{self.port}: no reply to {P.TYPE_NAMES[type_]} within {timeout_s:g} s")
            self.clock.advance(self.clock.now() + 0.001, self)
        reply = self._replies.pop(seq)
        if reply.type == P.ERROR:
            e = P.ErrorPayload.parse(reply.payload)
            raise ProtocolError(f"{self.port}: the board rejected {P.TYPE_NAMES[type_]}: {e.name}")
        if reply.type != expect:
            raise ProtocolError(f"{self.port}: {P.TYPE_NAMES[type_]} answered by {reply.name}")
        return reply

    def _start_session(self) -> None:
        """HELLO (retried through the board's boot), limits, mode, then the first sample."""
        self.session = 0
        previous = self.session or self._previous_session
        session = self._rng.randrange(1, 256)
        while session == previous:  # a reconnect never re-uses the old session number
            session = self._rng.randrange(1, 256)
        self._previous_session = session
        self._opening_session = session
        self._replies.clear()
        self._inflight.clear()
        self._waiting = None
        self._last_seq = None
        self._last_flags = 0
        self._session_first_ms = None
        start = self.clock.now()
        # A delimiter first: ends any half frame the board may hold from before.
        self._write(b"\x00")
        ack = None
        while ack is None:
            if self._lost is not None:
                raise serial.SerialException(f"{self.port}: {_one_line(self._lost)}")
            if self.clock.now() - start > self.connect_timeout_s:
                raise ProtocolError(
                    f"{self.port}: no HELLO reply within {self.connect_timeout_s:g} s "
                    "(is the smajoint firmware flashed? try 'smajoint firmware flash')")
            seq = self._send(P.HELLO, bytes([P.PROTO_VERSION]), session=session)
            until = self.clock.now() + 0.05
            while self.clock.now() < until and seq not in self._replies:
                self.clock.advance(self.clock.now() + 0.001, self)
            reply = self._replies.pop(seq, None)
            if reply is not None and reply.type == P.ERROR:
                e = P.ErrorPayload.parse(reply.payload)
                raise ProtocolError(f"{self.port}: the board refused the handshake: {e.name} "
                                    f"(host protocol v{P.PROTO_VERSION})")
            if reply is not None and reply.type == P.HELLO_ACK:
                ack = P.HelloAck.parse(reply.payload)
        if ack.proto_version != P.PROTO_VERSION:
            raise ProtocolError(f"{self.port}: firmware speaks protocol v{ack.proto_version}, "
                                f"this host v{P.PROTO_VERSION}: reflash with 'smajoint firmware flash'")
        self.hello = ack
        self.session = session
        self._opening_session = -1
        self._last_rx_s = self.clock.now()
        cfg = self._request(P.CONFIG, self.safety.pack(), P.CONFIG_ACK)
        self.applied_safety = P.SafetyConfig.parse(cfg.payload)
        if self.onboard_pi is not None:
            kp, ki, kc = self.onboard_pi
            c = self.calibration
            self._request(P.PI_CONFIG, P.pi_config_payload(kp, ki, kc, c.offset_counts, c.counts_per_deg,
                                                           c.direction), P.ACK)
            self._request(P.MODE, bytes([1]), P.ACK)
        # The first sample of the session.
        deadline = self.clock.now() + self.timeout_s
        while self._session_first_ms is None:
            if self.clock.now() > deadline:
                raise ProtocolError(f"{self.port}: connected, but no sample within {self.timeout_s:g} s")
            self.clock.advance(self.clock.now() + 0.001, self)
        self.clock.advance(self.clock.now() + self.read_margin_s, self)

    def _reconnect(self) -> None:
        reason = _one_line(self._lost) if self._lost is not None else f"no data for {self.timeout_s:g} s"
        for attempt in range(1, self.max_reconnects + 1):
            self.stats.reconnects += 1
            self._log(f"reconnecting to {self.port} ({reason}), attempt {attempt}")
            self._close_port()
            try:
                self._open()
                self._start_session()
                return
            except (serial.SerialException, OSError) as err:
                reason = _one_line(err)
                self._lost = None
                self.clock.advance(self.clock.now() + 0.2, self)
        raise serial.SerialException(f"{self.port}: link lost and {self.max_reconnects} reconnects failed: {reason}")

    def _check_link(self) -> None:
        if self._closed:
            raise serial.SerialException(f"{self.port}: the plant is closed")
        if self._lost is not None or self.clock.now() - self._last_rx_s > self.timeout_s:
            self._reconnect()

    # ---- the Plant protocol --------------------------------------------------------------------
    def read(self) -> Sample:
        self._check_link()
        self.pump()
        s = self._last_sample
        assert s is not None  # the session always starts with a sample
        if self.clock.now() - self.t0 - s.host_time_s > self.late_after_s or s.seq == self._last_read_seq:
            self.stats.late += 1
        self._last_read_seq = s.seq
        return Sample(s.time_s, s.theta_rad)

    def write(self, duty_left: float, duty_right: float, fan: bool) -> None:
        self._check_link()
        self._fan = bool(fan)
        if self.onboard_pi is not None:
            self._send_paced(P.SETPOINT, P.setpoint_payload(self._ref_cdeg, fan))
            return
        q = 255
        left = round(_clip01(duty_left) * q)
        right = round(_clip01(duty_right) * q)
        self._send_paced(P.SET, P.set_payload(left, right, fan))

    def set_reference(self, theta_ref_deg: float) -> None:
        """On-board mode: the set-point the firmware's PI follows (sent with the next write)."""
        self._ref_cdeg = max(-32768, min(32767, round(theta_ref_deg * 100)))

    def wait_until(self, t: float) -> None:
        self._check_link()
        self.clock.advance(self.t0 + t, self)
        self._check_link()

    @property
    def last_sample(self) -> SampleRecord | None:
        return self._last_sample

    def status(self) -> dict[str, int]:
        """The firmware's own counters (STATUS_REQ)."""
        self._check_link()
        return P.parse_status(self._request(P.STATUS_REQ, b"", P.STATUS).payload)

    def telemetry(self) -> dict[str, float]:
        s = self._last_sample
        out = {k: float(v) for k, v in vars(self.stats).items()}
        out["frames_corrupt"] = float(self.parser.stats.rejected)
        out["adc_counts"] = float(s.counts) if s else math.nan
        out["duty_left_applied"] = s.duty_left / 255.0 if s else math.nan
        out["duty_right_applied"] = s.duty_right / 255.0 if s else math.nan
        out["board_flags"] = float(s.flags) if s else math.nan
        out.update(self.clock.telemetry())
        return out

    def close(self) -> None:
        """Both duties to zero (BYE, twice if unanswered), then close the port. Idempotent."""
        if self._closed:
            return
        self._closed = True
        atexit.unregister(self.close)
        try:
            if self.ser is not None and self._lost is None and self.session:
                for _ in range(2):
                    try:
                        self._request(P.BYE, b"", P.ACK, timeout_s=0.05)
                        break
                    except (ProtocolError, serial.SerialException, OSError):
                        continue
        except BaseException:  # a second Ctrl-C while closing: the firmware watchdog covers it
            pass
        finally:
            self.session = 0
            self._close_port()

    def __enter__(self) -> "SerialPlant":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _clip01(x: float) -> float:
    if not math.isfinite(x):
        return 0.0  # a NaN duty from a broken controller must not heat anything
    return min(max(x, 0.0), 1.0)


def _one_line(err: BaseException | None) -> str:
    text = str(err) if err is not None else ""
    return text.splitlines()[0] if text else type(err).__name__
