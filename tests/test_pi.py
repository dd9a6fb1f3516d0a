"""The PI controller of Eq. 16-19 with back-calculation anti-windup."""
from __future__ import annotations

import pytest

from controllers import AntagonisticPI, OpenLoopPulse, PIController, PI_PRESETS


def test_output_is_saturated_to_unit_interval():
    pi = PIController(kp=0.125, ki=0.0004)
    assert pi.update(20.0, 0.01) == 1.0  # u = 2.5 -> 1
    assert pi.unsaturated == pytest.approx(2.5)
    assert pi.update(-20.0, 0.01) == 0.0  # never a negative voltage (Eq. 18)
    assert pi.update(4.0, 0.01) == pytest.approx(0.5, abs=1e-3)


def test_p_and_i_terms_are_exposed_and_integral_is_in_seconds():
    a, b = PIController(kp=0.3, ki=0.1), PIController(kp=0.3, ki=0.1)
    for _ in range(100):  # 1 s at 100 Hz
        a.update(0.5, 0.01)
    for _ in range(200):  # 1 s at 200 Hz
        b.update(0.5, 0.005)
    assert a.p_term == pytest.approx(0.15)
    assert a.integral == pytest.approx(0.1 * 0.5 * 1.0, rel=1e-9)  # kI * e * t, unsaturated
    assert a.integral == pytest.approx(b.integral, rel=1e-9)
    assert a.i_term + a.p_term == pytest.approx(a.unsaturated)


def test_back_calculation_keeps_integral_bounded_when_saturated():
    with_aw = PIController(kp=0.3, ki=0.1)
    without = PIController(kp=0.3, ki=0.1, kc=0.0)
    assert with_aw.kc == pytest.approx(0.1 / 0.3)  # kC = kI / kP (Section 3.3)
    for _ in range(6000):  # 60 s of a 10 deg error: u = 3 + I, saturated at 1
        with_aw.update(10.0, 0.01)
        without.update(10.0, 0.01)
    # dI/dt = kI e + kC (1 - kP e - I) = kC (1 - I) -> I settles at 1
    assert with_aw.integral == pytest.approx(1.0, abs=1e-3)
    assert without.integral == pytest.approx(0.1 * 10 * 60, rel=1e-6)  # winds up without it
    # and it recovers at once when the error reverses
    assert with_aw.update(-5.0, 0.01) == 0.0  # u = -1.5 + 1: off at once
    for _ in range(6000):  # saturated at 0 with a negative error: I decays to 0, not to -inf
        with_aw.update(-10.0, 0.01)
    assert with_aw.integral == pytest.approx(0.0, abs=1e-3)


def test_each_side_has_its_own_sign():
    pi = AntagonisticPI.preset("step")
    left, right = pi.update(10.0, 0.0, 0.01)  # joint below the reference: flex (left)
    assert left > 0 and right == 0
    left, right = pi.update(-10.0, 0.0, 0.01)  # above: extend (right)
    assert left == 0 and right > 0
    terms = pi.terms()
    assert terms["p_right"] == pytest.approx(0.125 * 10.0) and terms["p_left"] == pytest.approx(-1.25)


def test_presets_are_the_papers_gains():
    assert (PI_PRESETS["step"].kp, PI_PRESETS["step"].ki) == (0.125, 0.0004)  # Section 4.3
    assert (PI_PRESETS["tracking"].kp, PI_PRESETS["tracking"].ki) == (0.3, 0.1)  # Section 4.4


def test_open_loop_pulse_counts_its_own_time():
    ol = OpenLoopPulse(on_time_s=2.0)
    duties = [ol.update(0.0, 0.0, 0.01) for _ in range(300)]
    assert sum(1 for d in duties if d == (1.0, 0.0)) == 200
    assert duties[-1] == (0.0, 0.0)
