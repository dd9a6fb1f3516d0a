"""What moves time for a :class:`~hardware.serial_plant.SerialPlant`.

The serial plant never sleeps by itself: whenever it has to let time pass (the
control loop's ``wait_until``, waiting for a reply, the handshake) it calls
``clock.advance(until_s, link)``, and the clock keeps the link pumped meanwhile.

* :class:`WallClock` (a real board): time is ``time.monotonic()``; it sleeps in
  1 ms slices and reads the port between them.
* :class:`hardware.cosim.CoSimClock` (``--emulate``): time is the emulator's; it
  steps the emulated chip and the simulated joint in lockstep, 1 ms at a time.

A link is the plant's port side: ``tx_bytes``/``rx_bytes`` (totals so far) and
``pump(min_rx_total=None)`` (read and parse whatever arrived; with ``min_rx_total``
wait until that many bytes have been received in total).
"""
from __future__ import annotations

import time
from typing import Protocol


class Link(Protocol):
    tx_bytes: int
    rx_bytes: int

    def pump(self, min_rx_total: int | None = None) -> None: ...


class Clock(Protocol):
    def now(self) -> float: ...

    def advance(self, until_s: float, link: Link) -> None: ...

    def port_opened(self, link: Link) -> None: ...

    def telemetry(self) -> dict[str, float]: ...


class WallClock:
    """Real time, for a real board (or the harness in --realtime mode)."""

    slice_s = 0.001

    def now(self) -> float:
        return time.monotonic()

    def advance(self, until_s: float, link: Link) -> None:
        while True:
            link.pump()
            remaining = until_s - time.monotonic()
            if remaining <= 0:
                return
            time.sleep(min(remaining, self.slice_s))

    def port_opened(self, link: Link) -> None:
        pass  # the real UNO resets itself on DTR; the handshake retries through its boot

    def telemetry(self) -> dict[str, float]:
        return {}
