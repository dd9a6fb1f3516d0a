"""The comparison's metrics on traces whose answers are known by construction."""
from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from smajoint_mj.core.control_metrics import (
    ONE_COUNT_DEG,
    control_metrics,
    electrical_energy_j,
    step_response,
    update_time_us,
)
from smajoint_mj.core.params import JointParams

T = np.round(np.arange(0, 10.0 + 1e-9, 0.01), 10)


def _staircase(levels, period=5.0):
    return np.array([levels[min(int(t // period), len(levels) - 1)] for t in T])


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
    m = step_response(T, theta, ref, 5.0)
    # the bump on the nearly settled first step (1.5 - 10 e^-5 at t = 1 s) beats step 2's 0.75
    assert m["overshoot_max_deg"] == pytest.approx(1.5 - 10 * math.exp(-5), abs=0.005)
    assert m["limit_cycle"] == 1.0 and m["hold_ripple_max_deg"] == pytest.approx(1.5, abs=0.01)
    assert m["settle_one_count_max_s"] > 4.9  # step 2 leaves the band until the end of its hold
    # step 1 alone: within 0.352 deg once the bump has gone (1.5 exp(-x^2) < 0.35 at |x| > 1.2, t > 1.36 s)
    first = T <= 5.0  # up to and including t = 5 s: one complete step
    m1 = step_response(T[first], theta[first], ref[first], 5.0)
    assert 1.3 < m1["settle_one_count_max_s"] < 1.45
    assert m1["limit_cycle"] == 0.0


def test_a_step_down_overshoots_downwards():
    ref = _staircase([0.0, -10.0])
    theta = np.where(T < 5, 0.0, -10 - 0.8 * np.exp(-((T - 5.5) / 0.2) ** 2))
    m = step_response(T, theta, ref, 5.0)
    assert m["overshoot_max_deg"] == pytest.approx(0.8, abs=0.01)
    assert ONE_COUNT_DEG == pytest.approx(0.3515625)


def test_energy_by_hand():
    """Two wires per side in series on 4.5 V, R = 12.2 ohm/m x 80 mm: (4.5/2)^2 / 0.976 = 5.19 W per wire."""
    p = JointParams()
    t = np.arange(0, 2.0, 0.01)  # 200 ticks of 10 ms
    left = np.full_like(t, 0.5)
    right = np.zeros_like(t)
    per_wire = (0.5 * 2.25) ** 2 / 0.976  # Eq. 19: V = duty V_IN, per wire half of it
    assert electrical_energy_j(t, left, right, p) == pytest.approx(2 * per_wire * 2.0, rel=1e-9)
    pwm = p.with_overrides({"drive": {"power_model": "pwm"}})
    assert electrical_energy_j(t, left, right, pwm) == pytest.approx(2 * 0.5 * 2.25**2 / 0.976 * 2.0, rel=1e-9)



# --- step_response on its edges: every number below is worked out from the trace by hand -----

def _grid(t_end, dt=0.01):
    return np.round(np.arange(0.0, t_end + 1e-9, dt), 10)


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
    m = step_response(t, theta, ref, 3.0)
    # overshoot: 0 (no direction), 0.3 up, 0.4 down (not the 5 deg above 5 of its first sample)
    assert m["overshoot_max_deg"] == pytest.approx(0.4, abs=1e-9)
    assert m["overshoot_mean_deg"] == pytest.approx((0.0 + 0.3 + 0.4) / 3, abs=1e-9)
    # within one count: step 0 at once, step 1 from 3.30 s, step 2 from 6.50 s (from each step's start)
    assert m["settle_one_count_max_s"] == pytest.approx(0.50, abs=1e-9)
    assert m["settle_one_count_mean_s"] == pytest.approx((0.0 + 0.30 + 0.50) / 3, abs=1e-9)
    assert m["hold_ripple_max_deg"] == pytest.approx(0.2, abs=1e-9)  # the blip at 4.00 s
    assert m["limit_cycle"] == 0.0


def test_a_partial_last_step_is_left_out_and_a_step_of_two_samples_counts():
    """Four samples a second, 0.5 s steps 0, 2, 2, -3 deg; the record stops inside the fourth step."""
    t = np.arange(8) * 0.25  # 0 .. 1.75 s
    ref = np.array([0, 0, 2, 2, 2, 2, -3, -3], float)
    theta = np.array([0, 0, 0, 2.5, 2.5, 2.0, 2.0, -4.0])
    m = step_response(t, theta, ref, 0.5)
    # step 1: 0.5 past 2 and still outside the band on its last sample; step 2: no direction (2 -> 2),
    # in the band from 1.25 s; the fourth step (1.5-1.75 s, 1 deg past -3) is incomplete: not counted
    assert m["overshoot_max_deg"] == pytest.approx(0.5) and m["overshoot_mean_deg"] == pytest.approx(0.5 / 3)
    assert m["settle_one_count_max_s"] == math.inf and m["settle_one_count_mean_s"] == math.inf
    assert m["hold_ripple_max_deg"] == pytest.approx(2.5) and m["limit_cycle"] == 1.0  # hold = whole step
    assert step_response(t[:7], theta[:7], ref[:7], 0.5) == m  # the same three steps without the partial one


def test_a_step_that_never_settles_is_infinite():
    t = _grid(2.0)
    ref = np.where(t < 1.0, 0.0, 5.0)
    theta = np.where(t < 1.0, 0.0, 4.0)  # 1 deg short for the whole second step
    m = step_response(t, theta, ref, 1.0)
    assert m["settle_one_count_max_s"] == math.inf
    assert m["overshoot_max_deg"] == 0.0


def test_dropped_samples_and_a_late_start():
    """A log that starts at 0.9 s and lost frames: the level before a step is the previous sample's."""
    t = np.array([0.9, 1.0, 1.5, 2.5, 3.0, 3.5, 4.0])
    ref = np.array([0.0, 10, 10, 20, 15, 15, 15])
    theta = np.array([0.0, 0.0, 10.5, 20.0, 20.0, 14.5, 15.0])
    m = step_response(t, theta, ref, 1.0)
    # steps 0 and 2 have one sample each (skipped); step 1: 0 -> 10 up, 0.5 past; step 3: 20 -> 15
    # down, 0.5 past (not the 5 deg above 15 of its first sample)
    assert m["overshoot_max_deg"] == pytest.approx(0.5) and m["overshoot_mean_deg"] == pytest.approx(0.5)
    # step 1 and step 3 are outside the band on their last sample
    assert m["settle_one_count_max_s"] == math.inf


def test_a_step_without_samples_in_its_hold_has_no_ripple():
    t = np.array([0.0, 0.5, 1.0, 4.0])  # a 4 s step sampled only in its first second
    with pytest.warns(RuntimeWarning):  # numpy's nanmax of an all-NaN list
        m = step_response(t, np.zeros(4), np.zeros(4), 4.0)
    assert math.isnan(m["hold_ripple_max_deg"]) and m["limit_cycle"] == 0.0
    assert m["settle_one_count_max_s"] == 0.0


def test_the_band_and_the_limit_cycle_threshold_are_inclusive():
    t = _grid(1.0)
    zero = np.zeros_like(t)
    for edge in (ONE_COUNT_DEG, ONE_COUNT_DEG + 1e-9):  # exactly one count (and the 1e-9 slack) is inside
        theta = zero.copy()
        theta[t == 0.5] = edge
        assert step_response(t, theta, zero, 1.0)["settle_one_count_max_s"] == 0.0
    for ripple in (3 * ONE_COUNT_DEG, 3 * ONE_COUNT_DEG + 1e-9):  # exactly three counts: not a cycle
        theta = zero.copy()
        theta[t >= 0.5] = ripple
        m = step_response(t, theta, zero, 1.0)
        assert m["hold_ripple_max_deg"] == ripple and m["limit_cycle"] == 0.0
    theta[t >= 0.5] = 3 * ONE_COUNT_DEG + 1e-6
    assert step_response(t, theta, zero, 1.0)["limit_cycle"] == 1.0


def test_a_record_shorter_than_one_step_gives_nan_quietly():
    t = _grid(0.5)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "mean of empty slice" on a short run
        m = step_response(t, np.zeros_like(t), np.zeros_like(t), 1.0)
    assert all(math.isnan(m[k]) for k in ("overshoot_max_deg", "overshoot_mean_deg", "settle_one_count_max_s",
                                          "settle_one_count_mean_s", "hold_ripple_max_deg"))
    assert m["limit_cycle"] == 0.0


# --- electrical energy and the run's summary ------------------------------------------------

def test_energy_of_parallel_wires_both_sides_and_clipped_duties():
    """Parallel: each wire sees the full 4.5 V: 4.5^2 / 0.976 = 20.75 W at duty 1 (Eq. 19: x duty^2)."""
    p = JointParams().with_overrides({"wire.wiring": "parallel"})
    t = np.arange(0, 1.0, 0.01)  # 100 ticks of 10 ms
    full = 4.5**2 / 0.976
    left, right = np.full_like(t, 0.5), np.full_like(t, 0.2)
    expect = 2 * full * (0.5**2 + 0.2**2) * 1.0  # 2 wires per side, 1 s
    assert electrical_energy_j(t, left, right, p) == pytest.approx(expect, rel=1e-9)
    # a duty outside 0..1 counts as its limit: -0.3 as 0, 1.7 as 1
    out = electrical_energy_j(t, np.full_like(t, 1.7), np.full_like(t, -0.3), p)
    assert out == pytest.approx(2 * full * 1.0, rel=1e-9)


def test_energy_of_one_or_two_samples():
    p = JointParams()
    per_side = 2 * 2.25**2 / 0.976  # series: 2.25 V per wire, 2 wires, duty 1
    assert electrical_energy_j(np.array([0.0]), [1.0], [1.0], p) == 0.0  # no interval: no energy
    two = electrical_energy_j(np.array([0.0, 0.01]), [1.0, 1.0], [0.0, 0.0], p)
    assert two == pytest.approx(2 * per_side * 0.01, rel=1e-9)  # each sample held one period


def _record(t, err, temp_left, temp_right, stress_left=None, stress_right=None):
    ref = np.where(t < 2.0, 10.0, 20.0)
    return {"time_s": t, "theta_ref_deg": ref, "theta_deg": ref - err, "temp_left_c": temp_left,
            "temp_right_c": temp_right, "duty_left": np.full_like(t, 0.5), "duty_right": np.zeros_like(t),
            "stress_left_mpa": np.full_like(t, 100.0) if stress_left is None else stress_left,
            "stress_right_mpa": np.full_like(t, 90.0) if stress_right is None else stress_right}


def test_control_metrics_of_a_built_run():
    t = _grid(4.0)  # 401 samples, 200 before the 2 s cold start
    err = np.where(t < 2.0, 2.0, -1.0)
    err[t == 2.0] = -1.5  # the sample at 2 s is the first after the cold start
    hot_left = np.where(t == 1.0, 130.0, 60.0)
    rec = _record(t, err, hot_left, np.full_like(t, 120.0))
    p = JointParams()
    m = control_metrics(rec, p)
    assert m["rmse_deg"] == pytest.approx(math.sqrt((200 * 4.0 + 200 * 1.0 + 2.25) / 401), rel=1e-12)
    assert m["rmse_after_start_deg"] == pytest.approx(math.sqrt((200 * 1.0 + 2.25) / 201), rel=1e-12)
    assert m["peak_abs_error_after_start_deg"] == 1.5
    assert m["peak_temp_c"] == 130.0
    assert control_metrics(_record(t, err, np.full_like(t, 60.0), hot_left + 5), p)["peak_temp_c"] == 135.0
    assert m["peak_stress_mpa"] == 100.0  # the left bundle's, the higher
    peak_right = np.where(t == 3.0, 320.0, 50.0)
    assert control_metrics(_record(t, err, hot_left, hot_left, stress_right=peak_right), p)["peak_stress_mpa"] == 320.0
    # series, 2.25 V per wire at duty 0.5 on the left only, 401 samples of 10 ms
    assert m["energy_j"] == pytest.approx(2 * (0.5 * 2.25) ** 2 / 0.976 * 4.01, rel=1e-9)
    assert "overshoot_max_deg" not in m
    with_steps = control_metrics(rec, p, step_period_s=2.0)
    assert {k: with_steps[k] for k in m} == m
    assert with_steps["overshoot_max_deg"] == step_response(t, rec["theta_deg"], rec["theta_ref_deg"], 2.0)[
        "overshoot_max_deg"] == pytest.approx(1.5)  # step 1: 21.5 deg at 2 s against 20


def test_control_metrics_of_a_run_inside_the_cold_start():
    t = _grid(1.5)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "mean of empty slice" either
        m = control_metrics(_record(t, np.ones_like(t), np.zeros_like(t), np.zeros_like(t)), JointParams())
    assert m["rmse_deg"] == pytest.approx(1.0)
    assert math.isnan(m["rmse_after_start_deg"]) and math.isnan(m["peak_abs_error_after_start_deg"])


def test_update_time_replays_the_run_through_fresh_controllers():
    from controllers.pi import DifferentialPI

    made = []

    def make():
        made.append(DifferentialPI(0.5, 0.2))
        return made[-1]

    ref = np.array([0.0, 2.0, 2.0, 5.0, 5.0, -1.0])
    theta = np.array([0.0, 0.1, 0.5, 1.0, 3.0, 2.0])
    out = update_time_us(make, ref, theta, 0.01, repeat=4)
    assert len(made) == 4  # a fresh controller per replay
    replay = DifferentialPI(0.5, 0.2)
    for r, th in zip(ref, theta):
        replay.update(float(r), float(th), 0.01)
    for c in made:  # each one saw every tick, in order, at the run's period
        assert c.integral == pytest.approx(replay.integral, rel=1e-12) and c.output == replay.output
    assert set(out) == {"median_us", "max_us"}
    # a PI update takes microseconds: in us, not s or ns (measured ~2-20 us on this loaded machine)
    assert 0.05 < out["median_us"] <= out["max_us"] < 1e5
