"""``smajoint mechanisms`` (the shipped mechanisms) and ``--mechanism NAME|DIR`` on the experiments:
open loop on one channel, step, sine and excite on the measured joints (docs/mechanisms.md)."""
from __future__ import annotations

import argparse
import dataclasses

from smajoint_mj.cli.common import MAX_TICKS, UserError, command_group, finish, out_dir
from smajoint_mj.experiments.mechanism import MECHANISM_EXPERIMENTS


@command_group(order=5)
def register(sub) -> None:
    p = sub.add_parser("mechanisms", help="list the shipped mechanisms (models/*/mechanism.toml)")
    p.set_defaults(handler=cmd_mechanisms)


def add_mechanism_options(p: argparse.ArgumentParser, experiment: str | None = None) -> None:
    g = p.add_argument_group("any mechanism (docs/mechanisms.md)")
    g.add_argument("--mechanism", metavar="NAME|DIR",
                   help="run on a mechanism: a shipped one's name (smajoint mechanisms) or a folder with "
                        "mechanism.toml, instead of the paper's joint")
    if experiment in (None, "open-loop"):
        g.add_argument("--channel", metavar="NAME",
                       help="open-loop with --mechanism: the channel the pulse heats (default: the first joint's "
                            "flexor); the joint it drives is the one measured")
    if experiment != "open-loop":
        g.add_argument("--joint", metavar="NAME[,NAME...]",
                       help="with --mechanism: the measured joints to run, a controller each (default: all)")


def cmd_mechanisms(args) -> int:
    from smajoint_mj.core.mechanism import read_mechanism
    from smajoint_mj.sim.mechanism import shipped_mechanisms

    for name, folder in shipped_mechanisms().items():
        mech = read_mechanism(folder)
        print(f"{name:14s} {len(mech.channels)} channel(s), {len(mech.joints)} joint(s): {mech.summary}")
    return 0


def refuse_joint_options(args, command: str) -> None:
    """The paper joint's options that a mechanism does not take: one line each."""
    for flag, given in (("--params", getattr(args, "params", None)), ("--preset", getattr(args, "preset", None)),
                        ("--set", getattr(args, "set", None))):
        if given:
            raise UserError(f"{flag}: a mechanism's parameters are its mechanism.toml's; edit that file instead")
    if getattr(args, "design_params", None):
        raise UserError("--design-params: a mechanism's controllers are model-free (docs/mechanisms.md); "
                        "there is no joint model to design on")
    if getattr(args, "warmup", None):
        raise UserError(f"--warmup: {command} on a mechanism starts its reference at once (no warm-up yet)")
    for flag in ("faults", "fault", "shadow", "shadow_stop", "shadow_level_deg"):
        if getattr(args, flag, None):
            raise UserError(f"--{flag.replace('_', '-')}: the shadow twin and injected faults are the paper joint's "
                            "(docs/shadow.md); not on a mechanism yet")


def mechanism_from_args(args):
    from smajoint_mj.sim.mechanism import load_mechanism

    return load_mechanism(args.mechanism)


def controller_from_args(args) -> tuple[str | None, dict]:
    """``--controller NAME`` and ``--controller-params FILE`` on a mechanism: (the name, or None for
    the experiment's own; the file's gains, per degree of the paper's reference), checked."""
    from controllers.registry import ControllerParamError, load_controller_file
    from smajoint_mj.experiments.mechanism import check_controller

    name, path = getattr(args, "controller", None), getattr(args, "controller_params", None)
    if name is not None and name.endswith(".npz"):
        raise UserError(f"--controller {name}: a learned policy is trained on the paper joint's env; not on a "
                        "mechanism")
    try:
        named, gains = load_controller_file(path) if path is not None else (None, {})
        if name is not None and named is not None and named != name:
            raise ControllerParamError(f"{path}: the file is for controller '{named}', not '{name}'")
        name = name or named
        if name is not None:
            check_controller(name)
    except ValueError as err:  # ControllerParamError too
        raise UserError(f"--controller: {err}") from None
    return name, gains


