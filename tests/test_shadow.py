"""The shadow twin and the injected faults: each fault flagged in time with its cause, none without.

The joint is the identification tests' recovery joint (eps_L 0.015, h0 128, shift +6 C, drive
efficiency 0.8, 2 mV encoder noise); the twin is the set identify fitted to that joint's
emulated-board log (docs/identification.md), with that fit's residual level (0.169 deg RMS).
"""
from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from smajoint_mj.core import sma
from smajoint_mj.core.faults import FaultError, parse_option, read_schedule, schedule_from
from smajoint_mj.core.params import JointParams
from smajoint_mj.core.sensor import Encoder
from smajoint_mj.core.shadow import CORRELATION_S, GAIN_DESIGN, GAIN_THRESHOLD, THRESHOLD, ResidualMonitor
from smajoint_mj.experiments.paper import run_experiment
from smajoint_mj.sim.faults import FaultInjector
from smajoint_mj.sim.plant import SimPlant
from smajoint_mj.sim.shadow import ShadowedPlant, ShadowTwin

TRUTH_FILE = Path(__file__).resolve().parent.parent / "docs" / "examples" / "joint-moved-a.toml"  # the recovery joint
FITTED_TOML = """[wire]
max_recoverable_strain = 0.01489
transformation_shift_c = 6.23
[thermal]
h0_forced_w_m2_c = 127.8
[drive]
efficiency = 0.8024
"""
LEVEL_DEG = 0.169


def smajoint(*args):
    code = "import sys; from smajoint_mj.cli.main import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=900)


def fitted(tmp_path):
    path = tmp_path / "fitted.toml"
    path.write_text(FITTED_TOML)
    return path


def shadow_run(fault: str | None, duration: float, experiment: str = "sine"):
    truth = JointParams.from_toml(TRUTH_FILE)
    twin_params = JointParams().with_overrides({"wire": {"max_recoverable_strain": 0.01489,
                                                         "transformation_shift_c": 6.23},
                                                "thermal": {"h0_forced_w_m2_c": 127.8},
                                                "drive": {"efficiency": 0.8024}})
    sim = SimPlant(truth)
    sim.faults = FaultInjector(schedule_from(None, [fault] if fault else []))
    plant = ShadowedPlant(sim, ShadowTwin(twin_params, LEVEL_DEG))
    run = run_experiment(experiment, plant, truth, duration=duration, freq=0.05 if experiment == "sine" else None)
    return run, plant.alarms


# ---- the schedule ---------------------------------------------------------------------------------
def test_a_schedule_reads_from_toml_and_options_alike(tmp_path):
    f = tmp_path / "faults.toml"
    f.write_text('[[fault]]\nkind = "strain"\nat_s = 10\ndrop_percent = 10\nover_s = 60\n'
                 '[[fault]]\nkind = "fan"\nat_s = 30\n')
    from_file = read_schedule(f)
    assert from_file.faults[0] == parse_option("strain,at_s=10,drop_percent=10,over_s=60")
    assert from_file.faults[1] == parse_option("fan,at_s=30")
    both = schedule_from(f, ["encoder,at_s=5,offset_counts=3"])
    assert [x.kind for x in both.faults] == ["encoder", "strain", "fan"]  # in time order
    ramp = from_file.faults[0]
    assert (ramp.progress(9.99), ramp.progress(40.0), ramp.progress(70.0)) == (0.0, 0.5, 1.0)


@pytest.mark.parametrize("text, says", [
    ("leak,at_s=3", "kind must be one of"),
    ("fan", "needs at_s"),
    ("fan,at_s=3,side=left", "takes at_s"),
    ("slack,at_s=3", "on one side"),
    ("strain,at_s=3,drop_percent=120", "drop_percent must be in (0, 100)"),
    ("encoder,at_s=3,offset_counts=1.5", "whole number"),
    ("encoder,at_s=-1", ">= 0"),
])
def test_a_wrong_fault_is_one_line(text, says):
    with pytest.raises(FaultError) as err:
        parse_option(text)
    assert says in str(err.value) and "\n" not in str(err.value)


