"""Many joint variants advanced together: one MuJoCo model, one compiled call per control tick.

Each variant is a copy of the joint built from its own parameter set (its own radii,
wire length, wire material) and attached into one world with ``mujoco.MjSpec``
(prefix ``j<i>_``). The joints do not touch (contacts are off), so each moves exactly as
it would alone, but MuJoCo's fixed per-step cost, the per-step Python cost and the
per-tick controller cost are paid once for all of them: the SMA kernel runs over all 2N
bundles, the PI controller and the sensor model over arrays of N.

All variants share one time step and control period (they step together). On the slaved
scheme (the default, :mod:`smajoint_mj.sim.slaved`) the variants need no combined MuJoCo model:
each brings its own tendon-geometry table and the compiled kernel steps all of them.
"""
from __future__ import annotations

import math

import mujoco
import numpy as np

from smajoint_mj.core.params import ZERO_C_K, JointParams, ParamError
from smajoint_mj.core.sma import S_STRAIN, S_STRESS, S_TEMP, S_XI, WireConstants, WireState
from smajoint_mj.sim.joint import SmaTendons, check_timestep
from smajoint_mj.sim.model import SIDES, load_spec


def _joint_coordinates(m: mujoco.MjModel, i: int) -> tuple[np.ndarray, np.ndarray]:
    """qpos and dof addresses of variant ``i``'s joints (prefix ``j<i>_``; hinge and slides)."""
    ids = [j for j in range(m.njnt) if m.joint(j).name.startswith(f"j{i}_")]
    return (np.array([m.jnt_qposadr[j] for j in ids], dtype=int), np.array([m.jnt_dofadr[j] for j in ids], dtype=int))


SPACING_M = 0.1  # variants sit 10 cm apart on a grid (only for looking at the model)


