"""The MJCF model: names, consistency with the parameter set, and its transmission (Eq. 11-12)."""
from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from smajoint_mj.core.params import JointParams
from smajoint_mj.sim.model import SCENE_XML, load_model, transmission_m_per_rad


def _strand_cosines(model, data, tendon: str):
    """cos of the angle from vertical of the two straight strands of a force wire, from its wrap path."""
    tid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TENDON, tendon)
    adr, num = data.ten_wrapadr[tid], data.ten_wrapnum[tid]
    pts = data.wrap_xpos.reshape(-1, 3)[adr:adr + num].copy()
    # path: knot, groove tangent pair, bearing site, bearing tangent pair, bearing site, groove tangents, knot
    # The strands are the segments groove-tangent -> bearing site and bearing site -> groove-tangent.
    seg1 = pts[3] - pts[2]
    seg2 = pts[7] - pts[6]
    return abs(seg1[2]) / np.linalg.norm(seg1), abs(seg2[2]) / np.linalg.norm(seg2)


def _solve_pulley(model, data, theta, wire, slide, length0):
    """Slide position that keeps force wire ``wire`` at ``length0`` for hinge angle theta (bisection)."""
    lo, hi = -0.01, 0.01
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        data.qpos[:] = 0
        data.qpos[0], data.qpos[slide] = theta, mid
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mj_tendon(model, data)
        # raising the pulley (z up) shortens the loop
        if data.ten_length[wire] > length0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def test_every_element_is_named():
    m = mujoco.MjModel.from_xml_path(str(SCENE_XML))
    for objtype, count in [(mujoco.mjtObj.mjOBJ_BODY, m.nbody), (mujoco.mjtObj.mjOBJ_JOINT, m.njnt),
                           (mujoco.mjtObj.mjOBJ_GEOM, m.ngeom), (mujoco.mjtObj.mjOBJ_SITE, m.nsite),
                           (mujoco.mjtObj.mjOBJ_TENDON, m.ntendon), (mujoco.mjtObj.mjOBJ_ACTUATOR, m.nu),
                           (mujoco.mjtObj.mjOBJ_EQUALITY, m.neq)]:
        for i in range(1 if objtype == mujoco.mjtObj.mjOBJ_BODY else 0, count):  # body 0 is the world
            assert mujoco.mj_id2name(m, objtype, i), f"unnamed {objtype.name} #{i}"


def test_file_equals_parameter_set_defaults():
    """The XML's numbers are Table 1-2's: applying the default parameters changes nothing."""
    a = mujoco.MjModel.from_xml_path(str(SCENE_XML))
    b = load_model(JointParams())
    for field in ("site_pos", "geom_size", "geom_pos", "body_pos", "body_mass", "body_inertia",
                  "tendon_damping", "jnt_range"):
        np.testing.assert_allclose(getattr(a, field), getattr(b, field), atol=1e-6, err_msg=field)
    assert b.opt.timestep == JointParams().sim.timestep_s


def test_table_values_in_model(params):
    m = load_model(params)
    geom = lambda n: m.geom_size[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n)][0]
    assert geom("groove_large_left") == pytest.approx(0.0132)  # Table 1
    assert geom("groove_small_right") == pytest.approx(0.0112)
    assert geom("bearing_1") == pytest.approx(0.0042)
    body = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n)
    assert m.body_mass[body("movable_pulley_1")] == pytest.approx(2.56e-3)  # Table 2
    assert m.body_inertia[body("fixed_pulley")][1] == pytest.approx(1.52e-6)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    sma = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, "sma_left")
    assert d.ten_length[sma] == pytest.approx(0.080, abs=1e-9)  # l = 80 mm at theta = 0


def test_loop_length_changes_by_radius_difference(params):
    """Rotating the pulley pays out r1 theta and takes in r2 theta: the loop changes by (r1 - r2) theta."""
    m = load_model(params)
    d = mujoco.MjData(m)
    for name in ("force_wire_1", "force_wire_3"):
        tid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, name)
        lengths = []
        for theta in np.linspace(-1.2, 1.2, 13):
            d.qpos[:] = 0
            d.qpos[0] = theta
            mujoco.mj_forward(m, d)
            lengths.append(d.ten_length[tid])
        slope = np.polyfit(np.linspace(-1.2, 1.2, 13), lengths, 1)[0]
        sign = -1 if name == "force_wire_1" else 1
        assert sign * slope == pytest.approx(0.0132 - 0.0112, rel=2e-3)


@pytest.mark.parametrize("theta", [-0.8, -0.3, 0.3, 0.8])
def test_transmission_against_eq11_and_strand_angles(params, theta):
    """dx/dtheta of the model = (r1 - r2) / (cos a1 + cos a2), Eq. 11 generalised to converging strands.

    Eq. 11 assumes vertical strands: dx/dtheta = (r1 - r2)/2 = 1.000 mm/rad. In the model the
    strands run from the 13.2/11.2 mm grooves to the 4.2 mm bearing, about 8.5 deg off vertical,
    so the pulley moves ~1.1 % more per radian. Checked three independent ways: the strand
    angles from the wrap path, a bisection solve of the constraint, and the SMA tendon length.
    """
    m = load_model(params)
    d = mujoco.MjData(m)
    wire = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, "force_wire_1")
    sma = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, "sma_left")
    mujoco.mj_forward(m, d)
    L0, sma0 = d.ten_length[wire], d.ten_length[sma]
    slide = m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "pulley_1_slide")]
    z = _solve_pulley(m, d, theta, wire, slide, L0)
    c1, c2 = _strand_cosines(m, d, "force_wire_1")
    ideal = (0.0132 - 0.0112) / 2  # Eq. 11
    # local ratio at theta from the strand angles, and the mean ratio from the solve
    local = (0.0132 - 0.0112) / (c1 + c2)
    mean = -z / theta
    assert mean == pytest.approx(local, rel=2e-3)
    assert mean == pytest.approx(transmission_m_per_rad(m), rel=2e-3)
    assert 1.005 < mean / ideal < 1.015  # the documented deviation from Eq. 11: +1.1 %
    # Eq. 12: the SMA bundle shortens by exactly the pulley's travel
    assert (sma0 - d.ten_length[sma]) == pytest.approx(-z, rel=1e-6)


def test_transmission_follows_parameters():
    """A design variant (other radii) gets its own geometry, with the same +1 % deviation or less."""
    for dr in (1.0, 3.0, 5.0):
        p = JointParams().with_overrides({"joint": {"r2_mm": 13.2 - dr}})
        k = transmission_m_per_rad(load_model(p, scene=False))
        assert k / (dr * 1e-3 / 2) == pytest.approx(1.0, abs=0.02)


def test_design_sweep_matches_eq12(params):
    from smajoint_mj.experiments.paper import design_sweep

    run = design_sweep(params, lengths_mm=(50, 80, 120), dr_mm=(1.0, 2.0, 5.0))
    c = run.recording.columns
    for length, dr, eq12 in zip(c["length_mm"], c["dr_mm"], c["angle_eq12_deg"]):
        assert eq12 == pytest.approx(math.degrees(2 * length * 0.02 / dr))  # Eq. 12
    assert run.metrics["angle_l80_dr2_eq12_deg"] == pytest.approx(91.67, abs=0.01)
    assert run.metrics["angle_l80_dr2_deg"] == pytest.approx(91.67 / 1.0109, rel=2e-3)
