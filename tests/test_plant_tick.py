"""One plant tick for one joint and for N: the batched plant at N = 1 is the single plant, tick by tick;
batched runs carry the single run's columns; the identification replay is the loop on that plant;
the environments step through it; both stepping schemes are the declared wire-drive surface."""
from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.open_loop import RecordedDuties
from controllers.pi import AntagonisticPI
from smajoint_mj.core.params import JointParams
from smajoint_mj.core.plant import Plant, quantize_duty
from smajoint_mj.core.sensor import Encoder
from smajoint_mj.envs.env import JointEnv
from smajoint_mj.experiments.batch import run_batch
from smajoint_mj.experiments.loop import run_loop
from smajoint_mj.experiments.paper import run_experiment
from smajoint_mj.sim.batch import BatchJoint
from smajoint_mj.sim.drive import WireBundles, WireDrive
from smajoint_mj.sim.joint import SimJoint
from smajoint_mj.sim.plant import BatchPlant, SimPlant
from smajoint_mj.studies.identify.logs import Log
from smajoint_mj.studies.identify.replay import replay_chunk

FULL = {"sim": {"scheme": "full", "timestep_s": 2e-4}}


def _drive(plants, ticks: int, period: float):
    """Drive every plant with the paper's PI on its own measurement; yield each tick's readings."""
    pis = [AntagonisticPI(0.125, 0.0004) for _ in plants]
    for k in range(ticks):
        t = k * period
        out = []
        for plant, pi in zip(plants, pis):
            plant.wait_until(t)
            s = plant.read()
            ref = 10.0 if t < 1.0 else -10.0
            left, right = pi.update(ref, math.degrees(float(np.asarray(s.theta_rad).reshape(-1)[0])), period)
            plant.write(left, right, t < 1.5)
            out.append((s, plant.joint.wires.duty.copy(), plant.telemetry()))
        yield out


@pytest.mark.parametrize("overrides, exact", [({}, True), ({"control": {"actuation_delay_s": 0.0}}, True),
                                              (FULL, False)])
def test_batched_plant_of_one_is_the_single_plant_tick_by_tick(overrides, exact):
    p = JointParams().with_overrides(overrides) if overrides else JointParams()
    single, batch = SimPlant(p), BatchPlant([p])
    assert isinstance(single, Plant) and isinstance(batch, Plant)
    moved = 0.0
    for (s1, d1, tel1), (sb, db, telb) in _drive([single, batch], 200, p.control.period_s):
        assert isinstance(s1.theta_rad, float) and isinstance(sb.theta_rad, np.ndarray)  # scalars out for one
        assert sb.time_s == pytest.approx(s1.time_s, abs=1e-12)
        assert set(telb) == set(tel1)
        got = [sb.theta_rad[0], *db, *(telb[k][0] for k in tel1)]
        want = [s1.theta_rad, *d1, *tel1.values()]
        if exact:  # the slaved scheme: the same kernel on the same numbers
            assert got == want
        else:  # the full scheme: one MuJoCo world with the joint attached under a prefix
            np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)
        moved = max(moved, abs(tel1["theta_true_deg"]))
    assert moved > 3.0  # the PI really moved the joint (a plant that did nothing would pass the above)


def test_batched_runs_carry_the_single_runs_columns():
    variants = [JointParams(), JointParams().with_overrides({"wire": {"length_mm": 100.0}})]
    batch = run_batch("step", variants, duration=3.0)
    for p, b in zip(variants, batch):
        single = run_experiment("step", SimPlant(p), p, duration=3.0).recording
        assert set(b.recording.columns) == set(single.columns)
        for name in ("p_left", "i_left", "p_right", "i_right", "tension_left_n", "tension_right_n",
                     "qpos_hinge_rad", "qpos_pulley_1_m", "qpos_pulley_2_m", "plant_time_s", "duty_left"):
            np.testing.assert_allclose(b.recording[name], single[name], rtol=1e-12, atol=1e-12, err_msg=name)
        assert np.ptp(b.recording["p_left"]) > 0.1 and np.ptp(b.recording["qpos_pulley_1_m"]) > 1e-4
    assert np.max(np.abs(batch[0].recording["tension_left_n"] - batch[1].recording["tension_left_n"])) > 0.1


