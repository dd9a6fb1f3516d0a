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
from smajoint_mj.core.params import ZERO_C_K, JointParams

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


# --- the model-based controllers (controllers/cascade.py) ------------------------------------------

STRAIN_PER_RAD = 0.5 * (13.2e-3 - 11.2e-3) / 0.08  # Eq. 10-12: (r1 - r2)/2 / l (Table 1-2)
A_S, C_A = 80.0, 15e6  # Table 2: A_s (deg C), C_A (Pa/K)


def _cascade(**gains):
    from controllers.cascade import ThermalCascade

    return ThermalCascade(P, **gains)


def _biased(**gains):
    from controllers.cascade import BiasedPI

    return BiasedPI(P, **gains)


def _safe(**gains):
    from controllers.cascade import SafeBiasPI

    return SafeBiasPI(P, **gains)


def test_the_constructors_defaults_are_the_registrys():
    """A controller made directly (scripts, tests) is the one `--controller NAME` makes without gains."""
    from controllers.cascade import BiasedPI, SafeBiasPI, ThermalCascade
    from controllers.registry import spec

    def default(name, gain):
        return spec(name).gains[gain].default

    c = ThermalCascade()  # no params: the nominal design model
    assert c.heat == HeatLaw.from_params(P) and c.si == P.si()
    for gain in ("kp", "ki", "kff", "ff_gain", "stress_comp"):
        assert float(getattr(c, gain)) == default("cascade", gain), gain
    assert float(c.margin) == default("cascade", "margin_k") and float(c.w_max) == default("cascade", "w_max_k")
    assert float(c.t_max) == pytest.approx(default("cascade", "t_max_c") + ZERO_C_K)
    assert float(c.kc) == pytest.approx(5.0 / 2.0)  # back-calculation kI / kP
    assert c.fan is None  # the experiment's fan

    b = BiasedPI()
    assert b.heat == HeatLaw.from_params(P)
    for side in (b.pi.left, b.pi.right):
        assert (side.kp, side.ki) == (default("bias-pi", "kp"), default("bias-pi", "ki"))
        assert side.kc == pytest.approx(side.ki / side.kp)  # kc nan: kI / kP
    assert float(b.margin) == default("bias-pi", "margin_k")
    assert float(b.stress_comp) == default("bias-pi", "stress_comp")
    assert float(b.t_max) == pytest.approx(default("bias-pi", "t_max_c") + ZERO_C_K)

    s = SafeBiasPI()
    assert s.heat == HeatLaw.from_params(P)
    assert (s.pi.kp, s.pi.ki, s.pi.kff) == (default("safe-bias-pi", "kp"), default("safe-bias-pi", "ki"),
                                            default("safe-bias-pi", "kff"))
    assert s.pi.kc == pytest.approx(s.pi.ki / s.pi.kp)
    for attr, gain in (("margin", "margin_k"), ("conv_margin", "conv_margin"), ("preheat", "preheat_deg"),
                       ("window_rate", "window_rate_kps"), ("window_gain", "window_gain")):
        assert float(getattr(s, attr)) == default("safe-bias-pi", gain), gain
    assert float(s.t_max) == pytest.approx(default("safe-bias-pi", "t_max_c") + ZERO_C_K)
    assert float(s.stress_comp) == 0.0


def test_a_zero_proportional_gain_gives_no_back_calculation():
    """kc = kI / kP, and 0 (not kI / 1) when kP = 0: a pure integrator is not pulled back."""
    c = _cascade(kp=0.0, ki=3.0)
    assert float(c.kc) == 0.0
    assert float(_cascade(kp=0.5, ki=2.0).kc) == pytest.approx(4.0)  # kP below 1: still kI / kP
    b = _biased(kp=0.0, ki=0.5)
    assert b.pi.left.kc == 0.0 and b.pi.right.kc == 0.0
    assert _biased(kp=0.4, ki=0.5, kc=7.0).pi.left.kc == 7.0  # given: taken as is
    s = _safe(kp=0.0, ki=0.5)
    assert s.pi.kc == 0.0 and _safe(kp=0.3, ki=0.6, kc=2.5).pi.kc == 2.5
    assert _safe(kp=0.3, ki=0.6).pi.kc == pytest.approx(2.0)
    bb = _biased(kp=np.array([0.0, 0.4]), ki=np.array([0.5, 0.2]))
    assert bb.pi.left.kc == pytest.approx([0.0, 0.5])
    sb = _safe(kp=np.array([0.0, 0.4]), ki=np.array([0.5, 0.2]), kc=np.array([np.nan, 3.0]))
    assert sb.pi.kc == pytest.approx([0.0, 3.0])


