"""One place per concept: the experiment and controller registries, the CLI tree, the column catalogue."""
from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from smajoint_mj.cli import common as cli_common
from smajoint_mj.cli.main import main
from smajoint_mj.core.columns import CATALOGUE, CSV_FIRST
from smajoint_mj.core.metrics import tracking_metrics
from smajoint_mj.experiments.paper import EXPERIMENTS, PAPER_VALUES, staircase
from smajoint_mj.experiments.spec import Experiment, RunOptions

ROOT = Path(__file__).resolve().parent.parent


def _python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)


def test_the_cli_modules_import_in_either_order_and_the_leaf_imports_no_command_module():
    for first, second in (("smajoint_mj.cli.hardware", "smajoint_mj.cli.main"), ("smajoint_mj.cli.main", "smajoint_mj.cli.hardware")):
        proc = _python(f"import {first}, {second}")
        assert proc.returncode == 0, proc.stderr
    proc = _python("import sys, smajoint_mj.cli.common; "
                   "print('smajoint_mj.cli.main' in sys.modules, 'smajoint_mj.cli.hardware' in sys.modules)")
    assert proc.stdout.split() == ["False", "False"], proc.stderr


def test_a_broken_hardware_package_is_an_error_not_a_missing_command():
    proc = _python("import sys; sys.modules['smajoint_mj.cli.hardware'] = None; import smajoint_mj.cli.main")
    assert proc.returncode != 0 and "smajoint_mj.cli.hardware" in proc.stderr


def test_every_registered_experiment_is_a_command_of_both_clis_and_of_sweep():
    parser = cli_common.build_parser("smajoint")
    sub = next(a for a in parser._actions if a.dest == "command").choices
    for name in EXPERIMENTS:
        assert name in sub, name
    hil_choices = next(a for a in sub["hil"]._actions if a.dest == "experiment").choices
    sweep_choices = next(a for a in sub["sweep"]._actions if a.dest == "experiment").choices
    assert list(hil_choices) == list(EXPERIMENTS) == list(sweep_choices)


def test_the_paper_plan_is_what_the_paper_reports():
    from smajoint_mj.cli.main import paper_plan

    keys = {EXPERIMENTS[n].key(EXPERIMENTS[n].resolve(o)) for n, o in paper_plan()}
    assert keys == set(PAPER_VALUES) - {"design-sweep"}
    durations = [EXPERIMENTS[n].duration_s(EXPERIMENTS[n].resolve(o)) for n, o in paper_plan()]
    assert durations == sorted(durations, reverse=True)  # longest first: they run in parallel


def test_options_an_experiment_does_not_take_are_refused(capsys):
    assert main(["sweep", "step", "--vary", "wire.length_mm=70,80", "--freq", "0.1"]) == 2
    assert "--freq does not apply to the step experiment" in capsys.readouterr().err
    with pytest.raises(ValueError, match="takes no freq"):
        EXPERIMENTS["step"].resolve(RunOptions(freq_hz=0.1))


@pytest.fixture
def hold_experiment():
    """A new experiment added in one place: a registry entry and its reference/metrics functions."""
    entry = EXPERIMENTS.add(Experiment(
        "test-hold", "hold 15 deg", "", duration_s=lambda o: 1.5, reference=lambda o: lambda t: 15.0,
        metrics=lambda rec, o, p: tracking_metrics(rec["time_s"], rec["theta_deg"], rec["theta_ref_deg"]),
        controller="pi", gains={"kp": 0.3, "ki": 0.1}, sweep_metric="rmse_deg", panels=("angle", "duty"),
        title=lambda o: "hold 15 deg"))
    yield entry
    del EXPERIMENTS._entries["test-hold"]


