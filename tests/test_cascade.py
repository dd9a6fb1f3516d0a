"""The model-based controller's law on hand-computed cases, and the heat law it inverts."""
from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.cascade import ThermalCascade
from controllers.registry import make_controller
from controllers.thermal import HeatLaw
from smajoint_mj.core.params import ZERO_C_K, JointParams

P = JointParams()
DT = 0.01


def _by_hand_wire():
    """Table 2 by hand: one 0.31 mm x 80 mm wire, two in series on 4.5 V (Section 2, 4.1)."""
    d, length = 0.31e-3, 0.08
    area = math.pi * d * d / 4
    heat_capacity = area * length * 6450 * 837  # m c_p, J/K
    surface = math.pi * d * length
    full_power = (4.5 / 2) ** 2 / (12.2 * length)  # (V/2)^2 / R, W
    return heat_capacity, surface, full_power


def test_heat_law_constants_and_holding_duty_by_hand():
    law = HeatLaw.from_params(P)
    c, s, full = _by_hand_wire()
    assert law.heat_capacity == pytest.approx(c, rel=1e-12)
    assert law.full_power == pytest.approx(full, rel=1e-12)  # 5.19 W
    # holding 90 C: P = h S (T - T0), h = 80 + 0.001 * 90^2 (Eq. 9); Eq. 19: P = duty^2 P_full
    hold = (80 + 0.001 * 90**2) * s * (90 - 20)
    t90 = 90 + ZERO_C_K
    assert law.duty_to_reach(t90, t90, DT) == pytest.approx(math.sqrt(hold / full), rel=1e-9)
    # the inverse round-trips through the forward law while the duty is not saturated
    t0, target = 70 + ZERO_C_K, 71 + ZERO_C_K
    duty = law.duty_to_reach(t0, target, DT)
    assert 0 < duty < 1 and law.step(t0, duty, DT) == pytest.approx(target, abs=1e-9)
    # and saturates: 10 K in 10 ms needs 1000 K/s, the wire gets at most P_full / (m c_p) = 159 K/s
    assert law.duty_to_reach(t0, t0 + 10, DT) == 1.0
    assert law.duty_to_reach(t0, t0 - 10, DT) == 0.0  # cooling faster than convection: off


def test_cold_start_heats_both_wires_at_full_duty_and_the_observer_follows_the_heat_law():
    c = ThermalCascade(P)
    left, right = c.update(0.0, 0.0, DT)
    assert (left, right) == (1.0, 1.0)  # both far below the bias (A_s + 50 MPa / C_A - margin = 81.3 C)
    _, _, full = _by_hand_wire()
    heat_capacity = _by_hand_wire()[0]
    c.update(0.0, 0.0, DT)
    # after one period at full duty: 20 C + P dt / (m c_p), convection 20 C -> h S (T - T0) ~ 0 at the start
    assert c.terms()["t_est_left_c"] == pytest.approx(20 + full * DT / heat_capacity, abs=0.01)


def test_static_inverse_by_hand():
    """10 deg: strain change a = (r1 - r2)/2 theta / l, stress sigma_0 + E_M a, xi from Eq. 4, T from Eq. 8."""
    c = ThermalCascade(P)
    a = 0.5 * (13.2 - 11.2) / 80 * math.radians(10.0)  # 2.18e-3
    sigma = 50e6 + 23e9 * a  # 100.2 MPa
    xi = 1 - (a + (sigma - 50e6) / 78e9) / 0.02  # 0.859
    rise = (98 - 80) * math.acos(2 * xi - 1) / math.pi  # 4.43 K above A_s
    assert c.static_model(10.0) == pytest.approx((sigma, rise), rel=1e-9)
    assert c.static_model(-10.0) == c.static_model(10.0)  # mirror image: the other wire
    assert c.static_model(0.0) == pytest.approx((50e6, 0.0))


