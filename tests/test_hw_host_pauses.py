"""Time the host did not run is not a fault of the board.

A stopped or starved host process (a shell's Ctrl-Z then ``fg``, a loaded machine) finds its
deadlines passed when it runs again: a reply waiting in the pipe must still be taken, a write whose
bytes all went out is not a lost port, and a run whose host was stopped ends as if it had not been.
A terminal that closes under an interrupted run (SIGHUP, then EIO on every print) leaves its status 130.

The deadlines are made to have passed deterministically (a timeout of 0, or a reader that never
reads); the whole-process test stops the real ``hil --emulate`` host with SIGSTOP at ticks its
progress bar shows.
"""
from __future__ import annotations

import fcntl
import json
import os
import pty
import select
import signal
import struct
import subprocess
import sys
import termios
import time
from pathlib import Path

import pytest
import serial
from hw_support import requires_avr

from hardware import transport as T
from hardware.transport import SerialTransport

ROOT = Path(__file__).resolve().parent.parent


def _pty_transport():
    """A transport on the slave side of a fresh pty; the master is the "board" (the test reads it)."""
    master, slave = pty.openpty()
    name = os.ttyname(slave)
    t = SerialTransport(name, 115200, on_frame=lambda f: None, now=time.monotonic, log=lambda line: None)
    t.open()
    os.close(slave)  # the transport has its own descriptor
    return t, master


def _drain(fd: int) -> bytes:
    out = b""
    while select.select([fd], [], [], 0)[0]:
        try:
            chunk = os.read(fd, 65536)
        except OSError:  # a pty whose other side is closed
            break
        if not chunk:
            break
        out += chunk
    return out


def test_a_write_whose_bytes_went_out_is_not_a_lost_port(monkeypatch):
    """The write timeout runs out before it is looked at (a host stopped mid-write): every byte was
    taken by the port, so nothing is lost. pyserial 3.5's own write raises SerialTimeoutException
    here after writing every byte (checked first, so that the test shows what it guards against)."""
    monkeypatch.setattr(T, "WRITE_TIMEOUT_S", 1e-9)  # any wait at all is past the deadline
    t, master = _pty_transport()
    try:
        data = bytes(range(200))
        with pytest.raises(serial.SerialTimeoutException):
            t.ser.write(data)  # pyserial's: raises although the bytes went out
        assert _drain(master) == data
        t.write(data)
        assert t.lost is None and t.usable
        assert t.tx_bytes == len(data) and _drain(master) == data
    finally:
        t.close()
        os.close(master)


def test_a_pty_whose_reader_stops_counts_what_went_out(monkeypatch):
    """Nobody reads the board's side: the write fails (the link is lost) once the port takes no
    more bytes, and ``tx_bytes`` is exactly what went out (the reader then gets those, no more)."""
    monkeypatch.setattr(T, "WRITE_TIMEOUT_S", 0.05)
    t, master = _pty_transport()
    try:
        data = os.urandom(1 << 20)  # far more than a pty buffers
        t.write(data)
        assert t.lost is not None and "bytes went out" in str(t.lost)
        assert 0 < t.tx_bytes < len(data)
        got = _drain(master)
        assert got == data[:t.tx_bytes]
    finally:
        t.close()
        os.close(master)


@requires_avr
def test_a_passed_deadline_is_polled_once_more():
    """The harness's reply is in the pipe, the deadline has passed (timeout 0): the reply is taken,
    not reported as a stalled emulator."""
    from hardware.emulator import Emulator

    with Emulator() as emu:
        emu._send("state")
        fd = emu._proc.stdout.fileno()
        assert select.select([fd], [], [], 30.0)[0], "the harness never answered"
        line = emu._readline(0.0, "state")
        assert line.startswith("ok ") and line.endswith("running 0"), line
        assert emu._dead is None
        assert emu.state().cpu == "running"  # and the emulator goes on answering


