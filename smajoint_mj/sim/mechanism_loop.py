"""The compiled closed loop of a mechanism: an accelerator of the experiments' default tick.

A tick of :func:`~smajoint_mj.experiments.loop.run_loop` on a
:class:`~smajoint_mj.sim.mechanism_plant.MechanismPlant` under the paper's PI
(:class:`controllers.pi.AntagonisticPI`, one per joint) is some 40 numpy calls of Python on
arrays of a few joints: on the finger (10 physics steps a tick) they cost several times the
physics. Here the same tick runs in one numba function for many ticks at a time: the delayed
drive (the previous duties for ``control.actuation_delay_s``, then the new ones), the physics
steps of :mod:`smajoint_mj.sim.fast`, the encoder (volts, ADC counts, the count's angle), the
PI with back-calculation on both sides, the thermal guard under it (:mod:`controllers.guard`:
its own kernel for the caps, then its observer's wire step on the duties applied), the 8-bit
duties and the channel map, and every column the loop records, in the same operations in the
same order, so it gives the loop's numbers bit for bit (``tests/test_mechanism_tools.py`` checks
it on the finger and the bias spring).

It applies when the sensor has no noise and the controller is the PI (the experiment's, or
``--controller pi``), with or without the guard, on one mechanism or on variants of one (a
sweep's batch); :func:`applies` says. Anything else runs the Python tick.
"""
from __future__ import annotations

import math

import numpy as np

from controllers.guard import _guard_tick
from smajoint_mj.core import kernels
from smajoint_mj.core.params import ZERO_C_K
from smajoint_mj.core.sma import CONST_FIELDS, S_STRAIN, S_STRESS, S_TEMP, S_XI, STATE_FIELDS, _step
from smajoint_mj.sim import fast

CHUNK_TICKS = 100  # ticks a compiled call runs: a signal or a progress bar waits at most this long

