"""Every tool on any mechanism (docs/mechanisms.md): the experiments with a controller per joint,
their columns and figure, batched variants, sweeps, identification, the gymnasium env, the rerun
scene; and a fourth mechanism written from the docs' format alone, run through each of them."""
from __future__ import annotations

import csv
import json
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import smajoint_mj.envs  # noqa: F401  (registers the mechanisms' ids)
from smajoint_mj.core.params import ParamError
from smajoint_mj.experiments.mechanism import joint_reference, run_mechanism, run_mechanism_batch
from smajoint_mj.experiments.paper import STEP_LEVELS_DEG, STEP_PERIOD_S, RunOptions
from smajoint_mj.sim.mechanism import MechanismSim, load_mechanism


def smajoint(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "smajoint_mj", *args], capture_output=True, text=True,
                          timeout=600, cwd=cwd)


def read_csv(path):
    with open(path) as f:
        rows = list(csv.reader(f))
    return rows[0], np.array(rows[1:], float)


# --- the description's overrides (a sweep's, a fit's) ----------------------------------------
def test_overrides_go_over_the_file_and_are_checked_as_it_is():
    finger = load_mechanism("finger")
    longer = finger.with_overrides({"bundle.mcp.length_mm": 250.0, "bundle.pip.max_recoverable_strain": 0.03})
    assert longer.bundles[0].si().length == pytest.approx(0.25) and finger.bundles[0].si().length == pytest.approx(0.2)
    assert longer.bundles[1].si().eps_L == 0.03 and longer.bundles[2].si().eps_L == 0.02  # per bundle
    for key, value, message in (("bundle.thumb.length_mm", 1.0, r"no \[bundle.thumb\]"),
                                ("bundle.mcp.length_mm", -1.0, r"'bundle.mcp.length_mm' = -1.0 must be > 0"),
                                ("bundle.mcp.wire_count", 2, r"unknown key 'bundle.mcp.wire_count'"),
                                ("length_mm", 1.0, r"not SECTION.NAME.KEY")):
        with pytest.raises(ParamError, match=message) as err:
            finger.with_overrides({key: value}, origin="--vary")
        assert "\n" not in str(err.value) and "--vary" in str(err.value)


# --- the experiments on a mechanism ----------------------------------------------------------
def test_the_reference_is_the_papers_moved_onto_each_joints_span():
    finger, paper = load_mechanism("finger"), load_mechanism("paper_joint")
    one_way = joint_reference("step", RunOptions(), list(finger.joints))  # springs extend: [0, 30 deg]
    both_ways = joint_reference("step", RunOptions(), list(paper.joints))  # antagonistic: the paper's own
    for k, level in enumerate(STEP_LEVELS_DEG):
        t = (k + 0.5) * STEP_PERIOD_S
        assert both_ways(t) == level
        np.testing.assert_allclose(one_way(t), (level + 30.0) / 2.0)


def test_the_finger_tracks_a_step_on_each_joint_with_its_default_controllers():
    """The staircase on all three joints at once, one PI each: every hold ends within 2.5 deg of its level
    (P control with a small integral: offsets like Fig. 9's), and every joint follows its own reference."""
    run = run_mechanism("step", load_mechanism("finger"), duration=30.0)
    c = run.recording.columns
    assert not run.recording.interrupted and run.meta["joints"] == ["mcp", "pip", "dip"]
    for joint in ("mcp", "pip", "dip"):
        ends = np.flatnonzero(np.isclose(np.mod(c["time_s"] + 0.01, STEP_PERIOD_S), 0.0, atol=1e-6))
        err = c[f"theta_ref_{joint}_deg"][ends] - c[f"theta_{joint}_deg"][ends]
        assert np.all(np.abs(err) < 2.5), (joint, err)
        assert run.metrics[f"{joint}.rmse_after_start_deg"] < 3.0
    assert run.metrics["peak_wire_temp_c"] < 110.0  # holds below A_f plus its stress shift
    assert "rmse_deg" not in run.metrics  # every metric is a joint's


