"""The slaved stepping scheme (issue 12) against MuJoCo's geometry and the full 3-DOF model.

The slaved scheme steps the hinge alone, the movable pulleys following it through tables of
MuJoCo's own tendon geometry. Checked here: the tables against a direct solve, the trajectory
against the full model at a fine step, the slack rule, the stable-step limit (both that the
check refuses it and that the integrator really diverges past it), and that numba's cache
serves a fresh copy's first and second runs with the same trajectory.
"""
from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from smajoint_mj.cli.main import main
from smajoint_mj.core.params import JointParams, ParamError
from smajoint_mj.experiments.paper import run_experiment
from smajoint_mj.sim import slaved
from smajoint_mj.sim.joint import SimJoint, check_timestep
from smajoint_mj.sim.model import load_model, transmission_m_per_rad
from smajoint_mj.sim.plant import SimPlant

ROOT = Path(__file__).resolve().parent.parent


def rms(a, b) -> float:
    return float(np.sqrt(np.mean((np.asarray(a) - np.asarray(b)) ** 2)))


def full(dt: float, p: JointParams | None = None) -> JointParams:
    return (p or JointParams()).with_overrides({"sim": {"scheme": "full", "timestep_s": dt}})


def exact(p: JointParams) -> JointParams:
    return p.with_overrides({"sensor": {"quantize": False}})


def test_kernel_cache_depends_on_the_sma_source():
    from smajoint_mj.core import kernels

    assert kernels.compile_all()
    assert slaved.CACHE_TRACKS_SMA
    assert slaved._run._cache._cache_file._source_stamp == __import__("hashlib").sha256(
        Path(slaved.__file__).read_bytes() + Path(slaved.sma.__file__).read_bytes()).digest()


def test_tables_follow_mujoco_geometry():
    """Interpolated pulley slide and SMA length equal a direct solve of the force wire on the model."""
    p = JointParams()
    m = load_model(p, scene=False)
    d = mujoco.MjData(m)
    fw = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, "force_wire_1")
    sma = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, "sma_left")
    mujoco.mj_forward(m, d)
    fw_length = d.ten_length[fw]
    joints = slaved.SlavedJoints([p], 5e-4)
    rng = np.random.default_rng(0)
    for theta in rng.uniform(-1.7, 1.7, 8):
        joints.theta[0] = theta
        z_table = joints.pulley_slides()[0, 0]
        lo, hi = -0.01, 0.01  # bisection on the slide, independent of the table's Newton solve
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            d.qpos[:] = 0.0
            d.qpos[0], d.qpos[1] = theta, mid
            mujoco.mj_fwdPosition(m, d)
            lo, hi = (mid, hi) if d.ten_length[fw] > fw_length else (lo, mid)
        assert z_table == pytest.approx(0.5 * (lo + hi), abs=1e-12)  # measured 4e-17 m at most
        length, _, _ = slaved._hermite(joints.tables, 0, slaved.T_L, joints.joints[slaved.J_THETA0, 0],
                                       joints.joints[slaved.J_INV_H, 0], theta)
        assert length == pytest.approx(d.ten_length[sma], abs=1e-10)
    # the moment arm at theta = 0 is the model's transmission, 1.0109 mm/rad (not Eq. 11's 1.000)
    _, arm, _ = slaved._hermite(joints.tables, 0, slaved.T_L, joints.joints[slaved.J_THETA0, 0],
                                joints.joints[slaved.J_INV_H, 0], 0.0)
    assert abs(arm) == pytest.approx(transmission_m_per_rad(m), rel=1e-6)
    assert abs(arm) / 1e-3 == pytest.approx(1.0109, abs=5e-4)


def test_pulley_poses_and_telemetry_keys_follow_the_hinge():
    plant = SimPlant(JointParams())
    plant.joint.advance(2.0, 1.0, 0.0)
    t = plant.telemetry()
    assert t["qpos_hinge_rad"] == pytest.approx(plant.joint.theta_rad)
    k = 1.0109e-3  # the pulley drops (left) and rises (right) by the transmission times theta
    assert t["qpos_pulley_1_m"] == pytest.approx(-k * t["qpos_hinge_rad"], rel=0.01)
    assert t["qpos_pulley_2_m"] == pytest.approx(k * t["qpos_hinge_rad"], rel=0.01)
    assert plant.joint.data.time == pytest.approx(2.0)


