"""Any mechanism on one simulation path: SMA bundles on named tendons of an MJCF model.

A mechanism (:mod:`smajoint_mj.core.mechanism`: a folder with an MJCF file and ``mechanism.toml``)
is loaded here: its tendons and joints are looked up in the model, each SMA tendon gets a motor
(the MJCF's own if it has one, gear -1 on that tendon; else one is added), and the time step is
checked against the mechanism's own stable limit. It steps exactly as the joint's full scheme
(:class:`~smajoint_mj.sim.joint.SmaTendons`, one compiled call over all bundles,
:mod:`smajoint_mj.sim.fast`): per physics step ``mj_step1``, every bundle's SMA state advances once
from its tendon's fresh length, its tension goes into its motor, ``mj_step2``.

:class:`MechanismSim` is a :class:`~smajoint_mj.sim.drive.WireDrive` when the mechanism has two
channels (the joint's two sides), so the one plant tick (:class:`~smajoint_mj.sim.plant.JointPlant`)
drives it as it drives the joint; any number of channels is driven through
:meth:`MechanismSim.set_channels` (:class:`~smajoint_mj.sim.mechanism_plant.MechanismPlant`).
The slaved scheme (:mod:`smajoint_mj.sim.slaved`) stays the paper joint's accelerator: it needs
the joint's own transmission (a hinge with the movable pulleys slaved to it), which a general
mechanism does not have.
"""
from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np

from smajoint_mj.core.mechanism import DESCRIPTION, Mechanism, read_mechanism, shipped_mechanisms
from smajoint_mj.core.params import ZERO_C_K, ParamError
from smajoint_mj.sim.joint import STABILITY_MARGIN, SmaTendons


def find_mechanism(name_or_dir: str | Path) -> Path:
    """The folder of a shipped mechanism's name, or a folder given by path; a one-line
    :class:`~smajoint_mj.core.params.ParamError` if neither."""
    shipped = shipped_mechanisms()
    if str(name_or_dir) in shipped:
        return shipped[str(name_or_dir)]
    folder = Path(name_or_dir)
    if (folder / DESCRIPTION).is_file():
        return folder
    if folder.is_dir():
        raise ParamError(f"{folder}: no {DESCRIPTION} in this folder, so it is not a mechanism")
    raise ParamError(f"{name_or_dir}: not a shipped mechanism ({', '.join(shipped)}) nor a folder with {DESCRIPTION}")


def load_mechanism(name_or_dir: str | Path) -> Mechanism:
    return read_mechanism(find_mechanism(name_or_dir))


def _motor_on(spec: mujoco.MjSpec, tendon: str):
    for act in spec.actuators:
        if act.trntype == mujoco.mjtTrn.mjTRN_TENDON and act.target == tendon:
            return act
    return None


