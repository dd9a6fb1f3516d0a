"""Bad input over the whole CLI: every case gives exit status 2 and one line, fast, never a traceback.

Each case runs ``smajoint`` in its own process (a real interpreter, so a traceback, a hang or a
crash in C shows as what the user would see) with a timeout. The table covers every option and
every file argument of every command: files that are not UTF-8, not regular (a FIFO, a folder,
/dev/zero), nested too deeply; values that pass a type check but break a run (1e300, 1e-300, -1,
huge bit counts, a time step of 1e-12 s); output paths that cannot be written, checked before any
work starts. ``python tests/test_bad_input.py`` prints the counts (tried, clean, tracebacks,
hangs, other) without pytest.
"""
from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
TIMEOUT_S = 10.0  # a clean refusal takes ~0.7 s here (interpreter start and imports); 10 s on a loaded machine
EMU = ["hil", "--emulate"]
JOG = ["jog", "--emulate", "--side", "left"]
CAL = ["calibrate", "--port", "/dev/nonexistent-uno"]
SWEEP = ["sweep", "step", "--duration", "0.05", "--vary", "wire.length_mm=70,80"]

# (id, argv); {d} is a folder with the files made by make_files().
CASES: list[tuple[str, list[str]]] = [
    # --params: what is wrong with the file
    ("params-utf16", ["step", "--params", "{d}/utf16.toml"]),
    ("params-binary", ["step", "--params", "{d}/garbage.bin"]),
    ("params-latin1", ["step", "--params", "{d}/latin1.toml"]),
    ("params-fifo", ["step", "--params", "{d}/fifo"]),
    ("params-folder", ["step", "--params", "{d}"]),
    ("params-dev-zero", ["step", "--params", "/dev/zero"]),
    ("params-missing", ["step", "--params", "{d}/nope.toml"]),
    ("params-preset-list", ["step", "--params", "{d}/preset_list.toml"]),
    ("params-preset-table", ["step", "--params", "{d}/preset_table.toml"]),
    ("params-preset-unknown", ["step", "--params", "{d}/preset_unknown.toml"]),
    ("params-deep-arrays", ["step", "--params", "{d}/deep_arrays.toml"]),
    ("params-deep-tables", ["step", "--params", "{d}/deep_tables.toml"]),
    ("params-nul", ["step", "--params", "{d}/nul.toml"]),
    ("params-subtable", ["step", "--params", "{d}/subtable.toml"]),
    ("params-huge-value", ["step", "--params", "{d}/huge_value.toml"]),
    ("params-too-big", ["step", "--params", "{d}/big.toml"]),
    ("params-cmd-binary", ["params", "--params", "{d}/garbage.bin"]),
    # --controller-params
    ("gains-binary", ["step", "--controller-params", "{d}/garbage.bin"]),
    ("gains-utf16", ["step", "--controller-params", "{d}/utf16.toml"]),
    ("gains-fifo", ["step", "--controller-params", "{d}/fifo"]),
    ("gains-dev-zero", ["step", "--controller-params", "/dev/zero"]),
    ("gains-folder", ["step", "--controller-params", "{d}"]),
    ("gains-text", ["step", "--controller-params", "{d}/gains_text.toml"]),
    ("gains-deep", ["step", "--controller-params", "{d}/deep_arrays.toml"]),
    # --calibration (checked before the emulator starts)
    ("cal-binary", EMU + ["step", "--calibration", "{d}/garbage.bin"]),
    ("cal-utf16", EMU + ["step", "--calibration", "{d}/utf16.json"]),
    ("cal-fifo", EMU + ["step", "--calibration", "{d}/fifo"]),
    ("cal-folder", EMU + ["step", "--calibration", "{d}"]),
    ("cal-dev-zero", EMU + ["step", "--calibration", "/dev/zero"]),
    ("cal-deep", EMU + ["step", "--calibration", "{d}/deep.json"]),
    ("cal-nan", EMU + ["step", "--calibration", "{d}/cal_nan.json"]),
    # pathological values of --set and in every kind of file: nesting that would exhaust the stack,
    # numbers past Python's integer-digit limit, very long values
    ("set-deep-arrays", ["params", "--set", "wire.length_mm=" + "[" * 5000 + "]" * 5000]),
    ("set-deep-tables", ["params", "--set", "wire.length_mm=" + "{a = " * 3000 + "1" + "}" * 3000]),
    ("set-long-number", ["params", "--set", "wire.length_mm=" + "9" * 5000]),
    ("set-long-text", ["step", "--set", "wire.length_mm=" + "x" * 100_000]),
    ("set-long-key", ["params", "--set", "k" * 100_000 + ".x=1"]),
    ("params-long-number", ["step", "--params", "{d}/long_number.toml"]),
    ("gains-long-number", ["step", "--controller-params", "{d}/long_number.toml"]),
    ("gains-deep-tables", ["step", "--controller-params", "{d}/deep_tables.toml"]),
    ("cal-long-number", EMU + ["step", "--calibration", "{d}/long_number.json"]),
    ("cal-deep-objects", EMU + ["step", "--calibration", "{d}/deep_objects.json"]),
    # the env's policy parameters (read like every other file: a FIFO never blocks)
    ("policy-fifo", ["env", "--policy-params", "{d}/fifo"]),
    ("policy-dev-zero", ["env", "--policy-params", "/dev/zero"]),
    ("policy-binary", ["env", "--policy-params", "{d}/garbage.bin"]),
    ("policy-deep", ["env", "--policy-params", "{d}/deep_arrays.toml"]),
    ("policy-long-number", ["env", "--policy-params", "{d}/long_number.toml"]),
    ("policy-not-a-table", ["env", "--policy-params", "{d}/policy_list.toml"]),
    # identify's logs (a run's CSV)
    ("log-fifo", ["identify", "{d}/fifo"]),
    ("log-dev-zero", ["identify", "/dev/zero"]),
    ("log-folder", ["identify", "{d}"]),
    ("log-binary", ["identify", "{d}/garbage.bin"]),
    ("log-utf16", ["identify", "{d}/utf16.csv"]),
    ("log-empty", ["identify", "{d}/empty.csv"]),
    ("log-long-field", ["identify", "{d}/long_field.csv"]),
    ("log-long-number", ["identify", "{d}/long_number.csv"]),
    ("log-nul", ["identify", "{d}/nul.csv"]),
    ("log-inf", ["identify", "{d}/inf.csv"]),
    ("log-validate-fifo", ["identify", "{d}/ok.csv", "--validate", "{d}/fifo"]),
    # values that pass a type check but break a run
    ("seed-negative", ["step", "--set", "sensor.seed=-1"]),
    ("diameter-tiny", ["step", "--set", "wire.diameter_mm=1e-300"]),
    ("length-huge", ["step", "--set", "wire.length_mm=1e300"]),
    ("supply-huge", ["step", "--set", "drive.supply_voltage_v=1e300"]),
    ("r1-huge", ["step", "--set", "joint.r1_mm=1e300"]),
    ("delay-a-period", ["step", "--set", "control.actuation_delay_s=0.01"]),  # must act before the next sample
    ("delay-negative", ["step", "--set", "control.actuation_delay_s=-0.001"]),
    ("r3-huge", ["step", "--set", "joint.r3_mm=1e300"]),
    ("adc-bits-2000", ["step", "--set", "sensor.adc_bits=2000"]),
    ("timestep-1e-12", ["step", "--set", "sim.timestep_s=1e-12"]),
    ("period-1e-9", ["step", "--set", "control.period_s=1e-9"]),
    ("period-huge", ["step", "--set", "control.period_s=1e300", "--set", "sim.timestep_s=1e-4"]),
    ("young-huge", ["step", "--set", "wire.young_austenite_gpa=1e300"]),
    ("prestress-huge", ["step", "--set", "wire.prestress_mpa=1e300"]),
    ("encoder-range-tiny", ["step", "--set", "sensor.encoder_range_deg=1e-300"]),
    ("pwm-levels-huge", ["step", "--set", "drive.pwm_levels=1000000000000000000000"]),
    ("h0-huge", ["step", "--set", "thermal.h0_forced_w_m2_c=1e300"]),
    ("density-tiny", ["step", "--set", "wire.density_kg_m3=1e-300"]),
    ("mass-scale-tiny", ["step", "--set", "sim.pulley_mass_scale=1e-300"]),
    ("inertia-tiny", ["step", "--set", "joint.inertia_kg_mm2=1e-300"]),
    ("vref-huge", ["step", "--set", "sensor.adc_vref_v=1e300"]),
    ("length-nan", ["step", "--set", "wire.length_mm=nan"]),
    ("length-inf", ["step", "--set", "wire.length_mm=inf"]),
    ("length-list", ["step", "--set", "wire.length_mm=[1, 2]"]),
    ("set-no-key", ["step", "--set", "=3"]),
    ("set-empty-name", ["step", "--set", "wire.=3"]),
    ("set-no-section", ["step", "--set", ".length_mm=3"]),
    ("seed-float", ["step", "--set", "sensor.seed=1e3"]),
    ("design-sweep-r1-huge", ["design-sweep", "--set", "joint.r1_mm=1e300"]),
    ("params-cmd-huge", ["params", "--set", "wire.length_mm=1e300"]),
    # options
    ("duration-huge", ["step", "--duration", "1e300"]),
    ("duration-nan", ["step", "--duration", "nan"]),
    ("freq-tiny", ["sine", "--freq", "1e-300"]),
    ("freq-above-nyquist", ["sine", "--freq", "1e300"]),
    ("controller-unknown", ["step", "--controller", "nope"]),
    ("controller-open-loop", ["step", "--controller", "pulse"]),
    ("preset-unknown", ["step", "--preset", "nope"]),
    ("seed-on-step", ["step", "--seed", "3"]),
    ("no-command", []),
    ("unknown-flag", ["--nope"]),
    ("extra-positional", ["step", "extra"]),
    # output paths and viewer options: checked before any work
    ("out-empty", ["step", "--out", ""]),
    ("out-is-file", ["step", "--out", "{d}/afile"]),
    ("out-under-file", ["step", "--out", "{d}/afile/sub"]),
    ("out-in-proc", ["step", "--out", "/proc/smajoint-out"]),
    ("rrd-in-proc", ["step", "--rrd", "/proc/x.rrd"]),
    ("rrd-is-folder", ["step", "--rrd", "{d}"]),
    ("rrd-empty", ["step", "--rrd", ""]),
    ("rrd-under-file", ["step", "--rrd", "{d}/afile/x.rrd"]),
    ("connect-word", ["step", "--connect", "nope"]),
    ("connect-no-host", ["step", "--connect", "rerun+http://"]),
    ("connect-bad-port", ["step", "--connect", "rerun+http://127.0.0.1:99999/proxy"]),
    ("spawn-and-connect", ["step", "--spawn", "--connect", "rerun+http://127.0.0.1:9876/proxy"]),
    ("video-alone", ["step", "--video"]),
    ("design-sweep-out-file", ["design-sweep", "--out", "{d}/afile"]),
    # paper
    ("paper-jobs-0", ["paper", "--jobs", "0"]),
    ("paper-jobs-huge", ["paper", "--jobs", "100000"]),
    ("paper-out-file", ["paper", "--out", "{d}/afile"]),
    ("paper-rrd-proc", ["paper", "--rrd", "/proc/x.rrd"]),
    ("paper-out-empty", ["paper", "--out", ""]),
    # sweep
    ("sweep-no-vary", ["sweep", "step"]),
    ("sweep-metric-unknown", SWEEP + ["--metric", "nope"]),
    ("sweep-n-huge", ["sweep", "step", "--vary", "wire.length_mm=50:120:1000000000"]),
    ("sweep-too-many", ["sweep", "step", "--vary", "wire.length_mm=50:120:100",
                        "--vary", "joint.r2_mm=8:12:100"]),
    ("sweep-value-huge", ["sweep", "step", "--vary", "wire.length_mm=1e300,80"]),
    ("sweep-unknown-key", ["sweep", "step", "--vary", "nope.x=1,2"]),
    ("sweep-bad-range", ["sweep", "step", "--vary", "wire.length_mm=a:b:c"]),
    ("sweep-out-file", SWEEP + ["--out", "{d}/afile"]),
    ("sweep-out-empty", SWEEP + ["--out", ""]),
    ("sweep-unknown-experiment", ["sweep", "nope", "--vary", "wire.length_mm=70,80"]),
    ("sweep-jobs-0", SWEEP + ["--jobs", "0"]),
    ("sweep-timestep-tiny", ["sweep", "step", "--vary", "sim.timestep_s=1e-12,1e-4"]),
    ("sweep-duration-huge", ["sweep", "step", "--duration", "1e300", "--vary", "wire.length_mm=70,80"]),
    # hil
    ("hil-no-link", ["hil", "step"]),
    ("hil-port-missing", ["hil", "--port", "/dev/nonexistent-uno", "step"]),
    ("hil-watchdog", EMU + ["step", "--watchdog-ms", "5"]),
    ("hil-baud-0", EMU + ["step", "--baud", "0"]),
    ("hil-baud-word", EMU + ["step", "--baud", "fast"]),
    ("hil-full-power", EMU + ["step", "--max-full-power-s", "10"]),
    ("hil-out-file", EMU + ["step", "--out", "{d}/afile"]),
    ("hil-out-empty", EMU + ["step", "--out", ""]),
    ("hil-rrd-proc", EMU + ["step", "--rrd", "/proc/x.rrd"]),
    ("hil-connect-word", EMU + ["step", "--connect", "nope"]),
    ("hil-onboard-open-loop", EMU + ["open-loop", "--onboard"]),
    ("hil-onboard-cascade", EMU + ["sine", "--onboard", "--controller", "cascade"]),
    ("hil-timestep-tiny", EMU + ["step", "--set", "sim.timestep_s=1e-12"]),
    ("hil-duration-huge", EMU + ["step", "--duration", "1e300"]),
    ("hil-params-fifo", EMU + ["step", "--params", "{d}/fifo"]),
    # firmware, calibrate, jog
    ("firmware-no-sub", ["firmware"]),
    ("flash-port-missing", ["firmware", "flash", "--port", "/dev/nonexistent-uno"]),
    ("cal-port-missing", CAL),
    ("cal-samples-0", CAL + ["--samples", "0"]),
    ("cal-samples-huge", CAL + ["--samples", "1000000000000"]),
    ("cal-angle-nan", CAL + ["--angle-a-deg", "nan"]),
    ("cal-angles-equal", CAL + ["--angle-a-deg", "10", "--angle-b-deg", "10"]),
    ("cal-out-folder", CAL + ["--out", "{d}"]),
    ("cal-out-proc", CAL + ["--out", "/proc/cal.json"]),
    ("cal-emulate", ["calibrate", "--emulate"]),
    ("jog-duty-2", JOG + ["--duty", "2", "--seconds", "0.1"]),
    ("jog-duty-nan", JOG + ["--duty", "nan", "--seconds", "0.1"]),
    ("jog-seconds-5", JOG + ["--duty", "0.5", "--seconds", "5"]),
    ("jog-side-up", ["jog", "--emulate", "--side", "up", "--duty", "0.5", "--seconds", "0.1"]),
    ("jog-port-missing", ["jog", "--port", "/dev/nonexistent-uno", "--side", "left", "--duty", "0.5",
                          "--seconds", "0.1"]),
    ("jog-baud-0", JOG + ["--duty", "0.5", "--seconds", "0.1", "--baud", "0"]),
]


