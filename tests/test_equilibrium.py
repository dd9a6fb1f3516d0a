"""Static equilibrium of the MuJoCo joint against a hand computation from E_A, E_M, eps_L, sigma_0.

Heat the left bundle slowly through its whole transformation and hold it hot; the right
bundle stays cold martensite. Quasi-statically the two tensions stay equal (same n, A and
lever arm k; gravity on the two movable pulleys cancels in the torque), so with Eq. 4:

    E(xi) (d eps_1 - eps_L d xi) = d sigma = E_M d eps_2 = -E_M d eps_1
    => eps_1 change = -eps_L * int_0^1 E(xi) / (E(xi) + E_M) dxi
                    = -eps_L * [1 - E_M / (E_A - E_M) * ln((E_A + E_M) / (2 E_M))]

    theta = -(eps_1 change) l / k,    sigma_final = sigma_0 + E_M * (eps_1 change magnitude)

with k the model's transmission (m/rad). The pre-stress drops out of the angle and shifts
both final stresses.
"""
from __future__ import annotations

import math

import pytest

from smajoint_mj.core.params import JointParams
from smajoint_mj.sim.joint import SimJoint
from smajoint_mj.sim.model import transmission_m_per_rad


def hand_computation(p: JointParams, k: float):
    EA, EM = p.wire.young_austenite_gpa * 1e9, p.wire.young_martensite_gpa * 1e9
    eps_L, length = p.wire.max_recoverable_strain, p.wire.length_mm * 1e-3
    integral = 1.0 - EM / (EA - EM) * math.log((EA + EM) / (2 * EM))
    d_eps = eps_L * integral
    return d_eps * length / k, p.wire.prestress_mpa * 1e6 + EM * d_eps


@pytest.mark.parametrize("prestress_mpa", [20.0, 100.0])
def test_settled_angle_and_stress_match_hand_computation(prestress_mpa):
    p = JointParams().with_overrides({"wire": {"prestress_mpa": prestress_mpa}})
    joint = SimJoint(p)
    k = transmission_m_per_rad(joint.model)
    theta_hand, sigma_hand = hand_computation(p, k)
    joint.advance(6.0, 0.6, 0.0, True)  # ~10 K/s through the window: quasi-static
    joint.advance(1.0, 0.6, 0.0, True)  # hold hot and let the ~70 Hz mode ring out
    s = joint.state
    assert s.xi[0] == 0.0 and s.xi[1] == 1.0  # left fully austenite, right martensite
    assert math.degrees(joint.theta_rad) == pytest.approx(math.degrees(theta_hand), abs=0.3)
    assert s.sigma[0] == pytest.approx(sigma_hand, rel=0.01)
    assert s.sigma[1] == pytest.approx(sigma_hand, rel=0.01)
    assert abs(joint.omega_rad_s) < 0.05
