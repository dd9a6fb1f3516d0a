"""The run metrics on hand-made signals whose answers are known in closed form.

Every number the paper table, the controller comparison and the identification targets
report comes from these functions, so each is checked here against an independent
computation, including at its boundaries (the cold-start window, the sample a step starts on).
"""
from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from smajoint_mj.core import metrics as M
from smajoint_mj.core.params import JointParams, SensorParams
from smajoint_mj.core.sensor import one_count_deg

DT = 0.01  # the control period (params.control.period_s): the metrics see one sample per tick
BAND = 360.0 / 1024  # one count of Section 4.1's 10-bit ADC over the encoder's 360 deg, by hand


def grid(duration_s: float, dt: float = DT) -> np.ndarray:
    """Sample times 0, dt, ..., duration (as the loop records them)."""
    return np.arange(round(duration_s / dt) + 1) * dt


def first_order(t: np.ndarray, t0: float, tau: float, theta0: float, theta1: float,
                dead_s: float = 0.0) -> np.ndarray:
    """A first-order step from theta0 to theta1 at t0 (after a dead time), held at theta0 before."""
    s = np.clip(t - t0 - dead_s, 0.0, None)
    return theta0 + (theta1 - theta0) * (1.0 - np.exp(-s / tau))


def staircase_trace(t: np.ndarray, levels, period: float, tau, dead_s: float = 0.0) -> np.ndarray:
    """First-order responses to a staircase, each step starting from where the last one ended."""
    taus = tau if isinstance(tau, (list, tuple)) else [tau] * len(levels)
    theta = np.zeros_like(t)
    start = 0.0
    for k, level in enumerate(levels):
        seg = (t >= k * period - 1e-9) & (t < (k + 1) * period - 1e-9)
        theta[seg] = first_order(t[seg], k * period, taus[k], start, level, dead_s)
        start = first_order(np.array([(k + 1) * period]), k * period, taus[k], start, level, dead_s)[0]
    theta[t >= len(levels) * period - 1e-9] = start
    return theta


def first_sample_at_or_after(t: np.ndarray, time_s: float) -> float:
    return float(t[np.searchsorted(t, time_s - 1e-12)])


# --- tracking: RMSE, peak and mean error -------------------------------------------------
def test_rmse_peak_and_mean_of_a_constructed_error():
    t = grid(4.0)
    ref = np.zeros_like(t)
    err = np.where(np.arange(t.size) % 2 == 0, 3.0, -4.0)  # alternating +3, -4 deg
    theta = ref - err  # the metrics' error is ref - theta
    out = M.tracking_metrics(t, theta, ref)
    assert out["rmse_deg"] == pytest.approx(math.sqrt((9 * 201 + 16 * 200) / 401), rel=1e-12)
    assert out["mean_error_deg"] == pytest.approx((3 * 201 - 4 * 200) / 401, rel=1e-12)
    assert out["peak_abs_error_deg"] == 4.0  # the peak is of |error|: the negative side here


def test_error_sign_is_reference_minus_angle():
    t = grid(3.0)
    out = M.tracking_metrics(t, np.full_like(t, 1.0), np.full_like(t, 3.0))
    assert out["mean_error_deg"] == 2.0 and out["rmse_deg"] == 2.0 and out["peak_abs_error_deg"] == 2.0


def test_rmse_of_a_sine_error_is_amplitude_over_root_two():
    t = grid(10.0)[:-1]  # ten whole periods of 1 Hz
    ref = 30 * np.sin(2 * np.pi * 0.1 * t)
    theta = ref - 2.0 * np.sin(2 * np.pi * t)
    out = M.tracking_metrics(t, theta, ref)
    assert out["rmse_deg"] == pytest.approx(2.0 / math.sqrt(2), rel=1e-9)
    assert out["mean_error_deg"] == pytest.approx(0.0, abs=1e-9)
    assert out["peak_abs_error_deg"] == pytest.approx(2.0, rel=1e-6)


def test_cold_start_window_is_the_first_two_seconds():
    # docs/parameters.md / Section 4.4 table note: peak error "after the first 2 s", while the wires heat to A_s.
    assert M.COLD_START_S == 2.0
    t = grid(6.0)
    err = np.full_like(t, 0.5)
    err[(t >= 1.0) & (t < 2.0 - 1e-9)] = 9.0  # inside the cold start: ignored
    err[t < 1.0] = 7.0
    err[np.isclose(t, 2.0)] = 1.5  # the first sample at 2 s is already after the start
    out = M.tracking_metrics(t, -err, np.zeros_like(t))
    assert out["peak_abs_error_deg"] == 9.0
    assert out["peak_abs_error_after_start_deg"] == 1.5


def test_cold_start_boundary_sample_just_before_two_seconds_is_excluded():
    t = grid(4.0)
    err = np.full_like(t, 0.25)
    err[np.isclose(t, 2.0 - DT)] = 5.0  # t = 1.99 s: the last sample of the cold start
    out = M.tracking_metrics(t, -err, np.zeros_like(t))
    assert out["peak_abs_error_after_start_deg"] == 0.25


def test_no_after_start_key_for_a_run_shorter_than_the_cold_start():
    t = grid(1.5)
    assert "peak_abs_error_after_start_deg" not in M.tracking_metrics(t, t * 0, t * 0 + 1)


# --- response time ---------------------------------------------------------------------
@pytest.mark.parametrize("tau", [0.1, 0.37, 0.5])
def test_response_time_of_a_first_order_step_is_tau_ln10(tau):
    # 90 % of a first-order step is reached at tau ln 10 = 2.303 tau; on the 10 ms grid, at the
    # first sample at or after it.
    t = grid(5.0)
    theta = first_order(t, 0.0, tau, 0.0, 10.0)
    (rt,) = M.response_times(t, theta, 5.0, 1)
    assert rt == pytest.approx(first_sample_at_or_after(t, tau * math.log(10)), abs=1e-9)
    assert abs(rt - 2.303 * tau) <= DT


def test_response_time_on_a_fine_grid_is_2_303_tau():
    t = grid(5.0, dt=1e-4)
    (rt,) = M.response_times(t, first_order(t, 0.0, 0.4, 0.0, 20.0), 5.0, 1)
    assert rt == pytest.approx(0.4 * math.log(10), abs=1e-4)  # 0.921 s


