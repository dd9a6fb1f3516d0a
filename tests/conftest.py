"""Shared fixtures and the one firmware marker. Tests run from the repo root; every random seed is fixed.

``@pytest.mark.avr`` marks a test that needs the AVR toolchain and simavr (the real compiled firmware
in the emulator). Where they are missing the test skips with one reason; where
``SMAJOINT_REQUIRE_AVR=1`` (CI installs them) a missing tool fails the test instead, so that no
firmware test can skip unnoticed.

``@pytest.mark.browser`` marks a test that drives the operator page in a real headless browser
(Debian's chromium through playwright, and the ``serve`` extra). It skips with one reason where
they are missing, and fails instead where ``SMAJOINT_REQUIRE_BROWSER=1`` (CI installs them).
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


# What the browser tests need (Debian: .ci/run's apt-get and pip lines).
BROWSER_MODULES = ("playwright", "fastapi", "uvicorn")
BROWSER_REASON = ("needs Debian's chromium and the browser and serve extras (apt-get install chromium "
                  "fonts-dejavu-core; pip install -e '.[serve,browser]')")


def chromium_path() -> str | None:
    """Debian's chromium (its wrapper, or the binary behind it)."""
    return shutil.which("chromium") or next(
        (p for p in ("/usr/lib/chromium/chromium", "/usr/bin/chromium-headless-shell") if Path(p).exists()), None)


def missing_browser() -> list[str]:
    import importlib.util

    missing = [m for m in BROWSER_MODULES if importlib.util.find_spec(m) is None]
    return missing + ([] if chromium_path() else ["chromium"])


def pytest_configure(config):
    config.addinivalue_line("markers", "avr: needs the AVR toolchain and simavr (skips where absent)")
    config.addinivalue_line("markers", "browser: needs chromium and playwright (skips where absent)")


def _require(missing: list[str], reason: str, env: str) -> None:
    if not missing:
        return
    message = f"{reason}; missing: {', '.join(missing)}"
    if os.environ.get(env) == "1":
        pytest.fail(f"{env}=1 but {message}", pytrace=False)
    pytest.skip(reason)


def pytest_runtest_setup(item):
    if item.get_closest_marker("avr") is not None:
        _require(missing_avr(), AVR_REASON, "SMAJOINT_REQUIRE_AVR")
    if item.get_closest_marker("browser") is not None:
        _require(missing_browser(), BROWSER_REASON, "SMAJOINT_REQUIRE_BROWSER")


@pytest.fixture
def params():
    from smajoint_mj.core.params import JointParams

    return JointParams()
