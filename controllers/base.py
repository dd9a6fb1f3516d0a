"""The one interface every controller implements (the simulated loop, the batched runner and ``hil``
all call it the same way; a controller never sees a plant, only what a board measures).

Once per control period the loop calls ``update(theta_ref_deg, theta_deg, dt)`` with the reference
and the *measured* (quantised) angle in degrees and the period in seconds, and writes the two
duties it returns (0..1, left = flexion). Time is the sum of the ``dt`` a controller has been
given since ``reset()`` (it counts its own: the same object then runs on simulated and wall-clock
time). After ``update`` the loop reads ``fan`` (True / False; None: the experiment's fan) and logs
``terms()``, the controller's internal signals, as CSV columns. ``reset()`` returns it to its
cold-start state.

The batched runner passes arrays of angles (one per variant) and expects arrays back; a controller
whose gains are arrays (one per variant) evaluates many candidates at once (``smajoint tune``).
"""
from __future__ import annotations

from typing import Protocol, runtime_checkable


@runtime_checkable
class Controller(Protocol):
    fan: bool | None

    def update(self, theta_ref_deg: float, theta_deg: float, dt: float) -> tuple[float, float]: ...

    def terms(self) -> dict[str, float]: ...

    def reset(self) -> None: ...
