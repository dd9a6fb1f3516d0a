"""Mechanisms (docs/mechanisms.md): the description's checks, the one simulation path against the
joint's full scheme, the stable time step, and the two shipped mechanisms' physics."""
from __future__ import annotations

import math
import shutil
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from smajoint_mj.core.params import PRESETS, JointParams, ParamError
from smajoint_mj.core.sensor import Encoder
from smajoint_mj.experiments.paper import run_experiment
from smajoint_mj.sim.joint import full_max_stable_timestep
from smajoint_mj.sim.mechanism import (
    MechanismSim,
    find_mechanism,
    load_mechanism,
    load_model,
    max_stable_timestep,
    shipped_mechanisms,
)
from smajoint_mj.sim.mechanism_plant import MechanismPlant
from smajoint_mj.sim.plant import JointPlant, SimPlant, check_physics

# The paper joint's mechanism loads models/scene.xml as written, the full scheme the same file with
# every parameter-dependent value recomputed (sim/model.py): the file's sites are rounded to 1 um,
# so the two models differ by < 0.2 um and their runs by ~1e-11 deg. Allowed: 1e-6 deg.
SAME_RUN_DEG = 1e-6


def test_the_shipped_mechanisms_are_listed_and_found():
    assert set(shipped_mechanisms()) == {"paper_joint", "bias_spring", "finger"}
    folder = find_mechanism("finger")
    assert find_mechanism(str(folder)) == folder  # a folder by path
    with pytest.raises(ParamError, match="not a shipped mechanism"):
        find_mechanism("no_such_mechanism")


# --- the description's checks: one line naming the key ----------------------------------------
def _variant(tmp_path, name: str, edit) -> str:
    """A copy of shipped mechanism ``name`` whose mechanism.toml is ``edit(text)``."""
    folder = tmp_path / name
    shutil.copytree(find_mechanism(name), folder)
    toml = folder / "mechanism.toml"
    toml.write_text(edit(toml.read_text()))
    return str(folder)


@pytest.mark.parametrize("edit, message", [
    (lambda t: t.replace('tendon = "sma"', 'tendon = "sma_x"'), r"'bundle.wire.tendon' = 'sma_x' is not a tendon"),
    (lambda t: t.replace('tendon = "sma"\n', ''), r"'bundle.wire' has no 'tendon'"),
    (lambda t: t.replace("wires = 1", "wires = 1\nwire_count = 2"), r"unknown key 'bundle.wire.wire_count'"),
    (lambda t: t.replace("wires = 1", "wires = 0"), r"'bundle.wire.wires' = 0 must be >= 1"),
    (lambda t: t.replace("length_mm = 100.0", "length_mm = -1.0"), r"'bundle.wire.length_mm' = -1.0 must be > 0"),
    (lambda t: t.replace('material = "table2"', 'material = "steel"'), r"'bundle.wire.material' = 'steel' is not a material"),
    (lambda t: t + "\n[sensor]\nx = 1\n", r"unknown section \[sensor\]"),
    (lambda t: t.replace("supply_voltage_v = 2.0", "supply_volts = 2.0"), r"unknown key 'channel.pull.supply_volts'"),
    (lambda t: t.replace('mjcf_joint = "stroke"', 'mjcf_joint = "elbow"'), r"'joint.stroke.mjcf_joint' = 'elbow' is not a joint"),
    (lambda t: t.replace("encoder_range_mm", "encoder_range_deg"), r"'joint.stroke' is a slide in the MJCF: give its sensor's range as 'encoder_range_mm'"),
    (lambda t: t.replace('flexor = "pull"', 'flexor = "push"'), r"'joint.stroke.flexor' = 'push' is not a channel"),
    (lambda t: t.replace("timestep_s = 0.0005", "timestep_s = 0.002"), r"above the stable limit 0.000933 s"),
    (lambda t: t.replace('mjcf = "bias_spring.xml"', 'mjcf = "none.xml"'), r"'mechanism.mjcf' = 'none.xml': no such file"),
    (lambda t: t.replace('material = "table2"', 'material = "hot"') + '\n[material.hot]\naustenite_start_c = 120.0\n',
     r"bundle 'wire': 'wire.austenite_start_c' = 120.0 must be below"),
])
def test_a_wrong_description_is_one_line_naming_the_key(tmp_path, edit, message):
    folder = _variant(tmp_path, "bias_spring", edit)
    with pytest.raises(ParamError, match=message) as err:
        MechanismSim(load_mechanism(folder))
    assert "\n" not in str(err.value)


