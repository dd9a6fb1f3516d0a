"""Run metrics, computed from a run's columns (time in s, angles in degrees).

Response time (the paper does not define it): for a step at t_k from the angle
theta_0 measured at t_k to the angle theta_f the joint settles at (the mean over
the last 0.5 s before the next step), the time until theta first covers 90 % of
theta_f - theta_0. This is the usual 90 % response time; it is measured against
where the joint settles, not against the reference, because the step preset is
almost pure P control and leaves a steady offset.

Control metrics (for comparing controllers on the staircase; the paper reports none of them):

* overshoot, per step: how far the angle goes past the step's reference level, in the
  direction of the step (0 if it never does); measured against the reference, because a
  controller comparison asks "did it pass the target", and P control may never reach it;
* settling time, per step: from the step until the angle stays within ``SETTLING_BAND_DEG``
  (one ADC count) of the angle it settles at (the same settled angle as the response time);
* electrical energy: what the MOSFETs draw from the supply, see :func:`electrical_energy_j`.
"""
from __future__ import annotations

import math

import numpy as np

SETTLE_WINDOW_S = 0.5
RESPONSE_FRACTION = 0.9
MIN_RESPONSE_DEG = 1.0  # a step that moves the joint less than this has no response time


COLD_START_S = 2.0  # the wires first have to heat from ambient to A_s
# One count of the UNO's 10-bit ADC over the encoder's 360 deg (Section 4.1): a band narrower
# than this cannot be resolved by the sensor.
SETTLING_BAND_DEG = 360.0 / 1024


def tracking_metrics(t: np.ndarray, theta: np.ndarray, ref: np.ndarray) -> dict[str, float]:
    err = ref - theta
    out = {
        "rmse_deg": float(np.sqrt(np.mean(err**2))),
        "peak_abs_error_deg": float(np.max(np.abs(err))),
        "mean_error_deg": float(np.mean(err)),
    }
    warm = t >= COLD_START_S
    if warm.any():
        out["peak_abs_error_after_start_deg"] = float(np.max(np.abs(err[warm])))
    return out


def response_times(t: np.ndarray, theta: np.ndarray, step_period_s: float, n_steps: int) -> list[float]:
    times = []
    for k in range(n_steps):
        t0, t1 = k * step_period_s, (k + 1) * step_period_s
        window = (t >= t0) & (t < t1 - 1e-9)
        if not window.any():
            times.append(math.nan)
            continue
        tw, th = t[window], theta[window]
        settle = tw >= t1 - SETTLE_WINDOW_S
        if not settle.any():
            times.append(math.nan)
            continue
        theta0, thetaf = th[0], float(np.mean(th[settle]))
        change = thetaf - theta0
        if abs(change) < MIN_RESPONSE_DEG:
            times.append(math.nan)
            continue
        reached = np.nonzero((th - theta0 - RESPONSE_FRACTION * change) * math.copysign(1.0, change) >= 0)[0]
        times.append(float(tw[reached[0]] - t0) if reached.size else math.nan)
    return times


def _step_windows(t: np.ndarray, step_period_s: float, n_steps: int):
    """(k, t0, t1, mask) for each step k: the samples from t0 = k period up to the next step."""
    for k in range(n_steps):
        t0, t1 = k * step_period_s, (k + 1) * step_period_s
        yield k, t0, t1, (t >= t0) & (t < t1 - 1e-9)


def overshoots_deg(t: np.ndarray, theta: np.ndarray, ref: np.ndarray, step_period_s: float,
                   n_steps: int) -> list[float]:
    """Per step: max(0, how far theta passes the step's reference level in the step's direction).

    The direction is that of the reference's change at the step (from the last sample before
    it; for the first step from the angle at t = 0). NaN for a step with no samples or no change.
    """
    out = []
    for _, _, _, window in _step_windows(t, step_period_s, n_steps):
        idx = np.nonzero(window)[0]
        if idx.size == 0:
            out.append(math.nan)
            continue
        level = float(ref[idx[0]])
        before = float(ref[idx[0] - 1]) if idx[0] > 0 else float(theta[idx[0]])
        change = level - before
        if change == 0:
            out.append(math.nan)
            continue
        past = (theta[idx] - level) * math.copysign(1.0, change)
        out.append(max(0.0, float(np.max(past))))
    return out


