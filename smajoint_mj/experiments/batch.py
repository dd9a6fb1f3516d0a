"""An experiment on many joint variants at once: the batched plant of :mod:`smajoint_mj.sim.batch`
driven at the control period, one RunResult per variant (``smajoint sweep``, ``tune``)."""
from __future__ import annotations

import numpy as np

from smajoint_mj.core import signals
from smajoint_mj.core.params import ZERO_C_K, JointParams
from smajoint_mj.core.plant import delay_steps, quantize_duty
from smajoint_mj.core.sensor import Encoder
from smajoint_mj.core.sma import S_STRAIN, S_STRESS, S_TEMP, S_XI
from smajoint_mj.experiments.loop import Recording, fan_command, tick_count
from smajoint_mj.experiments.paper import EXPERIMENTS, RunResult, compute_metrics, default_controller
from smajoint_mj.experiments.spec import RunOptions
from smajoint_mj.sim.batch import BatchJoint, per_variant
from smajoint_mj.sim.model import SIDES


def run_batch(name: str, variants: list[JointParams], duration: float | None = None,
              freq: float | None = None, on_tick=None, seed: int | None = None,
              controller=None) -> list[RunResult]:
    """Run experiment ``name`` on every variant at once; one RunResult per variant.

    The same controller law and sensor model as a single run, vectorised: the PI state,
    the ADC quantisation and the 8-bit duty are arrays over the variants. ``controller``
    (default: the experiment's own) must take arrays of angles, one per variant; its gains
    may be arrays too (one set per variant: how ``smajoint tune`` evaluates candidates).
    Variants whose sensors differ (noise, resolution) are each measured through their own.
    """
    exp = EXPERIMENTS[name]
    opts = exp.resolve(RunOptions(freq_hz=freq, seed=seed))
    duration = duration if duration is not None else exp.duration_s(opts)
    joint = BatchJoint(variants)
    period = variants[0].control.period_s
    sensors = [p.sensor for p in variants]
    if all(sp == sensors[0] for sp in sensors):
        measure = Encoder(sensors[0]).measure
    else:
        encoders = [Encoder(sp) for sp in sensors]

        def measure(theta):
            return np.array([enc.measure(float(x)) for enc, x in zip(encoders, theta)])
    levels = variants[0].drive.pwm_levels
    delay = delay_steps(variants[0].control.actuation_delay_s, joint.dt)  # as SimPlant.write
    controller = controller if controller is not None else default_controller(name, opts)
    reference = exp.reference(opts)
    n_ticks = tick_count(duration, period)
    n = joint.n
    cols = {k: np.empty((n_ticks, n)) for k in (
        "theta_deg", "duty_left", "duty_right", "temp_left_c", "temp_right_c", "xi_left", "xi_right",
        "stress_left_mpa", "stress_right_mpa", "strain_left", "strain_right", "theta_true_deg")}
    ref_col, time_col, fan_col = np.empty(n_ticks), np.empty(n_ticks), np.empty(n_ticks)
    s = joint.wires.state
    # per-side views of the wire state (updated in place by every step), made once
    temp, xi, stress, eps = (s.array[row].reshape(n, 2) for row in (S_TEMP, S_XI, S_STRESS, S_STRAIN))
    pending = None  # the drive on its way to the pins (as SimPlant: it acts `delay` steps after its sample)
    signals.moment("run")  # the batched plant is built, the first tick is next
    for k in range(n_ticks):
        t = k * period
        if pending is not None:
            joint.run(min(delay, round(t / joint.dt) - round(joint.time_s / joint.dt)))
            joint.set_drive(*pending)
        joint.run(round(t / joint.dt) - round(joint.time_s / joint.dt))
        theta_true = joint.theta_rad
        theta_deg = np.degrees(measure(theta_true))
        ref = reference(t)
        left, right = controller.update(ref, theta_deg, period)
        left = quantize_duty(per_variant(left, n), levels)
        right = quantize_duty(per_variant(right, n), levels)
        fan = fan_command(controller, exp.fan)
        if delay:
            pending = (left, right, fan)
        else:
            joint.set_drive(left, right, fan)
        fan_col[k] = fan
        time_col[k], ref_col[k] = t, ref
        cols["theta_deg"][k], cols["theta_true_deg"][k] = theta_deg, np.degrees(theta_true)
        cols["duty_left"][k], cols["duty_right"][k] = left, right
        for j, side in enumerate(SIDES):
            cols[f"temp_{side}_c"][k] = temp[:, j] - ZERO_C_K
            cols[f"xi_{side}"][k] = xi[:, j]
            cols[f"stress_{side}_mpa"][k] = np.maximum(stress[:, j], 0.0) * 1e-6  # the wire carries max(s, 0)
            cols[f"strain_{side}"][k] = eps[:, j]
        if on_tick is not None:
            on_tick(k)
    joint.set_drive(0.0, 0.0, True)
    results = []
    for i in range(n):
        c = {"time_s": time_col, "theta_ref_deg": ref_col, "error_deg": ref_col - cols["theta_deg"][:, i],
             "fan": fan_col,
             **{key: v[:, i].copy() for key, v in cols.items()}}
        rec = Recording(c)
        meta = {"experiment": name, "duration_s": duration, "period_s": period, "batch_index": i,
                "batch_size": n}
        for key in exp.options:
            meta[key] = getattr(opts, key)
        results.append(RunResult(name, rec, compute_metrics(name, rec, opts), meta))
    return results
