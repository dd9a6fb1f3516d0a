"""Run metrics, computed from a run's columns (time in s, angles in degrees, duties 0..1): the
paper's experiments, the controller comparison, tuning and identification all read these.

One definition per quantity, and one key per definition (the paper reports only RMSE, peak
error and response time; the rest are ours):

* **tracking** (:func:`tracking_metrics`): the error is ref - theta; ``rmse_deg``,
  ``peak_abs_error_deg``, ``mean_error_deg``, and after the cold start (t >= ``COLD_START_S``,
  while the wires first heat from ambient to A_s) ``rmse_after_start_deg`` and
  ``peak_abs_error_after_start_deg``.
* **response time** of a step (the paper does not define it): from the step at t_k, where the
  angle is theta_0, until theta first covers ``RESPONSE_FRACTION`` (90 %) of theta_f - theta_0,
  theta_f the angle the joint settles at (the mean over the last ``SETTLE_WINDOW_S`` before
  the next step). Measured against where the joint settles, not against the reference, because
  the step preset is almost pure P control and leaves a steady offset.
* **overshoot** of a step: how far theta goes past the step's reference level, in the
  direction of the reference's change at the step (0 if it never does). Measured against the
  reference: a comparison asks "did it pass the target".
* **settling**, two quantities under two names: ``settle_to_final``, the time from the step
  until theta stays within the band of its settled angle theta_f (how long the transient
  lasts, offset or not); ``settle_to_ref``, the time until theta stays within the band of the
  reference level (how long until it holds the target). The band is one ADC count
  (:func:`smajoint_mj.core.sensor.one_count_deg` of the run's sensor), inclusive: narrower
  cannot be resolved.
* **hold ripple**: the peak-to-peak angle over the last ``HOLD_WINDOW_S`` of each step; above
  ``LIMIT_CYCLE_COUNTS`` counts it is a limit cycle (``limit_cycle`` = 1).
* **frequency response** of a stepped sine (:func:`frequency_metrics`): the closed-loop gain
  ``abs(theta / ref)`` and phase at each frequency, from a least-squares fit of each segment's steady
  periods; ``bandwidth_hz`` where the gain falls 3 dB below the reference.
* **electrical energy** (:func:`electrical_energy_j`) and the wires' peak temperature and
  stress (:func:`wire_metrics`).

Values that are not numbers: **"never settled" is ``inf``** (theta is outside the band on the
step's last sample): it is a settling time longer than any, so a max or a mean over steps that
include one is ``inf`` too, and an objective ranks it last. **NaN means undefined**: no step
change (no overshoot direction), no sample in a window, no complete step; means and maxima
leave NaN steps out. summary.json writes ``inf`` as the string "inf" and NaN as null; CSV and
the terminal write ``inf`` and ``nan`` (the comparison's table: "never" and "-").
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from smajoint_mj.core.plant import quantize_duty
from smajoint_mj.core.power import wire_power

SETTLE_WINDOW_S = 0.5
RESPONSE_FRACTION = 0.9
MIN_RESPONSE_DEG = 1.0  # a step that moves the joint less than this has no response time
COLD_START_S = 2.0  # the wires first have to heat from ambient to A_s
HOLD_WINDOW_S = 2.0
LIMIT_CYCLE_COUNTS = 3  # a hold ripple of more than 3 counts (1.05 deg at 10 bits) is a sustained oscillation
BAND_SLACK_DEG = 1e-9  # a sample exactly one count away (up to rounding) is inside the band
NEVER = math.inf  # a step that never settled


def tracking_metrics(t: np.ndarray, theta: np.ndarray, ref: np.ndarray) -> dict[str, float]:
    err = ref - theta
    out = {
        "rmse_deg": float(np.sqrt(np.mean(err**2))),
        "peak_abs_error_deg": float(np.max(np.abs(err))),
        "mean_error_deg": float(np.mean(err)),
    }
    warm = t >= COLD_START_S
    if warm.any():
        out["rmse_after_start_deg"] = float(np.sqrt(np.mean(err[warm] ** 2)))
        out["peak_abs_error_after_start_deg"] = float(np.max(np.abs(err[warm])))
    return out


def _step_windows(t: np.ndarray, step_period_s: float, n_steps: int):
    """(t0, t1, mask) for each step k: the samples from t0 = k period up to the next step."""
    for k in range(n_steps):
        t0, t1 = k * step_period_s, (k + 1) * step_period_s
        yield t0, t1, (t >= t0) & (t < t1 - 1e-9)


def response_times(t: np.ndarray, theta: np.ndarray, step_period_s: float, n_steps: int) -> list[float]:
    times = []
    for t0, t1, window in _step_windows(t, step_period_s, n_steps):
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


def overshoots_deg(t: np.ndarray, theta: np.ndarray, ref: np.ndarray, step_period_s: float,
                   n_steps: int) -> list[float]:
    """Per step: max(0, how far theta passes the step's reference level in the step's direction).

    The direction is that of the reference's change at the step (from the last sample before
    it; for the first step from the angle at t = 0). NaN for a step with no samples or no change.
    """
    out = []
    for _, _, window in _step_windows(t, step_period_s, n_steps):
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


def _settle_time(tw: np.ndarray, th: np.ndarray, target, t0: float, band_deg: float) -> float:
    """From t0 until ``th`` stays within ``band_deg`` of ``target``: 0 if inside from the first
    sample, NEVER if outside on the last."""
    outside = np.nonzero(np.abs(th - target) > band_deg + BAND_SLACK_DEG)[0]
    if outside.size == 0:
        return 0.0
    if outside[-1] == th.size - 1:
        return NEVER
    return float(tw[outside[-1] + 1] - t0)


def settle_to_final_s(t: np.ndarray, theta: np.ndarray, step_period_s: float, n_steps: int,
                      band_deg: float) -> list[float]:
    """Per step: time from the step until theta stays within ``band_deg`` of its settled angle.

    The settled angle is the mean over the last ``SETTLE_WINDOW_S`` before the next step (as for
    the response time). NEVER if theta is outside the band on the step's last sample; NaN if the
    step has no settle window.
    """
    out = []
    for t0, t1, window in _step_windows(t, step_period_s, n_steps):
        tw, th = t[window], theta[window]
        settle = tw >= t1 - SETTLE_WINDOW_S
        out.append(_settle_time(tw, th, float(np.mean(th[settle])), t0, band_deg) if settle.any() else math.nan)
    return out


def settle_to_ref_s(t: np.ndarray, theta: np.ndarray, ref: np.ndarray, step_period_s: float, n_steps: int,
                    band_deg: float) -> list[float]:
    """Per step: time from the step until theta stays within ``band_deg`` of the step's reference
    level (the reference at its first sample).

    NEVER if theta is outside the band on the step's last sample; NaN for a step without samples.
    """
    out = []
    for t0, _, window in _step_windows(t, step_period_s, n_steps):
        tw, th = t[window], theta[window]
        out.append(_settle_time(tw, th, float(ref[window][0]), t0, band_deg) if tw.size else math.nan)
    return out


def hold_ripples_deg(t: np.ndarray, theta: np.ndarray, step_period_s: float, n_steps: int) -> list[float]:
    """Per step: the peak-to-peak theta over its last ``HOLD_WINDOW_S``; NaN without samples there."""
    out = []
    for _, t1, window in _step_windows(t, step_period_s, n_steps):
        hold = window & (t >= t1 - HOLD_WINDOW_S)
        out.append(float(np.ptp(theta[hold])) if hold.any() else math.nan)
    return out


def _defined(values) -> list[float]:
    return [x for x in values if not math.isnan(x)]


def _mean(values) -> float:
    """The mean over the defined (non-NaN) values; NEVER if one of them is; NaN if none is."""
    v = _defined(values)
    return float(np.mean(v)) if v else math.nan


def _max(values) -> float:
    v = _defined(values)
    return float(max(v)) if v else math.nan


def step_metrics(t, theta, ref, step_period_s: float, phases: dict[str, range], band_deg: float) -> dict[str, float]:
    """Everything about a staircase: tracking, and per complete step response time, overshoot,
    both settling times, hold ripple, with their means (and maxima) over the steps.

    ``phases`` names groups of steps (their response-time means); steps past the last phase
    and an incomplete last step are left out. ``band_deg`` is one count of the run's sensor
    (:func:`smajoint_mj.core.sensor.one_count_deg`).
    """
    out = tracking_metrics(t, theta, ref)
    n_steps = max(max(r) for r in phases.values()) + 1
    n_done = math.floor((t[-1] + 1e-9) / step_period_s)  # complete steps only
    n = min(n_steps, n_done)
    rts = response_times(t, theta, step_period_s, n)
    for i, rt in enumerate(rts):
        out[f"response_time_step{i + 1}_s"] = rt
    out["response_time_mean_s"] = _mean(rts)
    for phase, idx in phases.items():
        out[f"response_time_{phase}_s"] = _mean([rts[i] for i in idx if i < len(rts)])
    for name, unit, values in (
            ("overshoot", "deg", overshoots_deg(t, theta, ref, step_period_s, n)),
            ("settle_to_final", "s", settle_to_final_s(t, theta, step_period_s, n, band_deg)),
            ("settle_to_ref", "s", settle_to_ref_s(t, theta, ref, step_period_s, n, band_deg))):
        for i, v in enumerate(values):
            out[f"{name}_step{i + 1}_{unit}"] = v
        out[f"{name}_mean_{unit}"] = _mean(values)
        out[f"{name}_max_{unit}"] = _max(values)
    out["hold_ripple_max_deg"] = ripple = _max(hold_ripples_deg(t, theta, step_period_s, n))
    out["limit_cycle"] = float(ripple > LIMIT_CYCLE_COUNTS * band_deg + BAND_SLACK_DEG)  # NaN: no
    return out


def open_loop_metrics(t, theta, on_time_s: float) -> dict[str, float]:
    i_peak = int(np.argmax(theta))
    return {
        "peak_angle_deg": float(theta[i_peak]),
        "time_of_peak_s": float(t[i_peak]),
        "final_angle_deg": float(theta[-1]),
        "angle_at_power_off_deg": float(np.interp(on_time_s, t, theta)),
    }


def electrical_energy_j(t, duty_left, duty_right, params) -> float:
    """Electrical energy into both bundles, J: the sum over samples of
    (wire_power(d_left) + wire_power(d_right)) (t[k+1] - t[k]).

    :func:`smajoint_mj.core.power.wire_power` (Eq. 9, 19; the drive's efficiency included) is
    the power the wire model heats with, at the duty the pins carry: a recorded duty (commanded
    or applied) is quantised to the drive's PWM levels first, as every plant does. Each duty is
    held from its sample to the next (as the loop writes it); the last sample, which nothing
    follows (the loop ends at zero duty), adds nothing.
    """
    t = np.asarray(t, float)
    if t.size < 2:
        return 0.0
    levels = params.drive.pwm_levels
    left = quantize_duty(np.asarray(duty_left, float), levels)
    right = quantize_duty(np.asarray(duty_right, float), levels)
    power = wire_power(left, params) + wire_power(right, params)
    return float(np.sum(power[:-1] * np.diff(t)))


def wire_metrics(rec, params) -> dict[str, float]:
    """What the wires went through in a simulated run: peak temperature and stress (either side)
    and the electrical energy (:func:`electrical_energy_j`)."""
    return {
        "peak_temp_c": float(max(np.max(rec["temp_left_c"]), np.max(rec["temp_right_c"]))),
        "peak_stress_mpa": float(max(np.max(rec["stress_left_mpa"]), np.max(rec["stress_right_mpa"]))),
        "energy_j": electrical_energy_j(rec["time_s"], rec["duty_left"], rec["duty_right"], params),
    }


def disturbance_metrics(t: np.ndarray, theta: np.ndarray, ref: np.ndarray, start_s: float, duration_s: float,
                        band_deg: float) -> dict[str, float]:
    """A hold with a load pulse from ``start_s`` for ``duration_s``: the error before it (the hold's
    own: largest over the second before the pulse), the peak error from its start on, and the
    recovery time from its end until the angle stays within ``band_deg`` (one count) of the
    reference (NEVER if outside on the last sample)."""
    err = np.abs(ref - theta)
    before = (t >= start_s - 1.0) & (t < start_s)
    after = t >= start_s
    out = {"hold_error_before_deg": float(np.max(err[before])) if before.any() else math.nan,
           "disturbance_peak_error_deg": float(np.max(err[after])) if after.any() else math.nan}
    end = t >= start_s + duration_s
    out["recovery_s"] = _settle_time(t[end], theta[end], ref[end], start_s + duration_s, band_deg) \
        if end.any() else math.nan
    return out


def sine_component(t: np.ndarray, x: np.ndarray, freq_hz: float) -> complex:
    """The complex amplitude of ``x``'s component at ``freq_hz`` (least squares on sin, cos and an
    offset over the samples given): ``x ~ Im(c exp(j 2 pi f t)) + mean``, so ``abs(c)`` is the
    amplitude and ``angle(c)`` the phase against a sine starting at t = 0."""
    w = 2.0 * math.pi * freq_hz
    basis = np.column_stack([np.sin(w * t), np.cos(w * t), np.ones_like(t)])
    (a, b, _), *_ = np.linalg.lstsq(basis, x, rcond=None)
    return complex(a, b)


def frequency_response(t: np.ndarray, theta: np.ndarray, ref: np.ndarray,
                       segments: Sequence[tuple[float, float, float]]) -> list[tuple[float, float, float]]:
    """(frequency Hz, gain ``abs(theta / ref)``, phase deg) of each ``(start_s, end_s, freq_hz)`` segment of a
    stepped sine, each from the samples of ``[start_s, end_s)``: the caller leaves the transient out."""
    out = []
    for start, end, f in segments:
        m = (t >= start) & (t < end)
        if np.count_nonzero(m) < 8:
            out.append((f, math.nan, math.nan))
            continue
        r, y = sine_component(t[m], ref[m], f), sine_component(t[m], theta[m], f)
        g = y / r
        out.append((f, abs(g), math.degrees(math.atan2(g.imag, g.real))))
    return out


def bandwidth_hz(response: Sequence[tuple[float, float, float]], level_db: float = -3.0) -> float:
    """The lowest frequency at which the closed-loop gain falls below ``level_db`` of the reference
    (-3 dB: ``abs(theta / ref)`` = 0.708), interpolated linearly in (log f, dB) between the two measured
    frequencies around it. ``inf`` if the gain never falls below it in the measured range (the
    bandwidth is above it), 0 if it is below at the lowest frequency, NaN with no measurement."""
    pts = [(f, 20.0 * math.log10(g)) for f, g, _ in response if math.isfinite(g) and g > 0]
    if not pts:
        return math.nan
    if pts[0][1] < level_db:
        return 0.0
    for (f0, d0), (f1, d1) in zip(pts, pts[1:]):
        if d1 < level_db:
            s = (level_db - d0) / (d1 - d0)
            return float(math.exp(math.log(f0) + s * (math.log(f1) - math.log(f0))))
    return math.inf


def frequency_metrics(t: np.ndarray, theta: np.ndarray, ref: np.ndarray,
                      segments: Sequence[tuple[float, float, float]]) -> dict[str, float]:
    """``bandwidth_hz`` (the -3 dB frequency, :func:`bandwidth_hz`), ``peak_gain_db`` (the largest
    closed-loop gain: above 0 dB the joint overshoots the swing) and ``gain_<f>hz_db`` and
    ``phase_<f>hz_deg`` at each frequency of the stepped sine."""
    resp = frequency_response(t, theta, ref, segments)
    out = {"bandwidth_hz": bandwidth_hz(resp)}
    gains = [g for _, g, _ in resp if math.isfinite(g) and g > 0]
    out["peak_gain_db"] = 20.0 * math.log10(max(gains)) if gains else math.nan
    for f, g, ph in resp:
        key = f"{f:g}".replace(".", "p")
        out[f"gain_{key}hz_db"] = 20.0 * math.log10(g) if math.isfinite(g) and g > 0 else math.nan
        out[f"phase_{key}hz_deg"] = ph
    return out


def safety_metrics(rec, limit_c: float) -> dict[str, float]:
    """The thermal guard's interventions (where the run has its columns) and, where the plant reports
    the wires' true temperature (simulation), the peak and the time above ``limit_c``.

    ``guard_active_s``: time during which the guard lowered a duty; ``guard_first_active_s``: the
    ``time_s`` of its first intervention (NaN: never); ``guard_max_cut``: the largest duty it took away;
    ``peak_temp_c`` and ``over_limit_s`` from the plant's ``temp_*_c`` telemetry; ``over_limit``
    is 1.0 if the true temperature passed the limit. A run cut before its first tick has none."""
    if len(rec) == 0:
        return {}
    t = rec["time_s"]
    period = float(t[1] - t[0]) if len(t) > 1 else 0.0
    out: dict[str, float] = {}
    if "guard_active" in rec.columns:
        active = rec["guard_active"] > 0
        out["guard_active_s"] = float(np.sum(active) * period)
        out["guard_first_active_s"] = float(t[np.argmax(active)]) if active.any() else math.nan
        out["guard_max_cut"] = float(max(np.max(rec["guard_cut_left"]), np.max(rec["guard_cut_right"])))
    if "temp_left_c" in rec.columns:
        hottest = np.maximum(rec["temp_left_c"], rec["temp_right_c"])
        out["peak_temp_c"] = float(np.max(hottest))
        out["over_limit_s"] = float(np.sum(hottest > limit_c) * period)
        out["over_limit"] = float(out["peak_temp_c"] > limit_c)
    return out


def combine(*parts: Mapping[str, float]) -> dict[str, float]:
    """One dict of metrics from several; a key in two of them is a bug (one would hide the other)."""
    out: dict[str, float] = {}
    for part in parts:
        twice = out.keys() & part.keys()
        if twice:
            raise ValueError(f"metric {sorted(twice)[0]!r} computed twice")
        out.update(part)
    return out


def update_time_us(make: Callable[[], object], ref_deg, theta_deg, period_s: float, repeat: int = 3) -> dict:
    """Wall time of one ``update`` (and its ``terms``) of a fresh scalar controller from ``make()``,
    replaying a recorded run's reference and measured angle tick by tick: the median and the worst
    tick, us. Each tick's time is the least over ``repeat`` replays (a preempted tick is the
    machine's, not the controller's; what stays is the controller's own worst case)."""
    best = None
    for _ in range(repeat):
        c = make()
        times = np.empty(len(ref_deg))
        for k, (r, th) in enumerate(zip(ref_deg, theta_deg)):
            t0 = time.perf_counter()
            c.update(float(r), float(th), period_s)
            c.terms()
            times[k] = time.perf_counter() - t0
        best = times if best is None else np.minimum(best, times)
    return {"median_us": float(np.median(best) * 1e6), "max_us": float(np.max(best) * 1e6)}
