"""smajoint excite and smajoint identify: the program, bad input, identifiability, recovery, the board path."""
from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from controllers.excitation import MAX_FULL_PULSE_S, ExcitationProgram
from smajoint_mj.core.params import JointParams, ParamError
from smajoint_mj.studies.identify.fit import parse_fit
from smajoint_mj.studies.identify.logs import LogError, read_log
from smajoint_mj.studies.identify.report import params_toml

PERIOD_S = 0.01


def smajoint(*args, timeout=1800):
    code = "import sys; from smajoint_mj.cli.main import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=timeout, check=False)


def program_duties(seed: int, seconds: float):
    prog = ExcitationProgram(seed=seed)
    rows = []
    for _ in range(round(seconds / PERIOD_S)):
        left, right = prog.update(0.0, 0.0, PERIOD_S)
        rows.append((left, right, prog.fan))
    return np.array(rows, float)


# --- the excitation program -------------------------------------------------------------
def test_program_is_seeded_and_respects_the_firmware_budget():
    a, b, c = program_duties(0, 120), program_duties(0, 120), program_duties(1, 120)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    for duties in (a, c):
        # The firmware's budget (hardware/firmware: fills 1 ms per ms at duty >= 242/255, leaks
        # 1 ms per ms below; trips above max_full_ms = 1000) replayed on the program's duties.
        for side in (0, 1):
            budget = peak = 0.0
            for d in duties[:, side]:
                budget = budget + 10 if round(d * 255) >= 242 else max(0.0, budget - 10)
                peak = max(peak, budget)
            assert peak <= MAX_FULL_PULSE_S * 1000 + 10 < 1000
        # both sides, partial duties, and fan-off cooling all appear
        assert (duties[:, 0] > 0).any() and (duties[:, 1] > 0).any()
        assert ((duties[:, :2] > 0.3) & (duties[:, :2] < 0.9)).any()
        assert (duties[:, 2] == 0).any()


# --- bad input: one line, exit status 2 ----------------------------------------------------
def _write(path: Path, header, rows) -> Path:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)
    return path


def _synthetic_rows(n=200):
    t = np.arange(n) * PERIOD_S
    duty = (t < 0.5).astype(float)
    return [[f"{ti:.2f}", f"{10 * d:.3f}", f"{d:.3f}", "0", "1"] for ti, d in zip(t, duty)]


HEADER = ["time_s", "theta_deg", "duty_left", "duty_right", "fan"]


@pytest.fixture
def bad_logs(tmp_path):
    rows = _synthetic_rows()
    back = [list(r) for r in rows]
    back[100][0] = "0.5"
    nan = [list(r) for r in rows]
    nan[20][1] = "nan"
    zero = [[r[0], r[1], "0", "0", "1"] for r in rows]
    return {
        "missing column": (_write(tmp_path / "nocol.csv", ["time_s", "duty_left", "duty_right"],
                                  [[r[0], r[2], r[3]] for r in rows]), "missing column theta_deg"),
        "backwards": (_write(tmp_path / "back.csv", HEADER, back), "time goes backwards"),
        "nan": (_write(tmp_path / "nan.csv", HEADER, nan), "NaN"),
        "no excitation": (_write(tmp_path / "zero.csv", HEADER, zero), "no excitation"),
        "good": (_write(tmp_path / "good.csv", HEADER, rows), ""),
    }


@pytest.mark.parametrize("case", ["missing column", "backwards", "nan", "no excitation"])
def test_bad_logs_are_one_line_exit_2(bad_logs, case, tmp_path):
    path, message = bad_logs[case]
    with pytest.raises(LogError, match=message):
        read_log(path)
    proc = smajoint("identify", str(path), "--out", str(tmp_path / "out"))
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("smajoint: error:") and message in lines[0], proc.stderr


@pytest.mark.parametrize("fit, message", [
    ("wire.no_such_key", "unknown parameter 'wire.no_such_key'"),
    ("wire.prestress_mpa=60:90", "exclude its start 50"),
    ("wire.prestress_mpa=90:60", "LO < HI"),
])
def test_bad_fit_keys_are_one_line_exit_2(bad_logs, fit, message, tmp_path):
    with pytest.raises(ParamError, match=message):
        parse_fit(fit, JointParams())
    proc = smajoint("identify", str(bad_logs["good"][0]), "--fit", fit, "--out", str(tmp_path / "out"))
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], proc.stderr


def test_board_logs_use_the_applied_duties(tmp_path):
    rows = _synthetic_rows()
    # the board reports, with each sample, what is on its pins: here it cut the pulse at 0.3 s
    applied = [min(float(r[2]), 1.0 if float(r[0]) < 0.3 else 0.0) for r in rows]
    path = _write(tmp_path / "board.csv", HEADER + ["duty_left_applied", "duty_right_applied"],
                  [r + [f"{a:.3f}", "0"] for r, a in zip(rows, applied)])
    log = read_log(path)
    assert log.source == "applied"
    # the firmware applies a command on arrival and reports it with the next sample: row k's drive
    # is row k+1's report
    assert np.array_equal(log.duty_left[:-1], np.array(applied[1:]))
    plain = read_log(_write(tmp_path / "plain.csv", HEADER, rows))
    assert plain.source == "commanded" and plain.duty_left.sum() > log.duty_left.sum()


