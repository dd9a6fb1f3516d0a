"""Closed loop on the twin (10-bit ADC, 8-bit PWM, cold start): the model-based controller against the
paper's PI, and the same controller through the emulated board.

Tolerances come from measured runs (the measurements are in the comments), with margins for the
last-digit sensitivity of a relay-like loop behind a quantiser (README: 'How the simulation is put
together').
"""
from __future__ import annotations

import numpy as np
import pytest

from smajoint_mj.control_metrics import control_metrics
from smajoint_mj.experiments import make_controller, run_experiment
from smajoint_mj.params import JointParams
from smajoint_mj.sim_plant import SimPlant

P = JointParams()


def _run(name, controller, duration, freq=None, params=P):
    run = run_experiment(name, SimPlant(params), params, duration=duration, freq=freq, controller=controller)
    return run, control_metrics(run.recording, params, 5.0 if name == "step" else None)


def test_cascade_tracks_the_fast_sine_far_better_than_the_papers_pi():
    _, pi = _run("sine", make_controller("sine"), 8.0, 0.1)
    _, mb = _run("sine", make_controller("sine", "cascade", params=P), 8.0, 0.1)
    print(f"0.1 Hz, 8 s: PI rmse after 2 s {pi['rmse_after_start_deg']:.2f}, peak {pi['peak_abs_error_after_start_deg']:.2f}; "
          f"cascade {mb['rmse_after_start_deg']:.2f}, {mb['peak_abs_error_after_start_deg']:.2f}; "
          f"T_peak {mb['peak_temp_c']:.1f} C")
    assert mb["rmse_after_start_deg"] < 0.5 * pi["rmse_after_start_deg"]
    assert mb["peak_abs_error_after_start_deg"] < 0.5 * pi["peak_abs_error_after_start_deg"]
    assert mb["peak_temp_c"] < 120.0


def test_cascade_steps_fast_without_overshoot():
    run, m = _run("step", make_controller("step", "cascade", params=P), 10.0)
    print({k: round(v, 3) for k, v in m.items()}, run.metrics["response_time_mean_s"])
    assert run.metrics["response_time_mean_s"] < 0.6
    assert m["overshoot_max_deg"] < 1.5
    assert m["limit_cycle"] == 0.0


@pytest.mark.avr
@pytest.mark.parametrize("name", ["bias-pi", "cascade"])
def test_model_based_controller_through_the_emulated_board_matches_its_simulated_run(name):
    """The same controller, unchanged, on the firmware in simavr (PC-side control)."""
    from hardware.hil import open_serial_plant, run_hil

    duration = 6.0
    sim, _ = _run("sine", make_controller("sine", name, params=P), duration, 0.1)
    with open_serial_plant(emulate=True, params=P) as plant:
        hil = run_hil("sine", plant, P, duration=duration, freq=0.1,
                      controller=make_controller("sine", name, params=P))
    a, b = sim.recording, hil.recording
    assert len(a) == len(b) and not b.interrupted, b.error
    rms = float(np.sqrt(np.mean((a["theta_deg"] - b["theta_deg"]) ** 2)))
    print(f"{name}, hil --emulate vs simulation, 0.1 Hz for {duration:g} s: RMS {rms:.3f} deg; "
          f"rmse {hil.metrics['rmse_deg']:.3f} vs {sim.metrics['rmse_deg']:.3f}")
    assert rms < 1.0
    assert abs(hil.metrics["rmse_deg"] - sim.metrics["rmse_deg"]) < 0.3