def test_a_wrong_fault_on_the_command_line_is_exit_2(tmp_path):
    proc = smajoint("step", "--duration", "1", "--fault", "fan,at=3", "--out", str(tmp_path / "r"), "--no-figure")
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    proc = smajoint("step", "--duration", "1", "--shadow-stop", "--out", str(tmp_path / "r"), "--no-figure")
    assert proc.returncode == 2 and "need --shadow" in proc.stderr
    # a fitted file without identify.json beside it and no level: said, not guessed
    proc = smajoint("step", "--duration", "1", "--shadow", str(fitted(tmp_path)), "--out", str(tmp_path / "r"))
    assert proc.returncode == 2 and "--shadow-level-deg" in proc.stderr


# ---- the injector: each fault is the parameter change it names --------------------------------------
def test_each_fault_changes_the_parameter_it_names():
    p = JointParams()
    plant = SimPlant(p)
    inj = FaultInjector(schedule_from(None, ["fan,at_s=1", "strain,at_s=1,drop_percent=20,over_s=2,side=left",
                                             "slack,at_s=1,side=right,slack_mm=0.8", "encoder,at_s=1,offset_counts=-2"]))
    wires = plant.joint.wires
    c = wires.constants.array
    h_forced, eps_l, strain0 = c[sma.C_H0_FORCED].copy(), c[sma.C_EPS_L].copy(), np.array(wires.strain0)
    inj.apply(plant.joint, plant.encoder, 0.5)  # before the onset: nothing
    assert (c[sma.C_H0_FORCED] == h_forced).all() and plant.encoder.offset_counts == 0
    inj.apply(plant.joint, plant.encoder, 2.0)  # half-way through the strain's ramp
    assert c[sma.C_H0_FORCED] == pytest.approx([p.thermal.h0_natural_w_m2_c] * 2)
    assert c[sma.C_EPS_L] == pytest.approx([eps_l[0] * 0.9, eps_l[1]])
    assert np.asarray(wires.strain0) == pytest.approx([strain0[0], strain0[1] - 0.8 / p.wire.length_mm])
    assert plant.encoder.offset_counts == -2
    # the encoder reads 2 counts less at the same angle (one count: 360 / 1024 deg)
    clean = Encoder(p.sensor)
    theta = math.radians(7.3)
    assert math.degrees(clean.measure(theta) - plant.encoder.measure(theta)) == pytest.approx(2 * 360 / 1024)


# ---- the detector on simulated runs: each fault flagged within its bound, with its cause ----------
@pytest.mark.parametrize("experiment, fault, cause, side, within_s", [
    ("sine", "fan,at_s=20", "slower_cooling", "", 5.0),
    ("sine", "strain,at_s=20,drop_percent=10", "gain_loss", "", 5.0),
    ("sine", "slack,at_s=20,side=left,slack_mm=1", "slack", "left", 1.0),
    ("sine", "slack,at_s=20,side=right,slack_mm=0.5", "slack", "right", 1.0),
    ("sine", "encoder,at_s=20,offset_counts=3", "encoder_offset", "", 5.0),
    # the staircase steps down at t = 20 s: a strain drop then is a step of the residual too, but
    # one that grows as the joint moves; an offset is there before the joint has moved
    ("step", "strain,at_s=20,drop_percent=10", "gain_loss", "", 5.0),
    ("step", "encoder,at_s=20,offset_counts=3", "encoder_offset", "", 5.0),
    ("step", "encoder,at_s=20,offset_counts=-3", "encoder_offset", "", 5.0),
])
def test_each_fault_is_flagged_in_time_with_its_cause(experiment, fault, cause, side, within_s):
    run, alarms = shadow_run(fault, 26.0, experiment)
    assert len(alarms) == 1, alarms  # latched: one alarm
    a = alarms[0]
    assert (a.cause, a.side) == (cause, side), a.line()
    assert 20.0 <= a.onset_s and a.t_s - 20.0 <= within_s, a.line()  # never before the fault
    rec = run.recording
    # the recording carries the prediction and the residual, measured - predicted
    assert np.allclose(rec["residual_deg"], rec["theta_deg"] - rec["theta_shadow_deg"])
    if cause == "encoder_offset":  # the size is read back: 3 counts of 0.352 deg
        counts = int(fault.rpartition("=")[2])
        assert a.residual_deg == pytest.approx(counts * 360 / 1024, abs=0.15)