@pytest.mark.slow
def test_open_loop_matches_full_model_at_fine_step():
    """Open loop, exact sensor: the slaved default within 0.1 deg RMS of the full model at 10 us.

    Measured (scripts/step_study.py): 0.019 deg at 0.5 ms (1 ms: 0.045; full model at 0.2 ms: 0.012).
    """
    ours = run_experiment("open-loop", SimPlant(exact(JointParams())), exact(JointParams()))
    ref = run_experiment("open-loop", SimPlant(exact(full(1e-5))), exact(full(1e-5)))
    err = rms(ours.recording["theta_true_deg"], ref.recording["theta_true_deg"])
    assert err < 0.05
    assert ours.metrics["peak_angle_deg"] == pytest.approx(ref.metrics["peak_angle_deg"], abs=0.05)


@pytest.mark.slow
def test_staircase_rmse_matches_full_model():
    """The 60 s staircase's RMSE within 0.05 deg of the full model's, at today's 0.2 ms and at 20 us.

    Measured: 2.764 (slaved, 0.5 ms) vs 2.763 (full, 0.2 ms) vs 2.773 deg (full, 10 us); the angle
    itself differs by 0.26 deg RMS: a relay-like race behind an 8-bit PWM (docs/simulation.md, step-size study).
    """
    ours = run_experiment("step", SimPlant(JointParams()), JointParams())
    today = run_experiment("step", SimPlant(full(2e-4)), full(2e-4))
    assert ours.metrics["rmse_deg"] == pytest.approx(today.metrics["rmse_deg"], abs=0.05)
    assert rms(ours.recording["theta_true_deg"], today.recording["theta_true_deg"]) < 0.6
    fine = run_experiment("step", SimPlant(full(2e-5)), full(2e-5))  # and at a fine step
    assert ours.metrics["rmse_deg"] == pytest.approx(fine.metrics["rmse_deg"], abs=0.05)


def test_a_slack_wire_pushes_nothing():
    """Both bundles slack (virtual stress below zero): no tension, the hinge only coasts on the damping."""
    j = SimJoint(JointParams())
    w = j.wires
    w.state.stress = -50e6  # slack by 50 MPa: the length change below keeps them slack
    w.omega[0] = 0.2
    j.run(400)  # 0.2 s
    assert np.all(w.tension == 0.0)
    # M omega' = -D omega (D = 2 b k^2; the pulleys' weights cancel): omega decays exponentially
    k, b, si = 1.0109e-3, 2.0, JointParams().si()
    inertia, damping = si.inertia + 2 * si.pulley_mass * k * k, 2 * b * k * k
    expected = 0.2 * inertia / damping * (1 - math.exp(-damping * 0.2 / inertia))
    assert j.theta_rad == pytest.approx(expected, rel=2e-3)


def test_slack_wire_on_heating_side_does_not_pull_back():
    """A slack right bundle: the left alone turns the joint; the right adds no force until taut again."""
    p = JointParams()
    a, b = SimJoint(p), SimJoint(p)
    b.wires.state.stress[1] = -1e9  # the right bundle far slack
    for j in (a, b):
        j.advance(1.0, 0.6, 0.0)
    assert b.wires.tension[1] == 0.0 and a.wires.tension[1] > 1.0
    assert b.theta_rad > a.theta_rad + 0.1  # with nothing resisting, the left turns it much further


def test_time_step_above_the_stable_limit_is_refused():
    limit = slaved.max_stable_timestep(JointParams())
    assert limit == pytest.approx(1.6 / slaved.mode_omega(JointParams()))
    assert 3.5e-3 < limit < 3.7e-3  # 1.6 / 444 rad/s for Table 2
    check_timestep(JointParams().with_overrides({"sim": {"timestep_s": 3.5e-3}}))
    bad = JointParams().with_overrides({"sim": {"timestep_s": 4e-3}})
    with pytest.raises(ParamError, match=r"above the stable limit 0\.0036 s of the slaved scheme"):
        SimJoint(bad)
    # the full scheme keeps its own limit, set by the movable pulley
    with pytest.raises(ParamError, match=r"stable limit 0\.000211 s of the full scheme"):
        SimJoint(full(5e-4))


