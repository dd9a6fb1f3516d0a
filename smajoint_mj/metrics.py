"""Run metrics, computed from a run's columns (time in s, angles in degrees).

Response time (the paper does not define it): for a step at t_k from the angle
theta_0 measured at t_k to the angle theta_f the joint settles at (the mean over
the last 0.5 s before the next step), the time until theta first covers 90 % of
theta_f - theta_0. This is the usual 90 % response time; it is measured against
where the joint settles, not against the reference, because the step preset is
almost pure P control and leaves a steady offset.
"""
from __future__ import annotations

import math

import numpy as np

SETTLE_WINDOW_S = 0.5
RESPONSE_FRACTION = 0.9
MIN_RESPONSE_DEG = 1.0  # a step that moves the joint less than this has no response time


COLD_START_S = 2.0  # the wires first have to heat from ambient to A_s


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


def _nanmean(values) -> float:
    v = [x for x in values if not math.isnan(x)]
    return float(np.mean(v)) if v else math.nan


def step_metrics(t, theta, ref, step_period_s: float, phases: dict[str, range]) -> dict[str, float]:
    out = tracking_metrics(t, theta, ref)
    n_steps = max(max(r) for r in phases.values()) + 1
    n_done = int(math.floor((t[-1] + 1e-9) / step_period_s))  # complete steps only
    rts = response_times(t, theta, step_period_s, min(n_steps, n_done))
    for i, rt in enumerate(rts):
        out[f"response_time_step{i + 1}_s"] = rt
    out["response_time_mean_s"] = _nanmean(rts)
    for phase, idx in phases.items():
        out[f"response_time_{phase}_s"] = _nanmean([rts[i] for i in idx if i < len(rts)])
    return out


def open_loop_metrics(t, theta, on_time_s: float) -> dict[str, float]:
    i_peak = int(np.argmax(theta))
    return {
        "peak_angle_deg": float(theta[i_peak]),
        "time_of_peak_s": float(t[i_peak]),
        "final_angle_deg": float(theta[-1]),
        "angle_at_power_off_deg": float(np.interp(on_time_s, t, theta)),
    }