def test_static_inverse_saturates_at_a_f_where_the_wire_would_be_all_austenite():
    """90 deg: the strain change 0.0196 is more than eps_L can give: xi clips at 0, T = A_f (Eq. 8)."""
    c = _cascade()
    a = STRAIN_PER_RAD * math.radians(90.0)
    sigma, rise = c.static_model(90.0)
    assert sigma == pytest.approx(50e6 + 23e9 * a, rel=1e-12)
    assert rise == pytest.approx(98.0 - 80.0, abs=1e-12)
    assert isinstance(sigma, float) and isinstance(rise, float)


def test_observer_is_the_wire_model_on_the_duties_sent_and_the_strains_the_angle_implies():
    """An independent copy of the wire model (smajoint_mj.core.sma), fed the 8-bit duties the controller
    returned and the strains eps_0 -/+ (r1 - r2)/2 theta / l (Eq. 10-12), fan on, ends where the
    observer's estimate (t_est, sigma_est) says."""
    from smajoint_mj.core.sma import WireConstants, WireState, wire_step

    si = P.si()
    wc = WireConstants.from_si([si, si])
    ref_state = WireState.initial(wc, si.prestress, si.initial_strain)
    for c in (_cascade(kp=3.0, ki=1.0), _biased(), _safe()):
        state = WireState.initial(wc, si.prestress, si.initial_strain)
        for k in range(60):
            theta = 8.0 * math.sin(k / 9.0)
            ref = theta + 2.0 * math.cos(k / 5.0)
            left, right = c.update(ref, theta, DT)
            terms = c.terms()
            assert terms["t_est_left_c"] == pytest.approx(float(state.temp[0]) - ZERO_C_K, abs=1e-9)
            assert terms["t_est_right_c"] == pytest.approx(float(state.temp[1]) - ZERO_C_K, abs=1e-9)
            assert terms["sigma_est_left_mpa"] == pytest.approx(float(state.sigma[0]) * 1e-6, abs=1e-9)
            assert terms["sigma_est_right_mpa"] == pytest.approx(float(state.sigma[1]) * 1e-6, abs=1e-9)
            d = STRAIN_PER_RAD * math.radians(theta)
            strain = np.array([si.initial_strain - d, si.initial_strain + d])
            wire_step(state, wc, DT, strain, np.array([left, right]), np.ones(2))
        assert float(state.temp.max()) - ZERO_C_K > 60.0  # the wires were heated: not a trivial comparison
        assert abs(float(state.stress[0] - state.stress[1])) > 1e6  # and the angle strained them apart
    assert float(ref_state.temp[0]) == pytest.approx(si.T_ambient)


