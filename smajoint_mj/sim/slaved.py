"""The slaved stepping scheme: the joint's one degree of freedom, the pulleys following it.

While a force wire is taut its movable pulley is kinematically slaved to the hinge (Eq. 11):
the soft equality constraint of the full model only lets it ring at ~7.6 krad/s on the stiff
SMA bundle, a mode that carries no physics the experiments need but caps the full model's
time step at 0.21 ms. Here that mode is removed. For each side, MuJoCo's own tendon geometry
(the force wire wrapping the grooves and the bearing, the SMA tendon) gives, by a Newton solve
of the force wire's length on a grid of hinge angles:

    z(theta)      the pulley slide that keeps force wire 1/3 at its length   (qpos of the slide)
    L(theta)      the SMA tendon's length                                     (the wire strain)
    dL/dtheta     the bundle's moment arm on the hinge                        (ten_J, chained)

tabulated with their derivatives and interpolated by cubic Hermite splines. The hinge then
follows Lagrange's equation with the pulleys as slaved coordinates::

    M(theta) omega' + (1/2) M'(theta) omega^2 = -sum T dL/dtheta - sum b (dL/dtheta)^2 omega - sum m g dz/dtheta
                                                + tau_load
    M(theta) = J_1 + sum m_1 (dz/dtheta)^2                          (Eq. 15's reflected inertia)

with ``tau_load`` an external torque on the hinge (an input, 0 unless set: a load disturbance).

Per step, in the full model's order: the SMA state advances once from the strain at the
step's start (the same compiled kernel, :func:`smajoint_mj.core.sma._step`), then semi-implicit
Euler with the wire damping implicit (as MuJoCo's implicitfast treats damping). A slack
wire pushes nothing: the kernel's tension is n A max(s, 0), as in the full model. The
largest stable step is now set by the joint's own ~70 Hz mode on both bundles (omega dt < 2
for this integrator; 1.6 is kept as margin): 3.6 ms for Table 2, so the time step follows
from accuracy (the step-size study in docs/simulation.md).

The MuJoCo model and data stay the joint's: after every call the slaved state is written to
``data.qpos`` / ``qvel`` / ``time`` (hinge and both slides), so the scene, the rerun replay
and the telemetry keys (``qpos_pulley_1_m`` ...) see the pulleys where they are.
"""
from __future__ import annotations

import functools
import hashlib
import math
from pathlib import Path

import numpy as np

from smajoint_mj.core import kernels, sma
from smajoint_mj.core.kernels import kernel
from smajoint_mj.core.params import JointParams
from smajoint_mj.core.sma import WireConstants, WireState, _step

STABILITY_MARGIN = 1.6  # omega dt below which the explicit wire force is kept (semi-implicit Euler: < 2)
GRID_STEP_RAD = 0.01  # table spacing: Hermite interpolation within 4e-17 m of a direct solve (measured)
GRID_MARGIN_RAD = 0.1  # the table reaches this far past the hinge limit
SIDE_NAMES = (("left", 1, 1), ("right", 2, 3))  # side, movable pulley, force wire
# Table rows (per bundle): the SMA tendon length and its derivative, the slide and its derivative.
T_L, T_DL, T_Z, T_DZ = range(4)
# Rows of the per-bundle array (one column per bundle): constants, then the step's work rows and
# the drive (duty, fan) and output (tension). Few arrays, because numba's dispatch costs ~0.35 us
# per array argument, paid once per control tick.
B_L0, B_LENGTH, B_STRAIN0, B_MASS, B_WEIGHT, B_DAMPING, B_STRAIN, B_ARM, B_DUTY, B_FAN, B_TENSION = range(11)
# Rows of the per-joint array: the state (theta, omega), then constants, then the external torque
# on the hinge (an input, N m, positive towards +theta: :meth:`SlavedJoints.set_load_torque`).
J_THETA, J_OMEGA, J_INERTIA, J_THETA0, J_INV_H, J_LIMIT, J_LOAD = range(7)


def _tendon_state(model, data, mujoco, qpos):
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    mujoco.mj_tendon(model, data)


def _ten_j(model, data, tendon: int, dof: int) -> float:
    """d(tendon length)/d(qvel[dof]): MuJoCo 4 keeps ten_J sparse, its pattern in the model."""
    adr, nnz = model.ten_J_rowadr[tendon], model.ten_J_rownnz[tendon]
    for k in range(adr, adr + nnz):
        if model.ten_J_colind[k] == dof:
            return float(data.ten_J[k])
    return 0.0


def _geometry_key(p: JointParams) -> tuple:
    return (p.joint.r1_mm, p.joint.r2_mm, p.joint.r3_mm, p.joint.theta_limit_deg, p.wire.length_mm)


