"""The coupling of the wire model to MuJoCo (joint.py): tendon length -> strain -> tension -> motor,
in the order of one physics step, and the joint's drive, clock and readings. Short runs on the
real model, checked against MuJoCo's own tendon lengths and the wire state."""
from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from smajoint_mj.core.params import ZERO_C_K, JointParams, ParamError
from smajoint_mj.sim.joint import SimJoint, check_timestep, full_max_stable_timestep, max_stable_timestep
from smajoint_mj.sim.slaved import max_stable_timestep as slaved_limit

FULL = JointParams().with_overrides({"sim": {"scheme": "full", "timestep_s": 2e-4, "stepping": "python"}})


def test_full_scheme_limit_is_the_pulley_mode_on_its_wire():
    si = JointParams().si()
    stiffness = 2 * math.pi * 0.31e-3**2 / 4 * 78e9 / 0.080  # n A E_A / l, Table 2
    want = 1.6 * math.sqrt(2.56e-3 / stiffness)
    assert full_max_stable_timestep(si) == pytest.approx(want, rel=1e-12)
    assert want == pytest.approx(0.211e-3, abs=0.001e-3)  # the docstring's 0.211 ms
    assert full_max_stable_timestep(si, 4.0) == pytest.approx(2 * want, rel=1e-12)  # sqrt(m)
    assert max_stable_timestep(FULL) == pytest.approx(want, rel=1e-12)
    heavy = FULL.with_overrides({"sim.pulley_mass_scale": 4.0})  # mass scaling: the full scheme's speed trick
    assert max_stable_timestep(heavy) == pytest.approx(2 * want, rel=1e-12)
    assert max_stable_timestep(JointParams()) == slaved_limit(JointParams())


def test_a_time_step_above_the_limit_names_the_scheme_and_why():
    limit = full_max_stable_timestep(FULL.si())
    check_timestep(FULL.with_overrides({"sim.timestep_s": limit}))  # at the limit: allowed
    check_timestep(FULL.with_overrides({"sim.timestep_s": limit * (1 + 1e-9)}))  # and within its 1e-9 slack
    with pytest.raises(ParamError):  # a joint checks its time step unless told not to
        SimJoint(JointParams().with_overrides({"sim.timestep_s": 5e-3}))
    with pytest.raises(ParamError) as err:
        check_timestep(FULL.with_overrides({"sim.timestep_s": 2.5e-4}))
    assert str(err.value) == (f"'sim.timestep_s' = 0.00025 s is above the stable limit {limit:.3g} s of the full "
                              "scheme for this joint (the movable pulley on a 80 mm wire); use a smaller time step")
    with pytest.raises(ParamError, match=r"of the slaved scheme for this joint \(the joint's wire mode\)"):
        check_timestep(JointParams().with_overrides({"sim.timestep_s": 5e-3}))
    SimJoint(JointParams().with_overrides({"sim.timestep_s": 5e-3}), check=False)  # unchecked on request


def test_tendons_start_at_the_prestrain_and_pull_with_the_prestress():
    j = SimJoint(FULL)
    w = j.wires
    np.testing.assert_allclose(w.strain(), [0.02, 0.02], rtol=0, atol=1e-15)  # Eq. 12 at theta = 0
    area = math.pi * 0.31e-3**2 / 4
    np.testing.assert_allclose(w.tension, 2 * area * 50e6, rtol=1e-12)  # n A sigma_0
    np.testing.assert_array_equal(j.data.ctrl[w.actuator_ids], w.tension)
    np.testing.assert_allclose(w.length0, [0.08, 0.08])


def test_strain_follows_mujocos_tendon_length():
    j = SimJoint(FULL)
    w, m, d = j.wires, j.model, j.data
    slide = m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "pulley_1_slide")]
    d.qpos[slide] += 1e-4  # the left movable pulley (it carries the left SMA bundle) moved 0.1 mm
    mujoco.mj_forward(m, d)
    lengths = d.ten_length[w.tendon_ids]
    np.testing.assert_allclose(w.strain(), 0.02 + (lengths - w.tendon_length0) / 0.08, rtol=0, atol=1e-15)
    assert abs(w.strain()[0] - 0.02) > 1e-4 and w.strain()[1] == pytest.approx(0.02, abs=1e-12)


def test_one_step_uses_the_lengths_of_its_own_start_and_drives_the_motors():
    j = SimJoint(FULL)
    w, d = j.wires, j.data
    slide = j.model.jnt_qposadr[mujoco.mj_name2id(j.model, mujoco.mjtObj.mjOBJ_JOINT, "pulley_1_slide")]
    d.qpos[slide] += 1e-4  # a moved pulley: the left strain is not the pre-strain in this step
    mujoco.mj_forward(j.model, d)
    start = w.strain().copy()
    assert abs(start[0] - 0.02) > 1e-4
    j.set_drive(1.0, 0.0, True)
    j.step()
    # the state advanced from this step's tendon lengths (ten_length is still those after mj_step2)
    np.testing.assert_allclose(w.state.strain, start, rtol=0, atol=1e-15)
    np.testing.assert_allclose(w.strain(), start, rtol=0, atol=1e-15)
    area = math.pi * 0.31e-3**2 / 4
    np.testing.assert_allclose(w.tension, 2 * area * np.maximum(w.state.stress, 0.0), rtol=1e-12)
    np.testing.assert_array_equal(d.ctrl[w.actuator_ids], w.tension)
    assert d.time == pytest.approx(2e-4) and w.state.temp[0] > w.state.temp[1]  # the left side heated