if fast.AVAILABLE:
    from numba import njit

    _mj_step1, _mj_step2 = fast._mj_step1, fast._mj_step2

    @njit(cache=False)
    def _steps(model_ptr, data_ptr, n, ten_length, ctrl, tendon_ids, actuator_ids, tendon_length0, length0, strain0,
               strain, state, consts, dt, duty, fan, tension):
        for _ in range(n):  # sim/fast.py's step, the same operations
            _mj_step1(model_ptr, data_ptr)
            for i in range(tendon_ids.shape[0]):
                strain[i] = strain0[i] + (ten_length[tendon_ids[i]] - tendon_length0[i]) / length0[i]
            _step(state, consts, dt, strain, duty, fan, tension)
            for i in range(actuator_ids.shape[0]):
                ctrl[actuator_ids[i]] = tension[i]
            _mj_step2(model_ptr, data_ptr)

    @njit(cache=False)
    def _ticks(k0, n_ticks, period, sim_time, model_ptr, data_ptr, ten_length, ctrl, tendon_ids, actuator_ids,
               tendon_length0, length0, strain0, strain, state, consts, dt, duty, fan, tension,
               qpos, qpos_idx, scale, enc, refs, gains, integral, flex, ext, levels, delay_steps, pending, has_pending,
               out_time, out_theta, out_true, out_dl, out_dr, out_terms, out_wire,
               guarded, g_out, g_fan, g_coef, g_limit_k, g_levels, g_state, g_consts, g_strain0, g_per_rad,
               g_strain, g_duty, g_wire_fan, g_tension, out_guard):
        n_joints = qpos_idx.shape[0]
        n_bundles = tendon_ids.shape[0]
        g_temp = g_state[S_TEMP].reshape(n_joints, 2)  # the guard's estimate, (joints, left/right): a view
        for k in range(k0, k0 + n_ticks):
            t = k * period
            # wait_until(t): the pending drive after delay_steps, then the rest of the period
            if has_pending[0]:
                n = min(delay_steps, round((t - sim_time[0]) / dt))
                if n > 0:
                    _steps(model_ptr, data_ptr, n, ten_length, ctrl, tendon_ids, actuator_ids, tendon_length0,
                           length0, strain0, strain, state, consts, dt, duty, fan, tension)
                    for _ in range(n):
                        sim_time[0] += dt
                for j in range(n_joints):  # the channel map; then set_channels' clip
                    if flex[j] >= 0:
                        duty[flex[j]] = min(max(pending[0, j], 0.0), 1.0)
                    if ext[j] >= 0:
                        duty[ext[j]] = min(max(pending[1, j], 0.0), 1.0)
                has_pending[0] = False
            n = round((t - sim_time[0]) / dt)
            if n > 0:
                _steps(model_ptr, data_ptr, n, ten_length, ctrl, tendon_ids, actuator_ids, tendon_length0, length0,
                       strain0, strain, state, consts, dt, duty, fan, tension)
                for _ in range(n):
                    sim_time[0] += dt
            out_time[k] = sim_time[0]
            for j in range(n_joints):
                true = qpos[qpos_idx[j]] * scale[j]
                zero, direction, vpr, vref, full = enc[0, j], enc[1, j], enc[2, j], enc[3, j], enc[4, j]
                v = (zero + direction * true * vpr) % vref  # Encoder.volts / counts / theta_from_counts
                c = min(max(math.floor(v * full / vref), 0.0), full - 1)
                measured = direction * ((c + 0.5) * vref / full - zero) / vpr
                theta_deg = measured * (180.0 / math.pi)
                out_theta[k, j] = theta_deg
                out_true[k, j] = true * (180.0 / math.pi)
                error = refs[k, j] - theta_deg
                kp, ki, kc = gains[0, j], gains[1, j], gains[2, j]
                for side in range(2):  # PIController.update: left on e, right on -e
                    e = error if side == 0 else -error
                    p_term = kp * e
                    i_term = integral[side, j]
                    u = p_term + i_term + 0.0
                    u_s = min(max(u, 0.0), 1.0)
                    integral[side, j] = integral[side, j] + period * (ki * e + kc * (u_s - u))
                    out_terms[k, 2 * side, j] = p_term
                    out_terms[k, 2 * side + 1, j] = i_term
                    g_out[side, j] = u_s  # the duty asked for (sent as it is without the guard)
            if guarded:  # ThermalGuard.limit: the caps, then its observer advances on the duties applied
                _guard_tick(g_temp, g_out, g_fan, g_coef, g_limit_k, period, g_levels)
                for j in range(n_joints):
                    theta = np.radians(out_theta[k, j])  # WireObserver.step: Eq. 10-12's strains
                    g_strain[2 * j] = g_strain0[j] - g_per_rad[j] * theta
                    g_strain[2 * j + 1] = g_strain0[j] + g_per_rad[j] * theta
                    g_duty[2 * j], g_duty[2 * j + 1] = g_out[6, j], g_out[7, j]
                    g_wire_fan[2 * j] = 1.0
                    g_wire_fan[2 * j + 1] = 1.0
                _step(g_state, g_consts, period, g_strain, g_duty, g_wire_fan, g_tension)
                for j in range(n_joints):  # ThermalGuard.terms, in their order
                    out_guard[k, 0, j], out_guard[k, 1, j] = g_out[2, j], g_out[3, j]  # the caps
                    out_guard[k, 2, j], out_guard[k, 3, j] = g_out[8, j], g_out[9, j]  # the cuts
                    out_guard[k, 4, j] = g_out[10, j]
                    out_guard[k, 5, j] = g_temp[j, 0] - ZERO_C_K
                    out_guard[k, 6, j] = g_temp[j, 1] - ZERO_C_K
                    out_guard[k, 7, j] = max(g_state[S_STRESS, 2 * j], 0.0) * 1e-6
                    out_guard[k, 8, j] = max(g_state[S_STRESS, 2 * j + 1], 0.0) * 1e-6
            for j in range(n_joints):
                for side in range(2):
                    sent = g_out[4 + side, j] if guarded else g_out[side, j]
                    lv = levels[side, j]
                    pending[side, j] = np.rint(min(max(sent, 0.0), 1.0) * lv) / lv  # quantize_duty
                    if side == 0:
                        out_dl[k, j] = sent
                    else:
                        out_dr[k, j] = sent
            has_pending[0] = True
            for b in range(n_bundles):  # the telemetry, after the write (the pending drive not yet applied)
                out_wire[k, 0, b] = state[S_TEMP, b] - ZERO_C_K
                out_wire[k, 1, b] = state[S_XI, b]
                out_wire[k, 2, b] = max(state[S_STRESS, b], 0.0) * 1e-6
                out_wire[k, 3, b] = state[S_STRAIN, b]
                out_wire[k, 4, b] = tension[b]


