"""How closely `smajoint hil --emulate` follows the simulation of the same closed loop.

For each controller row of `smajoint compare-controllers` (the paper's PI, the tuned PI, bias-pi,
cascade, ...) and each run, the same experiment runs twice: on the simulated plant (``SimPlant``) and
through the real compiled firmware in simavr (``hil --emulate``, PC-side control). Reported: the RMS
and the largest difference of the measured angle between the two runs, tick by tick, and each run's
tracking RMSE; plus the board's timing, measured from the emulator's pin events: the time from the
firmware's ADC sample to the instant the new duty is on the PWM pin (``control.actuation_delay_s``).

    python scripts/hil_agreement.py                      # every row, sine 0.1 Hz and the staircase
    python scripts/hil_agreement.py --rows bias-pi --runs sine-0.1 --duration 6 --json
    python scripts/hil_agreement.py --delay-ms 0   # the simulation without the board's latency
    python scripts/hil_agreement.py --onboard --docs docs/results/onboard.md   # the laws on the board

``--onboard``: the rows whose controller the firmware runs (``hardware/onboard.py``: pi, signed-pi,
safe-bias-pi) run on the board (``hil --onboard --controller``, the thermal guard on the board too),
against the twin running the same controller and guard (at reference 0 on its first tick, as the
board: ``FirstTickAtZero``). Reported besides: the first tick at which the two angles differ, the
board's control computation (longest and mean, from STATUS; simavr counts the AVR's cycles, so
these do not depend on the machine), and the floor of the comparison: the twin against itself with
the reference rounded to float32, the board's precision (a change of ~1e-7 of it).

The last pin change of a run is the BYE's zero duty, which comes at no fixed time after a sample
(0 ms in the reports: ``min``).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from smajoint_mj.core.params import JointParams  # noqa: E402
from smajoint_mj.studies.compare import default_entries, make  # noqa: E402

RUNS = {"sine-0.1": ("sine", 0.1), "sine-0.05": ("sine", 0.05), "step": ("step", None)}


class _Rounded:
    """A controller fed its reference rounded to float32 (what a SETPOINT frame carries)."""

    def __init__(self, controller) -> None:
        self.controller = controller

    def update(self, theta_ref_deg, theta_deg, dt):
        return self.controller.update(float(np.float32(theta_ref_deg)), theta_deg, dt)

    def terms(self) -> dict:
        return self.controller.terms()


def _differ(a, b) -> tuple[float, float, int]:
    n = min(len(a), len(b))
    d = a[:n] - b[:n]
    apart = np.abs(d) > 1e-9
    return float(np.sqrt(np.mean(d ** 2))), float(np.max(np.abs(d))), int(np.argmax(apart)) if apart.any() else n


def run_pair(entry, experiment: str, freq, duration, params: JointParams, onboard: bool = False) -> dict:
    from hardware.connect import open_serial_plant
    from hardware.latency import SampleToPin
    from smajoint_mj.experiments.board import FirstTickAtZero, onboard_program, run_hil
    from smajoint_mj.experiments.paper import make_guard, run_experiment
    from smajoint_mj.sim.plant import SimPlant

    sim_controller = make(entry, experiment, freq, params)
    sim = run_experiment(experiment, SimPlant(params), params, duration=duration, freq=freq,
                         controller=FirstTickAtZero(sim_controller) if onboard else sim_controller)
    floor = None
    if onboard:  # the twin against itself with the set-point's float32 rounding: how far apart that alone moves it
        rounded = run_experiment(experiment, SimPlant(params), params, duration=duration, freq=freq,
                                 controller=FirstTickAtZero(_Rounded(make(entry, experiment, freq, params))))
        floor = _differ(sim.recording["theta_deg"], rounded.recording["theta_deg"])
    program = onboard_program(experiment, make(entry, experiment, freq, params), make_guard(params)) \
        if onboard else None
    probe = SampleToPin()
    with open_serial_plant(emulate=True, params=params, onboard=program) as plant:
        plant.clock.on_step = probe
        hil = run_hil(experiment, plant, params, duration=duration, freq=freq, onboard=onboard,
                      controller=None if onboard else make(entry, experiment, freq, params))
    delays = probe.delays_ms()
    a, b = sim.recording["theta_deg"], hil.recording["theta_deg"]
    rms, largest, apart = _differ(a, b)
    extra = {}
    if onboard:
        status = hil.meta["hil"]["onboard"]["status"]
        extra = {"first_apart_tick": apart, "floor_rms_deg": floor[0], "floor_first_apart_tick": floor[2],
                 "rmse_after_start_sim_deg": sim.metrics.get("rmse_after_start_deg"),
                 "rmse_after_start_hil_deg": hil.metrics.get("rmse_after_start_deg"),
                 "ctrl_us_max": status.get("ctrl_us_max") if isinstance(status, dict) else None,
                 "ctrl_us_mean": status.get("ctrl_us_mean") if isinstance(status, dict) else None,
                 "law": hil.meta["hil"]["onboard"]["law"]}
    return {**extra,
        "rms_diff_deg": rms, "max_diff_deg": largest,
        "rmse_sim_deg": sim.metrics["rmse_deg"], "rmse_hil_deg": hil.metrics["rmse_deg"],
        "ticks": min(len(a), len(b)), "link": hil.meta["hil"]["link"], "hil_error": hil.recording.error,
        "peak_after_start_sim_deg": sim.metrics.get("peak_abs_error_after_start_deg"),
        "peak_after_start_hil_deg": hil.metrics.get("peak_abs_error_after_start_deg"),
        # ms from the ADC sample to the new duty on the pin, as the co-simulation applies it
        # (the joint advances each 1 ms step with the duty on the pin at its end)
        "actuation_delay_ms": {"median": float(np.median(delays)) if len(delays) else None,
                               "min": float(np.min(delays)) if len(delays) else None,
                               "max": float(np.max(delays)) if len(delays) else None,
                               "n": int(len(delays))},
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", default=None, help="compare-controllers rows, comma-separated (default: all)")
    ap.add_argument("--runs", default="sine-0.1,step")
    ap.add_argument("--duration", type=float, default=None, help="s (default: each run's own)")
    ap.add_argument("--delay-ms", type=float, default=None,
                    help="control.actuation_delay_s of the simulated run, ms (default: the parameter's 6 ms)")
    ap.add_argument("--onboard", action="store_true",
                    help="the rows the firmware can run, on the board (hil --onboard --controller)")
    ap.add_argument("--docs", type=Path, default=None, help="with --onboard: write the results page here")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    params = JointParams()
    if args.delay_ms is not None:
        params = params.with_overrides({"control": {"actuation_delay_s": args.delay_ms * 1e-3}})
    entries = {e.label: e for e in default_entries()}
    rows = args.rows.split(",") if args.rows else list(entries)
    if args.onboard:
        from hardware.onboard import MODES

        rows = [r for r in rows if entries[r].controller in MODES]
    out = {}
    for row in rows:
        for run in args.runs.split(","):
            exp, freq = RUNS[run]
            r = run_pair(entries[row], exp, freq, args.duration, params, onboard=args.onboard)
            out[f"{row} {run}"] = r
            if args.onboard and not args.json:
                print(f"{row:10s} {run:9s} on the board ({r['law']}): RMS diff {r['rms_diff_deg']:.3f} deg "
                      f"(floor {r['floor_rms_deg']:.3f}), apart from tick {r['first_apart_tick']}; RMSE after start "
                      f"twin {r['rmse_after_start_sim_deg']:.3f} board {r['rmse_after_start_hil_deg']:.3f}; "
                      f"control {r['ctrl_us_mean']} us mean, {r['ctrl_us_max']} us longest", flush=True)
            elif not args.json:
                ad = r["actuation_delay_ms"]
                print(f"{row:9s} {run:9s} RMS diff {r['rms_diff_deg']:.3f} deg, max {r['max_diff_deg']:.2f}; "
                      f"RMSE sim {r['rmse_sim_deg']:.3f} hil {r['rmse_hil_deg']:.3f}; sample->pin "
                      f"{ad['median']} ms (min {ad['min']}, max {ad['max']}, n {ad['n']})"
                      + (f"; HIL STOPPED EARLY: {r['hil_error']}" if r["hil_error"] else ""), flush=True)
    if args.json:
        print(json.dumps(out, indent=1))
    if args.docs is not None and args.onboard:
        args.docs.write_text(onboard_page(out, argv))
        print(f"wrote {args.docs}")
    return 0


def onboard_page(out: dict, argv) -> str:
    from hardware.emulator import FIRMWARE_DIR
    from hardware.emulator import make as run_make
    from hardware.onboard import ACTUATION_DELAY_MS, CTRL_BUDGET_US

    size = run_make(FIRMWARE_DIR, "size").strip().splitlines()
    size = [line.strip() for line in size if line.startswith(("Program:", "Data:"))]
    cmd = "python scripts/hil_agreement.py " + " ".join(argv if argv is not None else sys.argv[1:])
    lines = ["# The controllers on the board", "", f"Written by `{cmd}`.", "",
             "Each row: the controller on the emulated UNO (the real firmware in simavr, "
             "`hil --emulate --onboard --controller`), the thermal guard on the board too, against the same "
             "controller and guard on the twin. *Apart from tick*: the first tick at which the two angles "
             "differ. *Floor*: the twin against itself with the reference rounded to float32, as a SETPOINT "
             "frame carries it (a change of ~1e-7 of the reference: how far a closed loop moves for a "
             "perturbation of the board's float precision). Control computation: the board's own "
             "count (STATUS `ctrl_us_max`, `ctrl_us_mean`; simavr counts the AVR's cycles, 16 per us, so it "
             f"does not depend on the machine); its budget is {CTRL_BUDGET_US} us (half the 10 ms period), "
             f"and the duties act {ACTUATION_DELAY_MS} ms after their sample whatever it took.", "",
             "| row | run | law | RMS diff (deg) | floor (deg) | apart from tick | RMSE after start, twin / board "
             "(deg) | control mean / longest (us) |", "|---|---|---|---|---|---|---|---|"]
    for key, r in out.items():
        row, run = key.split(" ")
        lines.append(f"| {row} | {run} | {r['law']} | {r['rms_diff_deg']:.3f} | {r['floor_rms_deg']:.3f} | "
                     f"{r['first_apart_tick']} of {r['ticks']} | {r['rmse_after_start_sim_deg']:.3f} / "
                     f"{r['rmse_after_start_hil_deg']:.3f} | {r['ctrl_us_mean']} / {r['ctrl_us_max']} |")
    lines += ["", "Firmware (`smajoint firmware build`): " + "; ".join(size) + ".", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
