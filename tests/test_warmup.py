"""The warm start: S seconds at the reference's first value before the reference starts, recorded
with negative time, metrics over the reference's own time, said in the summary."""
from __future__ import annotations

import json

import numpy as np
import pytest

from smajoint_mj.cli.main import main
from smajoint_mj.core.params import JointParams
from smajoint_mj.experiments.paper import compute_metrics, options, run_experiment
from smajoint_mj.sim.plant import SimPlant


def test_a_warm_up_holds_the_first_value_and_the_metrics_see_the_reference_only():
    p = JointParams()
    cold = run_experiment("step", SimPlant(p), p, duration=3.0)
    warm = run_experiment("step", SimPlant(p), p, duration=3.0, warmup_s=4.0)
    t = warm.recording["time_s"]
    assert len(t) == 400 + 301 and t[0] == pytest.approx(-4.0) and t[400] == 0.0
    np.testing.assert_array_equal(warm.recording["theta_ref_deg"][:401], 10.0)  # the staircase's first level
    np.testing.assert_allclose(warm.recording["plant_time_s"], np.arange(701) * 0.01, atol=1e-9)
    np.testing.assert_array_equal(t[400:], cold.recording["time_s"])  # the reference's own time base
    assert warm.meta["warmup_s"] == 4.0 and "warmup_s" not in cold.meta
    # metrics over t >= 0 only: the same as computed on those rows alone
    assert warm.metrics == compute_metrics("step", warm.recording.since(0.0), options("step"), p)
    # the joint is already at its first level when the reference starts (cold: 10 deg off)
    assert abs(warm.recording["error_deg"][400]) < 3.0 and cold.recording["error_deg"][0] == 10.0
    assert warm.metrics["rmse_deg"] < 0.6 * cold.metrics["rmse_deg"]  # 2.27 (the PI's hold error) vs 4.31


def test_the_warm_up_is_said_and_an_open_loop_program_takes_none(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["sine", "--freq", "0.1", "--duration", "2", "--warmup", "1", "--out", str(out)]) == 0
    assert "warm-up: 1 s at the reference's first value" in capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    assert summary["meta"]["warmup_s"] == 1.0
    assert (out / "sine.png").stat().st_size > 10_000
    code = main(["open-loop", "--warmup", "1", "--out", str(tmp_path / "ol")])
    assert code == 2 and capsys.readouterr().err.count("\n") == 1
    code = main(["step", "--warmup", "-1", "--out", str(tmp_path / "neg")])
    assert code == 2 and "--warmup" in capsys.readouterr().err