def test_a_slides_columns_and_metrics_are_in_mm(tmp_path):
    run = run_mechanism("step", load_mechanism("bias_spring"), duration=10.0)
    names = set(run.recording.columns)
    assert {"position_stroke_mm", "position_ref_stroke_mm", "error_stroke_mm", "duty_pull", "temp_wire_c"} <= names
    assert not any(n.startswith("theta") for n in names) and "rmse_mm" in run.metrics
    ref, pos = run.recording["position_ref_stroke_mm"], run.recording["position_stroke_mm"]
    assert ref.max() <= 1.5 + 1e-12 and abs(pos[-2] - ref[-2]) < 0.2  # within its 1.5 mm span, tracked


def test_batched_variants_move_exactly_as_each_alone():
    finger = load_mechanism("finger")
    variants = [finger.with_overrides({"bundle.pip.length_mm": v, "channel.dip.supply_voltage_v": u})
                for v, u in ((250.0, 9.0), (320.0, 8.0), (300.0, 9.5))]
    for name in ("step", "open-loop"):
        batch = run_mechanism_batch(name, variants, duration=4.0)
        for v, b in zip(variants, batch):
            alone = run_mechanism(name, v, duration=4.0)
            assert b.metrics.keys() == alone.metrics.keys()
            for k in alone.metrics:
                assert b.metrics[k] == alone.metrics[k] or (np.isnan(b.metrics[k]) and np.isnan(alone.metrics[k])), k
        if name == "step":  # the variants differ (open loop heats the MCP flexor: they differ there by < a count)
            assert batch[0].metrics != batch[1].metrics


@pytest.mark.parametrize("mechanism, experiment, options", [
    ("finger", "step", {}), ("finger", "sine", {"freq": 0.2, "joints": ["pip", "dip"]}),
    ("bias_spring", "sine", {"freq": 0.2}), ("paper_joint", "step", {}),
    ("finger", "step", {"controller": "pi", "gains": {"kp": 5.0}}),  # the guard caps every joint's duty
    ("bias_spring", "step", {"guard": False})])
def test_the_compiled_tick_gives_the_python_ticks_numbers_bit_for_bit(mechanism, experiment, options):
    """sim/mechanism_loop.py against run_loop's tick: every column of the recording, every metric."""
    mech = load_mechanism(mechanism)
    fast = run_mechanism(experiment, mech, duration=12.0, **options)
    slow = run_mechanism(experiment, mech, duration=12.0, accelerate=False, **options)
    assert list(fast.recording.columns) == list(slow.recording.columns)
    for name, col in slow.recording.columns.items():
        np.testing.assert_array_equal(fast.recording.columns[name], col, err_msg=name)
    assert fast.metrics == slow.metrics
    if options.get("gains"):  # the guard acted, on the compiled tick as on the Python one
        assert fast.meta["guard"]["guard_active_s"] > 1.0


def test_a_registry_controller_runs_on_every_joint_with_its_gains_per_degree():
    """--controller NAME on a mechanism: the registry's controller on every joint, its gains (per degree
    of the paper's reference) over each joint's span. The experiment's own PI named explicitly with the
    experiment's gains is the default run, bit for bit; the signed PI holds every joint of the finger."""
    from smajoint_mj.experiments.paper import EXPERIMENTS

    finger = load_mechanism("finger")
    default = run_mechanism("step", finger, duration=6.0)
    named = run_mechanism("step", finger, duration=6.0, controller="pi", gains=dict(EXPERIMENTS["step"].gains))
    for name, col in default.recording.columns.items():
        np.testing.assert_array_equal(named.recording.columns[name], col, err_msg=name)
    signed = run_mechanism("step", finger, duration=10.0, controller="signed-pi")
    c = signed.recording.columns
    assert signed.meta["controller"] == "signed-pi" and "p_left_mcp" not in c
    ends = np.flatnonzero(np.isclose(np.mod(c["time_s"] + 0.01, STEP_PERIOD_S), 0.0, atol=1e-6))
    for joint in ("mcp", "pip", "dip"):
        err = c[f"theta_ref_{joint}_deg"][ends] - c[f"theta_{joint}_deg"][ends]
        assert np.all(np.abs(err) < 2.0), (joint, err)
    # a span of 1.5 mm for the paper's 60 deg: the slide's gains are 40x the paper's per degree
    from smajoint_mj.experiments.mechanism import joint_controller

    pi = joint_controller("step", list(load_mechanism("bias_spring").joints), RunOptions(), controller="pi",
                          gains={"kp": 0.5, "ki": 0.01})
    assert pi.left.kp == pytest.approx(0.5 * 40.0) and pi.left.ki == pytest.approx(0.01 * 40.0)


