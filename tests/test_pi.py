"""The PI controller of Eq. 16-19 with back-calculation anti-windup."""
from __future__ import annotations

import pytest

from controllers import PI_PRESETS, AntagonisticPI, OpenLoopPulse, PIController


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


def test_zero_kp_has_no_back_calculation_and_kc_is_passed_to_both_sides():
    assert PIController(kp=0.0, ki=0.1).kc == 0.0  # kC = kI / kP is undefined: off, not a crash
    pi = AntagonisticPI(0.3, 0.1, kc=0.05)
    assert pi.left.kc == 0.05 and pi.right.kc == 0.05
    assert AntagonisticPI(0.3, 0.1).right.kc == pytest.approx(0.1 / 0.3)


def test_arrays_of_errors_are_saturated_elementwise():
    import numpy as np

    pi = PIController(kp=0.125, ki=0.0004)
    u = pi.update(np.array([20.0, -20.0, 4.0]), 0.01)  # many joints at once (the batch runner)
    assert isinstance(u, np.ndarray)
    np.testing.assert_allclose(u, [1.0, 0.0, 0.5])
    np.testing.assert_allclose(pi.unsaturated, [2.5, -2.5, 0.5])
    # the same law as the scalar path, element by element
    for e, ui in zip((20.0, -20.0, 4.0), u):
        assert PIController(kp=0.125, ki=0.0004).update(e, 0.01) == pytest.approx(ui)


def test_reset_returns_to_a_fresh_controller():
    pi = AntagonisticPI.preset("tracking")
    for _ in range(50):
        pi.update(10.0, 0.0, 0.01)
    pi.reset()
    for side in (pi.left, pi.right):
        assert (side.integral, side.p_term, side.i_term, side.output, side.unsaturated) == (0, 0, 0, 0, 0)
    assert pi.update(1.0, 0.0, 0.01) == AntagonisticPI.preset("tracking").update(1.0, 0.0, 0.01)


def test_terms_report_both_sides_p_and_i():
    pi = AntagonisticPI(0.3, 0.1)
    pi.update(2.0, 0.0, 0.5)
    pi.update(2.0, 0.0, 0.5)  # the integral of the first update (0.1 * 2 * 0.5) is now the I term
    assert pi.terms() == {"p_left": pytest.approx(0.6), "i_left": pytest.approx(0.1),
                          "p_right": pytest.approx(-0.6), "i_right": pytest.approx(0.0)}


def test_open_loop_pulse_on_the_right_side_and_after_reset():
    ol = OpenLoopPulse(on_time_s=0.05, side="right", duty=0.6)
    assert [ol.update(0.0, 0.0, 0.01) for _ in range(6)] == [(0.0, 0.6)] * 5 + [(0.0, 0.0)]
    ol.reset()
    assert ol.elapsed == 0.0 and ol.update(0.0, 0.0, 0.01) == (0.0, 0.6)
