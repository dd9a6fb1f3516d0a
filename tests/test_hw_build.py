"""The firmware and the harness build from a clean tree with Debian's toolchain; sizes are reported."""
import re
import subprocess

import pytest

from hardware.emulator import FIRMWARE_DIR, HARNESS_DIR

UNO_FLASH = 32768 - 512  # optiboot takes the last 512 bytes
UNO_RAM = 2048

@pytest.mark.avr
def test_firmware_builds_from_clean_and_reports_size(tmp_path):
    build = tmp_path / "fw"
    proc = subprocess.run(["make", "-C", str(FIRMWARE_DIR), f"BUILD={build}"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (build / "smajoint_fw.hex").stat().st_size > 0
    prog = int(re.search(r"Program:\s+(\d+) bytes", proc.stdout).group(1))
    data = int(re.search(r"Data:\s+(\d+) bytes", proc.stdout).group(1))
    print(f"firmware size: {prog} bytes flash, {data} bytes RAM")
    assert 2000 < prog < UNO_FLASH
    # Leave at least half the RAM for the stack and the serial buffers' headroom.
    assert 0 < data < UNO_RAM // 2


@pytest.mark.avr
def test_firmware_sketch_compiles_without_warnings(tmp_path):
    build = tmp_path / "fw"
    proc = subprocess.run(["make", "-C", str(FIRMWARE_DIR), f"BUILD={build}", f"{build}/smajoint_fw.o"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "warning" not in proc.stderr.lower(), proc.stderr


@pytest.mark.avr
def test_harness_builds_from_clean(tmp_path):
    build = tmp_path / "harness"
    proc = subprocess.run(["make", "-C", str(HARNESS_DIR), f"BUILD={build}", "CFLAGS=-O2 -Wall -Wextra -Werror"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (build / "smajoint-avr-harness").exists()