def applies(plant, controller, guard=None) -> bool:
    """Whether :func:`run_ticks` gives ``run_loop``'s numbers for this plant, controller and guard."""
    from controllers.guard import ThermalGuard
    from controllers.pi import AntagonisticPI
    from smajoint_mj.core.sensor import Encoder

    encoders = plant.encoder if isinstance(plant.encoder, list) else [plant.encoder]
    return (fast.AVAILABLE and type(controller) is AntagonisticPI and plant.quantize and plant.state_telemetry and plant.sim.compiled
            and all(isinstance(e, Encoder) and e.p.quantize and e.p.noise_v_rms == 0 for e in encoders)
            and (guard is None or (type(guard) is ThermalGuard and guard.observer.n == len(plant._qpos)))
            and kernels.mode() != "python")


GUARD_TERMS = ("guard_cap_left", "guard_cap_right", "guard_cut_left", "guard_cut_right", "guard_active",
               "t_guard_left_c", "t_guard_right_c", "sigma_guard_left_mpa", "sigma_guard_right_mpa")


def run_ticks(plant, controller, refs: np.ndarray, period: float, on_tick=None,
              guard=None) -> tuple[dict[str, np.ndarray], str]:
    """(the loop's columns, the signal that cut the run or "") for ``len(refs)`` ticks (``refs``:
    (ticks, joints), deg or mm), as :func:`~smajoint_mj.experiments.loop.run_loop` records them
    (arrays of joints; floats for one), under ``guard`` (a :class:`~controllers.guard.ThermalGuard`
    over the joints, or None). ``on_tick(k)`` after every tick, called a chunk at a time;
    a Ctrl-C (or a signal the CLI turns into one) keeps the chunks done. The plant is closed."""
    sim, wires = plant.sim, plant.sim.wires
    kernels.compile_all()
    model, data = sim.model, sim.data
    n, nj, nb = len(refs), len(plant._qpos), len(wires.tendon_ids)
    encoders = plant.encoder if isinstance(plant.encoder, list) else [plant.encoder] * nj
    enc = np.array([[e.p.encoder_zero_v, e.p.encoder_direction, e.volts_per_rad, e.p.adc_vref_v, e.full_scale]
                    for e in encoders], float).T.copy()
    pis = (controller.left, controller.right)
    gains = np.array([np.broadcast_to(np.asarray(g, float), (nj,)) for g in (pis[0].kp, pis[0].ki, pis[0].kc)])
    integral = np.array([np.broadcast_to(np.asarray(p.integral, float), (nj,)) for p in pis])
    flex = np.asarray(plant._flex, np.int64)
    ext = np.asarray(plant._ext, np.int64)
    levels = np.array([plant._levels_flex, plant._levels_ext], float)
    pending = np.zeros((2, nj))
    has_pending = np.zeros(1, np.bool_)
    sim_time = np.array([float(data.time)])
    out = {"time": np.empty(n), "theta": np.empty((n, nj)), "true": np.empty((n, nj)), "dl": np.empty((n, nj)),
           "dr": np.empty((n, nj)), "terms": np.empty((n, 4, nj)), "wire": np.empty((n, 5, nb)),
           "guard": np.empty((n, len(GUARD_TERMS), nj))}
    if guard is not None:  # its own arrays: the kernel and the observer's wire step run on them in place
        obs = guard.observer
        g = (guard._out, guard._fan, guard._coef, guard.limit_k, float(guard.levels), obs.state.array,
             obs.constants.array, np.ascontiguousarray(np.broadcast_to(obs.strain0, (nj,)), float),
             np.ascontiguousarray(np.broadcast_to(obs.strain_per_rad, (nj,)), float), obs._strain, obs._duty,
             obs.fan, np.empty(2 * nj))
        guard._fan[:] = 1.0  # the experiments' fan, always on
    else:  # placeholders of the right types
        g = (np.zeros((11, nj)), np.ones(nj), np.zeros((2, 7, nj)), 0.0, 1.0, np.zeros((len(STATE_FIELDS), 2 * nj)),
             np.zeros((len(CONST_FIELDS), 2 * nj)), np.zeros(nj), np.zeros(nj), np.zeros(2 * nj), np.zeros(2 * nj),
             np.ones(2 * nj), np.zeros(2 * nj))
    refs = np.ascontiguousarray(refs, float).reshape(n, nj)
    done, stopped_by = 0, ""
    try:
        for k0 in range(0, n, CHUNK_TICKS):
            m = min(CHUNK_TICKS, n - k0)
            _ticks(k0, m, period, sim_time, model._address, data._address, data.ten_length, data.ctrl,
                   wires.tendon_ids, wires.actuator_ids, wires.tendon_length0, wires.length0, wires.strain0,
                   wires.strain_buffer, wires.state.array, wires.constants.array, model.opt.timestep, wires.duty,
                   wires.fan, wires.tension, data.qpos, plant._qpos, plant._scale, enc, refs, gains, integral, flex,
                   ext, levels, plant.delay_steps, pending, has_pending, out["time"], out["theta"], out["true"],
                   out["dl"], out["dr"], out["terms"], out["wire"], guard is not None, *g, out["guard"])
            plant._check(sim)  # MuJoCo's alarms: a diverged chunk raises NonFiniteState here
            done = k0 + m
            if on_tick is not None:
                for k in range(k0, k0 + m):
                    on_tick(k)
    except KeyboardInterrupt as err:
        stopped_by = str(err) if str(err).startswith("SIG") else "SIGINT"
    finally:
        plant._pending = None
        plant.close()
    for p, side in zip(pis, range(2)):  # the controllers end as the loop leaves them
        p.integral = integral[side] if nj > 1 else float(integral[side, 0])
    return _columns({k: v[:done] for k, v in out.items()}, refs[:done], period, plant, nj, guard is not None), stopped_by


