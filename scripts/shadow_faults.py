#!/usr/bin/env python3
"""How fast and how rightly the shadow twin flags each injected fault, and whether it stays quiet.

    python scripts/shadow_faults.py                      # the table (simulation)
    python scripts/shadow_faults.py --emulate            # the fault rows also on the emulated board (simavr)
    python scripts/shadow_faults.py --docs docs/results/shadow.md

The joint is the identification's recovery joint (docs/examples/joint-moved-a.toml: eps_L 0.015,
h0 128, transformation shift +6 C, drive efficiency 0.8, 2 mV RMS encoder noise). The twin is the
set `identify` fitted to that joint's emulated-board excite log (docs/identification.md, worked
example: eps_L 0.01489, h0 127.8, shift 6.23 C, efficiency 0.8024), with that fit's residual level
0.169 deg RMS. Each fault starts at t = 20 s of a run under the experiment's PI; a row gives the
first alarm's time after the onset, its cause and, for a strain drop, how far eps_L had dropped
then (a ramp's rows run to 10 s past its end). The nominal rows are 10 minutes of the 0.05 Hz sine
with the noise on and no fault, in simulation and (with --emulate) on the emulated board, which
runs in lockstep with the simulated joint as fast as the machine lets it: its row says how long
it took.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from smajoint_mj.core.faults import schedule_from  # noqa: E402
from smajoint_mj.core.params import JointParams  # noqa: E402
from smajoint_mj.core.shadow import GAIN_THRESHOLD, THRESHOLD  # noqa: E402

TRUTH_FILE = ROOT / "docs" / "examples" / "joint-moved-a.toml"  # the identification's recovery joint
FITTED = {"wire": {"max_recoverable_strain": 0.01489, "transformation_shift_c": 6.23},
          "thermal": {"h0_forced_w_m2_c": 127.8}, "drive": {"efficiency": 0.8024}}
LEVEL_DEG = 0.169  # the fit's RMS angle error on that log (docs/identification.md)
ONSET_S = 20.0
FAULTS = (  # (name, --fault, the cause that is right, the time it must be flagged within)
    ("fan stops", "fan,at_s=20", "slower_cooling", 5.0),
    ("eps_L -10 % at once", "strain,at_s=20,drop_percent=10", "gain_loss", 5.0),
    ("eps_L -10 % over 60 s", "strain,at_s=20,drop_percent=10,over_s=60", "gain_loss", 5.0),
    ("left side 1 mm slack", "slack,at_s=20,side=left,slack_mm=1", "slack", 1.0),
    ("right side 0.5 mm slack", "slack,at_s=20,side=right,slack_mm=0.5", "slack", 1.0),
    ("encoder +3 counts", "encoder,at_s=20,offset_counts=3", "encoder_offset", 5.0),
)


def run_one(experiment: str, fault: str | None, duration: float, emulate: bool):
    from smajoint_mj.experiments.paper import run_experiment
    from smajoint_mj.sim.shadow import ShadowedPlant, ShadowTwin

    truth = JointParams.from_toml(TRUTH_FILE)
    twin = ShadowTwin(JointParams().with_overrides(FITTED), LEVEL_DEG)
    schedule = schedule_from(None, [fault] if fault else [])
    freq = 0.05 if experiment == "sine" else None
    if emulate:
        from hardware.connect import open_serial_plant
        from smajoint_mj.experiments.board import run_hil, safety_for

        with open_serial_plant(emulate=True, params=truth, faults=schedule, safety=safety_for(experiment)) as board:
            plant = ShadowedPlant(board, twin)
            run = run_hil(experiment, plant, truth, duration=duration, freq=freq)
    else:
        from smajoint_mj.sim.faults import FaultInjector
        from smajoint_mj.sim.plant import SimPlant

        sim = SimPlant(truth)
        sim.faults = FaultInjector(schedule)
        plant = ShadowedPlant(sim, twin)
        run = run_experiment(experiment, plant, truth, duration=duration, freq=freq)
    return plant.alarms, run.recording


def strain_drop_at(fault: str, t_s: float) -> str:
    """How far eps_L had dropped at ``t_s`` under a strain fault (percent), else '-'."""
    (f,) = schedule_from(None, [fault]).faults
    return f"{f.drop_percent * f.progress(t_s):.2f} %" if f.kind == "strain" else "-"


def fault_row(where: str, experiment: str, name: str, fault: str, cause: str, within: float) -> tuple[str, bool]:
    (f,) = schedule_from(None, [fault]).faults
    duration = ONSET_S + max(f.over_s, 0.0) + 10.0
    alarms, _ = run_one(experiment, fault, duration, where != "simulation")
    a = alarms[0] if alarms else None
    after = a.t_s - ONSET_S if a else float("nan")
    ok = a is not None and a.onset_s >= ONSET_S and a.cause == cause and after <= within
    got = f"{a.cause}{' ' + a.side if a.side else ''}" if a else "no alarm"
    flagged = f"{after:.2f} s" if a else f"none in {duration - ONSET_S:g} s"
    drop = strain_drop_at(fault, a.t_s) if a else "-"
    return (f"| {where} | {experiment} | {name} | {flagged} | {within:g} s | {got} | {drop} | "
            f"{'yes' if ok else 'NO'} |"), ok


def nominal_row(where: str, minutes: float) -> tuple[str, bool]:
    start = time.perf_counter()
    alarms, rec = run_one("sine", None, minutes * 60.0, where != "simulation")
    took = time.perf_counter() - start
    pace = f"; took {took / 60:.1f} min ({minutes * 60 / took:.2g} x real time)" if where != "simulation" else ""
    peaks = (f" (peaks: level {rec['shadow_cusum'].max():.1f} of {THRESHOLD:g}, gain "
             f"{rec['shadow_gain_cusum'].max():.1f} of {GAIN_THRESHOLD:g} nats)")
    got = ("no alarm" if not alarms else f"{alarms[0].t_s:.1f} s: {alarms[0].cause}") + peaks
    return (f"| {where} | sine, {minutes:g} min | none (2 mV noise){pace} | {got} | - | - | - | "
            f"{'yes' if not alarms else 'NO'} |"), not alarms


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--emulate", action="store_true", help="also run every row on the emulated board")
    ap.add_argument("--nominal-s", type=float, default=600.0, help="length of the nominal runs (default 10 min)")
    ap.add_argument("--docs", type=Path, metavar="PAGE.md", help="also write the table as a docs results page")
    args = ap.parse_args()
    rows = [f"| plant | experiment | fault (from t = {ONSET_S:g} s) | flagged after | within | cause | "
            "eps_L drop then | right |",
            "|---|---|---|---|---|---|---|---|"]
    plants = ["simulation"] + (["emulated board"] if args.emulate else [])
    right = total = 0
    for where in plants:
        for experiment in ("sine", "step"):
            for name, fault, cause, within in FAULTS:
                row, ok = fault_row(where, experiment, name, fault, cause, within)
                right += ok
                total += 1
                rows.append(row)
                print(row, flush=True)
    quiet = []
    for where in plants:
        row, ok = nominal_row(where, args.nominal_s / 60.0)
        quiet.append(ok)
        rows.append(row)
        print(row, flush=True)
    table = "\n".join(rows)
    summary = (f"{right} of {total} fault runs flagged in time with the right cause; nominal: "
               + ("no alarm" if all(quiet) else "an alarm"))
    print(summary)
    if args.docs is not None:
        from smajoint_mj.io.results_page import write_page

        command = " ".join(["python scripts/shadow_faults.py", *(["--emulate"] if args.emulate else []),
                            *([f"--nominal-s {args.nominal_s:g}"] if args.nominal_s != 600 else []),
                            f"--docs {args.docs}"])
        write_page(args.docs, "Shadow twin: injected faults", command,
                   "Each run injects one fault at t = 20 s into the joint behind the controller (the recovery "
                   "joint of the identification tests) and runs the fitted twin beside it (the set identified "
                   "from that joint's emulated-board log, residual level 0.169 deg). *Flagged after* is the first "
                   "alarm's time after the onset; *eps_L drop then* is how far a strain fault had gone at that "
                   "alarm; *right* needs the cause expected, the time within the bound and no alarm before the "
                   "fault. What the test computes: [the shadow twin](../shadow.md).", table, summary + ".")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