def make_files(d: Path) -> None:
    """The bad files the table refers to, in folder ``d``."""
    (d / "utf16.toml").write_text("[wire]\nlength_mm = 100\n", encoding="utf-16")
    (d / "utf16.json").write_text('{"offset_counts": 512}', encoding="utf-16")
    (d / "garbage.bin").write_bytes(bytes(range(256)) * 4)
    (d / "latin1.toml").write_bytes("# café\n[wire]\nlength_mm = 100\n".encode("latin-1"))
    (d / "preset_list.toml").write_text("preset = ['fig8', 'fast']\n")
    (d / "preset_table.toml").write_text("preset = {name = 'fig8'}\n")
    (d / "preset_unknown.toml").write_text("preset = 'nope'\n")
    (d / "deep_arrays.toml").write_text("a = " + "[" * 20000 + "]" * 20000 + "\n")
    (d / "deep_tables.toml").write_text("a = " + "{b = " * 5000 + "1" + "}" * 5000 + "\n")
    (d / "nul.toml").write_bytes(b"[wire]\nlength_mm = 1\x0000\n")
    (d / "subtable.toml").write_text("[wire.length_mm]\nx = 1\n")
    (d / "huge_value.toml").write_text("[wire]\nlength_mm = 1e300\n")
    (d / "big.toml").write_text("# " + "x" * 100 + "\n" * 1 + ("# padding\n" * 200_000))
    (d / "gains_text.toml").write_text("kp = 'fast'\n")
    (d / "deep.json").write_text("[" * 200_000 + "]" * 200_000)
    (d / "cal_nan.json").write_text('{"offset_counts": NaN, "counts_per_deg": 2.8, "direction": 1}')
    (d / "long_number.toml").write_text("[wire]\nlength_mm = " + "9" * 5000 + "\n")
    (d / "long_number.json").write_text('{"offset_counts": ' + "9" * 5000 + "}")
    (d / "deep_objects.json").write_text('{"a": ' * 100_000 + "1" + "}" * 100_000)
    (d / "policy_list.toml").write_text("policy = [1, 2]\n")
    header = "time_s,theta_deg,duty_left,duty_right\n"
    ok = "".join(f"{k * 0.01:.2f},0,{1.0 if k < 50 else 0.0},0\n" for k in range(200))
    (d / "ok.csv").write_text(header + ok)
    (d / "utf16.csv").write_text(header + ok, encoding="utf-16")
    (d / "empty.csv").write_text("")
    (d / "long_field.csv").write_text(header + "1" * 200_000 + ",0,1,0\n" + ok)
    (d / "long_number.csv").write_text(header + "0," + "9" * 5000 + ",1,0\n" + ok)
    (d / "nul.csv").write_bytes((header + "0,0\x00,1,0\n" + ok).encode())
    (d / "inf.csv").write_text(header + ok.replace("0.03,0,", "0.03,1e999,", 1))
    (d / "afile").write_text("not a folder\n")
    fifo = d / "fifo"
    if not fifo.exists():
        os.mkfifo(fifo)