def _run_on_pty(argv: list[str], cwd: Path, pause_at: str | None = None, both: bool = False):
    """``smajoint ARGV`` with stderr (and stdout if ``both``) on a pty whose master the caller reads."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 50, 200, 0, 0))
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg", "SMAJOINT_MOMENTS": "1"}
    if pause_at:
        env["SMAJOINT_PAUSE_AT"] = pause_at
    stdout = slave if both else subprocess.DEVNULL
    proc = subprocess.Popen([sys.executable, "-m", "smajoint_mj", *argv], cwd=cwd, env=env,
                            stdin=subprocess.DEVNULL, stdout=stdout, stderr=slave)
    os.close(slave)
    return proc, master


def _read_until(master: int, proc, condition, text: str = "", timeout: float = 300.0) -> str:
    """Read the pty until ``condition(text)`` (what the process said); the timeout bounds a hung one."""
    deadline = time.monotonic() + timeout
    while not condition(text):
        assert proc.poll() is None, f"ended (exit {proc.returncode}): {text[-800:]}"
        assert time.monotonic() < deadline, f"nothing expected within {timeout:g} s: {text[-800:]}"
        if select.select([master], [], [], 1.0)[0]:
            try:
                text += os.read(master, 65536).decode(errors="replace")
            except OSError:
                break
    return text


def _ticks(text: str) -> int:
    import re

    return max((int(n) for n in re.findall(r"(\d+)/\d+ \[", text)), default=0)


@pytest.mark.parametrize("command", ["step", pytest.param("hil", marks=[requires_avr, pytest.mark.slow])])
def test_a_closed_terminal_leaves_an_interrupted_run_at_130(tmp_path, command):
    """The terminal goes away with the run at its first tick (every print then fails with EIO), and
    SIGHUP comes: the data is written whole and the status is 130, not an output error."""
    folder = tmp_path / "out"
    argv = (["hil", "--emulate"] if command == "hil" else []) + ["step", "--duration", "5", "--out", str(folder)]
    proc, master = _run_on_pty(argv, tmp_path, pause_at="run", both=True)
    try:
        _read_until(master, proc, lambda s: "smajoint: moment run" in s)
    finally:
        os.close(master)  # the terminal is closed: the process's stdout and stderr now give EIO
    proc.send_signal(signal.SIGHUP)
    assert proc.wait(timeout=120) == 130
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["interrupted"] and summary["stopped_by"] == "SIGHUP", summary
    assert not [p for p in folder.iterdir() if ".tmp" in p.name or ".partial" in p.name]


HOST_STOP_S = 1.3  # how long the host is stopped each time: longer than its 1 s reply and write timeouts


@requires_avr
@pytest.mark.slow
def test_a_stopped_host_is_not_a_failed_board(tmp_path):
    """``hil --emulate``: the host process is stopped (SIGSTOP) three times for longer than its
    timeouts, each time at a tick its progress bar has shown, and continued: the run is whole, not
    interrupted, no reconnect, no sample lost, and nothing reported a stalled emulator."""
    from hardware.emulator import REPLY_TIMEOUT_S

    assert HOST_STOP_S > max(REPLY_TIMEOUT_S, T.WRITE_TIMEOUT_S)
    folder = tmp_path / "out"
    proc, master = _run_on_pty(["hil", "--emulate", "step", "--duration", "4", "--out", str(folder)], tmp_path)
    text = ""
    try:
        for at in (60, 160, 260):
            text = _read_until(master, proc, lambda s, at=at: _ticks(s) >= at, text)
            proc.send_signal(signal.SIGSTOP)
            time.sleep(HOST_STOP_S)  # the length of the stop (what is tested), not a wait for the process
            proc.send_signal(signal.SIGCONT)
        text = _read_until(master, proc, lambda s: "wrote " in s, text)
        code = proc.wait(timeout=120)
        text += _drain(master).decode(errors="replace")
    finally:
        if proc.poll() is None:
            proc.kill()
        os.close(master)
    assert code == 0, text[-800:]
    assert "stopped answering" not in text and "link lost" not in text and "reconnect" not in text, text[-800:]
    summary = json.loads((folder / "summary.json").read_text())
    assert not summary["interrupted"], summary
    link = summary["meta"]["hil"]["link"]
    assert link["reconnects"] == 0 and link["samples_lost"] == 0 and link["rx_sync_timeouts"] == 0, link
    assert summary["meta"]["hil"]["reconnects"] == []