def test_cascade_terms_and_the_duty_are_the_law_by_hand():
    """One tick from the cold start and the next: w, I, the set temperatures, the bias, the estimates."""
    c = _cascade(kp=2.0, ki=5.0, margin_k=3.0, ff_gain=0.5, stress_comp=0.5)
    assert c.terms() == {"w_k": 0.0, "i_k": 0.0, "t_est_left_c": 0.0, "t_est_right_c": 0.0,
                         "t_set_left_c": 0.0, "t_set_right_c": 0.0}  # before the first tick
    law = HeatLaw.from_params(P)
    t0 = c.update(10.0, 9.0, DT)  # e = 1 deg
    sigma_ff, rise = c.static_model(10.0)
    # the observer still at the cold start: 20 C, the pre-stress 50 MPa; the bias follows half the departure
    sigma_bias = sigma_ff + 0.5 * (50e6 - sigma_ff)
    bias_c = A_S + sigma_bias / C_A - 3.0
    t = c.terms()
    assert set(t) == {"w_k", "i_k", "t_est_left_c", "t_est_right_c", "t_set_left_c", "t_set_right_c",
                      "t_bias_left_c", "t_bias_right_c", "sigma_est_left_mpa", "sigma_est_right_mpa"}
    assert all(isinstance(v, float) for v in t.values())
    assert t["w_k"] == pytest.approx(2.0) and t["i_k"] == pytest.approx(DT * 5.0 * 1.0)
    assert t["t_bias_left_c"] == pytest.approx(bias_c, abs=1e-9) and t["t_bias_right_c"] == pytest.approx(bias_c)
    assert t["t_set_left_c"] == pytest.approx(bias_c + 0.5 * rise + 2.0, abs=1e-9)  # ff on the flexing side
    assert t["t_set_right_c"] == pytest.approx(bias_c, abs=1e-9)  # max(-w, 0) = 0
    assert (t["t_est_left_c"], t["sigma_est_left_mpa"]) == (pytest.approx(20.0), pytest.approx(50.0))
    assert t0 == (1.0, 1.0)  # ~60 K below the set point: full duty on both
    # the second tick: the duty is the quantised heat-law inverse from the estimate to the set point;
    # the wires put at different temperatures (81 and 84 C, each within 1 K of its set point:
    # 81.6 and 84.7 C) so that each duty must come from its own
    c.wire.temp[:] = np.array([81.0, 84.0]) + ZERO_C_K
    temp_l, temp_r = (float(x) for x in c.wire.temp)
    sigma_l, sigma_r = (float(x) for x in c.wire.sigma)
    left, right = c.update(-10.0, -10.5, DT)  # e = 0.5, towards extension: the ff moves to the right wire
    w = 2.0 * 0.5 + DT * 5.0
    t = c.terms()
    assert t["w_k"] == pytest.approx(w) and t["i_k"] == pytest.approx(DT * 5.0 * 1.5)
    bias_l = A_S + (sigma_ff + 0.5 * (sigma_l - sigma_ff)) / C_A - 3.0
    bias_r = A_S + (sigma_ff + 0.5 * (sigma_r - sigma_ff)) / C_A - 3.0
    assert abs(bias_l - bias_r) > 1.0  # 9 deg strained the wires apart: their biases differ
    assert t["t_bias_left_c"] == pytest.approx(bias_l, abs=1e-9) and t["t_bias_right_c"] == pytest.approx(bias_r)
    assert t["t_set_left_c"] == pytest.approx(bias_l + w, abs=1e-9)
    assert t["t_set_right_c"] == pytest.approx(bias_r + max(0.5 * rise - w, 0.0), abs=1e-9)
    assert left == law.quantize(law.duty_to_reach(temp_l, t["t_set_left_c"] + ZERO_C_K, DT))
    assert right == law.quantize(law.duty_to_reach(temp_r, t["t_set_right_c"] + ZERO_C_K, DT))
    assert isinstance(left, float) and isinstance(right, float) and 0.0 < left < 1.0 and 0.0 < right < 1.0


def test_cascade_feed_forward_goes_to_the_wire_of_the_references_side_even_near_zero():
    """0.5 deg: the static rise (0.7 K) on the left wire's set point; -0.5 deg: on the right's."""
    for ref, side, other in ((0.5, "left", "right"), (-0.5, "right", "left")):
        c = _cascade(kp=0.0, ki=0.0, ff_gain=1.0)
        c.update(ref, ref, DT)
        t = c.terms()
        rise = c.static_model(ref)[1]
        assert rise > 0.3
        assert t[f"t_set_{side}_c"] == pytest.approx(t[f"t_bias_{side}_c"] + rise, abs=1e-9)
        assert t[f"t_set_{other}_c"] == pytest.approx(t[f"t_bias_{other}_c"], abs=1e-9)


def test_cascade_feed_forward_of_the_references_rate_starts_at_the_second_tick():
    c = _cascade(kp=0.0, ki=0.0, kff=2.0, ff_gain=0.0)
    c.update(1.0, 1.0, DT)
    assert c.terms()["w_k"] == 0.0  # no rate on the first tick
    c.update(1.05, 1.05, DT)  # 5 deg/s: 10 K
    assert c.terms()["w_k"] == pytest.approx(10.0)
    c.update(1.05, 1.05, DT)
    assert c.terms()["w_k"] == pytest.approx(0.0, abs=1e-9)
    c.update(0.9, 0.9, DT)  # -15 deg/s: -30 K, at the clip
    assert c.terms()["w_k"] == pytest.approx(-30.0)
    c.update(0.5, 0.5, DT)  # -40 deg/s: clipped at w_max 30 K
    assert c.terms()["w_k"] == pytest.approx(-30.0)