def joints_from_args(args, mech) -> list[str] | None:
    text = getattr(args, "joint", None)
    if not text:
        return None
    names = [n.strip() for n in text.split(",") if n.strip()]
    known = [j.name for j in mech.joints]
    for n in names:
        if n not in known:
            raise UserError(f"--joint {n}: not a measured joint of {mech.name} (joints: {', '.join(known)})")
    return names


def cmd_mechanism_experiment(args) -> int:
    """An experiment of :data:`MECHANISM_EXPERIMENTS` on ``args.mechanism``."""
    from smajoint_mj.cli.common import make_sink, progress_bar
    from smajoint_mj.core import signals
    from smajoint_mj.experiments.loop import tick_count
    from smajoint_mj.experiments.mechanism import (
        joint_controller,
        joint_guard,
        name_row,
        open_loop_drive,
        run_drives,
        run_mechanism,
    )
    from smajoint_mj.experiments.paper import EXPERIMENTS, RunOptions

    name = args.experiment
    if not args.mechanism:
        raise UserError("--channel: only with --mechanism (the paper's joint is driven by its controller)")
    if name not in MECHANISM_EXPERIMENTS:
        raise UserError(f"--mechanism: {name} does not run on a mechanism (only {', '.join(MECHANISM_EXPERIMENTS)})")
    refuse_joint_options(args, name)
    mech = mechanism_from_args(args)
    joints = joints_from_args(args, mech)
    controller, gains = controller_from_args(args)
    guard = not getattr(args, "no_guard", False)
    channel = getattr(args, "channel", None)
    if name == "open-loop":
        try:
            joint, channel = open_loop_drive(mech, channel)
        except ValueError as err:
            raise UserError(f"--channel {err}") from None
        params = dataclasses.replace(mech.bundle_on(channel).params, control=mech.control,
                                     sensor=mech.joints[joint].sensor)
    else:
        params = mech.joint_params()
    freq, seed = getattr(args, "freq", None), getattr(args, "seed", None)
    exp = EXPERIMENTS[name]
    opts = exp.resolve(RunOptions(freq_hz=freq, seed=seed))
    if freq is not None and freq > 0.5 / mech.control.period_s:
        raise UserError(f"--freq {freq:g} Hz is above half the control rate ({0.5 / mech.control.period_s:g} Hz)")
    duration = args.duration if args.duration is not None else exp.duration_s(opts)
    ticks = tick_count(duration, mech.control.period_s)
    if ticks > MAX_TICKS:
        raise UserError(f"the run would be {ticks:.3g} control ticks; at most {MAX_TICKS} (give a shorter --duration)")
    out = out_dir(args, f"{mech.name}-{exp.label(opts)}")
    chosen, drives, _ = run_drives(name, mech, joints, channel)
    if guard:
        try:
            joint_guard([mech], drives)
        except ValueError as err:
            raise UserError(str(err)) from None
    try:  # the controller's gains, on every joint, before the run
        joint_controller(name, chosen, opts, controller=controller, gains=gains)
    except ValueError as err:
        raise UserError(f"--controller-params: {err}") from None
    sink = make_sink(args, params, f"{mech.name}-{exp.label(opts)}", mechanism=mech,
                     joints=[j.name for j in chosen])
    bundles = {b.channel: b.name for b in mech.bundles}
    bar = progress_bar(ticks, f"{mech.name} {name}")

    def on_tick(k, row):
        signals.check_stop()
        bar.update(1)
        if sink is not None and sink.live is not None:  # a live viewer: every row, named as the files are
            sink.on_tick(k, name_row(row, chosen, drives, bundles))

    try:
        run = run_mechanism(name, mech, joints=joints, channel=channel, duration=args.duration, freq=freq,
                            seed=seed, on_tick=on_tick, controller=controller, gains=gains, guard=guard,
                            accelerate=sink is None or sink.live is None)
    finally:
        bar.close()
    if sink is not None:
        sink.finish(run)
    return finish(run, out, params, args)


