"""The load disturbance input: an external torque on the hinge, in both stepping schemes, the batch
and the emulated board's joint, checked against the joint's stiffness."""
from __future__ import annotations

import math

import numpy as np
import pytest

from smajoint_mj.core.params import PRESETS, JointParams
from smajoint_mj.core.plant import LoadPulse
from smajoint_mj.experiments.batch import run_batch
from smajoint_mj.experiments.paper import DISTURBANCE_START_S, holding_torque_nm, run_experiment
from smajoint_mj.sim.joint import SimJoint
from smajoint_mj.sim.model import load_model, transmission_m_per_rad
from smajoint_mj.sim.plant import SimPlant

TORQUE_NM = 2e-3


def cold_stiffness_nm_per_rad(p: JointParams) -> float:
    """Both bundles cold (martensite, no transformation at 20 C): springs of n A E_M / l on the
    model's own transmission r_t (dL/dtheta at 0), so K = 2 n A E_M r_t^2 / l."""
    si = p.si()
    r_t = transmission_m_per_rad(load_model(p, scene=False))
    return 2 * si.n_wires * si.area * si.E_M * r_t**2 / si.length


def held_angle_deg(p: JointParams, torque_nm: float) -> float:
    """The angle a joint at rest, undriven, settles at under a held torque (the mean of its last second)."""
    j = SimJoint(p)
    j.set_load_torque(torque_nm)
    j.advance(5.0, 0.0, 0.0, True)
    angles = []
    for _ in range(100):
        j.advance(0.01, 0.0, 0.0, True)
        angles.append(math.degrees(j.theta_rad))
    return float(np.mean(angles))


@pytest.mark.parametrize("preset", ["table2", "full"])
def test_a_held_torque_moves_the_equilibrium_by_torque_over_stiffness(preset):
    p = PRESETS[preset]
    expected = math.degrees(TORQUE_NM / cold_stiffness_nm_per_rad(p))  # 1.29 deg
    assert held_angle_deg(p, TORQUE_NM) == pytest.approx(expected, rel=0.01)
    assert held_angle_deg(p, -TORQUE_NM) == pytest.approx(-expected, rel=0.01)  # and the other way


def test_both_schemes_agree_under_a_held_torque():
    slaved, full = held_angle_deg(PRESETS["table2"], TORQUE_NM), held_angle_deg(PRESETS["full"], TORQUE_NM)
    assert slaved == pytest.approx(full, rel=0.002)


def test_a_pulse_acts_between_its_edges_only():
    p = JointParams()
    plant = SimPlant(p, actuation_delay_s=0.0)
    plant.set_load(LoadPulse(TORQUE_NM, 0.5, 0.2))
    theta = []
    for k in range(150):
        plant.wait_until(k * 0.01)
        theta.append(plant.joint.theta_rad)
    theta = np.degrees(theta)
    assert np.all(theta[:51] == 0.0)  # nothing before 0.5 s: undriven, the joint does not move
    assert theta[52:71].min() > 0.0  # pushed towards +theta while it lasts
    # after 0.7 s no torque: it rings about 0 on its damping (never reaching the held 1.29 deg)
    assert abs(theta[-20:].mean()) < abs(theta[52:71].max())


def test_the_disturbance_run_on_the_twin_and_a_batch_agree():
    p = JointParams()
    one = run_experiment("disturbance", SimPlant(p), p, duration=10.0)
    batch = run_batch("disturbance", [p, p], duration=10.0)
    for r in batch:
        np.testing.assert_allclose(r.recording["theta_true_deg"], one.recording["theta_true_deg"], atol=1e-12)
    m = one.metrics
    assert holding_torque_nm(p) == pytest.approx(15.12e-3, rel=1e-3)  # 2 x 0.0755 mm^2 x 100 MPa x 1 mm
    # the paper's PI: pushed off its hold by more than a degree, then back
    assert m["disturbance_peak_error_deg"] > m["hold_error_before_deg"] + 1.0


def test_a_warm_up_moves_the_pulse_with_the_reference():
    p = JointParams()
    plain = run_experiment("disturbance", SimPlant(p), p, duration=10.0)
    warm = run_experiment("disturbance", SimPlant(p), p, duration=10.0, warmup_s=2.0)
    t_plain, t_warm = plain.recording["time_s"], warm.recording["time_s"]
    # the joint first moves off its settled hold at the pulse's start in the reference's time, in both
    for rec, t in ((plain.recording, t_plain), (warm.recording, t_warm)):
        th = rec["theta_true_deg"]
        before = th[(t > DISTURBANCE_START_S - 0.5) & (t < DISTURBANCE_START_S)]
        during = th[(t > DISTURBANCE_START_S + 0.05) & (t < DISTURBANCE_START_S + 0.5)]
        assert during.min() < before.min() - 0.5