def test_the_temperature_cap_applies_to_the_bias_as_well():
    """t_max below the bias: both set points at t_max (cascade), both holds aim at t_max (bias-pi)."""
    c = _cascade(kp=0.0, ki=0.0, t_max_c=60.0)
    c.update(0.0, 0.0, DT)
    assert c.terms()["t_set_left_c"] == pytest.approx(60.0) and c.terms()["t_set_right_c"] == pytest.approx(60.0)
    law = HeatLaw.from_params(P)
    t_max = 60.0 + ZERO_C_K
    b = _biased(kp=0.8, ki=0.0, t_max_c=60.0)
    for _ in range(300):  # 3 s: the wires reach the cap from the cold start and are held there
        b.update(0.0, 0.0, DT)
    temp_l, temp_r = (float(x) for x in b.wire.temp)
    assert temp_l - ZERO_C_K == pytest.approx(60.0, abs=0.2)
    left, right = b.update(-3.0, 0.0, DT)  # PI: right 2.4 -> 1, left 0; both only as far as the cap
    assert left == law.quantize(law.duty_to_reach(temp_l, t_max, DT))
    assert right == law.quantize(law.duty_to_reach(temp_r, t_max, DT)) and right < 0.5
    assert b.terms()["p_right"] == pytest.approx(2.4) and b.terms()["p_left"] == pytest.approx(-2.4)


def test_biased_pi_holds_each_wire_at_its_own_bias_and_caps_each_at_t_max():
    law = HeatLaw.from_params(P)
    # zero error (PI 0 on both): each duty holds its own wire at its own stress-shifted bias
    b = _biased(kp=0.8, ki=0.0, stress_comp=0.5)
    b.update(8.0, 8.0, DT)  # 8 deg strains the wires apart
    b.wire.temp[:] = np.array([81.0, 83.5]) + ZERO_C_K  # each a fraction of a kelvin below its bias
    sigma = b.wire.sigma.copy()
    left, right = b.update(8.0, 8.0, DT)
    sigma_ff = b.static_model(8.0)[0]
    biases = [A_S + ZERO_C_K + (sg + sigma_ff) / 2 / C_A - 2.0 for sg in sigma]  # measured: 81.3, 84.0 C
    assert abs(biases[0] - biases[1]) > 1.0
    for duty, temp_c, bias in ((left, 81.0, biases[0]), (right, 83.5, biases[1])):
        assert duty == law.quantize(law.duty_to_reach(temp_c + ZERO_C_K, bias, DT))
        assert 0.0 < duty < 1.0  # not saturated: the duty says which bias it aimed at
    # a +3 deg error (PI left 1) with the left wire 0.5 K under t_max = 90 C: only as far as t_max
    c = _biased(kp=0.8, ki=0.0, t_max_c=90.0)
    c.update(3.0, 0.0, DT)
    c.wire.temp[:] = np.array([89.5, 85.0]) + ZERO_C_K
    left, right = c.update(3.0, 0.0, DT)
    assert left == law.quantize(law.duty_to_reach(89.5 + ZERO_C_K, 90.0 + ZERO_C_K, DT)) < 0.9
    assert right == 0.0  # above its bias (81.7 C), PI 0: off


def test_biased_pi_terms_are_the_pis_and_the_observers():
    b = _biased(kp=0.8, ki=0.5, margin_k=4.0, stress_comp=0.5)
    b.update(2.0, 1.0, DT)
    t = b.terms()
    assert set(t) == {"p_left", "i_left", "p_right", "i_right", "t_est_left_c", "t_est_right_c",
                      "t_bias_left_c", "t_bias_right_c", "sigma_est_left_mpa", "sigma_est_right_mpa"}
    assert (t["p_left"], t["p_right"]) == (pytest.approx(0.8), pytest.approx(-0.8))
    # the bias follows half the observer's departure (cold start: 50 MPa) from the static stress, 4 K below
    sigma_ff = b.static_model(2.0)[0]
    bias_c = A_S + (sigma_ff + 0.5 * (50e6 - sigma_ff)) / C_A - 4.0
    assert t["t_bias_left_c"] == pytest.approx(bias_c, abs=1e-9) and t["t_est_right_c"] == pytest.approx(20.0)


