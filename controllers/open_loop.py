"""Open-loop drive: one side at full duty for a while, then off (Section 4.2, Fig. 8)."""
from __future__ import annotations

from dataclasses import dataclass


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