def test_a_controller_that_answers_one_value_then_one_per_variant():
    class Late:  # one duty for all on the first tick, one per variant after
        fan = None

        def __init__(self):
            self.k = 0

        def update(self, ref, theta, dt):
            self.k += 1
            return (0.5, 0.0) if self.k == 1 else (np.array([0.2, 0.8]), 0.0)

        def terms(self):
            return {"k": float(self.k)}

    p = JointParams()
    rec = run_loop(BatchPlant([p, p]), Late(), lambda t: 0.0, 0.05, 0.01)
    assert rec["duty_left"].shape == (6, 2) and rec["k"].shape == (6,)
    np.testing.assert_array_equal(rec["duty_left"][:, 0], [0.5, 0.2, 0.2, 0.2, 0.2, 0.2])
    np.testing.assert_array_equal(rec.variant(1)["duty_left"], [0.5, 0.8, 0.8, 0.8, 0.8, 0.8])
    assert rec.variant(0)["temp_left_c"][-1] < rec.variant(1)["temp_left_c"][-1]  # 0.2 vs 0.8 duty


def _log(source: str, jitter: bool) -> Log:
    """A 3 s log of pulses on both sides (on the board's irregular clock with ``jitter``)."""
    rng = np.random.default_rng(3)
    n = 300
    t = np.arange(n) * 0.01
    if jitter:  # the board's samples come 10 ms +- 3 ms apart
        t = np.cumsum(np.r_[0.0, 0.01 + rng.uniform(-0.003, 0.003, n - 1)])
    left = np.where((t > 0.1) & (t < 0.9), 0.8 + 0.1 * rng.uniform(size=n), 0.0)
    right = np.where((t > 1.5) & (t < 2.2), rng.uniform(size=n), 0.0)
    if source == "applied":
        left, right = quantize_duty(left), quantize_duty(right)
    fan = (t < 2.5).astype(float)
    return Log("synthetic", t, np.zeros(n), left, right, fan, source)


def _replay_alone(p: JointParams, log: Log) -> np.ndarray:
    """The replay as it was written before the loop did it: one joint, stepped by hand to each
    sample's whole physics step, its exact angle read, the row's duty acting one delay later."""
    joint = SimJoint(p)
    left, right = log.duty_left, log.duty_right
    if log.source == "commanded":
        left, right = quantize_duty(left), quantize_duty(right)
    delay = round(p.control.actuation_delay_s / joint.dt)
    out, done = np.empty(len(log)), 0
    for k in range(len(log)):
        target = round(log.time_s[k] / joint.dt)
        joint.run(target - done)
        done = max(target, done)
        out[k] = math.degrees(joint.theta_rad)
        joint.run(delay)
        done += delay
        joint.set_drive(left[k], right[k], bool(log.fan[k]))
    return out


@pytest.mark.parametrize("source, jitter", [("commanded", False), ("applied", True)])
def test_the_replay_is_the_loop_on_the_batched_plant(source, jitter):
    log = _log(source, jitter)
    variants = [JointParams(), JointParams().with_overrides({"wire": {"prestress_mpa": 70.0}}),
                JointParams().with_overrides({"thermal": {"h0_forced_w_m2_c": 120.0}})]
    angles = replay_chunk(variants, log)
    assert angles.shape == (3, len(log))
    for p, got in zip(variants, angles):
        np.testing.assert_allclose(got, _replay_alone(p, log), rtol=0, atol=1e-12)
    assert np.max(np.abs(angles[1] - angles[0])) > 0.5 and np.max(np.abs(angles[2] - angles[0])) > 0.5


