"""Many joint variants advanced together: one MuJoCo model, one compiled call per control tick.

Each variant is a copy of the joint built from its own parameter set (its own radii,
wire length, wire material) and attached into one world with ``mujoco.MjSpec``
(prefix ``j<i>_``). The joints do not touch (contacts are off), so each moves exactly as
it would alone, but MuJoCo's fixed per-step cost, the per-step Python cost and the
per-tick controller cost are paid once for all of them: the SMA kernel runs over all 2N
bundles, the PI controller and the sensor model over arrays of N.

All variants share one time step and control period (they step together). On the slaved
scheme (the default, :mod:`smajoint_mj.slaved`) the variants need no combined MuJoCo model:
each brings its own tendon-geometry table and the compiled kernel steps all of them.
"""
from __future__ import annotations

import math

import mujoco
import numpy as np

from .experiments import EXPERIMENTS, RunResult, compute_metrics, default_controller
from .joint import SmaTendons, check_timestep
from .loop import Recording, fan_command, tick_count
from .model import SIDES, load_spec
from .params import ZERO_C_K, JointParams, ParamError
from .plant import delay_steps, quantize_duty
from .registry import RunOptions
from .sensor import Encoder
from .sma import S_STRAIN, S_STRESS, S_TEMP, S_XI, WireConstants, WireState


def _joint_coordinates(m: mujoco.MjModel, i: int) -> tuple[np.ndarray, np.ndarray]:
    """qpos and dof addresses of variant ``i``'s joints (prefix ``j<i>_``; hinge and slides)."""
    ids = [j for j in range(m.njnt) if m.joint(j).name.startswith(f"j{i}_")]
    return (np.array([m.jnt_qposadr[j] for j in ids], dtype=int), np.array([m.jnt_dofadr[j] for j in ids], dtype=int))


def _per_variant(x, n: int) -> np.ndarray:
    """A controller output as an array of n floats (it may return one value for all)."""
    x = np.asarray(x, dtype=float)
    return x if x.shape == (n,) else np.full(n, x)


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
    """N joints: ``set_drive`` with arrays of duties, ``run(n_steps)``, ``theta_rad`` as an array."""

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
        if sim.scheme == "slaved":
            from .slaved import SlavedJoints

            self.model = self.data = None
            self.wires = SlavedJoints(variants, self.dt)
            return
        self.model = build_batch_model(variants)
        self.data = mujoco.MjData(self.model)
        m = self.model
        names = [f"j{i}_sma_{side}" for i in range(self.n) for side in SIDES]
        sis = [p.si() for p in variants for _ in SIDES]
        self.wires = SmaTendons(m, self.data, names, names, sis)
        self.hinge_qpos = np.array([
            m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"j{i}_pulley_hinge")]
            for i in range(self.n)])
        self.dt = m.opt.timestep

    def set_drive(self, duty_left, duty_right, fan) -> None:
        duty = self.wires.duty.reshape(self.n, 2)
        np.clip(duty_left, 0.0, 1.0, out=duty[:, 0])
        np.clip(duty_right, 0.0, 1.0, out=duty[:, 1])
        if np.ndim(fan) == 0:  # one fan command for all (the common case: no per-call array work)
            self.wires.fan[:] = float(fan)
        else:
            self.wires.fan.reshape(self.n, 2)[:] = np.asarray(fan, float)[:, None]

    def run(self, n_steps: int) -> None:
        self.wires.run(n_steps, self.compiled)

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


