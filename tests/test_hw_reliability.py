"""Reliability of firmware-in-the-loop runs (issue 13, items 7-9), with the real harness.

* a stopped harness (SIGSTOP) is reported in one line, after its one reply deadline (1 s), the run
  ends with its data written, and no process is left behind, also when the harness is resumed (SIGCONT);
* a terminal Ctrl-C (SIGINT to the whole process group) reaches only the host, which
  sends BYE: the emulated board ends at duty 0, fan and LED off, as a real one does;
* the harness clock runs on an absolute cycle schedule: 20,000 steps of 1 ms are exactly
  20 s of emulated time (320,000,000 cycles at 16 MHz), where each step used to restart
  from the cycle the last one overshot to (20.001133 s).

Every wait here is for something a process says, writes or does (a line, rows in a file, its exit);
the timeouts only bound a hung process, and no assertion depends on the machine's speed.
"""
import io
import os
import select
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from hardware.emulator import REPLY_TIMEOUT_S, Emulator, EmulatorStalled

pytestmark = pytest.mark.avr  # the real firmware in simavr (tests/conftest.py)

HARNESS_COMM = "smajoint-avr-ha"  # /proc/<pid>/comm keeps 15 characters


def _children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    """Running or stopped, not gone and not a zombie waiting to be reaped."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _wait_gone(pid: int, timeout_s: float = 60.0) -> None:
    """Until ``pid`` (not our child) has exited: its pidfd becomes readable then."""
    try:
        fd = os.pidfd_open(pid)
    except ProcessLookupError:
        return
    try:
        select.select([fd], [], [], timeout_s)
    finally:
        os.close(fd)


class StderrLines:
    """The host's stderr, split into lines (tqdm's \\r too), each with its arrival time."""

    def __init__(self, stream) -> None:
        self.lines: list[tuple[float, str]] = []
        self.changed = threading.Condition()
        self.done = False
        self._thread = threading.Thread(target=self._read, args=(stream,), daemon=True)
        self._thread.start()

    def _read(self, stream) -> None:
        buf = b""
        while chunk := os.read(stream.fileno(), 4096):
            buf += chunk
            *done, buf = buf.replace(b"\r", b"\n").split(b"\n")
            now = time.monotonic()
            with self.changed:
                self.lines += [(now, ln.decode(errors="replace")) for ln in done if ln.strip()]
                self.changed.notify_all()
        with self.changed:
            self.done = True
            self.changed.notify_all()

    def wait_for(self, text: str, timeout_s: float) -> tuple[float, str] | None:
        """The first line with ``text``, woken by every line; None if the stream ended without it
        (``timeout_s`` only bounds a hung process)."""
        def hit():
            return next(((t, ln) for t, ln in self.lines if text in ln), None)
        with self.changed:
            self.changed.wait_for(lambda: hit() is not None or self.done, timeout_s)
            return hit()

    def join(self) -> str:
        self._thread.join(timeout=5)
        return "\n".join(ln for _, ln in self.lines)


def _start_hil(out: Path, duration: float = 30.0) -> tuple[subprocess.Popen, int, StderrLines]:
    """`smajoint hil --emulate step` in its own session, once it has run 1.5 s of emulated time."""
    proc = subprocess.Popen([sys.executable, "-m", "smajoint_mj", "hil", "--emulate", "step", "--duration",
                             f"{duration:g}", "--out", str(out), "--no-figure"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    err = StderrLines(proc.stderr)
    partial = out / "step.partial.csv"
    end = time.monotonic() + 120  # bounds a run that never gets going
    while not (partial.exists() and partial.read_bytes().count(b"\n") > 150):  # 1.5 s of rows (flushed every 50)
        assert proc.poll() is None, err.join()
        if time.monotonic() > end:
            proc.kill()
            pytest.fail("the hil run did not get going")
        with err.changed:  # looked at again at every line the run prints, and every 50 ms
            err.changed.wait(0.05)
    harness = [p for p in _children(proc.pid) if Path(f"/proc/{p}/comm").read_text().strip() == HARNESS_COMM]
    assert len(harness) == 1
    assert os.getpgid(harness[0]) != os.getpgid(proc.pid)  # its own process group
    return proc, harness[0], err


def _rows(path: Path) -> np.ndarray:
    return np.genfromtxt(path, delimiter=",", names=True)


def test_a_stopped_harness_is_reported_fast_and_a_resumed_one_exits_cleanly():
    log = io.StringIO()
    emu = Emulator(log=log)
    try:
        emu.step(20)
        os.kill(emu.pid, signal.SIGSTOP)
        t = time.monotonic()
        with pytest.raises(EmulatorStalled) as first:
            emu.step(1)
        elapsed = time.monotonic() - t
        print(f"stall reported after {elapsed:.2f} s")  # measured: 1.00 s (the 1 s reply deadline)
        assert elapsed >= REPLY_TIMEOUT_S  # its one deadline, not a guess sooner
        reported = [ln for ln in log.getvalue().splitlines() if "stopped answering" in ln]
        assert len(reported) == 1 and f"within {REPLY_TIMEOUT_S:g} s" in reported[0], reported
        with pytest.raises(EmulatorStalled) as again:  # from now on at once: the same error, before any I/O
            emu.step(1)
        assert again.value is first.value
        os.kill(emu.pid, signal.SIGCONT)
    finally:
        emu.close()
    assert emu._proc.returncode == 0  # resumed: it took 'quit' and exited by itself
    assert emu.final_outputs is not None and not _alive(emu.pid)


@pytest.mark.slow
def test_sigstop_of_the_harness_during_hil_is_reported_in_one_line(tmp_path):
    out = tmp_path / "run"
    proc, harness, err = _start_hil(out)
    os.kill(harness, signal.SIGSTOP)
    t_stop = time.monotonic()
    hit = err.wait_for("stopped answering", 10)
    assert hit is not None, err.join()
    delay = hit[0] - t_stop
    print(f"host reported the stall {delay:.2f} s after SIGSTOP: {hit[1]}")  # measured: 1.0-1.1 s
    assert f"within {REPLY_TIMEOUT_S:g} s" in hit[1]  # at its one reply deadline
    os.kill(harness, signal.SIGCONT)  # resumed while the host is closing: still stopped cleanly
    proc.wait(timeout=60)
    text = err.join()
    assert proc.returncode == 1, text  # the run stopped early with an error, not a hang or a crash
    assert "Traceback" not in text
    assert sum("stopped answering" in ln for ln in text.splitlines()) == 1  # when seen, not again at the end
    rows = _rows(out / "step.csv")
    assert 150 <= len(rows) < 3001  # the data up to the stall
    assert (out / "summary.json").exists() and (out / "samples.csv").exists()
    _wait_gone(harness)
    assert not _alive(harness)


@pytest.mark.slow
def test_ctrl_c_to_the_process_group_leaves_the_emulated_board_at_zero(tmp_path):
    out = tmp_path / "run"
    proc, harness, err = _start_hil(out)
    os.killpg(proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C does: the whole foreground group
    proc.wait(timeout=60)
    text = err.join()
    assert proc.returncode == 130, text
    final = [ln for ln in text.splitlines() if "emulated UNO at exit" in ln]
    assert len(final) == 1, text
    # BYE reached the firmware: both duties 0, fan and LED off (the session is closed).
    assert "D9 duty 0, D10 duty 0, fan off, LED off" in final[0], final[0]
    rows = _rows(out / "step.csv")
    assert 150 <= len(rows) < 3001
    # The controller was driving when it was interrupted (the end state is not trivially zero).
    assert np.nanmax(rows["duty_left"]) > 0.1
    assert not _alive(harness)


@pytest.mark.slow
def test_20000_steps_of_1_ms_are_exactly_20_s_of_emulated_time():
    with Emulator() as emu:
        start = emu.step(0)
        assert start.cycles == 0 and start.outputs.t_us == 0
        for _ in range(20_000):
            r = emu.step(1)
    # avr_run stops after the instruction that crosses the boundary (1-5 cycles); that
    # overshoot is taken off the next millisecond, so it never adds up.
    overshoot = r.cycles - 320_000_000
    print(f"after 20,000 steps: {r.cycles} cycles, t = {r.outputs.t_us} us")  # measured: 320000000 cycles (before: 20.001133 s)
    assert 0 <= overshoot < 8
    assert r.outputs.t_us == 20_000_000


@pytest.mark.slow
def test_one_ctrl_c_gets_out_of_a_stalled_run_with_the_data(tmp_path):
    out = tmp_path / "run"
    proc, harness, err = _start_hil(out)
    os.kill(harness, signal.SIGSTOP)  # the board stops answering, and the user presses Ctrl-C once
    t = time.monotonic()
    os.killpg(proc.pid, signal.SIGINT)
    proc.wait(timeout=30)
    elapsed = time.monotonic() - t
    text = err.join()
    print(f"out {elapsed:.2f} s after the Ctrl-C")  # measured: 2.1 s (0.2 s for the reply, 0.3 s to quit, then writing the data)
    assert proc.returncode == 130, text
    # one Ctrl-C was enough: the reply was given up after its short grace, not after the whole deadline
    assert "interrupted while waiting for the reply" in text or "stopped answering" in text, text
    assert len(_rows(out / "step.csv")) >= 150
    assert not _alive(harness)
