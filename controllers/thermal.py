"""The heat law of the wires (Eq. 9, 19) as a controller's model: forward and inverted.

A controller can run this on the duties it sends (it knows them exactly: it quantises them
like the board does) to estimate each wire's temperature, and invert it to find the duty
that brings a wire to a wanted temperature by the next tick. Everything is numpy over any
shape, so one object serves one joint or a batch of variants.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from smajoint_mj.core.params import ZERO_C_K, JointParams, SiParams
from smajoint_mj.core.power import duty_fraction, wire_power
from smajoint_mj.core.sma import WireConstants, WireState, wire_step


@dataclass(frozen=True)
class HeatLaw:
    """One wire's lumped heat balance m c_p dT/dt = P(duty) - h(T) S (T - T_amb), h = h0 + h2 T^2."""

    heat_capacity: float  # m c_p, J/K
    surface: float  # S, m^2
    h0: float  # W/(m^2 K), fan on (Table 2)
    h2: float  # W/(m^2 K^3), T in deg C (Eq. 9)
    t_ambient: float  # K
    full_power: float  # W in one wire at duty 1: power.wire_power(1, params) / n (efficiency included)
    pwm_power: bool  # P = duty P_full (pwm) or duty^2 P_full (Eq. 19, average voltage): power.duty_fraction
    levels: int  # PWM levels the board applies (8 bit: 255)

    @classmethod
    def from_params(cls, params: JointParams, fan: bool = True) -> HeatLaw:
        """The design model's heat law with the fan on (Table 2's h) or off (``thermal.h0_natural``)."""
        s = params.si()
        h0, h2 = (s.h0_forced, s.h2_forced) if fan else (s.h0_natural, s.h2_natural)
        return cls(s.mass * s.cp, s.surface, h0, h2, s.T_ambient,
                   float(wire_power(1.0, s)) / s.n_wires, s.pwm_power, params.drive.pwm_levels)

    def conductance(self, temp_k):
        t_c = temp_k - ZERO_C_K
        return (self.h0 + self.h2 * t_c * t_c) * self.surface  # W/K

    def power(self, duty):
        return self.full_power * duty_fraction(duty, self.pwm_power)

    def duty_for_power(self, power):
        """The inverse of :meth:`power` (of :func:`~smajoint_mj.core.power.duty_fraction`)."""
        x = np.clip(power / self.full_power, 0.0, 1.0)
        return x if self.pwm_power else np.sqrt(x)

    def quantize(self, duty):
        return np.round(np.clip(duty, 0.0, 1.0) * self.levels) / self.levels

    def step(self, temp_k, duty, dt: float):
        """The temperature after ``dt`` at ``duty``, h frozen at the start (exact for constant h)."""
        hs = self.conductance(temp_k)
        decay = np.exp(-dt * hs / self.heat_capacity)
        t_inf = self.t_ambient + self.power(duty) / hs
        return t_inf + (temp_k - t_inf) * decay

    def duty_to_reach(self, temp_k, target_k, dt: float):
        """The duty (clipped to [0, 1]) that takes a wire from ``temp_k`` to ``target_k`` in ``dt``
        on the design model's heat law."""
        hs = self.conductance(temp_k)
        decay = np.exp(-dt * hs / self.heat_capacity)
        t_inf = (target_k - temp_k * decay) / (1.0 - decay)
        return self.duty_for_power(hs * (t_inf - self.t_ambient))


def strain_per_rad(si: SiParams) -> float:
    """Eq. 10-12: a wire's strain changes by (r1 - r2)/2 theta / l (Eq. 11's transmission)."""
    return 0.5 * (si.r1 - si.r2) / si.length


class WireObserver:
    """Each wire's state estimated from what a board knows: a copy of the wire model
    (:mod:`smajoint_mj.core.sma`) fed with the duties sent (the board applies exactly these 8-bit
    duties), the fan, and the strains the measured angle implies (Eq. 10-12).

    ``sis`` is the design model, one :class:`~smajoint_mj.core.params.SiParams` per joint (a batch of
    variants: one each). The wire model has no latent heat (Section 3.1), so the temperature
    estimate follows from the duties and the fan alone; the angle sets the estimated stress and
    phase fraction. Arrays are (joints, 2 wires), left first.
    """

    def __init__(self, sis: list[SiParams]) -> None:
        self.n = len(sis)
        self.constants = WireConstants.from_si([si for si in sis for _ in range(2)])
        self.state = WireState.initial(self.constants, np.array([si.prestress for si in sis for _ in range(2)]),
                                       np.array([si.initial_strain for si in sis for _ in range(2)]))
        self.strain0 = np.array([si.initial_strain for si in sis])
        self.strain_per_rad = np.array([strain_per_rad(si) for si in sis])
        self.fan = np.ones(2 * self.n)
        self._strain, self._duty = np.empty(2 * self.n), np.empty(2 * self.n)  # one tick's inputs

    @property
    def temp(self) -> np.ndarray:
        """Estimated wire temperatures, K, (joints, 2)."""
        return self.state.temp.reshape(self.n, 2)

    @property
    def sigma(self) -> np.ndarray:
        """Estimated wire stresses (the virtual stress s), Pa, (joints, 2)."""
        return self.state.sigma.reshape(self.n, 2)

    def step(self, theta_deg, duty_left, duty_right, dt: float, fan=None) -> None:
        """Advance one control period at the duties sent (as the board applies them) and the
        strains ``theta_deg`` (measured) implies; ``fan`` (None: on) as commanded."""
        theta = np.radians(theta_deg)  # a float for all or one per joint (assignments broadcast)
        strain, duty = self._strain, self._duty
        strain[0::2] = self.strain0 - self.strain_per_rad * theta
        strain[1::2] = self.strain0 + self.strain_per_rad * theta
        duty[0::2], duty[1::2] = duty_left, duty_right
        if fan is not None:
            self.fan[0::2] = self.fan[1::2] = fan
        wire_step(self.state, self.constants, dt, strain, duty, self.fan)