def run_batch(name: str, variants: list[JointParams], duration: float | None = None,
              freq: float | None = None, on_tick=None, seed: int | None = None,
              controller=None) -> list[RunResult]:
    """Run experiment ``name`` on every variant at once; one RunResult per variant.

    The same controller law and sensor model as a single run, vectorised: the PI state,
    the ADC quantisation and the 8-bit duty are arrays over the variants. ``controller``
    (default: the experiment's own) must take arrays of angles, one per variant; its gains
    may be arrays too (one set per variant: how ``smajoint tune`` evaluates candidates).
    Variants whose sensors differ (noise, resolution) are each measured through their own.
    """
    exp = EXPERIMENTS[name]
    opts = exp.resolve(RunOptions(freq_hz=freq, seed=seed))
    duration = duration if duration is not None else exp.duration_s(opts)
    joint = BatchJoint(variants)
    period = variants[0].control.period_s
    sensors = [p.sensor for p in variants]
    if all(sp == sensors[0] for sp in sensors):
        measure = Encoder(sensors[0]).measure
    else:
        encoders = [Encoder(sp) for sp in sensors]

        def measure(theta):
            return np.array([enc.measure(float(x)) for enc, x in zip(encoders, theta)])
    levels = variants[0].drive.pwm_levels
    delay = delay_steps(variants[0].control.actuation_delay_s, joint.dt)  # as SimPlant.write
    controller = controller if controller is not None else default_controller(name, opts)
    reference = exp.reference(opts)
    n_ticks = tick_count(duration, period)
    n = joint.n
    cols = {k: np.empty((n_ticks, n)) for k in (
        "theta_deg", "duty_left", "duty_right", "temp_left_c", "temp_right_c", "xi_left", "xi_right",
        "stress_left_mpa", "stress_right_mpa", "strain_left", "strain_right", "theta_true_deg")}
    ref_col, time_col, fan_col = np.empty(n_ticks), np.empty(n_ticks), np.empty(n_ticks)
    s = joint.wires.state
    # per-side views of the wire state (updated in place by every step), made once
    temp, xi, stress, eps = (s.array[row].reshape(n, 2) for row in (S_TEMP, S_XI, S_STRESS, S_STRAIN))
    pending = None  # the drive on its way to the pins (as SimPlant: it acts `delay` steps after its sample)
    for k in range(n_ticks):
        t = k * period
        if pending is not None:
            joint.run(min(delay, round(t / joint.dt) - round(joint.time_s / joint.dt)))
            joint.set_drive(*pending)
        joint.run(round(t / joint.dt) - round(joint.time_s / joint.dt))
        theta_true = joint.theta_rad
        theta_deg = np.degrees(measure(theta_true))
        ref = reference(t)
        left, right = controller.update(ref, theta_deg, period)
        left = quantize_duty(_per_variant(left, n), levels)
        right = quantize_duty(_per_variant(right, n), levels)
        fan = fan_command(controller, exp.fan)
        if delay:
            pending = (left, right, fan)
        else:
            joint.set_drive(left, right, fan)
        fan_col[k] = fan
        time_col[k], ref_col[k] = t, ref
        cols["theta_deg"][k], cols["theta_true_deg"][k] = theta_deg, np.degrees(theta_true)
        cols["duty_left"][k], cols["duty_right"][k] = left, right
        for j, side in enumerate(SIDES):
            cols[f"temp_{side}_c"][k] = temp[:, j] - ZERO_C_K
            cols[f"xi_{side}"][k] = xi[:, j]
            cols[f"stress_{side}_mpa"][k] = np.maximum(stress[:, j], 0.0) * 1e-6  # the wire carries max(s, 0)
            cols[f"strain_{side}"][k] = eps[:, j]
        if on_tick is not None:
            on_tick(k)
    joint.set_drive(0.0, 0.0, True)
    results = []
    for i in range(n):
        c = {"time_s": time_col, "theta_ref_deg": ref_col, "error_deg": ref_col - cols["theta_deg"][:, i],
             "fan": fan_col,
             **{key: v[:, i].copy() for key, v in cols.items()}}
        rec = Recording(c)
        meta = {"experiment": name, "duration_s": duration, "period_s": period, "batch_index": i,
                "batch_size": n}
        for key in exp.options:
            meta[key] = getattr(opts, key)
        results.append(RunResult(name, rec, compute_metrics(name, rec, opts), meta))
    return results
