"""`safe-bias-pi` on the twin: one gain set (the registry's) that stays within twice its nominal RMSE
and below 120 C on plants the design model does not know, where the other model-based rows and the
tuned PI run away (docs/controllers.md: the benchmark)."""
from __future__ import annotations

import pytest

from controllers.registry import make_controller
from smajoint_mj.core.params import JointParams
from smajoint_mj.experiments.batch import run_batch
from smajoint_mj.studies.compare import plants

PLANTS = ["nominal", "h0x0.5", "h0x2", "noise1count"]


def _peaks(runs):
    return [(r.metrics["rmse_deg"], max(r.recording["temp_left_c"].max(), r.recording["temp_right_c"].max()),
             max(r.recording["stress_left_mpa"].max(), r.recording["stress_right_mpa"].max())) for r in runs]


@pytest.mark.slow
def test_one_design_tracks_the_fast_sine_on_plants_it_was_not_designed_on():
    design = JointParams()
    pl = plants(design, PLANTS)
    ours = run_batch("sine", [p for _, p in pl], freq=0.1,
                     controller=make_controller("safe-bias-pi", {}, design))
    biased = run_batch("sine", [p for _, p in pl], freq=0.1, controller=make_controller("bias-pi", {}, design))
    for (label, _), (rmse, t, s), (b_rmse, b_t, _) in zip(pl, _peaks(ours), _peaks(biased)):
        print(f"{label}: safe-bias-pi rmse {rmse:.2f} deg, {t:.1f} C, {s:.0f} MPa; bias-pi {b_rmse:.2f} deg, {b_t:.1f} C")
    # measured (20 s, the board's 6 ms latency): safe-bias-pi 0.84 / 0.78 / 1.42 / 0.89 deg, at most
    # 103.8 C and 305 MPa; bias-pi (registry gains) 8.94 deg and 156.0 C on h0 x0.5, 18.30 deg on h0 x2.
    # The bound is 2x the nominal RMSE (h0 x2: 1.7x)
    nominal = _peaks(ours)[0][0]
    assert nominal < 1.0
    for rmse, t, s in _peaks(ours):
        assert rmse < 2.0 * nominal and t < 120.0 and s < 400.0
    worst_biased = max(max(b[0] / _peaks(biased)[0][0], b[1] / 120.0) for b in _peaks(biased)[1:3])
    assert worst_biased > 2.0  # the plants are hard enough to break the unsafe bias: the test can fail


@pytest.mark.slow
def test_staircase_on_the_slower_cooling_plant_stays_cool():
    design = JointParams()
    pl = plants(design, ["nominal", "h0x0.5"])
    runs = run_batch("step", [p for _, p in pl], duration=20.0,
                     controller=make_controller("safe-bias-pi", {}, design))
    (nom, t_nom, _), (hot, t_hot, _) = _peaks(runs)
    print(f"staircase 20 s: rmse {nom:.2f} / {hot:.2f} deg, {t_nom:.1f} / {t_hot:.1f} C; "
          f"response {runs[0].metrics['response_time_mean_s']:.2f} s")
    assert hot < 2.0 * nom and max(t_nom, t_hot) < 120.0
    # measured (20 s): rmse 2.06 / 1.91 deg, 100.3 / 109.1 C, mean response 0.25 s (0.23 s over the
    # whole staircase); the target is 0.3 s
    assert runs[0].metrics["response_time_mean_s"] < 0.3
