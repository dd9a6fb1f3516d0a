"""How closely `smajoint hil --emulate` follows the simulation of the same closed loop.

For each controller row of `smajoint compare-controllers` (the paper's PI, the tuned PI, bias-pi,
cascade) and each run, the same experiment runs twice: on the simulated plant (``SimPlant``) and
through the real compiled firmware in simavr (``hil --emulate``, PC-side control). Reported: the RMS
and the largest difference of the measured angle between the two runs, tick by tick, and each run's
tracking RMSE; plus the board's timing, measured from the emulator's pin events: the time from the
firmware's ADC sample to the instant the new duty is on the PWM pin (``control.actuation_delay_s``).

    python scripts/hil_agreement.py                      # every row, sine 0.1 Hz and the staircase
    python scripts/hil_agreement.py --rows bias-pi --runs sine-0.1 --duration 6 --json
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from smajoint_mj.compare import default_entries, make  # noqa: E402
from smajoint_mj.params import JointParams  # noqa: E402

RUNS = {"sine-0.1": ("sine", 0.1), "sine-0.05": ("sine", 0.05), "step": ("step", None)}


def actuation_delays_ms(steps: list[tuple[int, bool, list[int]]]) -> np.ndarray:
    """Ms from the firmware's ADC sample to the new duty on the pin, one per duty change.

    ``steps``: per emulated millisecond, (its start in emulator ms, whether the firmware started
    sending after a quiet spell: the sample tick, whose ADC read the angle at that millisecond's
    start; the emulator ms at which the left duty was seen changed). The co-simulation drives the
    joint through a whole millisecond with the duty on the pin at its end, so a change seen at
    the boundary ``e`` acts from ``e - 1``."""
    out, tick = [], None
    for start_ms, is_tick, changes in steps:
        if is_tick:
            tick = start_ms
        for e in changes:
            if tick is not None:
                out.append(e - 1 - tick)
    return np.array(out, dtype=float)


def run_pair(entry, experiment: str, freq, duration, params: JointParams) -> dict:
    from hardware.hil import open_serial_plant, run_hil
    from smajoint_mj.experiments import run_experiment
    from smajoint_mj.sim_plant import SimPlant

    sim = run_experiment(experiment, SimPlant(params), params, duration=duration, freq=freq,
                         controller=make(entry, experiment, freq, params))
    steps: list[tuple[int, bool, list[int]]] = []
    with open_serial_plant(emulate=True, params=params) as plant:
        clock = plant.clock
        step = clock.step
        quiet = [0, 0, None]  # quiet ms so far, last tx total, last left duty

        def logged_step(link):  # the firmware's sends and pin changes of every emulated millisecond
            start_ms = clock.t_ms
            step(link)
            r = clock.emu.last
            sent = r.tx_total != quiet[1]
            is_tick = sent and quiet[0] >= 3
            quiet[0], quiet[1] = (0 if sent else quiet[0] + 1), r.tx_total
            changes = []
            for ev in r.events:
                if quiet[2] is not None and ev.pwm_left != quiet[2]:
                    changes.append(ev.t_us // 1000)
                quiet[2] = ev.pwm_left
            steps.append((start_ms, is_tick, changes))

        clock.step = logged_step
        hil = run_hil(experiment, plant, params, duration=duration, freq=freq,
                      controller=make(entry, experiment, freq, params))
    delays = actuation_delays_ms(steps)
    a, b = sim.recording["theta_deg"], hil.recording["theta_deg"]
    n = min(len(a), len(b))
    d = a[:n] - b[:n]
    return {
        "rms_diff_deg": float(np.sqrt(np.mean(d ** 2))), "max_diff_deg": float(np.max(np.abs(d))),
        "rmse_sim_deg": sim.metrics["rmse_deg"], "rmse_hil_deg": hil.metrics["rmse_deg"],
        "ticks": n, "link": hil.meta["hil"]["link"],
        # ms from the ADC sample to the new duty on the pin, as the co-simulation applies it
        # (the joint advances each 1 ms step with the duty on the pin at its end)
        "actuation_delay_ms": {"median": float(np.median(delays)) if len(delays) else None,
                               "min": float(np.min(delays)) if len(delays) else None,
                               "max": float(np.max(delays)) if len(delays) else None,
                               "n": int(len(delays))},
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", default="pi-paper,pi-tuned,bias-pi,cascade")
    ap.add_argument("--runs", default="sine-0.1,step")
    ap.add_argument("--duration", type=float, default=None, help="s (default: each run's own)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    params = JointParams()
    entries = {e.label: e for e in default_entries()}
    out = {}
    for row in args.rows.split(","):
        for run in args.runs.split(","):
            exp, freq = RUNS[run]
            r = run_pair(entries[row], exp, freq, args.duration, params)
            out[f"{row} {run}"] = r
            if not args.json:
                ad = r["actuation_delay_ms"]
                print(f"{row:9s} {run:9s} RMS diff {r['rms_diff_deg']:.3f} deg, max {r['max_diff_deg']:.2f}; "
                      f"RMSE sim {r['rmse_sim_deg']:.3f} hil {r['rmse_hil_deg']:.3f}; sample->pin "
                      f"{ad['median']} ms (min {ad['min']}, max {ad['max']}, n {ad['n']})", flush=True)
    if args.json:
        print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
