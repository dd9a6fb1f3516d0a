"""The serial transport: the port, its reads and writes, and what happens when it is lost.

It knows bytes and frames, not the protocol's meaning: everything it decodes goes to
``on_frame``. It is the "link" the clocks pump (hardware/clocks.py): ``tx_bytes`` and
``rx_bytes`` are totals so far, ``pump(min_rx_total)`` reads what arrived. Every read is
bounded: the port's own timeout (50 ms) and at most ~1 s waiting for bytes the emulator
said it wrote. A failing port is not raised at the caller: it is remembered in ``lost``
(and logged once) for the session to reconnect or give up.

Time the host did not run (a stopped or starved process) is not a fault of the port: a write
counts the bytes that went out, and a deadline that has passed gets one more look (a poll with
no wait) before it counts. pyserial 3.5's ``write`` raises ``SerialTimeoutException`` after every
byte was written when its timeout ran out meanwhile, so a port with a file descriptor is written
here with ``os.write`` and ``select``.
"""
from __future__ import annotations

import os
import select
import time
from collections.abc import Callable

import serial

from hardware import protocol as P

READ_TIMEOUT_S = 0.05
WRITE_TIMEOUT_S = 1.0
SYNC_WAIT_READS = 20  # ~1 s of READ_TIMEOUT_S reads for bytes the emulator reported written


def one_line(err: BaseException | None) -> str:
    text = str(err) if err is not None else ""
    return text.splitlines()[0] if text else type(err).__name__


class SerialTransport:
    def __init__(self, port: str, baud: int, on_frame: Callable[[P.Frame], None],
                 now: Callable[[], float], log: Callable[[str], None]) -> None:
        self.port = port
        self.baud = baud
        self.on_frame = on_frame
        self.now = now
        self.log = log
        self.parser = P.FrameParser()
        self.ser: serial.SerialBase | None = None
        self.tx_bytes = 0
        self.rx_bytes = 0
        self.tx_tap: bytearray | None = None  # set to a bytearray to record every byte sent
        self.rx_tap: bytearray | None = None  # ... and every byte received
        self.lost: BaseException | None = None
        self.last_rx_s = 0.0
        self.rx_sync_timeouts = 0

    @property
    def usable(self) -> bool:
        return self.ser is not None and self.lost is None

    def open(self) -> None:
        try:
            self.ser = serial.serial_for_url(self.port, baudrate=self.baud, timeout=READ_TIMEOUT_S,
                                             write_timeout=WRITE_TIMEOUT_S)
        except (serial.SerialException, ValueError) as err:
            raise serial.SerialException(f"cannot open {self.port}: {one_line(err)}") from None
        self.parser.resync()  # a block cut by the close is not completed by new bytes
        self.lost = None

    def close(self) -> None:
        if self.ser is not None:
            try:
                self.ser.close()
            except (OSError, serial.SerialException):
                pass
        self.ser = None

    def raise_if_lost(self) -> None:
        if self.lost is not None:
            raise serial.SerialException(f"{self.port}: {one_line(self.lost)}")

    def mark_lost(self, err: BaseException) -> None:
        if self.lost is None:
            self.lost = err
            self.log(f"serial link lost: {one_line(err)}")

    def pump(self, min_rx_total: int | None = None) -> None:
        """Read and parse what arrived; with min_rx_total, wait (bounded) until that many bytes came."""
        if not self.usable:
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
                    self.last_rx_s = self.now()
                    for frame in self.parser.feed(data):
                        self.on_frame(frame)
                if min_rx_total is None or self.rx_bytes >= min_rx_total:
                    if not data or min_rx_total is not None:
                        break
                elif waited > SYNC_WAIT_READS:  # the bytes the emulator wrote never came
                    self.rx_sync_timeouts += 1
                    self.rx_bytes = min_rx_total
                    break
        except (serial.SerialException, OSError) as err:
            self.mark_lost(err)

    def write(self, data: bytes) -> None:
        if not self.usable:
            return
        try:
            fd = getattr(self.ser, "fd", None)
            if isinstance(fd, int) and not os.get_blocking(fd):  # pyserial's posix port: O_NONBLOCK
                self._write_fd(fd, data)
            else:  # a pyserial URL handler (no descriptor), a blocking descriptor: its own write
                self.ser.write(data)
                self._wrote(data)
        except (serial.SerialException, OSError) as err:
            self.mark_lost(err)

    def _wrote(self, data) -> None:
        self.tx_bytes += len(data)
        if self.tx_tap is not None:
            self.tx_tap += data

    def _write_fd(self, fd: int, data: bytes) -> None:
        """Every byte of ``data``, or SerialTimeoutException once no byte could go out for
        WRITE_TIMEOUT_S; the bytes that did go out are counted either way."""
        view = memoryview(data)
        deadline = time.monotonic() + WRITE_TIMEOUT_S
        while view:
            try:
                n = os.write(fd, view)
            except BlockingIOError:
                n = 0
            if n:
                self._wrote(view[:n])
                view = view[n:]
                deadline = time.monotonic() + WRITE_TIMEOUT_S  # a reader that takes bytes is alive
                continue
            # nothing went out: wait until the port takes bytes; a deadline that passed while the host
            # was not running is polled once more (timeout 0) before it counts
            left = max(0.0, deadline - time.monotonic())
            if not select.select([], [fd], [], left)[1] and time.monotonic() >= deadline:
                raise serial.SerialTimeoutException(
                    f"Write timeout ({len(data) - len(view)} of {len(data)} bytes went out)")
