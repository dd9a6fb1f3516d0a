"""The differential (signed) PI: its law on hand-computed cases, and why it exists: the paper's
two per-side integrators co-contract the wires and, on a plant that keeps more heat than the
design, ratchet to temperatures no wire survives; one signed integrator does not."""
from __future__ import annotations

import numpy as np
import pytest

from controllers import AntagonisticPI
from controllers.pi import DifferentialPI
from controllers.registry import make_controller, spec
from smajoint_mj.core.params import JointParams
from smajoint_mj.experiments.batch import run_batch
from smajoint_mj.studies.compare import perturbed


def test_the_sign_of_the_output_picks_the_wire():
    c = DifferentialPI(kp=0.1, ki=0.0)
    assert c.update(5.0, 0.0, 0.01) == pytest.approx((0.5, 0.0))  # e = +5: u = 0.5, left (flexion)
    assert c.update(0.0, 3.0, 0.01) == pytest.approx((0.0, 0.3))  # e = -3: u = -0.3, right
    assert c.update(0.0, 0.0, 0.01) == (0.0, 0.0)
    assert c.terms()["u"] == 0.0


def test_integral_in_seconds_and_rate_feed_forward():
    c = DifferentialPI(kp=0.2, ki=0.1, kff=0.05)
    for _ in range(100):  # 1 s of a 0.5 deg error at 100 Hz, constant reference: no feed-forward
        left, right = c.update(1.0, 0.5, 0.01)
    assert c.integral == pytest.approx(0.1 * 0.5 * 1.0, rel=1e-9)
    assert (left, right) == pytest.approx((0.2 * 0.5 + 0.1 * 0.5 * 0.99, 0.0))  # u before the last step
    # the reference moves 0.1 deg in one 10 ms tick: 10 deg/s x 0.05 s = 0.5 duty of feed-forward
    left, _ = c.update(1.1, 0.5, 0.01)
    assert c.terms()["ff"] == pytest.approx(0.5)
    assert left == pytest.approx(0.2 * 0.6 + 0.05 + 0.5)


def test_back_calculation_bounds_the_integral_on_both_sides():
    c = DifferentialPI(kp=0.3, ki=0.1)
    assert c.kc == pytest.approx(0.1 / 0.3)  # kC = kI / kP, as the paper's (Section 3.3)
    for _ in range(6000):  # 60 s of a 10 deg error: u = 3 + I, saturated at +1
        c.update(10.0, 0.0, 0.01)
    assert c.integral == pytest.approx(1.0, abs=1e-3)  # dI/dt = kC (1 - I) -> 1, as the paper's PI
    for _ in range(6000):  # and at -1 the other way
        c.update(0.0, 10.0, 0.01)
    assert c.integral == pytest.approx(-1.0, abs=1e-3)
    no_aw = DifferentialPI(kp=0.3, ki=0.1, kc=0.0)
    for _ in range(6000):
        no_aw.update(10.0, 0.0, 0.01)
    assert no_aw.integral == pytest.approx(60.0, rel=1e-6)  # winds up without it


def test_never_both_wires_where_the_paper_pi_heats_both():
    """The paper's two integrators hold both wires on after an error reverses; one signed one cannot."""
    pair, signed = AntagonisticPI(0.3, 0.5), DifferentialPI(0.3, 0.5)
    errors = np.r_[np.full(100, 2.0), np.full(30, -0.2)]  # 1 s of +2 deg, then a small reversal
    both = 0
    for e in errors:
        left, right = pair.update(e, 0.0, 0.01)
        both += left > 0 and right > 0
        sl, sr = signed.update(e, 0.0, 0.01)
        assert sl == 0.0 or sr == 0.0
    # after the reversal the left PI still holds I = 1 - 0.3 * 0.2 > 0 while the right one turned on
    assert both > 0


def test_array_gains_give_the_scalar_controllers_runs():
    kp, ki = np.array([0.3, 0.9]), np.array([0.1, 0.6])
    batched = spec("signed-pi").make(None, kp=kp, ki=ki, kc=np.full(2, np.nan), kff=np.zeros(2))  # as `tune`
    scalars = [make_controller("signed-pi", {"kp": float(a), "ki": float(b)}) for a, b in zip(kp, ki)]
    rng = np.random.default_rng(1)
    for _ in range(200):
        ref, theta = rng.uniform(-30, 30), rng.uniform(-30, 30, size=2)
        left, right = batched.update(ref, theta, 0.01)
        for i, c in enumerate(scalars):
            assert (left[i], right[i]) == pytest.approx(c.update(ref, float(theta[i]), 0.01), abs=1e-12)


@pytest.mark.slow
def test_no_thermal_runaway_where_the_per_side_pi_runs_away():
    """The same gains in both structures, on a plant with half the design's forced convection."""
    hot = perturbed(JointParams(), {"thermal.h0_forced_w_m2_c": 0.5})
    gains = {"kp": 0.817, "ki": 0.4993}  # the tuned PI's 0.1 Hz gains (controllers/tuned/pi-sine-0.1.toml)
    peak = {}
    for name in ("pi", "signed-pi"):
        # the controllers themselves: without the thermal guard, which would cap the runaway
        run = run_batch("sine", [hot], duration=20.0, freq=0.1, controller=make_controller(name, gains),
                        guard=False)[0]
        rec = run.recording
        peak[name] = (max(rec["temp_left_c"].max(), rec["temp_right_c"].max()),
                      max(rec["stress_left_mpa"].max(), rec["stress_right_mpa"].max()), run.metrics["rmse_deg"])
        print(f"{name}: T_peak {peak[name][0]:.1f} C, stress {peak[name][1]:.0f} MPa, rmse {peak[name][2]:.2f} deg")
    # measured (14 s, the duty acting at the sample): pi 371.8 C, 1029 MPa, rmse 7.76 deg; signed-pi 100.6 C,
    # 285 MPa, rmse 1.15 deg. With the board's 6 ms sample-to-pin latency (control.actuation_delay_s) the
    # per-side PI runs away later (137 C by 14 s, 351 C at 18.1 s), so the whole 20 s run: pi 350.9 C,
    # 946 MPa, rmse 2.08 deg; signed-pi 103.9 C, 302 MPa, rmse 1.02 deg
    assert peak["pi"][0] > 200.0 and peak["pi"][1] > 800.0
    assert peak["signed-pi"][0] < 110.0 and peak["signed-pi"][1] < 500.0
    assert peak["signed-pi"][2] < 1.5
