"""The run metrics on hand-made signals whose answers are known in closed form.

Every number the paper table, the controller comparison and the identification targets
report comes from these functions, so each is checked here against an independent
computation, including at its boundaries (the cold-start window, the sample a step starts on).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from smajoint_mj.core import metrics as M
from smajoint_mj.core.params import JointParams

DT = 0.01  # the control period (params.control.period_s): the metrics see one sample per tick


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
    assert M.SETTLING_BAND_DEG == pytest.approx(0.3515625)  # 360 deg / 1024 counts (Section 4.1)
    tau = 0.3
    t = grid(5.0, dt=1e-3)
    theta = first_order(t, 0.0, tau, 0.0, 10.0)
    (ts,) = M.settling_times(t, theta, 5.0, 1)
    # |theta - 10| = 10 exp(-t/tau) <= band from t = tau ln(10 / band) = 1.004 s (the settled
    # angle is 10 deg within 10 e^-15 deg); on a 1 ms grid, the first sample after that
    expected = tau * math.log(10.0 / M.SETTLING_BAND_DEG)
    assert ts == pytest.approx(expected, abs=1e-3)
    assert ts >= expected
    (wide,) = M.settling_times(t, theta, 5.0, 1, band_deg=1.0)
    assert wide == pytest.approx(tau * math.log(10.0), abs=1e-3)


def test_settling_time_counts_the_last_exit_from_the_band():
    t = grid(10.0)
    theta = np.full_like(t, 20.0)
    theta[t < 0.5] = 0.0
    theta[(t >= 1.0) & (t < 1.2)] = 20.5  # leaves the band again (0.5 > 0.35 deg) until 1.2 s
    theta[(t >= 5.0)] = 20.0 - 0.3  # the second step: inside the band from its first sample
    ts = M.settling_times(t, theta, 5.0, 2)
    assert ts[0] == pytest.approx(1.2, abs=1e-9)
    assert ts[1] == 0.0


def test_settling_time_nan_if_it_never_settles():
    t = grid(5.0)
    theta = 10 + np.where(np.arange(t.size) % 2 == 0, 1.0, -1.0)  # ringing of +-1 deg to the end
    assert math.isnan(M.settling_times(t, theta, 5.0, 1)[0])
    assert math.isnan(M.settling_times(grid(4.0), grid(4.0), 5.0, 1)[0])  # no settle window


def test_step_metrics_collects_every_step_and_the_phase_means():
    period = 5.0
    levels = [10, 20, 30, 20]
    taus = [0.2, 0.3, 0.25, 0.35]  # e^(-4.5 s / tau) < 3e-6: each step settled by its last 0.5 s
    t = grid(period * len(levels))
    ref = np.array([levels[min(int(x // period), len(levels) - 1)] for x in t], float)
    short = [9, 19, 29, 21]  # each step settles 1 deg short of its level: no overshoot
    theta = staircase_trace(t, short, period, taus)
    phases = {"up": range(3), "down": range(3, 4)}
    out = M.step_metrics(t, theta, ref, period, phases)
    rts = [first_sample_at_or_after(t, tau * math.log(10)) for tau in taus]
    for k in range(4):
        assert out[f"response_time_step{k + 1}_s"] == pytest.approx(rts[k], abs=1e-9)
        assert out[f"overshoot_step{k + 1}_deg"] == 0.0
    assert out["response_time_mean_s"] == pytest.approx(np.mean(rts), abs=1e-9)
    assert out["response_time_up_s"] == pytest.approx(np.mean(rts[:3]), abs=1e-9)
    assert out["response_time_down_s"] == pytest.approx(rts[3], abs=1e-9)
    assert out["overshoot_mean_deg"] == 0.0
    # 9 deg exp(-t / 0.2) falls inside one count at 0.2 ln(9 / 0.352) = 0.648 s
    assert out["settling_time_step1_s"] == pytest.approx(0.2 * math.log(9 / M.SETTLING_BAND_DEG), abs=DT)
    settle = [out[f"settling_time_step{k + 1}_s"] for k in range(4)]
    assert out["settling_time_mean_s"] == pytest.approx(np.mean(settle))
    assert out["rmse_deg"] == pytest.approx(M.tracking_metrics(t, theta, ref)["rmse_deg"])


def test_step_metrics_overshoot_mean_skips_steps_without_one():
    t = grid(10.0)
    ref = np.where(t < 5.0, 10.0, 0.0)
    theta = np.where(t < 5.0, 12.0, -1.0)  # 2 deg past +10, then 1 deg past 0 downwards
    theta[0] = 0.0
    out = M.step_metrics(t, theta, ref, 5.0, {"all": range(2)})
    assert out["overshoot_step1_deg"] == 2.0 and out["overshoot_step2_deg"] == 1.0
    assert out["overshoot_mean_deg"] == 1.5


def test_step_metrics_counts_only_complete_steps():
    t = grid(12.0)  # 2 complete 5 s steps and part of a third
    ref = np.where(t < 5, 10.0, np.where(t < 10, 20.0, 30.0))
    theta = ref - 1.0
    theta[0] = 0.0
    out = M.step_metrics(t, theta, ref, 5.0, {"all": range(3)})
    assert "response_time_step2_s" in out and "response_time_step3_s" not in out
    assert "overshoot_step3_deg" not in out and "settling_time_step3_s" not in out


# --- electrical energy ------------------------------------------------------------------
def test_energy_from_duties_by_hand():
    p = JointParams()  # 4.5 V, two 80 mm wires of 12.2 ohm/m in series: R_side = 1.952 ohm
    r_side = 2 * 12.2 * 0.08
    assert M.side_resistance_ohm(p) == pytest.approx(r_side)
    t = grid(3.0)
    left = np.where(t < 2.0 - 1e-9, 1.0, 0.0)  # the open-loop pulse: full duty for 2 s
    right = np.full_like(t, 0.25)
    e = M.electrical_energy_j(t, left, right, p)
    assert e == pytest.approx((1.0 * 2.0 + 0.25 * 3.0) * 4.5**2 / r_side, rel=1e-9)  # 28.5 J


def test_energy_holds_each_duty_until_the_next_sample():
    p = JointParams()
    t = np.array([0.0, 0.5, 2.0])
    e = M.electrical_energy_j(t, np.array([1.0, 0.0, 1.0]), np.zeros(3), p)
    assert e == pytest.approx(0.5 * 4.5**2 / M.side_resistance_ohm(p))  # the last duty lasts 0 s
    assert M.electrical_energy_j(t[:1], np.ones(1), np.ones(1), p) == 0.0


def test_energy_follows_the_drive_parameters_and_wiring():
    base = JointParams()
    parallel = base.with_overrides({"wire.wiring": "parallel"})
    assert M.side_resistance_ohm(parallel) == pytest.approx(12.2 * 0.08 / 2)  # R / n
    t = grid(1.0)
    d = np.full_like(t, 0.5)
    e_series = M.electrical_energy_j(t, d, d, base)
    assert M.electrical_energy_j(t, d, d, parallel) == pytest.approx(4 * e_series)
    hot = base.with_overrides({"drive.supply_voltage_v": 9.0})
    assert M.electrical_energy_j(t, d, d, hot) == pytest.approx(4 * e_series)
    assert M.electrical_energy_j(t, d * 3, -d, base) == pytest.approx(e_series)  # duties clip to [0, 1]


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
    assert M.settling_times(t, theta, 5.0, 1) == [EXACT_DT]


def test_the_settle_window_includes_its_first_sample():
    # Samples at 4.5 s (20 deg) and 4.75 s (10 deg): the settled angle is their mean, 15 deg.
    t = grid(5.0, dt=EXACT_DT)
    theta = np.full_like(t, 10.0)
    theta[0], theta[t == 4.5] = 0.0, 20.0
    assert M.response_times(t, theta, 5.0, 1) == [4.5]  # 90 % of 15 deg = 13.5 deg: only at 4.5 s
    assert math.isnan(M.settling_times(t, theta, 5.0, 1)[0])  # 5 deg off 15 at the last sample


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
    theta[(t > 0) & (t <= 2.0)] = 10.0 + M.SETTLING_BAND_DEG  # exactly one count off: inside
    assert M.settling_times(t, theta, 5.0, 1) == [EXACT_DT]


def test_settling_time_of_a_later_step_is_from_that_step():
    t = grid(15.0, dt=EXACT_DT)
    theta = np.where(t < 5.0, 10.0, np.where(t < 11.0, 0.0, -10.0))
    theta[(t >= 5.0) & (t < 6.0)] = 5.0  # the second step (5-10 s) settles at 6 s: 1 s after it
    theta[(t >= 10.0) & (t < 10.5)] = 2.0  # the third (10-15 s) leaves its band last at 10.75 s
    theta[0] = 0.0
    assert M.settling_times(t, theta, 5.0, 3) == [EXACT_DT, 1.0, 1.0]


def test_a_recording_that_starts_late_or_has_a_gap():
    # No samples for the first step (a recording cut at the front), a gap over the second step's
    # settle window: those steps are NaN and the later ones still computed.
    t = grid(15.0)
    keep = (t >= 5.0 - 1e-9) & ~((t >= 9.5 - 1e-9) & (t < 10.0 - 1e-9))
    t = t[keep]
    ref = np.where(t < 10.0, 10.0, 20.0)
    theta = first_order(t, 10.0, 0.2, 10.0, 21.0)
    rts, ov, st = (M.response_times(t, theta, 5.0, 3), M.overshoots_deg(t, theta, ref, 5.0, 3),
                   M.settling_times(t, theta, 5.0, 3))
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
    out = M.step_metrics(t, theta, ref, 5.0, {"a": range(2)})  # 3 complete steps, phases cover 2
    assert "response_time_step2_s" in out and "response_time_step3_s" not in out
    out = M.step_metrics(t[t <= 9.0 + 1e-9], theta[t <= 9.0 + 1e-9], ref[t <= 9.0 + 1e-9], 5.0, {"a": range(3)})
    assert "response_time_step1_s" in out and "response_time_step2_s" not in out  # 9 s: one complete step


def test_metrics_of_steps_without_a_response_raise_no_warning():
    import warnings

    t = grid(10.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # np.mean of nothing would warn "Mean of empty slice"
        out = M.step_metrics(t, np.zeros_like(t), np.zeros_like(t), 5.0, {"a": range(2)})
    assert math.isnan(out["response_time_mean_s"]) and math.isnan(out["overshoot_mean_deg"])


def test_a_lost_sample_gives_nan_not_an_error():
    t = grid(5.0)
    theta = first_order(t, 0.0, 0.2, 0.0, 10.0)
    theta[t >= 4.8] = np.nan  # a NaN inside the settle window
    assert math.isnan(M.response_times(t, theta, 5.0, 1)[0])


def test_energy_clips_each_side_and_needs_two_samples():
    p = JointParams()
    full = 4.5**2 / M.side_resistance_ohm(p)
    t = np.array([0.0, 1.0])
    assert M.electrical_energy_j(t, [1.0, 1.0], [0.0, 0.0], p) == pytest.approx(full)  # two samples: 1 s
    assert M.electrical_energy_j(t, [-1.0, 0.0], [2.0, 0.0], p) == pytest.approx(full)  # -1 -> 0, 2 -> 1
    assert M.electrical_energy_j(t, [0.5, 0.0], [-3.0, 0.0], p) == pytest.approx(0.5 * full)
