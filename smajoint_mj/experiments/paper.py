"""The paper's experiments (Section 4), each runnable on any plant.

=============  ==========  ====================================================
name           figure      what runs
=============  ==========  ====================================================
open-loop      Fig. 8      left side at 4.5 V (full duty) for 2 s, 15 s in all
step           Fig. 9      staircase 0 -> 30 -> -30 -> 0 deg, 10 deg every 5 s
sine           Fig. 10-11  30 deg sinusoid, any frequency (paper: 0.05, 0.1 Hz)
design-sweep   Fig. 3      rotation vs wire length and radius difference, 2 %
=============  ==========  ====================================================

All runs have the fan on, as in Section 4 (4.2 does not say; 4.3 and 4.4 do).
"""
from __future__ import annotations

import bisect
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from controllers import PI_PRESETS
from controllers.registry import make_controller as make_named_controller
from smajoint_mj.core.metrics import (
    disturbance_metrics,
    frequency_metrics,
    open_loop_metrics,
    safety_metrics,
    step_metrics,
    tracking_metrics,
)
from smajoint_mj.core.params import JointParams
from smajoint_mj.core.plant import Plant
from smajoint_mj.core.sensor import one_count_deg
from smajoint_mj.experiments.loop import Recording, run_loop, tick_count
from smajoint_mj.experiments.spec import Experiment, Registry, RunOptions

STEP_PERIOD_S = 5.0  # Section 4.3: a step every 5 s
STEP_LEVELS_DEG = (10, 20, 30, 20, 10, 0, -10, -20, -30, -20, -10, 0)  # Section 4.3
STEP_PHASES = {"increase_1": range(0, 3), "decrease": range(3, 9), "increase_2": range(9, 12)}
SINE_AMPLITUDE_DEG = 30.0  # Section 4.4
OPEN_LOOP_ON_S = 2.0  # Section 4.2
OPEN_LOOP_DURATION_S = 15.0  # Section 4.2
EXCITE_DURATION_S = 60.0  # about one cycle of the program (controllers/excitation.py)
# The wire-temperature ceiling the identification run reports against. An assumption, not from
# the paper: well above A_f plus its stress shift (~105 C at 100 MPa), and below the ~150 C over
# which NiTi actuator wires lose their trained stroke when held there.
WIRE_TEMP_CEILING_C = 150.0

# What the paper reports, for the comparison table (value, where it is stated).
PAPER_VALUES: dict[str, dict[str, tuple[float, str]]] = {
    "open-loop": {
        "peak_angle_deg": (30.0, "Section 4.2, Fig. 8: 'rapidly increased to approximately 30 deg'"),
        "final_angle_deg": (0.0, "Section 4.2, Fig. 8: 'decreased to approximately 0 deg'"),
    },
    "step": {
        "rmse_deg": (2.84, "Section 4.3"),
        "response_time_mean_s": (0.77, "Section 4.3"),
        "response_time_increase_1_s": (0.37, "Section 4.3, first phase"),
        "response_time_decrease_s": (0.95, "Section 4.3, second phase"),
        "response_time_increase_2_s": (0.78, "Section 4.3, third phase"),
    },
    "sine-0.05": {
        "rmse_deg": (0.77, "Section 4.4, Fig. 10"),
        "peak_abs_error_deg": (2.56, "Section 4.4, Fig. 10"),
    },
    "sine-0.1": {
        "rmse_deg": (0.93, "Section 4.4, Fig. 11"),
        "peak_abs_error_deg": (2.77, "Section 4.4, Fig. 11"),
    },
    "design-sweep": {
        "angle_l80_dr2_deg": (90.0, "Section 2, Fig. 3: ~90 deg for l = 80 mm, r1 - r2 = 2 mm"),
    },
}


