"""The identification experiment's duty program (``smajoint excite``): open loop, seeded.

Why these signals. The angle is the only thing a board measures, and each parameter the
twin is fitted for shows in a different part of the response:

* **single-side heat pulses of several lengths and powers** (full duty 0.25-0.7 s, 0.6
  duty 1-1.6 s): the delay before the joint moves gives the heating rate against the
  transformation temperatures (drive efficiency, a shift of A_s..M_f); the settled angle
  of a long pulse gives the recoverable strain eps_L; two powers separate the Joule term
  (proportional to power) from the convection term (proportional to temperature);
* **cooling with the fan on and off**: the return's time constant is m c_p / (h S), so
  fast (forced) and slow (natural) cooling give h0 of both convection laws;
* **antagonistic holds** (both sides heated, unequally): the angle of a co-contraction is
  set by the two wires' stiffnesses and stresses, not by one wire's temperature alone;
* **a pseudo-random duty sequence** (levels 0/0.5/0.8, switching every 0.2-0.5 s, one side at
  a time): broadband excitation with partial transformations and reversals (minor loops).

Safety: no full-duty pulse is longer than ``MAX_FULL_PULSE_S`` = 0.7 s and each is followed by
at least as long below full power, so the firmware's default full-power budget (1 s per side,
leaking back while below 95 % duty) never trips; every pulse is followed by cooling. The
program is the same for every plant: the simulation, the emulated board and a real board.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

MAX_FULL_PULSE_S = 0.6  # below the firmware's default 1 s full-power budget
COOL_S = 5.0  # after each pulse, fan on: about one cooling time constant m c_p / (h S) = 5.3 s (Table 2)
SLOW_COOL_S = 5.0  # fan off after a pulse: natural convection
CYCLE_NOTE = "pulses (full and 0.6 duty, both sides), antagonistic holds, fan-off cooling, PRBS"


def _cycle(rng: np.random.Generator) -> list[tuple[float, float, float, bool]]:
    """One cycle of (length_s, duty_left, duty_right, fan) segments, ~60 s, in a seeded order."""
    blocks = []
    for side in (0, 1):
        for length, duty in ((0.3, 1.0), (MAX_FULL_PULSE_S, 1.0), (1.3, 0.6)):
            length = min(length * rng.uniform(0.85, 1.0), MAX_FULL_PULSE_S) if duty >= 0.95 else \
                length * rng.uniform(0.85, 1.15)
            blocks.append([(length, duty if side == 0 else 0.0, duty if side == 1 else 0.0, True),
                           (COOL_S * rng.uniform(0.9, 1.1), 0.0, 0.0, True)])
    # antagonistic holds: both sides heated, the balance moved one way, then the other
    a, b = rng.uniform(0.5, 0.55), rng.uniform(0.3, 0.4)
    blocks.append([(2.0, a, b, True), (2.0, b, a, True), (COOL_S, 0.0, 0.0, True)])
    # slow cooling: a full pulse on each side, then the fan off
    for side in (0, 1):
        blocks.append([(0.45, 1.0 if side == 0 else 0.0, 1.0 if side == 1 else 0.0, True),
                       (SLOW_COOL_S, 0.0, 0.0, False)])
    # a PRBS in duty, one side at a time
    prbs, t = [], 0.0
    while t < 5.0:
        length = float(rng.uniform(0.2, 0.5))
        level = float(rng.choice((0.0, 0.5, 0.8)))
        side = int(rng.integers(2))
        prbs.append((length, level if side == 0 else 0.0, level if side == 1 else 0.0, True))
        t += length
    blocks.append(prbs + [(COOL_S, 0.0, 0.0, True)])
    order = rng.permutation(len(blocks))
    return [s for i in order for s in blocks[i]]


@dataclass
class ExcitationProgram:
    """Plays the seeded segment program; counts its own time from ``dt`` like the other controllers.

    ``fan`` is set on every update (the loop reads it); ``terms()`` logs the segment index.
    """

    seed: int = 0
    elapsed: float = 0.0
    fan: bool | None = True
    _ends: list[float] = field(default_factory=list)
    _segments: list[tuple[float, float, float, bool]] = field(default_factory=list)
    _index: int = 0

    def __post_init__(self) -> None:
        self._rng = np.random.default_rng(self.seed)

    def _extend(self) -> None:
        t = self._ends[-1] if self._ends else 0.0
        for seg in _cycle(self._rng):
            t += seg[0]
            self._ends.append(t)
            self._segments.append(seg)

    def segment_at(self, t: float) -> tuple[int, tuple[float, float, float, bool]]:
        while not self._ends or t >= self._ends[-1] - 1e-9:
            self._extend()
        i = self._index if self._index < len(self._ends) and (self._index == 0 or t >= self._ends[self._index - 1] - 1e-9) else 0
        while t >= self._ends[i] - 1e-9:
            i += 1
        self._index = i
        return i, self._segments[i]

    def update(self, theta_ref_deg: float, theta_deg: float, dt: float) -> tuple[float, float]:
        _, (_, left, right, fan) = self.segment_at(self.elapsed)
        self.elapsed += dt
        self.fan = fan
        return left, right

    def terms(self) -> dict[str, float]:
        return {"segment": float(self._index)}

    def reset(self) -> None:
        self.elapsed, self._index, self.fan = 0.0, 0, True
        self._ends.clear()
        self._segments.clear()
        self._rng = np.random.default_rng(self.seed)


class JointPrograms:
    """The excitation program on ``n`` joints at once (a mechanism's, ``smajoint excite --mechanism``):
    joint ``j`` plays the program of seed ``seed + j`` on its flexor (``left``) and extensor
    (``right``) channel, so every channel gets its own pulses, holds and PRBS. One fan serves them
    all: it follows joint 0's program (its fan-off cooling is every joint's). ``scale`` (optional,
    (n, 2): joint by joint, left and right) multiplies each channel's duties (clipped to 1): a
    mechanism's channels heat their wires at the rate the program heats the paper joint's."""

    def __init__(self, n: int, seed: int = 0, scale=None) -> None:
        self.programs = [ExcitationProgram(seed + j) for j in range(n)]
        self.fan: bool | None = True
        self.scale = None if scale is None else np.asarray(scale, float).reshape(n, 2)

    def update(self, theta_ref_deg, theta_deg, dt: float):
        duties = [p.update(0.0, 0.0, dt) for p in self.programs]
        self.fan = self.programs[0].fan
        if self.scale is not None:
            duties = [(min(left * k[0], 1.0), min(right * k[1], 1.0)) for (left, right), k in zip(duties, self.scale)]
        if len(duties) == 1:
            return duties[0]
        return np.array([d[0] for d in duties]), np.array([d[1] for d in duties])

    def terms(self) -> dict[str, float]:
        return self.programs[0].terms()

    def reset(self) -> None:
        for p in self.programs:
            p.reset()
        self.fan = True
