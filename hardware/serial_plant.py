"""The serial plant: the UNO (real or emulated) behind the same Plant interface as the simulation.

A thin facade over three parts with one job each:

* :mod:`hardware.transport`: the port, bounded reads, lost-port handling;
* :mod:`hardware.session`: handshake, requests, samples, reconnects;
* :mod:`hardware.pacing`: the command window for the board's receive buffer.

The constructor does no I/O: :meth:`SerialPlant.open` (or ``with SerialPlant(...) as p``)
connects. Time moves only through ``clock.advance`` (real time for a board, lockstep
co-simulation with ``--emulate``). ``close()`` (also via ``with``, atexit and the run loop's
``finally``) sends BYE, which zeroes both duties; if the port is gone, the firmware's
watchdog zeroes them within its bound (250 ms by default). See hardware/PROTOCOL.md.
"""
from __future__ import annotations

import atexit
import dataclasses
import math
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING, Self

import serial

from hardware import protocol as P
from hardware.board import UNO, Board
from hardware.calibration import Calibration
from hardware.clocks import Clock, WallClock
from hardware.session import KEEP_SAMPLES, LinkStats, ProtocolError, SampleRecord, Session
from hardware.transport import SerialTransport
from smajoint_mj.core.plant import Sample, duty_level

if TYPE_CHECKING:  # the controllers are imported only by a run that sends one to the board
    from hardware.onboard import OnboardProgram

__all__ = ["BAUD", "LinkStats", "ProtocolError", "SampleRecord", "SerialPlant"]

BAUD = UNO.baud


def _stderr_log(msg: str) -> None:
    sys.stderr.write(f"smajoint: {msg}\n")
    sys.stderr.flush()


