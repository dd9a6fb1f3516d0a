"""The paper's PI controller with back-calculation anti-windup (Section 3.3, Eq. 16-19).

One :class:`PIController` per SMA side. The law, for one side with error ``e``::

    u   = kP e + I                        (Eq. 17)
    u_s = clip(u, 0, 1)                   (Eq. 18, the MOSFET duty)
    dI/dt = kI e + kC (u_s - u)           (Eq. 17, back-calculation, kC = kI / kP)

integrated with forward Euler over the ``dt`` the caller passes, so the same
object runs on simulated time and on wall-clock time.

Choices the paper's text leaves open (its minus signs were lost):

* Error unit: **degrees**. With kP = 0.125 a 10 deg step gives u = 1.25 (full duty),
  and a 2.4 deg error holds the ~0.3 duty a warm wire needs; in radians the same
  gain would give 2 % duty for a 10 deg error and the joint would not move.
* Time base of the integral: **seconds** (a continuous integral, not a sum per
  sample), so the gains do not change with the loop rate. The tracking preset's
  kI = 0.1 then adds 0.1 duty per degree-second; the step preset's kI = 0.0004 is
  almost pure P control, which is what Fig. 9's steady offsets look like.
* Error sign: ``e = theta_ref - theta`` for the left (flexion) side, whose
  contraction turns the joint towards +theta, and ``-e`` for the right side.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def back_calculation_gain(kp, ki, kc=math.nan) -> np.ndarray:
    """kC where it is given, else kI / kP (Section 3.3), and 0 at kP = 0; numpy over any shape."""
    kp, ki, kc = (np.asarray(g, float) for g in (kp, ki, kc))
    return np.where(np.isnan(kc), np.where(kp > 0, ki / np.where(kp > 0, kp, 1.0), 0.0), kc)


@dataclass
class PIController:
    """One side's PI loop. ``p_term`` and ``i_term`` hold the last update's parts."""

    kp: float
    ki: float
    kc: float | None = None  # back-calculation gain; None -> kI / kP (Section 3.3)
    u_min: float = 0.0
    u_max: float = 1.0
    integral: float = 0.0
    p_term: float = 0.0
    i_term: float = 0.0
    output: float = 0.0  # the saturated duty u_s
    unsaturated: float = 0.0  # u before saturation

    def __post_init__(self) -> None:
        if self.kc is None:
            kc = back_calculation_gain(self.kp, self.ki)
            self.kc = float(kc) if np.ndim(kc) == 0 else kc

    def update(self, error: float, dt: float, extra: float = 0.0) -> float:
        """Advance by ``dt`` seconds with error ``error`` (degrees); return the duty in [u_min, u_max].

        ``error`` may be an array (one entry per joint): the state then becomes arrays too.
        ``extra`` is added to u before the saturation (a bias or a derivative term a caller adds;
        the back-calculation sees it like the rest of u); 0 in the paper's law.
        """
        self.p_term = self.kp * error
        self.i_term = self.integral
        u = self.p_term + self.i_term + extra
        # ufuncs (not np.clip, which costs more than the rest of the update) for arrays of errors
        u_s = np.minimum(np.maximum(u, self.u_min), self.u_max) if isinstance(u, np.ndarray) else \
            min(max(u, self.u_min), self.u_max)
        # Back-calculation: while saturated, (u_s - u) pulls the integral back.
        self.integral = self.integral + dt * (self.ki * error + self.kc * (u_s - u))  # a new array: i_term keeps the old
        self.unsaturated, self.output = u, u_s
        return u_s

    def reset(self) -> None:
        self.integral = self.p_term = self.i_term = self.output = self.unsaturated = 0.0


@dataclass(frozen=True)
class PIGains:
    kp: float
    ki: float
    source: str


# Section 4.3 (step) and Section 4.4 (tracking); error in degrees, integral in seconds.
PI_PRESETS: dict[str, PIGains] = {
    "step": PIGains(kp=0.125, ki=0.0004, source="Section 4.3: kP1 = kP2 = 0.125, kI1 = kI2 = 0.0004"),
    "tracking": PIGains(kp=0.3, ki=0.1, source="Section 4.4: kP1 = kP2 = 0.3, kI1 = kI2 = 0.1"),
}


class AntagonisticPI:
    """The paper's controller: one PI per side, left on ``e``, right on ``-e`` (Fig. 6)."""

    def __init__(self, kp: float, ki: float, kc: float | None = None) -> None:
        self.left = PIController(kp, ki, kc)
        self.right = PIController(kp, ki, kc)

    @classmethod
    def preset(cls, name: str) -> AntagonisticPI:
        g = PI_PRESETS[name]
        return cls(g.kp, g.ki)

    def update(self, theta_ref_deg: float, theta_deg: float, dt: float) -> tuple[float, float]:
        """Return (duty_left, duty_right) for the reference and measured angle, in degrees."""
        error = theta_ref_deg - theta_deg
        return self.left.update(error, dt), self.right.update(-error, dt)

    def terms(self) -> dict[str, float]:
        """The P and I terms of both sides, for logging."""
        return {
            "p_left": self.left.p_term,
            "i_left": self.left.i_term,
            "p_right": self.right.p_term,
            "i_right": self.right.i_term,
        }

    def reset(self) -> None:
        self.left.reset()
        self.right.reset()


