"""The compiled stepping path: many physics steps in one call, no Python between them.

A Python loop of ``mj_step1`` -> SMA update -> ``mj_step2`` pays ~10 us of interpreter
and call overhead per step, more than MuJoCo's own ~5 us step on this model. Here numba
calls MuJoCo's C functions ``mj_step1`` / ``mj_step2`` directly (through ctypes, on the
same ``libmujoco`` the Python bindings use, with the bindings' own ``mjModel*`` /
``mjData*``), reads the fresh tendon lengths through the bindings' array views of mjData,
and runs the same compiled SMA kernel. The sequence per step is exactly the Python
path's, so the two give bit-identical trajectories (tests/test_fast.py).
"""
from __future__ import annotations

import ctypes
import glob
import os

import mujoco

from smajoint_mj.core import kernels
from smajoint_mj.core.sma import _step

try:
    from numba import njit
except ImportError:  # pragma: no cover
    njit = None


def _load_mujoco_library():
    candidates = sorted(glob.glob(os.path.join(os.path.dirname(mujoco.__file__), "libmujoco.so*")))
    candidates += sorted(glob.glob(os.path.join(os.path.dirname(mujoco.__file__), "libmujoco*.dylib")))
    if not candidates:
        return None
    lib = ctypes.CDLL(candidates[0])
    for name in ("mj_step1", "mj_step2"):
        fn = getattr(lib, name)
        fn.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
        fn.restype = None
    return lib


_lib = _load_mujoco_library() if njit is not None else None
AVAILABLE = _lib is not None

if AVAILABLE:
    _mj_step1 = _lib.mj_step1
    _mj_step2 = _lib.mj_step2

    # Not cached: the compiled code holds the C functions' addresses, which change per process.
    @njit(cache=False)
    def _run_steps(model_ptr, data_ptr, n_steps, ten_length, ctrl, tendon_ids, actuator_ids,
                   tendon_length0, length0, strain0, strain, state, consts, dt, duty, fan, tension):
        for _ in range(n_steps):
            _mj_step1(model_ptr, data_ptr)
            for i in range(tendon_ids.shape[0]):  # strain from this step's tendon lengths
                strain[i] = strain0[i] + (ten_length[tendon_ids[i]] - tendon_length0[i]) / length0[i]
            _step(state, consts, dt, strain, duty, fan, tension)
            for i in range(actuator_ids.shape[0]):
                ctrl[actuator_ids[i]] = tension[i]
            _mj_step2(model_ptr, data_ptr)


def run_steps(wires, n_steps: int) -> None:
    """Advance ``wires``' model ``n_steps`` physics steps (a :class:`~smajoint_mj.sim.joint.SmaTendons`)."""
    if n_steps <= 0:
        return
    kernels.compile_all()  # the SMA kernel this loop calls must be a dispatcher before it compiles
    m, d = wires.model, wires.data
    _run_steps(m._address, d._address, int(n_steps), d.ten_length, d.ctrl, wires.tendon_ids,
               wires.actuator_ids, wires.tendon_length0, wires.length0, wires.strain0, wires.strain_buffer,
               wires.state.array, wires.constants.array, m.opt.timestep, wires.duty, wires.fan, wires.tension)