def load_spec(mech: Mechanism) -> mujoco.MjSpec:
    """The mechanism's MJCF as a spec, checked against its description, with a pulling motor on
    every SMA tendon and the description's time step."""
    where = str(mech.folder / DESCRIPTION)
    try:
        spec = mujoco.MjSpec.from_file(str(mech.mjcf))
    except ValueError as err:
        raise ParamError(f"{mech.mjcf}: not a loadable MJCF file ({str(err).splitlines()[0]})") from None
    tendons = {t.name for t in spec.tendons}
    joints = {j.name: j for j in spec.joints}
    for b in mech.bundles:
        if b.tendon not in tendons:
            raise ParamError(f"{where}: 'bundle.{b.name}.tendon' = {b.tendon!r} is not a tendon of "
                             f"{mech.mjcf.name} (tendons: {', '.join(sorted(t for t in tendons if t))})")
        motor = _motor_on(spec, b.tendon)
        if motor is None:  # the tension pulls: gear -1 on the tendon's length
            motor = spec.add_actuator(name=f"sma_{b.name}", trntype=mujoco.mjtTrn.mjTRN_TENDON, target=b.tendon)
            motor.gear[0] = -1.0
        elif motor.gear[0] != -1.0 or motor.gainprm[0] != 1.0 or motor.biasprm[0] != 0.0:
            raise ParamError(f"{mech.mjcf.name}: the actuator {motor.name!r} on SMA tendon {b.tendon!r} must be a "
                             "motor with gear -1 (ctrl = the bundle's tension); remove it and one is added")
    for j in mech.joints:
        if j.mjcf_joint not in joints:
            raise ParamError(f"{where}: 'joint.{j.name}.mjcf_joint' = {j.mjcf_joint!r} is not a joint of "
                             f"{mech.mjcf.name} (joints: {', '.join(sorted(n for n in joints if n))})")
        kind = joints[j.mjcf_joint].type
        if kind not in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE):
            raise ParamError(f"{where}: 'joint.{j.name}.mjcf_joint' = {j.mjcf_joint!r} is a {kind.name}; "
                             "a measured joint is a hinge or a slide")
        is_slide = kind == mujoco.mjtJoint.mjJNT_SLIDE
        if is_slide != j.slide:
            kind_name, want = ("slide", "encoder_range_mm") if is_slide else ("hinge", "encoder_range_deg")
            raise ParamError(f"{where}: 'joint.{j.name}' is a {kind_name} in the MJCF: give its sensor's range "
                             f"as '{want}'")
        want = "reference_span_mm" if is_slide else "reference_span_deg"
        if j.span_key != want:
            raise ParamError(f"{where}: 'joint.{j.name}.{j.span_key}': the joint is a "
                             f"{'slide' if is_slide else 'hinge'} in the MJCF; give '{want}'")
    if mech.timestep_s is not None:
        spec.option.timestep = mech.timestep_s
    return spec


def load_model(mech: Mechanism) -> mujoco.MjModel:
    spec = load_spec(mech)
    try:
        return spec.compile()
    except ValueError as err:
        raise ParamError(f"{mech.mjcf}: MuJoCo cannot compile it ({str(err).splitlines()[0]})") from None


def motor_names(model: mujoco.MjModel, mech: Mechanism, prefix: str = "") -> list[str]:
    """Each bundle's motor (the actuator on its tendon), in bundle order, without ``prefix`` (a
    variant's in a batch's world)."""
    out = []
    for b in mech.bundles:
        tid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TENDON, prefix + b.tendon)
        ids = [a for a in range(model.nu) if model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_TENDON
               and model.actuator_trnid[a, 0] == tid]
        out.append(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, ids[0])[len(prefix):])
    return out