class DifferentialPI:
    """One PI on the error whose signed output drives one wire at a time (not in the paper).

    The law, with ``e = theta_ref - theta`` in degrees::

        u   = kP e + I + kFF d(theta_ref)/dt
        u_s = clip(u, -1, 1)
        dI/dt = kI e + kC (u_s - u)            (back-calculation, kC = kI / kP)
        duty_left = max(u_s, 0),  duty_right = max(-u_s, 0)

    Why: the paper's two PIs (:class:`AntagonisticPI`) integrate ``e`` and ``-e`` separately, so
    in their linear range ``I_left + I_right`` is whatever the history left it: both wires are
    heated at once by an amount no loop controls. That co-contraction raises the stress, the
    stress raises the transformation temperatures (Eq. 5-8: A_s + sigma / C_A), and the loop
    answers with more heat. On a plant that keeps more heat than the design (convection x0.5)
    or under one ADC count of noise, the tuned per-side PI ratchets to 380 C and 1 GPa
    (``smajoint compare-controllers``); one integrator with one sign cannot co-contract, only the
    residual heat of the wire that is letting go remains.
    """

    fan = None

    def __init__(self, kp: float, ki: float, kc: float | None = None, kff: float = 0.0) -> None:
        self.kp, self.ki, self.kff = kp, ki, kff
        if kc is None:
            kc = back_calculation_gain(kp, ki)
            kc = float(kc) if np.ndim(kc) == 0 else kc
        self.kc = kc
        self.reset()

    def update(self, theta_ref_deg: float, theta_deg: float, dt: float) -> tuple[float, float]:
        error = np.asarray(theta_ref_deg, float) - np.asarray(theta_deg, float)
        rate = 0.0 if self.prev_ref is None else (theta_ref_deg - self.prev_ref) / dt
        self.prev_ref = theta_ref_deg
        self.p_term, self.i_term, self.ff_term = self.kp * error, self.integral, self.kff * rate
        u = self.p_term + self.i_term + self.ff_term
        u_s = np.clip(u, -1.0, 1.0)
        self.integral = self.integral + dt * (self.ki * error + self.kc * (u_s - u))
        self.output = u_s
        left, right = np.maximum(u_s, 0.0), np.maximum(-u_s, 0.0)
        if np.ndim(left) == 0:
            return float(left), float(right)
        return left, right

    def terms(self) -> dict[str, float]:
        return {"p": self.p_term, "i": self.i_term, "ff": self.ff_term, "u": self.output}

    def reset(self) -> None:
        self.integral = self.p_term = self.i_term = self.ff_term = self.output = 0.0
        self.prev_ref = None
