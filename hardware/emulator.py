"""The emulated UNO: the real firmware running in libsimavr, behind a pty.

:class:`Emulator` builds the firmware and the C harness with ``make`` when they are
missing or older than their sources, starts ``smajoint-avr-harness`` as a subprocess
(an emulator crash cannot take the Python process down) and speaks its stdin/stdout
line protocol (see hardware/harness/harness.c). ``Emulator.pty`` is the board's
"USB port": open it with pyserial exactly like /dev/ttyACM0.
"""
from __future__ import annotations

import fcntl
import shutil
import subprocess
import sys
import threading
from dataclasses import dataclass
from pathlib import Path

HARDWARE_DIR = Path(__file__).resolve().parent
FIRMWARE_DIR = HARDWARE_DIR / "firmware"
HARNESS_DIR = HARDWARE_DIR / "harness"
FIRMWARE_ELF = FIRMWARE_DIR / "build" / "smajoint_fw.elf"
HARNESS_BIN = HARNESS_DIR / "build" / "smajoint-avr-harness"


class EmulatorError(RuntimeError):
    """The toolchain, the harness or the emulated chip failed; the message is one line."""


def _stale(target: Path, sources: list[Path]) -> bool:
    if not target.exists():
        return True
    t = target.stat().st_mtime
    return any(s.stat().st_mtime > t for s in sources if s.exists())


def make(directory: Path, target: str = "all") -> str:
    """Run ``make`` in ``directory``; return its output, raise EmulatorError on failure.

    Serialised with a lock file: parallel test workers may all find the build missing.
    """
    if shutil.which("make") is None:
        raise EmulatorError("'make' not found: install make and gcc (see hardware/README.md)")
    (directory / "build").mkdir(exist_ok=True)
    with open(directory / "build" / ".make.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        proc = subprocess.run(["make", "-C", str(directory), target], capture_output=True, text=True)
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or proc.stdout.strip().splitlines() or ["?"])[-1]
        raise EmulatorError(f"build in {directory} failed: {last}")
    return proc.stdout


def build_firmware(force: bool = False) -> Path:
    sources = [FIRMWARE_DIR / "smajoint_fw.ino", FIRMWARE_DIR / "Makefile"]
    if force or _stale(FIRMWARE_ELF, sources):
        if shutil.which("avr-gcc") is None:
            raise EmulatorError("avr-gcc not found: apt-get install gcc-avr avr-libc binutils-avr arduino-core-avr")
        make(FIRMWARE_DIR)
    return FIRMWARE_ELF


def build_harness(force: bool = False) -> Path:
    sources = [HARNESS_DIR / "harness.c", HARNESS_DIR / "Makefile"]
    if force or _stale(HARNESS_BIN, sources):
        if not Path("/usr/include/simavr/sim_avr.h").exists():
            raise EmulatorError("simavr headers not found: apt-get install simavr libsimavr-dev")
        make(HARNESS_DIR)
    return HARNESS_BIN


@dataclass(frozen=True, slots=True)
class Outputs:
    """The board's outputs as the harness reads them from the chip's registers."""

    t_us: int
    pwm_left: int  # D9, 0..255
    pwm_right: int  # D10, 0..255
    fan: bool  # D7
    led: bool  # D13


@dataclass(frozen=True, slots=True)
class StepResult:
    outputs: Outputs
    events: list[Outputs]  # every output change during the step (1 ms resolution)
    tx_total: int  # firmware bytes written into the pty so far
    rx_total: int  # host bytes the harness has read from the pty so far
    cpu: str