def tendon_jacobian(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """d(tendon length)/d(qvel), (ntendon, nv), dense (MuJoCo keeps it sparse)."""
    nv = model.nv
    if data.ten_J.size == model.ntendon * nv and getattr(model, "ten_J_rownnz", None) is None:
        return data.ten_J.reshape(model.ntendon, nv).copy()
    out = np.zeros((model.ntendon, nv))
    for t in range(model.ntendon):
        adr, nnz = model.ten_J_rowadr[t], model.ten_J_rownnz[t]
        out[t, model.ten_J_colind[adr:adr + nnz]] = data.ten_J[adr:adr + nnz]
    return out


def wire_stiffness(mech: Mechanism) -> np.ndarray:
    """Each bundle's axial stiffness taut in austenite, n A E_A / l, N/m (the stiffest it gets)."""
    return np.array([s.n_wires * s.area * max(s.E_A, s.E_M) / s.length for s in (b.si() for b in mech.bundles)])


def max_stable_timestep(model: mujoco.MjModel, mech: Mechanism) -> float:
    """The largest stable time step of the mechanism, s: ``1.6 / omega_max``.

    The wire force is explicit (computed from the step's start lengths), so each mode it stiffens
    must keep ``omega dt`` below ~2 (1.6: the joint's margin, :data:`~smajoint_mj.sim.joint.STABILITY_MARGIN`).
    ``omega_max^2`` is the largest eigenvalue of ``M^-1 K`` at the model's initial pose: ``M`` the
    joint-space mass matrix (the inertia every tendon sees, joints' armature included), ``K`` the
    stiffness the tendons put on the joints, ``sum_b k_b J_b^T J_b`` over the bundles (``k_b = n A E_A / l``,
    ``J_b`` the tendon's Jacobian) plus the model's own joint and tendon springs (explicit in MuJoCo too).
    Equality constraints are left out: they only add inertia to what a tendon moves, so the limit
    is on the safe side. On the paper joint this is the full scheme's limit (the SMA tendon sees the
    movable pulley's m_1 alone): 0.211 ms for Table 2.
    """
    return _stable_timestep(model, [b.tendon for b in mech.bundles], wire_stiffness(mech))


def _stable_timestep(model: mujoco.MjModel, tendons: list[str], k: np.ndarray) -> float:
    """``1.6 / omega_max`` for SMA bundles of stiffness ``k`` on the named ``tendons`` of ``model``."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    jac = tendon_jacobian(model, data)
    stiffness = np.zeros((model.nv, model.nv))
    for tendon, kb in zip(tendons, k):
        row = jac[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TENDON, tendon)]
        stiffness += kb * np.outer(row, row)
    for t in range(model.ntendon):
        if model.tendon_stiffness[t] > 0:
            stiffness += model.tendon_stiffness[t] * np.outer(jac[t], jac[t])
    for j in range(model.njnt):
        if model.jnt_type[j] in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE):
            dof = model.jnt_dofadr[j]
            stiffness[dof, dof] += model.jnt_stiffness[j]
    mass = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, mass)
    omega2 = float(np.max(np.linalg.eigvals(np.linalg.solve(mass, stiffness)).real))
    return math.inf if omega2 <= 0 else STABILITY_MARGIN / math.sqrt(omega2)


def check_timestep(model: mujoco.MjModel, mech: Mechanism, limit: float | None = None) -> None:
    """A :class:`~smajoint_mj.core.params.ParamError` if the model's time step is above the limit
    (``limit``: already computed, e.g. over a batch's variants)."""
    limit = max_stable_timestep(model, mech) if limit is None else limit
    dt = model.opt.timestep
    if dt > limit * (1 + 1e-9):
        raise ParamError(f"{mech.folder / DESCRIPTION}: the time step {dt:g} s is above the stable limit {limit:.3g} s "
                         f"of {mech.name} (its stiffest SMA bundle on the inertia it moves); set a smaller "
                         "'mechanism.timestep_s'")


VARIANT_PREFIX = "v{}_"  # variant i's names in a batch's world
SPACING_M = 0.2  # variants sit 20 cm apart on a grid (only for looking at the model)


def check_variants(variants: list[Mechanism]) -> None:
    """Variants step together in one world: they must share the MJCF, the time step, the control loop,
    and their channels, bundles' tendons and joints."""
    first = variants[0]
    for v in variants[1:]:
        same = (v.mjcf == first.mjcf and v.timestep_s == first.timestep_s and v.control == first.control
                and v.channels == first.channels and [b.tendon for b in v.bundles] == [b.tendon for b in first.bundles]
                and [j.mjcf_joint for j in v.joints] == [j.mjcf_joint for j in first.joints])
        if not same:
            raise ParamError(f"variants of {first.name} step together: they must share its MJCF, time step, "
                             "control loop, channels, tendons and joints (vary the bundles, channels, fans, sensors)")


def build_variants_model(variants: list[Mechanism]) -> mujoco.MjModel:
    """One world with every variant's MJCF attached (prefix ``v<i>_``); the variants do not touch.
    They share the MJCF, its motors and time step (:func:`check_variants`): it is read and checked
    once, and each variant attaches a copy of it (reading the file per variant cost a sweep's chunk
    of 16 paper joints ~0.1 s)."""
    first = load_spec(variants[0])
    world = mujoco.MjSpec()
    for attr in ("timestep", "integrator", "gravity", "disableflags", "enableflags", "cone", "jacobian"):
        setattr(world.option, attr, getattr(first.option, attr))
    world.compiler.autolimits = True
    cols = max(1, math.ceil(math.sqrt(len(variants))))
    for i in range(len(variants)):
        frame = world.worldbody.add_frame(pos=[SPACING_M * (i % cols), SPACING_M * (i // cols), 0.0])
        world.attach(first.copy(), prefix=VARIANT_PREFIX.format(i), frame=frame)
    try:
        return world.compile()
    except ValueError as err:
        raise ParamError(f"{variants[0].mjcf}: MuJoCo cannot compile its variants ({str(err).splitlines()[0]})") from None


class MechanismSim:
    """A mechanism's physics: ``set_channels(duties, fan)`` holds one duty per channel, ``run(n)``
    steps. Readings are the measured joints' positions (rad for a hinge, m for a slide).

    With two channels it is also a :class:`~smajoint_mj.sim.drive.WireDrive` of ``n = 1``:
    ``set_drive(duty_left, duty_right, fan)`` drives channels 0 and 1, ``theta_rad`` is the first
    measured joint, and :meth:`telemetry` names each bundle's state after the bundle
    (``temp_<bundle>_c`` ...; the paper joint's bundles are ``left`` and ``right``).

    Given a list of mechanisms (variants of one: the same MJCF, other bundles, channels, fans or
    sensors; a sweep's or a fit's), it steps them all in one world (:func:`build_variants_model`),
    one compiled call over every variant's bundles: channels, bundles and measured joints are then
    variant by variant (variant ``i``'s channel ``c`` is ``i * n_channels + c``), and
    :meth:`telemetry` gives arrays of one value per variant."""

    n = 1
    scheme = "full"

    def __init__(self, mechanism: Mechanism | list[Mechanism], stepping: str = "compiled", check: bool = True,
                 model: mujoco.MjModel | None = None) -> None:
        from smajoint_mj.sim import fast

        variants = list(mechanism) if isinstance(mechanism, list | tuple) else [mechanism]
        self.variants = variants
        self.n_variants = nv = len(variants)
        self.mechanism = mech = variants[0]
        if nv > 1:
            check_variants(variants)
        prefixes = [VARIANT_PREFIX.format(i) if nv > 1 else "" for i in range(nv)]
        self.model = model if model is not None else (load_model(mech) if nv == 1 else build_variants_model(variants))
        tendons = [p + b.tendon for p, v in zip(prefixes, variants) for b in v.bundles]
        if check:
            k = np.concatenate([wire_stiffness(v) for v in variants])
            check_timestep(self.model, mech, _stable_timestep(self.model, tendons, k))
        self.data = mujoco.MjData(self.model)
        self.dt = self.model.opt.timestep
        motors = [p + m for p, v in zip(prefixes, variants) for m in motor_names(self.model, v, p)]
        self.wires = SmaTendons(self.model, self.data, tendons, motors, [b.si() for v in variants for b in v.bundles])
        self.compiled = stepping == "compiled" and fast.AVAILABLE
        ids = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, p + j.mjcf_joint)
               for p, v in zip(prefixes, variants) for j in v.joints]
        self.joint_qpos = np.array([self.model.jnt_qposadr[i] for i in ids])
        self.joint_dof = np.array([self.model.jnt_dofadr[i] for i in ids])
        self.fan_of_bundle = np.array([i * len(v.fans) + (v.fans.index(b.fan) if b.fan in v.fans else 0)
                                       for i, v in enumerate(variants) for b in v.bundles])
        self.fan = True
        # quantity by quantity, bundle by bundle: the joint's own column order for its left and right
        self._telemetry_names = [[pattern.format(b.name) for b in mech.bundles] for pattern in
                                 ("temp_{}_c", "xi_{}", "stress_{}_mpa", "strain_{}", "tension_{}_n")]

    # --- the drive --------------------------------------------------------------------------
    def set_channels(self, duties, fan=True) -> None:
        """One duty per channel (clipped to [0, 1]); ``fan``: every fan alike (a bool), or one per fan."""
        duties = np.asarray(duties, float).ravel()
        duty = self.wires.duty[:duties.size]
        np.minimum(np.maximum(duties, 0.0, out=duty), 1.0, out=duty)  # ufuncs: np.clip costs a tick ~10 us
        if isinstance(fan, bool | int | float):
            if bool(fan) != self.fan:
                self.wires.fan[:] = 1.0 if fan else 0.0
            self.fan = bool(fan)
        else:
            self.wires.fan[:] = np.asarray(fan, float)[self.fan_of_bundle] > 0.5
            self.fan = bool(np.all(self.wires.fan > 0.5))

    def set_drive(self, duty_left: float, duty_right: float, fan: bool) -> None:
        """The two-channel drive of the :class:`~smajoint_mj.sim.drive.WireDrive` surface."""
        if len(self.mechanism.channels) != 2:
            raise ValueError(f"{self.mechanism.name} has {len(self.mechanism.channels)} channels, not a left and "
                             "a right: drive it with set_channels")
        duty = self.wires.duty
        duty[0] = min(max(duty_left, 0.0), 1.0)
        duty[1] = min(max(duty_right, 0.0), 1.0)
        fan = bool(fan)
        if fan != self.fan:
            self.wires.fan[:] = 1.0 if fan else 0.0
        self.fan = fan

    def step(self) -> None:
        self.wires.step()

    def run(self, n_steps: int) -> None:
        self.wires.run(n_steps, self.compiled)

    def advance(self, duration_s: float, duties, fan: bool = True) -> None:
        """Step for ``duration_s`` (whole steps) with one duty per channel held."""
        self.set_channels(duties, fan)
        self.run(round(duration_s / self.dt))

    def forward(self) -> None:
        """Nothing to do: the full path's data is consistent after every step."""

    # --- readings -------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        return float(self.data.time)

    def positions(self) -> np.ndarray:
        """The measured joints' positions, rad (hinge) or m (slide), in the description's order."""
        return self.data.qpos[self.joint_qpos].copy()

    def velocities(self) -> np.ndarray:
        return self.data.qvel[self.joint_dof].copy()

    @property
    def theta_rad(self) -> float:
        return float(self.data.qpos[self.joint_qpos[0]])

    @property
    def omega_rad_s(self) -> float:
        return float(self.data.qvel[self.joint_dof[0]])

    def pose(self) -> list[float]:
        """The model's first three coordinates (the paper joint's hinge and movable pulleys)."""
        return self.data.qpos[:3].tolist()

    @property
    def state(self):
        return self.wires.state

    @property
    def tension(self) -> np.ndarray:
        return self.wires.tension

    def telemetry(self) -> dict[str, float]:
        """Every bundle's state in the units of the output files, named after the bundle (for
        variants: an array of one value per variant)."""
        if self.n_variants > 1:
            nb = len(self.mechanism.bundles)
            a = self.wires.state.array[:4].reshape(4, self.n_variants, nb)
            values = (a[0] - ZERO_C_K, a[1], np.maximum(a[2], 0.0) * 1e-6, a[3],
                      self.wires.tension.reshape(self.n_variants, nb))
            return {name: v[:, b].copy() for names, v in zip(self._telemetry_names, values)
                    for b, name in enumerate(names)}
        temp, xi, stress, strain = self.wires.state.array[:4].tolist()
        values = ([t - ZERO_C_K for t in temp], xi, [max(s, 0.0) * 1e-6 for s in stress], strain,
                  self.wires.tension.tolist())
        return {name: v for names, vs in zip(self._telemetry_names, values) for name, v in zip(names, vs)}
