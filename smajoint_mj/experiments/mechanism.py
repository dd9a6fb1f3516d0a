"""The experiments on any mechanism (docs/mechanisms.md): open loop on one channel; step, sine
and excite on its measured joints, a controller per joint; many variants of one mechanism at once.

The experiments are the paper's (:data:`~smajoint_mj.experiments.paper.EXPERIMENTS`), moved onto a
joint by its reference span (``reference_span_deg`` / ``_mm`` in its table, default 30: Section
4.3-4.4's +-30 deg). The paper's reference r (deg, within +-30) becomes, on a joint of span s,

* ``r * s / 30`` on a joint with a flexor and an extensor (both ways, as the paper's joint);
* ``(r + 30) * s / 60`` on a joint driven one way (a spring returns it): the same shape in [0, s].

Each joint's controller is the experiment's own, or any model-free controller of the registry
(:data:`MODEL_FREE_CONTROLLERS`), with its gains divided by the same scale (the gains are per
degree of the paper's reference), so a joint of span 30 driven both ways runs the paper's
controller as it is. The thermal guard (:class:`controllers.guard.ThermalGuard`) sits under it
as on the joint, bundle by bundle (:func:`joint_guard`). Several joints run as arrays of one per joint (the
loop's batch form); :func:`joint_columns` names every column after its joint or channel
(``theta_<joint>_deg``, ``position_<joint>_mm``, ``duty_<channel>``: :mod:`smajoint_mj.core.columns`),
and the metrics of a joint are named ``<joint>.<metric>`` when there are several (``_mm`` for
``_deg`` on a slide). Nothing here is compared with the paper's numbers.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from smajoint_mj.core.mechanism import MeasuredJoint, Mechanism
from smajoint_mj.core.params import JointParams
from smajoint_mj.experiments.loop import Recording, run_loop
from smajoint_mj.experiments.paper import (
    EXPERIMENTS,
    SINE_AMPLITUDE_DEG,
    RunResult,
    compute_metrics,
    make_controller,
)
from smajoint_mj.experiments.spec import RunOptions

MECHANISM_EXPERIMENTS = ("open-loop", "step", "sine", "excite")
PAPER_SPAN = SINE_AMPLITUDE_DEG  # the paper's references span +-30 deg (Section 4.3-4.4)


def unit_per_paper_deg(joint: MeasuredJoint) -> float:
    """How far the joint's reference moves (deg or mm) per degree of the paper's."""
    return joint.reference_span / (2 * PAPER_SPAN if joint.one_sided else PAPER_SPAN)


def joint_reference(name: str, opts: RunOptions, joints: list[MeasuredJoint]) -> Callable[[float], float | np.ndarray]:
    """The experiment's reference on each joint (a float for one joint, an array for several)."""
    paper = EXPERIMENTS[name].reference(opts)
    scale = np.array([unit_per_paper_deg(j) for j in joints])
    offset = np.array([PAPER_SPAN if j.one_sided else 0.0 for j in joints])
    if len(joints) == 1:
        s, o = float(scale[0]), float(offset[0])
        return lambda t: (paper(t) + o) * s
    return lambda t: (paper(t) + offset) * scale


# The registry's closed-loop controllers that need no model of the plant: they run on any joint.
# The model-based ones (cascade, bias-pi, safe-bias-pi: controllers/cascade.py) invert the paper
# joint's model (its wire pair on Eq. 10-12's pulley transmission), which a mechanism's joint has not.
MODEL_FREE_CONTROLLERS = ("pi", "signed-pi")
# Gains per degree of the paper's reference (duty per deg, per deg s, per deg/s): divided by a joint's scale.
PER_DEGREE_GAINS = ("kp", "ki", "kff")


def check_controller(controller: str) -> None:
    """A ValueError of one line (naming why) if ``controller`` does not run on a mechanism's joint."""
    from controllers.registry import spec

    s = spec(controller)  # an unknown name: ControllerParamError (a ValueError), naming the known ones
    if not s.closed_loop:
        raise ValueError(f"'{controller}' is an open-loop controller (closed loop on a mechanism: "
                         f"{', '.join(MODEL_FREE_CONTROLLERS)})")
    if controller not in MODEL_FREE_CONTROLLERS:
        raise ValueError(f"'{controller}' is model-based: it is designed on the paper joint's model (its wire pair "
                         "on the pulley transmission, controllers/cascade.py), which a mechanism's joint has not "
                         f"(on a mechanism: {', '.join(MODEL_FREE_CONTROLLERS)})")