def test_the_cli_stops_with_one_line_naming_the_limit(capsys):
    assert main(["step", "--duration", "0.1", "--set", "sim.timestep_s=0.005", "--no-figure"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "stable limit 0.0036 s" in err and "Traceback" not in err


@pytest.mark.parametrize("factor, diverges", [(1.9, False), (2.1, True)])
def test_the_limit_is_where_the_integrator_diverges(factor, diverges):
    """Both bundles hot (austenite, the stiffest): stable at omega dt = 1.9, runaway at 2.1.

    Measured max |theta| after a 1 rad/s kick: 0.22 deg at 1.9, 62 deg at 2.1 (100 deg at 2.3)."""
    p = JointParams()
    dt = factor / slaved.mode_omega(p)
    j = SimJoint(p, check=False)
    j.dt = j.wires.dt = dt
    j.set_drive(0.6, 0.6, True)
    j.run(round(6.0 / dt))
    assert np.all(j.state.xi < 1e-6)  # both austenite
    j.wires.omega[0] = 1.0
    peak = 0.0
    for _ in range(200):
        j.run(5)
        peak = max(peak, abs(math.degrees(j.theta_rad)))
    assert (peak > 10.0) == diverges, peak


FRESH_RUN = """
import json, sys
from smajoint_mj.sim import slaved
from smajoint_mj.sim.joint import SimJoint
j = SimJoint()
j.advance(0.5, 1.0, 0.0)
s = slaved._run.stats
print(json.dumps({"compiled": j.compiled, "signatures": len(slaved._run.signatures), "file": slaved.__file__,
                  "hits": sum(s.cache_hits.values()), "misses": sum(s.cache_misses.values()),
                  "qpos": j.data.qpos.tolist(), "state": j.state.array.tolist()}))
"""


def _fresh_venv(tmp_path: Path) -> Path:
    """A new virtual environment with a fresh copy of the package (no __pycache__), as after an
    install: the dependencies come from this interpreter's site-packages through a .pth file (no
    download), the package from the copy, so numba's cache starts empty."""
    src = tmp_path / "src"
    for pkg in ("smajoint_mj", "controllers", "models"):
        shutil.copytree(ROOT / pkg, src / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    python = venv / "bin" / "python"
    site = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          check=True, capture_output=True, text=True).stdout.strip()
    deps = [p for p in sys.path if p.endswith("site-packages")]
    Path(site, "smajoint_test.pth").write_text("\n".join([str(src), *deps]) + "\n")
    return python


@pytest.mark.slow
def test_fresh_venv_first_and_second_run_use_the_compiled_cache(tmp_path):
    """A fresh venv and copy of the package: the first run compiles and writes numba's cache, the
    second loads it; both run compiled and give the same trajectory."""
    python = _fresh_venv(tmp_path)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "PYTHON"))}
    env["SMAJOINT_KERNELS"] = "compiled"  # a 0.5 s run alone would stay in Python (core/kernels.py)
    runs = []
    for _ in range(2):
        r = subprocess.run([str(python), "-c", FRESH_RUN], capture_output=True, text=True, env=env,
                           cwd=tmp_path, timeout=300, check=False)
        assert r.returncode == 0, r.stderr
        runs.append(json.loads(r.stdout.strip().splitlines()[-1]))
    first, second = runs
    assert first["file"].startswith(str(tmp_path / "src"))  # really the fresh copy
    assert first["compiled"] and second["compiled"] and first["signatures"] == second["signatures"] == 1
    assert first["misses"] == 1 and first["hits"] == 0  # compiled, and written to the cache
    assert second["hits"] == 1 and second["misses"] == 0  # loaded from the cache: no compilation
    assert list((tmp_path / "src" / "smajoint_mj" / "sim" / "__pycache__").glob("slaved._run-*.nbi"))
    assert first["qpos"] == second["qpos"] and first["state"] == second["state"]
    assert first["qpos"][0] > 0.1  # it moved
    # the kernel inlines sma.py's step: an edit there must invalidate the cached kernel too
    sma_py = tmp_path / "src" / "smajoint_mj" / "core" / "sma.py"
    sma_py.write_text(sma_py.read_text() + "\n# edited\n")
    r = subprocess.run([str(python), "-c", FRESH_RUN], capture_output=True, text=True, env=env,
                       cwd=tmp_path, timeout=300, check=False)
    assert r.returncode == 0, r.stderr
    third = json.loads(r.stdout.strip().splitlines()[-1])
    assert third["misses"] == 1 and third["hits"] == 0 and third["qpos"] == first["qpos"]
