"""The emulated UNO: the real firmware running in libsimavr, behind a pty.

:class:`Emulator` builds the firmware and the C harness with ``make`` when they are
missing or older than their sources, starts ``smajoint-avr-harness`` as a subprocess
(an emulator crash cannot take the Python process down) and speaks its stdin/stdout
line protocol (see hardware/harness/harness.c). ``Emulator.pty`` is the board's
"USB port": open it with pyserial exactly like /dev/ttyACM0.
"""
from __future__ import annotations

import contextlib
import fcntl
import os
import select
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Self

HARDWARE_DIR = Path(__file__).resolve().parent
FIRMWARE_DIR = HARDWARE_DIR / "firmware"
HARNESS_DIR = HARDWARE_DIR / "harness"
FIRMWARE_ELF = FIRMWARE_DIR / "build" / "smajoint_fw.elf"
HARNESS_BIN = HARNESS_DIR / "build" / "smajoint-avr-harness"
# A 1 ms step takes well under a millisecond of wall time; a second without a reply, the harness
# not runnable (stopped, or waiting for nothing), is a harness that is stopped or hung (reported
# within the 2 s the user may wait); one the machine starves gets its deadline renewed.
REPLY_TIMEOUT_S = 1.0
STARTUP_TIMEOUT_S = 10.0
QUIT_TIMEOUT_S = 1.0
STALLED_QUIT_TIMEOUT_S = 0.3
# A harness that is runnable at its deadline (state R: the machine has not given it the CPU, or it
# is computing) is starved, not hung: its deadline is renewed, at most this many times.
STARVED_RENEWALS = 10
INTERRUPT_GRACE_S = 0.2  # a Ctrl-C during an exchange waits at most this long for the reply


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
    sources = [FIRMWARE_DIR / "smajoint_fw.ino", FIRMWARE_DIR / "onboard_params.h", FIRMWARE_DIR / "Makefile"]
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
    cycles: int  # emulated CPU cycles since the harness started (16 per us)


class EmulatorStalled(EmulatorError):
    """The harness stopped answering (stopped, hung, or the machine starved it); already reported."""

    reported = True  # logged in one line when it happened: callers need not log it again


