"""Helpers for the hardware tests: a raw lockstep link to the emulated board.

:class:`RawLink` talks to the emulator's pty with pyserial directly (no SerialPlant), for
tests that need to send exactly the bytes they want: wrong versions, garbage, bursts.
"""
from __future__ import annotations

import serial

from hardware import protocol as P
from hardware.emulator import Emulator


class RawLink:
    def __init__(self, emu: Emulator, millivolts: float = 2500.0) -> None:
        self.emu = emu
        self.ser = serial.Serial(emu.pty, 115200, timeout=0.2)
        self.parser = P.FrameParser()
        self.frames: list[P.Frame] = []
        self.events = []
        self.tx = self.rx = 0
        self.millivolts = millivolts
        self.seq = 0
        r = emu.step(0)
        self.tx, self.rx = r.rx_total, r.tx_total

    def send(self, data: bytes) -> None:
        self.ser.write(data)
        self.tx += len(data)

    def frame(self, type_, session, payload=b"", seq=None) -> int:
        if seq is None:
            self.seq += 1
            seq = self.seq
        self.send(P.encode(type_, session, seq, payload))
        return seq

    def step(self, ms: int = 1):
        out = None
        for _ in range(ms):
            self.emu.set_adc_mv(0, self.millivolts)
            r = self.emu.step(1, host_tx_total=self.tx)
            self.events.extend(r.events)
            while self.rx < r.tx_total:
                data = self.ser.read(r.tx_total - self.rx)
                assert data, "the harness reported bytes that never arrived"
                self.rx += len(data)
                self.frames.extend(self.parser.feed(data))
            out = r
        return out

    def take(self, type_=None) -> list[P.Frame]:
        got = [f for f in self.frames if type_ is None or f.type == type_]
        self.frames = [f for f in self.frames if not (type_ is None or f.type == type_)]
        return got

    def close(self) -> None:
        self.ser.close()
requires_avr = __import__("pytest").mark.avr  # the one firmware marker (tests/conftest.py)