def _columns(out: dict, refs: np.ndarray, period: float, plant, nj: int, guarded: bool) -> dict[str, np.ndarray]:
    one = plant.single

    def shape(x):
        return x[:, 0] if one else x

    t = np.arange(len(refs)) * period
    theta = shape(out["theta"])
    cols = {"time_s": t, "plant_time_s": out["time"], "theta_deg": theta, "theta_ref_deg": shape(refs),
            "error_deg": shape(refs) - theta, "duty_left": shape(out["dl"]), "duty_right": shape(out["dr"]),
            "fan": np.ones(len(t))}
    for i, name in enumerate(("p_left", "i_left", "p_right", "i_right")):
        cols[name] = shape(out["terms"][:, i, :])
    if guarded:
        for i, name in enumerate(GUARD_TERMS):
            cols[name] = shape(out["guard"][:, i, :])
    names = plant.sim._telemetry_names
    nb = len(names[0])
    for q, per_bundle in enumerate(names):  # one value per variant (variant by variant, bundle by bundle)
        for b, name in enumerate(per_bundle):
            x = out["wire"][:, q, b::nb]
            cols[name] = x[:, 0].copy() if plant.sim.n_variants == 1 else x.copy()
    cols["theta_true_deg"] = shape(out["true"])
    return cols
