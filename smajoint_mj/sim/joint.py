"""The simulated joint: the MuJoCo model with the SMA wire model on its two SMA tendons.

Two stepping schemes (``sim.scheme``): ``"slaved"`` (the default, :mod:`smajoint_mj.sim.slaved`)
steps the hinge alone with the movable pulleys slaved to it through MuJoCo's force-wire
geometry; ``"full"`` steps the 3-DOF MuJoCo model, kept as the reference. The full scheme,
per physics step (never inside integrator substeps, never from a global callback):

1. ``mj_step1``: positions, velocities and tendon lengths of *this* step;
2. the SMA state advances once, from the fresh SMA tendon lengths;
3. the bundles' tensions go into the two tendon motors (``ctrl``);
4. ``mj_step2``: forces and integration.

The force computed in 2 is thus applied in the same step whose lengths it was
computed from (using the previous step's lengths blows up at dt >= 1 ms).
"""
from __future__ import annotations

import math

import mujoco
import numpy as np

from smajoint_mj.core import kernels
from smajoint_mj.core.params import ZERO_C_K, JointParams, ParamError, SiParams
from smajoint_mj.core.sma import WireConstants, WireState, wire_step
from smajoint_mj.sim.model import SIDES, load_model

STABILITY_MARGIN = 1.6  # omega dt below which the explicit wire force stayed stable (measured, < 2)


def max_stable_timestep(params: JointParams) -> float:
    """The largest stable time step of ``params``' stepping scheme, s."""
    if params.sim.scheme == "slaved":
        from smajoint_mj.sim.slaved import max_stable_timestep as slaved_limit

        return slaved_limit(params)
    return full_max_stable_timestep(params.si(), params.sim.pulley_mass_scale)


def full_max_stable_timestep(si: SiParams, pulley_mass_scale: float = 1.0) -> float:
    """The largest time step at which the full scheme's movable pulley stays stable on its wire, s.

    The 2.56 g movable pulley hangs on a bundle of stiffness K = n A E_A / l (taut,
    austenite): a mode of omega = sqrt(K / m_1), ~7.6 krad/s for Table 2. The wire force
    is applied from the step's start position (explicit), so the step must keep
    omega dt below ~2; 1.6 is where every tested variant stayed stable (l = 30-120 mm,
    r1 - r2 = 1-5 mm). Table 2 gives 0.211 ms; a 50 mm wire needs 0.167 ms.
    """
    stiffness = si.n_wires * si.area * si.E_A / si.length
    return STABILITY_MARGIN * math.sqrt(si.pulley_mass * pulley_mass_scale / stiffness)


def check_timestep(params: JointParams) -> None:
    limit = max_stable_timestep(params)
    if params.sim.timestep_s > limit * (1 + 1e-9):
        what = ("the joint's wire mode" if params.sim.scheme == "slaved"
                else f"the movable pulley on a {params.wire.length_mm:g} mm wire")
        raise ParamError(
            f"'sim.timestep_s' = {params.sim.timestep_s:g} s is above the stable limit {limit:.3g} s of the "
            f"{params.sim.scheme} scheme for this joint ({what}); use a smaller time step")


