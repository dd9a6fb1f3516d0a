"""Batched variants move exactly as they would alone; the sweep command runs them on all cores."""
from __future__ import annotations

import csv

import numpy as np
import pytest

from smajoint_mj.cli.main import main
from smajoint_mj.core.params import JointParams, ParamError
from smajoint_mj.experiments.batch import run_batch
from smajoint_mj.experiments.paper import run_experiment
from smajoint_mj.sim.plant import SimPlant
from smajoint_mj.studies.sweep import common_stable_timestep, make_variants, parse_axis

VARIANTS = [JointParams(), JointParams().with_overrides({"wire": {"length_mm": 100.0}}),
            JointParams().with_overrides({"joint": {"r2_mm": 10.2}, "wire": {"prestress_mpa": 80.0}})]


@pytest.mark.parametrize("name", ["open-loop", "step"])
def test_batch_equals_single_runs(name):
    batch = run_batch(name, VARIANTS, duration=6.0)
    for p, b in zip(VARIANTS, batch):
        single = run_experiment(name, SimPlant(p), p, duration=6.0)
        # every column the single run records (the controller's terms and the plant's telemetry
        # included), to the last digits: the same tick on arrays
        assert set(b.recording.columns) == set(single.recording.columns)
        for key, col in single.recording.columns.items():
            np.testing.assert_allclose(b.recording[key], col, rtol=1e-12, atol=1e-12, err_msg=key)
        for key, value in single.metrics.items():
            assert b.metrics[key] == pytest.approx(value, rel=1e-12, abs=1e-12, nan_ok=True), key
    # and the variants really differ (a batch that ran one variant N times would pass the above)
    theta = [b.recording["theta_true_deg"] for b in batch]
    assert np.max(np.abs(theta[1] - theta[0])) > 0.5 and np.max(np.abs(theta[2] - theta[0])) > 0.5
    if name == "open-loop":  # a longer wire has more stroke, so it turns the joint further (Eq. 12)
        assert batch[1].metrics["peak_angle_deg"] > batch[0].metrics["peak_angle_deg"] + 5.0


def test_axes_and_stable_step():
    assert parse_axis("wire.length_mm=50:120:8").values == [50.0, 60.0, 70.0, 80.0, 90.0, 100.0, 110.0, 120.0]
    assert parse_axis("wire.wiring=series,parallel").values == ["series", "parallel"]
    with pytest.raises(ParamError, match="cannot read"):
        parse_axis("wire.length_mm=1:x:3")
    full = JointParams().with_overrides({"sim": {"scheme": "full", "timestep_s": 2e-4}})
    _, variants = make_variants(full, [parse_axis("wire.length_mm=50,80")])
    dt = common_stable_timestep(variants)  # full scheme: 50 mm needs < 0.2 ms
    assert dt is not None and dt < 1.7e-4 and (0.01 / dt) == pytest.approx(round(0.01 / dt))
    # slaved scheme: the joint's wire mode, 3.6 ms at 80 mm, 2.85 ms at 50 mm (omega ~ l^-1/2)
    _, variants = make_variants(JointParams(), [parse_axis("wire.length_mm=50,80")])
    assert common_stable_timestep(variants) is None  # the default 0.5 ms is far below both
    coarse = JointParams().with_overrides({"sim": {"timestep_s": 3.5e-3}})
    _, variants = make_variants(coarse, [parse_axis("wire.length_mm=50,80")])
    assert common_stable_timestep(variants) == pytest.approx(2.5e-3)


def test_sweep_command(tmp_path, capsys):
    assert main(["sweep", "open-loop", "--vary", "wire.length_mm=70,90", "--vary", "joint.r2_mm=10.2,11.2",
                 "--duration", "3", "--jobs", "2", "--out", str(tmp_path)]) == 0
    with open(tmp_path / "sweep.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 4 and {"wire.length_mm", "joint.r2_mm", "peak_angle_deg"} <= set(rows[0])
    peak = {(float(r["wire.length_mm"]), float(r["joint.r2_mm"])): float(r["peak_angle_deg"]) for r in rows}
    assert peak[(90, 11.2)] > peak[(70, 11.2)]  # longer wire, more stroke (Eq. 12)
    assert peak[(70, 11.2)] > peak[(70, 10.2)]  # smaller r1 - r2, more amplification
    assert (tmp_path / "sweep.png").stat().st_size > 10_000
    assert main(["sweep", "step"]) == 2