def test_a_channel_used_twice_and_a_channel_for_nothing_are_refused(tmp_path):
    twice = _variant(tmp_path, "finger", lambda t: t.replace('tendon = "flexor_pip"\nchannel = "pip"',
                                                           'tendon = "flexor_pip"\nchannel = "mcp"'))
    with pytest.raises(ParamError, match=r"'bundle.pip.channel' = 'mcp' is used twice \(also by bundle 'mcp'\)"):
        load_mechanism(twice)
    shutil.rmtree(tmp_path / "finger")
    spare = _variant(tmp_path, "finger", lambda t: t + '\n[channel.spare]\nsupply_voltage_v = 5.0\n')
    with pytest.raises(ParamError, match=r"'channel.spare' drives no bundle"):
        load_mechanism(spare)


def test_a_bundle_takes_its_material_from_a_preset_or_its_own_constants(tmp_path):
    own = _variant(tmp_path, "bias_spring", lambda t: t.replace('material = "table2"', 'material = "soft"')
                   + '\n[material.soft]\nbase = "fig8"\nyoung_martensite_gpa = 20.0\n')
    si = load_mechanism(own).bundles[0].si()
    assert si.eps_L == PRESETS["fig8"].wire.max_recoverable_strain  # from the base
    assert si.E_M == 20e9 and si.E_A == 78e9  # its own constant; the rest Table 2's
    assert si.n_wires == 1 and si.length == pytest.approx(0.1)


# --- the paper's joint through the mechanism path --------------------------------------------
def test_the_paper_joint_mechanism_has_the_joints_parameters_and_limit():
    mech = load_mechanism("paper_joint")
    full = PRESETS["full"]
    assert [b.si() for b in mech.bundles] == [full.si(), full.si()]
    model = load_model(mech)
    # the SMA tendon sees the movable pulley alone: the full scheme's own formula (Table 2: 0.211 ms)
    assert max_stable_timestep(model, mech) == pytest.approx(full_max_stable_timestep(full.si()), rel=1e-9)
    assert model.opt.timestep == full.sim.timestep_s


@pytest.mark.parametrize("experiment", ["open-loop", "single-step"])
def test_the_paper_joint_runs_as_the_full_scheme_does(experiment):
    """Open loop (Fig. 8's pulse) and a closed-loop step: the mechanism path, through the joint's
    own plant tick and through the mechanism plant, gives the full scheme's angles and wire state."""
    mech = load_mechanism("paper_joint")
    params = PRESETS["full"]
    reference = run_experiment(experiment, SimPlant(params), params).recording
    generic = JointPlant(MechanismSim(mech), Encoder(mech.joints[0].sensor), 255, mech.control.actuation_delay_s,
                         check=lambda s: check_physics(s.data))
    for plant in (generic, MechanismPlant(MechanismSim(mech))):
        rec = run_experiment(experiment, plant, mech.joint_params()).recording
        assert len(rec) == len(reference) and not rec.interrupted
        np.testing.assert_allclose(rec["theta_true_deg"], reference["theta_true_deg"], rtol=0, atol=SAME_RUN_DEG)
        np.testing.assert_array_equal(rec["theta_deg"], reference["theta_deg"])  # the same ADC counts
        np.testing.assert_array_equal(rec["duty_left"], reference["duty_left"])
        for key in ("temp_left_c", "temp_right_c", "xi_left", "stress_left_mpa", "tension_right_n"):
            np.testing.assert_allclose(rec[key], reference[key], rtol=1e-9, atol=1e-9)
    assert np.max(reference["theta_true_deg"]) > 5  # the run moved the joint


# --- the bias-spring actuator --------------------------------------------------------------
def _spring(model, name="stroke"):
    j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
    return float(model.jnt_stiffness[j]), float(model.qpos_spring[model.jnt_qposadr[j]])


