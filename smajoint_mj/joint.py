"""The simulated joint: the MuJoCo model with the SMA wire model on its two SMA tendons.

Per physics step (never inside integrator substeps, never from a global callback):

1. ``mj_step1``: positions, velocities and tendon lengths of *this* step;
2. the SMA state advances once, from the fresh SMA tendon lengths;
3. the bundles' tensions go into the two tendon motors (``ctrl``);
4. ``mj_step2``: forces and integration.

The force computed in 2 is thus applied in the same step whose lengths it was
computed from (using the previous step's lengths blows up at dt >= 1 ms).
"""
from __future__ import annotations

import mujoco
import numpy as np

from .model import SIDES, load_model
from .params import JointParams, ZERO_C_K
from .sma import WireConstants, WireState, wire_step


class SimJoint:
    """One joint: ``advance(duration, duty_left, duty_right, fan)`` steps the physics with duties held."""

    def __init__(self, params: JointParams | None = None, model: mujoco.MjModel | None = None) -> None:
        self.params = params or JointParams()
        si = self.params.si()
        self.model = model if model is not None else load_model(self.params)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.dt = m.opt.timestep
        self.hinge_qpos = m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "pulley_hinge")]
        self.hinge_dof = m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "pulley_hinge")]
        self.sma_tendons = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, f"sma_{s}") for s in SIDES])
        self.sma_actuators = np.array(
            [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, f"sma_{s}") for s in SIDES]
        )
        self.wire = WireConstants.from_si([si, si])
        self.length0 = si.length  # SMA wire length at theta = 0 (Table 1)
        self.strain0 = si.initial_strain
        mujoco.mj_forward(m, self.data)
        self.tendon_length0 = self.data.ten_length[self.sma_tendons].copy()
        self.state = WireState.initial(self.wire, si.prestress, self.strain0)
        self.duty = np.zeros(2)
        self.fan = True
        self._fan = np.ones(2)  # per bundle, 1.0 = fan on
        self.data.ctrl[self.sma_actuators] = self.wire.n_wires * self.wire.area * self.state.sigma
        self.tension = self.data.ctrl[self.sma_actuators].copy()

    # --- stepping -------------------------------------------------------------------
    def strain(self) -> np.ndarray:
        """SMA strain from the current tendon lengths: eps_0 + (L - L_0) / l (Eq. 10, 12)."""
        return self.strain0 + (self.data.ten_length[self.sma_tendons] - self.tendon_length0) / self.length0

    def step(self) -> None:
        m, d = self.model, self.data
        mujoco.mj_step1(m, d)
        wire_step(self.state, self.wire, self.dt, self.strain(), self.duty, self._fan, out=self.tension)
        d.ctrl[self.sma_actuators] = self.tension
        mujoco.mj_step2(m, d)

    def set_drive(self, duty_left: float, duty_right: float, fan: bool) -> None:
        self.duty = np.clip(np.array([duty_left, duty_right], dtype=float), 0.0, 1.0)
        self.fan = bool(fan)
        self._fan[:] = float(self.fan)

    def advance(self, duration_s: float, duty_left: float, duty_right: float, fan: bool = True) -> None:
        """Step the physics for ``duration_s`` (rounded to whole steps) with the duties held."""
        self.set_drive(duty_left, duty_right, fan)
        for _ in range(max(0, round(duration_s / self.dt))):
            self.step()

    def advance_to(self, t: float) -> None:
        """Step with the current drive until the clock reaches ``t`` (to within half a step)."""
        n = round((t - self.data.time) / self.dt)
        for _ in range(max(0, n)):
            self.step()

    # --- readings --------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        return float(self.data.time)

    @property
    def theta_rad(self) -> float:
        return float(self.data.qpos[self.hinge_qpos])

    @property
    def omega_rad_s(self) -> float:
        return float(self.data.qvel[self.hinge_dof])

    def telemetry(self) -> dict[str, float]:
        """Both bundles' state, in the units of the output files."""
        s = self.state
        out = {}
        for i, side in enumerate(SIDES):
            out[f"temp_{side}_c"] = float(s.temp[i] - ZERO_C_K)
            out[f"xi_{side}"] = float(s.xi[i])
            out[f"stress_{side}_mpa"] = float(max(s.stress[i], 0.0) * 1e-6)
            out[f"strain_{side}"] = float(s.strain[i])
            out[f"tension_{side}_n"] = float(self.tension[i])
        return out
