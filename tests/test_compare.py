"""`smajoint compare-controllers`: the perturbed plants are what they say, and a batched row is the run
the same controller makes alone on that plant."""
from __future__ import annotations

import csv

import pytest

from smajoint_mj.cli.main import main
from smajoint_mj.core.metrics import combine, wire_metrics
from smajoint_mj.core.params import JointParams
from smajoint_mj.experiments.paper import make_controller, make_guard, run_experiment
from smajoint_mj.sim.plant import SimPlant
from smajoint_mj.studies.compare import PERTURBATIONS, Entry, perturbed


def test_perturbed_plants():
    base = JointParams()
    plants = {label: perturbed(base, change) for label, change in PERTURBATIONS}
    assert plants["nominal"] == base
    assert plants["eps_L-20%"].wire.max_recoverable_strain == pytest.approx(0.016)
    assert plants["eps_L+20%"].wire.initial_strain == pytest.approx(0.024)
    assert plants["h0x0.5"].thermal.h0_forced_w_m2_c == pytest.approx(40.0)
    assert plants["h0x2"].thermal.h0_forced_w_m2_c == pytest.approx(160.0)
    assert plants["ambient35C"].thermal.ambient_c == 35.0
    assert plants["prestress100"].wire.prestress_mpa == 100.0
    assert plants["noise1count"].sensor.noise_v_rms == pytest.approx(5.0 / 1024)


def test_compare_command_rows_equal_single_runs(tmp_path, capsys):
    out = tmp_path / "cmp"
    assert main(["compare-controllers", "--runs", "sine-0.1", "--plants", "h0x2", "--duration", "3",
                 "--only", "pi-paper,cascade", "--jobs", "1", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "nominal plant" in text and "h0x2" in text and "update time" in text
    with open(out / "compare.csv") as f:
        rows = list(csv.DictReader(f))
    assert {(r["controller"], r["plant"]) for r in rows} == {
        ("pi-paper", "nominal"), ("pi-paper", "h0x2"), ("cascade", "nominal"), ("cascade", "h0x2")}
    assert (out / "compare.png").stat().st_size > 10_000
    # the cascade row on the h0 x 2 plant, designed on the nominal parameters, run alone
    plant = perturbed(JointParams(), dict(PERTURBATIONS)["h0x2"])
    from smajoint_mj.studies.compare import default_entries

    entry: Entry = next(e for e in default_entries() if e.label == "cascade")
    controller = make_controller("sine", "cascade", entry.gains_for("sine-0.1"), params=JointParams())
    # the guard knows what the controller knows: the design model (nominal), not the plant
    alone = run_experiment("sine", SimPlant(plant), plant, duration=3.0, freq=0.1, controller=controller,
                           guard=make_guard(JointParams()))
    m = combine(alone.metrics, wire_metrics(alone.recording, plant))
    row = next(r for r in rows if r["controller"] == "cascade" and r["plant"] == "h0x2")
    assert float(row["rmse_deg"]) == pytest.approx(m["rmse_deg"], abs=1e-6)
    assert float(row["energy_j"]) == pytest.approx(m["energy_j"], rel=1e-9)


def test_the_default_runs_are_the_benchmarks_runs():
    from smajoint_mj.cli.control import DEFAULT_RUNS
    from smajoint_mj.studies.compare import RUNS, runs_text

    assert DEFAULT_RUNS == runs_text(RUNS) and ("disturbance", None) in RUNS and ("sine", 0.2) in RUNS
    assert ("bandwidth", None) in RUNS
