"""SIGINT, SIGTERM and SIGHUP at several moments of a run: no file under its final name is ever cut.

Each run is a real ``smajoint`` process whose stderr is a pseudo-terminal, so that its tqdm
progress bar is on and says how far the run is (a signal "mid-run" is sent once the bar shows
that many ticks). "final-write" sends the signal while a result file is being written (its
temporary name is in the folder). The other moments are the ones the process names itself
(``SMAJOINT_MOMENTS``, ``SMAJOINT_PAUSE_AT``: it waits at that moment until the signal comes), so
no test guesses from a delay where the process is. Afterwards every file under its final name must be whole and
parseable, the summary must say the run was interrupted, by which signal, and what was cut, and the
CSV must have exactly the rows the summary says.
"""
from __future__ import annotations

import csv
import fcntl
import json
import os
import pty
import re
import signal
import struct
import subprocess
import sys
import termios
import threading
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SIGNALS = ["SIGINT", "SIGTERM", "SIGHUP"]
PNG_END = b"IEND\xaeB`\x82"


class Run:
    """``smajoint ARGV`` with stderr on a pty (its progress bar on), read as it comes; the process
    marks its moments on stderr, and waits at ``pause_at`` until it gets a signal."""

    def __init__(self, argv: list[str], cwd: Path, pause_at: str | None = None) -> None:
        master, slave = pty.openpty()
        # a pty starts 0 x 0, and tqdm draws nothing in 0 columns
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 50, 200, 0, 0))
        env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg", "SMAJOINT_MOMENTS": "1"}
        if pause_at:
            env["SMAJOINT_PAUSE_AT"] = pause_at
        self.stdout = open(cwd / "stdout.txt", "w")  # noqa: SIM115 - closed in finish()
        self.proc = subprocess.Popen([sys.executable, "-m", "smajoint_mj", *argv], cwd=cwd, env=env,
                                     stdin=subprocess.DEVNULL, stdout=self.stdout, stderr=slave)
        os.close(slave)
        self.master, self.text = master, ""
        self.changed = threading.Condition()
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self) -> None:
        while True:
            try:
                data = os.read(self.master, 4096)
            except OSError:
                data = b""
            with self.changed:
                self.text += data.decode(errors="replace")
                self.changed.notify_all()
            if not data:
                return

    def ticks(self) -> int:
        """The largest tick count any progress bar has shown."""
        return max((int(n) for n in re.findall(r"(\d+)/\d+ \[", self.text)), default=0)

    def wait_for(self, condition, timeout: float = 300.0, what: str = "") -> None:
        """Until ``condition()`` holds: looked at again at every byte the process writes, and at least
        every millisecond (a file it writes); the timeout only bounds a hung process."""
        deadline = time.monotonic() + timeout
        with self.changed:
            while not condition():
                assert self.proc.poll() is None, f"ended (exit {self.proc.returncode}) before {what}: {self.text[-500:]}"
                assert time.monotonic() < deadline, f"no {what} within {timeout:g} s"
                self.changed.wait(0.001)

    def at(self, moment: str) -> bool:
        return f"smajoint: moment {moment}" in self.text

    def finish(self, timeout: float = 120.0) -> int:
        try:
            return self.proc.wait(timeout=timeout)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
            self.stdout.close()
            self.reader.join(timeout=10)  # the pty reports EIO once the process's side is closed
            os.close(self.master)


def _temporaries(folder: Path) -> list[Path]:
    return [p for p in folder.rglob("*") if ".tmp" in p.name] if folder.exists() else []


def signal_at(run: Run, sig: str, moment: str, folder: Path, ticks: int = 0) -> None:
    if moment == "mid-run":
        run.wait_for(lambda: run.ticks() >= ticks, what=f"{ticks} ticks")
    elif moment == "final-write":  # a CSV or PNG under its temporary name: the write is going on
        run.wait_for(lambda: any(p.suffix in (".csv", ".png") for p in _temporaries(folder)),
                     what="a result file being written")
    else:  # a moment the process names (and waits at)
        run.wait_for(lambda: run.at(moment), what=f"the moment '{moment}'")
    run.proc.send_signal(getattr(signal, sig))


