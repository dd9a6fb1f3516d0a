"""Duty -> electrical power in the wires: the one law the wire model, the controllers' heat law,
the environment's reward and the energy metric all use.

Eq. 9's Joule term is V^2 / R per wire, with R = R_0 l (Section 3.1.3) and Eq. 19's
V = V_IN duty. A bundle (one side) has n wires: in series they share V_IN (V / n each), in
parallel each sees all of it. ``drive.power_model = "pwm"`` replaces Eq. 19's (duty V_IN)^2 by
what a switched MOSFET delivers on average, duty V_IN^2. ``drive.efficiency`` is the fraction
of that power that heats the wires (1 = Eq. 19 as stated). A duty outside [0, 1] counts as its
limit (Eq. 18's saturation).

The compiled wire kernel (:mod:`smajoint_mj.core.sma`) keeps the same arithmetic inline: its
constants hold :func:`wire_power` at duty 1, and :func:`duty_fraction` is its shape.
"""
from __future__ import annotations

import numpy as np

from smajoint_mj.core.params import JointParams, SiParams


def duty_fraction(duty, pwm_power):
    """The fraction of the full (duty 1) power a duty delivers: duty (PWM) or duty^2 (Eq. 19)."""
    d = np.clip(np.asarray(duty, float), 0.0, 1.0)
    return np.where(pwm_power, d, d * d)


def wire_power(duty, params: JointParams | SiParams) -> np.ndarray:
    """Electrical power heating ONE bundle (all n wires of a side) at ``duty``, W (Eq. 9, 19).

    P = n eta (V_IN / k)^2 / R_0 l * f(duty), k = n in series and 1 in parallel, f from
    :func:`duty_fraction`. ``duty`` may be an array (one power per entry).
    """
    s = params.si() if isinstance(params, JointParams) else params
    v = s.supply_voltage / (s.n_wires if s.series else 1)  # series wires share the supply
    per_wire = v * v / (s.resistance / s.drive_efficiency)  # the drive's losses act as a larger resistance
    return s.n_wires * per_wire * duty_fraction(duty, s.pwm_power)
