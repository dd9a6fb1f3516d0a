"""The slaved scheme step by step: its geometry tables against a direct solve on MuJoCo's
tendons, one hinge step against Lagrange's equation written out, the end stop, the pose written
back to MuJoCo, and joints batched in one call. Short runs on the Python path (``compiled=False``),
so the same tests check the plain-Python kernel that the mutation run (numba off) exercises."""
from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from smajoint_mj.core.params import JointParams
from smajoint_mj.sim import slaved
from smajoint_mj.sim.joint import SimJoint
from smajoint_mj.sim.model import load_model
from smajoint_mj.sim.slaved import (
    B_ARM,
    B_DAMPING,
    B_L0,
    B_LENGTH,
    B_MASS,
    B_STRAIN0,
    B_WEIGHT,
    J_INERTIA,
    J_INV_H,
    J_LIMIT,
    J_LOAD,
    J_THETA0,
    T_DL,
    T_DZ,
    T_L,
    T_Z,
    SlavedJoints,
    _hermite,
)

P = JointParams()


def _solve(m, d, side, theta):
    """The movable pulley's slide that keeps its force wire at its theta = 0 length, and the SMA
    tendon's length there: bisection on the model (independent of the table's Newton solve)."""
    pulley, wire, name = {0: (1, 1, "left"), 1: (2, 3, "right")}[side]
    jq = lambda n: m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)]
    fw = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, f"force_wire_{wire}")
    sma = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, f"sma_{name}")
    d.qpos[:] = 0.0
    mujoco.mj_fwdPosition(m, d)
    target = d.ten_length[fw]
    lo, hi = -0.01, 0.01
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        d.qpos[:] = 0.0
        d.qpos[jq("pulley_hinge")], d.qpos[jq(f"pulley_{pulley}_slide")] = theta, mid
        mujoco.mj_fwdPosition(m, d)
        # on both sides the force wire is longer than at rest below the root: keep the bracket on it
        lo, hi = (mid, hi) if d.ten_length[fw] > target else (lo, mid)
    z = 0.5 * (lo + hi)
    d.qpos[jq(f"pulley_{pulley}_slide")] = z
    mujoco.mj_fwdPosition(m, d)
    return z, float(d.ten_length[sma])


def test_tables_equal_a_direct_solve_and_its_derivatives_on_both_sides():
    tab, theta0, h = slaved._geometry_table.__wrapped__(slaved._geometry_key(P))  # computed afresh
    assert h == 0.01 and theta0 == pytest.approx(-math.radians(100) - 0.1, abs=h)
    m = load_model(P, scene=False)
    d = mujoco.MjData(m)
    dh = 1e-5
    for side in (0, 1):
        for theta in (-1.2, 0.0, 0.43, 1.5):
            z, length = _solve(m, d, side, theta)
            (zp, lp), (zm, lm) = _solve(m, d, side, theta + dh), _solve(m, d, side, theta - dh)
            val = [_hermite(tab, side, row, theta0, 1.0 / h, theta) for row in (T_L, T_Z)]
            assert val[0][0] == pytest.approx(length, abs=1e-10)
            assert val[1][0] == pytest.approx(z, abs=1e-12)
            assert val[0][1] == pytest.approx((lp - lm) / (2 * dh), rel=1e-5, abs=1e-9)  # moment arm
            assert val[1][1] == pytest.approx((zp - zm) / (2 * dh), rel=1e-5, abs=1e-9)  # dz/dtheta
    assert slaved._geometry_key(P) == (13.2, 11.2, 4.2, 100.0, 80.0)  # what the cached table depends on


def test_the_constants_of_each_bundle_and_joint():
    p = P.with_overrides({"sim.pulley_mass_scale": 3.0})
    sj = SlavedJoints([p], 5e-4)
    si = p.si()
    tab, theta0, h = slaved._geometry_table(slaved._geometry_key(p))
    centre = (tab.shape[2] - 1) // 2
    for b in (0, 1):
        col = sj.bundles[:, b]
        assert col[B_L0] == tab[b, T_L, centre] and col[B_LENGTH] == si.length and col[B_STRAIN0] == 0.02
        assert col[B_MASS] == pytest.approx(3 * 2.56e-3) and col[B_WEIGHT] == pytest.approx(2.56e-3 * 9.81)
        assert col[B_DAMPING] == 2.0
    assert tuple(sj.joints[J_INERTIA:J_LOAD, 0]) == pytest.approx((1.52e-6, theta0, 1 / h, math.radians(100)))
    assert sj.joints[J_LOAD, 0] == 0.0  # no external torque unless one is set
    np.testing.assert_allclose(sj.tension, 2 * si.area * 50e6, rtol=1e-12)  # n A sigma_0
    np.testing.assert_array_equal(sj.fan, [1.0, 1.0])
    sj.strain0[1] = 0.015  # eps_0 is writable through the view
    assert sj.bundles[B_STRAIN0, 1] == 0.015
    assert sj.time_s == 0.0 and sj.n == 1