def test_an_experiment_added_to_the_registry_runs_everywhere(hold_experiment, tmp_path):
    assert main(["test-hold", "--out", str(tmp_path / "run")]) == 0
    with open(tmp_path / "run" / "test-hold.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 151 and float(rows[-1]["theta_ref_deg"]) == 15.0
    assert float(rows[-1]["theta_deg"]) > 5.0  # the PI has turned the joint towards 15 deg
    assert (tmp_path / "run" / "test-hold.png").stat().st_size > 5_000
    assert main(["sweep", "test-hold", "--vary", "wire.prestress_mpa=40,60", "--jobs", "1",
                 "--out", str(tmp_path / "sweep")]) == 0
    with open(tmp_path / "sweep" / "sweep.csv") as f:
        assert len(list(csv.DictReader(f))) == 2


def test_the_registry_refuses_a_name_twice_and_names_the_known_ones():
    with pytest.raises(ValueError, match="already registered"):
        EXPERIMENTS.add(EXPERIMENTS["step"])
    with pytest.raises(KeyError, match="known: open-loop, step"):
        EXPERIMENTS["nope"]


def test_single_step_is_the_staircases_first_step():
    exp = EXPERIMENTS["single-step"]
    t = np.arange(0.0, 5.0, 0.01)
    ref = exp.reference(exp.resolve())
    assert [ref(x) for x in t] == [staircase(x) for x in t]


# --- controllers ----------------------------------------------------------------------------
def test_controllers_command_lists_every_controller(capsys):
    from controllers.registry import CONTROLLERS

    assert main(["controllers"]) == 0
    out = capsys.readouterr().out
    for name in CONTROLLERS:
        assert f"\n{name} " in "\n" + out


@pytest.mark.parametrize("gains, needle", [
    ("kq = 1.0\n", "'kq' is not a parameter of controller 'pi'"),
    ("kp = -1.0\n", "'kp' = -1.0 is outside [0, 100]"),
    ("kp = 'x'\n", "'kp' must be a number"),
    ("kp = \n", "not valid TOML"),
])
def test_a_bad_controller_file_is_one_line(tmp_path, capsys, gains, needle):
    f = tmp_path / "gains.toml"
    f.write_text(gains)
    assert main(["step", "--duration", "0.1", "--controller", "pi", "--controller-params", str(f),
                 "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and "\n" not in err


def test_an_unknown_controller_is_one_line(tmp_path, capsys):
    assert main(["step", "--controller", "nope", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "unknown controller 'nope'" in err and "\n" not in err


def test_controller_params_change_the_run(tmp_path):
    f = tmp_path / "gains.toml"
    f.write_text("[controller]\nname = 'pi'\nkp = 0.6\nki = 0.5\n")
    assert main(["sine", "--freq", "0.1", "--duration", "4", "--no-figure", "--out", str(tmp_path / "a")]) == 0
    assert main(["sine", "--freq", "0.1", "--duration", "4", "--no-figure", "--controller-params", str(f),
                 "--out", str(tmp_path / "b")]) == 0
    a = np.genfromtxt(tmp_path / "a" / "sine.csv", delimiter=",", names=True)
    b = np.genfromtxt(tmp_path / "b" / "sine.csv", delimiter=",", names=True)
    assert np.max(np.abs(a["duty_left"] - b["duty_left"])) > 0.1
    # the P term is kp * error: the logged terms say which gains ran
    i = np.argmax(np.abs(b["error_deg"]))
    assert b["p_left"][i] == pytest.approx(0.6 * b["error_deg"][i], rel=1e-6)


# --- columns -----------------------------------------------------------------------------------
def test_every_column_of_a_simulated_run_is_in_the_catalogue_and_the_csv_starts_with_the_main_ones(tmp_path):
    assert main(["step", "--duration", "0.2", "--no-figure", "--out", str(tmp_path)]) == 0
    with open(tmp_path / "step.csv") as f:
        header = next(csv.reader(f))
    assert tuple(header[:len(CSV_FIRST)]) == CSV_FIRST
    assert set(header) <= set(CATALOGUE), set(header) - set(CATALOGUE)


def test_the_rerun_layout_reads_the_catalogue():
    pytest.importorskip("rerun")
    from smajoint_mj.io.rerun.layout import series_path, series_style

    for c in CATALOGUE.values():
        if c.panel:
            assert series_path(c.name) == f"plots/{c.panel}"
            assert series_style(c.name) == (c.label, c.colour)
    assert series_path("samples_lost") == "plots/link/errors/samples_lost"
    assert series_path("something_new") == "plots/other/something_new"
