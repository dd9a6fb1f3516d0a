"""The emulated board's sample-to-pin latency, measured from the firmware's own pin events.

Attach a :class:`SampleToPin` to a co-simulation (``clock.on_step = probe``) and run PC-side
control: every emulated millisecond it notes whether the firmware started sending after a quiet
spell (the 10 ms sample tick: the SAMPLE frame is the only thing the firmware sends in a run, and
its ADC read took the angle the co-simulation set at that millisecond's start) and when the left
duty on D9 changed. :meth:`SampleToPin.delays_ms` gives, per change, the milliseconds from the
sample to the instant the co-simulation's joint first feels the new duty: it drives each 1 ms
step with the duty on the pin at the step's end, so a change seen at boundary ``e`` acts from
``e - 1``. That is what ``control.actuation_delay_s`` models in the simulated loop.
"""
from __future__ import annotations

import numpy as np

from hardware.emulator import StepResult

QUIET_MS = 3  # a SAMPLE frame is 21 bytes, 1.8 ms at 115200 baud: a gap of 3 ms ends it


class SampleToPin:
    def __init__(self) -> None:
        self._quiet = 0
        self._tx = 0
        self._duty: int | None = None
        self._tick: int | None = None
        self.delays: list[int] = []

    def __call__(self, start_ms: int, r: StepResult) -> None:
        sent = r.tx_total != self._tx
        if sent and self._quiet >= QUIET_MS:
            self._tick = start_ms
        self._quiet, self._tx = (0 if sent else self._quiet + 1), r.tx_total
        for ev in r.events:
            if self._duty is not None and ev.pwm_left != self._duty and self._tick is not None:
                self.delays.append(ev.t_us // 1000 - 1 - self._tick)
            self._duty = ev.pwm_left

    def delays_ms(self) -> np.ndarray:
        return np.array(self.delays, dtype=float)