@functools.lru_cache(maxsize=256)
def _geometry_table(key: tuple) -> tuple[np.ndarray, float, float]:
    """(table[2 sides, 4 rows, G], theta at the first grid point, grid step) from MuJoCo's tendons."""
    import mujoco

    from smajoint_mj.sim.model import load_model

    r1, r2, r3, limit_deg, length = key
    p = JointParams().with_overrides({"joint": {"r1_mm": r1, "r2_mm": r2, "r3_mm": r3, "theta_limit_deg": limit_deg},
                                      "wire": {"length_mm": length}})
    m = load_model(p, scene=False)
    d = mujoco.MjData(m)
    jid = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)
    tid = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, n)
    hinge = jid("pulley_hinge")
    hq, hv = m.jnt_qposadr[hinge], m.jnt_dofadr[hinge]
    half = math.radians(limit_deg) + GRID_MARGIN_RAD
    n_half = math.ceil(half / GRID_STEP_RAD)
    thetas = np.arange(-n_half, n_half + 1) * GRID_STEP_RAD
    table = np.empty((2, 4, len(thetas)))
    q = np.zeros(m.nq)
    for s, (side, pulley, wire) in enumerate(SIDE_NAMES):
        slide = jid(f"pulley_{pulley}_slide")
        sq, sv = m.jnt_qposadr[slide], m.jnt_dofadr[slide]
        fw, sma = tid(f"force_wire_{wire}"), tid(f"sma_{side}")
        q[:] = 0.0
        _tendon_state(m, d, mujoco, q)
        fw_length = d.ten_length[fw]
        # March out from theta = 0 both ways, each solve warm-started from its neighbour.
        for order in (range(n_half, len(thetas)), range(n_half, -1, -1)):
            z = 0.0
            for j in order:
                q[:] = 0.0
                q[hq] = thetas[j]
                for _ in range(30):  # Newton on the force wire's length; dL/dz from ten_J
                    q[sq] = z
                    _tendon_state(m, d, mujoco, q)
                    dz = -(d.ten_length[fw] - fw_length) / _ten_j(m, d, fw, sv)
                    if abs(dz) < 1e-14:  # converged: keep this evaluation (z is 1e-14 m from the root)
                        break
                    z += dz
                dz_dtheta = -_ten_j(m, d, fw, hv) / _ten_j(m, d, fw, sv)
                table[s, T_Z, j], table[s, T_DZ, j] = z, dz_dtheta
                table[s, T_L, j] = d.ten_length[sma]
                table[s, T_DL, j] = _ten_j(m, d, sma, hv) + _ten_j(m, d, sma, sv) * dz_dtheta
                z += dz_dtheta * GRID_STEP_RAD * (1 if order.step == 1 else -1)  # next guess
    table.setflags(write=False)
    return table, float(thetas[0]), GRID_STEP_RAD


@kernel
def _hermite(tab, b, row, theta0, inv_h, theta):
    """Cubic Hermite interpolation of table row ``row`` (its derivative in row + 1) of bundle ``b``.

    Returns the value and its first and second derivatives in theta."""
    u = (theta - theta0) * inv_h
    i = int(math.floor(u))
    i = min(max(i, 0), tab.shape[2] - 2)
    t = u - i
    h = 1.0 / inv_h
    p0, p1 = tab[b, row, i], tab[b, row, i + 1]
    m0, m1 = tab[b, row + 1, i] * h, tab[b, row + 1, i + 1] * h
    t2 = t * t
    t3 = t2 * t
    val = (2.0 * t3 - 3.0 * t2 + 1.0) * p0 + (t3 - 2.0 * t2 + t) * m0 + (3.0 * t2 - 2.0 * t3) * p1 + (t3 - t2) * m1
    d1 = ((6.0 * t2 - 6.0 * t) * p0 + (3.0 * t2 - 4.0 * t + 1.0) * m0 + (6.0 * t - 6.0 * t2) * p1
          + (3.0 * t2 - 2.0 * t) * m1) * inv_h
    d2 = ((12.0 * t - 6.0) * p0 + (6.0 * t - 4.0) * m0 + (6.0 - 12.0 * t) * p1 + (6.0 * t - 2.0) * m1) * inv_h * inv_h
    return val, d1, d2


