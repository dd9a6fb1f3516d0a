"""Load the MJCF joint with a parameter set applied.

``models/smajoint.xml`` holds Table 1-2's geometry. Every value that depends on a
parameter (groove and bearing radii, where the strands hang, the wire length, J_1,
m_1, damping, time step) is recomputed here from the parameter set, so a design
variant (other radii, a longer wire) is the same model with other numbers, and the
file and the parameter set cannot drift apart (tests/test_model.py checks that the
defaults reproduce the file exactly).
"""
from __future__ import annotations

import math

import mujoco
import numpy as np

from smajoint_mj.core.mechanism import models_dir
from smajoint_mj.core.params import JointParams

MODELS_DIR = models_dir()
SCENE_XML = MODELS_DIR / "scene.xml"
JOINT_XML = MODELS_DIR / "smajoint.xml"

# Layout constants of the model (not paper parameters): where things sit in the frame.
HINGE_Z = 0.165  # pulley axis height above the base, m
PULLEY_DROP = 0.055  # movable pulley centre below the pulley axis at theta = 0, m
SIDE_CLEARANCE = 0.003  # side sites this far outside their cylinder, m
KNOT_CLEARANCE = 1e-5  # knot and bearing sites this far outside their cylinder, m
FORCE_WIRE_2_LENGTH = 0.010  # force wires 2 and 4 (not given in the paper), m
PCB_THICKNESS = 0.0016  # Table 1
SIDES = ("left", "right")
GROOVE_Y = {"left": (-0.013, -0.011), "right": (0.013, 0.011)}  # (large, small) groove planes
# The large-groove strand leaves on +x for the left (flexion) side, on -x for the right.
STRAND_SIGN = {"left": 1.0, "right": -1.0}


def apply_params(spec: mujoco.MjSpec, params: JointParams) -> mujoco.MjSpec:
    """Write every parameter-dependent value of the spec from ``params`` (in place)."""
    si = params.si()
    r1, r2, r3, length = si.r1, si.r2, si.r3, si.length
    diag = 1.0 / math.sqrt(2.0)
    for side, num in zip(SIDES, (1, 2)):
        sgn = STRAND_SIGN[side]
        y_large, y_small = GROOVE_Y[side]
        spec.geom(f"groove_large_{side}").size[0] = r1
        spec.geom(f"groove_small_{side}").size[0] = r2
        spec.site(f"knot_large_{side}").pos = [0.0, y_large, r1 + KNOT_CLEARANCE]
        spec.site(f"knot_small_{side}").pos = [0.0, y_small, r2 + KNOT_CLEARANCE]
        a, b = (r1 + SIDE_CLEARANCE) * diag, (r2 + SIDE_CLEARANCE) * diag
        spec.site(f"side_large_{side}").pos = [sgn * a, y_large, HINGE_Z + a]
        spec.site(f"side_small_{side}").pos = [-sgn * b, y_small, HINGE_Z + b]

        x_pulley = sgn * (r1 - r2) / 2  # midway between the two strands
        body = spec.body(f"movable_pulley_{num}")
        body.pos = [x_pulley, (y_large + y_small) / 2, HINGE_Z - PULLEY_DROP]
        scale = params.sim.pulley_mass_scale
        body.mass = si.pulley_mass * scale
        body.gravcomp = 1.0 - 1.0 / scale  # the weight stays m_1 g whatever the scaling
        spec.geom(f"bearing_{num}").size[0] = r3
        spec.geom(f"housing_{num}").pos = [0.0, 0.0, -(r3 + 0.0008)]
        spec.site(f"bearing_in_{num}").pos = [sgn * (r3 + KNOT_CLEARANCE), 0.0, 0.0]
        spec.site(f"bearing_out_{num}").pos = [-sgn * (r3 + KNOT_CLEARANCE), 0.0, 0.0]
        spec.site(f"side_bearing_{num}").pos = [0.0, 0.0, -(r3 + SIDE_CLEARANCE)]
        fw_top = -(r3 + 0.002)
        fw_bottom = fw_top - FORCE_WIRE_2_LENGTH
        fw = 2 if num == 1 else 4
        spec.site(f"force_wire_{fw}_top").pos = [0.0, 0.0, fw_top]
        spec.site(f"force_wire_{fw}_bottom").pos = [0.0, 0.0, fw_bottom]
        spec.geom(f"pcb_{2 * num - 1}").pos = [0.0, 0.0, fw_bottom - PCB_THICKNESS / 2]
        sma_top = fw_bottom - PCB_THICKNESS
        spec.site(f"sma_top_{side}").pos = [0.0, 0.0, sma_top]
        spec.body(f"pcb_{2 * num}").pos = [x_pulley, (y_large + y_small) / 2,
                                           HINGE_Z - PULLEY_DROP + sma_top - length]
        spec.tendon(f"sma_{side}").damping[0] = si.damping

    pulley = spec.body("fixed_pulley")
    inertia = np.array(pulley.inertia, dtype=float)
    inertia[1] = si.inertia  # the hinge axis is y: J_1 (Table 2)
    # the off-axis moments do not act on a hinge; they only have to keep the body physical (A + B >= C)
    inertia[[0, 2]] = np.maximum(inertia[[0, 2]], si.inertia / 2)
    pulley.inertia = inertia
    spec.joint("pulley_hinge").range = [-si.theta_limit, si.theta_limit]
    spec.option.timestep = params.sim.timestep_s
    spec.option.integrator = {
        "Euler": mujoco.mjtIntegrator.mjINT_EULER,
        "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
        "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
    }[params.sim.integrator]
    spec.option.gravity = [0.0, 0.0, -si.gravity]
    return spec


def load_spec(params: JointParams | None = None, scene: bool = True) -> mujoco.MjSpec:
    spec = mujoco.MjSpec.from_file(str(SCENE_XML if scene else JOINT_XML))
    return apply_params(spec, params or JointParams())


def load_model(params: JointParams | None = None, scene: bool = True) -> mujoco.MjModel:
    """The compiled joint (with its scene) for a parameter set."""
    return load_spec(params, scene).compile()


def _tendon_lengths(model: mujoco.MjModel, data: mujoco.MjData, qpos) -> np.ndarray:
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    mujoco.mj_tendon(model, data)
    return data.ten_length.copy()


def transmission_m_per_rad(model: mujoco.MjModel, theta: float = 0.0, h: float = 1e-4) -> float:
    """How far movable pulley 1 drops per radian with force wire 1 at constant length, m/rad.

    From the model's own tendon paths: dz/dtheta = -(dL/dtheta) / (dL/dz) by central
    differences. Eq. 11's ideal value is (r1 - r2) / 2.
    """
    data = mujoco.MjData(model)
    wire = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TENDON, "force_wire_1")
    q = np.zeros(model.nq)
    hinge = model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "pulley_hinge")]
    slide = model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "pulley_1_slide")]

    def length(dtheta: float, dz: float) -> float:
        q[:] = 0.0
        q[hinge], q[slide] = theta + dtheta, dz
        return _tendon_lengths(model, data, q)[wire]

    dl_dtheta = (length(h, 0.0) - length(-h, 0.0)) / (2 * h)
    hz = h * 1e-2
    dl_dz = (length(0.0, hz) - length(0.0, -hz)) / (2 * hz)
    return abs(dl_dtheta / dl_dz)  # the pulley drops as theta grows (left side)