def test_safe_bias_pi_margin_and_rate_feed_forward_reach_the_law():
    s = _safe(kp=0.0, ki=0.0, kff=0.02, margin_k=5.0, window_rate_kps=0.0)
    s.update(0.0, 0.0, DT)
    assert s.terms()["ff"] == 0.0  # no rate on the first tick
    left, right = s.update(0.1, 0.1, DT)  # 10 deg/s: ff = 0.2 duty to the left (flexion) wire
    t = s.terms()
    assert t["ff"] == pytest.approx(0.2) and t["u"] == pytest.approx(0.2)
    assert left == right == 1.0  # both wires far below their safe bias: the holds heat at full duty
    bias_c = A_S + s.static_model(0.1)[0] / C_A - 5.0
    assert t["t_bias_left_c"] == pytest.approx(bias_c, abs=1e-9)
    assert t["t_safe_left_c"] == pytest.approx(float(s.safe_bias(bias_c + ZERO_C_K)) - ZERO_C_K, abs=1e-9)


@pytest.mark.parametrize("make, gains", [
    (_biased, {"kp": [0.8, 0.3], "ki": [0.5, 0.1], "kc": [np.nan, 4.0]}),
    (_safe, {"kp": [0.9, 0.4], "ki": [0.6, 0.2], "kc": [np.nan, 2.0], "kff": [0.0, 0.02]}),
], ids=["bias-pi", "safe-bias-pi"])
def test_a_batch_over_one_gain_alone_is_each_value_run_alone(make, gains):
    """One gain an array, the others scalars: the PI is built batched all the same."""
    for name, values in gains.items():
        batch = make(**{name: np.array(values)})
        singles = [make(**{name: v}) for v in values]
        for k in range(30):
            ref = 10.0 * math.sin(k / 6.0)
            theta = np.array([ref - 2.0, ref + 1.5])
            bl, br = batch.update(ref, theta, DT)
            for i, c in enumerate(singles):
                assert (bl[i], br[i]) == pytest.approx(c.update(ref, float(theta[i]), DT), abs=1e-12), (name, k)


def _run(c, refs, thetas):
    out = []
    for ref, theta in zip(refs, thetas):
        duties = c.update(ref, theta, DT)
        out.append((np.asarray(duties, float).copy(), {k: np.copy(v) for k, v in c.terms().items()}))
    return out


@pytest.mark.parametrize("make", [
    lambda: _cascade(kp=3.0, ki=4.0, kff=0.5, stress_comp=0.3),
    lambda: _biased(kp=0.8, ki=0.5, stress_comp=0.3),
    lambda: _safe(kp=0.9, ki=0.6, kff=0.02, preheat_deg=10.0),
], ids=["cascade", "bias-pi", "safe-bias-pi"])
def test_reset_returns_to_the_cold_start(make):
    """After reset() the controller answers a sequence exactly as a fresh one: integrators, the
    reference's last value (rate, pre-heat), the observer's wires at ambient, the logged terms."""
    rng = np.random.default_rng(4)
    refs = 12.0 * np.sin(np.arange(80) / 7.0)
    thetas = refs + rng.normal(0.0, 1.5, refs.size)
    c = make()
    first = _run(c, refs, thetas)
    assert float(c.wire.temp.max()) - ZERO_C_K > 50.0  # the run left hot wires and a non-zero state
    c.reset()
    assert c.prev_ref is None and c.integral == 0.0
    assert c.terms()["t_est_left_c"] == 0.0 and c.terms()["t_set_right_c"] == 0.0
    again = _run(c, refs, thetas)
    fresh = _run(make(), refs, thetas)
    for (d1, t1), (d2, t2), (d3, t3) in zip(first, again, fresh):
        assert np.array_equal(d1, d2) and np.array_equal(d1, d3)
        assert t1.keys() == t2.keys() == t3.keys()
        for k in t1:
            assert np.array_equal(t1[k], t2[k]), k