def test_response_time_is_measured_against_where_the_joint_settles_not_the_reference():
    # A step preset that is nearly pure P control settles short of the reference: the 90 %
    # threshold is of the settled change (here 6 of the 10 deg commanded).
    t = grid(5.0)
    theta = first_order(t, 0.0, 0.3, 0.0, 6.0)
    (rt,) = M.response_times(t, theta, 5.0, 1)
    assert rt == pytest.approx(first_sample_at_or_after(t, 0.3 * math.log(10)), abs=1e-9)


def test_response_time_counts_from_the_first_sample_of_the_step():
    # A dead time of 0.2 s: the joint has not moved at the step's first or second sample. The
    # time is from the step (its first sample), so it is dead time + tau ln 10.
    t = grid(10.0)
    theta = staircase_trace(t, [10.0, 0.0], 5.0, tau=0.2, dead_s=0.2)
    rts = M.response_times(t, theta, 5.0, 2)
    expected = first_sample_at_or_after(t, 0.2 + 0.2 * math.log(10))  # 0.67 s
    assert rts[0] == pytest.approx(expected, abs=1e-9)
    assert rts[1] == pytest.approx(expected, abs=1e-9)  # the step down, from its own start at 5 s


def test_response_time_uses_the_angle_at_the_steps_first_sample():
    # A step that jumps half-way between its first and second sample (a fast joint at a slow
    # sample rate), then sits at 9.2 deg until 0.3 s and at 10 deg after. From the first
    # sample's angle (0) the 90 % point is 9 deg, passed at 0.02 s; from the second
    # sample's (5 deg) it would be 9.5 deg, passed only at 0.30 s.
    t = grid(5.0)
    theta = np.full_like(t, 10.0)
    theta[0], theta[1] = 0.0, 5.0
    theta[2:30] = 9.2
    (rt,) = M.response_times(t, theta, 5.0, 1)
    assert rt == pytest.approx(0.02, abs=1e-9)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_response_time_up_and_down_at_every_step_of_a_staircase(sign):
    period, tau = 5.0, 0.25
    levels = [sign * x for x in (10, 20, 30, 20, 10)]
    t = grid(period * len(levels))
    rts = M.response_times(t, staircase_trace(t, levels, period, tau), period, len(levels))
    one = first_sample_at_or_after(t, tau * math.log(10))
    assert rts == pytest.approx([one] * len(levels), abs=1e-9)


def test_a_step_that_does_not_move_the_joint_has_no_response_time():
    t = grid(5.0)
    theta = first_order(t, 0.0, 0.2, 0.0, 0.9)  # less than MIN_RESPONSE_DEG = 1 deg
    assert M.MIN_RESPONSE_DEG == 1.0
    assert math.isnan(M.response_times(t, theta, 5.0, 1)[0])
    theta = first_order(t, 0.0, 0.2, 0.0, 1.2)
    assert not math.isnan(M.response_times(t, theta, 5.0, 1)[0])


def test_response_time_settled_angle_is_the_mean_of_the_last_half_second():
    assert M.SETTLE_WINDOW_S == 0.5 and M.RESPONSE_FRACTION == 0.9
    t = grid(5.0)
    theta = np.full_like(t, 10.0)
    theta[0] = 0.0
    theta[t >= 4.5 - 1e-9] = 20.0  # the joint moves again in the last 0.5 s: it "settles" at 20
    theta[(t > 0) & (t < 1.0)] = 10.0
    theta[(t >= 1.0) & (t < 4.5 - 1e-9)] = 18.5  # 90 % of 0 -> 20 is 18 deg: reached at t = 1.0 s
    (rt,) = M.response_times(t, theta, 5.0, 1)
    assert rt == pytest.approx(1.0, abs=1e-9)


def test_response_time_nan_for_a_step_without_samples_or_settle_window():
    t = grid(4.2)  # the run ends before the first step's settle window (4.5-5 s)
    assert math.isnan(M.response_times(t, first_order(t, 0, 0.2, 0, 10), 5.0, 1)[0])
    assert math.isnan(M.response_times(t, first_order(t, 0, 0.2, 0, 10), 5.0, 2)[1])


def test_response_time_of_a_ramp_against_its_settled_mean():
    # A ramp from 0 down to -10 deg over the step: the settled angle is the mean of the samples
    # in the last 0.5 s, and the 90 % point is where the ramp passes 0.9 of it.
    t = grid(5.0)
    theta = -2.0 * t
    settled = np.mean(theta[(t >= 4.5 - 1e-9) & (t < 5.0 - 1e-9)])  # -9.49 deg
    (rt,) = M.response_times(t, theta, 5.0, 1)
    assert rt == pytest.approx(first_sample_at_or_after(t, 0.9 * settled / -2.0), abs=1e-9)  # 4.28 s
    theta = np.where(t < 4.5 - 1e-9, 0.0, 10.0)  # moves only inside the settle window
    assert M.response_times(t, theta, 5.0, 1)[0] == pytest.approx(4.5, abs=1e-9)


# --- overshoot and settling time --------------------------------------------------------
def second_order(t, t0, level0, level1, zeta, wn):
    """The underdamped second-order step from level0 to level1 at t0: overshoot exp(-pi zeta/sqrt(1-zeta^2))."""
    s = np.clip(t - t0, 0, None)
    wd = wn * math.sqrt(1 - zeta**2)
    y = 1 - np.exp(-zeta * wn * s) * (np.cos(wd * s) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * s))
    return level0 + (level1 - level0) * y


def test_overshoot_of_an_underdamped_step_up_and_down():
    zeta, wn = 0.3, 8.0
    frac = math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2))  # 37.2 % for zeta = 0.3
    t = grid(10.0, dt=1e-4)
    theta = np.where(t < 5.0, second_order(t, 0.0, 0.0, 10.0, zeta, wn),
                     second_order(t, 5.0, 10.0, -20.0, zeta, wn))
    ref = np.where(t < 5.0, 10.0, -20.0)
    ov = M.overshoots_deg(t, theta, ref, 5.0, 2)
    assert ov[0] == pytest.approx(10.0 * frac, rel=1e-4)  # 3.72 deg past +10
    assert ov[1] == pytest.approx(30.0 * frac, rel=1e-4)  # 11.2 deg past -20, downwards


