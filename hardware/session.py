"""The protocol session: handshake, requests and replies, samples, pacing, reconnects.

One :class:`Session` per serial plant; it outlives the board's sessions (a reconnect
starts a new board session on the same object). It moves time only through
``clock.advance``; the transport below it does the bytes.

* Replies are matched by (session, seq), never by position (hardware/PROTOCOL.md).
* Every sample is counted; gaps and repeats are counted; the newest ``keep_samples`` are
  kept in :attr:`samples` and every one goes to ``sample_sink`` (a CSV writer) as it
  arrives, so memory does not grow with the length of a run.
* Commands go through :class:`~hardware.pacing.CommandPacer`, its window sized from the
  receive buffer the board reports in HELLO_ACK.
"""
from __future__ import annotations

import random
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import serial

from hardware import protocol as P
from hardware.board import Board
from hardware.calibration import Calibration
from hardware.clocks import Clock
from hardware.pacing import Command, CommandPacer
from hardware.transport import SerialTransport, one_line

if TYPE_CHECKING:  # the controllers are imported only by a run that sends one to the board
    from hardware.onboard import OnboardProgram

KEEP_SAMPLES = 6000  # 60 s at 100 Hz: what is kept in memory (every sample goes to the sink)


class ProtocolError(OSError):
    """The board answered, but not as the protocol says (wrong version, error reply, no reply).

    An OSError so that the run loop treats it like a lost port: the run stops, data is kept.
    """


@dataclass(frozen=True, slots=True)
class SampleRecord:
    """One received sample, as it came."""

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