def test_the_bias_spring_stroke_matches_the_hand_computation():
    """Heated through its whole transformation and cooled back, the slide moves by the stroke of
    the wire's constitutive law (core/sma.py, Eq. 1-5) against the spring.

    Quasi-static, the spring sets the wire's stress: n A sigma = k (q - q_ref) and eps = eps_0 - q / l,
    so d eps = -d sigma / K' with K' = k l / (n A). The rate law d sigma = E(xi) (d eps - eps_L d xi),
    E(xi) = E_A + xi (E_M - E_A) (Eq. 2), then gives d sigma = -eps_L K' E / (K' + E) d xi; from
    xi = 1 to 0: Delta sigma = eps_L K' [1 - K' / (E_M - E_A) ln((K' + E_M) / (K' + E_A))], a stroke
    Delta q = n A Delta sigma / k."""
    mech = load_mechanism("bias_spring")
    sim = MechanismSim(mech)
    si = mech.bundles[0].si()
    k, q_ref = _spring(sim.model)
    n_area = si.n_wires * si.area
    assert -k * q_ref == pytest.approx(n_area * si.prestress, rel=1e-12)  # the spring's preload holds the wire at rest
    sim.advance(1.0, [0.0])
    q_cold = float(sim.positions()[0])
    assert abs(q_cold) < 1e-6

    sim.advance(30.0, [0.675])  # ~160 C, past A_f + sigma / C_A (~105 C): all austenite
    assert sim.telemetry()["xi_wire"] == 0.0
    q_hot = float(sim.positions()[0])
    kp = k * si.length / n_area
    d_sigma = si.eps_L * kp * (1 - kp / (si.E_M - si.E_A) * math.log((kp + si.E_M) / (kp + si.E_A)))
    stroke = n_area * d_sigma / k
    assert stroke == pytest.approx(1.97e-3, rel=0.01)  # just under eps_L l = 2 mm: the spring yields little
    assert q_hot - q_cold == pytest.approx(stroke, rel=2e-3)
    assert sim.telemetry()["stress_wire_mpa"] * 1e6 == pytest.approx(si.prestress + d_sigma, rel=1e-3)

    sim.advance(40.0, [0.0])  # cooled below M_f: martensite again, the spring stretches it back
    assert sim.telemetry()["xi_wire"] == 1.0
    assert float(sim.positions()[0]) == pytest.approx(q_cold, abs=stroke * 2e-3)


def test_the_bias_spring_runs_open_loop_through_the_plant():
    mech = load_mechanism("bias_spring")
    rec = run_experiment("open-loop", MechanismPlant(MechanismSim(mech)), mech.joint_params()).recording
    # a slide reads in mm where a hinge reads in degrees; the 50 mm pot's count is 0.049 mm
    assert 1.5 < np.max(rec["theta_deg"]) < 2.0
    assert abs(rec["theta_deg"][-1]) < 0.1 and "temp_wire_c" in rec.columns


# --- the finger ---------------------------------------------------------------------------
def test_the_finger_is_stable_at_its_time_step_and_rests_straight():
    mech = load_mechanism("finger")
    sim = MechanismSim(mech)
    limit = max_stable_timestep(sim.model, mech)
    assert sim.dt <= limit < 2 * sim.dt  # the step is inside its limit, not far below it
    sim.advance(2.0, [0.0, 0.0, 0.0])
    assert np.all(np.abs(sim.positions()) < 1e-5)  # each spring's preload balances its tendons' pre-tension
    sim.advance(3.0, [1.0, 1.0, 1.0])  # everything at full power: flexed, not diverged
    q = sim.positions()
    assert np.all(np.isfinite(q)) and np.all(q > 0.1) and np.all(q <= 1.6 + 1e-3)
    check_physics(sim.data)


def _flexion(channel: int, seconds: float = 4.0) -> np.ndarray:
    sim = MechanismSim(load_mechanism("finger"))
    duties = [0.0, 0.0, 0.0]
    duties[channel] = 0.675  # ~160 C held (the supply's 20 V/m: models/finger/README.md)
    sim.advance(seconds, duties)
    return np.degrees(sim.positions())


