"""A mechanism on the emulated UNO (docs/mechanisms.md, "On a board"): the real firmware in simavr,
its two MOSFET pins driving the mechanism's channels and its ADC reading the measured joint, in
lockstep with the mechanism's simulation; a mechanism the UNO cannot drive is refused in one line."""
from __future__ import annotations

import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from smajoint_mj.experiments.mechanism import run_mechanism
from smajoint_mj.sim.mechanism import load_mechanism

pytestmark = pytest.mark.avr  # the real firmware in simavr (tests/conftest.py)


def smajoint(*args):
    return subprocess.run([sys.executable, "-m", "smajoint_mj", *args], capture_output=True, text=True, timeout=600)


def read_csv(path) -> dict[str, np.ndarray]:
    with open(path) as f:
        rows = list(csv.reader(f))
    return {name: np.array([float(r[i]) for r in rows[1:]]) for i, name in enumerate(rows[0])}


def test_the_bias_spring_steps_on_the_emulated_board_as_in_simulation(tmp_path):
    """The staircase's first levels on the slide (mm): the emulated board's run follows its reference as
    the simulated mechanism's does; its wire state is the mechanism's bundle, its PWM pins the channel's duty."""
    out = tmp_path / "hil"
    proc = smajoint("hil", "--emulate", "step", "--mechanism", "bias_spring", "--duration", "12", "--no-figure",
                    "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    c = read_csv(out / "step.csv")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["meta"]["mechanism"] == "bias_spring" and summary["paper"] == {}
    assert summary["meta"]["hil"]["link"]["samples_lost"] == 0 and summary["meta"]["guard"]["on"]
    assert {"position_stroke_mm", "position_ref_stroke_mm", "duty_pull", "temp_wire_c", "position_true_stroke_mm",
            "pwm_left_pin"} <= set(c)
    np.testing.assert_array_equal(c["pwm_right_pin"], 0.0)  # D10 drives nothing: the slide has one channel
    sim = run_mechanism("step", load_mechanism("bias_spring"), duration=12.0).recording
    t = c["time_s"]
    for level_end in (4.99, 9.99):  # the end of each 5 s hold: both within 0.2 mm of the level
        k = int(np.argmin(np.abs(t - level_end)))
        ref = c["position_ref_stroke_mm"][k]
        assert abs(c["position_stroke_mm"][k] - ref) < 0.2, (level_end, c["position_stroke_mm"][k], ref)
        assert abs(sim["position_stroke_mm"][k] - ref) < 0.2
    assert 20.0 < c["temp_wire_c"].max() < 120.0  # heated, below the guard's limit


def test_the_paper_joint_runs_open_loop_on_the_emulated_board_as_a_mechanism(tmp_path):
    out = tmp_path / "ol"
    proc = smajoint("hil", "--emulate", "open-loop", "--mechanism", "paper_joint", "--duration", "4", "--no-figure",
                    "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    c = read_csv(out / "open-loop.csv")
    sim = run_mechanism("open-loop", load_mechanism("paper_joint"), duration=4.0)
    peak, sim_peak = c["theta_hinge_deg"].max(), sim.metrics["peak_angle_deg"]
    assert peak > 30.0 and abs(peak - sim_peak) < 2.0, (peak, sim_peak)  # the same pulse on the same joint
    assert c["pwm_left_pin"].max() == 255 and c["pwm_right_pin"].max() == 0