# --- parameters --------------------------------------------------------------------------
def test_fitted_toml_round_trips():
    p = JointParams().with_overrides({"wire.max_recoverable_strain": 0.0151234567, "drive.efficiency": 0.8,
                                      "wire.transformation_shift_c": -3.5, "sim.timestep_s": 1e-4})
    text = params_toml(p, ["a header"])
    path = Path("/tmp") / f"smajoint-roundtrip-{id(p)}.toml"
    path.write_text(text)
    try:
        q = JointParams.from_toml(path)
    finally:
        path.unlink()
    assert q.wire.max_recoverable_strain == pytest.approx(0.0151234567, rel=1e-8)
    assert (q.drive.efficiency, q.wire.transformation_shift_c, q.sim.timestep_s) == (0.8, -3.5, 1e-4)


def test_shift_and_efficiency_act_as_stated():
    from smajoint_mj.core.sma import WireConstants

    base = WireConstants.from_si([JointParams().si()])
    moved = WireConstants.from_si([JointParams().with_overrides(
        {"wire.transformation_shift_c": 6.0, "drive.efficiency": 0.8}).si()])
    for row in ("As", "Af", "Ms", "Mf"):
        assert getattr(moved, row)[0] - getattr(base, row)[0] == pytest.approx(6.0)
    # P = eta (V / n)^2 / R per wire, by hand: (4.5 / 2)^2 / (12.2 * 0.08) = 5.187 W at full duty
    assert base.heating_power_w(1.0)[0] == pytest.approx(2.25**2 / (12.2 * 0.08), rel=1e-9)
    assert moved.heating_power_w(1.0)[0] == pytest.approx(0.8 * base.heating_power_w(1.0)[0], rel=1e-12)


# --- fits (slow: each runs the twin many times) ------------------------------------------------
def _excite_log(tmp_path, name, params_toml_text, duration, experiment="excite", preset=None, seed=None,
                guard=True):
    folder = tmp_path / name
    args = [experiment, "--out", str(folder), "--no-figure", "--duration", str(duration)]
    if not guard:
        args.append("--no-guard")
    if params_toml_text:
        (tmp_path / f"{name}.toml").write_text(params_toml_text)
        args += ["--params", str(tmp_path / f"{name}.toml")]
    if preset:
        args += ["--preset", preset]
    if seed is not None:
        args += ["--seed", str(seed)]
    proc = smajoint(*args)
    assert proc.returncode == 0, proc.stderr
    return folder / f"{experiment}.csv"


@pytest.mark.slow
def test_identifiability_resistance_and_efficiency_are_reported_as_not_determined(tmp_path):
    # R and the drive efficiency enter the model only as eta / R: the angle cannot separate them.
    log = _excite_log(tmp_path, "log", "[drive]\nefficiency = 0.85\n", 20, preset="fast")
    out = tmp_path / "fit"
    proc = smajoint("identify", str(log), "--preset", "fast", "--out", str(out), "--max-evals", "6",
                    "--fit", "wire.resistance_ohm_per_m,drive.efficiency")
    assert proc.returncode in (0, 1), proc.stderr
    report = json.loads((out / "identify.json").read_text())
    assert set(report["undetermined"]) == {"wire.resistance_ohm_per_m", "drive.efficiency"}
    for p in report["parameters"]:
        assert not p["determined"]
    assert abs(report["correlation"][0][1]) > 0.99
    assert "only a combination" in report["undetermined"]["drive.efficiency"]


@pytest.mark.slow
def test_a_fit_that_does_not_converge_says_so_and_writes_its_best(tmp_path):
    log = _excite_log(tmp_path, "log", "[thermal]\nh0_forced_w_m2_c = 120.0\n", 12, preset="fast")
    out = tmp_path / "fit"
    proc = smajoint("identify", str(log), "--preset", "fast", "--out", str(out), "--max-evals", "2",
                    "--fit", "thermal.h0_forced_w_m2_c")
    assert proc.returncode == 1, proc.stderr
    assert "did not converge" in proc.stderr
    report = json.loads((out / "identify.json").read_text())
    assert report["converged"] is False
    fitted = JointParams.from_toml(out / "fitted.toml")
    assert fitted.thermal.h0_forced_w_m2_c != 80.0  # the best point seen, not the start
    assert report["logs"][0]["rms_after_deg"] < report["logs"][0]["rms_before_deg"]


# The recovery truth: well away from Table 2, with the sensor's quantisation and noise on.
TRUTH = {"wire.max_recoverable_strain": 0.015,  # eps_L -25 %
         "thermal.h0_forced_w_m2_c": 128.0,  # h0 x1.6
         "wire.transformation_shift_c": 6.0,  # A_s, A_f, M_s, M_f +6 C
         "drive.efficiency": 0.8}  # 20 % lost in the drive
TRUTH_TOML = (Path(__file__).resolve().parent.parent / "docs" / "examples" / "joint-moved-a.toml").read_text()