class SmaTendons:
    """SMA bundles on named tendons of any model: strain from tendon length, tension into motors.

    Call :meth:`update` between ``mj_step1`` and ``mj_step2``, once per physics step.
    Each tendon's length at construction is the wire length ``l`` at strain ``eps_0``.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, tendons, actuators, sis) -> None:
        self.model, self.data = model, data
        self.tendon_ids = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TENDON, t) for t in tendons])
        self.actuator_ids = np.array(
            [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a) for a in actuators])
        if (self.tendon_ids < 0).any() or (self.actuator_ids < 0).any():
            raise ValueError(f"model lacks one of the tendons {tendons} or actuators {actuators}")
        self.constants = WireConstants.from_si(sis)
        self.length0 = np.array([s.length for s in sis])
        self.strain0 = np.array([s.initial_strain for s in sis])
        mujoco.mj_forward(model, data)
        self.tendon_length0 = data.ten_length[self.tendon_ids].copy()
        self.state = WireState.initial(self.constants, np.array([s.prestress for s in sis]), self.strain0)
        self.duty = np.zeros(len(sis))
        self.fan = np.ones(len(sis))  # 1.0 = fan on
        self.tension = self.constants.n_wires * self.constants.area * self.state.sigma
        self.strain_buffer = np.empty(len(sis))
        data.ctrl[self.actuator_ids] = self.tension

    def strain(self) -> np.ndarray:
        """SMA strain from the current tendon lengths: eps_0 + (L - L_0) / l (Eq. 10, 12)."""
        return self.strain0 + (self.data.ten_length[self.tendon_ids] - self.tendon_length0) / self.length0

    def update(self) -> None:
        wire_step(self.state, self.constants, self.model.opt.timestep, self.strain(), self.duty, self.fan,
                  out=self.tension)
        self.data.ctrl[self.actuator_ids] = self.tension

    def step(self) -> None:
        """One physics step: ``mj_step1``, the SMA update from the fresh lengths, ``mj_step2``."""
        mujoco.mj_step1(self.model, self.data)
        self.update()
        mujoco.mj_step2(self.model, self.data)

    def run(self, n_steps: int, compiled: bool = True) -> None:
        """``n_steps`` steps with the drive held: in one compiled call, or one Python call per step."""
        if compiled and kernels.use_compiled(n_steps * len(self.tendon_ids)):
            from smajoint_mj.sim import fast  # numba + ctypes on libmujoco: only the full scheme needs it
        else:
            fast = None
        if fast is not None and fast.AVAILABLE:
            fast.run_steps(self, n_steps)
        else:
            for _ in range(max(0, n_steps)):
                self.step()


class SimJoint:
    """One joint: ``advance(duration, duty_left, duty_right, fan)`` steps the physics with duties held.

    A :class:`~smajoint_mj.sim.drive.WireDrive` of ``n = 1``: its readings are floats."""

    n = 1

    def __init__(self, params: JointParams | None = None, model: mujoco.MjModel | None = None,
                 check: bool = True) -> None:
        self.params = params or JointParams()
        if check:
            check_timestep(self.params)
        si = self.params.si()
        self.model = model if model is not None else load_model(self.params)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.dt = m.opt.timestep
        hinge = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "pulley_hinge")
        self.hinge_qpos, self.hinge_dof = m.jnt_qposadr[hinge], m.jnt_dofadr[hinge]
        self.scheme = self.params.sim.scheme
        if self.scheme == "slaved":
            from smajoint_mj.sim.slaved import SlavedJoints

            self.wires = SlavedJoints([self.params], self.dt, m, self.data)
            self.compiled = self.params.sim.stepping == "compiled"
        else:
            from smajoint_mj.sim import fast

            self.wires = SmaTendons(m, self.data, [f"sma_{s}" for s in SIDES], [f"sma_{s}" for s in SIDES],
                                    [si, si])
            self.compiled = self.params.sim.stepping == "compiled" and fast.AVAILABLE
        self.fan = True

    @property
    def state(self) -> WireState:
        return self.wires.state

    @property
    def tension(self) -> np.ndarray:
        return self.wires.tension

    def step(self) -> None:
        self.wires.step()

    def set_drive(self, duty_left: float, duty_right: float, fan: bool) -> None:
        duty = self.wires.duty
        duty[0] = min(max(duty_left, 0.0), 1.0)
        duty[1] = min(max(duty_right, 0.0), 1.0)
        fan = bool(fan)
        if fan != self.fan:  # once per tick: skip the array write when nothing changed
            self.wires.fan[:] = 1.0 if fan else 0.0
        self.fan = fan

    def run(self, n_steps: int) -> None:
        """``n_steps`` physics steps with the drive held: compiled, or one Python call per step."""
        self.wires.run(n_steps, self.compiled)

    def set_load_torque(self, torque_nm: float) -> None:
        """An external torque on the hinge, N m, positive towards +theta (a load disturbance), held
        until set again: the full scheme's ``qfrc_applied`` on the hinge dof, the slaved scheme's
        generalised force in its equation of motion (:mod:`smajoint_mj.sim.slaved`)."""
        if self.scheme == "slaved":
            self.wires.set_load_torque(torque_nm)
        else:
            self.data.qfrc_applied[self.hinge_dof] = torque_nm

    def advance(self, duration_s: float, duty_left: float, duty_right: float, fan: bool = True) -> None:
        """Step the physics for ``duration_s`` (rounded to whole steps) with the duties held."""
        self.set_drive(duty_left, duty_right, fan)
        self.run(round(duration_s / self.dt))

    def advance_to(self, t: float) -> None:
        """Step with the current drive until the clock reaches ``t`` (to within half a step)."""
        self.run(round((t - self.data.time) / self.dt))

    def forward(self) -> None:
        """Make every derived quantity of ``data`` (body poses, tendon paths, cameras) match the state,
        for a viewer or a renderer. The slaved scheme keeps only qpos/qvel/time current while it
        steps; the full scheme's data is already consistent after each step."""
        if self.scheme == "slaved":
            mujoco.mj_forward(self.model, self.data)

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

    def pose(self) -> list[float]:
        """[hinge angle rad, movable pulley 1 m, movable pulley 2 m]: the model's first coordinates."""
        return self.data.qpos[:3].tolist()

    def telemetry(self) -> dict[str, float]:
        """Both bundles' state, in the units of the output files."""
        temp, xi, stress, strain = self.state.array[:4].tolist()
        tension = self.tension.tolist()
        return {
            "temp_left_c": temp[0] - ZERO_C_K, "temp_right_c": temp[1] - ZERO_C_K,
            "xi_left": xi[0], "xi_right": xi[1],
            "stress_left_mpa": max(stress[0], 0.0) * 1e-6, "stress_right_mpa": max(stress[1], 0.0) * 1e-6,
            "strain_left": strain[0], "strain_right": strain[1],
            "tension_left_n": tension[0], "tension_right_n": tension[1],
        }