def test_one_step_is_lagranges_equation_written_out():
    """M w' + (1/2) M' w^2 = -sum T dL/dtheta - sum b (dL/dtheta)^2 w - sum m g dz/dtheta, semi-implicit
    Euler with the damping implicit, from a moved and moving joint with the left side heated."""
    p = P.with_overrides({"sim.pulley_mass_scale": 2.0})  # the reflected mass is not the weight
    dt = 5e-4
    sj = SlavedJoints([p], dt)
    th0, w0 = 0.02, -0.8  # 1.1 deg: both bundles taut
    sj.theta[0], sj.omega[0] = th0, w0
    sj.duty[0] = 1.0
    args = (sj.joints[J_THETA0, 0], sj.joints[J_INV_H, 0], th0)
    L = [_hermite(sj.tables, b, T_L, *args) for b in (0, 1)]
    Z = [_hermite(sj.tables, b, T_Z, *args) for b in (0, 1)]
    sj.run(1, compiled=False)
    si = p.si()
    strain = [0.02 + (L[b][0] - sj.bundles[B_L0, b]) / 0.08 for b in (0, 1)]
    np.testing.assert_allclose(sj.state.strain, strain, rtol=0, atol=1e-15)  # from the step's start
    np.testing.assert_allclose(sj.bundles[B_ARM], [L[0][1], L[1][1]], rtol=0, atol=0)
    T = sj.tension
    m_ref, weight = 2.0 * si.pulley_mass, si.pulley_mass * si.gravity
    inertia = si.inertia + sum(m_ref * Z[b][1] ** 2 for b in (0, 1))
    coriolis = sum(m_ref * Z[b][1] * Z[b][2] for b in (0, 1))
    torque = -sum(T[b] * L[b][1] + weight * Z[b][1] for b in (0, 1))
    damping = sum(si.damping * L[b][1] ** 2 for b in (0, 1))
    w1 = (inertia * w0 + dt * (torque - coriolis * w0 * w0)) / (inertia + dt * damping)
    assert sj.omega[0] == pytest.approx(w1, rel=1e-12)
    assert sj.theta[0] == pytest.approx(th0 + dt * w1, rel=1e-12)
    assert sj.time_s == dt
    assert T[0] > 0 and T[1] > 0 and sj.state.temp[0] > sj.state.temp[1]  # both pull; the left one heated


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_the_end_stops_are_inelastic(sign):
    p = P.with_overrides({"joint.theta_limit_deg": 20.0})
    limit = math.radians(20.0)
    sj = SlavedJoints([p], 5e-4)
    assert sj.joints[J_LIMIT, 0] == pytest.approx(limit)
    sj.theta[0], sj.omega[0] = sign * (limit - 1e-4), sign * 50.0  # 25 mrad per step: past the stop
    sj.run(1, compiled=False)
    assert sj.theta[0] == sign * limit and sj.omega[0] == 0.0
    sj.omega[0] = -sign * 1.0  # moving off the stop: free again
    sj.run(1, compiled=False)
    assert abs(sj.theta[0]) < limit and sj.omega[0] * sign < 0


