"""The figure drawn by a forked process (smajoint_mj.io.figure_process): the same PNG as drawn in
the command's own process, matplotlib never loaded by the command, a dead or signalled helper
process costs no figure, and none is left behind.

Each case runs in a fresh single-threaded process (a pytest worker has threads of its own)."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.skipif(sys.platform != "linux" or (os.cpu_count() or 1) < 2,
                                reason="the figure process forks on Linux with a second core only")

SCRIPT = r"""
import json, os, signal, sys
from pathlib import Path
from smajoint_mj.io import figure_process
out = Path(sys.argv[1]); case = sys.argv[2]
fp = figure_process.start()
from smajoint_mj.core.params import JointParams
from smajoint_mj.experiments.paper import run_experiment
from smajoint_mj.sim.plant import SimPlant
p = JointParams()
run = run_experiment("step", SimPlant(p), p, duration=0.3)
pid = fp.pid
if case == "killed":
    os.kill(pid, signal.SIGKILL)
elif case == "signalled":
    for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        os.kill(pid, s)
mpl_before = "matplotlib" in sys.modules
if case == "closed":
    fp.close()
    by_child = None
else:
    by_child = fp.draw(run, out / "child.png")
    figure_process.draw(run, out / "fallback.png", fp)  # fp is spent: drawn here
alive = True
try:
    os.kill(pid, 0)
except ProcessLookupError:
    alive = False
print(json.dumps({"by_child": by_child, "mpl_before_draw": mpl_before, "child_alive": alive,
                  "failure": fp.failure[:200]}))
"""


def run_case(tmp_path, case: str) -> dict:
    r = subprocess.run([sys.executable, "-c", SCRIPT, str(tmp_path), case], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_the_child_draws_the_same_png_and_the_command_never_loads_matplotlib(tmp_path):
    r = run_case(tmp_path, "ok")
    assert r["by_child"] is True and not r["mpl_before_draw"] and not r["child_alive"]
    child, here = (tmp_path / "child.png").read_bytes(), (tmp_path / "fallback.png").read_bytes()
    assert child[:8] == b"\x89PNG\r\n\x1a\n"
    assert child == here  # the forked process drew exactly what the command would have drawn


@pytest.mark.parametrize("case", ["killed", "signalled"])
def test_a_dead_or_signalled_child_costs_no_figure(tmp_path, case):
    r = run_case(tmp_path, case)
    if case == "killed":
        assert r["by_child"] is False  # it died: the command drew the figure itself
        assert not (tmp_path / "child.png").exists() or (tmp_path / "child.png").stat().st_size == 0
    else:
        assert r["by_child"] is True  # it ignores the command's signals: the command owns them
    assert (tmp_path / "fallback.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not r["child_alive"]


def test_a_child_closed_without_a_run_is_reaped(tmp_path):
    r = run_case(tmp_path, "closed")
    assert not r["child_alive"]


def test_the_step_command_writes_its_figure_through_the_child(tmp_path):
    r = subprocess.run([sys.executable, "-m", "smajoint_mj", "step", "--duration", "0.3", "--out",
                        str(tmp_path / "run")], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    png = tmp_path / "run" / "step.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == ["step.csv", "step.png", "summary.json"]