def heating_rate(params: JointParams) -> float:
    """K/s a wire of ``params`` heats at full duty before it loses heat: its Joule power over its
    heat capacity (Eq. 9, 19), the same for any length and diameter on the same volts per metre."""
    from controllers.thermal import HeatLaw

    law = HeatLaw.from_params(params)
    return law.full_power / law.heat_capacity


def excite_scale(joints: list[MeasuredJoint], variants: list[Mechanism] | None, n_variants: int = 1):
    """Each channel's duty factor for the excitation program (joint by joint, flexor and extensor,
    variant by variant; None without the mechanism): the program (controllers/excitation.py) is
    designed on the paper joint's wires at Section 4.1's 4.5 V; on a channel that heats its wire at
    another rate at full duty, its duties are scaled so that they deliver the same heating (Eq. 19:
    the power goes with the duty's square on the average-voltage law, with the duty on PWM)."""
    if not variants:
        return None
    from smajoint_mj.core.params import JointParams

    paper = heating_rate(JointParams())
    out = []
    for v in variants:
        for j in joints:
            row = []
            for channel in (j.flexor, j.extensor):
                if not channel:
                    row.append(0.0)
                    continue
                params = v.bundle_on(channel).params
                ratio = paper / heating_rate(params)
                row.append(ratio if params.drive.power_model == "pwm" else ratio ** 0.5)
            out.append(row)
    return np.array(out)


def joint_controller(name: str, joints: list[MeasuredJoint], opts: RunOptions, n_variants: int = 1,
                     controller: str | None = None, gains: dict | None = None, variants: list[Mechanism] | None = None):
    """The controller of every joint (of every variant): the experiment's own, or ``controller``
    (:data:`MODEL_FREE_CONTROLLERS`), with ``gains`` over its defaults (the experiment's gains for
    its own), the gains of :data:`PER_DEGREE_GAINS` over :func:`unit_per_paper_deg`; ``excite``:
    one seeded program per joint."""
    exp = EXPERIMENTS[name]
    if name == "excite":
        from controllers.excitation import JointPrograms

        return JointPrograms(len(joints) * n_variants, opts.seed or 0, scale=excite_scale(joints, variants, n_variants))
    if not exp.closed_loop:
        return make_controller(name)
    from controllers.registry import spec

    chosen = controller or exp.controller
    check_controller(chosen)
    s = spec(chosen)
    given = {**(exp.gains if chosen == exp.controller else {}), **(gains or {})}
    s.check(given)  # the gains as given (per degree of the paper's reference), before the scale
    scale = np.tile([unit_per_paper_deg(j) for j in joints], n_variants)
    sets = [s.check({k: (v / x if k in PER_DEGREE_GAINS else v) for k, v in given.items()}) for x in scale]
    if len(sets) == 1:
        return s.make(None, **sets[0])
    return s.make(None, **{k: np.array([g[k] for g in sets]) for k in sets[0]})  # one gain set per joint


def joint_guard(variants: list[Mechanism], drives: list[tuple[str, str]]):
    """The thermal guard of a run on ``drives`` (one (flexor, extensor) channel pair per joint) of
    every variant: per joint, its left wire is the flexor's bundle and its right wire the
    extensor's, each capped on its own temperature estimate, on the heat law of its bundle (wire,
    channel, fan) with the mechanism's ``[control]`` limit and margin. One joint: floats, several: arrays.
    The guard models a joint's two wires with one heat law: a joint whose flexor and extensor
    bundles heat differently is a ValueError (run it with the guard off)."""
    from controllers.guard import ThermalGuard
    from controllers.thermal import HeatLaw

    designs = []
    for v in variants:
        for flex, ext in drives:
            params = v.bundle_on(flex or ext).params
            if flex and ext:
                other = v.bundle_on(ext).params
                if any(HeatLaw.from_params(params, fan) != HeatLaw.from_params(other, fan) for fan in (True, False)):
                    raise ValueError(f"the thermal guard models a joint's two bundles with one heat law, and "
                                     f"{v.name}'s bundles on channels {flex!r} and {ext!r} heat differently "
                                     "(wire, channel or fan): run it with the guard off (--no-guard)")
            designs.append(dataclasses.replace(params, control=v.control))
    return ThermalGuard(designs if len(designs) > 1 else designs[0])