def test_heating_a_flexor_flexes_the_joints_it_crosses():
    """flexor_dip crosses all three joints: all flex. flexor_mcp crosses the MCP only: it flexes,
    and the other two extend a little (their own flexors, cold, are slackened by the MCP's flexion
    and their preloaded springs win). flexor_pip flexes MCP and PIP."""
    mcp, pip, dip = _flexion(2)
    assert dip > 15 and pip > 5 and mcp > 1  # the distal tendon flexes most where the springs are softest
    assert dip > pip > mcp
    mcp, pip, dip = _flexion(0)
    assert mcp > 20 and pip < 0 and dip < 0
    mcp, pip, dip = _flexion(1)
    assert pip > 15 and mcp > 5 and dip < 0


def test_the_finger_tendons_shorten_by_the_wrap_radius_per_radian_of_the_joints_they_cross():
    model = load_model(load_mechanism("finger"))
    data = mujoco.MjData(model)
    r = 0.005  # the wrap cylinders' radius

    def lengths(q):
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
        return {n: data.ten_length[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TENDON, n)]
                for n in ("flexor_mcp", "flexor_pip", "flexor_dip")}

    base, bent = lengths([0, 0, 0]), lengths([0.3, 0.2, 0.4])  # inside the wrap (< ~49 deg per joint)
    assert base["flexor_mcp"] - bent["flexor_mcp"] == pytest.approx(r * 0.3, rel=1e-6)
    assert base["flexor_pip"] - bent["flexor_pip"] == pytest.approx(r * 0.5, rel=1e-6)
    assert base["flexor_dip"] - bent["flexor_dip"] == pytest.approx(r * 0.9, rel=1e-6)


def test_the_finger_steps_joint_by_joint_through_the_plant():
    """Three joints, one controller each: the plant reads three angles and writes three duties."""
    from smajoint_mj.experiments.loop import run_loop

    mech = load_mechanism("finger")
    plant = MechanismPlant(MechanismSim(mech))

    class Bang:  # heat a joint while it is below 20 deg
        def update(self, ref, theta_deg, dt):
            return np.where(theta_deg < ref, 0.8, 0.0), 0.0

        def terms(self):
            return {}

    rec = run_loop(plant, Bang(), lambda t: 20.0, 6.0, mech.control.period_s)
    assert rec["theta_deg"].shape == (601, 3) and not rec.interrupted
    final = rec["theta_deg"][-100:]
    assert np.all(np.abs(final.mean(axis=0) - 20.0) < 5.0)  # each joint held near its reference


# --- the command line ------------------------------------------------------------------------
def smajoint(*args):
    return subprocess.run([sys.executable, "-m", "smajoint_mj", *args], capture_output=True, text=True, timeout=300)


def test_the_command_line_lists_and_runs_a_mechanism(tmp_path):
    out = smajoint("mechanisms")
    assert out.returncode == 0 and [line.split()[0] for line in out.stdout.splitlines()] == [
        "bias_spring", "finger", "paper_joint"]
    out = smajoint("open-loop", "--mechanism", "finger", "--channel", "dip", "--duration", "3", "--no-figure",
                   "--out", str(tmp_path / "run"))
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "run" / "open-loop.csv").is_file() and (tmp_path / "run" / "summary.json").is_file()
    for bad, message in ((("--channel", "thumb"), "not a channel of finger"),
                         (("--set", "wire.length_mm=90"), "mechanism.toml")):
        out = smajoint("open-loop", "--mechanism", "finger", *bad, "--out", str(tmp_path / "bad"))
        assert out.returncode == 2 and message in out.stderr and len(out.stderr.strip().splitlines()) == 1
    out = smajoint("open-loop", "--channel", "left", "--out", str(tmp_path / "bad"))
    assert out.returncode == 2 and "only with --mechanism" in out.stderr


def test_joint_params_of_a_mechanism_are_a_whole_parameter_set():
    p = load_mechanism("bias_spring").joint_params()
    assert isinstance(p, JointParams) and p.wire.wires_per_side == 1 and p.sensor.encoder_range_deg == 50.0