def settling_times(t: np.ndarray, theta: np.ndarray, step_period_s: float, n_steps: int,
                   band_deg: float = SETTLING_BAND_DEG) -> list[float]:
    """Per step: time from the step until theta stays within ``band_deg`` of its settled angle.

    The settled angle is the mean over the last ``SETTLE_WINDOW_S`` before the next step (as for
    the response time). 0 if it is inside the band from the first sample; NaN if it leaves the band
    at the last sample (it never settled) or the step has no settle window.
    """
    out = []
    for _, t0, t1, window in _step_windows(t, step_period_s, n_steps):
        tw, th = t[window], theta[window]
        settle = tw >= t1 - SETTLE_WINDOW_S
        if not settle.any():
            out.append(math.nan)
            continue
        outside = np.nonzero(np.abs(th - float(np.mean(th[settle]))) > band_deg)[0]
        if outside.size == 0:
            out.append(0.0)
        elif outside[-1] == th.size - 1:
            out.append(math.nan)
        else:
            out.append(float(tw[outside[-1] + 1] - t0))
    return out


def side_resistance_ohm(params) -> float:
    """One side's bundle resistance: n wires of R_0 l in series (n R) or in parallel (R / n)."""
    si = params.si()
    return si.resistance * si.n_wires if si.series else si.resistance / si.n_wires


def electrical_energy_j(t: np.ndarray, duty_left: np.ndarray, duty_right: np.ndarray, params) -> float:
    """Energy the two MOSFETs draw from the supply, J: E = sum over sides of duty V^2 / R_side dt.

    V is ``drive.supply_voltage_v`` (Section 4.1: 4.5 V) and R_side the side's bundle resistance
    (:func:`side_resistance_ohm`); a switched MOSFET at duty d delivers d V^2 / R on average. Each
    duty is held from its sample to the next (as the loop writes it), so dt is the gap to the next
    sample and the last sample, which nothing follows, adds nothing. The wires' Joule heat in the
    default ``drive.power_model = "average_voltage"`` (Eq. 19, (d V)^2 / R) is smaller than this.
    """
    t = np.asarray(t, float)
    if t.size < 2:
        return 0.0
    duty = np.clip(duty_left, 0, 1) + np.clip(duty_right, 0, 1)
    v = params.drive.supply_voltage_v
    return float(np.sum(duty[:-1] * np.diff(t)) * v * v / side_resistance_ohm(params))


def _nanmean(values) -> float:
    v = [x for x in values if not math.isnan(x)]
    return float(np.mean(v)) if v else math.nan


def step_metrics(t, theta, ref, step_period_s: float, phases: dict[str, range]) -> dict[str, float]:
    out = tracking_metrics(t, theta, ref)
    n_steps = max(max(r) for r in phases.values()) + 1
    n_done = math.floor((t[-1] + 1e-9) / step_period_s)  # complete steps only
    rts = response_times(t, theta, step_period_s, min(n_steps, n_done))
    for i, rt in enumerate(rts):
        out[f"response_time_step{i + 1}_s"] = rt
    out["response_time_mean_s"] = _nanmean(rts)
    for phase, idx in phases.items():
        out[f"response_time_{phase}_s"] = _nanmean([rts[i] for i in idx if i < len(rts)])
    n = min(n_steps, n_done)
    for name, values in (("overshoot", overshoots_deg(t, theta, ref, step_period_s, n)),
                         ("settling_time", settling_times(t, theta, step_period_s, n))):
        unit = "deg" if name == "overshoot" else "s"
        for i, v in enumerate(values):
            out[f"{name}_step{i + 1}_{unit}"] = v
        out[f"{name}_mean_{unit}"] = _nanmean(values)
    return out


def open_loop_metrics(t, theta, on_time_s: float) -> dict[str, float]:
    i_peak = int(np.argmax(theta))
    return {
        "peak_angle_deg": float(theta[i_peak]),
        "time_of_peak_s": float(t[i_peak]),
        "final_angle_deg": float(theta[-1]),
        "angle_at_power_off_deg": float(np.interp(on_time_s, t, theta)),
    }
