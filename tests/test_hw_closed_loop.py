"""Closed loop through the emulated firmware against the pure simulation of the same experiment.

PC-side control: the board samples the angle, the SAMPLE frame crosses the link, the host computes,
the SET frame crosses back; the new duty reaches the pin 6 ms after the ADC read, on every change
(measured here from the firmware's pin events, hardware/latency.py). The simulated loop models that
latency (``control.actuation_delay_s`` = 6 ms) and the emulated ADC has the chip's transfer function,
so both runs read the same count on every tick. Measured (scripts/hil_agreement.py, the whole runs):
RMS difference 0.000 deg for the paper's PI, the tuned PI, bias-pi and cascade on the 0.1 Hz sine and
the staircase (every reading equal); without the latency in the simulation it was 0.94 (paper PI),
0.36 (tuned PI) and 0.38 deg (bias-pi) on the sine.

With the PI on the board the duty is written in the sample's own tick (0 ms), and the set-point the
host sends reaches the board's PI one sample later: against a simulation with no latency and the
reference one period late, the measured difference is 2e-15 deg RMS over 15 s (float32 on the
board, float64 in Python never chose a different duty level).

Tolerance (stated): RMS difference of the joint angle below 0.05 deg (one ADC count is 0.35 deg),
tracking RMSE within 0.05 deg of the simulation's.
"""
import json
import subprocess
import sys

import numpy as np
import pytest

from hardware.connect import open_serial_plant
from hardware.latency import SampleToPin
from smajoint_mj.core.params import JointParams
from smajoint_mj.experiments.board import FirstTickAtZero, onboard_program, run_hil
from smajoint_mj.experiments.paper import make_controller, run_experiment
from smajoint_mj.sim.plant import SimPlant

pytestmark = pytest.mark.avr  # the real firmware in simavr (tests/conftest.py)

RMS_TOL_DEG = 0.05
RMSE_TOL_DEG = 0.05


def _compare(duration, onboard=False, experiment="step", freq=None, controller=None):
    """(sim, hil, RMS of the angle difference, the board's sample-to-pin delays in ms)."""
    params = JointParams()
    # On the board the law's duty acts ACTUATION_DELAY_MS after its sample (the PC's latency, which the
    # twin models) and the host sends each tick's set-point ahead (OnboardController.preview): the
    # simulation is the same for both modes but for the board's first tick.
    sim_params, sim_controller = params, controller() if controller else None
    if onboard:
        sim_controller = FirstTickAtZero(make_controller(experiment, params=params))
    sim = run_experiment(experiment, SimPlant(sim_params), sim_params, duration=duration, freq=freq,
                         controller=sim_controller)
    probe = SampleToPin()
    with open_serial_plant(emulate=True, params=params, onboard=onboard_program(experiment) if onboard else None) as plant:
        plant.clock.on_step = probe
        hil = run_hil(experiment, plant, params, duration=duration, freq=freq, onboard=onboard,
                      controller=controller() if controller and not onboard else None)
    a, b = sim.recording, hil.recording
    assert len(a) == len(b) and not b.interrupted, b.error
    rms = float(np.sqrt(np.mean((a["theta_deg"] - b["theta_deg"]) ** 2)))
    return sim, hil, rms, probe.delays_ms()


def _tracks(run, levels_deg):
    rec = run.recording
    for k, level in enumerate(levels_deg):  # the last second of every 5 s step
        sel = (rec["time_s"] > 5 * k + 4) & (rec["time_s"] < 5 * k + 5)
        assert abs(np.mean(rec["theta_deg"][sel]) - level) < 4.0, (k, level)


def test_first_steps_pc_control_agree_with_simulation():
    sim, hil, rms, _ = _compare(10.0)
    print(f"HIL (PC control) vs simulation, 10 s: RMS {rms:.2f} deg")
    assert rms < RMS_TOL_DEG
    assert abs(hil.metrics["rmse_deg"] - sim.metrics["rmse_deg"]) < RMSE_TOL_DEG
    _tracks(hil, (10, 20))
    link = hil.meta["hil"]["link"]
    assert link["samples_lost"] == link["frames_corrupt"] == link["late"] == link["reconnects"] == 0