def test_the_thermal_guard_holds_every_bundle_below_its_limit():
    """A PI with 40x the step's gain (Section 4.3's kP = 0.125): without the guard the distal flexor (the one that takes up every
    joint's flexion) passes 200 C; with it (on by default) every bundle's true temperature stays below the
    limit, each capped on its own estimate: the distal flexor's duty is cut, the two others never are."""
    finger = load_mechanism("finger")
    hot = {"controller": "pi", "gains": {"kp": 5.0, "ki": 1.0}}
    off = run_mechanism("step", finger, duration=15.0, guard=False, **hot)
    on = run_mechanism("step", finger, duration=15.0, **hot)
    assert off.recording["temp_dip_c"].max() > 200.0 and not off.meta["guard"]["on"]
    limit = finger.control.wire_limit_c
    assert on.meta["guard"]["on"] and on.meta["guard"]["limit_c"] == limit == 120.0
    assert on.metrics["peak_wire_temp_c"] <= limit and on.meta["guard"]["over_limit"] == 0.0
    assert on.meta["guard"]["guard_active_s"] > 1.0
    c = on.recording.columns
    for bundle in ("mcp", "pip", "dip"):  # each bundle's own estimate, cap and true temperature
        assert c[f"temp_{bundle}_c"].max() <= limit
        assert c[f"t_guard_{bundle}_c"].max() <= limit + 1e-9
        assert np.all(c[f"duty_{bundle}"] <= c[f"guard_cap_{bundle}"] + 1e-12)
    assert (c["guard_cut_dip"] > 0).any() and not (c["guard_cut_mcp"] > 0).any() and not (c["guard_cut_pip"] > 0).any()


def test_the_shipped_pulses_heat_each_wire_through_its_transformation_not_past_the_ceiling():
    """Fig. 8's pulse (full duty for 2 s) on every channel of the shipped mechanisms, guard off: each wire
    ends the pulse past A_f (98 C, Table 2) plus its stress shift and below the 150 C ceiling over which NiTi
    loses its trained stroke (models/*/README.md: each channel's supply is set so); with the guard (the
    default) it stays at its 120 C limit, and the slide still makes its whole stroke."""
    from smajoint_mj.experiments.paper import WIRE_TEMP_CEILING_C

    for name in ("bias_spring", "finger"):
        mech = load_mechanism(name)
        for channel, bundle in zip(mech.channels, mech.bundles):
            run = run_mechanism("open-loop", mech, channel=channel, duration=3.0, guard=False)
            peak = run.recording[f"temp_{bundle.name}_c"].max()
            assert 140.0 < peak < WIRE_TEMP_CEILING_C, (name, channel, peak)
    guarded = run_mechanism("open-loop", load_mechanism("bias_spring"), duration=3.0)
    assert guarded.metrics["peak_wire_temp_c"] <= 120.0
    assert guarded.metrics["peak_angle_mm"] > 1.8  # of the 1.97 mm a whole transformation gives (README.md)


