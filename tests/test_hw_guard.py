"""The thermal guard and the load input on the emulated board (the real firmware in simavr, in
lockstep with the simulated joint): the same one loop as the twin, so the same protection."""
from __future__ import annotations

import numpy as np
import pytest

from hardware.connect import open_serial_plant
from smajoint_mj.core.params import JointParams
from smajoint_mj.core.sensor import one_count_deg
from smajoint_mj.experiments.board import run_hil
from smajoint_mj.experiments.paper import run_experiment
from smajoint_mj.sim.plant import SimPlant

pytestmark = pytest.mark.avr  # the real firmware in simavr (tests/conftest.py)


class FullDuty:
    fan = None

    def update(self, theta_ref_deg, theta_deg, dt):
        return 1.0, 1.0

    def terms(self):
        return {}

    def reset(self):
        pass


def test_the_guard_caps_full_duty_on_the_emulated_board_before_the_firmwares_budget_trips():
    p = JointParams()
    with open_serial_plant(emulate=True, params=p) as plant:
        run = run_hil("step", plant, p, duration=3.0, controller=FullDuty())
        trips = plant.stats.full_power_trips
    rec, g = run.recording, run.meta["guard"]
    assert not rec.interrupted and g["on"] and g["guard_active_s"] > 2.0
    # the guard's cap falls below 255 after ~0.6 s, inside the firmware's 1 s full-power budget
    assert trips == 0 and 0.3 < g["guard_first_active_s"] < 1.0
    applied = rec["duty_left_applied"]
    assert np.nanmax(applied[rec["time_s"] > 1.0]) < 1.0
    assert g["peak_temp_c"] <= 120.0  # the simulated joint behind the board: its true temperature


def test_a_load_pulse_on_the_emulated_board_moves_the_joint_as_on_the_twin():
    p = JointParams()
    with open_serial_plant(emulate=True, params=p) as plant:
        board = run_hil("disturbance", plant, p, duration=9.0)
    twin = run_experiment("disturbance", SimPlant(p), p, duration=9.0)
    b, t = board.metrics, twin.metrics
    assert b["disturbance_peak_error_deg"] > b["hold_error_before_deg"] + 1.0  # the pulse acted
    assert b["disturbance_peak_error_deg"] == pytest.approx(t["disturbance_peak_error_deg"], abs=one_count_deg(p.sensor))


def test_hil_takes_the_warm_up_and_reports_the_guard(tmp_path, capsys):
    import csv
    import json

    from smajoint_mj.cli.main import main

    out = tmp_path / "hil"
    assert main(["hil", "step", "--emulate", "--duration", "1", "--warmup", "1", "--no-figure", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "warm-up: 1 s" in text and "thermal guard: on" in text
    meta = json.loads((out / "summary.json").read_text())["meta"]
    assert meta["warmup_s"] == 1.0 and meta["guard"]["on"]
    with open(out / "step.csv") as f:
        times = [float(r["time_s"]) for r in csv.DictReader(f)]
    assert times[0] == pytest.approx(-1.0) and times[100] == 0.0 and times[-1] == pytest.approx(1.0)