def guard_meta(rec: Recording, guard, mech: Mechanism) -> dict:
    """The summary's ``guard`` of a run on a mechanism (as the joint's,
    :func:`~smajoint_mj.experiments.paper.guard_summary`): what the guard did on any joint, and the
    hottest bundle's true peak (the loop's recording, before :func:`joint_columns`)."""
    from smajoint_mj.experiments.paper import guard_summary

    def hottest(cols):
        return np.max(np.column_stack(cols), axis=1)

    c = rec.columns
    reduced = {"time_s": c["time_s"]}
    if "guard_active" in c:
        for key in ("guard_active", "guard_cut_left", "guard_cut_right"):
            reduced[key] = c[key] if c[key].ndim == 1 else hottest([c[key]])
    temps = [c[f"temp_{b.name}_c"] for b in mech.bundles if f"temp_{b.name}_c" in c]
    if temps:
        reduced["temp_left_c"] = reduced["temp_right_c"] = hottest(temps)
    return guard_summary(Recording(reduced), guard, mech.joint_params())


def joint_params(mech: Mechanism, joint: int = 0) -> JointParams:
    """The parameter set a joint's metrics read (its sensor's one-count band) and the loop's period."""
    return mech.joint_params(joint)


def metric_key(key: str, joint: MeasuredJoint, several: bool) -> str:
    key = key.replace("_deg", "_mm") if joint.slide else key
    return f"{joint.name}.{key}" if several else key


def joint_metrics(name: str, rec: Recording, opts: RunOptions, mech: Mechanism,
                  joints: list[MeasuredJoint]) -> dict[str, float]:
    """Each joint's metrics of experiment ``name`` (the loop's recording, before :func:`joint_columns`)."""
    out: dict[str, float] = {}
    several = len(joints) > 1
    for i, j in enumerate(joints):
        one = rec.variant(i) if several else rec
        if name == "excite":  # the program's coverage per joint; the wire temperature over every bundle
            theta = one["theta_deg"]
            on = (one["duty_left"] > 0) | (one["duty_right"] > 0)
            m = {"angle_min_deg": float(np.min(theta)), "angle_max_deg": float(np.max(theta)),
                 "heated_fraction": float(np.mean(on))}
        else:
            m = compute_metrics(name, one, opts, joint_params(mech, mech.joint_index(j.name)))
        out.update({metric_key(k, j, several): v for k, v in m.items()})
    temps = [rec[f"temp_{b.name}_c"] for b in mech.bundles if f"temp_{b.name}_c" in rec.columns]
    if temps:
        out["peak_wire_temp_c"] = float(np.max([np.max(t) for t in temps]))
    return out


def _position(joint: MeasuredJoint) -> tuple[str, str]:
    return ("position", "mm") if joint.slide else ("theta", "deg")


def joint_columns(rec: Recording, joints: list[MeasuredJoint], drives: list[tuple[str, str]],
                  bundles: dict[str, str] | None = None) -> dict[str, np.ndarray]:
    """The loop's columns named after the mechanism: a joint's position ``theta_<joint>_deg`` (a
    hinge) or ``position_<joint>_mm`` (a slide), its ``..._ref_...``, ``error_<joint>_<unit>`` and
    ``..._true_...``; the duties ``duty_<channel>`` (a joint's missing extensor: none); the thermal
    guard's terms per channel and bundle (``guard_cap_<channel>``, ``t_guard_<bundle>_c``; ``bundles``:
    channel -> bundle name); any other per-joint column (a controller's terms) ``<column>_<joint>``;
    the rest as they are."""
    several = len(joints) > 1
    bundles = bundles or {}
    out: dict[str, np.ndarray] = {}
    for name, col in rec.columns.items():
        per_joint = col.ndim == 2 if several else name in _JOINT_NAMED or name in _SIDE_NAMED
        if not per_joint:
            out[name] = col
            continue
        for i, (j, channels) in enumerate(zip(joints, drives)):
            x = col[:, i] if several else col
            pos, unit = _position(j)
            if name in _JOINT_NAMED:
                out[_JOINT_NAMED[name].format(pos=pos, joint=j.name, unit=unit)] = x
            elif name in _SIDE_NAMED:
                pattern, side = _SIDE_NAMED[name]
                channel = channels[side]
                if channel:  # a joint's missing extensor: none
                    out[pattern.format(channel=channel, bundle=bundles.get(channel, channel))] = x
            else:
                out[f"{name}_{j.name}"] = x
    return out