def build_batch_model(variants: list[JointParams]) -> mujoco.MjModel:
    world = mujoco.MjSpec()
    first = load_spec(variants[0], scene=False)
    world.option.timestep = first.option.timestep
    world.option.integrator = first.option.integrator
    world.option.gravity = first.option.gravity
    world.option.disableflags = first.option.disableflags
    world.compiler.autolimits = True
    cols = max(1, math.ceil(math.sqrt(len(variants))))
    for i, p in enumerate(variants):
        frame = world.worldbody.add_frame(pos=[SPACING_M * (i % cols), SPACING_M * (i // cols), 0.0])
        world.attach(load_spec(p, scene=False), prefix=f"j{i}_", frame=frame)
    return world.compile()


class BatchJoint:
    """N joints: ``set_drive`` with arrays of duties, ``run(n_steps)``, ``theta_rad`` as an array.

    A :class:`~smajoint_mj.sim.drive.WireDrive` whose readings are arrays of N."""

    def __init__(self, variants: list[JointParams]) -> None:
        if not variants:
            raise ParamError("a batch needs at least one variant")
        sim, period = variants[0].sim, variants[0].control.period_s
        for p in variants[1:]:
            if p.sim != sim or p.control.period_s != period or \
                    p.control.actuation_delay_s != variants[0].control.actuation_delay_s:
                raise ParamError("all variants of a batch must share [sim] and [control]")
        for p in variants:
            check_timestep(p)
        self.variants = variants
        self.n = len(variants)
        self.compiled = sim.stepping == "compiled"
        self.dt = sim.timestep_s
        self.scheme = sim.scheme
        if sim.scheme == "slaved":
            from smajoint_mj.sim.slaved import SlavedJoints

            self.model = self.data = None
            self.wires = SlavedJoints(variants, self.dt)
            return
        self.model = build_batch_model(variants)
        self.data = mujoco.MjData(self.model)
        m = self.model
        names = [f"j{i}_sma_{side}" for i in range(self.n) for side in SIDES]
        sis = [p.si() for p in variants for _ in SIDES]
        self.wires = SmaTendons(m, self.data, names, names, sis)
        self.pose_qpos = np.array([[  # (3, N): hinge, pulley 1 slide, pulley 2 slide of every joint
            m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"j{i}_{name}")] for i in range(self.n)]
            for name in ("pulley_hinge", "pulley_1_slide", "pulley_2_slide")])
        self.hinge_qpos = self.pose_qpos[0]
        self.hinge_dof = np.array([m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"j{i}_pulley_hinge")]
                                   for i in range(self.n)])
        self.dt = m.opt.timestep

    def set_drive(self, duty_left, duty_right, fan) -> None:
        """Duties (an array of N, or one value for all) clipped to [0, 1]; the fan likewise (on: true)."""
        duty = self.wires.duty
        for side, d in ((0, duty_left), (1, duty_right)):
            if isinstance(d, np.ndarray):  # two ufuncs: np.clip costs several times as much on small arrays
                np.minimum(np.maximum(d, 0.0), 1.0, out=duty[side::2])
            else:  # one duty for all
                duty[side::2] = min(max(d, 0.0), 1.0)
        if isinstance(fan, np.ndarray) and fan.ndim:
            self.wires.fan.reshape(self.n, 2)[:] = np.asarray(fan, float)[:, None]
        else:  # one fan command for all (the common case: no per-call array work)
            self.wires.fan[:] = float(fan)

    def run(self, n_steps: int) -> None:
        self.wires.run(n_steps, self.compiled)

    def set_load_torque(self, torque_nm) -> None:
        """An external torque on every hinge (N m, positive towards +theta; one value or an array of N),
        as :meth:`~smajoint_mj.sim.joint.SimJoint.set_load_torque`."""
        if self.data is None:
            self.wires.set_load_torque(torque_nm)
        else:
            self.data.qfrc_applied[self.hinge_dof] = torque_nm

    def reset_joint(self, i: int, si) -> None:
        """Joint ``i`` back to its initial pose at rest, its wires fresh with the constants of ``si``
        (the same geometry: what needs another model cannot change inside a batch). Call
        :meth:`forward` after the last reset of a tick."""
        w = self.wires
        cols = slice(2 * i, 2 * i + 2)
        c = WireConstants.from_si([si, si])
        w.constants.array[:, cols] = c.array
        w.strain0[cols] = si.initial_strain
        w.state.array[:, cols] = WireState.initial(c, si.prestress, si.initial_strain).array
        w.duty[cols] = 0.0
        w.tension[cols] = c.n_wires * c.area * np.maximum(w.state.array[S_STRESS, cols], 0.0)
        if self.data is None:  # slaved scheme: the joint's own coordinate
            w.theta[i] = w.omega[i] = 0.0
            w._qpos[w.qadr[:, i]] = w._qvel[w.qadr[:, i]] = 0.0
            return
        m, d = self.model, self.data
        if not hasattr(self, "_coords"):
            self._coords = [_joint_coordinates(m, i) for i in range(self.n)]
        qpos, dofs = self._coords[i]
        d.qpos[qpos] = m.qpos0[qpos]
        d.qvel[dofs] = 0.0
        d.qacc_warmstart[dofs] = 0.0
        d.ctrl[w.actuator_ids[cols]] = w.tension[cols]

    def forward(self) -> None:
        """Recompute positions after :meth:`reset_joint` (full scheme; the slaved one needs nothing)."""
        if self.data is not None:
            mujoco.mj_forward(self.model, self.data)

    @property
    def theta_rad(self) -> np.ndarray:
        if self.data is None:
            return self.wires.theta.copy()
        return self.data.qpos[self.hinge_qpos].copy()

    @property
    def time_s(self) -> float:
        if self.data is None:
            return self.wires.time_s
        return float(self.data.time)

    def pose(self) -> np.ndarray:
        """(3, N): every joint's hinge angle (rad) and both movable pulleys' slides (m)."""
        if self.data is None:
            return self.wires.pose()
        return self.data.qpos[self.pose_qpos]

    def telemetry(self) -> dict[str, np.ndarray]:
        """Both bundles' state of every joint (arrays of N), under :meth:`SimJoint.telemetry`'s keys."""
        s = self.wires.state.array
        temp, stress = s[S_TEMP] - ZERO_C_K, np.maximum(s[S_STRESS], 0.0) * 1e-6  # the wire carries max(s, 0)
        xi, strain, tension = s[S_XI].copy(), s[S_STRAIN].copy(), self.wires.tension.copy()
        return {  # joint j's left and right bundles are 2j and 2j + 1
            "temp_left_c": temp[0::2], "temp_right_c": temp[1::2], "xi_left": xi[0::2], "xi_right": xi[1::2],
            "stress_left_mpa": stress[0::2], "stress_right_mpa": stress[1::2],
            "strain_left": strain[0::2], "strain_right": strain[1::2],
            "tension_left_n": tension[0::2], "tension_right_n": tension[1::2],
        }
