"""Parameter bounds, file reading, non-finite runs, atomic writes and the signal policy (issue 13)."""
from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import signal

import mujoco
import numpy as np
import pytest

from smajoint_mj.cli.main import main
from smajoint_mj.core import signals
from smajoint_mj.core.files import atomic_path
from smajoint_mj.core.params import SECTIONS, JointParams, ParamError, param_table
from smajoint_mj.experiments.paper import EXPERIMENTS


def test_a_utf8_bom_is_accepted(tmp_path, capsys):
    f = tmp_path / "bom.toml"
    f.write_bytes(b"\xef\xbb\xbf[wire]\nlength_mm = 100\n")  # what Windows editors write
    assert JointParams.from_toml(f).wire.length_mm == 100.0
    assert main(["params", "--params", str(f)]) == 0
    assert "100.0" in capsys.readouterr().out


def test_every_parameter_has_a_documented_range(capsys):
    assert main(["params"]) == 0
    out = capsys.readouterr().out
    assert "range" in out.splitlines()[0]
    for key, value, bounds, _ in param_table():
        assert bounds, f"{key} has no range"
        assert f"{key} " in out and bounds in out
        section, name = key.split(".")
        f = next(f for f in dataclasses.fields(getattr(JointParams(), section)) if f.name == name)
        if f.metadata["bounds"]:  # the default (Table 2) is inside its own range
            lo, hi = f.metadata["bounds"]
            assert lo <= value <= hi, key


def _numeric_fields():
    p = JointParams()
    for section in SECTIONS:
        for f in dataclasses.fields(getattr(p, section)):
            if f.metadata["bounds"]:
                yield section, f


@pytest.mark.parametrize("edge", [0, 1], ids=["lo", "hi"])
def test_every_range_edge_builds_or_is_refused_in_one_line(edge):
    """At each end of each range a parameter set either is accepted and its MJCF model compiles,
    or is refused with a ParamError (a relation with another parameter), never another exception."""
    from smajoint_mj.sim.model import load_model

    accepted = 0
    for section, f in _numeric_fields():
        value = f.metadata["bounds"][edge]
        try:
            p = JointParams().with_overrides({f"{section}.{f.name}": value})
        except ParamError as err:
            assert "\n" not in str(err)
            continue
        load_model(p, scene=False)
        accepted += 1
    assert accepted >= 36  # the rest break a relation (A_s < A_f, r2 < r1, ...): measured 36 of 41 lo, 37 hi


@pytest.mark.parametrize("key, value, needle", [
    ("sim.timestep_s", 1e-7, "outside its physical range [1e-06, 0.01]"),
    ("sensor.adc_bits", 2000, "outside its physical range [1, 24]"),
    ("sensor.seed", -1, "outside its physical range"),
    ("wire.length_mm", 1e300, "outside its physical range [5, 2000]"),
])
def test_out_of_range_values_name_the_range(key, value, needle):
    with pytest.raises(ParamError, match=r"outside its physical range") as err:
        JointParams().with_overrides({key: value})
    assert needle in str(err.value) and key in str(err.value)


def test_steps_per_tick_are_bounded():
    """control.period_s / sim.timestep_s above 10 000 is refused: each tick is one compiled call,
    and a short call keeps the run answering signals."""
    JointParams().with_overrides({"sim.timestep_s": 1e-6})  # 10 000 steps per 10 ms tick: allowed
    with pytest.raises(ParamError, match="steps per control tick"):
        JointParams().with_overrides({"sim.timestep_s": 1e-6, "control.period_s": 0.1})