def name_row(row: dict, joints: list[MeasuredJoint], drives: list[tuple[str, str]],
             bundles: dict[str, str] | None = None) -> dict:
    """One tick's row (the loop's names; arrays of one per joint for several) named as
    :func:`joint_columns` names a recording's columns (a live viewer's rows)."""
    several = len(joints) > 1
    one = Recording({k: np.asarray(v, float)[None] if several and np.ndim(v) else np.array([v], float)
                     for k, v in row.items()})
    return {k: float(v[0]) for k, v in joint_columns(one, joints, drives, bundles).items()}


_JOINT_NAMED = {"theta_deg": "{pos}_{joint}_{unit}", "theta_ref_deg": "{pos}_ref_{joint}_{unit}",
                "error_deg": "error_{joint}_{unit}", "theta_true_deg": "{pos}_true_{joint}_{unit}"}
# the loop's left (a joint's flexor, 0) and right (its extensor, 1) columns, by channel or bundle
_SIDE_NAMED = {f"{stem}_{side}{tail}": (f"{stem}_{{{part}}}{tail}", k)
               for stem, tail, part in (("duty", "", "channel"), ("guard_cap", "", "channel"),
                                        ("guard_cut", "", "channel"), ("t_guard", "_c", "bundle"),
                                        ("sigma_guard", "_mpa", "bundle"))
               for k, side in enumerate(("left", "right"))}


def run_drives(name: str, mech: Mechanism, joints: list[str] | None = None,
               channel: str | None = None) -> tuple[list[MeasuredJoint], list[tuple[str, str]], str | None]:
    """(the joints a run measures, their (flexor, extensor) channels, the open-loop channel):
    open loop on ``channel`` (the joint it drives), else ``joints`` (names; default every measured joint)."""
    if name == "open-loop":
        index, channel = open_loop_drive(mech, channel)
        return [mech.joints[index]], [(channel, "")], channel
    chosen = [mech.joints[mech.joint_index(n)] for n in joints] if joints else list(mech.joints)
    return chosen, [(j.flexor, j.extensor) for j in chosen], None


def run_mechanism(name: str, mech: Mechanism, joints: list[str] | None = None, channel: str | None = None,
                  duration: float | None = None, freq: float | None = None, seed: int | None = None,
                  on_tick=None, sim=None, accelerate: bool = True, controller: str | None = None,
                  gains: dict | None = None, guard: bool = True, plant=None) -> RunResult:
    """Experiment ``name`` on ``mech``: open loop on ``channel`` (the joint it drives measured),
    or closed loop / excite on ``joints`` (names; default every measured joint), under
    ``controller`` (a name, :func:`joint_controller`; default the experiment's own) with ``gains``,
    and the thermal guard per bundle (:func:`joint_guard`) unless ``guard`` is False.

    ``plant``: the plant to run on instead of the simulated mechanism (the emulated board, whose
    simulated plant is the mechanism: :mod:`smajoint_mj.cli.hardware`), with its channels wired as
    the run's ``drives``. A closed-loop run under the PI on the simulated mechanism runs its ticks
    compiled (:mod:`smajoint_mj.sim.mechanism_loop`: the same numbers as the loop's Python tick)
    unless ``accelerate`` is False; a run whose physics diverges there is run again on the Python
    tick, which ends it at the tick it diverged, as every run does."""
    from smajoint_mj.sim.mechanism import MechanismSim
    from smajoint_mj.sim.mechanism_plant import MechanismPlant

    exp = EXPERIMENTS[name]
    opts = exp.resolve(RunOptions(freq_hz=freq, seed=seed))
    duration = duration if duration is not None else exp.duration_s(opts)
    chosen, drives, channel = run_drives(name, mech, joints, channel)
    simulated = plant is None
    if simulated:
        sim = sim if sim is not None else MechanismSim(mech)
        plant = MechanismPlant(sim, joints=[j.name for j in chosen], drives=drives)
    law = joint_controller(name, chosen, opts, controller=controller, gains=gains, variants=[mech])
    cap = joint_guard([mech], drives) if guard else None
    reference = joint_reference(name, opts, chosen)
    period = mech.control.period_s
    rec = None
    if simulated and accelerate and exp.closed_loop and exp.fan and _compiled_applies(plant, law, cap):
        rec = _compiled_loop(plant, law, reference, duration, period, on_tick, guard=cap)
        if rec is None:  # the physics diverged: the Python tick from the start, on a fresh plant
            plant = MechanismPlant(MechanismSim(mech), joints=[j.name for j in chosen], drives=drives)
            law = joint_controller(name, chosen, opts, controller=controller, gains=gains, variants=[mech])
            cap = joint_guard([mech], drives) if guard else None
    if rec is None:
        rec = run_loop(plant, law, reference, duration, period, fan=exp.fan, on_tick=on_tick, guard=cap)
    metrics = joint_metrics(name, rec, opts, mech, chosen) if len(rec) else {}
    meta = {"experiment": name, "duration_s": duration, "period_s": period, "interrupted": rec.interrupted,
            "error": rec.error, "mechanism": mech.name, "joints": [j.name for j in chosen],
            "units": [_position(j)[1] for j in chosen], "channels": [c for d in drives for c in d if c],
            "bundles": [b.name for b in mech.bundles], "closed_loop": exp.closed_loop,
            "controller": controller or exp.controller}
    if channel is not None:
        meta.update(channel=channel, joint=chosen[0].name)
    for key in exp.options:
        meta[key] = getattr(opts, key)
    meta["guard"] = guard_meta(rec, cap, mech) if len(rec) else {"on": cap is not None}
    named = dataclasses.replace(rec, columns=joint_columns(rec, chosen, drives, _bundle_names(mech)))
    return RunResult(name, named, metrics, meta)