def test_a_batch_of_one_returns_arrays_and_a_scalar_call_floats():
    for c in (_cascade(), _biased(), _safe()):
        left, right = c.update(5.0, np.array([0.0]), DT)  # the reference is one for the batch
        assert np.shape(left) == (1,) and np.shape(right) == (1,)
        c.reset()
        left, right = c.update(5.0, 0.0, DT)
        assert type(left) is float and type(right) is float
        two = c.update(5.0, np.array([0.0, 1.0]), DT)  # a scalar reference over two angles: a batch of two
        assert np.shape(two[0]) == (2,)


@pytest.mark.parametrize("make, gains", [
    (_cascade, {"kp": [0.5, 3.0], "ki": [2.0, 0.0], "kff": [0.0, 0.4], "margin_k": [2.0, 5.0],
                "t_max_c": [115.0, 90.0], "w_max_k": [30.0, 4.0], "stress_comp": [0.0, 0.5], "ff_gain": [1.0, 0.3]}),
    (_biased, {"kp": [0.8, 0.3], "ki": [0.5, 0.0], "kc": [np.nan, 4.0], "margin_k": [2.0, 5.0],
               "stress_comp": [0.0, 0.5], "t_max_c": [115.0, 90.0]}),
    (_safe, {"kp": [0.9, 0.4], "ki": [0.6, 0.2], "kc": [np.nan, 2.0], "kff": [0.0, 0.02], "margin_k": [2.0, 5.0],
             "conv_margin": [0.5, 0.8], "t_max_c": [115.0, 90.0], "preheat_deg": [4.0, 8.0],
             "window_rate_kps": [0.0, 150.0], "window_gain": [20.0, 5.0]}),
], ids=["cascade", "bias-pi", "safe-bias-pi"])
def test_a_batch_of_gain_sets_is_each_set_run_alone(make, gains):
    """Every gain an array (smajoint tune): the same duties and terms as one scalar controller per set.

    Not compared: bias-pi's logged i_left / i_right. PIController's ``integral += ...`` updates a
    batch's integral array in place, and i_term is that same array, so a batch logs the integral
    after the tick, a scalar run the one before (a logging bug of controllers/pi.py, reported).
    Not batched: a pre-heat of 0 next to one > 0 (0 is "off" only when every variant has 0; in a
    mixed batch ``theta_ref > -0`` gives the 0 variant the pre-heat on the positive side: reported)."""
    batch = make(**{k: np.array(v) for k, v in gains.items()})
    singles = [make(**{k: v[i] for k, v in gains.items()}) for i in range(2)]
    rng = np.random.default_rng(7)
    for k in range(150):
        ref = 15.0 * math.sin(k / 12.0)
        theta = ref + rng.normal(0.0, 3.0, 2)
        bl, br = batch.update(ref, theta, DT)
        bt = batch.terms()
        for i, s in enumerate(singles):
            assert (bl[i], br[i]) == pytest.approx(s.update(ref, float(theta[i]), DT), abs=1e-12), k
            st = s.terms()
            assert bt.keys() == st.keys()
            for key, v in st.items():
                if key in ("i_left", "i_right"):
                    continue
                assert np.broadcast_to(bt[key], (2,))[i] == pytest.approx(v, abs=1e-9), (k, key)


def _worst(law: HeatLaw, conv_margin: float) -> HeatLaw:
    return HeatLaw(law.heat_capacity, law.surface, conv_margin * law.h0, conv_margin * law.h2, law.t_ambient,
                   law.full_power, law.pwm_power, law.levels)