def test_a_slow_strain_drift_is_flagged_as_a_gain_loss_by_the_gain_test():
    # eps_L -10 % over 60 s from t = 20 s on the sine: the residual grows by 0.17 % of the
    # twin's excursion a second, below the level test's 4 sigma at first
    run, alarms = shadow_run("strain,at_s=20,drop_percent=10,over_s=60", 40.0)
    (a,) = alarms
    assert a.cause == "gain_loss" and a.onset_s >= 20.0, a.line()
    drop = 10.0 * (a.t_s - 20.0) / 60.0
    # flagged once the drop passes the gain test's allowance (GAIN_DESIGN / 2 = 1 %), before 3 %
    assert 1.0 < drop < 3.0, a.line()


def test_no_alarm_without_a_fault_under_sensor_noise():
    # 100 s of the 0.05 Hz sine (five periods; scripts/shadow_faults.py runs 10 minutes)
    run, alarms = shadow_run(None, 100.0)
    assert alarms == []
    rec = run.recording
    rms = float(np.sqrt(np.mean(rec["residual_deg"] ** 2)))
    assert rms < 2 * LEVEL_DEG  # the fitted twin follows the joint to about the fit's own level
    assert rec["shadow_cusum"].max() < 0.5 * THRESHOLD  # far from the thresholds
    assert rec["shadow_gain_cusum"].max() < 0.5 * GAIN_THRESHOLD


# ---- the gain test on synthetic residuals (no simulation): its stated threshold, its false alarms ----
def feed(monitor: ResidualMonitor, t, residual, predicted):
    for k in range(len(t)):
        alarm = monitor.update(float(t[k]), float(residual[k]), float(predicted[k]))
        if alarm is not None:
            return alarm
    return None


def test_the_gain_test_flags_a_ramp_when_its_stated_threshold_says_and_not_white_noise():
    period, sigma = 0.01, LEVEL_DEG
    t = np.arange(0.0, 600.0, period)
    p = 30.0 * np.sin(2 * math.pi * 0.5 * t)  # the twin's excursion: 30 deg at 0.5 Hz, mean p^2 = 450 deg^2
    noise = np.random.default_rng(7).normal(0.0, sigma, len(t))
    # white noise of the fit's level over ten minutes: no alarm, the gain sum far below its threshold
    quiet = ResidualMonitor(sigma, 360 / 1024, period)
    assert feed(quiet, t, noise, p) is None
    peak = 0.0
    quiet = ResidualMonitor(sigma, 360 / 1024, period)
    for k in range(len(t)):
        quiet.update(float(t[k]), float(noise[k]), float(p[k]))
        peak = max(peak, quiet.gain_statistic)
    assert peak < 0.5 * GAIN_THRESHOLD
    # a gain falling by beta a second from t = 10 s: r = -g(t) p. The sum of the log-likelihood ratio
    # grows as (GAIN_DESIGN mean(p^2) / sigma_g^2) (g - GAIN_DESIGN / 2) a tick once g passes the
    # allowance GAIN_DESIGN / 2, with sigma_g^2 = sigma^2 CORRELATION_S / period: it reaches the
    # threshold h a time sqrt(2 h sigma^2 CORRELATION_S / (GAIN_DESIGN mean(p^2) beta)) later
    beta, start = 0.05 / 60.0, 10.0
    g = beta * np.clip(t - start, 0.0, None)
    allowance_s = start + GAIN_DESIGN / 2 / beta
    expected_s = allowance_s + math.sqrt(2 * GAIN_THRESHOLD * sigma ** 2 * CORRELATION_S / (GAIN_DESIGN * 450.0 * beta))
    a = feed(ResidualMonitor(sigma, 360 / 1024, period), t, noise - g * p, p)
    assert a is not None and a.statistic == "gain-" and a.cause == "gain_loss", a
    # the noise moves the crossing by its share of the sum: a few seconds at most here
    assert a.detected_s == pytest.approx(expected_s, abs=0.15 * (expected_s - allowance_s)), (a.detected_s, expected_s)