def _bundle_names(mech: Mechanism) -> dict[str, str]:
    return {b.channel: b.name for b in mech.bundles}


def _compiled_applies(plant, controller, guard=None) -> bool:
    from smajoint_mj.sim import mechanism_loop

    return mechanism_loop.applies(plant, controller, guard)


def _compiled_loop(plant, controller, reference, duration: float, period: float, on_tick,
                   keep_partial: bool = True, guard=None) -> Recording | None:
    """The run on :mod:`smajoint_mj.sim.mechanism_loop`'s compiled tick (where :func:`_compiled_applies`),
    or None if the physics diverged (the caller runs the Python tick). ``keep_partial=False``: a
    signal propagates (a study's batch)."""
    from smajoint_mj.core import signals
    from smajoint_mj.core.plant import NonFiniteState
    from smajoint_mj.experiments.loop import tick_count
    from smajoint_mj.sim import mechanism_loop

    n = tick_count(duration, period)
    refs = np.array([reference(k * period) for k in range(n)], float)
    signals.moment("run")
    try:
        cols, stopped_by = mechanism_loop.run_ticks(plant, controller, refs, period,
                                                    None if on_tick is None else lambda k: on_tick(k, None),
                                                    guard=guard)
    except NonFiniteState:
        return None
    if stopped_by and not keep_partial:
        raise KeyboardInterrupt(stopped_by)
    if any(not np.isfinite(c).all() for c in cols.values()):
        return None
    if not keep_partial:
        return Recording(cols, planned_ticks=n)
    signals.hold()  # as the loop: from here until the results are written, a signal only is noted
    return Recording(cols, interrupted=bool(stopped_by), stopped_by=stopped_by, planned_ticks=n)


def open_loop_drive(mech: Mechanism, channel: str | None) -> tuple[int, str]:
    """(measured joint index, channel) of an open-loop run on ``channel`` (default: the first
    joint's flexor); a ValueError naming the channels if it is not one."""
    if channel is None:
        first = mech.joints[0]
        return 0, first.flexor or first.extensor or mech.channels[0]
    if channel not in mech.channels:
        raise ValueError(f"{channel}: not a channel of {mech.name} (channels: {', '.join(mech.channels)})")
    for i, j in enumerate(mech.joints):
        if channel in (j.flexor, j.extensor):
            return i, channel
    return 0, channel