def test_error_sign_picks_the_side_and_the_bias_holds_the_other():
    c = ThermalCascade(P, kp=2.0, ki=0.0, margin_k=2.0, ff_gain=0.0)
    for _ in range(100):  # 1 s at zero error: both wires settle at the bias
        c.update(0.0, 0.0, DT)
    bias_c = 80 + 50 / 15 - 2.0  # A_s + sigma_0 / C_A - margin (Table 2, pre-stress 50 MPa)
    assert c.terms()["t_est_left_c"] == pytest.approx(bias_c, abs=0.05)
    c.update(3.0, 0.0, DT)  # 3 deg below the reference: flex (left) by kP e = 6 K
    terms = c.terms()
    bias_3 = 80 + c.static_model(3.0)[0] / 15e6 - 2.0  # the edge moves with the stress expected at 3 deg
    assert terms["w_k"] == pytest.approx(6.0)
    assert terms["t_set_left_c"] == pytest.approx(bias_3 + 6.0, abs=1e-9)
    assert terms["t_set_right_c"] == pytest.approx(bias_3, abs=1e-9)
    c.update(-3.0, 0.0, DT)
    assert c.terms()["t_set_right_c"] == pytest.approx(bias_3 + 6.0, abs=1e-9)
    # with the feed-forward the contracting side also gets the static rise; the other side does not
    f = ThermalCascade(P, kp=0.0, ki=0.0, margin_k=2.0, ff_gain=1.0)
    f.update(10.0, 10.0, DT)
    sigma, rise = f.static_model(10.0)
    assert f.terms()["t_set_left_c"] == pytest.approx(80 + sigma / 15e6 - 2.0 + rise, abs=1e-9)
    assert f.terms()["t_set_right_c"] == pytest.approx(80 + sigma / 15e6 - 2.0, abs=1e-9)


def test_saturation_caps_the_command_and_back_calculation_bounds_the_integral():
    c = ThermalCascade(P, kp=2.0, ki=4.0, w_max_k=10.0, t_max_c=85.0, ff_gain=0.0)
    for _ in range(6000):  # 60 s of a 20 deg error: w = 40 + I, clipped to 10 K
        c.update(20.0, 0.0, DT)
    t = c.terms()
    assert t["w_k"] == pytest.approx(10.0)
    # dI/dt = kI e + (kI / kP)(w_max - kP e - I) = (kI / kP)(w_max - I): I settles at w_max
    assert t["i_k"] == pytest.approx(10.0, abs=1e-3)
    assert t["t_set_left_c"] == pytest.approx(85.0)  # bias + 10 K = 91.3 C, capped at t_max
    # without back-calculation it would be kI e t = 4800 K; it recovers at once when the error reverses
    c.update(-20.0, 0.0, DT)
    assert c.terms()["w_k"] == pytest.approx(-10.0)  # -40 + 10: saturated on the other side at once


def test_batched_gains_match_scalar_controllers():
    """One controller over arrays of gains (smajoint tune) = one controller per gain set."""
    kps, kis = np.array([0.5, 3.0]), np.array([2.0, 10.0])
    batch = ThermalCascade(P, kp=kps, ki=kis)
    singles = [ThermalCascade(P, kp=a, ki=b) for a, b in zip(kps, kis)]
    rng = np.random.default_rng(0)
    for k in range(200):
        theta = rng.normal(0, 3, 2)
        ref = 10 * math.sin(0.05 * k)
        bl, br = batch.update(ref, theta, DT)
        for i, s in enumerate(singles):
            sl, sr = s.update(ref, float(theta[i]), DT)
            assert (bl[i], br[i]) == pytest.approx((sl, sr), abs=1e-12)


def test_pi_takes_arrays_of_gains():
    pis = make_controller("pi", {"kp": 0.6, "ki": 0.5})
    from controllers.registry import spec

    arr = spec("pi").make(None, kp=np.array([0.6, 0.125]), ki=np.array([0.5, 0.0004]), kc=np.array([math.nan] * 2))
    step = make_controller("pi", {"kp": 0.125, "ki": 0.0004})
    for e in (5.0, -2.0, 20.0, 0.3):
        a = arr.update(e, np.zeros(2), DT)
        assert a[0][0] == pytest.approx(pis.update(e, 0.0, DT)[0], abs=1e-12)
        assert a[0][1] == pytest.approx(step.update(e, 0.0, DT)[0], abs=1e-12)