class _SignalGate:
    """SIGINT/SIGTERM held back while a command/reply exchange with the harness is under way.

    A Ctrl-C that lands between a command and its reply would leave the reply unread and
    shift every later one; held back here, it is delivered (to the handler that was there
    before) as soon as the exchange is complete, and a reply waits at most
    INTERRUPT_GRACE_S once one is pending, so one Ctrl-C still ends the run at once.
    Installed once while any emulator is open (a handler swap per exchange cost ~60 us).
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.users = 0
        self.active = 0
        self.pending: list[tuple[int, object, float]] = []  # (signal, frame, when)
        self.previous: dict[int, object] = {}

    def install(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return
        if self.users == 0:
            for sig in self.SIGNALS:
                self.previous[sig] = signal.getsignal(sig)
                signal.signal(sig, self._handler)
        self.users += 1

    def uninstall(self) -> None:
        if threading.current_thread() is not threading.main_thread() or self.users == 0:
            return
        self.users -= 1
        if self.users == 0:
            for sig, prev in self.previous.items():
                if signal.getsignal(sig) == self._handler:  # nobody replaced it meanwhile
                    signal.signal(sig, prev)
            self.previous.clear()

    def _handler(self, signum, frame) -> None:
        if self.active:
            self.pending.append((signum, frame, time.monotonic()))
        else:
            self._deliver(signum, frame)

    def _deliver(self, signum, frame) -> None:
        prev = self.previous.get(signum, signal.SIG_DFL)
        if callable(prev):
            prev(signum, frame)  # Python's default SIGINT handler raises KeyboardInterrupt
        elif prev == signal.SIG_DFL:
            signal.signal(signum, signal.SIG_DFL)
            signal.raise_signal(signum)

    @contextlib.contextmanager
    def hold(self):
        self.active += 1
        try:
            yield self.pending
        finally:
            self.active -= 1
            if not self.active and self.pending:
                signum, frame, _ = self.pending[0]
                self.pending.clear()
                self._deliver(signum, frame)


_GATE = _SignalGate()


class Emulator:
    """One emulated UNO. Use as a context manager; ``close()`` is idempotent.

    Every reply from the harness has a deadline (``reply_timeout_s``): a stopped or hung
    harness is reported in one line and raises :class:`EmulatorStalled`; from then on every
    command fails at once. The harness runs in its own session (process group), so a
    terminal's Ctrl-C reaches only the host, which sends BYE and then stops the harness:
    the emulated board ends at duty 0 like a real one. ``final_outputs`` is what it left.
    """

    def __init__(self, firmware: Path | None = None, realtime: bool = False, log=None,
                 reply_timeout_s: float = REPLY_TIMEOUT_S) -> None:
        elf = Path(firmware) if firmware else build_firmware()
        harness = build_harness()
        args = [str(harness)] + (["--realtime"] if realtime else []) + [str(elf)]
        self._log = log if log is not None else sys.stderr
        self.reply_timeout_s = reply_timeout_s
        self._buf = bytearray()
        self._dead: EmulatorError | None = None
        self.final_outputs: Outputs | None = None
        # start_new_session: the terminal's SIGINT goes to the host's process group only.
        self._proc = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                      bufsize=0, start_new_session=True)
        self.pid = self._proc.pid
        _GATE.install()
        self._gate = True
        # simavr's log goes to our stderr, line by line and flushed, so it is never lost.
        self._stderr_thread = threading.Thread(target=self._pump_stderr, daemon=True)
        self._stderr_thread.start()
        try:
            first = self._readline(STARTUP_TIMEOUT_S, "startup")
        except EmulatorError:
            self.close()
            raise
        if not first.startswith("pty "):
            self.close()
            raise EmulatorError(f"harness did not start: {first!r}")
        self.pty = first.split(" ", 1)[1]
        self.adc_mv = [0] * 8
        self.last: StepResult | None = None

    def _say(self, line: str) -> None:
        try:
            self._log.write(line + "\n")
            self._log.flush()
        except (ValueError, OSError):  # the log was closed under us at exit
            pass

    def _pump_stderr(self) -> None:
        assert self._proc.stderr is not None
        for raw in self._proc.stderr:
            self._say("simavr: " + raw.decode(errors="replace").rstrip("\n"))

    def _readline(self, timeout_s: float, what: str, interrupts: list | None = None) -> str:
        """One line from the harness within ``timeout_s``, else EmulatorStalled (reported once).

        With a Ctrl-C held back in ``interrupts``, it waits at most INTERRUPT_GRACE_S more:
        the run is ending, a stalled harness must not hold the user up for the whole deadline.
        """
        if self._dead is not None:
            raise self._dead
        fd = self._proc.stdout.fileno()
        deadline = time.monotonic() + timeout_s
        renewals = 0
        while b"\n" not in self._buf:
            if interrupts and time.monotonic() > interrupts[0][2] + INTERRUPT_GRACE_S:
                self._dead = EmulatorError(f"interrupted while waiting for the reply to '{what}'")
                raise self._dead
            left = min(deadline - time.monotonic(), 0.05)  # short waits: see a held-back Ctrl-C soon
            # a deadline that passed while this process was not running (stopped, starved) is
            # polled once more (timeout 0): a reply waiting in the pipe is not a stalled emulator
            ready = select.select([fd], [], [], max(left, 0.0))[0]
            if not ready and time.monotonic() < deadline:
                continue
            if not ready and renewals < STARVED_RENEWALS and self._harness_state() == "R":
                renewals += 1  # starved by a loaded machine, not stopped nor hung: time it did not run
                deadline = time.monotonic() + timeout_s
                continue
            if not ready:
                self._dead = EmulatorStalled(f"the emulator stopped answering: no reply to '{what}' "
                                             f"within {timeout_s:g} s")
                self._say(f"smajoint: {self._dead}; stopping the run")
                raise self._dead
            chunk = os.read(fd, 65536)
            if not chunk:
                self._dead = EmulatorError(f"harness exited (code {self._proc.poll()})")
                raise self._dead
            self._buf += chunk
        line, _, rest = self._buf.partition(b"\n")
        self._buf = bytearray(rest)
        return line.decode()

    def _harness_state(self) -> str:
        """The harness's process state (R running or runnable, S sleeping, T stopped, ...), "" if gone."""
        try:
            return Path(f"/proc/{self.pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except (OSError, IndexError):
            return ""

    def _send(self, line: str) -> None:
        if self._dead is not None:
            raise self._dead
        if self._proc.poll() is not None:
            raise EmulatorError(f"harness is not running (exit code {self._proc.returncode})")
        try:
            os.write(self._proc.stdin.fileno(), (line + "\n").encode())
        except (BrokenPipeError, OSError, ValueError):
            raise EmulatorError(f"harness exited (code {self._proc.poll()})") from None

    def _exchange(self, line: str, multi: bool = False) -> tuple[str, list[str]]:
        """Send one command and read its reply (ev lines first when ``multi``), signals held back."""
        with _GATE.hold() as interrupts:
            self._send(line)
            events = []
            while True:
                reply = self._readline(self.reply_timeout_s, line, interrupts)
                if multi and reply.startswith("ev "):
                    events.append(reply)
                    continue
                break
        if reply.startswith("err"):
            raise EmulatorError(f"harness: {reply[4:]}")
        return reply, events

    def _cmd(self, line: str) -> str:
        return self._exchange(line)[0]

    # ---- commands ---------------------------------------------------------------------
    def set_adc_mv(self, channel: int, millivolts: float) -> None:
        mv = max(0, round(millivolts))
        if self.adc_mv[channel] != mv:  # skip the round trip when nothing changed
            self._cmd(f"adc {channel} {mv}")
            self.adc_mv[channel] = mv

    def step(self, ms: int, host_tx_total: int | None = None) -> StepResult:
        """Run ``ms`` emulated milliseconds; with host_tx_total, first take exactly that many host bytes."""
        line, events = self._exchange(f"step {int(ms)}" + ("" if host_tx_total is None else f" {int(host_tx_total)}"),
                                      multi=True)
        result = _state(line, events)
        if result.cpu != "running":
            raise EmulatorError(f"emulated chip stopped ({result.cpu}) at t = {result.outputs.t_us} us")
        self.last = result
        return result

    def state(self) -> StepResult:
        return _state(self._cmd("state"), [])

    def reset(self) -> None:
        """The UNO's DTR reset: the chip restarts, the outputs go back to their reset state."""
        self._cmd("reset")

    def close(self) -> None:
        """Stop the harness: 'quit' (it reports the outputs it leaves), killed if it does not go.

        Bounded (about a second at most); a Ctrl-C meanwhile kills it at once, and is not
        raised: stopping the emulator must never cost the run's data.
        """
        proc = getattr(self, "_proc", None)
        if proc is None or proc.returncode is not None:
            self._release_gate()
            return
        try:
            if proc.poll() is None:
                # a stalled harness gets a short grace (enough if it was resumed meanwhile)
                grace = QUIT_TIMEOUT_S if self._dead is None else STALLED_QUIT_TIMEOUT_S
                with contextlib.suppress(OSError, ValueError):
                    os.write(proc.stdin.fileno(), b"quit\n")
                if self._dead is None:  # it answers: read up to its "bye" (after any unread reply)
                    with contextlib.suppress(EmulatorError):
                        while not self._take_bye(self._readline(QUIT_TIMEOUT_S, "quit")):
                            pass
                try:
                    proc.wait(timeout=grace)
                except subprocess.TimeoutExpired:
                    proc.kill()  # a stopped (SIGSTOP) process is killed too
                    proc.wait()
                if self.final_outputs is None and proc.returncode == 0:
                    # a stalled harness that was resumed in time: its "bye" is in the pipe
                    with contextlib.suppress(OSError, ValueError):
                        rest = self._buf + proc.stdout.read()
                        for line in rest.decode(errors="replace").splitlines():
                            self._take_bye(line)
        except KeyboardInterrupt:
            proc.kill()
            proc.wait()
        finally:
            for f in (proc.stdin, proc.stdout):
                with contextlib.suppress(OSError):
                    f.close()
            self._stderr_thread.join(timeout=0.5)
            self._release_gate()
            if self.final_outputs is not None:
                self._say_final()

    def _release_gate(self) -> None:
        if getattr(self, "_gate", False):
            self._gate = False
            _GATE.uninstall()

    def _take_bye(self, line: str) -> bool:
        if line.startswith("bye "):
            self.final_outputs = _outputs(line.split()[1:6])
            return True
        return False

    def _say_final(self) -> None:
        o = self.final_outputs
        self._say(f"simavr: emulated UNO at exit (t = {o.t_us / 1e6:.3f} s): D9 duty {o.pwm_left}, "
                  f"D10 duty {o.pwm_right}, fan {'on' if o.fan else 'off'}, LED {'on' if o.led else 'off'}")

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _state(line: str, events: list[str]) -> StepResult:
    f = line.split()
    return StepResult(_outputs(f[1:6]), [_outputs(e.split()[1:6]) for e in events], int(f[6]), int(f[7]), f[8],
                      int(f[9]))


def _outputs(f: list[str]) -> Outputs:
    return Outputs(int(f[0]), int(f[1]), int(f[2]), f[3] == "1", f[4] == "1")
