#!/usr/bin/env python3
"""The step-size study behind the default time step of the slaved scheme.

    python scripts/step_study.py            # the table (the full-model references take ~1-2 min)

Every run is compared with the full 3-DOF model (``sim.scheme = "full"``) at dt = 10 us: the
open-loop angle (exact sensor, RMS over the 15 s run), the 60 s staircase's angle (RMS) and its
RMSE metric as the default (quantised) sensor sees it, beside today's full model at 0.2 ms.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from smajoint_mj.core.params import JointParams  # noqa: E402
from smajoint_mj.experiments.paper import run_experiment  # noqa: E402
from smajoint_mj.sim.plant import SimPlant  # noqa: E402

FINE_DT = 1e-5
SLAVED_DTS = (1e-4, 2e-4, 5e-4, 1e-3, 2e-3, 2.5e-3)


def variant(scheme: str, dt: float, exact: bool) -> JointParams:
    p = JointParams().with_overrides({"sim": {"scheme": scheme, "timestep_s": dt}})
    return p.with_overrides({"sensor": {"quantize": False}}) if exact else p


def run(name: str, p: JointParams, duration=None):
    t0 = time.perf_counter()
    r = run_experiment(name, SimPlant(p), p, duration=duration)
    return r, time.perf_counter() - t0


def rms(a, b) -> float:
    return float(np.sqrt(np.mean((np.asarray(a) - np.asarray(b)) ** 2)))


def main() -> int:
    ref_ol, _ = run("open-loop", variant("full", FINE_DT, True))
    ref_st, _ = run("step", variant("full", FINE_DT, False))
    today_st, today_wall = run("step", variant("full", 2e-4, False))
    today_ol, _ = run("open-loop", variant("full", 2e-4, True))
    print(f"reference: full model at dt = {FINE_DT:g} s; staircase RMSE {ref_st.metrics['rmse_deg']:.3f} deg")
    print(f"{'scheme':8s} {'dt ms':>6s} {'open-loop RMS deg':>18s} {'stair RMS deg':>14s} {'stair RMSE deg':>15s} "
          f"{'vs today':>9s} {'stair wall s':>12s}")

    def row(scheme, dt, ol, st, wall):
        print(f"{scheme:8s} {dt * 1e3:6.2f} {rms(ol.recording['theta_true_deg'], ref_ol.recording['theta_true_deg']):18.4f} "
              f"{rms(st.recording['theta_true_deg'], ref_st.recording['theta_true_deg']):14.3f} "
              f"{st.metrics['rmse_deg']:15.3f} {st.metrics['rmse_deg'] - today_st.metrics['rmse_deg']:+9.3f} {wall:12.2f}")

    row("full", 2e-4, today_ol, today_st, today_wall)
    run("open-loop", variant("slaved", 1e-3, True), duration=0.1)  # compile outside the timings
    for dt in SLAVED_DTS:
        ol, _ = run("open-loop", variant("slaved", dt, True))
        st, wall = run("step", variant("slaved", dt, False))
        row("slaved", dt, ol, st, wall)
    return 0


if __name__ == "__main__":
    sys.exit(main())