@kernel
def _run(n_steps, dt, clock, jt, bd, tab, state, consts, qpos, qvel, qadr):
    """``n_steps`` slaved steps of every joint (bundles 2j and 2j + 1 are joint j's left and right).

    ``jt``: per-joint rows (J_*), ``bd``: per-bundle rows (B_*). At the end, joint j's hinge and
    slides are written to ``qpos``/``qvel`` at ``qadr[:, j]`` (hinge, slide 1, slide 2) unless
    ``qadr`` is empty."""
    nj = jt.shape[1]
    strain, duty, fan, tension = bd[B_STRAIN], bd[B_DUTY], bd[B_FAN], bd[B_TENSION]
    for _ in range(n_steps):
        # 1. the SMA state from this step's strain (the tendon length at the step's start)
        for j in range(nj):
            for b in range(2 * j, 2 * j + 2):
                length, d_length, _ = _hermite(tab, b, T_L, jt[J_THETA0, j], jt[J_INV_H, j], jt[J_THETA, j])
                strain[b] = bd[B_STRAIN0, b] + (length - bd[B_L0, b]) / bd[B_LENGTH, b]
                bd[B_ARM, b] = d_length
        _step(state, consts, dt, strain, duty, fan, tension)
        # 2. the hinge: semi-implicit Euler, the wire damping implicit
        for j in range(nj):
            inertia, coriolis, torque, damping = jt[J_INERTIA, j], 0.0, jt[J_LOAD, j], 0.0
            for b in range(2 * j, 2 * j + 2):
                _, dz, ddz = _hermite(tab, b, T_Z, jt[J_THETA0, j], jt[J_INV_H, j], jt[J_THETA, j])
                arm = bd[B_ARM, b]
                inertia += bd[B_MASS, b] * dz * dz
                coriolis += bd[B_MASS, b] * dz * ddz  # (1/2) dM/dtheta
                torque -= tension[b] * arm + bd[B_WEIGHT, b] * dz
                damping += bd[B_DAMPING, b] * arm * arm
            w = jt[J_OMEGA, j]
            w = (inertia * w + dt * (torque - coriolis * w * w)) / (inertia + dt * damping)
            th = jt[J_THETA, j] + dt * w
            limit = jt[J_LIMIT, j]
            if th > limit:  # the hinge's end stop: an inelastic stop (never reached in the experiments)
                th, w = limit, min(w, 0.0)
            elif th < -limit:
                th, w = -limit, max(w, 0.0)
            jt[J_THETA, j], jt[J_OMEGA, j] = th, w
        clock[0] += dt
    if qadr.shape[1] > 0:
        for j in range(nj):
            qpos[qadr[0, j]], qvel[qadr[0, j]] = jt[J_THETA, j], jt[J_OMEGA, j]
            for k in range(2):
                z, dz, _ = _hermite(tab, 2 * j + k, T_Z, jt[J_THETA0, j], jt[J_INV_H, j], jt[J_THETA, j])
                qpos[qadr[1 + k, j]], qvel[qadr[1 + k, j]] = z, dz * jt[J_OMEGA, j]


def _stamp_with_sma_source(dispatcher) -> bool:
    """Make ``dispatcher``'s numba cache depend on sma.py as well as on this file.

    numba checks a cached function only against its own source file, but this kernel inlines
    :func:`smajoint_mj.core.sma._step`: without this an edit of sma.py (or a mutation test) would run a
    stale kernel. The stamp becomes a hash of both files; False if numba's internals differ (then
    only this file is checked, as numba does by itself)."""
    stamp = hashlib.sha256(Path(__file__).read_bytes() + Path(sma.__file__).read_bytes()).digest()
    try:
        dispatcher._cache._cache_file._source_stamp = stamp
    except AttributeError:
        return False
    return True


CACHE_TRACKS_SMA = False  # set when the kernels compile (numba's cache stamp on both sources)


def _stamp_after_compile() -> None:
    global CACHE_TRACKS_SMA
    CACHE_TRACKS_SMA = _stamp_with_sma_source(_run)


kernels.after_compile(_stamp_after_compile)