class Session:
    def __init__(self, transport: SerialTransport, clock: Clock, board: Board, calibration: Calibration,
                 safety: P.SafetyConfig, onboard: OnboardProgram | None,
                 timeout_s: float, connect_timeout_s: float, max_reconnects: int, ack_timeout_s: float,
                 read_margin_s: float, session_seed: int | None, log: Callable[[str], None],
                 keep_samples: int = KEEP_SAMPLES) -> None:
        self.transport = transport
        self.clock = clock
        self.board = board  # as configured; replaced by what HELLO_ACK reports
        self.calibration = calibration
        self.safety = safety
        self.onboard = onboard  # the law the firmware runs (hardware/onboard.py), or None: the PC's
        self.timeout_s = timeout_s
        self.connect_timeout_s = connect_timeout_s
        self.max_reconnects = max_reconnects
        self.read_margin_s = read_margin_s
        self.log = log
        self._rng = random.Random(session_seed)

        self.stats = LinkStats()
        self.reconnect_reasons: list[str] = []  # one per link lost mid-run: when (plant time) and why
        self.pacer = CommandPacer(board.window_bytes, ack_timeout_s=ack_timeout_s, expire_s=timeout_s)
        self.samples: deque[SampleRecord] = deque(maxlen=keep_samples)
        self.sample_sink: Callable[[SampleRecord], None] | None = None
        self.last_sample: SampleRecord | None = None
        self.hello: P.HelloAck | None = None
        self.applied_safety: P.SafetyConfig | None = None
        self.session = 0  # the open board session (0: none)
        self.last_session = 0  # the most recent one (kept after close)
        self.last_tx_s = 0.0  # clock time of the last frame sent
        self.t0 = 0.0  # clock time of plant time 0
        self._opening = -1  # the session a HELLO is out for
        self._seq = 0
        self._replies: dict[int, P.Frame] = {}
        self._last_seq: int | None = None
        self._last_flags = 0
        self._session_time_base = 0.0
        self._session_first_ms: int | None = None

    # ---- sending ----------------------------------------------------------------------------
    def send(self, type_: int, payload: bytes = b"", session: int | None = None) -> int:
        self._seq = P.next_seq(self._seq)
        frame = P.encode(type_, self.session if session is None else session, self._seq, payload)
        self.transport.write(frame)
        self.last_tx_s = self.clock.now()
        return self._seq

    def send_paced(self, type_: int, payload: bytes) -> None:
        self._send_ready(self.pacer.submit(Command(type_, payload), self.clock.now()))

    def _send_ready(self, command: Command | None) -> None:
        if command is not None:
            seq = self.send(command.type, command.payload)
            self.pacer.sent(seq, command.size, self.clock.now())
        st, p = self.stats, self.pacer
        st.commands_sent, st.commands_coalesced, st.commands_unacked = p.sent_count, p.coalesced, p.unacked

    def advance_ms(self) -> None:
        self.clock.advance(self.clock.now() + 0.001, self.transport)

    # ---- receiving --------------------------------------------------------------------------
    def on_frame(self, f: P.Frame) -> None:
        self.stats.frames += 1
        if f.session != self.session or self.session == 0:
            # The reply to the HELLO being sent is the one frame taken outside a session.
            if f.type in (P.HELLO_ACK, P.ERROR) and f.session == self._opening:
                self._replies[f.seq] = f
            else:
                self.stats.stale_frames += 1
            return
        if f.type == P.SAMPLE:
            self._on_sample(f)
        elif f.type == P.ERROR:
            e = P.ErrorPayload.parse(f.payload)
            self.stats.device_errors += 1 + e.dropped
            if f.seq != P.NO_SEQ and f.seq in self._pending:
                self._replies[f.seq] = f  # only a request waits for its reply: nothing piles up
        elif f.seq in self._pending:
            self._replies[f.seq] = f

    _pending: set[int] = frozenset()  # the seqs of the requests waiting for a reply

    def _on_sample(self, f: P.Frame) -> None:
        s = P.SamplePayload.parse(f.payload)
        st = self.stats
        if self._last_seq is not None:
            d = P.seq_delta(f.seq, self._last_seq)
            if d <= 0:
                st.samples_repeated += 1
                return
            st.samples_lost += d - 1
        now = self.clock.now()
        if self._session_first_ms is None:
            self._session_first_ms = s.time_ms
            # The first session starts the plant's clock; a later one continues it.
            self._session_time_base = 0.0 if st.samples == 0 else now - self.t0
        self._last_seq = f.seq
        st.samples += 1
        rec = SampleRecord(
            host_time_s=now - self.t0,
            time_s=self._session_time_base + (s.time_ms - self._session_first_ms) * 1e-3,
            session=f.session, seq=f.seq, time_ms=s.time_ms, counts=s.counts,
            theta_rad=self.calibration.theta_rad(s.counts), duty_left=s.duty_left, duty_right=s.duty_right,
            flags=s.flags, ack_seq=s.ack_seq, ref_cdeg=s.ref_cdeg,
        )
        self.samples.append(rec)
        if self.sample_sink is not None:
            self.sample_sink(rec)
        self.last_sample = rec
        rising = s.flags & ~self._last_flags
        if rising & P.F_WATCHDOG:
            st.watchdog_trips += 1
        if rising & (P.F_TRIP_LEFT | P.F_TRIP_RIGHT):
            st.full_power_trips += (rising & (P.F_TRIP_LEFT | P.F_TRIP_RIGHT)).bit_count()
        self._last_flags = s.flags
        # The board processes in order: its ack_seq acknowledges every older command too.
        self._send_ready(self.pacer.acked(s.ack_seq, now))

    # ---- requests ---------------------------------------------------------------------------
    def request(self, type_: int, payload: bytes, expect: int, timeout_s: float = 0.3) -> P.Frame:
        seq = self.send(type_, payload)
        self._pending = {seq}
        try:
            deadline = self.clock.now() + timeout_s
            while seq not in self._replies:
                self.transport.raise_if_lost()
                if self.clock.now() >= deadline and not self._looked_again(seq):
                    raise ProtocolError(f"{self.transport.port}: no reply to {P.TYPE_NAMES[type_]} "
                                        f"within {timeout_s:g} s")
                self.advance_ms()
        finally:
            self._pending = frozenset()
        reply = self._replies.pop(seq)
        if reply.type == P.ERROR:
            e = P.ErrorPayload.parse(reply.payload)
            raise ProtocolError(f"{self.transport.port}: the board rejected {P.TYPE_NAMES[type_]}: {e.name}")
        if reply.type != expect:
            raise ProtocolError(f"{self.transport.port}: {P.TYPE_NAMES[type_]} answered by {reply.name}")
        return reply

    def _hello(self, session: int) -> P.HelloAck:
        """HELLO, retried every 50 ms through the board's boot, until HELLO_ACK or the connect timeout."""
        port = self.transport.port
        start = self.clock.now()
        self.transport.write(b"\x00")  # a delimiter first: ends any half frame the board may hold
        while True:
            self.transport.raise_if_lost()
            if self.clock.now() - start > self.connect_timeout_s:
                raise ProtocolError(f"{port}: no HELLO reply within {self.connect_timeout_s:g} s "
                                    "(is the smajoint firmware flashed? try 'smajoint firmware flash')")
            seq = self.send(P.HELLO, bytes([P.PROTO_VERSION]), session=session)
            self._pending = {seq}
            until = self.clock.now() + 0.05
            while self.clock.now() < until and seq not in self._replies:
                self.advance_ms()
            self._looked_again(seq)
            self._pending = frozenset()
            reply = self._replies.pop(seq, None)
            if reply is not None and reply.type == P.ERROR:
                e = P.ErrorPayload.parse(reply.payload)
                raise ProtocolError(f"{port}: the board refused the handshake: {e.name} "
                                    f"(host protocol v{P.PROTO_VERSION})")
            if reply is not None and reply.type == P.HELLO_ACK:
                ack = P.HelloAck.parse(reply.payload)
                if ack.proto_version != P.PROTO_VERSION:
                    raise ProtocolError(f"{port}: firmware speaks protocol v{ack.proto_version}, "
                                        f"this host v{P.PROTO_VERSION}: reflash with 'smajoint firmware flash'")
                return ack

    def start(self) -> None:
        """A new board session: HELLO, limits, mode, then the first sample."""
        self.session = 0
        session = self._rng.randrange(1, 256)
        while session == self.last_session:  # a reconnect never re-uses the old session number
            session = self._rng.randrange(1, 256)
        self.last_session = self._opening = session
        self._replies.clear()
        self.pacer.reset()
        self._last_seq = None
        self._last_flags = 0
        self._session_first_ms = None
        ack = self._hello(session)
        self.hello = ack
        board = self.board.with_hello(ack)
        biggest = P.encoded_size(max(len(P.set_payload(0, 0, False)), len(P.setpoint_payload(0, False))))
        if board.window_bytes < biggest:
            raise ProtocolError(f"{self.transport.port}: the board reports a {ack.rx_buffer}-byte receive buffer: "
                                f"too small for one command ({biggest} bytes + {Board.RX_HEADROOM} spare)")
        self.board = board
        self.pacer.window_bytes = board.window_bytes  # sized from the buffer the board reports
        self.session = session
        self._opening = -1
        self.transport.last_rx_s = self.clock.now()
        cfg = self.request(P.CONFIG, self.safety.pack(), P.CONFIG_ACK)
        self.applied_safety = P.SafetyConfig.parse(cfg.payload)
        if self.onboard is not None:
            prog, c = self.onboard, self.calibration
            self.request(P.PI_CONFIG, P.pi_config_payload(prog.kp, prog.ki, prog.kc, c.offset_counts,
                                                          c.counts_per_deg, c.direction), P.ACK)
            for index, value in prog.values:
                self.request(P.PARAM, P.param_payload(index, value), P.ACK)
            self.request(P.MODE, bytes([prog.mode]), P.ACK)
        # A sample that came after the configuration (the first of the session, unless uploading an
        # on-board law took longer than a sample period): plant time 0 is just after it, so the
        # host's ticks keep one phase to the board's sample clock, whatever the upload took.
        seen = self.stats.samples
        deadline = self.clock.now() + self.timeout_s
        while self._session_first_ms is None or self.stats.samples == seen:
            if self.clock.now() > deadline:
                self.transport.pump()  # one more look, without waiting, before the deadline counts
            if self.clock.now() > deadline and (self._session_first_ms is None or self.stats.samples == seen):
                raise ProtocolError(f"{self.transport.port}: connected, but no sample within {self.timeout_s:g} s")
            self.advance_ms()
        self.clock.advance(self.clock.now() + self.read_margin_s, self.transport)

    def connect(self) -> None:
        self.transport.open()
        self.clock.port_opened(self.transport)
        self.start()

    def reconnect(self) -> None:
        t = self.transport
        reason = one_line(t.lost) if t.lost is not None else f"no data for {self.timeout_s:g} s"
        self.reconnect_reasons.append(f"t = {self.clock.now() - self.t0:.3f} s: {reason}")
        for attempt in range(1, self.max_reconnects + 1):
            self.stats.reconnects += 1
            self.log(f"reconnecting to {t.port} ({reason}), attempt {attempt}")
            t.close()
            try:
                self.connect()
                return
            except (serial.SerialException, OSError) as err:
                reason = one_line(err)
                t.lost = None
                self.clock.advance(self.clock.now() + 0.2, t)
        raise serial.SerialException(f"{t.port}: link lost and {self.max_reconnects} reconnects failed: {reason}")

    def _looked_again(self, seq: int) -> bool:
        """Whether the reply to ``seq`` came after all: a deadline that passed while the host was
        not running (stopped, starved) gets one more read of what is waiting, without waiting."""
        if seq not in self._replies:
            self.transport.pump()
        return seq in self._replies

    def check_link(self) -> None:
        t = self.transport
        if t.lost is None and self.clock.now() - t.last_rx_s > self.timeout_s:
            t.pump()  # one more look, without waiting, before the silence counts
        if t.lost is not None or self.clock.now() - t.last_rx_s > self.timeout_s:
            self.reconnect()
        self.stats.rx_sync_timeouts = t.rx_sync_timeouts

    def bye(self) -> None:
        """BYE (both duties to zero), twice if unanswered; bounded by the request timeout.

        A Ctrl-C here ends the attempts at once (the firmware's watchdog covers the rest) and
        is not raised: closing must never lose the run's data.
        """
        try:
            if self.transport.usable and self.session:
                for _ in range(2):
                    try:
                        self.request(P.BYE, b"", P.ACK, timeout_s=0.05)
                        break
                    except (ProtocolError, serial.SerialException, OSError):
                        continue
        except KeyboardInterrupt:
            self.log("interrupted while closing: the firmware's watchdog zeroes the duties")
        except Exception as err:  # noqa: BLE001 -- an emulator that stopped answering: the same fallback
            if not getattr(err, "reported", False):  # a stalled emulator has said so already, once
                self.log(f"no BYE reply ({one_line(err)}): the firmware's watchdog zeroes the duties")
        finally:
            self.session = 0