def staircase(t: float) -> float:
    """Fig. 9's reference in degrees: 10 deg steps every 5 s, 0 -> 30 -> -30 -> 0."""
    k = min(int(t // STEP_PERIOD_S), len(STEP_LEVELS_DEG) - 1)
    return float(STEP_LEVELS_DEG[k])


def sinusoid(freq_hz: float, amplitude_deg: float = SINE_AMPLITUDE_DEG) -> Callable[[float], float]:
    return lambda t: amplitude_deg * math.sin(2.0 * math.pi * freq_hz * t)


def _zero(t: float) -> float:
    return 0.0


def excite_metrics(rec, opts, params=None) -> dict[str, float]:
    """The excitation run: what it covered (angle range, time heated) and its safety margin.

    A board measures no wire temperature (the columns are absent there, the metric then NaN)."""
    t, theta = rec["time_s"], rec["theta_deg"]
    on = (rec["duty_left"] > 0) | (rec["duty_right"] > 0)
    out = {"angle_min_deg": float(np.min(theta)), "angle_max_deg": float(np.max(theta)),
           "heated_fraction": float(np.mean(on)), "wire_temp_ceiling_c": WIRE_TEMP_CEILING_C}
    if "temp_left_c" in rec.columns:
        peak = float(np.max(np.maximum(rec["temp_left_c"], rec["temp_right_c"])))
        period = float(t[1] - t[0]) if len(t) > 1 else 0.0
        over = np.maximum(rec["temp_left_c"], rec["temp_right_c"]) > WIRE_TEMP_CEILING_C
        out.update(peak_wire_temp_c=peak, wire_temp_margin_c=WIRE_TEMP_CEILING_C - peak,
                   time_over_ceiling_s=float(np.sum(over) * period))
    return out


# The load-disturbance run (issue's benchmark protocol, not the paper's): a hold, then a torque pulse.
DISTURBANCE_HOLD_DEG = 10.0  # the hold: the first level of Section 4.3's staircase
DISTURBANCE_START_S = 8.0  # the pulse starts once the hold has settled
DISTURBANCE_PULSE_S = 0.5
DISTURBANCE_DURATION_S = 15.0
DISTURBANCE_FRACTION = 0.2  # of one bundle's holding torque at the hold


def holding_torque_nm(params: JointParams, theta_deg: float = DISTURBANCE_HOLD_DEG) -> float:
    """One bundle's torque on the hinge at a hold at ``theta_deg``, N m: its tension n A sigma at the
    stress the quasi-static model gives there (the stretched antagonist, cold martensite:
    sigma = sigma_0 + E_M (r1 - r2)/2 theta / l, Eq. 10-12) times the moment arm (r1 - r2)/2 (Eq. 11)."""
    si = params.si()
    arm = 0.5 * (si.r1 - si.r2)
    sigma = si.prestress + si.E_M * arm * abs(math.radians(theta_deg)) / si.length
    return si.n_wires * si.area * sigma * arm


def disturbance_pulse(opts: RunOptions, params: JointParams):
    """The pulse of the disturbance run: 20 % of one bundle's holding torque, against the hold
    (towards -theta), for 0.5 s from t = 8 s."""
    from smajoint_mj.core.plant import LoadPulse

    return LoadPulse(-DISTURBANCE_FRACTION * holding_torque_nm(params), DISTURBANCE_START_S, DISTURBANCE_PULSE_S)


# The closed-loop bandwidth run (the benchmark's protocol, not the paper's): a stepped sine of
# +-10 deg, a whole number of periods at each frequency, each starting at phase 0 so the reference
# stays continuous; the first period of each is the transient and is left out of the fit.
BANDWIDTH_AMPLITUDE_DEG = 10.0
BANDWIDTH_FREQS_HZ = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.8, 1.0, 1.3, 1.6)
BANDWIDTH_PERIODS = 3


def stepped_sine_segments(freqs_hz=BANDWIDTH_FREQS_HZ, periods: int = BANDWIDTH_PERIODS) -> list[tuple[float, float, float]]:
    """(start s, end s, frequency Hz) of each frequency of the stepped sine."""
    out, t = [], 0.0
    for f in freqs_hz:
        out.append((t, t + periods / f, f))
        t += periods / f
    return out


def stepped_sine(segments, amplitude_deg: float = BANDWIDTH_AMPLITUDE_DEG) -> Callable[[float], float]:
    starts = [a for a, _, _ in segments]

    def ref(t: float) -> float:
        if t < 0.0 or t >= segments[-1][1]:
            return 0.0
        start, _, f = segments[bisect.bisect_right(starts, t) - 1]
        return amplitude_deg * math.sin(2.0 * math.pi * f * (t - start))
    return ref


def bandwidth_metrics(rec, opts, params=None) -> dict[str, float]:
    segs = stepped_sine_segments()
    steady = [(a + (b - a) / BANDWIDTH_PERIODS, b, f) for a, b, f in segs]  # the first period is the transient
    return {**tracking_metrics(rec["time_s"], rec["theta_deg"], rec["theta_ref_deg"]),
            **frequency_metrics(rec["time_s"], rec["theta_deg"], rec["theta_ref_deg"], steady)}


# --- the registry: one entry per experiment ---------------------------------------------
EXPERIMENTS = Registry([
    Experiment(
        "open-loop", "Fig. 8: left wires at 4.5 V for 2 s, 15 s in all", "Fig. 8",
        duration_s=lambda o: OPEN_LOOP_DURATION_S,
        reference=lambda o: _zero,
        metrics=lambda rec, o, p: open_loop_metrics(rec["time_s"], rec["theta_deg"], OPEN_LOOP_ON_S),
        controller="pulse", gains={"on_time_s": OPEN_LOOP_ON_S, "duty": 1.0, "side": 0.0},
        closed_loop=False, sweep_metric="peak_angle_deg", panels=("angle_pulse", "wire"),
        title=lambda o: "Open loop, left wires at 4.5 V for 2 s (cf. Fig. 8)",
        # the firmware's default full-power budget is 1 s; this run holds full power for 2 s
        full_power_s=OPEN_LOOP_ON_S + 0.2, paper_runs=(RunOptions(),)),
    Experiment(
        "step", "Fig. 9: the step staircase 0 -> 30 -> -30 -> 0 deg", "Fig. 9",
        duration_s=lambda o: STEP_PERIOD_S * len(STEP_LEVELS_DEG),
        reference=lambda o: staircase,
        metrics=lambda rec, o, p: step_metrics(rec["time_s"], rec["theta_deg"], rec["theta_ref_deg"],
                                               STEP_PERIOD_S, STEP_PHASES, one_count_deg(p.sensor)),
        controller="pi", gains={"kp": PI_PRESETS["step"].kp, "ki": PI_PRESETS["step"].ki},
        sweep_metric="rmse_deg", panels=("angle", "error", "duty", "wire"),
        title=lambda o: "Step response (cf. Fig. 9)", paper_runs=(RunOptions(),), setpoint=True),
    Experiment(
        "sine", "Fig. 10-11: 30 deg sinusoid tracking", "Fig. 10-11",
        duration_s=lambda o: 2.0 / o.freq_hz,  # two periods
        reference=lambda o: sinusoid(o.freq_hz),
        metrics=lambda rec, o, p: tracking_metrics(rec["time_s"], rec["theta_deg"], rec["theta_ref_deg"]),
        controller="pi", gains={"kp": PI_PRESETS["tracking"].kp, "ki": PI_PRESETS["tracking"].ki},
        sweep_metric="rmse_deg", panels=("angle", "error", "duty", "wire"),
        title=lambda o: f"Tracking, {o.freq_hz:g} Hz (cf. Fig. 10-11)",
        options=("freq_hz",), defaults=RunOptions(freq_hz=0.05),
        paper_runs=(RunOptions(freq_hz=0.05), RunOptions(freq_hz=0.1))),  # Section 4.4
    Experiment(
        "single-step", "one 10 deg step from rest, held 5 s (the first step of Section 4.3)", "Fig. 9",
        duration_s=lambda o: STEP_PERIOD_S,
        reference=lambda o: lambda t: float(STEP_LEVELS_DEG[0]),
        metrics=lambda rec, o, p: step_metrics(rec["time_s"], rec["theta_deg"], rec["theta_ref_deg"],
                                               STEP_PERIOD_S, {"step": range(0, 1)}, one_count_deg(p.sensor)),
        controller="pi", gains={"kp": PI_PRESETS["step"].kp, "ki": PI_PRESETS["step"].ki},
        sweep_metric="response_time_mean_s", panels=("angle", "error", "duty", "wire"),
        title=lambda o: "A single 10 deg step (cf. Fig. 9, first step)", setpoint=True),
    Experiment(
        "disturbance", "a 10 deg hold with a load pulse on the hinge (20 % of a bundle's holding torque, 0.5 s at 8 s)",
        "", duration_s=lambda o: DISTURBANCE_DURATION_S,
        reference=lambda o: lambda t: DISTURBANCE_HOLD_DEG,
        metrics=lambda rec, o, p: {
            **tracking_metrics(rec["time_s"], rec["theta_deg"], rec["theta_ref_deg"]),
            **disturbance_metrics(rec["time_s"], rec["theta_deg"], rec["theta_ref_deg"], DISTURBANCE_START_S,
                                  DISTURBANCE_PULSE_S, one_count_deg(p.sensor))},
        controller="pi", gains={"kp": PI_PRESETS["step"].kp, "ki": PI_PRESETS["step"].ki},
        sweep_metric="disturbance_peak_error_deg", panels=("angle", "error", "duty", "wire"),
        title=lambda o: "Load disturbance during a 10 deg hold", load=disturbance_pulse),
    Experiment(
        "bandwidth", "closed-loop bandwidth: a +-10 deg stepped sine, 0.1 to 1.6 Hz, 3 periods each", "",
        duration_s=lambda o: stepped_sine_segments()[-1][1],
        reference=lambda o: stepped_sine(stepped_sine_segments()),
        metrics=bandwidth_metrics,
        controller="pi", gains={"kp": PI_PRESETS["tracking"].kp, "ki": PI_PRESETS["tracking"].ki},
        sweep_metric="bandwidth_hz", panels=("angle", "error", "duty", "wire"),
        title=lambda o: "Closed-loop bandwidth: +-10 deg stepped sine"),
    Experiment(
        "excite", "identification: seeded pulses, holds, fan-off cooling and PRBS in duty (open loop)", "",
        duration_s=lambda o: EXCITE_DURATION_S,
        reference=lambda o: _zero,
        metrics=excite_metrics,
        controller="excite", closed_loop=False, sweep_metric="angle_max_deg",
        panels=("angle_only", "duty", "wire"),
        title=lambda o: f"Identification excitation (seed {o.seed})",
        options=("seed",), defaults=RunOptions(seed=0),
        # the program's full-duty pulses are at most 0.6 s: within the firmware's default 1 s budget
        full_power_s=None),
])


@dataclass
class RunResult:
    """What one experiment produced: the recording, its metrics, and how it was run."""

    name: str
    recording: Recording
    metrics: dict[str, float]
    meta: dict = field(default_factory=dict)

    @property
    def paper_key(self) -> str:
        exp = EXPERIMENTS.get(self.name)
        if exp is None:
            return self.name
        key = exp.key(RunOptions(freq_hz=self.meta.get("freq_hz")))
        # a run on a mechanism is not the paper's experiment: no paper value is its reference
        return f"{self.meta['mechanism']} {key}" if self.meta.get("mechanism") else key


def options(name: str, freq: float | None = None, seed: int | None = None, warmup_s: float | None = None) -> RunOptions:
    """The run options of experiment ``name`` with its defaults filled in."""
    return EXPERIMENTS[name].resolve(RunOptions(freq_hz=freq, seed=seed, warmup_s=warmup_s))


def default_duration(name: str, freq: float | None = None, seed: int | None = None) -> float:
    return EXPERIMENTS[name].duration_s(options(name, freq, seed))


def make_controller(name: str, controller: str | None = None, gains: dict | None = None, params=None):
    """The controller of experiment ``name``: its default one, or ``controller`` with ``gains``.

    The experiment's own gains apply to its default controller; another controller starts
    from its own defaults. ``gains`` override either.
    """
    exp = EXPERIMENTS[name]
    chosen = controller or exp.controller
    base = dict(exp.gains) if chosen == exp.controller else {}
    return make_named_controller(chosen, {**base, **(gains or {})}, params=params)


def default_controller(name: str, opts: RunOptions, params=None):
    """The experiment's own controller for run options ``opts`` (a seeded program gets the seed)."""
    from controllers.registry import spec

    exp = EXPERIMENTS[name]
    gains = {"seed": opts.seed} if opts.seed is not None and "seed" in spec(exp.controller).gains else {}
    return make_controller(name, gains=gains, params=params)


def make_reference(name: str, freq: float | None = None, seed: int | None = None) -> Callable[[float], float]:
    return EXPERIMENTS[name].reference(options(name, freq, seed))


def run_experiment(
    name: str,
    plant: Plant,
    params: JointParams,
    duration: float | None = None,
    freq: float | None = None,
    controller=None,
    on_tick: Callable[[int, dict], None] | None = None,
    seed: int | None = None,
    warmup_s: float | None = None,
    guard=True,
    commands=None,
) -> RunResult:
    """Run experiment ``name`` on ``plant`` and compute its metrics.

    ``controller`` is a controller object (default: the experiment's own, fresh). ``warmup_s``:
    seconds before the reference starts (:class:`~smajoint_mj.experiments.spec.RunOptions`).
    ``guard``: True (the thermal guard on ``params``, :func:`make_guard`), False (off) or a
    :class:`~controllers.guard.ThermalGuard` (e.g. on a design model). ``commands``: the
    operator's (:class:`~smajoint_mj.experiments.operator.OperatorCommands`), if any.
    """
    exp = EXPERIMENTS[name]
    opts = exp.resolve(RunOptions(freq_hz=freq, seed=seed, warmup_s=warmup_s))
    duration = duration if duration is not None else exp.duration_s(opts)
    controller = controller if controller is not None else default_controller(name, opts, params)
    guard = make_guard(params) if guard is True else (guard or None)
    apply_load(exp, opts, params, plant)
    rec = run_loop(plant, controller, exp.reference(opts), duration, params.control.period_s,
                   fan=exp.fan, on_tick=on_tick, guard=guard, warmup_s=opts.warmup_s,
                   commands=commands)
    return RunResult(name, rec, compute_metrics(name, rec, opts, params), run_meta(name, opts, duration, params, rec, guard))


def apply_load(exp: Experiment, opts: RunOptions, params: JointParams, plant) -> None:
    """Give ``plant`` the experiment's load disturbance (if it has one), moved by the warm-up into the
    plant's clock; a plant without a load input (a real board) is a ValueError."""
    if exp.load is None:
        return
    set_load = getattr(plant, "set_load", None)
    if set_load is None:
        raise ValueError(f"the {exp.name} experiment needs a plant with a load input (the twin, the emulated board)")
    set_load(exp.load(opts, params).shifted(opts.warmup_s or 0.0))


def make_guard(params: JointParams | list[JointParams]):
    """The thermal guard (:class:`~controllers.guard.ThermalGuard`) on ``params`` (one joint, or a
    list of variants), with the limit and the margin of ``params``' ``[control]``."""
    from controllers.guard import ThermalGuard

    return ThermalGuard(params)


def run_meta(name: str, opts: RunOptions, duration: float, params: JointParams, rec: Recording, guard) -> dict:
    """The summary's meta of one run: how it was run (options, warm-up, the guard) and how it ended."""
    exp = EXPERIMENTS[name]
    meta = {"experiment": name, "duration_s": duration, "period_s": params.control.period_s,
            "interrupted": rec.interrupted, "error": rec.error}
    for key in exp.options:
        meta[key] = getattr(opts, key)
    if opts.warmup_s:
        meta["warmup_s"] = opts.warmup_s
    meta["guard"] = guard_summary(rec, guard, params)
    return meta


def guard_summary(rec: Recording, guard, params: JointParams) -> dict:
    """What the thermal guard did (over the whole run, warm-up included) and, where the plant reports
    the wires' true temperature (simulation), the peak and whether it passed the limit."""
    limit = guard.limit_c if guard is not None else params.control.wire_limit_c
    out: dict = {"on": guard is not None, "limit_c": limit}
    if guard is not None:
        out["conv_margin"] = guard.conv_margin
    out.update(safety_metrics(rec, limit))
    return out


def run_notes(meta: dict) -> list[str]:
    """The lines a run's summary adds under its metrics: the warm-up and what the thermal guard did."""
    lines = []
    if meta.get("warmup_s"):
        lines.append(f"warm-up: {meta['warmup_s']:g} s at the reference's first value before it started "
                     "(metrics over t >= 0)")
    g = meta.get("guard")
    if g is not None:
        if g.get("on_board"):
            lines.append(f"thermal guard: on the board (limit {g['limit_c']:g} C, convection margin "
                         f"{g['conv_margin']:g}); the board does not report its cuts")
        elif not g["on"]:
            lines.append(f"thermal guard: off (--no-guard); limit {g['limit_c']:g} C")
        elif g.get("guard_active_s", 0.0) > 0:
            lines.append(f"thermal guard: capped the duty for {g['guard_active_s']:.2f} s, first at t = "
                         f"{g['guard_first_active_s']:.2f} s, by at most {g['guard_max_cut']:.3f} (limit "
                         f"{g['limit_c']:g} C, convection margin {g['conv_margin']:g})")
        else:
            lines.append(f"thermal guard: on, never acted (limit {g['limit_c']:g} C, convection margin "
                         f"{g['conv_margin']:g})")
        if "peak_temp_c" in g:
            over = " PASSED THE LIMIT" if g["over_limit"] else ""
            lines.append(f"true peak wire temperature: {g['peak_temp_c']:.1f} C{over}")
    return lines


def compute_metrics(name: str, rec: Recording, opts: RunOptions | None, params: JointParams) -> dict[str, float]:
    """Experiment ``name``'s metrics of a run made with ``params`` (its sensor sets the one-count band),
    over the reference's own time (``time_s >= 0``: a warm-up's rows are left out)."""
    rec = rec.since(0.0)
    if len(rec) == 0:
        return {}
    exp = EXPERIMENTS[name]
    return exp.metrics(rec, exp.resolve(opts), params)


def n_ticks(name: str, params: JointParams, duration: float | None, freq: float | None = None,
            seed: int | None = None, warmup_s: float | None = None) -> int:
    d = duration if duration is not None else default_duration(name, freq, seed)
    period = params.control.period_s
    return tick_count(d, period) + (round(warmup_s / period) if warmup_s else 0)


# --- Fig. 3: the design sweep ---------------------------------------------------------
SWEEP_LENGTHS_MM = tuple(range(50, 121, 10))  # Section 2: 50-120 mm in 10 mm steps
SWEEP_DR_MM = tuple(np.round(np.linspace(1.0, 5.0, 41), 3))  # Section 2: 1-5 mm, continuous


def design_sweep(params: JointParams, lengths_mm=SWEEP_LENGTHS_MM, dr_mm=SWEEP_DR_MM,
                 strain: float | None = None) -> RunResult:
    """Rotation for a full stroke of ``strain`` (default eps_L = 2 %), Eq. 12 and the MJCF model.

    Eq. 12 gives theta = 2 l eps / (r1 - r2). The MJCF model's own transmission
    (which differs from (r1 - r2)/2 because the strands converge on the bearing) is
    measured for every radius difference, keeping r1 and moving r2.
    """
    from smajoint_mj.sim.model import load_model, transmission_m_per_rad

    strain = params.wire.max_recoverable_strain if strain is None else strain
    rows: dict[str, list[float]] = {k: [] for k in ("length_mm", "dr_mm", "angle_eq12_deg", "angle_model_deg",
                                                     "transmission_mm_per_rad")}
    ratio = {}
    for dr in dr_mm:
        variant = params.with_overrides({"joint": {"r2_mm": params.joint.r1_mm - float(dr)}})
        ratio[dr] = transmission_m_per_rad(load_model(variant, scene=False))
    for length in lengths_mm:
        for dr in dr_mm:
            stroke = length * 1e-3 * strain
            rows["length_mm"].append(length)
            rows["dr_mm"].append(dr)
            rows["angle_eq12_deg"].append(math.degrees(2 * stroke / (dr * 1e-3)))
            rows["angle_model_deg"].append(math.degrees(stroke / ratio[dr]))
            rows["transmission_mm_per_rad"].append(ratio[dr] * 1e3)
    rec = Recording({k: np.asarray(v, float) for k, v in rows.items()})
    sel = (rec["length_mm"] == 80) & np.isclose(rec["dr_mm"], 2.0)
    metrics = {}
    if sel.any():
        metrics["angle_l80_dr2_deg"] = float(rec["angle_model_deg"][sel][0])
        metrics["angle_l80_dr2_eq12_deg"] = float(rec["angle_eq12_deg"][sel][0])
    return RunResult("design-sweep", rec, metrics, {"experiment": "design-sweep", "strain": strain})
