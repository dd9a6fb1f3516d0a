"""The shadow twin and the fault schedule on the command line, and ``smajoint shadow``.

    smajoint hil --emulate step --shadow fit/fitted.toml [--shadow-stop] [--fault fan,at_s=20]
    smajoint step --faults faults.toml --shadow fit/fitted.toml
    smajoint shadow LOG.csv --params fit/fitted.toml [--out DIR]

``--shadow FITTED.toml`` runs the fitted twin beside the plant (:mod:`smajoint_mj.sim.shadow`);
its residual level is the fit's RMS angle error from ``identify.json`` beside the file
(``--shadow-level-deg`` to give it). ``--fault`` / ``--faults`` inject faults into the simulated
joint (or the one behind the emulated board): :mod:`smajoint_mj.core.faults`, docs/faults.md.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from smajoint_mj.cli.checks import path_arg
from smajoint_mj.cli.common import UserError, command_group, load_params, number, out_dir, say


def add_fault_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("injected faults (docs/faults.md)")
    g.add_argument("--faults", type=path_arg("--faults"), metavar="FILE.toml",
                   help="a fault schedule: [[fault]] tables (kind = fan | strain | slack | encoder, at_s, ...)")
    g.add_argument("--fault", action="append", default=[], metavar="KIND,KEY=VALUE,...",
                   help="one fault, e.g. fan,at_s=30 or strain,at_s=10,drop_percent=10,over_s=60 or "
                        "slack,at_s=20,side=left,slack_mm=1 or encoder,at_s=5,offset_counts=3 (repeatable)")


def faults_from_args(args):
    """The schedule of --faults and --fault (empty without them)."""
    from smajoint_mj.core.faults import FaultError, schedule_from

    try:
        return schedule_from(getattr(args, "faults", None), getattr(args, "fault", None))
    except FaultError as err:
        raise UserError(str(err)) from None


def add_shadow_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("shadow twin (docs/shadow.md)")
    g.add_argument("--shadow", type=path_arg("--shadow"), metavar="FITTED.toml",
                   help="run this fitted twin beside the joint, fed the duties it applied; record its prediction, "
                        "the residual and alarms")
    g.add_argument("--shadow-stop", action="store_true",
                   help="stop the run (both duties 0) when the shadow raises an alarm")
    g.add_argument("--shadow-level-deg", type=number("--shadow-level-deg"),
                   help="the fit's residual level, deg RMS (default: from identify.json beside FITTED.toml)")


def residual_level(fitted: Path, given: float | None) -> tuple[float, str]:
    """(the fit's residual level in deg, where it came from): the largest RMS angle error after the
    fit over the logs ``identify.json`` (beside ``fitted``) reports, unless given."""
    if given is not None:
        return given, "--shadow-level-deg"
    from smajoint_mj.core.files import read_json

    report = Path(fitted).with_name("identify.json")
    if not report.exists():
        raise UserError(f"{fitted}: no identify.json beside it to give the fit's residual level; "
                        "give --shadow-level-deg (the fit's RMS angle error)")
    data = read_json(report, "identification report", UserError)
    try:
        levels = [float(log["rms_after_deg"]) for log in data["logs"]]
    except (KeyError, TypeError, ValueError):
        raise UserError(f"{report}: no logs[].rms_after_deg (not written by smajoint identify?)") from None
    level = max(levels) if levels else math.nan
    if not level > 0:
        raise UserError(f"{report}: the fit's residual level must be > 0 deg; give --shadow-level-deg")
    return level, str(report)


def shadow_twin(args):
    """The ShadowTwin of --shadow, or None; its residual level and the level's source."""
    if getattr(args, "shadow", None) is None:
        if getattr(args, "shadow_stop", False) or getattr(args, "shadow_level_deg", None) is not None:
            raise UserError("--shadow-stop and --shadow-level-deg need --shadow FITTED.toml")
        return None
    from smajoint_mj.core.params import JointParams, ParamError
    from smajoint_mj.sim.shadow import ShadowTwin

    try:
        fitted = JointParams.from_toml(args.shadow)
    except ParamError as err:
        raise UserError(str(err)) from None
    level, source = residual_level(args.shadow, args.shadow_level_deg)
    twin = ShadowTwin(fitted, level)
    twin.level_source = source
    return twin


def shadowed(plant, twin, args, page=None):
    """``plant`` with ``twin`` beside it (alarms said on stderr as they come, and shown on the
    operator ``page`` if there is one), or ``plant``."""
    if twin is None:
        return plant
    from smajoint_mj.sim.shadow import ShadowedPlant

    def on_alarm(alarm) -> None:
        say(f"smajoint: {alarm.line()}")
        if page is not None:
            page.alarm(alarm)

    return ShadowedPlant(plant, twin, stop=args.shadow_stop, on_alarm=on_alarm)


def record(run, plant, faults, args) -> None:
    """The shadow's and the faults' part of the run's summary (meta)."""
    if faults:
        run.meta["faults"] = faults.summary()
    summary = getattr(plant, "summary", None)
    if summary is not None:
        run.meta["shadow"] = {"fitted": str(args.shadow), "level_from": plant.twin.level_source,
                              "stop_on_alarm": bool(args.shadow_stop), **summary()}


# ---- smajoint shadow LOG.csv --params FITTED.toml ------------------------------------------------
@command_group(order=6)
def register(sub) -> None:
    p = sub.add_parser("shadow", help="replay a recorded run through a fitted twin: residual and alarms")
    p.add_argument("log", type=Path, metavar="LOG.csv", help="a run's CSV (any run: simulation or board)")
    p.add_argument("--params", type=path_arg("--params"), required=True, metavar="FITTED.toml",
                   help="the fitted twin (smajoint identify's fitted.toml)")
    p.add_argument("--shadow-level-deg", type=number("--shadow-level-deg"),
                   help="the fit's residual level, deg RMS (default: from identify.json beside FITTED.toml)")
    p.add_argument("--out", type=path_arg("--out"), help="output folder (default: a new folder under runs/)")
    p.set_defaults(handler=cmd_shadow)


def cmd_shadow(args) -> int:
    import numpy as np

    from smajoint_mj.core.files import write_text_atomic
    from smajoint_mj.core.sensor import one_count_deg
    from smajoint_mj.core.shadow import ResidualMonitor, detector_settings
    from smajoint_mj.io.output import json_safe, write_csv
    from smajoint_mj.studies.identify.logs import LogError, read_log
    from smajoint_mj.studies.identify.replay import replay_chunk

    args.preset, args.set = None, []
    fitted = load_params(args)
    level, source = residual_level(args.params, args.shadow_level_deg)
    try:
        log = read_log(args.log)
    except LogError as err:
        raise UserError(str(err)) from None
    out = out_dir(args, "shadow")
    predicted = replay_chunk([fitted], log)[0]  # the identification's replay: the log's duties, open loop
    monitor = ResidualMonitor(level, one_count_deg(fitted.sensor), fitted.control.period_s)
    residual = log.theta_deg - predicted
    cusum, gain_cusum = np.empty(len(log)), np.empty(len(log))
    alarms = []
    for k in range(len(log)):
        alarm = monitor.update(float(log.time_s[k]), float(residual[k]), float(predicted[k]))
        cusum[k], gain_cusum[k] = monitor.statistic, monitor.gain_statistic
        if alarm is not None:
            alarms.append(alarm)
            print(alarm.line())
    out.mkdir(parents=True, exist_ok=True)
    write_csv({"time_s": log.time_s, "theta_deg": log.theta_deg, "theta_shadow_deg": predicted,
               "residual_deg": residual, "shadow_cusum": cusum, "shadow_gain_cusum": gain_cusum}, out / "shadow.csv")
    rms = float(np.sqrt(np.mean(residual ** 2)))
    report = {"log": str(args.log), "fitted": str(args.params), "duties": log.source, "rows": len(log),
                "residual_level_deg": level, "level_from": source, "residual_rms_deg": rms,
                **detector_settings(), "alarms": [a.to_dict() for a in alarms]}
    write_text_atomic(out / "shadow.json", json.dumps(json_safe(report), indent=2) + "\n")
    print(f"shadow of {args.log}: residual {rms:.3f} deg RMS (level {level:.3f} deg), "
          f"{len(alarms)} alarm(s); wrote {out}/")
    sys.stdout.flush()
    return 0
