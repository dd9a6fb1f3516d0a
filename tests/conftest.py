"""Shared fixtures and the one firmware marker. Tests run from the repo root; every random seed is fixed.

``@pytest.mark.avr`` marks a test that needs the AVR toolchain and simavr (the real compiled firmware
in the emulator). Where they are missing the test skips with one reason; where
``SMAJOINT_REQUIRE_AVR=1`` (CI installs them) a missing tool fails the test instead, so that no
firmware test can skip unnoticed.
"""
from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

# What building the firmware and the harness needs (Debian: .ci/run's apt-get line).
AVR_TOOLS = ("avr-gcc", "avr-g++", "avr-objcopy", "make", "cc")
AVR_FILES = ("/usr/include/simavr/sim_avr.h", "/usr/share/arduino/hardware/arduino/avr/cores/arduino")


def missing_avr() -> list[str]:
    return [t for t in AVR_TOOLS if shutil.which(t) is None] + [f for f in AVR_FILES if not Path(f).exists()]


AVR_REASON = ("needs the AVR toolchain and simavr (apt-get install gcc-avr avr-libc binutils-avr "
              "arduino-core-avr simavr libsimavr-dev)")


def pytest_configure(config):
    config.addinivalue_line("markers", "avr: needs the AVR toolchain and simavr (skips where absent)")


def pytest_runtest_setup(item):
    if item.get_closest_marker("avr") is None:
        return
    missing = missing_avr()
    if not missing:
        return
    message = f"{AVR_REASON}; missing: {', '.join(missing)}"
    if os.environ.get("SMAJOINT_REQUIRE_AVR") == "1":
        pytest.fail(f"SMAJOINT_REQUIRE_AVR=1 but {message}", pytrace=False)
    pytest.skip(AVR_REASON)


@pytest.fixture
def params():
    from smajoint_mj.core.params import JointParams

    return JointParams()