def test_recorded_duties_play_the_log_back():
    c = RecordedDuties([0.1, 0.2], [0.0, 0.3], [1.0, 0.0])
    assert c.update(0.0, 0.0, 0.01) == (0.1, 0.0) and c.fan is True
    assert c.update(0.0, 5.0, 0.01) == (0.2, 0.3) and c.fan is False
    assert c.update(0.0, 0.0, 0.01) == (0.0, 0.0) and c.terms() == {}


def _env_by_hand(p: JointParams, actions) -> list[float]:
    """JointEnv's step as it was written before it went through the plant: quantise, set the
    drive, run one period of physics steps, measure."""
    joint, enc = SimJoint(p), Encoder(p.sensor)
    substeps = max(1, round(p.control.period_s / p.sim.timestep_s))
    theta = [math.degrees(enc.measure(joint.theta_rad))]
    for a in actions:
        joint.set_drive(quantize_duty(float(a[0])), quantize_duty(float(a[1])), True)
        joint.run(substeps)
        theta.append(math.degrees(enc.measure(joint.theta_rad)))
    return theta


def test_the_env_steps_the_joint_as_before():
    rng = np.random.default_rng(1)
    actions = rng.uniform(0, 1, (300, 2)).astype(np.float32)
    actions[100:150] = [0.0, 1.0]
    env = JointEnv(reference="staircase", episode_s=10.0, action="duty", random_start=False,
                   safety={"temp_c": 1000.0})  # duties, a cold start, no overheat end: the plant alone
    obs, _ = env.reset(seed=0)
    theta = [obs[0]]
    for a in actions:
        obs, *_ = env.step(a)
        theta.append(obs[0])
    want = np.asarray(_env_by_hand(JointParams(), actions), np.float32)
    np.testing.assert_array_equal(theta, want)
    assert np.ptp(want) > 3.0


@pytest.mark.parametrize("overrides", [{}, FULL])
def test_both_stepping_schemes_are_the_wire_drive(overrides):
    p = JointParams().with_overrides(overrides) if overrides else JointParams()
    one, many = SimJoint(p), BatchJoint([p, p])
    for drive in (one, many):
        assert isinstance(drive, WireDrive) and isinstance(drive.wires, WireBundles)
        assert drive.scheme == p.sim.scheme
    assert one.n == 1 and many.n == 2
    one.set_drive(1.0, 0.0, True)
    many.set_drive(np.array([1.0, 0.0]), 0.0, True)
    one.run(round(0.6 / one.dt))  # 0.6 s at full duty: past A_s
    many.run(round(0.6 / many.dt))
    hinge, z1, z2 = many.pose()
    assert one.pose() == pytest.approx([hinge[0], z1[0], z2[0]], rel=1e-9, abs=1e-12)
    assert abs(hinge[0]) > 1e-3 and hinge[1] == pytest.approx(0.0, abs=1e-9)  # only the driven one turned
    tel = many.telemetry()
    for key, value in one.telemetry().items():
        assert tel[key][0] == pytest.approx(value, rel=1e-9, abs=1e-12), key


def test_the_batched_quantiser_and_encoder_are_the_single_ones():
    """What makes a batched variant move as it does alone: the 8-bit duty and the ADC reading over an
    array are, value by value, the scalar path's (half-levels, out of range, NaN included)."""
    duty = np.r_[np.linspace(-0.1, 1.1, 20001), (np.arange(256) + 0.5) / 255, np.nan, np.inf, -np.inf]
    assert np.array_equal(quantize_duty(duty), [quantize_duty(float(d)) for d in duty])
    enc = Encoder(JointParams().sensor)
    theta = np.r_[np.linspace(-4.0, 4.0, 20001), (np.arange(-60, 60) + 0.5) * enc.resolution_rad]
    assert np.array_equal(enc.measure(theta), [enc.measure(float(x)) for x in theta])