def run_mechanism_batch(name: str, variants: list[Mechanism], duration: float | None = None,
                        freq: float | None = None, seed: int | None = None, on_tick=None,
                        accelerate: bool = True, guard: bool = True) -> list[RunResult]:
    """Experiment ``name`` on every variant of a mechanism at once (one world, one compiled call
    a step over every variant's bundles); one RunResult per variant, its metrics as a run alone.
    Open loop runs the first joint's flexor; the others run every measured joint; the thermal
    guard per bundle of every variant unless ``guard`` is False. A signal or an error propagates
    (a study's batch keeps nothing partial)."""
    from smajoint_mj.sim.mechanism import MechanismSim
    from smajoint_mj.sim.mechanism_plant import MechanismPlant

    exp = EXPERIMENTS[name]
    opts = exp.resolve(RunOptions(freq_hz=freq, seed=seed))
    duration = duration if duration is not None else exp.duration_s(opts)
    mech = variants[0]
    chosen, drives, _ = run_drives(name, mech)
    sim = MechanismSim(variants)
    plant = MechanismPlant(sim, joints=[j.name for j in chosen], drives=drives)
    n, nj = len(variants), len(chosen)
    reference = joint_reference(name, opts, chosen * n if nj * n > 1 else chosen)
    period = mech.control.period_s
    controller = joint_controller(name, chosen, opts, n, variants=variants)
    cap = joint_guard(variants, drives) if guard else None
    tick = None if on_tick is None else lambda k, row: on_tick(k)
    rec = None
    if accelerate and exp.closed_loop and exp.fan and _compiled_applies(plant, controller, cap):
        rec = _compiled_loop(plant, controller, reference, duration, period, tick, keep_partial=False, guard=cap)
        if rec is None:  # the physics diverged: the Python tick from the start, on a fresh plant
            plant = MechanismPlant(MechanismSim(variants), joints=[j.name for j in chosen], drives=drives)
            controller = joint_controller(name, chosen, opts, n, variants=variants)
            cap = joint_guard(variants, drives) if guard else None
    if rec is None:
        rec = run_loop(plant, controller, reference, duration, period, fan=exp.fan, on_tick=tick, keep_partial=False,
                       guard=cap)
    out = []
    for v, variant in enumerate(variants):
        cols = {}
        for key, col in rec.columns.items():
            if col.ndim == 2 and col.shape[1] == n * nj:  # per joint of every variant
                cols[key] = col[:, v * nj:(v + 1) * nj] if nj > 1 else col[:, v]
            elif col.ndim == 2 and col.shape[1] == n:  # per variant (a bundle's state)
                cols[key] = col[:, v]
            else:
                cols[key] = col
        one = Recording(cols, planned_ticks=rec.planned_ticks)
        meta = {"experiment": name, "duration_s": duration, "period_s": period, "batch_index": v,
                "batch_size": n, "mechanism": mech.name}
        out.append(RunResult(name, one, joint_metrics(name, one, opts, variant, chosen), meta))
    return out


def is_finite_run(rec: Recording) -> str:
    """The first non-finite column of a mechanism's run, and when ("" if none)."""
    for key, col in rec.columns.items():
        if np.issubdtype(col.dtype, np.floating):
            bad = np.argwhere(~np.isfinite(col))
            if bad.size:
                return f"{key} non-finite at t = {rec.columns['time_s'][bad[0][0]]:.3f} s"
    return ""



BOARD_FULL_POWER_MAX_S = 3.0  # the firmware's hard limit on its full-power budget (hardware/PROTOCOL.md)


def board_full_power_s(mech: Mechanism, drives: list[tuple[str, str]], base_s: float) -> float:
    """The firmware's full-power budget for a run of ``mech`` on ``drives``: ``base_s`` (the paper
    joint's, the firmware's default 1 s) times how much more slowly the fastest-heating wire on
    the board's channels heats than the paper joint's (:func:`heating_rate`), so it trips at the
    same temperature rise; never below ``base_s``, at most the firmware's 3 s."""
    from smajoint_mj.core.params import JointParams

    rates = [heating_rate(mech.bundle_on(c).params) for d in drives for c in d if c]
    return min(max(base_s, base_s * heating_rate(JointParams()) / max(rates)), BOARD_FULL_POWER_MAX_S)


def run_mechanism_hil(name: str, plant, params: JointParams, mech: Mechanism | None = None,
                      channel: str | None = None, controller_name: str | None = None, gains: dict | None = None,
                      duration: float | None = None, freq: float | None = None, seed: int | None = None,
                      on_tick=None, guard=True, controller=None, warmup_s=None, **_) -> RunResult:
    """Experiment ``name`` on the board ``plant`` (a :class:`~hardware.serial_plant.SerialPlant`,
    emulated or real) driving ``mech``: :func:`run_mechanism` on it, the result's meta carrying
    the link's counters as :func:`~smajoint_mj.experiments.board.run_hil`'s does. The signature is
    the runner's of :func:`~smajoint_mj.cli.common.run_with_progress` (``controller`` and
    ``warmup_s``: checked None by the command line; ``guard``: on unless False)."""
    from hardware.connect import hil_summary

    run = run_mechanism(name, mech, channel=channel, duration=duration, freq=freq, seed=seed, on_tick=on_tick,
                        controller=controller_name, gains=gains, guard=guard is not False, plant=plant)
    run.meta["hil"] = hil_summary(plant, False)
    return run
