"""The model-based controllers' parts on hand-computed cases (issue 14: their mutants).

The heat law (Eq. 9, 19) forward and inverted, written out again here from Table 2; the static
inverse (Eq. 4, 8, 10-12); the safe bias's fixed point checked with the worst plant's own heat
law; the window bound's rate; batched controllers equal to scalar ones; what ``terms()`` holds;
``reset()`` back to the cold start; the constructors' defaults equal to the registry's.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.thermal import HeatLaw
from smajoint_mj.params import ZERO_C_K, JointParams

P = JointParams()
DT = 0.01
R_WIRE = 12.2 * 0.08  # Table 2: R_0 l, one 80 mm wire (ohm)
SURFACE = math.pi * 0.31e-3 * 0.08  # S = pi d l (Section 3.1.3)
HEAT_CAPACITY = math.pi * 0.31e-3**2 / 4 * 0.08 * 6450 * 837  # m c_p (Table 2), J/K


def _h_by_hand(temp_c: float, h0: float = 80.0, h2: float = 0.001) -> float:
    """Eq. 9 with Table 2's forced convection: h = h0 + h2 T^2, T in deg C, times S: W/K."""
    return (h0 + h2 * temp_c**2) * SURFACE


# --- the heat law (controllers/thermal.py) ---------------------------------------------------------

def test_heat_law_from_params_reads_wiring_power_model_levels_and_forced_convection():
    law = HeatLaw.from_params(P)
    assert law.surface == pytest.approx(SURFACE, rel=1e-12)
    assert law.heat_capacity == pytest.approx(HEAT_CAPACITY, rel=1e-12)
    assert (law.h0, law.h2) == (80.0, 0.001)  # the fan on (Table 2's h_0, h_2), not natural convection
    assert law.t_ambient == pytest.approx(20.0 + ZERO_C_K)
    assert law.full_power == pytest.approx((4.5 / 2) ** 2 / R_WIRE, rel=1e-12)  # two in series share 4.5 V
    assert law.pwm_power is False and law.levels == 255  # Eq. 19 (average voltage), 8-bit PWM
    other = P.with_overrides({"wire.wiring": "parallel", "drive.power_model": "pwm", "drive.pwm_levels": 100,
                              "thermal.h0_forced_w_m2_c": 120.0, "thermal.h0_natural_w_m2_c": 10.0,
                              "thermal.ambient_c": 35.0})
    par = HeatLaw.from_params(other)
    assert par.full_power == pytest.approx(4.5**2 / R_WIRE, rel=1e-12)  # in parallel each wire gets all of it
    assert par.pwm_power is True and par.levels == 100 and par.h0 == 120.0
    assert par.t_ambient == pytest.approx(35.0 + ZERO_C_K)
    three = HeatLaw.from_params(P.with_overrides({"wire.wires_per_side": 3}))
    assert three.full_power == pytest.approx((4.5 / 3) ** 2 / R_WIRE, rel=1e-12)


def test_conductance_is_eq_9_in_celsius_times_the_surface():
    law = HeatLaw.from_params(P)
    for temp_c in (20.0, 90.0, -10.0):
        assert law.conductance(temp_c + ZERO_C_K) == pytest.approx(_h_by_hand(temp_c), rel=1e-12)
    temps = np.array([30.0, 60.0]) + ZERO_C_K
    assert law.conductance(temps) == pytest.approx([_h_by_hand(30.0), _h_by_hand(60.0)], rel=1e-12)


@pytest.mark.parametrize("pwm", [False, True])
def test_power_is_eq_19_or_the_switched_average_and_the_duty_is_clipped(pwm):
    law = HeatLaw.from_params(P.with_overrides({"drive.power_model": "pwm" if pwm else "average_voltage"}))
    full = (4.5 / 2) ** 2 / R_WIRE
    for duty in (0.0, 0.3, 0.5, 1.0):
        expected = full * (duty if pwm else duty * duty)  # Eq. 19: (duty V)^2 / R; pwm: duty V^2 / R
        assert law.power(duty) == pytest.approx(expected, rel=1e-12, abs=1e-15)
        assert law.duty_for_power(expected) == pytest.approx(duty, rel=1e-12, abs=1e-15)  # the inverse
    assert law.power(1.7) == pytest.approx(full) and law.power(-0.4) == 0.0  # a duty outside [0, 1]
    assert law.duty_for_power(3 * full) == 1.0 and law.duty_for_power(-1.0) == 0.0
    assert law.power(np.array([0.25, 2.0])) == pytest.approx([full * (0.25 if pwm else 0.0625), full])