def test_the_excitation_heats_each_channel_as_it_heats_the_paper_joint():
    """The program's duties on a channel are scaled so that its wire heats at the paper joint's rate
    (controllers/excitation.py's design): on the paper joint itself they are the program's own."""
    from smajoint_mj.experiments.mechanism import excite_scale, heating_rate

    paper = load_mechanism("paper_joint")
    np.testing.assert_array_equal(excite_scale(list(paper.joints), [paper]), [[1.0, 1.0]])
    finger = load_mechanism("finger")
    scale = excite_scale(list(finger.joints), [finger])
    assert scale.shape == (3, 2) and np.all(scale[:, 1] == 0.0)  # no extensors
    for (k, _), bundle in zip(scale, finger.bundles):  # Eq. 19: the rate goes with the duty's square
        assert heating_rate(bundle.params) * k**2 == pytest.approx(heating_rate(paper.bundles[0].params), rel=1e-12)
    np.testing.assert_allclose(scale[:, 0], 28.125 / 20.0)  # 4.5 V over 2 x 80 mm against 20 V/m


def test_the_compiled_tick_runs_batched_variants_as_the_python_tick_does():
    finger = load_mechanism("finger")
    variants = [finger.with_overrides({"bundle.pip.length_mm": v}) for v in (250.0, 350.0)]
    fast = run_mechanism_batch("sine", variants, duration=6.0, freq=0.25)
    slow = run_mechanism_batch("sine", variants, duration=6.0, freq=0.25, accelerate=False)
    for a, b in zip(fast, slow):
        for name, col in b.recording.columns.items():
            np.testing.assert_array_equal(a.recording.columns[name], col, err_msg=name)


def test_a_mechanisms_figure_has_a_panel_per_joint():
    from smajoint_mj.io.figures import _plot_mechanism

    run = run_mechanism("sine", load_mechanism("finger"), duration=2.0, freq=0.5)
    fig = _plot_mechanism(run)
    labels = [ax.get_ylabel() for ax in fig.axes]
    assert labels[:3] == ["mcp (deg)", "pip (deg)", "dip (deg)"] and "duty cycle" in labels
    assert "martensite fraction ξ" in labels  # the bundles' panel, with its twin axis


def test_the_excitation_plays_a_program_on_every_channel():
    run = run_mechanism("excite", load_mechanism("finger"), duration=60.0, seed=3)
    for channel in ("mcp", "pip", "dip"):
        assert (run.recording[f"duty_{channel}"] > 0).mean() > 0.02, channel
    for j in ("mcp", "pip", "dip"):  # every joint moves (the coupled tendons move the others too)
        assert run.metrics[f"{j}.angle_max_deg"] - run.metrics[f"{j}.angle_min_deg"] > 3.0, j


# --- the gymnasium env and the rerun scene -----------------------------------------------------
def test_an_env_per_shipped_mechanism_with_a_duty_per_channel():
    from gymnasium.utils.env_checker import check_env

    for env_id, channels, joints in (("smajoint/Finger-v0", 3, 3), ("smajoint/BiasSpring-v0", 1, 1),
                                     ("smajoint/PaperJoint-v0", 2, 1)):
        env = gym.make(env_id, reference="step", episode_s=1.0)
        assert env.action_space.shape == (channels,) and env.observation_space.shape == (2 * joints,)
        check_env(env.unwrapped, skip_render_check=True)
    env = gym.make("smajoint/Finger-v0", reference="step", episode_s=3.0)
    obs, _ = env.reset(seed=0)
    for _ in range(100):  # heat the distal flexor alone: it flexes every joint it crosses (the MJCF's routing)
        obs, r, term, trunc, info = env.step(np.array([0.0, 0.0, 1.0], np.float32))
    assert np.all(obs[:3] > 5.0) and obs[2] > obs[1] > obs[0] and not term and r < 0
    while not term:  # held at full duty, the wire passes the safety limit: the episode ends, at a cost
        obs, r, term, trunc, info = env.step(np.array([0.0, 0.0, 1.0], np.float32))
    assert info["temps_c"][2] > 150.0 and r < -100.0


