"""The MuJoCo joint against the independent reduced-order model of Eq. 15 (tests/reduced_model.py).

Both run the same experiment through the same loop runner, sensor and controller. The
reduced model is given either Eq. 11's ideal transmission (r1 - r2)/2 or the one the MJCF
geometry really has (+1.1 %, tests/test_model.py); with the real one the two agree to
hundredths of a degree in open loop. Closed loop, a step response is a race between two
heating wires behind an ADC and an 8-bit PWM: a 1-count difference can shift a switching
instant by one control period, so the tolerance there is set from measured sensitivity
(the staircase moves by 0.29 deg RMS between dt = 0.2 ms and 10 us in the MuJoCo model).
The reduced model steps at REDUCED_DT = 0.1 ms, finer than the MuJoCo joint's default, so that
it stays a reference whatever the default step is.
"""
from __future__ import annotations

import numpy as np
import pytest
from reduced_model import ReducedPlant

from smajoint_mj.core.params import JointParams
from smajoint_mj.experiments.paper import run_experiment
from smajoint_mj.sim.model import load_model, transmission_m_per_rad
from smajoint_mj.sim.plant import SimPlant

REDUCED_DT = 1e-4


def rms(a, b):
    return float(np.sqrt(np.mean((a - b) ** 2)))


@pytest.fixture(scope="module")
def transmission():
    return transmission_m_per_rad(load_model(JointParams()))


@pytest.fixture(scope="module")
def open_loop_mujoco():
    p = JointParams()
    return run_experiment("open-loop", SimPlant(p), p)


def test_open_loop_agrees_with_eq15(open_loop_mujoco, transmission):
    p = JointParams()
    ours = open_loop_mujoco.recording["theta_true_deg"]
    real = run_experiment("open-loop", ReducedPlant(p, REDUCED_DT, transmission), p)
    assert rms(ours, real.recording["theta_true_deg"]) < 0.1  # measured 0.027 deg (slaved scheme at 0.5 ms)
    ideal = run_experiment("open-loop", ReducedPlant(p, REDUCED_DT), p)
    # Eq. 11's ideal lever arm turns the joint 1.1 % further: ~0.7 deg at the 61 deg peak
    assert rms(ours, ideal.recording["theta_true_deg"]) < 1.0
    assert ideal.metrics["peak_angle_deg"] / open_loop_mujoco.metrics["peak_angle_deg"] == pytest.approx(
        transmission / 1e-3, rel=0.01)


def test_closed_loop_step_agrees_with_eq15(transmission):
    p = JointParams()
    ours = run_experiment("step", SimPlant(p), p, duration=20.0)
    ref = run_experiment("step", ReducedPlant(p, REDUCED_DT, transmission), p, duration=20.0)
    assert rms(ours.recording["theta_true_deg"], ref.recording["theta_true_deg"]) < 0.5  # measured 0.18 (0.5 ms)
    assert ours.metrics["rmse_deg"] == pytest.approx(ref.metrics["rmse_deg"], abs=0.2)