def test_quantize_rounds_to_the_boards_levels_within_zero_and_one():
    law = HeatLaw.from_params(P)
    assert law.quantize(0.301) == 77 / 255  # 76.76 counts -> 77
    assert law.quantize(0.299) == 76 / 255  # 76.25 -> 76: rounded, not floored or ceiled
    assert law.quantize(1.3) == 1.0 and law.quantize(-0.2) == 0.0
    assert law.quantize(np.array([0.5, 0.2])) == pytest.approx([128 / 255, 51 / 255])
    coarse = HeatLaw.from_params(P.with_overrides({"drive.pwm_levels": 10}))
    assert coarse.quantize(0.26) == pytest.approx(0.3) and coarse.quantize(0.24) == pytest.approx(0.2)


def test_step_is_the_exact_first_order_solution_with_h_frozen_at_the_start():
    law = HeatLaw.from_params(P)
    t0_c, duty, dt = 70.0, 0.4, 0.5
    hs = _h_by_hand(t0_c)
    power = 0.16 * (4.5 / 2) ** 2 / R_WIRE  # Eq. 19 at duty 0.4
    t_inf = 20.0 + power / hs
    expected = t_inf + (t0_c - t_inf) * math.exp(-dt * hs / HEAT_CAPACITY)  # tau = m c_p / (h S) ~ 4.8 s
    assert law.step(t0_c + ZERO_C_K, duty, dt) - ZERO_C_K == pytest.approx(expected, abs=1e-9)
    assert t0_c + 5.0 < expected < t_inf  # it heats towards t_inf = 145 C (77.3 C after 0.5 s): not a fixed point
    # unheated, it decays towards the ambient with the time constant m c_p / (h S)
    cooled = law.step(90.0 + ZERO_C_K, 0.0, dt) - ZERO_C_K
    assert cooled == pytest.approx(20.0 + 70.0 * math.exp(-dt * _h_by_hand(90.0) / HEAT_CAPACITY), abs=1e-9)


def test_duty_to_reach_holds_and_inverts_the_step():
    law = HeatLaw.from_params(P)
    full = (4.5 / 2) ** 2 / R_WIRE
    t90 = 90.0 + ZERO_C_K
    # holding a temperature: P = h S (T - T0), duty = sqrt(P / P_full) (Eq. 19)
    assert law.duty_to_reach(t90, t90, DT) == pytest.approx(math.sqrt(_h_by_hand(90.0) * 70.0 / full), rel=1e-9)
    # a 1 K rise in 10 ms: the duty the forward law takes there, on a second law of more convection too
    more = HeatLaw(law.heat_capacity, law.surface, 1.5 * law.h0, 1.5 * law.h2, law.t_ambient, law.full_power,
                   law.pwm_power, law.levels)
    duties = []
    for m in (law, more):
        duty = m.duty_to_reach(t90, t90 + 1.0, DT)
        assert 0.0 < duty < 1.0 and m.step(t90, duty, DT) == pytest.approx(t90 + 1.0, abs=1e-9)
        duties.append(duty)
    assert duties[0] < duties[1]  # less convection to make up: less duty
    # batched: arrays of temperatures and targets, element by element
    batch = law.duty_to_reach(np.array([t90, t90 - 20.0]), np.array([t90 + 1.0, t90 - 20.0]), DT)
    assert batch == pytest.approx([duties[0], law.duty_to_reach(t90 - 20.0, t90 - 20.0, DT)], rel=1e-12)
