"""Metrics for comparing controllers, from a run's columns (time in s, angles in degrees, duties 0..1).

Beside the paper's RMSE and response time (``metrics.py``) a controller comparison needs:

* **overshoot** of a step: how far the measured angle goes past the new level, in the step's
  direction, within the step's hold (0 if it never passes it);
* **time to within one count**: from the step until the angle enters, and then stays in,
  +-``band`` of the new level for the rest of the hold (one ADC count, 0.352 deg, by default);
* **hold ripple**: the peak-to-peak measured angle over the last ``HOLD_WINDOW_S`` of each hold;
  a ripple above ``LIMIT_CYCLE_COUNTS`` ADC counts is called a limit cycle;
* **peak wire temperature**, **peak wire stress** (co-contraction shows here first: the stress
  shifts the transformation temperatures, Eq. 5-8, and NiTi's fatigue life falls steeply above a
  few hundred MPa) and the **electrical energy** the drive delivered (the duties the
  board applied, through the plant's own heat law: n wires per side, Eq. 9 and 19);
* the **update time** of a controller: wall time per ``update`` replaying a recorded run
  (``compare-controllers`` and ``scripts/bench.py --only control`` both use :func:`update_time_us`).
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from smajoint_mj.core.metrics import COLD_START_S
from smajoint_mj.core.params import JointParams

ONE_COUNT_DEG = 360.0 / 1024  # BRT38 0-5 V over 360 deg, 10-bit ADC (Section 4.1)
HOLD_WINDOW_S = 2.0
LIMIT_CYCLE_COUNTS = 3  # a hold ripple of more than 3 counts (1.05 deg) is a sustained oscillation


def step_response(t, theta, ref, step_period_s: float, band_deg: float = ONE_COUNT_DEG) -> dict[str, float]:
    """Overshoot, time to within ``band_deg`` and hold ripple of every complete step of a staircase."""
    n_steps = int(math.floor((t[-1] + 1e-9) / step_period_s))
    overshoot, settle, ripple = [], [], []
    for k in range(n_steps):
        t0, t1 = k * step_period_s, (k + 1) * step_period_s
        w = (t >= t0) & (t < t1 - 1e-9)
        if w.sum() < 2:
            continue
        tw, th, level = t[w], theta[w], float(ref[w][0])
        before = float(ref[max(np.nonzero(w)[0][0] - 1, 0)]) if k else 0.0
        direction = math.copysign(1.0, level - before) if level != before else 0.0
        overshoot.append(max(0.0, float(np.max((th - level) * direction))) if direction else 0.0)
        outside = np.nonzero(np.abs(th - level) > band_deg + 1e-9)[0]
        if outside.size == 0:
            settle.append(0.0)
        elif outside[-1] == len(th) - 1:
            settle.append(math.inf)  # never settled within the band
        else:
            settle.append(float(tw[outside[-1] + 1] - t0))
        hold = tw >= t1 - HOLD_WINDOW_S
        ripple.append(float(np.ptp(th[hold])) if hold.any() else math.nan)
    out = {
        "overshoot_max_deg": max(overshoot) if overshoot else math.nan,
        "overshoot_mean_deg": float(np.mean(overshoot)) if overshoot else math.nan,
        "settle_one_count_max_s": max(settle) if settle else math.nan,
        "settle_one_count_mean_s": float(np.mean(settle)) if settle else math.nan,
        "hold_ripple_max_deg": float(np.nanmax(ripple)) if ripple else math.nan,
    }
    out["limit_cycle"] = float(out["hold_ripple_max_deg"] > LIMIT_CYCLE_COUNTS * ONE_COUNT_DEG + 1e-9)
    return out


def electrical_energy_j(t, duty_left, duty_right, params: JointParams) -> float:
    """Energy into both bundles: n wires per side at the power each duty gives (Eq. 9, 19)."""
    s = params.si()
    v = s.supply_voltage / (s.n_wires if s.series else 1)
    full = v * v / s.resistance  # one wire at duty 1

    def power(d):
        d = np.clip(np.asarray(d, float), 0.0, 1.0)
        return full * (d if s.pwm_power else d * d) * s.n_wires

    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    return float(np.sum(power(duty_left) + power(duty_right)) * dt)  # duties are held for one period


def control_metrics(rec, params: JointParams, step_period_s: float | None = None) -> dict[str, float]:
    """Everything the controller comparison reports for one run."""
    t, theta, ref = rec["time_s"], rec["theta_deg"], rec["theta_ref_deg"]
    err = ref - theta
    warm = t >= COLD_START_S
    out = {
        "rmse_deg": float(np.sqrt(np.mean(err**2))),
        "rmse_after_start_deg": float(np.sqrt(np.mean(err[warm] ** 2))) if warm.any() else math.nan,
        "peak_abs_error_after_start_deg": float(np.max(np.abs(err[warm]))) if warm.any() else math.nan,
        "peak_temp_c": float(max(np.max(rec["temp_left_c"]), np.max(rec["temp_right_c"]))),
        "peak_stress_mpa": float(max(np.max(rec["stress_left_mpa"]), np.max(rec["stress_right_mpa"]))),
        "energy_j": electrical_energy_j(t, rec["duty_left"], rec["duty_right"], params),
    }
    if step_period_s is not None:
        out.update(step_response(t, theta, ref, step_period_s))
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