def test_the_pose_time_and_pulleys_are_written_back_to_mujoco():
    j = SimJoint(P.with_overrides({"sim.stepping": "python"}))
    j.set_drive(1.0, 0.0, True)
    j.wires.theta[0] = 0.05  # released from 2.9 deg: it swings back
    j.run(40)
    sj, d, m = j.wires, j.data, j.model
    assert d.time == pytest.approx(40 * 5e-4) and sj.time_s == d.time
    jq = lambda n: m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)]
    assert d.qpos[jq("pulley_hinge")] == sj.theta[0] == j.theta_rad and d.qvel[jq("pulley_hinge")] == sj.omega[0]
    z = sj.pulley_slides()[0]
    for k, name in enumerate(("pulley_1_slide", "pulley_2_slide")):
        _, dz, _ = _hermite(sj.tables, k, T_Z, sj.joints[J_THETA0, 0], sj.joints[J_INV_H, 0], sj.theta[0])
        assert d.qpos[jq(name)] == z[k] and d.qvel[jq(name)] == pytest.approx(dz * sj.omega[0], rel=1e-12)
    assert z[0] * z[1] < 0 and sj.theta[0] != 0.05 and sj.omega[0] != 0  # one pulley drops, the other rises
    before = sj.time_s
    sj.run(0)
    sj.run(-3)
    assert sj.time_s == before


def test_joints_batched_in_one_call_move_as_they_do_alone():
    variants = [P, P.with_overrides({"wire.length_mm": 100.0, "joint.r2_mm": 10.2}),
                P.with_overrides({"joint.r1_mm": 14.0})]
    duties = [[1.0, 0.0], [0.3, 0.8], [0.0, 0.5]]
    starts = [0.04, -0.03, 0.01]  # released from different angles
    both = SlavedJoints(variants, 5e-4)
    alone = [SlavedJoints([v], 5e-4) for v in variants]
    both.duty[:] = np.concatenate(duties)  # joint j's left and right are bundles 2j and 2j + 1
    both.theta[:] = starts
    for s, d, th in zip(alone, duties, starts):
        s.duty[:], s.theta[0] = d, th
    both.run(60, compiled=False)
    for s in alone:
        s.run(60, compiled=False)
    np.testing.assert_array_equal(both.theta, [s.theta[0] for s in alone])
    np.testing.assert_array_equal(both.omega, [s.omega[0] for s in alone])
    np.testing.assert_array_equal(both.pulley_slides(), np.vstack([s.pulley_slides() for s in alone]))
    assert len(set(both.omega)) == 3  # all three moved, each its own way
    one, ref = SlavedJoints([P], 5e-4), SlavedJoints([P], 5e-4)
    one.theta[0] = ref.theta[0] = 0.04
    one.step()  # step() is one plain-Python step
    ref.run(1, compiled=False)
    assert one.theta[0] == ref.theta[0] and one.time_s == ref.time_s == 5e-4


def test_the_wire_mode_and_the_stable_step_of_table_2():
    si = P.si()
    tab, _, _ = slaved._geometry_table(slaved._geometry_key(P))
    centre = (tab.shape[2] - 1) // 2
    stiffness = 2 * si.area * 78e9 / 0.08  # n A E_A / l
    inertia = 1.52e-6 + 2.56e-3 * float(np.sum(tab[:, T_DZ, centre] ** 2))  # Eq. 15 reflected
    omega = math.sqrt(stiffness * float(np.sum(tab[:, T_DL, centre] ** 2)) / inertia)
    assert slaved.mode_omega(P) == pytest.approx(omega, rel=1e-12)
    assert omega / (2 * math.pi) == pytest.approx(70, rel=0.05)  # the docstring's ~70 Hz
    assert slaved.max_stable_timestep(P) == pytest.approx(1.6 / omega, rel=1e-12)
    assert slaved.max_stable_timestep(P) == pytest.approx(3.6e-3, abs=0.05e-3)  # docs/simulation.md's 3.6 ms
    heavy = P.with_overrides({"sim.pulley_mass_scale": 100.0})
    assert slaved.mode_omega(heavy) < omega  # a heavier reflected pulley lowers the mode


def test_a_model_whose_qpos_and_qvel_addresses_differ_is_refused():
    xml = """<mujoco><worldbody>
      <body><joint type="ball"/><geom size="0.01"/></body>
      <body><joint name="pulley_hinge" type="hinge"/><geom size="0.01"/></body>
      <body><joint name="pulley_1_slide" type="slide"/><geom size="0.01"/></body>
      <body><joint name="pulley_2_slide" type="slide"/><geom size="0.01"/></body>
    </worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    with pytest.raises(ValueError) as err:
        SlavedJoints([P], 5e-4, m, mujoco.MjData(m))
    assert str(err.value) == "the slaved scheme expects qpos and qvel addresses to agree (hinge and slides)"
