"""The smajoint command line: every subcommand runs, bad input gives one line and exit 2."""
from __future__ import annotations

import csv
import json
import subprocess
import sys

import pytest

from smajoint_mj.cli.main import main

REQUIRED_COLUMNS = ("time_s", "theta_deg", "theta_ref_deg", "duty_left", "duty_right", "temp_left_c",
                    "temp_right_c", "xi_left", "xi_right", "stress_left_mpa", "stress_right_mpa",
                    "strain_left", "strain_right")


def _check_run_folder(folder, name, n_rows):
    with open(folder / f"{name}.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == n_rows
    for col in REQUIRED_COLUMNS:
        assert col in rows[0], col
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["experiment"] == name
    assert (folder / f"{name}.png").stat().st_size > 10_000
    return rows, summary


def test_open_loop(tmp_path, capsys):
    assert main(["open-loop", "--duration", "1.0", "--out", str(tmp_path)]) == 0
    rows, summary = _check_run_folder(tmp_path, "open-loop", 101)
    assert summary["metrics"]["peak_angle_deg"] > 5  # heated for the whole second
    assert float(rows[-1]["temp_left_c"]) > 100 and float(rows[-1]["temp_right_c"]) == pytest.approx(20)
    assert "peak_angle_deg" in capsys.readouterr().out


def test_step_and_sine(tmp_path):
    assert main(["step", "--duration", "1.0", "--out", str(tmp_path / "s")]) == 0
    rows, summary = _check_run_folder(tmp_path / "s", "step", 101)
    assert float(rows[-1]["theta_ref_deg"]) == 10.0
    assert main(["sine", "--freq", "0.5", "--duration", "1.0", "--out", str(tmp_path / "t")]) == 0
    rows, summary = _check_run_folder(tmp_path / "t", "sine", 101)
    assert summary["meta"]["freq_hz"] == 0.5 and "rmse_deg" in summary["metrics"]
    assert float(rows[50]["theta_ref_deg"]) == pytest.approx(30.0)  # 30 sin(2 pi 0.5 Hz 0.5 s)
    assert float(rows[100]["theta_ref_deg"]) == pytest.approx(0.0, abs=1e-6)


def test_design_sweep(tmp_path):
    assert main(["design-sweep", "--out", str(tmp_path)]) == 0
    with open(tmp_path / "design-sweep.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 8 * 41  # 50..120 mm by 10, 1..5 mm by 0.1


def test_params_and_overrides(tmp_path, capsys):
    f = tmp_path / "p.toml"
    f.write_text("[wire]\nlength_mm = 100\n")
    assert main(["params", "--params", str(f), "--set", "joint.r2_mm=10.2"]) == 0
    out = capsys.readouterr().out
    assert "wire.length_mm" in out and "100.0" in out and "10.2" in out and "Table 2" in out


@pytest.mark.parametrize("argv, needle", [
    (["step", "--duration", "abc"], "--duration must be a number"),
    (["step", "--duration", "-3"], "--duration must be in (0, 3600]"),
    (["sine", "--freq", "0"], "--freq must be a positive number"),
    (["step", "--params", "/nonexistent/p.toml"], "cannot read parameter file"),
    (["step", "--set", "wire.length_mm=-1"], "'wire.length_mm' = -1.0 must be > 0"),
    (["step", "--set", "wire.nope=1"], "unknown key 'wire.nope'"),
    (["step", "--set", "length"], "--set expects section.key=value"),
    (["step", "--video"], "--video needs --rrd"),
    (["fly"], "invalid choice: 'fly'"),
])
def test_bad_input_gives_one_line_and_exit_2(argv, needle, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and err.startswith("smajoint: error:") and "\n" not in err


def test_bad_input_in_a_real_process_has_no_traceback(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[wire]\nlength_mm = 'x'\n")
    r = subprocess.run([sys.executable, "-m", "smajoint_mj", "step", "--params", str(bad)],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr and "wire.length_mm" in r.stderr


def test_unwritable_output_folder(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    r = subprocess.run([sys.executable, "-m", "smajoint_mj", "open-loop", "--duration", "0.1",
                        "--out", str(blocker / "sub")], capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr and str(blocker) in r.stderr


@pytest.mark.slow
def test_paper_prints_the_comparison_table(tmp_path):
    r = subprocess.run([sys.executable, "-m", "smajoint_mj", "paper", "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    for key in ("open-loop", "step", "sine-0.05", "sine-0.1", "design-sweep", "rmse_deg", "peak_angle_deg"):
        assert key in r.stdout
    for sub in ("open-loop", "step", "sine-0.05hz", "sine-0.1hz", "design-sweep"):
        assert (tmp_path / sub / "summary.json").exists()


def test_a_crash_mid_run_keeps_the_data(tmp_path, monkeypatch, capsys):
    """An unexpected error in the plant after 0.5 s: the rows so far are written, with the traceback."""
    from smajoint_mj.sim import plant as sim_plant

    original = sim_plant.SimPlant.read

    def failing_read(self):
        if self.joint.time_s > 0.5:
            raise ZeroDivisionError("injected fault")
        return original(self)

    monkeypatch.setattr(sim_plant.SimPlant, "read", failing_read)
    assert main(["step", "--duration", "2", "--no-figure", "--out", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert "run stopped early: ZeroDivisionError: injected fault" in err and err.count("\n") == 1
    with open(tmp_path / "step.csv") as f:
        rows = list(csv.DictReader(f))
    assert 50 <= len(rows) <= 52  # 0.00 .. 0.50 s
    assert "injected fault" in (tmp_path / "error.txt").read_text()


def test_row_streamer_keeps_rows_on_disk_while_running(tmp_path):
    from smajoint_mj.io.output import RowStreamer

    s = RowStreamer(tmp_path / "run.partial.csv", flush_every=10)
    for k in range(25):
        s.on_tick(k, {"time_s": k * 0.01, "theta_deg": float(k), "extra": 1.0})
    with open(tmp_path / "run.partial.csv") as f:  # readable mid-run: the first 20 rows are flushed
        rows = list(csv.DictReader(f))
    assert len(rows) >= 20 and rows[19]["theta_deg"] == "19" and list(rows[0]) == ["time_s", "theta_deg", "extra"]
    s.close(keep=False)
    assert not (tmp_path / "run.partial.csv").exists()


def test_a_closed_stdout_is_not_an_error_line():
    """`smajoint params | head` closes the pipe early: no 'error: Broken pipe' line, no traceback,
    exit 1 (Python's own advice for a broken pipe), not the user-error status 2."""
    import os
    import subprocess
    import sys

    read_end, write_end = os.pipe()
    os.close(read_end)  # every write to stdout fails with EPIPE, as after `head` has exited
    try:
        proc = subprocess.run([sys.executable, "-m", "smajoint_mj", "params"], stdout=write_end,
                              stderr=subprocess.PIPE, text=True, timeout=120)
    finally:
        os.close(write_end)
    assert proc.stderr == ""
    assert proc.returncode == 1


def test_every_commands_help_is_printed(capsys):
    """`smajoint --help` and `smajoint CMD --help` for every command: argparse formats help texts
    with %, so a text with a bare % (an experiment's summary) would end in a traceback."""
    from smajoint_mj.cli.common import build_parser
    from smajoint_mj.cli.main import main

    sub = next(a for a in build_parser("x")._actions if a.dest == "command")
    for argv in (["--help"], *([name, "--help"] for name in sub.choices)):
        with pytest.raises(SystemExit) as done:
            main(argv)
        assert done.value.code == 0, argv
        assert "usage: smajoint" in capsys.readouterr().out