def test_the_recovery_truth_is_the_docs_example_joint():
    truth = JointParams.from_toml(Path(__file__).resolve().parent.parent / "docs" / "examples" / "joint-moved-a.toml")
    for key, value in TRUTH.items():
        section, name = key.split(".")
        assert getattr(getattr(truth, section), name) == value, key


def check_recovery(report: dict) -> None:
    determined = [p for p in report["parameters"] if p["determined"]]
    assert {p["key"] for p in determined} >= {"wire.max_recoverable_strain", "thermal.h0_forced_w_m2_c"}
    for p in determined:
        truth = TRUTH.get(p["key"])
        if truth is None:  # a parameter left at Table 2 in the truth: its own default
            section, name = p["key"].split(".")
            truth = getattr(getattr(JointParams(), section), name)
        err = abs(p["fitted"] - truth)
        half = (p["ci95"][1] - p["ci95"][0]) / 2
        # within 5 % of the truth, or within its own 95 % interval where that is tighter
        assert err <= min(0.05 * abs(truth), half), p


@pytest.mark.slow
def test_recovery_of_a_moved_joint_and_a_held_out_staircase(tmp_path):
    # the program as designed (the thermal guard caps its hottest pulses on this joint, 1.6 x h0 and
    # 20 % of the drive lost: the recovery holds with it too, but no longer inside its own 95 % interval)
    excite = _excite_log(tmp_path, "truth", TRUTH_TOML, 60, guard=False)
    stair = _excite_log(tmp_path, "truth-step", TRUTH_TOML, 30, experiment="step", guard=False)
    out = tmp_path / "fit"
    proc = smajoint("identify", str(excite), "--validate", str(stair), "--out", str(out),
                    "--fit", ",".join(TRUTH), "--no-figure")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    report = json.loads((out / "identify.json").read_text())
    check_recovery(report)
    v = report["validation"][0]
    assert v["rms_after_deg"] <= 0.5, v
    assert v["rms_before_deg"] >= 3.0, v


@pytest.mark.avr  # the real firmware in simavr (tests/conftest.py)
@pytest.mark.slow
def test_the_emulated_boards_excite_log_identifies_as_well_as_the_sims(tmp_path):
    # The path a lab takes: the excite program through the real firmware (simavr, lockstep with the
    # joint), the log as `hil` writes it (angles from the ADC, the duties the board reports applied).
    (tmp_path / "truth.toml").write_text(TRUTH_TOML)
    hil = tmp_path / "hil"
    proc = smajoint("hil", "--emulate", "excite", "--duration", "20", "--params", str(tmp_path / "truth.toml"),
                    "--out", str(hil), "--no-figure")
    assert proc.returncode == 0, proc.stderr
    assert "0 full-power trips" in proc.stdout  # the program stays inside the firmware's budget
    sim = _excite_log(tmp_path, "sim", TRUTH_TOML, 20)
    reports = {}
    for name, log in (("board", hil / "excite.csv"), ("sim", sim)):
        out = tmp_path / f"fit-{name}"
        # 100 Jacobians: with the board's 6 ms sample-to-pin latency replayed (control.actuation_delay_s)
        # the fit keeps moving towards the truth past the default 25 (measured: converged after 64 on the
        # board's log, 26 on the sim's)
        proc = smajoint("identify", str(log), "--out", str(out), "--fit", ",".join(TRUTH), "--no-figure",
                        "--max-evals", "100")
        assert proc.returncode == 0, proc.stdout + proc.stderr
        reports[name] = json.loads((out / "identify.json").read_text())
    board, simr = reports["board"], reports["sim"]
    assert board["logs"][0]["duties"] == "applied" and simr["logs"][0]["duties"] == "commanded"
    assert {p["key"] for p in board["parameters"] if p["determined"]} == \
        {p["key"] for p in simr["parameters"] if p["determined"]}
    # as well as the sim's log: the same values to 5 % (measured, board / sim: eps_L 0.01489 / 0.01489,
    # h0 127.8 / 128.0, shift 6.23 / 6.07 C, efficiency 0.8024 / 0.8011; truth 0.015, 128, 6, 0.8), each
    # within 10 % of the truth (measured: at most 3.9 %, the shift), and the fitted residual within 0.1
    # deg of the sim log's (measured: 0.169 deg both, the 2 mV noise; before the latency was replayed:
    # 0.217 against 0.188 deg, eps_L 0.0136 and shift 8.3 C on both)
    sim_values = {p["key"]: p["fitted"] for p in simr["parameters"]}
    for p in board["parameters"]:
        if p["determined"]:
            assert abs(p["fitted"] - sim_values[p["key"]]) <= 0.05 * abs(sim_values[p["key"]]), p
            assert abs(p["fitted"] - TRUTH[p["key"]]) <= 0.10 * abs(TRUTH[p["key"]]), p
    assert board["logs"][0]["rms_after_deg"] <= simr["logs"][0]["rms_after_deg"] + 0.1
    assert board["logs"][0]["rms_after_deg"] < 0.1 * board["logs"][0]["rms_before_deg"]
