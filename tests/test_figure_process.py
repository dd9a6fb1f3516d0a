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


def test_the_early_list_is_the_commands_that_draw_a_simulated_run():
    from smajoint_mj.cli import main as cli_main
    from smajoint_mj.cli.common import build_parser
    from smajoint_mj.io.figure_process import EARLY_COMMANDS

    parser = build_parser("x")
    sub = next(a for a in parser._actions if a.dest == "command")
    drawing = {name for name, p in sub.choices.items()
               if p.get_default("handler") in (cli_main.cmd_experiment, cli_main.cmd_design_sweep)}
    assert drawing == EARLY_COMMANDS


def test_a_command_that_fails_before_its_run_leaves_no_figure_process(tmp_path):
    """`step` with a bad value: the early process is killed and reaped; the caller reading the
    command's stderr to its end waits for the command only."""
    probe = ("import os, sys; from smajoint_mj.io import figure_process as fp; from smajoint_mj import __main__ as m\n"
             "code = m.main(sys.argv[1:])\n"
             "try:\n    os.waitpid(-1, os.WNOHANG); left = 'a child left'\n"
             "except ChildProcessError:\n    left = 'no child left'\n"
             "print(left, fp._early['process'] is None, flush=True)")
    r = subprocess.run([sys.executable, "-c", probe, "step", "--set", "wire.length_mm=-5", "--out",
                        str(tmp_path / "run")], capture_output=True, text=True, timeout=300)
    assert r.stderr.count("\n") == 1 and "wire.length_mm" in r.stderr, r.stderr
    assert r.returncode == 2
    assert "no child left True" in r.stdout  # it was started early, then killed and reaped
    assert not (tmp_path / "run").exists()


def test_the_entry_point_starts_it_early_only_for_a_command_that_draws():
    probe = ("import json, sys; from smajoint_mj.io import figure_process as fp\n"
             "out = {}\n"
             "for argv in (['step'], ['step', '--no-figure'], ['params'], ['sine', '--help'], ['design-sweep']):\n"
             "    fp.start_early(argv); p = fp._early['process']; out[' '.join(argv)] = p is not None\n"
             "    fp.discard()\n"
             "print(json.dumps(out))")
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout) == {"step": True, "step --no-figure": False, "params": False, "sine --help": False,
                                    "design-sweep": True}