def test_drive_is_clipped_and_the_fan_switches_both_sides():
    j = SimJoint(FULL)
    assert j.fan is True  # a joint starts with the fan on (Section 4: every run has it on)
    j.set_drive(1.7, -0.4, False)
    np.testing.assert_array_equal(j.wires.duty, [1.0, 0.0])
    np.testing.assert_array_equal(j.wires.fan, [0.0, 0.0])
    assert j.fan is False
    j.set_drive(0.25, 0.5, True)
    np.testing.assert_array_equal(j.wires.duty, [0.25, 0.5])
    np.testing.assert_array_equal(j.wires.fan, [1.0, 1.0])
    j.set_drive(-1.0, 3.0, True)
    np.testing.assert_array_equal(j.wires.duty, [0.0, 1.0])
    j.advance(0.0, 0.0, 0.0, fan=False)
    np.testing.assert_array_equal(j.wires.fan, [0.0, 0.0])
    j.advance(0.0, 0.0, 0.0)  # the fan is on unless asked otherwise
    np.testing.assert_array_equal(j.wires.fan, [1.0, 1.0])


def test_advance_rounds_to_whole_steps_and_advance_to_reaches_the_time():
    j = SimJoint(JointParams().with_overrides({"sim.stepping": "python"}))
    assert j.dt == 5e-4 and not j.compiled
    j.advance(0.0102, 0.0, 0.0)  # 20.4 steps -> 20
    assert j.time_s == pytest.approx(0.010, abs=1e-12)
    j.advance_to(0.0124)  # 4.8 more -> 5
    assert j.time_s == pytest.approx(0.0125, abs=1e-12)
    assert SimJoint(JointParams()).compiled


def test_readings_and_telemetry_in_the_units_of_the_files():
    j = SimJoint(FULL)
    j.data.qpos[j.hinge_qpos], j.data.qvel[j.hinge_dof] = 0.1, -0.3
    assert j.theta_rad == 0.1 and j.omega_rad_s == -0.3
    s = j.state
    s.temp[:] = [ZERO_C_K + 90.0, ZERO_C_K + 40.0]
    s.xi[:] = [0.25, 1.0]
    s.stress[:] = [-3e6, 120e6]  # a slack left wire carries nothing
    s.strain[:] = [0.018, 0.021]
    j.wires.tension[:] = [10.0, 0.0]
    tel = j.telemetry()
    assert tel == pytest.approx({
        "temp_left_c": 90.0, "temp_right_c": 40.0, "xi_left": 0.25, "xi_right": 1.0,
        "stress_left_mpa": 0.0, "stress_right_mpa": 120.0, "strain_left": 0.018, "strain_right": 0.021,
        "tension_left_n": 10.0, "tension_right_n": 0.0}, abs=1e-9)
    s.stress[:] = [80e6, -1e6]  # and the other way round
    tel = j.telemetry()
    assert (tel["stress_left_mpa"], tel["stress_right_mpa"]) == pytest.approx((80.0, 0.0), abs=1e-9)


def test_run_is_that_many_steps_compiled_or_not():
    """run(n) on the full scheme: n Python steps, or one compiled call giving the same numbers."""
    stepped, ran, compiled = SimJoint(FULL), SimJoint(FULL), SimJoint(FULL.with_overrides({"sim.stepping": "compiled"}))
    assert compiled.compiled and not ran.compiled
    for j in (stepped, ran, compiled):
        j.set_drive(1.0, 0.2, True)
        j.data.qvel[j.hinge_dof] = 0.5  # moving, so that the steps differ
    for _ in range(6):
        stepped.step()
    ran.run(6)
    compiled.run(6)
    for j in (ran, compiled):
        assert j.time_s == pytest.approx(6 * 2e-4)
        np.testing.assert_array_equal(j.data.qpos, stepped.data.qpos)
        np.testing.assert_array_equal(j.state.array, stepped.state.array)
    before = ran.data.qpos.copy()
    ran.run(0)
    ran.run(-2)
    np.testing.assert_array_equal(ran.data.qpos, before)


def test_a_model_without_the_named_tendons_or_motors_is_refused():
    j = SimJoint(FULL)
    from smajoint_mj.sim.joint import SmaTendons

    si = FULL.si()
    with pytest.raises(ValueError, match=r"^model lacks one of the tendons \['nope', 'sma_right'\] or actuators"):
        SmaTendons(j.model, j.data, ["nope", "sma_right"], ["sma_left", "sma_right"], [si, si])
    with pytest.raises(ValueError, match="model lacks one of the tendons"):
        SmaTendons(j.model, j.data, ["sma_left", "sma_right"], ["sma_left", "nope"], [si, si])


def test_a_given_model_is_used_and_the_hinge_is_read_by_name():
    from smajoint_mj.sim.model import load_model

    p = JointParams().with_overrides({"sim.stepping": "python"})
    m = load_model(p)
    j = SimJoint(p, model=m)
    assert j.model is m
    hinge = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "pulley_hinge")
    assert (j.hinge_qpos, j.hinge_dof) == (m.jnt_qposadr[hinge], m.jnt_dofadr[hinge])
    j.wires.theta[0] = 0.05
    j.run(20)
    assert j.theta_rad == j.wires.theta[0] and j.omega_rad_s == j.wires.omega[0] != 0.0


def test_forward_makes_the_slaved_scenes_tendons_match_the_pose():
    j = SimJoint(JointParams().with_overrides({"sim.stepping": "python"}))
    j.wires.theta[0] = 0.05
    j.run(20)  # the slaved scheme keeps only qpos, qvel and time current
    check = mujoco.MjData(j.model)
    check.qpos[:] = j.data.qpos
    mujoco.mj_forward(j.model, check)
    assert not np.allclose(j.data.ten_length, check.ten_length, rtol=0, atol=1e-12)
    j.forward()
    np.testing.assert_allclose(j.data.ten_length, check.ten_length, rtol=0, atol=1e-15)