def test_biased_pi_is_the_pi_on_the_working_wire_and_holds_the_idle_one_at_its_bias():
    from controllers.cascade import BiasedPI

    c = BiasedPI(P, kp=0.8, ki=0.0, margin_k=2.0)
    assert c.update(0.0, 0.0, DT) == (1.0, 1.0)  # cold start: both heat at once towards the bias
    for _ in range(200):
        c.update(0.0, 0.0, DT)
    bias_c = 80 + 50 / 15 - 2.0
    t = c.terms()
    assert t["t_est_left_c"] == pytest.approx(bias_c, abs=0.05)
    assert t["t_est_right_c"] == pytest.approx(bias_c, abs=0.05)
    law = HeatLaw.from_params(P)
    t_left, t_right = c.wire.temp  # the observer's estimate the next update starts from
    left, right = c.update(1.0, 0.0, DT)  # 1 deg low: PI left 0.8 duty, right PI 0
    bias_1 = 80 + c.static_model(1.0)[0] / 15e6 - 2.0 + ZERO_C_K
    hold_l, hold_r = (float(law.quantize(law.duty_to_reach(t, bias_1, DT))) for t in (t_left, t_right))
    assert hold_l < 0.8 and left == pytest.approx(law.quantize(0.8), abs=1e-12)  # the PI wins
    # ~0.3 holds 81 C (Eq. 9); here a little more: the bias rises 0.33 K with the stress expected at 1 deg
    assert 0.25 < hold_r < 0.7 and right == pytest.approx(hold_r, abs=1e-12)
    assert c.terms()["p_left"] == pytest.approx(0.8) and c.terms()["p_right"] == pytest.approx(-0.8)


def _steady_temp_k(law: HeatLaw, duty: float, t0_k: float) -> float:
    """Where ``law`` settles at a constant ``duty``: its own forward step run for 200 s."""
    t = t0_k
    for _ in range(2000):
        t = law.step(t, duty, 0.1)
    return float(t)


@pytest.mark.parametrize("conv_margin", [0.5, 0.3])
def test_safe_bias_keeps_the_slowest_cooling_plant_at_the_margin_below_a_s(conv_margin):
    """The design's hold power at the safe bias, applied to a wire with conv_margin x the convection
    (h0 and h2 of Eq. 9 both scaled), settles at the unsafe bias (A_s + sigma/C_A - margin), not above."""
    from dataclasses import replace

    from controllers.cascade import SafeBiasPI

    c = SafeBiasPI(P, conv_margin=conv_margin)
    law = c.heat
    worst = replace(law, h0=law.h0 * conv_margin, h2=law.h2 * conv_margin)
    t_b = P.si().As + 50e6 / P.si().C_A - 2.0  # the pre-stress's A_s (83.3 C) less the 2 K margin
    t_safe = float(c.safe_bias(t_b))
    hold = float(law.duty_to_reach(t_safe, t_safe, DT))  # what holds t_safe on the design model
    assert _steady_temp_k(law, hold, t_safe) == pytest.approx(t_safe, abs=0.01)
    assert _steady_temp_k(worst, hold, t_safe) == pytest.approx(t_b, abs=0.05)
    # measured: 52.1 C for conv_margin 0.5 (the design's 81.3 C bias lowered by 29 K), 39.5 C for 0.3;
    # a smaller share of the convection must give a lower bias
    assert P.si().T_ambient < t_safe < t_b - 20.0
    assert float(SafeBiasPI(P, conv_margin=conv_margin * 0.9).safe_bias(t_b)) < t_safe
    assert float(SafeBiasPI(P, conv_margin=1.0).safe_bias(t_b)) == pytest.approx(t_b)  # trust the model


def test_safe_bias_pi_drives_one_wire_above_its_bias():
    """Signed PI: a +5 deg error heats the left wire (flexion) at full duty and the right one only to its bias."""
    from controllers.cascade import SafeBiasPI

    c = SafeBiasPI(P, kp=0.9, ki=0.6, window_rate_kps=0.0)
    for _ in range(100):  # 1 s of a held +5 deg error from the cold start
        left, right = c.update(5.0, 0.0, DT)
    assert left == 1.0
    t_right = c.terms()["t_est_right_c"]
    assert 0.0 < right < 0.5 and t_right == pytest.approx(c.terms()["t_safe_right_c"], abs=1.0)


