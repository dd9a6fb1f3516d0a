"""Closed loop on the twin (10-bit ADC, 8-bit PWM, cold start): the model-based controller against the
paper's PI, and the same controller through the emulated board.

Tolerances come from measured runs (the measurements are in the comments), with margins for the
last-digit sensitivity of a relay-like loop behind a quantiser (docs/simulation.md: 'How the simulation is put
together').
"""
from __future__ import annotations

import numpy as np
import pytest

from smajoint_mj.core.metrics import combine, wire_metrics
from smajoint_mj.core.params import JointParams
from smajoint_mj.experiments.paper import make_controller, run_experiment
from smajoint_mj.sim.plant import SimPlant

P = JointParams()


def _run(name, controller, duration, freq=None, params=P):
    run = run_experiment(name, SimPlant(params), params, duration=duration, freq=freq, controller=controller)
    return run, combine(run.metrics, wire_metrics(run.recording, params))


def _tuned(label, run):
    """The shipped gains (controllers/tuned/, written by `smajoint tune`) of a comparison row."""
    from smajoint_mj.studies.compare import default_entries

    e = next(e for e in default_entries() if e.label == label)
    experiment = run.split("-")[0]
    return make_controller(experiment, e.controller, e.gains_for(run), params=P)


@pytest.mark.slow
def test_model_based_controllers_track_the_fast_sine_better_than_the_pis():
    # measured, 8 s of the 0.1 Hz sine: rmse / peak |error| after 2 s: paper PI 1.89 / 5.14, tuned PI
    # 1.41 / 1.18, bias-pi 1.16 / 0.76, cascade 1.22 / 1.00 deg with the duty acting at the sample;
    # with the board's 6 ms sample-to-pin latency (control.actuation_delay_s, the default since issue 10):
    # paper PI 1.82 / 2.72, tuned PI (re-tuned, main) 1.48 / 0.94, bias-pi 1.19 / 2.31, cascade 1.24 / 2.24 deg
    # (gains tuned without it); so the peak bound is 0.9x the paper PI's, not 0.5x
    runs = {label: _run("sine", _tuned(label, "sine-0.1") if label != "pi-paper" else make_controller("sine"),
                        8.0, 0.1)[1]
            for label in ("pi-paper", "pi-tuned", "bias-pi", "cascade")}
    for label, m in runs.items():
        print(f"0.1 Hz, 8 s, {label}: rmse {m['rmse_deg']:.3f}, after 2 s {m['rmse_after_start_deg']:.3f}, "
              f"peak after 2 s {m['peak_abs_error_after_start_deg']:.3f}, T_peak {m['peak_temp_c']:.1f} C")
    pi, tuned = runs["pi-paper"], runs["pi-tuned"]
    for label in ("bias-pi", "cascade"):
        m = runs[label]
        assert m["rmse_deg"] < 0.7 * pi["rmse_deg"], label
        assert m["peak_abs_error_after_start_deg"] < 0.9 * pi["peak_abs_error_after_start_deg"], label
        assert m["rmse_deg"] < tuned["rmse_deg"], label  # the cold start: both wires heat from the first tick
        assert m["peak_temp_c"] < 120.0, label


def test_bias_pi_steps_fast_without_a_limit_cycle():
    # measured (10 s, two steps): response 0.31 s, overshoot 2.15 deg, hold ripple 0.35 deg (one count),
    # T_peak 94.7 C. (The cascade's staircase gains ring: ripple 1.4 deg, response 1.5 s; see docs/controllers.md.)
    for label in ("bias-pi",):
        run, m = _run("step", _tuned(label, "step"), 10.0)
        print(f"staircase 10 s, {label}: response {run.metrics['response_time_mean_s']:.3f} s, overshoot "
              f"{m['overshoot_max_deg']:.3f}, within a count after {m['settle_to_ref_max_s']:.2f} s, "
              f"ripple {m['hold_ripple_max_deg']:.3f}, T_peak {m['peak_temp_c']:.1f}")
        assert run.metrics["response_time_mean_s"] < 0.45, label
        assert m["overshoot_max_deg"] < 3.0, label
        assert m["limit_cycle"] == 0.0, label
        assert m["peak_temp_c"] < 120.0, label


@pytest.mark.avr
@pytest.mark.slow
@pytest.mark.parametrize("name", ["safe-bias-pi", "bias-pi", "cascade"])
def test_model_based_controller_through_the_emulated_board_matches_its_simulated_run(name):
    """The same controller, unchanged, on the firmware in simavr (PC-side control)."""
    from hardware.connect import open_serial_plant
    from smajoint_mj.experiments.board import run_hil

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
    # measured with the board's 6 ms sample-to-pin latency simulated (control.actuation_delay_s):
    # RMS 0.000 deg for all three, the same ADC count on every tick (0.71 deg for safe-bias-pi, 0.45
    # for bias-pi, 0.61 for cascade before it was); the target is 0.2 deg
    assert rms < 0.05
    assert abs(hil.metrics["rmse_deg"] - sim.metrics["rmse_deg"]) < 0.05