def test_a_non_finite_state_stops_the_run_naming_it(tmp_path, monkeypatch, capsys):
    """A wire temperature that becomes NaN after 0.3 s: exit 1, one line naming temp_left_c, the rows
    before it kept (none of them NaN), the summary says why."""
    from smajoint_mj.sim import plant as sim_plant

    original = sim_plant.SimPlant.telemetry

    def nan_after(self):
        out = original(self)
        if self.joint.time_s > 0.305:  # from the tick at 0.31 s (0.3 s itself may be 0.3 + 1 ulp)
            out["temp_left_c"] = math.nan
        return out

    monkeypatch.setattr(sim_plant.SimPlant, "telemetry", nan_after)
    assert main(["step", "--duration", "1", "--no-figure", "--out", str(tmp_path)]) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "non-finite" in err and "temp_left_c = nan" in err and "t = 0.31" in err
    with open(tmp_path / "step.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 31 and all(math.isfinite(float(r["temp_left_c"])) for r in rows)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["interrupted"] and summary["stopped_by"] == "error" and "temp_left_c" in summary["cut"]


def test_mujoco_divergence_is_caught(params):
    """MuJoCo resets a diverged state to the rest pose and carries on; the plant turns its alarm into
    an error instead of a finite but meaningless run."""
    from smajoint_mj.core.plant import NonFiniteState
    from smajoint_mj.sim.plant import SimPlant

    full = params.with_overrides({"sim": {"scheme": "full", "timestep_s": 2e-4}})  # MuJoCo steps its data
    plant = SimPlant(full)
    plant.wait_until(0.01)  # fine so far
    plant.joint.data.qvel[:] = 1e30  # what a blown-up step leaves
    with pytest.raises(NonFiniteState, match="MuJoCo found a NaN, infinite or huge joint"):
        plant.wait_until(0.02)
    assert plant.joint.data.warning[mujoco.mjtWarning.mjWARN_BADQVEL].number > 0
    # the slaved default (MuJoCo only holds its pose): the same alarm from the hinge's own state
    plant = SimPlant(params)
    plant.wait_until(0.01)
    plant.joint.wires.omega[0] = math.nan  # a huge but finite velocity would end at the hinge's stop
    with pytest.raises(NonFiniteState, match="slaved joint has a NaN, infinite or huge joint"):
        plant.wait_until(0.02)


@pytest.mark.parametrize("name", list(EXPERIMENTS))
def test_the_dry_metric_names_are_what_a_run_reports(name, params):
    """sweep checks --metric before any work from a dry computation; it must match a real run."""
    from smajoint_mj.experiments.paper import run_experiment
    from smajoint_mj.sim.plant import SimPlant
    from smajoint_mj.studies.sweep import metric_names

    for duration in (0.5, 2.5):
        run = run_experiment(name, SimPlant(params), params, duration=duration)
        assert metric_names(name, params, duration) == list(run.metrics), (name, duration)
    assert EXPERIMENTS[name].sweep_metric in metric_names(name, params)


def test_an_atomic_write_never_leaves_a_cut_file(tmp_path):
    path = tmp_path / "x.csv"
    path.write_text("old, whole\n")
    with pytest.raises(RuntimeError), atomic_path(path) as tmp:
        tmp.write_text("new, cut")
        raise RuntimeError("interrupted mid-write")
    assert path.read_text() == "old, whole\n" and os.listdir(tmp_path) == ["x.csv"]
    with atomic_path(path) as tmp:
        assert tmp.suffix == ".csv" and tmp.parent == tmp_path
        tmp.write_text("new, whole\n")
    assert path.read_text() == "new, whole\n" and os.listdir(tmp_path) == ["x.csv"]


def test_the_signal_policy():
    """Outside a write a signal is a KeyboardInterrupt; inside one it waits, and is raised after."""
    before = signal.getsignal(signal.SIGTERM)  # SIG_DFL, or another library's (ray.init installs one)
    signals.install()
    try:
        for sig in (signal.SIGTERM, signal.SIGHUP, signal.SIGINT):
            with pytest.raises(KeyboardInterrupt, match=signal.Signals(sig).name):
                os.kill(os.getpid(), sig)
                for _ in range(1000):  # the handler runs between bytecodes
                    pass
        with signals.deferred():
            os.kill(os.getpid(), signal.SIGTERM)
            np.zeros(10).sum()
            assert signals.pending() == "SIGTERM"
        signals.hold()
        os.kill(os.getpid(), signal.SIGHUP)
        np.zeros(10).sum()
        with pytest.raises(KeyboardInterrupt, match="SIGTERM"):  # the first signal is the one named
            signals.release()
        assert signals.pending() is None
    finally:
        signals.uninstall()
    assert signal.getsignal(signal.SIGTERM) == before  # the handler from before is back