def test_safe_bias_pi_with_array_gains_runs_each_candidate_as_its_scalar_controller():
    """How `smajoint tune` evaluates candidates: every gain an array, one entry per variant."""
    from controllers.registry import spec

    s = spec("safe-bias-pi")
    sets = [s.check({"kp": 0.9, "ki": 0.6}), s.check({"kp": 0.4, "ki": 0.2, "margin_k": 6.0, "conv_margin": 0.3,
                                                       "kff": 0.02, "t_max_c": 70.0})]
    batched = s.make(P, **{k: np.array([g[k] for g in sets]) for k in sets[0]})
    scalars = [s.make(P, **g) for g in sets]
    rng = np.random.default_rng(2)
    for k in range(300):
        ref, theta = 20.0 * math.sin(k / 40), rng.uniform(-25, 25, size=2)
        left, right = batched.update(ref, theta, DT)
        for i, c in enumerate(scalars):
            assert (left[i], right[i]) == pytest.approx(c.update(ref, float(theta[i]), DT), abs=1e-12)


def test_preheat_gives_the_wire_the_reference_heads_for_the_full_bias_near_the_crossing():
    from controllers.cascade import SafeBiasPI

    c = SafeBiasPI(P, preheat_deg=10.0)
    safe = SafeBiasPI(P)
    refs = [15.0, 12.0, 9.0, 6.0]  # falling towards the right wire's side: inside 10 deg from 9 deg on
    for ref in refs:
        c.update(ref, ref, DT)
        safe.update(ref, ref, DT)
        full_right = c.terms()["t_bias_right_c"]
        if ref < 10.0:
            assert c.terms()["t_safe_right_c"] == pytest.approx(full_right)  # the full bias
            assert c.terms()["t_safe_left_c"] == pytest.approx(safe.terms()["t_safe_left_c"])  # left: safe
        else:
            assert c.terms()["t_safe_right_c"] < full_right - 20.0


def test_near_its_window_a_wire_heats_no_faster_than_the_window_rate():
    """Full duty through the dead zone, then at most window_rate_kps within 2 K of A_s + sigma / C_A."""
    from controllers.cascade import SafeBiasPI

    c = SafeBiasPI(P, window_rate_kps=50.0)
    temps, duties = [], []
    for _ in range(150):  # a held +10 deg error from the cold start; the angle does not move
        left, _ = c.update(10.0, 0.0, DT)
        temps.append(c.terms()["t_est_left_c"])
        duties.append(left)
        edge = P.si().As - ZERO_C_K + c.terms()["sigma_est_left_mpa"] * 1e6 / P.si().C_A - 2.0
    temps = np.array(temps)
    rise = np.diff(temps) / DT
    assert duties[0] == 1.0 and rise[:5].min() > 100.0  # the dead zone at full power (159 K/s)
    near = temps[1:] > edge + 0.5
    # within 1 %: the duty is rounded to 8 bits (measured: 49.7-50.4 K/s)
    assert near.any() and rise[near].max() <= 50.5
    assert c.terms()["t_est_left_c"] > edge + 10.0  # and it keeps heating, at the limited rate


@pytest.mark.parametrize("error_deg, rate_kps", [(1.5, 30.0), (0.5, 20.0)])
def test_in_the_window_the_heating_rate_follows_the_error(error_deg, rate_kps):
    """window_gain |e| K/s (20 K/(s deg) by default), never below 20 K/s."""
    from controllers.cascade import SafeBiasPI

    c = SafeBiasPI(P, kp=5.0, ki=0.0)  # kP e >= 1 at these errors: the PI asks for full duty all along
    temps = []
    for _ in range(150):
        c.update(error_deg, 0.0, DT)
        temps.append(c.terms()["t_est_left_c"])
        edge = P.si().As - ZERO_C_K + c.terms()["sigma_est_left_mpa"] * 1e6 / P.si().C_A - 2.0
    temps = np.array(temps)
    rise = np.diff(temps) / DT
    near = temps[1:] > edge + 0.5
    assert near.sum() > 20
    # +-0.6 K/s: one 8-bit duty step (measured 19.70-20.26 K/s at 20, 29.66-30.34 at 30)
    assert rise[near].max() <= rate_kps + 0.6 and rise[near][-10:].min() >= rate_kps - 0.6


