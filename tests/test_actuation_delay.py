"""The board's sample-to-pin latency in the simulated loop (``control.actuation_delay_s``).

The board's new duty reaches the pins 6 ms after the ADC sample it was computed from
(measured on the emulated UNO, tests/test_hw_closed_loop.py); the simulated plant and the
batched runs hold the previous duty that long, and the identification replays a log the same way.
"""
from __future__ import annotations

import numpy as np
import pytest

from smajoint_mj.core.params import JointParams, ParamError
from smajoint_mj.experiments.batch import run_batch
from smajoint_mj.experiments.paper import run_experiment
from smajoint_mj.sim.plant import SimPlant

NO_DELAY = JointParams().with_overrides({"control": {"actuation_delay_s": 0.0}})


def test_the_default_is_the_emulated_boards_6_ms():
    assert JointParams().control.actuation_delay_s == 0.006


def test_a_drive_acts_the_delay_after_its_sample():
    # Full duty from the first sample on a joint at rest: the delayed joint is the undelayed one 6 ms
    # later (the rest state before it is stationary), to the last bit.
    now, late = SimPlant(NO_DELAY), SimPlant(JointParams())
    for plant in (now, late):
        plant.wait_until(0.0)
        plant.write(1.0, 0.0, True)
    now.wait_until(0.5)
    late.wait_until(0.506)
    assert now.joint.theta_rad > 0.1  # it moved (0.5 s at full duty: past A_s)
    assert late.joint.theta_rad == now.joint.theta_rad
    assert late.joint.state.array.tolist() == now.joint.state.array.tolist()
    # and at the same instant the delayed one lags: its wire is cooler
    late2 = SimPlant(JointParams())
    late2.wait_until(0.0)
    late2.write(1.0, 0.0, True)
    late2.wait_until(0.5)
    assert late2.joint.state.temp[0] < now.joint.state.temp[0]


def test_a_ticks_telemetry_is_taken_at_its_sample():
    # The pending drive has not acted when the loop logs a tick: at full duty from t = 0 the left
    # wire of tick 1 has heated for 4 ms (10 - 6), not 10; tick 0 is still at ambient.
    runs = {d: run_experiment("open-loop", SimPlant(p), p, duration=0.05).recording
            for d, p in (("late", JointParams()), ("now", NO_DELAY))}
    late, now = runs["late"], runs["now"]
    np.testing.assert_allclose(late["plant_time_s"], late["time_s"], atol=1e-9)
    assert late["temp_left_c"][0] == now["temp_left_c"][0] == JointParams().thermal.ambient_c
    ambient = JointParams().thermal.ambient_c
    rise_late, rise_now = late["temp_left_c"][1] - ambient, now["temp_left_c"][1] - ambient
    assert rise_late == pytest.approx(0.4 * rise_now, rel=0.02)  # heating is ~linear over 10 ms


def test_batched_runs_hold_the_drive_as_the_single_plant():
    p = JointParams()
    single = run_experiment("sine", SimPlant(p), p, duration=3.0, freq=0.1).recording
    batch = run_batch("sine", [p, NO_DELAY.with_overrides({"control": {"actuation_delay_s": 0.006}})],
                      duration=3.0, freq=0.1)
    for b in batch:
        np.testing.assert_allclose(b.recording["theta_true_deg"], single["theta_true_deg"], atol=1e-9)
    # and the delay changes the run: measured 0.1 deg RMS over these 3 s of the paper's PI
    free = run_experiment("sine", SimPlant(NO_DELAY), NO_DELAY, duration=3.0, freq=0.1).recording
    assert np.sqrt(np.mean((free["theta_true_deg"] - single["theta_true_deg"]) ** 2)) > 0.01


def test_a_batch_needs_one_delay_and_a_delay_below_the_period():
    with pytest.raises(ParamError, match=r"\[control\]"):
        run_batch("step", [JointParams(), NO_DELAY], duration=0.1)
    with pytest.raises(ParamError, match="actuation_delay_s"):
        JointParams().with_overrides({"control": {"actuation_delay_s": 0.01}})