def test_no_overshoot_is_zero_and_a_shortfall_is_not_negative():
    t = grid(10.0)
    ref = np.where(t < 5.0, 10.0, 0.0)
    theta = np.where(t < 5.0, first_order(t, 0, 0.3, 0, 8.0), first_order(t, 5, 0.3, 8.0, 1.0))
    assert M.overshoots_deg(t, theta, ref, 5.0, 2) == [0.0, 0.0]


def test_overshoot_direction_is_that_of_the_reference_step():
    # A step down whose joint dips below the new level by 2 deg, then sits 3 deg ABOVE it:
    # sitting above is a shortfall for a step down, the overshoot is the dip.
    t = grid(10.0)
    ref = np.where(t < 5.0, 10.0, 0.0)
    theta = np.where(t < 5.0, 10.0, 3.0)
    theta[0] = 0.0
    theta[(t >= 6.0) & (t < 6.5)] = -2.0
    ov = M.overshoots_deg(t, theta, ref, 5.0, 2)
    assert ov == pytest.approx([0.0, 2.0])


def test_first_step_direction_comes_from_the_angle_at_the_start():
    t = grid(5.0)
    ref = np.full_like(t, -10.0)
    theta = np.where(t < 1.0, 0.0, -12.5)  # a first step down from 0 that goes 2.5 deg past -10
    assert M.overshoots_deg(t, theta, ref, 5.0, 1) == pytest.approx([2.5])
    assert math.isnan(M.overshoots_deg(t, ref.copy(), ref, 5.0, 1)[0])  # no change: no overshoot


def test_settling_time_within_one_adc_count():
    assert one_count_deg(SensorParams()) == BAND == 0.3515625  # 360 deg / 1024 counts (Section 4.1)
    tau = 0.3
    t = grid(5.0, dt=1e-3)
    theta = first_order(t, 0.0, tau, 0.0, 10.0)
    (ts,) = M.settle_to_final_s(t, theta, 5.0, 1, BAND)
    # |theta - 10| = 10 exp(-t/tau) <= band from t = tau ln(10 / band) = 1.004 s (the settled
    # angle is 10 deg within 10 e^-15 deg); on a 1 ms grid, the first sample after that
    expected = tau * math.log(10.0 / BAND)
    assert ts == pytest.approx(expected, abs=1e-3)
    assert ts >= expected
    (wide,) = M.settle_to_final_s(t, theta, 5.0, 1, 1.0)
    assert wide == pytest.approx(tau * math.log(10.0), abs=1e-3)


def test_settling_time_counts_the_last_exit_from_the_band():
    t = grid(10.0)
    theta = np.full_like(t, 20.0)
    theta[t < 0.5] = 0.0
    theta[(t >= 1.0) & (t < 1.2)] = 20.5  # leaves the band again (0.5 > 0.35 deg) until 1.2 s
    theta[(t >= 5.0)] = 20.0 - 0.3  # the second step: inside the band from its first sample
    ts = M.settle_to_final_s(t, theta, 5.0, 2, BAND)
    assert ts[0] == pytest.approx(1.2, abs=1e-9)
    assert ts[1] == 0.0


def test_settling_time_is_inf_if_it_never_settles():
    t = grid(5.0)
    theta = 10 + np.where(np.arange(t.size) % 2 == 0, 1.0, -1.0)  # ringing of +-1 deg to the end
    assert M.settle_to_final_s(t, theta, 5.0, 1, BAND) == [math.inf]
    assert math.isnan(M.settle_to_final_s(grid(4.0), grid(4.0), 5.0, 1, BAND)[0])  # no settle window