class SerialPlant:
    """The Plant protocol over a serial link to the smajoint firmware."""

    def __init__(
        self,
        port: str,
        calibration: Calibration | None = None,
        clock: Clock | None = None,
        baud: int | None = None,
        safety: P.SafetyConfig | None = None,
        onboard: OnboardProgram | None = None,
        period_s: float = 0.01,
        timeout_s: float = 0.5,
        connect_timeout_s: float = 3.0,
        max_reconnects: int = 3,
        board: Board = UNO,
        ack_timeout_s: float = 0.03,
        late_after_s: float | None = None,
        read_margin_s: float = 0.002,
        session_seed: int | None = None,
        keep_samples: int = KEEP_SAMPLES,
        log: Callable[[str], None] | None = None,
    ) -> None:
        self.clock = clock or WallClock()
        self.calibration = calibration or Calibration.from_sensor()
        self.onboard = onboard  # the firmware runs this law (hardware/onboard.py); the PC sends set-points
        self.period_s = period_s
        self.late_after_s = late_after_s if late_after_s is not None else 1.5 * period_s
        log = log or _stderr_log
        self.transport = SerialTransport(port, baud or board.baud, self._on_frame, self.clock.now, log)
        self.link = Session(self.transport, self.clock, board, self.calibration, safety or P.SafetyConfig(),
                            onboard, timeout_s=timeout_s, connect_timeout_s=connect_timeout_s,
                            max_reconnects=max_reconnects, ack_timeout_s=ack_timeout_s,
                            read_margin_s=read_margin_s, session_seed=session_seed, log=log,
                            keep_samples=keep_samples)
        self._last_read_seq: int | None = None
        self._ref_deg = 0.0
        self._opened = False
        self._closed = False

    def _on_frame(self, frame: P.Frame) -> None:
        self.link.on_frame(frame)

    # ---- connecting ----------------------------------------------------------------------------
    def open(self) -> Self:
        """Open the port, handshake, wait for the first sample: plant time 0. Returns self."""
        if self._opened:
            return self
        self._opened = True
        atexit.register(self.close)
        link = self.link
        link.t0 = self.clock.now()
        try:
            link.connect()
        except BaseException:
            self.close()
            raise
        # Plant time 0: the first sample has just arrived (plus read_margin_s). Re-express
        # what was received during the handshake on that time base.
        shift = self.clock.now() - link.t0
        link.t0 += shift
        kept = [dataclasses.replace(r, host_time_s=r.host_time_s - shift) for r in link.samples]
        link.samples.clear()
        link.samples.extend(kept)
        link.last_sample = kept[-1] if kept else None
        return self

    def set_sample_sink(self, sink: Callable[[SampleRecord], None] | None) -> None:
        """Every sample from now on goes to ``sink`` as it arrives (those kept so far first)."""
        if sink is not None:
            for r in self.link.samples:
                sink(r)
        self.link.sample_sink = sink

    # ---- the Plant protocol --------------------------------------------------------------------
    def _check_link(self) -> None:
        if self._closed or not self._opened:
            raise serial.SerialException(f"{self.port}: the plant is {'closed' if self._closed else 'not open'}")
        self.link.check_link()

    def read(self) -> Sample:
        self._check_link()
        self.pump()
        s = self.link.last_sample
        assert s is not None  # the session always starts with a sample
        if self.clock.now() - self.t0 - s.host_time_s > self.late_after_s or s.seq == self._last_read_seq:
            self.stats.late += 1
        self._last_read_seq = s.seq
        return Sample(s.time_s, s.theta_rad)

    def write(self, duty_left: float, duty_right: float, fan: bool) -> None:
        self._check_link()
        if self.onboard is not None:
            self.link.send_paced(P.SETPOINT, P.setpoint_payload(self._ref_deg, fan))
            return
        levels = self.board.pwm_levels
        self.link.send_paced(P.SET, P.set_payload(duty_level(duty_left, levels), duty_level(duty_right, levels),
                                                  fan))

    def set_reference(self, theta_ref_deg: float) -> None:
        """On-board mode: the set-point the firmware's law follows (sent with the next write)."""
        self._ref_deg = float(theta_ref_deg)

    def set_load(self, pulse) -> None:
        """A load disturbance (:class:`~smajoint_mj.core.plant.LoadPulse`, in this plant's time) on the
        emulated board's simulated joint; a real board's hinge takes none from software (ValueError)."""
        set_load = getattr(self.clock, "set_load", None)
        if set_load is None:
            raise ValueError("a load disturbance is an input of the twin and of the emulated board; on a real "
                             "board hang the load on the joint (the run has no software input for it)")
        set_load(None if pulse is None else (lambda t_clock: pulse.torque_at(t_clock - self.t0)))

    def wait_until(self, t: float) -> None:
        self._check_link()
        self.clock.advance(self.t0 + t, self.transport)
        self._check_link()

    def status(self) -> dict[str, int]:
        """The firmware's own counters (STATUS_REQ)."""
        self._check_link()
        return P.parse_status(self.link.request(P.STATUS_REQ, b"", P.STATUS).payload)

    def telemetry(self) -> dict[str, float]:
        s = self.link.last_sample
        levels = self.board.pwm_levels
        out = {k: float(v) for k, v in vars(self.stats).items()}
        out["frames_corrupt"] = float(self.parser.stats.rejected)
        out["adc_counts"] = float(s.counts) if s else math.nan
        out["duty_left_applied"] = s.duty_left / levels if s else math.nan
        out["duty_right_applied"] = s.duty_right / levels if s else math.nan
        out["board_flags"] = float(s.flags) if s else math.nan
        out.update(self.clock.telemetry())
        return out

    def close(self) -> None:
        """Both duties to zero (BYE, twice if unanswered, bounded), then close the port. Idempotent."""
        if self._closed:
            return
        self._closed = True
        atexit.unregister(self.close)
        try:
            self.link.bye()
        finally:
            self.transport.close()
            sink_close = getattr(self.link.sample_sink, "close", None)
            if sink_close is not None:
                sink_close()

    def __enter__(self) -> Self:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    # ---- the link as the clocks see it (tx_bytes, rx_bytes, pump) --------------------------------
    def pump(self, min_rx_total: int | None = None) -> None:
        self.transport.pump(min_rx_total)

    @property
    def tx_bytes(self) -> int:
        return self.transport.tx_bytes

    @tx_bytes.setter
    def tx_bytes(self, value: int) -> None:
        self.transport.tx_bytes = value

    @property
    def rx_bytes(self) -> int:
        return self.transport.rx_bytes

    @rx_bytes.setter
    def rx_bytes(self, value: int) -> None:
        self.transport.rx_bytes = value

    def inject(self, data: bytes) -> None:
        """Put raw bytes on the line (fault injection in tests; they count as host bytes)."""
        self.transport.write(data)

    # ---- read-only views of the parts ----------------------------------------------------------
    port = property(lambda self: self.transport.port, lambda self, v: setattr(self.transport, "port", v))
    ser = property(lambda self: self.transport.ser)
    parser = property(lambda self: self.transport.parser)
    tx_tap = property(lambda self: self.transport.tx_tap, lambda self, v: setattr(self.transport, "tx_tap", v))
    rx_tap = property(lambda self: self.transport.rx_tap, lambda self, v: setattr(self.transport, "rx_tap", v))
    stats: LinkStats = property(lambda self: self.link.stats)
    samples = property(lambda self: self.link.samples, doc="the newest samples (every one goes to the sink)")
    last_sample: SampleRecord | None = property(lambda self: self.link.last_sample)
    hello = property(lambda self: self.link.hello)
    board: Board = property(lambda self: self.link.board, doc="the board's facts, as its HELLO_ACK reported")
    applied_safety = property(lambda self: self.link.applied_safety)
    safety = property(lambda self: self.link.safety)
    session = property(lambda self: self.link.session)
    last_session = property(lambda self: self.link.last_session)
    last_tx_s = property(lambda self: self.link.last_tx_s)
    t0 = property(lambda self: self.link.t0)
    pacer = property(lambda self: self.link.pacer)
    window_bytes = property(lambda self: self.link.pacer.window_bytes)
    baud = property(lambda self: self.transport.baud)