def test_the_rerun_scene_follows_the_fingers_tendons_over_its_wrap_cylinders():
    from smajoint_mj.io.rerun.scene import MjcfScene
    from smajoint_mj.sim.mechanism import load_model

    model = load_model(load_mechanism("finger"))
    scene = MjcfScene(model)
    assert len(scene.spatial_tendons) == 3
    for flexion in (0.0, 0.4, 1.2):
        q = model.qpos0.copy()
        q[:3] = flexion
        scene.set_qpos(q)
        for t in scene.spatial_tendons:
            strips = scene.tendon_strips(t)
            length = sum(np.linalg.norm(np.diff(s, axis=0), axis=1).sum() for s in strips)
            assert length == pytest.approx(scene.data.ten_length[t], rel=1e-3), model.tendon(t).name


# --- the command line on a fourth mechanism, written from the docs alone ---------------------
LEVER_XML = """<mujoco model="lever">
  <compiler autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast"><flag contact="disable"/></option>
  <worldbody>
    <site name="anchor" pos="-0.05 0.01 0"/>
    <body name="arm">
      <inertial pos="0.02 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
      <joint name="pivot" type="hinge" axis="0 0 1" range="-1 1" stiffness="0.05" springref="-0.151"
             damping="0.001"/>
      <geom type="capsule" fromto="0 0 0 0.04 0 0" size="0.003" contype="0" conaffinity="0" density="0"/>
      <site name="insert" pos="0 0.01 0"/>
    </body>
  </worldbody>
  <tendon>
    <spatial name="sma" damping="2"><site site="anchor"/><site site="insert"/></spatial>
  </tendon>
</mujoco>
"""
# the docs' format (docs/mechanisms.md), nothing else: one bundle on the tendon, a spring returns the lever
LEVER_TOML = """[mechanism]
summary = "one wire turning a lever against its spring"
mjcf = "lever.xml"
control_period_s = 0.01

[channel.heat]
supply_voltage_v = 4.5

[fan.fan]
ambient_c = 20.0

[bundle.wire]
tendon = "sma"
channel = "heat"
fan = "fan"
material = "table2"
wires = 1
diameter_mm = 0.31
length_mm = 100.0
prestress_mpa = 10.0
initial_strain = 0.02

[joint.lever]
mjcf_joint = "pivot"
flexor = "heat"
encoder_range_deg = 360.0
reference_span_deg = 6.0
"""


@pytest.fixture(scope="module")
def lever(tmp_path_factory):
    folder = tmp_path_factory.mktemp("mechanisms") / "lever"
    folder.mkdir()
    (folder / "lever.xml").write_text(LEVER_XML)
    (folder / "mechanism.toml").write_text(LEVER_TOML)
    return folder


