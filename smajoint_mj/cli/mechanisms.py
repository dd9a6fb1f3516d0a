"""``smajoint mechanisms`` (the shipped mechanisms) and ``--mechanism NAME|DIR`` on the open-loop
experiment: the experiment's pulse on one channel of any mechanism (docs/mechanisms.md)."""
from __future__ import annotations

import argparse

from smajoint_mj.cli.common import UserError, command_group, finish, out_dir, run_with_progress

MECHANISM_EXPERIMENTS = ("open-loop",)  # the experiments that take --mechanism so far


@command_group(order=5)
def register(sub) -> None:
    p = sub.add_parser("mechanisms", help="list the shipped mechanisms (models/*/mechanism.toml)")
    p.set_defaults(handler=cmd_mechanisms)


def add_mechanism_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("any mechanism (docs/mechanisms.md)")
    g.add_argument("--mechanism", metavar="NAME|DIR",
                   help="run on a mechanism: a shipped one's name (smajoint mechanisms) or a folder with "
                        "mechanism.toml, instead of the paper's joint")
    g.add_argument("--channel", metavar="NAME",
                   help="with --mechanism: the channel the pulse heats (default: the first joint's flexor); "
                        "the joint it drives is the one measured")


def cmd_mechanisms(args) -> int:
    from smajoint_mj.core.mechanism import read_mechanism
    from smajoint_mj.sim.mechanism import shipped_mechanisms

    for name, folder in shipped_mechanisms().items():
        mech = read_mechanism(folder)
        print(f"{name:14s} {len(mech.channels)} channel(s), {len(mech.joints)} joint(s): {mech.summary}")
    return 0


def _drive(mech, channel: str | None):
    """(measured joint index, channel) of an open-loop run on ``channel``."""
    if channel is None:
        first = mech.joints[0]
        return 0, first.flexor or first.extensor or mech.channels[0]
    if channel not in mech.channels:
        raise UserError(f"--channel {channel}: not a channel of {mech.name} (channels: {', '.join(mech.channels)})")
    for i, j in enumerate(mech.joints):
        if channel in (j.flexor, j.extensor):
            return i, channel
    return 0, channel


def cmd_mechanism_experiment(args) -> int:
    """An experiment of :data:`MECHANISM_EXPERIMENTS` on ``args.mechanism``."""
    import dataclasses

    from smajoint_mj.sim.mechanism import MechanismSim, load_mechanism
    from smajoint_mj.sim.mechanism_plant import MechanismPlant

    name = args.experiment
    if not args.mechanism:
        raise UserError("--channel: only with --mechanism (the paper's joint is driven by its controller)")
    if name not in MECHANISM_EXPERIMENTS:
        raise UserError(f"--mechanism: {name} does not run on a mechanism yet (only {', '.join(MECHANISM_EXPERIMENTS)})")
    for flag, given in (("--params", args.params), ("--preset", args.preset), ("--set", args.set)):
        if given:
            raise UserError(f"{flag}: a mechanism's parameters are its mechanism.toml's; edit that file instead")
    for flag in ("rrd", "spawn", "connect", "video"):
        if getattr(args, flag, None):
            raise UserError(f"--{flag}: rerun logging does not run on a mechanism yet")
    mech = load_mechanism(args.mechanism)
    joint, channel = _drive(mech, args.channel)
    params = dataclasses.replace(mech.bundle_on(channel).params, control=mech.control, sensor=mech.joints[joint].sensor)
    out = out_dir(args, f"{mech.name}-{name}")
    plant = MechanismPlant(MechanismSim(mech), joints=[mech.joints[joint].name], drives=[(channel, "")])
    run = run_with_progress(name, plant, params, duration=args.duration, label=f"{mech.name} {name}")
    run.meta.update(mechanism=mech.name, channel=channel, joint=mech.joints[joint].name)
    return finish(run, out, params, args)