class Emulator:
    """One emulated UNO. Use as a context manager; ``close()`` is idempotent."""

    def __init__(self, firmware: Path | None = None, realtime: bool = False, log=None) -> None:
        elf = Path(firmware) if firmware else build_firmware()
        harness = build_harness()
        args = [str(harness)] + (["--realtime"] if realtime else []) + [str(elf)]
        self._log = log if log is not None else sys.stderr
        self._proc = subprocess.Popen(
            args, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            text=True, bufsize=1,
        )
        # simavr's log goes to our stderr, line by line and flushed, so it is never lost.
        self._stderr_thread = threading.Thread(target=self._pump_stderr, daemon=True)
        self._stderr_thread.start()
        first = self._readline()
        if not first.startswith("pty "):
            self.close()
            raise EmulatorError(f"harness did not start: {first!r}")
        self.pty = first.split(" ", 1)[1]
        self.adc_mv = [0] * 8
        self.last: StepResult | None = None

    def _pump_stderr(self) -> None:
        assert self._proc.stderr is not None
        for line in self._proc.stderr:
            try:
                self._log.write("simavr: " + line)
                self._log.flush()
            except (ValueError, OSError):  # the log was closed under us at exit
                return

    def _readline(self) -> str:
        assert self._proc.stdout is not None
        line = self._proc.stdout.readline()
        if not line:
            code = self._proc.poll()
            raise EmulatorError(f"harness exited (code {code})")
        return line.rstrip("\n")

    def _send(self, line: str) -> None:
        if self._proc.poll() is not None:
            raise EmulatorError(f"harness is not running (exit code {self._proc.returncode})")
        assert self._proc.stdin is not None
        try:
            self._proc.stdin.write(line + "\n")
            self._proc.stdin.flush()
        except (BrokenPipeError, ValueError):
            raise EmulatorError(f"harness exited (code {self._proc.poll()})") from None

    def _cmd(self, line: str) -> str:
        self._send(line)
        reply = self._readline()
        if reply.startswith("err"):
            raise EmulatorError(f"harness: {reply[4:]}")
        return reply

    # ---- commands ---------------------------------------------------------------------
    def set_adc_mv(self, channel: int, millivolts: float) -> None:
        mv = max(0, int(round(millivolts)))
        if self.adc_mv[channel] != mv:  # skip the round trip when nothing changed
            self._cmd(f"adc {channel} {mv}")
            self.adc_mv[channel] = mv

    def step(self, ms: int, host_tx_total: int | None = None) -> StepResult:
        """Run ``ms`` emulated milliseconds; with host_tx_total, first take exactly that many host bytes."""
        self._send(f"step {int(ms)}" + ("" if host_tx_total is None else f" {int(host_tx_total)}"))
        events = []
        while True:
            line = self._readline()
            if line.startswith("ev "):
                events.append(_outputs(line.split()[1:6]))
                continue
            if line.startswith("err"):
                raise EmulatorError(f"harness: {line[4:]}")
            break
        f = line.split()
        result = StepResult(_outputs(f[1:6]), events, int(f[6]), int(f[7]), f[8])
        if result.cpu != "running":
            raise EmulatorError(f"emulated chip stopped ({result.cpu}) at t = {result.outputs.t_us} us")
        self.last = result
        return result

    def state(self) -> StepResult:
        f = self._cmd("state").split()
        return StepResult(_outputs(f[1:6]), [], int(f[6]), int(f[7]), f[8])

    def reset(self) -> None:
        """The UNO's DTR reset: the chip restarts, the outputs go back to their reset state."""
        self._cmd("reset")

    def close(self) -> None:
        proc = getattr(self, "_proc", None)
        if proc is None or proc.poll() is not None:
            return
        try:
            assert proc.stdin is not None
            proc.stdin.write("quit\n")
            proc.stdin.flush()
            proc.stdin.close()
            proc.wait(timeout=2)
        except (OSError, ValueError, subprocess.TimeoutExpired):
            proc.kill()
            proc.wait()

    def __enter__(self) -> "Emulator":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _outputs(f: list[str]) -> Outputs:
    return Outputs(int(f[0]), int(f[1]), int(f[2]), f[3] == "1", f[4] == "1")
