"""The hardware subcommands: one-line errors for user mistakes, and the commands that need no board."""
import re
import subprocess
import sys

import pytest


def smajoint(*args, timeout=120):
    code = "import sys; from smajoint_mj.cli.main import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize("args, message", [
    (["hil", "step"], "one of the arguments --port --emulate is required"),
    (["hil", "--emulate", "step", "--freq", "0.1"], "--freq does not apply to the step experiment"),
    (["hil", "--emulate", "open-loop", "--onboard"], "--onboard needs a closed-loop experiment"),
    (["hil", "--emulate", "sine", "--onboard", "--controller", "cascade"], "'cascade' runs on the PC only"),
    (["hil", "--emulate", "step", "--watchdog-ms", "5000"], "--watchdog-ms must be in 20..1000"),
    (["hil", "--port", "/dev/nonexistent-uno", "step"], "cannot open /dev/nonexistent-uno"),
    # the model can have a 12-bit ADC, the UNO cannot (it read -90 deg at rest and exited 0)
    (["hil", "--emulate", "step", "--set", "sensor.adc_bits=12"],
     "sensor.adc_bits = 12 cannot be run on the Arduino UNO (it has 10)"),
    (["hil", "--port", "/dev/nonexistent-uno", "step", "--set", "drive.pwm_levels=1023"], "drive.pwm_levels = 1023"),
    (["hil", "--emulate", "step", "--calibration", "/nonexistent/cal.json"], "cannot read calibration file"),
    (["jog", "--emulate", "--side", "left", "--duty", "0.3", "--seconds", "5"], "--seconds must be in"),
    (["jog", "--emulate", "--side", "left", "--duty", "1.5", "--seconds", "0.2"], "--duty must be in"),
    (["firmware", "flash", "--port", "/dev/nonexistent-uno"], "no such device"),
    (["calibrate", "--port", "/dev/nonexistent-uno"], "cannot open"),
])
def test_user_errors_are_one_line(args, message):
    proc = smajoint(*args)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("smajoint: error:"), proc.stderr
    assert message in lines[0]
    assert "Traceback" not in proc.stderr


@pytest.mark.avr
def test_firmware_build_prints_the_size():
    proc = smajoint("firmware", "build")
    assert proc.returncode == 0, proc.stderr
    assert "Program:" in proc.stdout and "smajoint_fw.hex" in proc.stdout
    # the firmware, its on-board laws included, fits the UNO: 32 kB flash less the 0.5 kB bootloader,
    # and 2 kB of RAM with room for the stack (the soft-float calls nest several frames deep)
    flash = int(re.search(r"Program:\s+(\d+) bytes", proc.stdout).group(1))
    ram = int(re.search(r"Data:\s+(\d+) bytes", proc.stdout).group(1))
    assert flash < 32 * 1024 - 512 and ram < 1536, (flash, ram)


@pytest.mark.avr
def test_jog_on_the_emulated_board_moves_and_ends_at_zero():
    proc = smajoint("jog", "--emulate", "--side", "left", "--duty", "1.0", "--seconds", "0.8")
    assert proc.returncode == 0, proc.stderr
    line = proc.stdout.splitlines()[0]
    peak = float(line.split("max ")[1].split(" ")[0])
    assert peak > 3.0, line  # the left wires pulled the joint towards +theta
    assert "0 watchdog trips" in proc.stdout and "0 full-power trips" in proc.stdout


@pytest.mark.avr
def test_hil_emulate_short_sine_writes_the_output_folder(tmp_path):
    out = tmp_path / "run"
    proc = smajoint("hil", "--emulate", "sine", "--freq", "0.1", "--duration", "2", "--out", str(out), "--no-figure")
    assert proc.returncode == 0, proc.stderr
    assert {"sine.csv", "summary.json", "samples.csv"} <= {p.name for p in out.iterdir()}
    assert "0 lost" in proc.stdout