def test_a_fourth_mechanism_from_the_docs_runs_every_tool(lever, tmp_path):
    """Open loop, step, sine, a sweep, an identification and the env on a folder of two files."""
    out = smajoint("open-loop", "--mechanism", str(lever), "--duration", "6", "--out", str(tmp_path / "ol"))
    assert out.returncode == 0, out.stderr
    assert "paper" not in out.stdout  # nothing of the paper's numbers beside a mechanism's
    header, ol = read_csv(tmp_path / "ol" / "open-loop.csv")
    peak = ol[:, header.index("theta_lever_deg")].max()
    assert 5.0 < peak < 2 * 100.0 * 0.02 / 10.0 * 180 / np.pi  # it turns, by less than eps_L l / r
    assert (tmp_path / "ol" / "open-loop.png").is_file()

    for name, extra in (("step", ["--duration", "20"]), ("sine", ["--freq", "0.2", "--duration", "10"])):
        out = smajoint(name, "--mechanism", str(lever), *extra, "--no-figure", "--out", str(tmp_path / name))
        assert out.returncode == 0, out.stderr
        summary = json.loads((tmp_path / name / "summary.json").read_text())
        assert summary["paper"] == {} and summary["meta"]["mechanism"] == "lever"
        assert summary["metrics"]["rmse_after_start_deg"] < 1.0, summary["metrics"]

    out = smajoint("sweep", "open-loop", "--mechanism", str(lever), "--vary", "bundle.wire.length_mm=60,100,140",
                   "--duration", "6", "--jobs", "1", "--out", str(tmp_path / "sweep"))
    assert out.returncode == 0, out.stderr
    header, sweep = read_csv_sweep(tmp_path / "sweep" / "sweep.csv")
    peaks = [float(r[header.index("peak_angle_deg")]) for r in sweep]
    assert peaks[0] < peaks[1] < peaks[2]  # a longer wire: a longer stroke (Eq. 12)

    # a "measured" run: the same lever whose wire recovers 2.4 %, identified from the nominal one
    measured = tmp_path / "measured"
    measured.mkdir()
    (measured / "lever.xml").write_text(LEVER_XML)
    (measured / "mechanism.toml").write_text(LEVER_TOML.replace("initial_strain = 0.02",
                                                                "initial_strain = 0.02\nmax_recoverable_strain = 0.024"))
    out = smajoint("excite", "--mechanism", str(measured), "--duration", "20", "--no-figure", "--out",
                   str(tmp_path / "excite"))
    assert out.returncode == 0, out.stderr
    out = smajoint("identify", "--mechanism", str(lever), str(tmp_path / "excite" / "excite.csv"), "--fit",
                   "bundle.wire.max_recoverable_strain", "--max-evals", "6", "--jobs", "1", "--no-figure",
                   "--out", str(tmp_path / "identify"))
    assert out.returncode in (0, 1), out.stderr
    report = json.loads((tmp_path / "identify" / "identify.json").read_text())
    fitted = report["parameters"][0]
    assert fitted["key"] == "bundle.wire.max_recoverable_strain" and fitted["fitted"] == pytest.approx(0.024, rel=0.03)
    again = load_mechanism(tmp_path / "identify" / "fitted")  # the fitted folder is a mechanism
    assert again.bundles[0].si().eps_L == pytest.approx(fitted["fitted"])

    env = gym.make("smajoint/Mechanism-v0", mechanism=str(lever), reference="sine-0.5", episode_s=2.0)
    obs, _ = env.reset(seed=0)
    assert env.action_space.shape == (1,) and obs.shape == (2,)
    steps, done = 0, False
    while not done:
        obs, r, term, trunc, _ = env.step(np.array([0.4], np.float32))
        steps, done = steps + 1, term or trunc
    assert steps == 200 and obs[0] > 1.0


def read_csv_sweep(path):
    with open(path) as f:
        rows = list(csv.reader(f))
    return rows[0], rows[1:]


def test_a_mechanisms_mistakes_are_one_line(lever, tmp_path):
    for args, message in (
            (["step", "--mechanism", str(lever), "--joint", "knee"], "not a measured joint of lever"),
            (["step", "--mechanism", str(lever), "--controller", "cascade"], "'cascade' is model-based"),
            (["step", "--mechanism", str(lever), "--controller", "pulse"], "'pulse' is an open-loop controller"),
            (["step", "--mechanism", str(lever), "--warmup", "1"], "--warmup"),
            (["hil", "--emulate", "step", "--mechanism", "finger"], "the UNO firmware drives 2 (D9, D10)"),
            (["hil", "--emulate", "step", "--mechanism", "bias_spring", "--onboard"], "the PC runs the controller"),
            (["step", "--mechanism", str(lever), "--fault", "stuck"], "not on a mechanism yet"),
            (["sweep", "step", "--mechanism", str(lever), "--vary", "bundle.rope.length_mm=1,2"], "no [bundle.rope]"),
            (["sweep", "step", "--mechanism", str(lever), "--vary", "bundle.wire.length_mm=5,10"], "stable only below"),
            (["identify", "--mechanism", str(lever), "--fit", "wire.length_mm", str(lever / "lever.xml")],
             "not SECTION.NAME.KEY")):
        out = smajoint(*args, "--out", str(tmp_path / "bad"))
        assert out.returncode == 2 and message in out.stderr, (args, out.stderr)
        assert len(out.stderr.strip().splitlines()) == 1


def test_variants_of_a_mechanism_step_together_only_if_they_share_its_mjcf(lever):
    other = load_mechanism("bias_spring")
    with pytest.raises(ParamError, match="step together"):
        MechanismSim([load_mechanism(lever), other])