def read_csv(path: Path) -> list[dict]:
    """Every row, checked whole: as many fields as the header, every field a number."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    for i, row in enumerate(body):
        assert len(row) == len(header), f"{path}: row {i + 1} has {len(row)} of {len(header)} fields"
    return [dict(zip(header, row)) for row in body]


def check_folder(folder: Path, name: str, sig: str, complete: bool | None = None) -> dict:
    """``folder`` of one interrupted run: whole files, the summary naming ``sig``; returns the summary."""
    assert not _temporaries(folder), _temporaries(folder)
    summary = json.loads((folder / "summary.json").read_text())
    rows = read_csv(folder / f"{name}.csv")
    for row in rows:
        float(row["time_s"]), float(row["theta_deg"])
    planned = round(summary["meta"]["duration_s"] / summary["meta"]["period_s"]) + 1
    if (folder / f"{name}.png").exists():
        png = (folder / f"{name}.png").read_bytes()
        assert png.startswith(b"\x89PNG") and png.endswith(PNG_END), "a cut PNG"
    if not summary["interrupted"]:  # ended before the signal (another run of `paper`): whole
        assert complete is not True and len(rows) == planned
        return summary
    assert summary["stopped_by"] == sig, summary
    cut = summary["cut"]
    if cut.startswith("nothing"):  # the signal came while the results were written
        assert len(rows) == planned and complete is not False, (cut, len(rows))
    else:
        n, m = map(int, re.match(r"(\d+) of (\d+) ticks", cut).groups())
        assert n == len(rows) and m == planned and n < m and complete is not True, (cut, len(rows))
    return summary


@pytest.mark.parametrize("sig", SIGNALS)
@pytest.mark.parametrize("moment, ticks", [("mid-run", 150), ("late", 4000), ("final-write", 0)])
def test_step_keeps_whole_files_on_every_signal(tmp_path, sig, moment, ticks):
    folder = tmp_path / "out"
    # the whole staircase, 6001 ticks, on the full 3-DOF model: the slaved default runs it in ~2 s,
    # too fast to send a signal at a chosen tick; the files are written the same way on both
    run = Run(["step", "--preset", "full", "--out", str(folder)], tmp_path)
    signal_at(run, sig, "mid-run" if moment == "late" else moment, folder, ticks)
    code = run.finish()
    assert code == 130, run.text[-800:]
    assert "interrupted" in run.text and "Traceback" not in run.text
    # the bar shows at least that many ticks done; the run may have gone on to its end meanwhile
    summary = check_folder(folder, "step", sig, complete=True if moment == "final-write" else None)
    assert summary["interrupted"]
    if not summary["cut"].startswith("nothing"):  # it was cut where the bar said: at or after its ticks
        assert summary["cut"].startswith(tuple(str(n) for n in range(ticks, 6001))), summary["cut"]


@pytest.mark.parametrize("sig", SIGNALS)
def test_a_signal_while_the_modules_load_ends_quietly(tmp_path, sig):
    """At the entry point's first moment (numba and MuJoCo not yet imported): exit 130, one line, no folder."""
    folder = tmp_path / "out"
    run = Run(["step", "--duration", "20", "--out", str(folder)], tmp_path, pause_at="start")
    signal_at(run, sig, "start", folder)
    code = run.finish()
    assert code == 130 and "Traceback" not in run.text and "KeyboardInterrupt" not in run.text, run.text[-500:]
    assert f"smajoint: interrupted ({sig}) while starting; nothing was written" in run.text
    assert not folder.exists()


@pytest.mark.parametrize("sig", SIGNALS)
@pytest.mark.parametrize("moment", ["command", "run"])
def test_a_signal_before_the_run_leaves_nothing_half_written(tmp_path, sig, moment):
    """Before the command line is read ("command": nothing written), or with the model built and
    no tick yet ("run": a whole folder of 0 rows that says so); exit 130 either way."""
    folder = tmp_path / "out"
    run = Run(["step", "--duration", "20", "--out", str(folder)], tmp_path, pause_at=moment)
    signal_at(run, sig, moment, folder)
    code = run.finish()
    assert code == 130 and "Traceback" not in run.text, run.text[-500:]
    if moment == "command":
        assert f"smajoint: interrupted ({sig}); nothing was written" in run.text, run.text[-500:]
        assert not folder.exists()
    else:
        summary = check_folder(folder, "step", sig, complete=False)
        assert summary["cut"].startswith("0 of 2001 ticks recorded before the first tick"), summary["cut"]