class SlavedJoints:
    """N joints on the slaved scheme; the same surface as :class:`~smajoint_mj.sim.joint.SmaTendons`.

    ``state``, ``constants``, ``duty``, ``fan``, ``tension`` have one entry per bundle (joint j's
    left and right are 2j and 2j + 1); ``theta``/``omega`` one per joint. With ``model``/``data``
    (a single joint's MuJoCo model), the slaved pose is written into ``data`` after every call;
    without, into arrays of its own (:meth:`pose`).
    """

    def __init__(self, variants: list[JointParams], dt: float, model=None, data=None) -> None:
        n = len(variants)
        self.n, self.dt = n, float(dt)
        sis = [p.si() for p in variants for _ in range(2)]
        self.constants = WireConstants.from_si(sis)
        strain0 = np.array([s.initial_strain for s in sis])
        self.state = WireState.initial(self.constants, np.array([s.prestress for s in sis]), strain0)
        self.bundles = np.zeros((11, 2 * n))
        self.duty, self.fan, self.tension = (self.bundles[r] for r in (B_DUTY, B_FAN, B_TENSION))
        self.fan[:] = 1.0
        self.tension[:] = self.constants.n_wires * self.constants.area * self.state.sigma
        tables = [_geometry_table(_geometry_key(p)) for p in variants]
        g = max(t[0].shape[2] for t in tables)
        self.tables = np.zeros((2 * n, 4, g))
        self.joints = np.zeros((7, n))
        for j, (p, (tab, theta0, h)) in enumerate(zip(variants, tables)):
            si = p.si()
            self.tables[2 * j:2 * j + 2, :, :tab.shape[2]] = tab
            self.joints[J_INERTIA:J_LOAD, j] = (si.inertia, theta0, 1.0 / h, si.theta_limit)
            centre = (tab.shape[2] - 1) // 2  # theta = 0
            for k in range(2):
                self.bundles[:B_STRAIN, 2 * j + k] = (
                    tab[k, T_L, centre], si.length, si.initial_strain, si.pulley_mass * p.sim.pulley_mass_scale,
                    si.pulley_mass * si.gravity, si.damping)
        self.theta, self.omega = self.joints[J_THETA], self.joints[J_OMEGA]
        self.load_torque = self.joints[J_LOAD]  # N m on each hinge (a view: set_load_torque writes it)
        self.strain0 = self.bundles[B_STRAIN0]  # eps_0 per bundle (a view: writable, as SmaTendons')
        self.clock = np.zeros(1)
        self.model, self.data = model, data
        if data is not None:
            import mujoco

            ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
                   for name in ("pulley_hinge", "pulley_1_slide", "pulley_2_slide")]
            self.qadr = np.array([[model.jnt_qposadr[i]] for i in ids], dtype=np.int64)
            if any(model.jnt_qposadr[i] != model.jnt_dofadr[i] for i in ids):
                raise ValueError("the slaved scheme expects qpos and qvel addresses to agree (hinge and slides)")
            self._qpos, self._qvel = data.qpos, data.qvel
            self.clock[0] = data.time
        else:  # no MuJoCo data: the pose goes to arrays of its own, hinges then slides 1 then slides 2
            self.qadr = np.arange(3 * n, dtype=np.int64).reshape(3, n)
            self._qpos, self._qvel = np.zeros(3 * n), np.zeros(3 * n)

    def run(self, n_steps: int, compiled: bool = True) -> None:
        """``n_steps`` steps with the drive held: one compiled call, or the same code as plain Python."""
        if n_steps <= 0:
            return
        fn = _run if compiled and kernels.use_compiled(n_steps * self.bundles.shape[1]) else kernels.plain(_run)
        fn(int(n_steps), self.dt, self.clock, self.joints, self.bundles, self.tables, self.state.array,
           self.constants.array, self._qpos, self._qvel, self.qadr)
        if self.data is not None:
            self.data.time = self.clock[0]

    def step(self) -> None:
        self.run(1, compiled=False)

    def set_load_torque(self, torque_nm) -> None:
        """An external torque on every hinge (N m, positive towards +theta; one value or one per joint),
        a generalised force in the hinge's equation of motion, held by the next :meth:`run`."""
        self.load_torque[:] = torque_nm

    @property
    def time_s(self) -> float:
        return float(self.clock[0])

    def pose(self) -> np.ndarray:
        """(3, n): every joint's hinge angle (rad) and both pulley slides (m) after the last call
        (joints without MuJoCo data: the slaved joint's own copy, written by the kernel)."""
        return self._qpos[self.qadr]

    def pulley_slides(self) -> np.ndarray:
        """z of both movable pulleys of every joint (n, 2), m, from the table at the current angle."""
        out = np.empty((self.n, 2))
        for j in range(self.n):
            for k in range(2):
                out[j, k] = _hermite(self.tables, 2 * j + k, T_Z, self.joints[J_THETA0, j],
                                     self.joints[J_INV_H, j], self.theta[j])[0]
        return out


def mode_omega(p: JointParams) -> float:
    """The joint's stiffest mode on both bundles (austenite), rad/s: sqrt(sum K (dL/dtheta)^2 / M)."""
    tab, _, _ = _geometry_table(_geometry_key(p))
    si = p.si()
    centre = (tab.shape[2] - 1) // 2
    stiffness = si.n_wires * si.area * si.E_A / si.length
    arms = tab[:, T_DL, centre]
    dz = tab[:, T_DZ, centre]
    inertia = si.inertia + si.pulley_mass * p.sim.pulley_mass_scale * float(np.sum(dz * dz))
    return math.sqrt(stiffness * float(np.sum(arms * arms)) / inertia)


def max_stable_timestep(p: JointParams) -> float:
    """The largest time step of the slaved scheme, s: omega dt <= 1.6 on the joint's wire mode."""
    return STABILITY_MARGIN / mode_omega(p)