def test_a_variant_without_preheat_stays_off_in_a_batch_with_one_that_has_it():
    from controllers.cascade import SafeBiasPI

    batch = SafeBiasPI(P, preheat_deg=np.array([0.0, 10.0]))
    alone = [SafeBiasPI(P, preheat_deg=0.0), SafeBiasPI(P, preheat_deg=10.0)]
    for ref in (15.0, 12.0, 9.0, 6.0, 3.0):  # falling through the 10 deg band
        left, right = batch.update(ref, np.array([ref, ref]), DT)
        for i, c in enumerate(alone):
            assert (left[i], right[i]) == pytest.approx(c.update(ref, ref, DT), abs=1e-12)


def test_the_heat_law_counts_the_drive_efficiency_as_the_wire_model_does():
    """P = eta V^2 / R (power.wire_power, the wire kernel's full-power row)."""
    from smajoint_mj.core.sma import WireConstants

    p = P.with_overrides({"drive.efficiency": 0.8}, origin="test")
    law = HeatLaw.from_params(p)
    assert law.full_power == pytest.approx(0.8 * _by_hand_wire()[2], rel=1e-12)
    assert law.power(1.0) == pytest.approx(float(WireConstants.from_si([p.si()]).heating_power_w(1.0)[0]), rel=1e-12)


def test_batched_pi_logs_the_same_terms_as_scalar_pis():
    from controllers import AntagonisticPI

    batch = AntagonisticPI(np.array([0.3, 0.6]), np.array([0.1, 0.4]), np.array([1 / 3, 2 / 3]))
    scalars = [AntagonisticPI(0.3, 0.1), AntagonisticPI(0.6, 0.4)]
    for k in range(20):
        ref, theta = 5.0 * math.sin(k / 3), np.array([0.5 * k, -0.2 * k])
        batch.update(ref, theta, DT)
        for i, c in enumerate(scalars):
            c.update(ref, float(theta[i]), DT)
            for key, v in c.terms().items():
                assert np.broadcast_to(batch.terms()[key], (2,))[i] == pytest.approx(v, abs=1e-12), (k, key)


@pytest.mark.parametrize("band", [10.0, 0.5])
def test_preheat_band_edges_and_a_rising_reference(band):
    """Strictly inside the band only, on the side the reference heads for; never with a band of 0,
    also batched beside a variant that has one (a scalar and a batched path)."""
    from controllers.cascade import SafeBiasPI

    def full(c, side, i=None):
        t = c.terms()
        got, bias = t[f"t_safe_{side}_c"], t[f"t_bias_{side}_c"]
        if i is not None:
            got, bias = got[i], bias[i]
        return got == pytest.approx(bias)

    for batched in (False, True):
        gains = np.array([band, 0.0]) if batched else band
        falling, rising = SafeBiasPI(P, preheat_deg=gains), SafeBiasPI(P, preheat_deg=gains)

        def step(c, ref, batched=batched):
            c.update(ref, np.array([ref, ref]) if batched else ref, DT)

        i = 0 if batched else None
        step(falling, band + 2.0)
        step(falling, band)  # exactly at the edge: not inside
        assert not full(falling, "right", i)
        step(falling, band * 0.8)  # inside
        assert full(falling, "right", i) and not full(falling, "left", i)
        step(rising, -band - 2.0)
        step(rising, -band)
        assert not full(rising, "left", i)
        step(rising, -band * 0.8)
        assert full(rising, "left", i) and not full(rising, "right", i)
        for ref in (1.0, 3.0, 6.0):  # rising through positive angles: the band-0 variant never pre-heats
            step(rising, ref)
            if batched:
                assert not full(rising, "left", 1) and not full(rising, "right", 1)