@pytest.mark.parametrize("conv_margin", [0.5, 0.2, 1.0])
def test_safe_bias_is_where_the_worst_plant_holds_the_design_bias_power(conv_margin):
    """T_bias solves h(T) S (T - T0) = conv_margin h(T_b) S (T_b - T0): the design's hold power at
    T_bias is what a plant of conv_margin x the convection needs to sit at T_b (Eq. 9 both sides)."""
    c = _safe(conv_margin=conv_margin)
    law, amb = c.heat, c.heat.t_ambient
    for t_b_c in (81.33, 95.0, 60.0):
        t_b = t_b_c + ZERO_C_K
        t_safe = float(c.safe_bias(t_b))
        worst_power = _worst(law, conv_margin).conductance(t_b) * (t_b - amb)
        # measured: within 4e-8 after the 6 iterations (95 C, conv_margin 0.5), 7e-7 after 5 (~1e-6 K)
        assert law.conductance(t_safe) * (t_safe - amb) == pytest.approx(worst_power, rel=1e-7)
        assert t_safe <= t_b
    # batched: a column of margins against (variants, 2 wires) temperatures
    cb = _safe(conv_margin=np.array([0.5, 1.0]))
    t_b = np.array([[81.0, 70.0], [81.0, 70.0]]) + ZERO_C_K
    out = cb.safe_bias(t_b)
    assert out.shape == (2, 2)
    assert out[0] == pytest.approx([float(_safe(conv_margin=0.5).safe_bias(t)) for t in t_b[0]], abs=1e-12)
    assert out[1] == pytest.approx(t_b[1], abs=1e-9)


def test_safe_bias_pi_terms_and_the_bias_capped_at_t_max_before_the_safety_rule():
    s = _safe(t_max_c=60.0, conv_margin=0.5)
    s.update(3.0, 1.0, DT)
    t = s.terms()
    assert set(t) == {"p", "i", "ff", "u", "t_safe_left_c", "t_safe_right_c", "t_est_left_c", "t_est_right_c",
                      "t_bias_left_c", "t_bias_right_c", "sigma_est_left_mpa", "sigma_est_right_mpa"}
    assert t["p"] == pytest.approx(0.9 * 2.0) and t["u"] == pytest.approx(1.0)
    bias_c = A_S + s.static_model(3.0)[0] / C_A - 2.0
    assert t["t_bias_left_c"] == pytest.approx(bias_c, abs=1e-9)  # the unsafe bias, logged as it is
    # the safety rule applied to min(bias, t_max) = 60 C, not to the bias
    expected = float(s.safe_bias(60.0 + ZERO_C_K)) - ZERO_C_K
    assert t["t_safe_left_c"] == pytest.approx(expected, abs=1e-9) and t["t_safe_right_c"] == pytest.approx(expected)
    assert expected < 45.0  # well below what the 81 C bias gives (52 C): the cap did act


def _at(c, temps_c, ref, theta):
    """Put the observer's wires at ``temps_c`` (after one cold-start tick) and return the next duties."""
    c.update(ref, theta, DT)
    c.wire.temp[:] = np.asarray(temps_c, float) + ZERO_C_K
    c.sigma_read = c.wire.sigma.copy()  # the stress estimate the next tick reads
    return c.update(ref, theta, DT)


@pytest.mark.parametrize("error_deg, gain, max_rate, rate", [
    (1.5, 20.0, 200.0, 30.0),  # window_gain |e|
    (0.5, 20.0, 200.0, 20.0),  # never below 20 K/s
    (-20.0, 20.0, 120.0, 120.0),  # never above window_rate_kps (|e|: either sign)
    (3.0, 10.0, 25.0, 25.0),
    (3.0, 10.0, 0.5, 0.5),  # a bound below 1 K/s still bounds
])
def test_the_window_bound_heats_at_the_rate_from_the_edge_or_from_the_wire(error_deg, gain, max_rate, rate):
    """The PI's duty capped at the heat-law inverse to max(T, edge) + rate dt, edge = A_s + sigma_est / C_A - 2 K:
    a wire 0.1 K below the edge may reach edge + rate dt, one 1 K above it T + rate dt."""
    law = HeatLaw.from_params(P)
    edge_c = A_S + 50e6 / C_A - 2.0  # the observer at the pre-stress (theta = 0 throughout)
    hot = 0 if error_deg > 0 else 1  # the wire the PI heats at full duty (kP |e| >= 1)
    for offset in (-0.1, 1.0):
        c = _safe(kp=5.0, ki=0.0, window_gain=gain, window_rate_kps=max_rate)
        temps = [30.0, 30.0]
        temps[hot] = edge_c + offset
        duties = _at(c, temps, error_deg, 0.0)
        t_k = temps[hot] + ZERO_C_K
        sigma = float(c.sigma_read[hot])  # the estimate the bound read (the first tick moved it a little)
        assert sigma == pytest.approx(50e6, rel=1e-3)
        target = max(t_k, A_S + ZERO_C_K + sigma / C_A - 2.0) + rate * DT
        assert duties[hot] == law.quantize(law.duty_to_reach(t_k, target, DT)), offset
        assert 0.0 < duties[hot] < 1.0