def sweep_variants(args, axes, opts: dict, metric: str):
    """``smajoint sweep --mechanism``: (settings, variants, metric names, the metric, ticks), checked."""
    from smajoint_mj.experiments.loop import tick_count
    from smajoint_mj.experiments.mechanism import metric_key, open_loop_drive
    from smajoint_mj.experiments.paper import EXPERIMENTS, RunOptions
    from smajoint_mj.studies.sweep import make_mechanism_variants, mechanism_metric_names

    name = args.experiment
    if name not in MECHANISM_EXPERIMENTS:
        raise UserError(f"--mechanism: {name} does not run on a mechanism (only {', '.join(MECHANISM_EXPERIMENTS)})")
    refuse_joint_options(args, "sweep")
    mech = mechanism_from_args(args)
    settings, variants = make_mechanism_variants(mech, axes)
    names = mechanism_metric_names(name, mech, args.duration, opts["freq"], opts["seed"])
    if not args.metric:  # the experiment's metric on the first joint it measures
        first = mech.joints[open_loop_drive(mech, None)[0]] if name == "open-loop" else mech.joints[0]
        metric = metric_key(metric, first, name != "open-loop" and len(mech.joints) > 1)
    exp = EXPERIMENTS[name]
    duration = args.duration if args.duration is not None else exp.duration_s(
        exp.resolve(RunOptions(freq_hz=opts["freq"], seed=opts["seed"])))
    ticks = tick_count(duration, mech.control.period_s)
    if ticks > MAX_TICKS:
        raise UserError(f"the run would be {ticks:.3g} control ticks; at most {MAX_TICKS} (give a shorter --duration)")
    return settings, variants, names, metric, ticks


def hil_run(args):
    """``smajoint hil --mechanism NAME``: what the command runs instead of the paper joint, checked
    before the board is touched: ``params`` (the measured joint's sensor, the flexor's drive: what
    the board is checked against), ``runner``, ``mechanism`` and ``board_joint`` (what the emulated
    board's pins drive: sim.mechanism_plant.BoardMechanism). A mechanism the UNO cannot drive (more
    than two channels or one measured joint) is one line saying what it needs."""
    import functools
    import types

    from smajoint_mj.experiments.mechanism import (
        board_full_power_s,
        joint_guard,
        open_loop_drive,
        run_drives,
        run_mechanism_hil,
    )
    from smajoint_mj.sim.mechanism_plant import BoardMechanism, check_board_mechanism

    name = args.experiment
    if name not in MECHANISM_EXPERIMENTS:
        raise UserError(f"--mechanism: {name} does not run on a mechanism (only {', '.join(MECHANISM_EXPERIMENTS)})")
    if getattr(args, "serve", None) is not None:
        raise UserError("--serve does not apply to a --mechanism run (it serves the joint's own runs)")
    if args.onboard:
        raise UserError("--onboard: the firmware's laws run the paper joint (one angle, two wires); on a mechanism "
                        "the PC runs the controller")
    refuse_joint_options(args, f"hil {name}")
    mech = mechanism_from_args(args)
    try:
        check_board_mechanism(mech)
    except ValueError as err:
        raise UserError(f"--mechanism: {err}") from None
    try:
        index, channel = open_loop_drive(mech, getattr(args, "channel", None)) if name == "open-loop" else (0, None)
    except ValueError as err:
        raise UserError(f"--channel {err}") from None
    joints_from_args(args, mech)  # one joint at most: a --joint naming another is refused
    controller, gains = controller_from_args(args)
    _, drives, channel = run_drives(name, mech, None, channel)
    guard = not getattr(args, "no_guard", False)
    if guard:
        try:
            joint_guard([mech], drives)
        except ValueError as err:
            raise UserError(str(err)) from None
    joint = mech.joints[index]
    params = dataclasses.replace(mech.bundle_on(drives[0][0] or drives[0][1]).params, control=mech.control,
                                 sensor=joint.sensor)
    runner = functools.partial(run_mechanism_hil, mech=mech, channel=channel, controller_name=controller, gains=gains)

    def safety(base):  # the full-power budget of wires that heat more slowly than the paper joint's
        budget_ms = round(board_full_power_s(mech, drives, base.max_full_ms / 1000.0) * 1000)
        return dataclasses.replace(base, max_full_ms=max(base.max_full_ms, budget_ms))

    return types.SimpleNamespace(mechanism=mech, params=params, runner=runner, guard=guard, label=mech.name,
                                 safety=safety, board_joint=lambda: BoardMechanism(mech, joint.name, *drives[0]))