def test_a_sudden_residual_is_an_offset_if_constant_and_a_gain_if_it_follows_the_twin_s_move():
    # the twin moves from 20 to 10 deg from t = 20 s (a staircase's step down, 0.3 s time constant)
    period, sigma = 0.01, LEVEL_DEG
    t = np.arange(0.0, 24.0, period)
    p = np.where(t < 20.0, 20.0, 10.0 + 10.0 * np.exp(-np.clip(t - 20.0, 0, None) / 0.3))
    noise = np.random.default_rng(3).normal(0.0, sigma, len(t))
    offset = feed(ResidualMonitor(sigma, 360 / 1024, period), t, noise + np.where(t >= 20.0, 1.05, 0.0), p)
    assert offset.cause == "encoder_offset" and offset.t_s - 20.0 < 2.0, offset.line()
    # a gain loss of 10 %: the joint makes 10 % less of the twin's move, a residual of the same size
    # once the move is done, but zero at its start
    moved = np.where(t >= 20.0, p - 20.0, 0.0)
    gain = feed(ResidualMonitor(sigma, 360 / 1024, period), t, noise - 0.1 * moved, p)
    assert gain.cause == "gain_loss" and gain.t_s - 20.0 < 2.0, gain.line()


# ---- on the emulated board: the real firmware in simavr, a real pty -------------------------------
@pytest.mark.avr
def test_the_shadow_stops_the_emulated_board_on_a_slack_side_and_replays_offline(tmp_path):
    fit = fitted(tmp_path)
    (tmp_path / "truth.toml").write_text('[wire]\nmax_recoverable_strain = 0.015\ntransformation_shift_c = 6.0\n'
                                         '[thermal]\nh0_forced_w_m2_c = 128.0\n[drive]\nefficiency = 0.8\n'
                                         '[sensor]\nnoise_v_rms = 0.002\n')
    out = tmp_path / "hil"
    proc = smajoint("hil", "--emulate", "step", "--duration", "22", "--params", str(tmp_path / "truth.toml"),
                    "--fault", "slack,at_s=20,side=left,slack_mm=1", "--shadow", str(fit),
                    "--shadow-level-deg", str(LEVEL_DEG), "--shadow-stop", "--out", str(out), "--no-figure")
    assert proc.returncode == 1, proc.stderr  # stopped early: the run's error status
    assert "shadow alarm" in proc.stderr and "slack side" in proc.stderr
    assert "D9 duty 0, D10 duty 0" in proc.stderr  # the emulated UNO's pins at exit
    summary = json.loads((out / "summary.json").read_text())
    assert summary["meta"]["faults"][0]["kind"] == "slack"
    (alarm,) = summary["meta"]["shadow"]["alarms"]
    assert alarm["cause"] == "slack" and alarm["side"] == "left" and 20.0 <= alarm["t_s"] <= 21.0
    with (out / "step.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert float(rows[-1]["time_s"]) < 21.0  # the run ended at the alarm
    live = np.array([float(r["theta_shadow_deg"]) for r in rows])
    # offline: the same log through `smajoint shadow` (identify's replay of the applied duties)
    proc = smajoint("shadow", str(out / "step.csv"), "--params", str(fit), "--shadow-level-deg", str(LEVEL_DEG),
                    "--out", str(tmp_path / "offline"))
    assert proc.returncode == 0, proc.stderr
    report = json.loads((tmp_path / "offline" / "shadow.json").read_text())
    assert report["duties"] == "applied"  # the log ends on the tick before the alarm's: none offline
    with (tmp_path / "offline" / "shadow.csv").open() as fh:
        offline = np.array([float(r["theta_shadow_deg"]) for r in csv.DictReader(fh)])
    # the live twin and the replay predict the same angles (the last row's drive is not known offline)
    assert np.max(np.abs(live[:-1] - offline[:-1])) < 1e-6


def test_a_slow_drift_at_a_hold_is_a_gain_loss_not_an_offset():
    # the twin holds at 20 deg while the gain falls by 5 % a minute from t = 5 s: the gain test
    # flags it long after its sum last left zero, with no residual kept from before the change,
    # so there is no step to see (an offset needs the level it stepped from)
    period, sigma = 0.01, LEVEL_DEG
    t = np.arange(0.0, 120.0, period)
    p = np.full(len(t), 20.0)
    g = 0.05 / 60.0 * np.clip(t - 5.0, 0.0, None)
    noise = np.random.default_rng(11).normal(0.0, sigma, len(t))
    a = feed(ResidualMonitor(sigma, 360 / 1024, period), t, noise - g * p, p)
    assert a is not None and a.statistic == "gain-" and a.cause == "gain_loss", a.line()
