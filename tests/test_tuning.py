"""`smajoint tune` improves a bad gain set; tuned files feed --controller-params; bad input is one line."""
from __future__ import annotations

import json
import tomllib

import pytest

from controllers.registry import load_controller_file
from smajoint_mj.cli.main import main
from smajoint_mj.core.params import JointParams
from smajoint_mj.studies.tune import evaluate, objective, tune

BAD = {"kp": 0.05, "ki": 0.001}  # 0.05 duty per degree: the joint barely leaves the dead zone


def test_batched_evaluation_equals_one_run_per_gain_set():
    from smajoint_mj.core.metrics import combine, wire_metrics
    from smajoint_mj.experiments.paper import make_controller, run_experiment
    from smajoint_mj.sim.plant import SimPlant

    p = JointParams()
    sets = [{"kp": 0.3, "ki": 0.1}, {"kp": 1.2, "ki": 0.1}]
    batched = evaluate("pi", sets, "sine", p, duration=3.0, freq=0.1, jobs=1)
    for g, m in zip(sets, batched):
        run = run_experiment("sine", SimPlant(p), p, duration=3.0, freq=0.1,
                             controller=make_controller("sine", "pi", g))
        single = combine(run.metrics, wire_metrics(run.recording, p))
        assert m["rmse_deg"] == pytest.approx(single["rmse_deg"], abs=1e-6)
        assert m["objective"] == pytest.approx(objective(single, "sine"), abs=1e-6)
    assert batched[0]["rmse_deg"] != batched[1]["rmse_deg"]


def test_a_warm_up_is_scored_as_the_run_with_that_warm_up():
    """``tune --warmup S`` scores each candidate on the run it is tuned for: the warm-up run's
    metrics over t >= 0, which differ from the cold start's."""
    from smajoint_mj.core.metrics import combine, wire_metrics
    from smajoint_mj.experiments.paper import make_controller, run_experiment
    from smajoint_mj.sim.plant import SimPlant

    p, g = JointParams(), {"kp": 1.2, "ki": 0.1}
    warm, = evaluate("pi", [g], "step", p, duration=3.0, jobs=1, warmup_s=2.0)
    cold, = evaluate("pi", [g], "step", p, duration=3.0, jobs=1)
    run = run_experiment("step", SimPlant(p), p, duration=3.0, controller=make_controller("step", "pi", g),
                         warmup_s=2.0)
    single = combine(run.metrics, wire_metrics(run.recording, p))
    assert warm["rmse_deg"] == pytest.approx(single["rmse_deg"], abs=1e-6)
    assert warm["objective"] == pytest.approx(objective(single, "step"), abs=1e-6)
    assert warm["rmse_deg"] != pytest.approx(cold["rmse_deg"], abs=1e-3)


@pytest.mark.slow
def test_tune_improves_a_deliberately_bad_start():
    r = tune("pi", "sine", JointParams(), start=BAD, generations=2, population=6, duration=4.0, freq=0.1, jobs=2)
    # measured: start objective 13.4 (RMSE 7.9 deg), best ~2.4 after 2 x 6 candidates
    assert r.start_metrics["objective"] > 10.0
    assert r.best_metrics["objective"] < 0.5 * r.start_metrics["objective"]
    assert r.best["kp"] > BAD["kp"]
    assert len(r.history) == 12


def test_tune_command_writes_a_file_that_the_experiments_take(tmp_path, capsys):
    start = tmp_path / "bad.toml"
    start.write_text("kp = 0.05\nki = 0.001\n")
    out = tmp_path / "tune"
    assert main(["tune", "sine", "--freq", "0.1", "--duration", "2", "--generations", "1", "--population", "4",
                 "--controller-params", str(start), "--jobs", "1", "--out", str(out)]) == 0
    name, gains = load_controller_file(out / "pi.toml")
    assert name == "pi" and set(gains) == {"kp", "ki"}
    summary = json.loads((out / "summary.json").read_text())
    assert summary["best_metrics"]["objective"] <= summary["start_metrics"]["objective"]
    tomllib.loads((out / "pi.toml").read_text())
    capsys.readouterr()
    # the file names its controller: no --controller needed
    assert main(["sine", "--duration", "0.5", "--no-figure", "--controller-params", str(out / "pi.toml"),
                 "--out", str(tmp_path / "run")]) == 0


@pytest.mark.parametrize("argv, message", [
    (["step", "--controller", "nosuch"], "unknown controller 'nosuch'"),
    (["tune", "step", "--controller", "nosuch"], "unknown controller 'nosuch'"),
    (["step", "--controller", "cascade", "--controller-params", "{unknown}"], "'zeta' is not a parameter"),
    (["step", "--controller", "cascade", "--controller-params", "{range}"], "'margin_k' = -1.0 is outside"),
    (["step", "--controller", "pi", "--controller-params", "{named}"], "is for controller 'cascade'"),
    (["compare-controllers", "--plants", "mars"], "unknown plant 'mars'"),
    (["compare-controllers", "--runs", "sine"], "needs a frequency"),
])
def test_bad_controller_input_is_one_line_and_exit_2(tmp_path, capsys, argv, message):
    files = {"{unknown}": "zeta = 1.0\n", "{range}": "margin_k = -1.0\n",
             "{named}": '[controller]\nname = "cascade"\nkp = 1.0\n'}
    for i, a in enumerate(argv):
        if a in files:
            path = tmp_path / "gains.toml"
            path.write_text(files[a])
            argv[i] = str(path)
    assert main(argv + ["--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1, err


def test_objective_adds_a_degree_per_100_mpa_of_stress_above_the_limit_and_a_degree_per_kelvin():
    from smajoint_mj.studies.tune import STRESS_LIMIT_MPA, TEMP_LIMIT_C

    m = {"rmse_deg": 1.0, "peak_abs_error_after_start_deg": 2.0, "overshoot_max_deg": 0.5,
         "peak_temp_c": TEMP_LIMIT_C - 5.0, "peak_stress_mpa": STRESS_LIMIT_MPA - 10.0}
    assert objective(m, "sine") == pytest.approx(3.0)  # within both limits: RMSE + peak after 2 s
    assert objective(m, "step") == pytest.approx(1.5)  # the staircase's peak is its overshoot
    assert objective({**m, "peak_stress_mpa": STRESS_LIMIT_MPA + 100.0}, "sine") == pytest.approx(4.0)
    assert objective({**m, "peak_temp_c": TEMP_LIMIT_C + 2.0}, "sine") == pytest.approx(5.0)
