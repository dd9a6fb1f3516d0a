"""Kernels on demand (smajoint_mj.core.kernels): a short run never loads numba, a long one compiles,
and where a process switches changes no bit of the result.

Each case runs in a fresh process: compiling is once per process."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

# A drive through every phase of the wire model: heating and cooling on both sides, the fan on and
# off, transformation reversals; 2 bundles x 20 steps x 300 calls = 12,000 bundle-steps, past the
# threshold, so an 'auto' process switches to compiled code part-way.
RUN = r"""
import json, sys
import numpy as np
from smajoint_mj.core import kernels
from smajoint_mj.core.params import JointParams
from smajoint_mj.sim.joint import SimJoint
calls = int(sys.argv[1])
w = SimJoint(JointParams()).wires
rows, switched_at = [], None
for k in range(calls):
    heat_left = (k // 40) % 2 == 0
    w.duty[:] = (0.8, 0.0) if heat_left else (0.0, 0.7)
    w.fan[:] = 1.0 if k % 3 else 0.0
    w.run(20)
    if switched_at is None and kernels.compiled():
        switched_at = k
    rows.append(np.concatenate([w.state.array.ravel(), w.theta, w.omega, w.tension]).tolist())
print(json.dumps({"rows": rows, "switched_at": switched_at, "numba": "numba" in sys.modules}))
"""


def run(mode: str, calls: int = 300) -> dict:
    env = {**os.environ, "SMAJOINT_KERNELS": mode}
    env.pop("NUMBA_DISABLE_JIT", None)
    out = subprocess.run([sys.executable, "-c", RUN, str(calls)], env=env, capture_output=True, text=True,
                         timeout=300, check=True)
    return json.loads(out.stdout)


@pytest.fixture(scope="module")
def runs():
    return {mode: run(mode) for mode in ("python", "compiled", "auto")}


def test_plain_and_compiled_kernels_give_the_same_bits(runs):
    python, compiled = np.array(runs["python"]["rows"]), np.array(runs["compiled"]["rows"])
    assert np.isfinite(python).all()
    assert np.ptp(python[:, 0]) > 50.0  # the left wire's temperature swung: the phases were visited
    assert np.array_equal(python, compiled)


def test_a_process_switches_once_past_the_threshold_and_the_result_does_not_change(runs):
    from smajoint_mj.core.kernels import THRESHOLD_BUNDLE_STEPS

    auto = runs["auto"]
    # the first call whose work reaches the threshold compiles (20 steps x 2 bundles per call)
    assert auto["switched_at"] == -(-THRESHOLD_BUNDLE_STEPS // 40) - 1
    assert np.array_equal(np.array(auto["rows"]), np.array(runs["python"]["rows"]))
    assert runs["python"]["switched_at"] is None and not runs["python"]["numba"]
    assert runs["compiled"]["switched_at"] == 0


def test_a_short_run_never_loads_numba():
    short = run("auto", calls=50)  # 2,000 bundle-steps
    assert short["switched_at"] is None
    assert not short["numba"]


def test_a_module_imported_after_the_switch_runs_compiled_too():
    """compile_all() before the slaved joint's module is imported (a bench, a pool's parent): its
    kernels are compiled as they are defined, and give the same bits."""
    probe = r"""
import json, sys
from smajoint_mj.core import kernels
assert kernels.compile_all() and "smajoint_mj.sim.slaved" not in sys.modules
from smajoint_mj.sim import slaved
print(json.dumps({"run": type(slaved._run).__name__, "hermite": type(slaved._hermite).__name__,
                  "stamped": slaved.CACHE_TRACKS_SMA}))
"""
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=300, check=True)
    assert json.loads(out.stdout) == {"run": "CPUDispatcher", "hermite": "CPUDispatcher", "stamped": True}
    late = subprocess.run([sys.executable, "-c", "from smajoint_mj.core import kernels; kernels.compile_all()\n"
                           + RUN, "300"], capture_output=True, text=True, timeout=300, check=True)
    assert np.array_equal(np.array(json.loads(late.stdout)["rows"]), np.array(run("python")["rows"]))


GUARD_RUN = r"""
import json
from smajoint_mj.core import kernels
from smajoint_mj.core.params import JointParams
from smajoint_mj.experiments.paper import run_experiment
from smajoint_mj.sim.plant import SimPlant
p = JointParams()
rec = run_experiment("open-loop", SimPlant(p), p).recording  # Fig. 8's 2 s at full power: the guard cuts it
cols = {k: rec[k].tolist() for k in ("guard_cap_left", "guard_cut_left", "duty_left", "t_guard_left_c", "theta_deg")}
print(json.dumps({"compiled": kernels.compiled(), **cols}))
"""


def test_the_guards_compiled_tick_gives_the_plain_ticks_bits():
    runs = {}
    for mode in ("python", "compiled"):
        env = {**os.environ, "SMAJOINT_KERNELS": mode}
        out = subprocess.run([sys.executable, "-c", GUARD_RUN], env=env, capture_output=True, text=True,
                             timeout=300, check=True)
        runs[mode] = json.loads(out.stdout)
    assert runs["compiled"].pop("compiled") and not runs["python"].pop("compiled")
    assert max(runs["python"]["guard_cut_left"]) > 0.1  # the guard did act
    assert runs["python"] == runs["compiled"]
