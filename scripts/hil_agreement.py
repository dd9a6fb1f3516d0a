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


def run_pair(entry, experiment: str, freq, duration, params: JointParams) -> dict:
    from hardware.connect import open_serial_plant
    from hardware.latency import SampleToPin
    from smajoint_mj.experiments.board import run_hil
    from smajoint_mj.experiments.paper import run_experiment
    from smajoint_mj.sim.plant import SimPlant

    sim = run_experiment(experiment, SimPlant(params), params, duration=duration, freq=freq,
                         controller=make(entry, experiment, freq, params))
    probe = SampleToPin()
    with open_serial_plant(emulate=True, params=params) as plant:
        plant.clock.on_step = probe
        hil = run_hil(experiment, plant, params, duration=duration, freq=freq,
                      controller=make(entry, experiment, freq, params))
    delays = probe.delays_ms()
    a, b = sim.recording["theta_deg"], hil.recording["theta_deg"]
    n = min(len(a), len(b))
    d = a[:n] - b[:n]
    return {
        "rms_diff_deg": float(np.sqrt(np.mean(d ** 2))), "max_diff_deg": float(np.max(np.abs(d))),
        "rmse_sim_deg": sim.metrics["rmse_deg"], "rmse_hil_deg": hil.metrics["rmse_deg"],
        "ticks": n, "link": hil.meta["hil"]["link"], "hil_error": hil.recording.error,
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
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    params = JointParams()
    if args.delay_ms is not None:
        params = params.with_overrides({"control": {"actuation_delay_s": args.delay_ms * 1e-3}})
    entries = {e.label: e for e in default_entries()}
    out = {}
    for row in args.rows.split(",") if args.rows else list(entries):
        for run in args.runs.split(","):
            exp, freq = RUNS[run]
            r = run_pair(entries[row], exp, freq, args.duration, params)
            out[f"{row} {run}"] = r
            if not args.json:
                ad = r["actuation_delay_ms"]
                print(f"{row:9s} {run:9s} RMS diff {r['rms_diff_deg']:.3f} deg, max {r['max_diff_deg']:.2f}; "
                      f"RMSE sim {r['rmse_sim_deg']:.3f} hil {r['rmse_hil_deg']:.3f}; sample->pin "
                      f"{ad['median']} ms (min {ad['min']}, max {ad['max']}, n {ad['n']})"
                      + (f"; HIL STOPPED EARLY: {r['hil_error']}" if r["hil_error"] else ""), flush=True)
    if args.json:
        print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