@pytest.mark.parametrize("sig", SIGNALS)
@pytest.mark.parametrize("moment", ["written", "exit"])
def test_a_signal_after_the_results_says_they_are_complete(tmp_path, sig, moment):
    """Once every file is written ("written"), or while the interpreter shuts down ("exit", where
    Python would restore the default disposition): exit 130, the line saying the results are complete."""
    folder = tmp_path / "out"
    run = Run(["step", "--duration", "1", "--out", str(folder)], tmp_path, pause_at=moment)
    signal_at(run, sig, moment, folder)
    code = run.finish()
    assert code == 130 and "Traceback" not in run.text, run.text[-500:]
    said = [line for line in run.text.splitlines() if line.startswith(f"smajoint: interrupted ({sig})")]
    assert len(said) == 1 and said[0].rstrip().endswith("complete"), run.text[-500:]
    summary = check_folder(folder, "step", sig)  # not interrupted: every planned row
    assert not summary["interrupted"]  # the summary was written before the signal: the run was whole
    assert (folder / "step.png").exists()


@pytest.mark.slow
@pytest.mark.parametrize("sig", SIGNALS)
def test_paper_keeps_whole_files_on_every_signal(tmp_path, sig):
    folder = tmp_path / "out"
    # on the full 3-DOF model: the slaved default can finish a worker's run before the signal
    run = Run(["paper", "--preset", "full", "--jobs", "2", "--out", str(folder)], tmp_path)
    signal_at(run, sig, "mid-run", folder, 300)
    code = run.finish()
    assert code == 130 and "interrupted" in run.text and "Traceback" not in run.text, run.text[-800:]
    summaries = [check_folder(sub, sub.name.split("-0")[0].replace("hz", ""), sig)
                 for sub in sorted(folder.iterdir())
                 if (sub / "summary.json").exists() and sub.name != "design-sweep"]
    assert any(s["interrupted"] for s in summaries), "no run of paper was cut"
    sweep = folder / "design-sweep"  # a static sweep (no time axis), done or not begun: whole either way
    if (sweep / "summary.json").exists():
        json.loads((sweep / "summary.json").read_text())
        assert read_csv(sweep / "design-sweep.csv"), "an empty design sweep"
    assert not _temporaries(folder), _temporaries(folder)


@pytest.mark.slow
@pytest.mark.parametrize("sig", SIGNALS)
@pytest.mark.parametrize("moment", ["mid-run", "final-write"])
def test_sweep_keeps_whole_files_on_every_signal(tmp_path, sig, moment):
    folder = tmp_path / "out"
    run = Run(["sweep", "step", "--duration", "3" if moment == "final-write" else "30", "--jobs", "2",
               "--vary", "wire.length_mm=70,80,90", "--out", str(folder)], tmp_path)
    if moment == "mid-run":  # a sweep's bar moves only when a batch ends: signal once a worker's batch runs
        signal_at(run, sig, "run", folder)
    else:
        signal_at(run, sig, "final-write", folder)
    code = run.finish()
    assert code == 130 and "Traceback" not in run.text, run.text[-800:]
    assert not _temporaries(folder)
    summary = json.loads((folder / "summary.json").read_text())
    rows = read_csv(folder / "sweep.csv")
    assert len(rows) == 3 and summary["interrupted"] and summary["stopped_by"] == sig
    done = [r for r in rows if r["status"] == "ok"]
    assert len(done) == summary["variants_done"]
    if moment == "final-write":
        assert len(done) == 3
    for r in rows:
        assert (r["status"] == "ok") == (r["rmse_deg"] != "nan"), r


@pytest.mark.avr
@pytest.mark.slow
@pytest.mark.parametrize("sig", SIGNALS)
@pytest.mark.parametrize("moment", ["mid-run", "final-write"])
def test_hil_emulate_keeps_whole_files_on_every_signal(tmp_path, sig, moment):
    """The firmware in simavr: the run's CSV and samples.csv whole, the summary interrupted, and the
    emulated board left at zero duty (the harness reports its outputs after the host's BYE)."""
    folder = tmp_path / "out"
    run = Run(["hil", "--emulate", "step", "--duration", "3", "--out", str(folder)], tmp_path)
    signal_at(run, sig, moment, folder, 100)
    code = run.finish(timeout=120)
    assert code == 130 and "Traceback" not in run.text, run.text[-800:]
    check_folder(folder, "step", sig, complete=(moment == "final-write"))
    samples = read_csv(folder / "samples.csv")
    assert samples and all(float(r["theta_deg"]) == float(r["theta_deg"]) for r in samples)
    assert "emulated UNO at exit" in run.text, run.text[-800:]
    assert "D9 duty 0, D10 duty 0, fan off, LED off" in run.text, run.text[-800:]