def run_case(argv: list[str], d: Path, timeout: float = TIMEOUT_S):
    """(outcome, seconds, returncode, stderr): outcome is clean, traceback, hang or other."""
    args = [a.replace("{d}", str(d)) for a in argv]
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    t0 = time.perf_counter()
    # its own process group: a hung command's worker processes and emulator go with it
    proc = subprocess.Popen([sys.executable, "-m", "smajoint_mj", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=d, env=env, stdin=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        _, stderr = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        _, stderr = proc.communicate()
        return "hang", time.perf_counter() - t0, None, stderr or ""
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)  # anything it left running
    wall = time.perf_counter() - t0
    r = subprocess.CompletedProcess(proc.args, proc.returncode, "", stderr)
    lines = r.stderr.strip("\n").split("\n") if r.stderr.strip() else []
    if "Traceback" in r.stderr:
        return "traceback", wall, r.returncode, r.stderr
    if r.returncode == 2 and len(lines) == 1 and lines[0].startswith("smajoint: error:"):
        return "clean", wall, r.returncode, r.stderr
    return "other", wall, r.returncode, r.stderr


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    make_files(d)
    return d


@pytest.mark.parametrize("argv", [c[1] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_gives_exit_2_and_one_line(argv, files):
    before = set((files / "runs").iterdir()) if (files / "runs").exists() else set()
    outcome, _, code, err = run_case(argv, files)
    assert outcome != "hang", f"still running after {TIMEOUT_S:g} s"
    assert "Traceback" not in err, err
    assert code == 2, f"exit {code}: {err}"
    lines = err.strip("\n").split("\n")
    assert len(lines) == 1 and lines[0].startswith("smajoint: error:"), err
    # nothing of a run was left behind: no new run folder under the working directory
    after = set((files / "runs").iterdir()) if (files / "runs").exists() else set()
    assert after == before, sorted(after - before)


def test_the_table_is_large():
    assert len(CASES) >= 60 and len({c[0] for c in CASES}) == len(CASES)


if __name__ == "__main__":  # the counts: python tests/test_bad_input.py [timeout_s]
    import tempfile
    from collections import Counter

    limit = float(sys.argv[1]) if len(sys.argv) > 1 else 20.0
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        make_files(d)
        counts = Counter()
        for name, argv in CASES:
            outcome, wall, code, err = run_case(argv, d, timeout=limit)
            counts[outcome] += 1
            last = err.strip().splitlines()[-1] if err.strip() else ""
            print(f"{outcome:9s} {wall:5.1f}s exit {code!s:4s} {name:26s} {last[:110]}", flush=True)
    print(f"tried {len(CASES)}, clean {counts['clean']}, tracebacks {counts['traceback']}, "
          f"hangs {counts['hang']}, other {counts['other']}")
