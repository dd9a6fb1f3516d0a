"""Open-loop drives: one side at full duty for a while, then off (Section 4.2, Fig. 8); a log played back."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class OpenLoopPulse:
    """Duty ``duty`` on ``side`` for the first ``on_time_s``, zero afterwards; the other side stays off.

    Like the PI controller it only sees ``dt``: it counts its own elapsed time.
    """

    on_time_s: float = 2.0  # Section 4.2: 2 s of heating
    side: str = "left"
    duty: float = 1.0  # Section 4.2: the full 4.5 V
    elapsed: float = 0.0

    def update(self, theta_ref_deg: float, theta_deg: float, dt: float) -> tuple[float, float]:
        on = self.duty if self.elapsed < self.on_time_s - 1e-9 else 0.0
        self.elapsed += dt
        return (on, 0.0) if self.side == "left" else (0.0, on)

    def terms(self) -> dict[str, float]:
        return {}

    def reset(self) -> None:
        self.elapsed = 0.0


class RecordedDuties:
    """A log's duties played back tick by tick, open loop: tick k answers row k's two duties and fan.

    What an identification replays through a plant (``studies/identify/replay.py``); one value for
    every variant of a batched plant. It ignores the angle; past the last row it holds zero duty.
    """

    def __init__(self, duty_left, duty_right, fan) -> None:
        self._rows = list(zip(*(np.asarray(c, float).tolist() for c in (duty_left, duty_right, fan))))
        self._k = 0
        self.fan = True

    def update(self, theta_ref_deg, theta_deg, dt: float) -> tuple[float, float]:
        left, right, fan = self._rows[self._k] if self._k < len(self._rows) else (0.0, 0.0, 1.0)
        self._k += 1
        self.fan = fan > 0.5
        return left, right

    def terms(self) -> dict[str, float]:
        return {}

    def reset(self) -> None:
        self._k = 0
        self.fan = True