def test_step_metrics_collects_every_step_and_the_phase_means():
    period = 5.0
    levels = [10, 20, 30, 20]
    taus = [0.2, 0.3, 0.25, 0.35]  # e^(-4.5 s / tau) < 3e-6: each step settled by its last 0.5 s
    t = grid(period * len(levels))
    ref = np.array([levels[min(int(x // period), len(levels) - 1)] for x in t], float)
    short = [9, 19, 29, 21]  # each step settles 1 deg short of its level: no overshoot
    theta = staircase_trace(t, short, period, taus)
    phases = {"up": range(3), "down": range(3, 4)}
    out = M.step_metrics(t, theta, ref, period, phases, BAND)
    rts = [first_sample_at_or_after(t, tau * math.log(10)) for tau in taus]
    for k in range(4):
        assert out[f"response_time_step{k + 1}_s"] == pytest.approx(rts[k], abs=1e-9)
        assert out[f"overshoot_step{k + 1}_deg"] == 0.0
    assert out["response_time_mean_s"] == pytest.approx(np.mean(rts), abs=1e-9)
    assert out["response_time_up_s"] == pytest.approx(np.mean(rts[:3]), abs=1e-9)
    assert out["response_time_down_s"] == pytest.approx(rts[3], abs=1e-9)
    assert out["overshoot_mean_deg"] == 0.0
    # 9 deg exp(-t / 0.2) falls inside one count at 0.2 ln(9 / 0.352) = 0.648 s
    assert out["settle_to_final_step1_s"] == pytest.approx(0.2 * math.log(9 / BAND), abs=DT)
    settle = [out[f"settle_to_final_step{k + 1}_s"] for k in range(4)]
    assert out["settle_to_final_mean_s"] == pytest.approx(np.mean(settle))
    assert out["settle_to_final_max_s"] == max(settle)
    # 1 deg short of every level for ever: never within one count of the reference
    assert out["settle_to_ref_max_s"] == out["settle_to_ref_mean_s"] == math.inf
    assert out["rmse_deg"] == pytest.approx(M.tracking_metrics(t, theta, ref)["rmse_deg"])


def test_step_metrics_overshoot_mean_skips_steps_without_one():
    t = grid(10.0)
    ref = np.where(t < 5.0, 10.0, 0.0)
    theta = np.where(t < 5.0, 12.0, -1.0)  # 2 deg past +10, then 1 deg past 0 downwards
    theta[0] = 0.0
    out = M.step_metrics(t, theta, ref, 5.0, {"all": range(2)}, BAND)
    assert out["overshoot_step1_deg"] == 2.0 and out["overshoot_step2_deg"] == 1.0
    assert out["overshoot_mean_deg"] == 1.5


def test_step_metrics_counts_only_complete_steps():
    t = grid(12.0)  # 2 complete 5 s steps and part of a third
    ref = np.where(t < 5, 10.0, np.where(t < 10, 20.0, 30.0))
    theta = ref - 1.0
    theta[0] = 0.0
    out = M.step_metrics(t, theta, ref, 5.0, {"all": range(3)}, BAND)
    assert "response_time_step2_s" in out and "response_time_step3_s" not in out
    assert "overshoot_step3_deg" not in out and "settle_to_final_step3_s" not in out


# --- electrical energy ------------------------------------------------------------------
# Table 2: R_0 = 12.2 ohm/m, l = 80 mm, two wires per side in series on Section 4.1's 4.5 V, so
# each wire sees V = duty 4.5 / 2 (Eq. 19) and heats with V^2 / R_0 l (Eq. 9).
R_WIRE = 12.2 * 0.08
FULL_SIDE_W = 2 * (4.5 / 2) ** 2 / R_WIRE  # one side at duty 1: 10.37 W


def test_energy_from_duties_by_hand():
    p = JointParams()
    t = grid(3.0)
    left = np.where(t < 2.0 - 1e-9, 1.0, 0.0)  # the open-loop pulse: full duty for 2 s
    right = np.full_like(t, 0.5)  # the pins carry analogWrite(128): 128/255
    e = M.electrical_energy_j(t, left, right, p)
    assert e == pytest.approx((1.0 * 2.0 + (128 / 255) ** 2 * 3.0) * FULL_SIDE_W, rel=1e-9)  # Eq. 19: duty^2


def test_energy_counts_the_duty_the_pins_carry():
    """A commanded duty between two PWM levels heats like the level the plant applies."""
    p = JointParams()
    t = grid(1.0)
    commanded = np.full_like(t, 0.3)  # between 76/255 and 77/255
    applied = np.full_like(t, round(0.3 * 255) / 255)
    zero = np.zeros_like(t)
    assert M.electrical_energy_j(t, commanded, zero, p) == M.electrical_energy_j(t, applied, zero, p)
    coarse = p.with_overrides({"drive.pwm_levels": 3})  # 0.3 -> level 1 of 3
    assert M.electrical_energy_j(t, commanded, zero, coarse) == pytest.approx(
        (1 / 3) ** 2 * FULL_SIDE_W * (t[-1] - t[0]), rel=1e-9)


def test_energy_holds_each_duty_until_the_next_sample():
    p = JointParams()
    t = np.array([0.0, 0.5, 2.0])
    e = M.electrical_energy_j(t, np.array([1.0, 0.0, 1.0]), np.zeros(3), p)
    assert e == pytest.approx(0.5 * FULL_SIDE_W)  # the last duty lasts 0 s
    assert M.electrical_energy_j(t[:1], np.ones(1), np.ones(1), p) == 0.0


def test_energy_follows_the_drive_parameters_and_wiring():
    base = JointParams()
    t = grid(1.0)
    d = np.full_like(t, 0.6)  # a PWM level: analogWrite(153)
    e_series = M.electrical_energy_j(t, d, d, base)
    assert e_series == pytest.approx(2 * 0.36 * FULL_SIDE_W, rel=1e-9)
    parallel = base.with_overrides({"wire.wiring": "parallel"})  # each wire sees all 4.5 V
    assert M.electrical_energy_j(t, d, d, parallel) == pytest.approx(4 * e_series)
    hot = base.with_overrides({"drive.supply_voltage_v": 9.0})
    assert M.electrical_energy_j(t, d, d, hot) == pytest.approx(4 * e_series)
    pwm = base.with_overrides({"drive.power_model": "pwm"})  # duty V^2 / R instead of (duty V)^2 / R
    assert M.electrical_energy_j(t, d, d, pwm) == pytest.approx(e_series / 0.6)
    lossy = base.with_overrides({"drive.efficiency": 0.8})
    assert M.electrical_energy_j(t, d, d, lossy) == pytest.approx(0.8 * e_series, rel=1e-12)
    assert M.electrical_energy_j(t, d * 3, -d, base) == pytest.approx(FULL_SIDE_W * 1.0)  # 1.5 -> 1, -0.5 -> 0, 1 s


# --- open loop --------------------------------------------------------------------------
def test_open_loop_peak_its_time_and_the_final_angle():
    t = grid(15.0)
    theta = np.where(t < 3.0, 30.0 * np.sin(np.pi * t / 6.0), 30.0 * np.exp(-(t - 3.0)))
    theta[-1] = 0.25
    out = M.open_loop_metrics(t, theta, 2.0)
    assert out["peak_angle_deg"] == pytest.approx(30.0, abs=1e-9)
    assert out["time_of_peak_s"] == pytest.approx(3.0, abs=1e-9)
    assert out["final_angle_deg"] == 0.25
    assert out["angle_at_power_off_deg"] == pytest.approx(30.0 * math.sin(np.pi / 3), abs=1e-9)


def test_open_loop_angle_at_power_off_is_interpolated_between_samples():
    t = np.array([0.0, 1.0, 3.0, 4.0])
    out = M.open_loop_metrics(t, np.array([0.0, 10.0, 30.0, -5.0]), 2.5)
    assert out["angle_at_power_off_deg"] == pytest.approx(25.0)
    assert out["peak_angle_deg"] == 30.0 and out["time_of_peak_s"] == 3.0 and out["final_angle_deg"] == -5.0


# --- the edges of the step windows (each found by a surviving mutant, issue 14) ------------
EXACT_DT = 0.25  # a binary fraction: sample times land exactly on 4.5 s, 5 s, ...


def test_the_sample_at_the_next_step_belongs_to_the_next_step():
    # The sample at t = 5 s is the second step's first: an outlier there must not enter the first
    # step's settled angle, overshoot or settling.
    t = grid(10.0, dt=EXACT_DT)
    theta = np.where(t < 5.0, 10.0, 100.0)
    theta[0] = 0.0
    ref = np.where(t < 5.0, 10.0, -10.0)
    assert M.response_times(t, theta, 5.0, 1) == [EXACT_DT]
    assert M.overshoots_deg(t, theta, ref, 5.0, 1) == [0.0]
    assert M.settle_to_final_s(t, theta, 5.0, 1, BAND) == [EXACT_DT]


def test_the_settle_window_includes_its_first_sample():
    # Samples at 4.5 s (20 deg) and 4.75 s (10 deg): the settled angle is their mean, 15 deg.
    t = grid(5.0, dt=EXACT_DT)
    theta = np.full_like(t, 10.0)
    theta[0], theta[t == 4.5] = 0.0, 20.0
    assert M.response_times(t, theta, 5.0, 1) == [4.5]  # 90 % of 15 deg = 13.5 deg: only at 4.5 s
    assert M.settle_to_final_s(t, theta, 5.0, 1, BAND) == [math.inf]  # 5 deg off 15 at the last sample


def test_response_time_threshold_and_minimum_step_are_inclusive():
    t = grid(5.0, dt=EXACT_DT)
    theta = np.full_like(t, 10.0)
    theta[0], theta[1] = 0.0, 9.0  # exactly 90 % of 0 -> 10 at 0.25 s
    assert M.response_times(t, theta, 5.0, 1) == [EXACT_DT]
    theta = np.full_like(t, 1.0)
    theta[0] = 0.0  # a step of exactly MIN_RESPONSE_DEG = 1 deg still has a response time
    assert M.response_times(t, theta, 5.0, 1) == [EXACT_DT]


def test_settling_band_is_inclusive():
    t = grid(5.0, dt=EXACT_DT)
    theta = np.full_like(t, 10.0)
    theta[0] = 0.0
    theta[(t > 0) & (t <= 2.0)] = 10.0 + BAND  # exactly one count off: inside
    assert M.settle_to_final_s(t, theta, 5.0, 1, BAND) == [EXACT_DT]


def test_settling_time_of_a_later_step_is_from_that_step():
    t = grid(15.0, dt=EXACT_DT)
    theta = np.where(t < 5.0, 10.0, np.where(t < 11.0, 0.0, -10.0))
    theta[(t >= 5.0) & (t < 6.0)] = 5.0  # the second step (5-10 s) settles at 6 s: 1 s after it
    theta[(t >= 10.0) & (t < 10.5)] = 2.0  # the third (10-15 s) leaves its band last at 10.75 s
    theta[0] = 0.0
    assert M.settle_to_final_s(t, theta, 5.0, 3, BAND) == [EXACT_DT, 1.0, 1.0]


def test_a_recording_that_starts_late_or_has_a_gap():
    # No samples for the first step (a recording cut at the front), a gap over the second step's
    # settle window: those steps are NaN and the later ones still computed.
    t = grid(15.0)
    keep = (t >= 5.0 - 1e-9) & ~((t >= 9.5 - 1e-9) & (t < 10.0 - 1e-9))
    t = t[keep]
    ref = np.where(t < 10.0, 10.0, 20.0)
    theta = first_order(t, 10.0, 0.2, 10.0, 21.0)
    rts, ov, st = (M.response_times(t, theta, 5.0, 3), M.overshoots_deg(t, theta, ref, 5.0, 3),
                   M.settle_to_final_s(t, theta, 5.0, 3, BAND))
    for values in (rts, st):
        assert len(values) == 3 and math.isnan(values[0]) and math.isnan(values[1])
    assert rts[2] == pytest.approx(first_sample_at_or_after(t, 10.0 + 0.2 * math.log(10)) - 10.0, abs=1e-9)
    assert math.isnan(ov[0]) and ov[2] == pytest.approx(1.0, abs=1e-6)


def test_overshoot_on_one_sample_per_step():
    # A coarse recording: one sample per step (t = 0, 5, 10, 15). Each step's direction is from the
    # previous sample's reference; the first from the angle at t = 0.
    t = np.array([0.0, 5.0, 10.0, 15.0])
    ref = np.array([10.0, -10.0, -10.0, 20.0])
    theta = np.array([12.0, -13.0, -11.0, 21.0])
    ov = M.overshoots_deg(t, theta, ref, 5.0, 4)
    # step 1: from theta(0) = 12 to 10 is a step down, and 12 is 2 deg on the near side: 0
    assert ov[0] == 0.0
    assert ov[1] == 3.0  # -10 from 10: down; -13 is 3 deg past
    assert math.isnan(ov[2])  # the reference did not change
    assert ov[3] == 1.0  # 20 from -10: up; 21 is 1 past


def test_step_metrics_ignore_steps_past_the_phases_and_incomplete_steps():
    t = grid(15.0)
    ref = np.where(t < 5, 10.0, np.where(t < 10, 20.0, 30.0))
    theta = ref - 1.0
    theta[0] = 0.0
    out = M.step_metrics(t, theta, ref, 5.0, {"a": range(2)}, BAND)  # 3 complete steps, phases cover 2
    assert "response_time_step2_s" in out and "response_time_step3_s" not in out
    out = M.step_metrics(t[t <= 9.0 + 1e-9], theta[t <= 9.0 + 1e-9], ref[t <= 9.0 + 1e-9], 5.0, {"a": range(3)}, BAND)
    assert "response_time_step1_s" in out and "response_time_step2_s" not in out  # 9 s: one complete step


def test_metrics_of_steps_without_a_response_raise_no_warning():
    import warnings

    t = grid(10.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # np.mean of nothing would warn "Mean of empty slice"
        out = M.step_metrics(t, np.zeros_like(t), np.zeros_like(t), 5.0, {"a": range(2)}, BAND)
    assert math.isnan(out["response_time_mean_s"]) and math.isnan(out["overshoot_mean_deg"])


def test_a_lost_sample_gives_nan_not_an_error():
    t = grid(5.0)
    theta = first_order(t, 0.0, 0.2, 0.0, 10.0)
    theta[t >= 4.8] = np.nan  # a NaN inside the settle window
    assert math.isnan(M.response_times(t, theta, 5.0, 1)[0])


def test_energy_clips_each_side_and_needs_two_samples():
    p = JointParams().with_overrides({"drive.power_model": "pwm"})
    full = FULL_SIDE_W
    t = np.array([0.0, 1.0])
    assert M.electrical_energy_j(t, [1.0, 1.0], [0.0, 0.0], p) == pytest.approx(full)  # two samples: 1 s
    assert M.electrical_energy_j(t, [-1.0, 0.0], [2.0, 0.0], p) == pytest.approx(full)  # -1 -> 0, 2 -> 1
    assert M.electrical_energy_j(t, [0.6, 0.0], [-3.0, 0.0], p) == pytest.approx(0.6 * full)


# --- the staircase's control metrics: overshoot max, settling to the reference, hold ripple ---
# (every number below is worked out from the trace by hand)
T = np.round(np.arange(0, 10.0 + 1e-9, 0.01), 10)


def steps(t, theta, ref, period, band=BAND):
    """step_metrics over every complete step (one phase that covers them all)."""
    return M.step_metrics(t, theta, ref, period, {"all": range(100)}, band)


def _staircase(levels, period=5.0):
    return np.array([levels[min(int(t // period), len(levels) - 1)] for t in T])


def _grid(t_end, dt=0.01):
    return np.round(np.arange(0.0, t_end + 1e-9, dt), 10)


def test_overshoot_settling_and_ripple_of_a_built_response():
    ref = _staircase([10.0, 20.0])
    theta = np.zeros_like(T)
    # step 1: 0 -> 10 deg, first order with 0.2 s, plus a 1.5 deg bump at t = 1 s decaying by 2 s
    s1 = T < 5
    theta[s1] = 10 * (1 - np.exp(-T[s1] / 0.2)) + 1.5 * np.exp(-((T[s1] - 1.0) / 0.3) ** 2)
    # step 2: 10 -> 20 deg, reaches 20 in 0.5 s, then a 1.5 deg peak-to-peak oscillation for ever (> 3 counts)
    s2 = ~s1
    tt = T[s2] - 5
    theta[s2] = 10 + 10 * np.minimum(tt / 0.5, 1.0) + 0.75 * np.sin(2 * math.pi * 2 * tt) * (tt > 0.5)
    m = steps(T, theta, ref, 5.0)
    # the bump on the nearly settled first step (1.5 - 10 e^-5 at t = 1 s) beats step 2's 0.75
    assert m["overshoot_max_deg"] == pytest.approx(1.5 - 10 * math.exp(-5), abs=0.005)
    assert m["overshoot_step2_deg"] == pytest.approx(0.75, abs=0.01)
    assert m["limit_cycle"] == 1.0 and m["hold_ripple_max_deg"] == pytest.approx(1.5, abs=0.01)
    # step 2 rings until the end of its hold (the sine's zero crossing at 9.97 s is its last time inside)
    assert m["settle_to_ref_step2_s"] == pytest.approx(4.97) and m["settle_to_final_step2_s"] > 4.9
    assert m["settle_to_ref_max_s"] == m["settle_to_ref_step2_s"]
    # step 1 alone: within 0.352 deg once the bump has gone (1.5 exp(-x^2) < 0.35 at |x| > 1.2, t > 1.36 s)
    first = T <= 5.0  # up to and including t = 5 s: one complete step
    m1 = steps(T[first], theta[first], ref[first], 5.0)
    assert 1.3 < m1["settle_to_ref_max_s"] < 1.45
    # to its settled angle (10 - 10 e^-22.5, the same within 1e-9): the same time
    assert m1["settle_to_final_step1_s"] == m1["settle_to_ref_step1_s"]
    assert m1["limit_cycle"] == 0.0


def test_settling_to_the_reference_and_to_the_final_angle_differ_by_the_offset():
    """P control leaves an offset: 2 deg short of 10 deg, settling by 9 - 8 exp(-t / 0.2) ...
    never within a count of the reference, within a count of 8 deg from 0.2 ln(8 / band) s."""
    t = _grid(5.0)
    ref = np.full_like(t, 10.0)
    theta = 8.0 * (1 - np.exp(-t / 0.2))
    m = steps(t, theta, ref, 5.0)
    assert m["settle_to_ref_step1_s"] == math.inf
    expected = 0.2 * math.log(8.0 / BAND)  # 0.625 s
    assert m["settle_to_final_step1_s"] == pytest.approx(expected, abs=0.01) and m["settle_to_final_step1_s"] >= expected
    assert m["overshoot_step1_deg"] == 0.0


def test_a_step_down_overshoots_downwards():
    ref = _staircase([0.0, -10.0])
    theta = np.where(T < 5, 0.0, -10 - 0.8 * np.exp(-((T - 5.5) / 0.2) ** 2))
    m = steps(T, theta, ref, 5.0)
    assert m["overshoot_max_deg"] == pytest.approx(0.8, abs=0.01)
    assert math.isnan(m["overshoot_step1_deg"])  # 0 from the angle 0 at the start: no step, no direction


def test_overshoot_direction_settling_and_hold_of_three_built_steps():
    """Levels 0, 10, 5 deg held 3 s each; the hold is each step's last 2 s (t >= t1 - 2)."""
    t = _grid(9.0)
    ref = np.select([t < 3, t < 6], [0.0, 10.0], 5.0)
    theta = ref.copy()
    # step 0 (level 0 from 0: no direction): a wiggle of -0.2/+0.1 deg before its hold, within the band
    theta[(t >= 0.5) & (t < 0.6)] = -0.2
    theta[(t >= 0.7) & (t < 0.8)] = 0.1
    # step 1 (0 -> 10, up): 2 deg short until 3.29 s, 10.3 deg at 3.5 s (inside the band), a
    # 0.2 deg blip on the hold's first sample (4.00 s)
    theta[(t >= 3.0) & (t < 3.295)] = 8.0
    theta[t == 3.5] = 10.3
    theta[t == 4.0] = 10.2
    # step 2 (10 -> 5, down): still at 10 on its first sample, 4.6 (0.4 deg past 5) until 6.49 s
    theta[t == 6.0] = 10.0
    theta[(t > 6.0) & (t < 6.495)] = 4.6
    m = steps(t, theta, ref, 3.0)
    # overshoot: undefined (no direction), 0.3 up, 0.4 down (not the 5 deg above 5 of its first sample)
    assert math.isnan(m["overshoot_step1_deg"])
    assert m["overshoot_max_deg"] == pytest.approx(0.4, abs=1e-9)
    assert m["overshoot_mean_deg"] == pytest.approx((0.3 + 0.4) / 2, abs=1e-9)
    # within one count: step 0 at once, step 1 from 3.30 s, step 2 from 6.50 s (from each step's start)
    assert m["settle_to_ref_max_s"] == pytest.approx(0.50, abs=1e-9)
    assert m["settle_to_ref_mean_s"] == pytest.approx((0.0 + 0.30 + 0.50) / 3, abs=1e-9)
    assert m["hold_ripple_max_deg"] == pytest.approx(0.2, abs=1e-9)  # the blip at 4.00 s
    assert m["limit_cycle"] == 0.0


def test_a_partial_last_step_is_left_out_and_a_step_of_two_samples_counts():
    """Four samples a second, 0.5 s steps 0, 2, 2, -3 deg; the record stops inside the fourth step."""
    t = np.arange(8) * 0.25  # 0 .. 1.75 s
    ref = np.array([0, 0, 2, 2, 2, 2, -3, -3], float)
    theta = np.array([0, 0, 0, 2.5, 2.5, 2.0, 2.0, -4.0])
    m = steps(t, theta, ref, 0.5)
    # step 1: 0.5 past 2 and still outside the band on its last sample; steps 0 and 2: no direction
    # (0 from 0, 2 -> 2); the fourth step (1.5-1.75 s, 1 deg past -3) is incomplete
    assert m["overshoot_max_deg"] == pytest.approx(0.5) and m["overshoot_mean_deg"] == pytest.approx(0.5)
    assert m["settle_to_ref_max_s"] == math.inf and m["settle_to_ref_mean_s"] == math.inf
    assert m["settle_to_ref_step3_s"] == 0.25 and "settle_to_ref_step4_s" not in m  # in the band from 1.25 s
    assert m["hold_ripple_max_deg"] == pytest.approx(2.5) and m["limit_cycle"] == 1.0  # hold = whole step
    # the same three steps without the partial one (the tracking metrics are of every sample)
    per_step = lambda d: {k: v for k, v in d.items() if k not in M.tracking_metrics(t, theta, ref)}
    np.testing.assert_equal(per_step(steps(t[:7], theta[:7], ref[:7], 0.5)), per_step(m))


def test_a_step_that_never_settles_is_infinite():
    t = _grid(2.0)
    ref = np.where(t < 1.0, 0.0, 5.0)
    theta = np.where(t < 1.0, 0.0, 4.0)  # 1 deg short for the whole second step
    m = steps(t, theta, ref, 1.0)
    assert m["settle_to_ref_max_s"] == math.inf and m["settle_to_ref_step1_s"] == 0.0
    assert m["settle_to_final_step2_s"] == 0.0  # it sits still: settled at once, at its own angle
    assert m["overshoot_max_deg"] == 0.0


def test_dropped_samples_and_a_late_start():
    """A log that starts at 0.9 s and lost frames: the level before a step is the previous sample's."""
    t = np.array([0.9, 1.0, 1.5, 2.5, 3.0, 3.5, 4.0])
    ref = np.array([0.0, 10, 10, 20, 15, 15, 15])
    theta = np.array([0.0, 0.0, 10.5, 20.0, 20.0, 14.5, 15.0])
    m = steps(t, theta, ref, 1.0)
    # step 0: no direction (0 from the angle 0); step 1: 0 -> 10 up, 0.5 past; step 2 (one sample,
    # 10 -> 20 up, at 20): 0; step 3: 20 -> 15 down, 0.5 past (not the 5 deg above 15 of its first sample)
    assert [m[f"overshoot_step{k}_deg"] for k in (2, 3, 4)] == pytest.approx([0.5, 0.0, 0.5])
    assert m["overshoot_max_deg"] == pytest.approx(0.5) and m["overshoot_mean_deg"] == pytest.approx(1 / 3)
    # steps 1 and 3 are outside the band on their last sample
    assert m["settle_to_ref_step2_s"] == m["settle_to_ref_step4_s"] == m["settle_to_ref_max_s"] == math.inf


def test_a_step_without_samples_in_its_hold_has_no_ripple():
    t = np.array([0.0, 0.5, 1.0, 4.0])  # a 4 s step sampled only in its first second
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "All-NaN slice" either
        m = steps(t, np.zeros(4), np.zeros(4), 4.0)
    assert math.isnan(m["hold_ripple_max_deg"]) and m["limit_cycle"] == 0.0
    assert m["settle_to_ref_max_s"] == 0.0


def test_the_band_and_the_limit_cycle_threshold_are_inclusive():
    t = _grid(1.0)
    zero = np.zeros_like(t)
    for edge in (BAND, BAND + 1e-9):  # exactly one count (and the 1e-9 slack) is inside
        theta = zero.copy()
        theta[t == 0.5] = edge
        assert steps(t, theta, zero, 1.0)["settle_to_ref_max_s"] == 0.0
    theta[t == 0.5] = BAND + 1e-6
    assert steps(t, theta, zero, 1.0)["settle_to_ref_max_s"] == pytest.approx(0.51)
    for ripple in (3 * BAND, 3 * BAND + 1e-9):  # exactly three counts: not a cycle
        theta = zero.copy()
        theta[t >= 0.5] = ripple
        m = steps(t, theta, zero, 1.0)
        assert m["hold_ripple_max_deg"] == ripple and m["limit_cycle"] == 0.0
    theta[t >= 0.5] = 3 * BAND + 1e-6
    assert steps(t, theta, zero, 1.0)["limit_cycle"] == 1.0


def test_the_band_is_one_count_of_the_runs_sensor():
    """0.2 deg off the reference: inside one 10-bit count (0.352 deg), outside one 12-bit count
    (360 / 4096 = 0.088 deg), inside one count of a 2-turn encoder at 10 bits (0.703 deg)."""
    from smajoint_mj.experiments.loop import Recording
    from smajoint_mj.experiments.paper import STEP_LEVELS_DEG, STEP_PERIOD_S, compute_metrics, staircase

    t = _grid(STEP_PERIOD_S * len(STEP_LEVELS_DEG))
    ref = np.array([staircase(x) for x in t])
    theta = ref - 0.2
    theta[0] = 0.0
    rec = Recording({"time_s": t, "theta_deg": theta, "theta_ref_deg": ref})
    ten = compute_metrics("step", rec, None, JointParams())
    twelve = compute_metrics("step", rec, None, JointParams().with_overrides({"sensor.adc_bits": 12}))
    wide = compute_metrics("step", rec, None, JointParams().with_overrides({"sensor.encoder_range_deg": 720.0}))
    assert one_count_deg(JointParams().with_overrides({"sensor.adc_bits": 12}).sensor) == 360 / 4096
    assert ten["settle_to_ref_max_s"] == 0.01 and ten["settle_to_ref_step2_s"] == 0.0  # the first sample is 0
    assert twelve["settle_to_ref_max_s"] == twelve["settle_to_ref_step2_s"] == math.inf
    assert wide["settle_to_ref_max_s"] == 0.01
    # the limit cycle's three counts move with it: a 0.5 deg ripple is one at 12 bits only
    theta[t % STEP_PERIOD_S >= 4.0] += np.where(np.arange(np.sum(t % STEP_PERIOD_S >= 4.0)) % 2, 0.5, 0.0)
    rec = Recording({"time_s": t, "theta_deg": theta, "theta_ref_deg": ref})
    assert compute_metrics("step", rec, None, JointParams())["limit_cycle"] == 0.0
    assert compute_metrics("step", rec, None, JointParams().with_overrides({"sensor.adc_bits": 12}))["limit_cycle"] == 1.0


def test_a_record_shorter_than_one_step_gives_nan_quietly():
    t = _grid(0.5)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "mean of empty slice" on a short run
        m = steps(t, np.zeros_like(t), np.zeros_like(t), 1.0)
    assert all(math.isnan(m[k]) for k in ("overshoot_max_deg", "overshoot_mean_deg", "settle_to_ref_max_s",
                                          "settle_to_ref_mean_s", "settle_to_final_mean_s", "hold_ripple_max_deg"))
    assert m["limit_cycle"] == 0.0


# --- the wires' metrics, and one key per definition ----------------------------------------

def _record(t, err, temp_left, temp_right, stress_left=None, stress_right=None):
    ref = np.where(t < 2.0, 10.0, 20.0)
    return {"time_s": t, "theta_ref_deg": ref, "theta_deg": ref - err, "temp_left_c": temp_left,
            "temp_right_c": temp_right, "duty_left": np.full_like(t, 0.5), "duty_right": np.zeros_like(t),
            "stress_left_mpa": np.full_like(t, 100.0) if stress_left is None else stress_left,
            "stress_right_mpa": np.full_like(t, 90.0) if stress_right is None else stress_right}


def test_tracking_and_wire_metrics_of_a_built_run():
    t = _grid(4.0)  # 401 samples, 200 before the 2 s cold start
    err = np.where(t < 2.0, 2.0, -1.0)
    err[t == 2.0] = -1.5  # the sample at 2 s is the first after the cold start
    hot_left = np.where(t == 1.0, 130.0, 60.0)
    rec = _record(t, err, hot_left, np.full_like(t, 120.0))
    p = JointParams()
    m = M.tracking_metrics(rec["time_s"], rec["theta_deg"], rec["theta_ref_deg"])
    assert m["rmse_deg"] == pytest.approx(math.sqrt((200 * 4.0 + 200 * 1.0 + 2.25) / 401), rel=1e-12)
    assert m["rmse_after_start_deg"] == pytest.approx(math.sqrt((200 * 1.0 + 2.25) / 201), rel=1e-12)
    assert m["peak_abs_error_after_start_deg"] == 1.5
    w = M.wire_metrics(rec, p)
    assert w["peak_temp_c"] == 130.0
    assert M.wire_metrics(_record(t, err, np.full_like(t, 60.0), hot_left + 5), p)["peak_temp_c"] == 135.0
    assert w["peak_stress_mpa"] == 100.0  # the left bundle's, the higher
    peak_right = np.where(t == 3.0, 320.0, 50.0)
    assert M.wire_metrics(_record(t, err, hot_left, hot_left, stress_right=peak_right), p)["peak_stress_mpa"] == 320.0
    # series, 2.25 V per wire at duty 0.5 (the pins carry 128/255) on the left only, held 4.00 s
    # (the last sample adds nothing)
    assert w["energy_j"] == pytest.approx(2 * (128 / 255 * 2.25) ** 2 / R_WIRE * 4.0, rel=1e-9)
    assert set(m).isdisjoint(w)


def test_a_metric_computed_twice_is_refused():
    assert M.combine({"a": 1.0}, {"b": 2.0}) == {"a": 1.0, "b": 2.0}
    with pytest.raises(ValueError, match="'a' computed twice"):
        M.combine({"a": 1.0}, {"b": 2.0, "a": 1.0})


def test_a_run_inside_the_cold_start_has_no_after_start_metrics():
    t = _grid(1.5)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "mean of empty slice" either
        m = M.tracking_metrics(t, np.zeros_like(t), np.ones_like(t))
    assert m["rmse_deg"] == pytest.approx(1.0)
    assert "rmse_after_start_deg" not in m and "peak_abs_error_after_start_deg" not in m


def test_never_settled_and_undefined_through_the_outputs(tmp_path, capsys):
    """summary.json: inf as "inf", NaN as null; the terminal: "never" and "undefined"."""
    import json

    from smajoint_mj.cli.common import print_metrics
    from smajoint_mj.experiments.loop import Recording
    from smajoint_mj.experiments.paper import RunResult
    from smajoint_mj.io.output import json_safe, write_summary

    run = RunResult("step", Recording({"time_s": np.zeros(1)}),
                    {"settle_to_ref_max_s": math.inf, "overshoot_mean_deg": math.nan, "rmse_deg": 1.25}, {})
    write_summary(run, tmp_path / "summary.json")
    metrics = json.loads((tmp_path / "summary.json").read_text())["metrics"]
    assert metrics == {"settle_to_ref_max_s": "inf", "overshoot_mean_deg": None, "rmse_deg": 1.25}
    assert json_safe({"a": [-math.inf, 2.0]}) == {"a": ["-inf", 2.0]}
    print_metrics(run)
    lines = {line.split()[0]: line.split()[1] for line in capsys.readouterr().out.splitlines()[2:]}
    assert lines == {"settle_to_ref_max_s": "never", "overshoot_mean_deg": "undefined", "rmse_deg": "1.250"}


def test_update_time_replays_the_run_through_fresh_controllers():
    from controllers.pi import DifferentialPI

    made = []

    def make():
        made.append(DifferentialPI(0.5, 0.2))
        return made[-1]

    ref = np.array([0.0, 2.0, 2.0, 5.0, 5.0, -1.0])
    theta = np.array([0.0, 0.1, 0.5, 1.0, 3.0, 2.0])
    out = M.update_time_us(make, ref, theta, 0.01, repeat=4)
    assert len(made) == 4  # a fresh controller per replay
    replay = DifferentialPI(0.5, 0.2)
    for r, th in zip(ref, theta):
        replay.update(float(r), float(th), 0.01)
    for c in made:  # each one saw every tick, in order, at the run's period
        assert c.integral == pytest.approx(replay.integral, rel=1e-12) and c.output == replay.output
    assert set(out) == {"median_us", "max_us"}
    assert 0 < out["median_us"] <= out["max_us"]  # a wall time, us