def test_without_the_window_bound_the_pi_gets_full_duty_in_the_window():
    edge_c = A_S + 50e6 / C_A - 2.0
    c = _safe(kp=5.0, ki=0.0, window_rate_kps=0.0)
    assert _at(c, [edge_c + 1.0, 30.0], 1.5, 0.0)[0] == 1.0
    # in a batch, a variant with no bound next to one with a bound: the first one full, like its scalar
    b = _safe(kp=5.0, ki=0.0, window_rate_kps=np.array([0.0, 200.0]))
    b.update(1.5, np.zeros(2), DT)
    b.wire.temp[:] = np.array([edge_c + 1.0, 30.0, edge_c + 1.0, 30.0]) + ZERO_C_K
    left, _ = b.update(1.5, np.zeros(2), DT)
    assert left[0] == 1.0
    assert left[1] == _at(_safe(kp=5.0, ki=0.0, window_rate_kps=200.0), [edge_c + 1.0, 30.0], 1.5, 0.0)[0] < 0.6


def test_below_the_window_the_wire_heats_at_full_duty_to_the_edge():
    """5 K below the edge: the bound's target (edge + rate dt) is out of reach in 10 ms: full duty."""
    edge_c = A_S + 50e6 / C_A - 2.0
    assert _at(_safe(kp=5.0, ki=0.0), [edge_c - 5.0, 30.0], 1.5, 0.0)[0] == 1.0


def test_preheat_starts_inside_the_band_and_only_while_the_reference_moves_that_way():
    """preheat_deg 10: the wire the reference heads for (left when rising, right when falling) gets
    the full bias once the reference is beyond -10 / below +10 deg (strictly); not while it is held
    still, not on the first tick (no rate yet); the other wire keeps the safe bias."""
    c = _safe(preheat_deg=10.0)
    safe = _safe()
    seen = {"left": [], "right": []}
    for ref in (-9.0, -15.0, -12.0, -10.0, -8.0, -7.5, -6.0, -6.0, -6.0, -3.0, 12.0, 10.0, 9.0, 8.5):
        c.update(ref, ref, DT)
        safe.update(ref, ref, DT)
        t, ts = c.terms(), safe.terms()
        for side in seen:
            full = t[f"t_safe_{side}_c"] == pytest.approx(t[f"t_bias_{side}_c"], abs=1e-9)
            if not full:
                assert t[f"t_safe_{side}_c"] == pytest.approx(ts[f"t_safe_{side}_c"], abs=1e-9)
                assert t[f"t_safe_{side}_c"] < t[f"t_bias_{side}_c"] - 20.0
            seen[side].append(full)
    # -9 (first tick), -15 (falling: right), -12, -10 (the boundary), -8, -7.5 (0.5 deg a tick), -6
    # rising; -6 held twice; -3, 12 rising; 10 falling on the boundary; 9, 8.5 falling inside
    assert seen["left"] == [False, False, False, False, True, True, True, False, False, True, True, False, False, False]
    assert seen["right"] == [False, True] + [False] * 10 + [True, True]


def test_with_preheat_each_wire_is_held_at_its_own_target():
    """No PI (kP = kI = 0): the duties are the holds, the left wire to the full bias, the right to the safe one."""
    c = _safe(kp=0.0, ki=0.0, preheat_deg=10.0)
    c.update(-6.0, -6.0, DT)
    c.wire.temp[:] = np.array([81.0, 52.0]) + ZERO_C_K
    left, right = c.update(-5.5, -5.5, DT)  # rising inside the band: the left wire pre-heated
    t = c.terms()
    assert t["t_safe_left_c"] > t["t_safe_right_c"] + 20.0
    assert left == c.heat.quantize(c.heat.duty_to_reach(81.0 + ZERO_C_K, t["t_safe_left_c"] + ZERO_C_K, DT)) > 0.0
    assert right == c.heat.quantize(c.heat.duty_to_reach(52.0 + ZERO_C_K, t["t_safe_right_c"] + ZERO_C_K, DT)) > 0.0