@pytest.mark.slow
def test_onboard_pi_agrees_with_simulation():
    sim, hil, rms, delays = _compare(15.0, onboard=True)
    print(f"HIL (on-board PI) vs simulation, 15 s: RMS {rms:.2f} deg")
    assert rms < RMS_TOL_DEG
    assert abs(hil.metrics["rmse_deg"] - sim.metrics["rmse_deg"]) < RMSE_TOL_DEG
    _tracks(hil, (10, 20, 30))
    # every duty change ACTUATION_DELAY_MS after its sample: the twin's actuation delay
    assert np.median(delays) == JointParams().control.actuation_delay_s * 1000
    assert np.mean(delays == np.median(delays)) > 0.99, np.unique(delays, return_counts=True)


def test_bias_pi_through_the_emulated_board_follows_its_simulation():
    """Issue 10's target: the same controller through `hil --emulate` within 0.2 deg RMS of its
    simulated run. Measured over the whole 20 s 0.1 Hz sine (tuned gains, controllers/tuned/bias-pi.toml):
    0.000 deg, every one of 2001 readings equal; 8 s here. The sample-to-pin latency the simulation
    assumes is the one the board shows: 6 ms on every duty change (1826 of 1827 over 20 s; the other
    is the BYE at the end)."""
    from smajoint_mj.studies.compare import default_entries, make

    entry = next(e for e in default_entries() if e.label == "bias-pi")
    sim, hil, rms, delays = _compare(8.0, experiment="sine", freq=0.1,
                                     controller=lambda: make(entry, "sine", 0.1, JointParams()))
    print(f"bias-pi, 0.1 Hz sine, 8 s: HIL vs simulation RMS {rms:.4f} deg; sample->pin {np.median(delays)} ms")
    assert rms < RMS_TOL_DEG < 0.2
    assert abs(hil.metrics["rmse_deg"] - sim.metrics["rmse_deg"]) < RMSE_TOL_DEG
    assert np.median(delays) == JointParams().control.actuation_delay_s * 1000
    assert np.mean(delays == np.median(delays)) > 0.99, np.unique(delays, return_counts=True)


@pytest.mark.slow
def test_step_staircase_with_emulate_via_cli(tmp_path):
    """`smajoint hil --emulate step`: the whole Fig. 9 staircase, output folder, table."""
    out = tmp_path / "hil-step"
    proc = subprocess.run([sys.executable, "-m", "smajoint_mj", "hil", "--emulate", "step", "--out", str(out),
                           "--no-figure"], capture_output=True, text=True, timeout=600)
    if proc.returncode != 0 and "No module named smajoint_mj.cli.main.__main__" in proc.stderr:
        pytest.skip("smajoint_mj.cli.main is not runnable with -m")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "rmse_deg" in proc.stdout and "link:" in proc.stdout
    summary = json.loads((out / "summary.json").read_text())
    assert summary["meta"]["hil"]["link"]["samples_lost"] == 0
    hil_csv = np.genfromtxt(out / "step.csv", delimiter=",", names=True)
    params = JointParams()
    sim = run_experiment("step", SimPlant(params), params)
    theta_sim = sim.recording["theta_deg"]
    rms = float(np.sqrt(np.mean((theta_sim - hil_csv["theta_deg"]) ** 2)))
    print(f"HIL (PC control) vs simulation, full staircase: RMS {rms:.2f} deg")
    assert rms < RMS_TOL_DEG
    assert abs(summary["metrics"]["rmse_deg"] - sim.metrics["rmse_deg"]) < RMSE_TOL_DEG
    assert (out / "samples.csv").exists()
