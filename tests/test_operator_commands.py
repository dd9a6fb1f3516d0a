"""The operator's commands on the real loop and the real joint (no browser): stop, set-point, gains;
and ``--serve`` on the command line: one-line mistakes, and no web stack without it."""
from __future__ import annotations

import subprocess
import sys
import threading

import numpy as np
import pytest

from controllers.registry import ControllerParamError, make_controller, retune
from smajoint_mj.core.params import JointParams
from smajoint_mj.experiments.operator import CommandRefused, OperatorCommands, RunControls
from smajoint_mj.experiments.paper import EXPERIMENTS, run_experiment
from smajoint_mj.sim.plant import SimPlant

STEP = RunControls("pi", True, ("kp", "ki", "kc"))


def smajoint(*args):
    code = "import sys; from smajoint_mj.cli.main import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=300)


class At:
    """An on_tick that submits a command once the run reaches ``t_s`` (from the loop's thread, as a
    page's thread would between two ticks)."""

    def __init__(self, commands, t_s, *command):
        self.commands, self.t_s, self.command, self.done = commands, t_s, command, False

    def __call__(self, k, row):
        if not self.done and row["time_s"] >= self.t_s:
            self.done = True
            self.commands.submit(*self.command, who="test")


def test_a_stop_ends_the_run_as_ctrl_c_does_with_the_plant_closed(params):
    commands = OperatorCommands(STEP)
    plant = SimPlant(params)
    closed = []
    close = plant.close
    plant.close = lambda: (closed.append(True), close())
    run = run_experiment("step", plant, params, duration=5.0, commands=commands,
                         on_tick=At(commands, 1.0, "stop"))
    rec = run.recording
    assert rec.interrupted and rec.stopped_by == "operator" and closed == [True]
    # submitted after the tick at t = 1.00 s, applied at the next one, which is not recorded
    assert rec["time_s"][-1] == pytest.approx(1.0)
    (entry,) = commands.log
    assert entry["action"] == "stop" and entry["who"] == "test" and entry["t_s"] == pytest.approx(1.01)


def test_the_set_point_holds_from_the_tick_it_is_applied_at(params):
    commands = OperatorCommands(STEP)
    run = run_experiment("step", SimPlant(params), params, duration=8.0, commands=commands,
                         on_tick=At(commands, 2.0, "setpoint", -20))
    t, ref, theta = (run.recording[c] for c in ("time_s", "theta_ref_deg", "theta_deg"))
    assert np.all(ref[t <= 2.0] == 10.0) and np.all(ref[t > 2.0] == -20.0)  # staircase first, then ours
    assert theta[-1] < -10.0  # the joint went there (the paper's PI, step gains)


def test_commands_the_run_cannot_take_are_refused_and_logged():
    commands = OperatorCommands(RunControls("pi", False, ("kp", "ki", "kc")))
    with pytest.raises(CommandRefused, match="no set-point"):
        commands.submit("setpoint", 5.0, who="tab 1")
    with pytest.raises(CommandRefused, match=r"'kp' = 500 is outside \[0, 100\]"):
        commands.submit("gains", {"kp": 500}, who="tab 1")
    with pytest.raises(CommandRefused, match="cannot be changed while the run goes on"):
        OperatorCommands(RunControls("cascade", True, ("kp", "ki", "kff"))).submit("gains", {"margin_k": 1})
    with pytest.raises(CommandRefused, match="cannot be changed"):
        OperatorCommands(RunControls(None, True)).submit("gains", {"kp": 1})
    assert [e["result"].split(":")[0] for e in commands.log] == ["refused", "refused"]
    assert commands._pending == []  # nothing refused reaches the loop


@pytest.mark.parametrize("name", ["pi", "signed-pi", "bias-pi", "safe-bias-pi", "cascade"])
def test_retune_changes_the_running_law_and_keeps_its_integral(name, params):
    c = make_controller(name, params=params)
    for _ in range(50):
        c.update(10.0, 0.0, 0.01)
    law = getattr(c, "pi", c)
    law = law.left if hasattr(law, "left") else law
    integral = law.integral if np.ndim(law.integral) == 0 else law.integral.copy()
    retune(c, name, {"kp": 0.5, "ki": 0.2})
    assert law.kp == 0.5 and law.ki == 0.2 and law.kc == pytest.approx(0.4)  # kC = kI / kP (Section 3.3)
    assert np.all(law.integral == integral)
    with pytest.raises(ControllerParamError, match="outside"):
        retune(c, name, {"kp": -1.0})


def test_a_gain_change_changes_the_duty_on_the_next_tick(params):
    commands = OperatorCommands(STEP)
    c = make_controller("pi", {"kp": 0.125, "ki": 0.0}, params=params)
    commands.apply(0.0, c)
    d0 = c.update(10.0, 8.0, 0.01)[0]  # kp * 2 deg
    commands.submit("gains", {"kp": 0.25}, who="tab 1")
    commands.apply(0.01, c)
    d1 = c.update(10.0, 8.0, 0.01)[0]
    assert d0 == pytest.approx(0.25) and d1 == pytest.approx(0.5)
    assert commands.log[-1]["result"] == "applied" and commands.log[-1]["t_s"] == 0.01


def test_commands_from_another_thread_all_arrive_once():
    commands = OperatorCommands(STEP)
    c = make_controller("pi")
    threads = [threading.Thread(target=lambda i=i: [commands.submit("setpoint", i * 100 + j, who=f"t{i}")
                                                    for j in range(50)]) for i in range(4)]
    for th in threads:
        th.start()
    for k in range(10_000):
        commands.apply(k * 0.01, c)
        if not any(th.is_alive() for th in threads) and not commands._pending:
            break
    for th in threads:
        th.join()
    commands.apply(1e6, c)
    values = sorted(e["value"] for e in commands.log)
    assert values == sorted(i * 100 + j for i in range(4) for j in range(50))


@pytest.mark.parametrize("value, message", [
    ("abc", "--serve expects [HOST:]PORT"),
    ("70000", "the port must be in 0..65535"),
    ("no-such-host.invalid:8080", "cannot listen there"),
])
def test_serve_mistakes_are_one_line(value, message, tmp_path):
    proc = smajoint("step", "--duration", "0.1", "--serve", value, "--out", str(tmp_path / "r"), "--no-figure")
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("smajoint: error:") and message in lines[0], proc.stderr


def test_serve_is_refused_on_a_mechanism_run(tmp_path):
    proc = smajoint("open-loop", "--mechanism", "finger", "--duration", "0.1", "--serve", "0",
                    "--out", str(tmp_path / "r"), "--no-figure")
    assert proc.returncode == 2 and proc.stderr.startswith("smajoint: error: --serve does not apply"), proc.stderr


def test_a_run_without_serve_imports_no_web_stack(tmp_path):
    code = ("import sys; from smajoint_mj.cli.main import main; code = main(sys.argv[1:]); "
            "web = sorted(m for m in sys.modules if m.split('.')[0] in ('fastapi', 'uvicorn', 'starlette') "
            "or m.startswith('smajoint_mj.io.serve')); print('WEB', web); sys.exit(code)")
    proc = subprocess.run([sys.executable, "-c", code, "step", "--duration", "0.2", "--out", str(tmp_path / "r"),
                           "--no-figure"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "WEB []" in proc.stdout


def test_set_point_runs_are_the_step_experiments():
    assert [n for n, e in EXPERIMENTS.items() if e.setpoint] == ["step", "single-step"]


@pytest.fixture
def params():
    return JointParams()
