#!/usr/bin/env python3
"""Speed and accuracy of the simulation, measured in one run on this machine.

    python scripts/bench.py            # the table
    python scripts/bench.py --json     # one JSON object
    python scripts/bench.py --docs docs/results/speed.md   # the table, also as the docs' results page
    python scripts/bench.py --quick    # shorter runs, for a smoke test
    python scripts/bench.py --only learning   # only the gymnasium env, and sweep and tune with / without Ray
    python scripts/bench.py --only identify [--quick]   # only identify: 6 parameters from 3 excite logs
    python scripts/bench.py --only control    # only the controllers' update time against the 10 ms period
    python scripts/bench.py --only sweep      # only the 128-variant sweep on 1 and on 2 cores
    python scripts/bench.py --only mechanisms # only the finger (x real time) and batched mechanisms

Every number is measured here, now; ratios are between numbers of this same run. Timings are
the best of 2-3 repeats: this machine's speed varies from second to second.

The default stepping is the slaved scheme; "full" is the 3-DOF MuJoCo model it is
checked against, and "bare mj_step" is MuJoCo's own step on that full model at its 0.2 ms:
the cost of the literal model with no work of ours. Throughput is in joint-seconds simulated per
wall-second; one process is one core.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))  # the reduced-order reference model lives with the tests

import mujoco  # noqa: E402

from smajoint_mj.core import kernels  # noqa: E402
from smajoint_mj.core.params import JointParams  # noqa: E402
from smajoint_mj.experiments.batch import run_batch  # noqa: E402
from smajoint_mj.experiments.paper import run_experiment  # noqa: E402
from smajoint_mj.sim.joint import SimJoint  # noqa: E402
from smajoint_mj.sim.plant import SimPlant  # noqa: E402
from smajoint_mj.studies.sweep import run_sweep  # noqa: E402
from smajoint_mj.studies.tune import tune  # noqa: E402


def with_dt(p: JointParams, dt: float) -> JointParams:
    return p.with_overrides({"sim": {"timestep_s": dt}})


def exact_sensor(p: JointParams) -> JointParams:
    """Accuracy runs measure the integrator, not the ADC: no quantisation."""
    return p.with_overrides({"sensor": {"quantize": False}})


def rms(a, b) -> float:
    n = min(len(a), len(b))
    return float(np.sqrt(np.mean((np.asarray(a[:n]) - np.asarray(b[:n])) ** 2)))


def timed(fn, repeat: int = 1):
    """(result, wall seconds): the best of ``repeat`` runs (this machine's speed varies from second
    to second; the fastest run is the one least disturbed, as timeit does)."""
    best, out = math.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return out, best


FULL = {"sim": {"scheme": "full", "timestep_s": 2e-4}}  # the reference: today's literal 3-DOF model


def full_model(p: JointParams | None = None) -> JointParams:
    return (p or JointParams()).with_overrides(FULL)


def bare_steps_per_s(n: int) -> tuple[float, float]:
    """mj_step on the full joint model: n steps in MuJoCo's own C loop, and in a Python loop."""
    j = SimJoint(full_model())
    m, d = j.model, j.data
    mujoco.mj_step(m, d, nstep=100)
    _, wall = timed(lambda: mujoco.mj_step(m, d, nstep=n), 5)
    c_loop = n / wall

    def py_loop():
        for _ in range(n):
            mujoco.mj_step(m, d)

    _, wall = timed(py_loop, 3)
    return c_loop, n / wall


REPEAT = 3


def staircase(p: JointParams, duration: float, make_plant=None, repeat: int = REPEAT):
    make_plant = make_plant or (lambda: SimPlant(p))
    return timed(lambda: run_experiment("step", make_plant(), p, duration=duration), repeat)


def bare_batch_steps_per_s(n_joints: int, n_steps: int) -> float:
    """mj_step (C loop) on one MuJoCo model holding ``n_joints`` full joints: model steps per second."""
    from smajoint_mj.sim.batch import build_batch_model

    m = build_batch_model([full_model()] * n_joints)
    d = mujoco.MjData(m)
    mujoco.mj_step(m, d, nstep=10)
    _, wall = timed(lambda: mujoco.mj_step(m, d, nstep=n_steps), 3)
    return n_steps / wall


def startup(duration: float = 0.5, repeat: int = 3) -> dict:
    """``smajoint step --duration 0.5`` as a whole process, and its import and compile shares."""
    cmd = [sys.executable, "-m", "smajoint_mj", "step", "--duration", f"{duration:g}"]
    env = dict(os.environ, PYTHONPATH=str(ROOT))

    def once(*extra):
        with tempfile.TemporaryDirectory() as tmp:
            cpu0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            r = subprocess.run([*cmd[:1], *extra, *cmd[1:], "--out", tmp], capture_output=True, text=True,
                               cwd=ROOT, env=env, check=True)
            wall = time.perf_counter() - t0
            cpu1 = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpu = cpu1.ru_utime - cpu0.ru_utime + cpu1.ru_stime - cpu0.ru_stime
            return wall, r.stderr, cpu

    def bare():  # the floor: a Python that imports MuJoCo and numpy, and nothing of ours
        cpu0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", "import mujoco, numpy"], capture_output=True, cwd=ROOT, env=env,
                       check=True)
        wall = time.perf_counter() - t0
        cpu1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        return wall, cpu1.ru_utime - cpu0.ru_utime + cpu1.ru_stime - cpu0.ru_stime

    once()  # warm: the disk cache and matplotlib's font cache exist after one run
    runs, floor = [], []
    for _ in range(repeat):  # interleaved: both see the same moments of a loaded machine
        runs.append(once())
        floor.append(bare())
    # the CPU time of the process is less disturbed by other load on the machine than its wall time
    out = {"startup_step_0p5_s": min(w for w, _, _ in runs), "startup_step_0p5_cpu_s": min(c for _, _, c in runs),
           "startup_bare_import_s": min(w for w, _ in floor), "startup_bare_import_cpu_s": min(c for _, c in floor)}
    out["startup_vs_bare_import"] = out["startup_step_0p5_s"] / out["startup_bare_import_s"]
    out["startup_vs_bare_import_cpu"] = out["startup_step_0p5_cpu_s"] / out["startup_bare_import_cpu_s"]
    # import share: the sum of the top-level imports' cumulative times (python -X importtime); it
    # includes the modules numba imports while it loads the cached kernel, so it overlaps the next
    _, err, _ = once("-X", "importtime")
    total = 0
    for line in err.splitlines():
        parts = line[len("import time:"):].split("|") if line.startswith("import time:") else []
        if len(parts) == 3 and parts[1].strip().isdigit() and not parts[2].startswith("  "):
            total += int(parts[1])  # a top-level import (nested ones are indented further)
    out["startup_import_s"] = total * 1e-6
    # compile share: the first stepping call of a process that compiles from the first step (numba
    # loading its cache) minus a second; a short run like the one above stays in Python and skips it
    probe = ("import time; from smajoint_mj.sim.joint import SimJoint; j = SimJoint(); t0 = time.perf_counter(); "
             "j.advance(0.01, 0, 0); t1 = time.perf_counter(); j.advance(0.01, 0, 0); t2 = time.perf_counter(); "
             "print(t1 - t0 - (t2 - t1))")
    compiled_env = dict(env, SMAJOINT_KERNELS="compiled")
    out["startup_compile_s"] = min(float(subprocess.run([sys.executable, "-c", probe], capture_output=True,
                                                        text=True, cwd=ROOT, env=compiled_env,
                                                        check=True).stdout)
                                   for _ in range(repeat))
    return out


def log_startup(r: dict, log) -> None:
    log(f"smajoint step --duration 0.5: {r['startup_step_0p5_s']:.2f} s wall, {r['startup_step_0p5_cpu_s']:.2f} s CPU "
        f"(imports {r['startup_import_s']:.2f} s; numba's cache load, which a short run skips, "
        f"{r['startup_compile_s']:.2f} s); "
        f"bare 'import mujoco, numpy' {r['startup_bare_import_s']:.2f} s wall, "
        f"{r['startup_bare_import_cpu_s']:.2f} s CPU -> {r['startup_vs_bare_import']:.1f}x wall, "
        f"{r['startup_vs_bare_import_cpu']:.1f}x CPU")


def reduced_plant(p, dt, k):
    from reduced_model import ReducedPlant

    return ReducedPlant(p, dt=dt, transmission_m_per_rad=k)


def sweep_bench(duration: float, log) -> dict:
    """The same 2 x 64 variants on 1 core and on 2, through the one executor as a command runs it:
    the pool is started once, then serves every sweep (its start-up is measured on its own, and in
    the whole-process ratio)."""
    from smajoint_mj.studies.executor import Executor

    cores = min(2, os.cpu_count() or 1)
    base = JointParams()
    variants = [base.with_overrides({"wire": {"prestress_mpa": 40.0 + i * 0.1}}) for i in range(128)]
    r = {"cores_used": cores}
    run_sweep("step", variants[:2], duration=0.1, jobs=1)  # the caches warm outside the timings
    with Executor(1) as one, Executor(cores) as two:
        t0 = time.perf_counter()
        run_sweep("step", variants[:2 * cores], duration=0.1, executor=two)  # the pool's start
        r["sweep_pool_start_s"] = time.perf_counter() - t0
        w1 = w2 = w2_fresh = math.inf
        for _ in range(3):  # interleaved, so that all see the same moments of a loaded machine
            w1 = min(w1, timed(lambda: run_sweep("step", variants, duration=duration, executor=one))[1])
            w2 = min(w2, timed(lambda: run_sweep("step", variants, duration=duration, executor=two))[1])
            # a pool of its own for this one sweep (forked, torn down after): what a pool per call costs
            w2_fresh = min(w2_fresh, timed(lambda: run_sweep("step", variants, duration=duration, jobs=cores))[1])
        # the machine's own ceiling: a fixed loop of pure arithmetic, 2 tasks on 1 process and on 2
        c1 = c2 = math.inf
        for _ in range(3):
            c1 = min(c1, timed(lambda: one.map(_spin, [3_000_000] * 2))[1])
            c2 = min(c2, timed(lambda: two.map(_spin, [3_000_000] * 2))[1])
    r["sweep_wall_1core_s"], r["sweep_wall_2core_s"] = w1, w2
    r["two_core_speedup"] = w1 / w2
    r["two_core_speedup_pool_per_sweep"] = w1 / w2_fresh
    r["two_core_speedup_arithmetic"] = c1 / c2

    def command(jobs):  # `smajoint sweep` as a whole process: imports, the pool's start, the files
        def once():
            with tempfile.TemporaryDirectory() as tmp:
                subprocess.run([sys.executable, "-m", "smajoint_mj", "sweep", "step", "--duration", f"{duration:g}",
                                "--vary", "wire.prestress_mpa=40:52.7:128", "--jobs", str(jobs), "--out", tmp],
                               check=True, capture_output=True, cwd=ROOT)
        return timed(once, 1)[1]
    c1 = c2 = math.inf
    for _ in range(2):
        c1, c2 = min(c1, command(1)), min(c2, command(cores))
    r["sweep_command_1core_s"], r["sweep_command_2core_s"] = c1, c2
    r["two_core_speedup_command"] = c1 / c2
    log(f"sweep of 128 variants: {w1:.2f} s on 1 core, {w2:.2f} s on {cores} -> {r['two_core_speedup']:.2f}x "
        f"(pure arithmetic: {r['two_core_speedup_arithmetic']:.2f}x; "
        f"{r['two_core_speedup_pool_per_sweep']:.2f}x with a pool of its own; the pool's start "
        f"{r['sweep_pool_start_s']:.2f} s, once per command); `smajoint sweep` as a whole "
        f"process: {c1:.2f} s on 1, {c2:.2f} s on {cores} -> {r['two_core_speedup_command']:.2f}x")
    return r


def _spin(n: int) -> int:
    """A fixed amount of arithmetic (no memory traffic): what 2 cores give at best."""
    x = 0
    for i in range(n):
        x = (x * 31 + i) & 0xFFFF
    return x


SWEEP_ROWS = [
    ("sweep of 128 variants, 1 core, wall s", "sweep_wall_1core_s", ""),
    ("sweep of 128 variants, 2 cores, wall s", "sweep_wall_2core_s", ""),
    ("2 cores / 1 core (sweep)", "two_core_speedup", ">= 1.8"),
    ("  the pool's start (once per command), s", "sweep_pool_start_s", ""),
    ("  the same with a pool started for the sweep", "two_core_speedup_pool_per_sweep", ""),
    ("  pure arithmetic on 2 cores / 1 (the machine's ceiling)", "two_core_speedup_arithmetic", ""),
    ("2 cores / 1 core (`smajoint sweep`, whole process)", "two_core_speedup_command", ""),
]


MECHANISM_ROWS = [
    ("finger step (3 joints, a PI each), x real time", "finger_step_x_realtime", ">= 100"),
    ("bare mj_step of the finger (C loop), x real time", "finger_bare_mj_step_x_realtime", ""),
    ("  finger step / bare mj_step", "finger_step_vs_bare", ""),
    ("finger step batched, N=1: finger-s per wall-s", "finger_batch_variant_s_per_wall_s_N1", ""),
    ("finger step batched, N=16: finger-s per wall-s", "finger_batch_variant_s_per_wall_s_N16", ""),
    ("  N=16 / N=1 (finger)", "finger_batch_speedup_16", ""),
    ("paper joint as a mechanism, batched N=16: joint-s per wall-s", "paper_mechanism_batch_N16", ""),
    ("paper joint's run_batch (full scheme), N=16: joint-s per wall-s", "joint_batch_full_N16", ""),
    ("  mechanism / joint's full scheme (same physics), per variant", "mechanism_vs_joint_batch_full", ">= 1"),
    ("paper joint's run_batch (slaved, the default), N=16: joint-s per wall-s", "joint_batch_slaved_N16", ""),
    ("  mechanism / joint's slaved scheme (its accelerator)", "mechanism_vs_joint_batch_slaved", ""),
]


def mechanism_bench(quick: bool, log) -> dict:
    """The shipped mechanisms on the one simulation path (docs/mechanisms.md): the finger's step
    with its default controllers on one core, against bare mj_step of its model (interleaved, the
    best of each), and batched variants per variant against the joint's own batched runs."""
    from smajoint_mj.experiments.mechanism import run_mechanism, run_mechanism_batch
    from smajoint_mj.sim.mechanism import load_mechanism, load_model

    r = {}
    finger = load_mechanism("finger")
    d_s = 10.0 if quick else 30.0
    run_mechanism("step", finger, duration=0.5)  # warm up
    m = load_model(finger)
    data = mujoco.MjData(m)
    n_bare = int(d_s / m.opt.timestep)
    wall, bare = math.inf, math.inf
    for _ in range(REPEAT):  # interleaved: both see the same moments of a loaded machine
        wall = min(wall, timed(lambda: run_mechanism("step", finger, duration=d_s))[1])
        bare = min(bare, timed(lambda: mujoco.mj_step(m, data, nstep=n_bare))[1])
    r["finger_step_x_realtime"] = d_s / wall
    r["finger_bare_mj_step_x_realtime"] = d_s / bare
    r["finger_step_vs_bare"] = bare / wall
    log(f"finger step {d_s:g} s: {r['finger_step_x_realtime']:.0f}x real time; bare mj_step "
        f"{r['finger_bare_mj_step_x_realtime']:.0f}x ({r['finger_step_vs_bare']:.2f} of it)")
    b_s = 2.0 if quick else 5.0
    lengths = np.linspace(200.0, 300.0, 16)
    variants = [finger.with_overrides({"bundle.mcp.length_mm": float(v)}) for v in lengths]
    for n in (1, 16):
        _, w = timed(lambda n=n: run_mechanism_batch("step", variants[:n], duration=b_s), 2)
        r[f"finger_batch_variant_s_per_wall_s_N{n}"] = n * b_s / w
    r["finger_batch_speedup_16"] = r["finger_batch_variant_s_per_wall_s_N16"] / r["finger_batch_variant_s_per_wall_s_N1"]
    paper = load_mechanism("paper_joint")
    pv = [paper.with_overrides({"bundle.left.prestress_mpa": float(v)}) for v in np.linspace(40.0, 60.0, 16)]
    jv = [JointParams().with_overrides({"wire.prestress_mpa": float(v)}) for v in np.linspace(40.0, 60.0, 16)]
    _, w = timed(lambda: run_mechanism_batch("step", pv, duration=b_s), 2)
    r["paper_mechanism_batch_N16"] = 16 * b_s / w
    _, w = timed(lambda: run_batch("step", [full_model(p) for p in jv], duration=b_s), 2)
    r["joint_batch_full_N16"] = 16 * b_s / w
    _, w = timed(lambda: run_batch("step", jv, duration=b_s), 2)
    r["joint_batch_slaved_N16"] = 16 * b_s / w
    r["mechanism_vs_joint_batch_full"] = r["paper_mechanism_batch_N16"] / r["joint_batch_full_N16"]
    r["mechanism_vs_joint_batch_slaved"] = r["paper_mechanism_batch_N16"] / r["joint_batch_slaved_N16"]
    log(f"finger batched: {r['finger_batch_variant_s_per_wall_s_N1']:.1f} (N=1), "
        f"{r['finger_batch_variant_s_per_wall_s_N16']:.1f} (N=16) finger-s per wall-s; paper joint as a mechanism "
        f"N=16 {r['paper_mechanism_batch_N16']:.1f} joint-s/s, its run_batch full {r['joint_batch_full_N16']:.1f}, "
        f"slaved {r['joint_batch_slaved_N16']:.1f}")
    log(SCHEMES_NOTE.format(**r))
    return r


# The two ratios of the batched paper joint, said once (the bench's log and its docs page).
SCHEMES_NOTE = (
    "paper joint batched, N=16, per variant: as a mechanism / the joint's full scheme = {mechanism_vs_joint_batch_full:.2f} "
    "(both integrate the hinge and both movable pulleys in MuJoCo at 0.2 ms, the same physics: the like-for-like "
    "ratio); as a mechanism / the joint's slaved scheme = {mechanism_vs_joint_batch_slaved:.2f} (the joint's default "
    "accelerator: its pulleys slaved to the hinge through the force wires, at 0.5 ms, which only the paper's joint "
    "has); all three under the experiment's PI and the thermal guard")


def identify_bench(quick: bool, log) -> dict:
    """Identifying the default 6 parameters from three 60 s excite logs (seeds 0-2) on 2 cores.

    The logs come from a joint moved away from Table 2 (eps_L -25 %, h0 x1.6, +6 C, 80 % drive)."""
    from smajoint_mj.studies.executor import Executor
    from smajoint_mj.studies.identify.fit import parse_fit, run_fit
    from smajoint_mj.studies.identify.logs import read_log
    from smajoint_mj.studies.identify.problems import log_problem

    duration = 20.0 if quick else 60.0
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "truth.toml").write_text(
            "[wire]\nmax_recoverable_strain = 0.015\ntransformation_shift_c = 6.0\n"
            "[thermal]\nh0_forced_w_m2_c = 128.0\n[drive]\nefficiency = 0.8\n")
        paths = []
        for seed in range(3):
            out = Path(tmp) / f"log{seed}"
            subprocess.run([sys.executable, "-m", "smajoint_mj", "excite", "--params", str(Path(tmp) / "truth.toml"),
                            "--seed", str(seed), "--duration", str(duration), "--out", str(out), "--no-figure"],
                           check=True, capture_output=True, cwd=ROOT)
            paths.append(out / "excite.csv")
        logs = [read_log(p) for p in paths]
    fit = parse_fit(None, JointParams())
    jobs = min(2, os.cpu_count() or 1)
    t0 = time.perf_counter()
    with Executor(jobs) as ex:  # as `smajoint identify` runs it: one pool for every Jacobian
        res = run_fit(log_problem(JointParams(), fit, logs, ex), max_evals=25)
    wall = time.perf_counter() - t0
    rate = res.model_evals * len(logs) / max(res.eval_wall_s, 1e-9)
    log(f"identify {len(fit)} parameters from {len(logs)} x {duration:g} s logs on {jobs} cores: {wall:.1f} s, "
        f"{res.n_evals} Jacobians, {rate:.2f} variant-log replays/s; converged {res.converged}")
    return {"identify_wall_s": wall, "identify_model_evals_per_s": rate, "identify_jacobians": res.n_evals,
            "identify_converged": res.converged, "identify_log_s": duration}


def control_bench(log) -> dict:
    """10. Every registered closed-loop controller's update time against the control period.

    Each runs its own 0.1 Hz sine on the nominal twin (registry default gains), then a fresh copy
    replays that run's reference and measured angle tick by tick
    (:func:`smajoint_mj.core.metrics.update_time_us`, the one ``compare-controllers`` reports)."""
    from controllers.registry import CONTROLLERS, make_controller
    from smajoint_mj.core.metrics import update_time_us

    p = JointParams()
    period = p.control.period_s
    r = {"control_period_s": period}
    for name, spec in CONTROLLERS.items():
        if not spec.closed_loop:
            continue
        run = run_experiment("sine", SimPlant(p), p, freq=0.1, controller=make_controller(name, params=p))
        rec = run.recording
        t = update_time_us(lambda name=name: make_controller(name, params=p), rec["theta_ref_deg"], rec["theta_deg"],
                           period)
        key = name.replace("-", "_")
        r[f"update_{key}_median_us"], r[f"update_{key}_max_us"] = t["median_us"], t["max_us"]
        r[f"update_{key}_max_pct_of_period"] = 100 * t["max_us"] * 1e-6 / period
        log(f"{name}: update {t['median_us']:.1f} us median, {t['max_us']:.1f} us worst over {len(rec)} ticks of the "
            f"0.1 Hz sine = {r[f'update_{key}_max_pct_of_period']:.3f} % of the {period * 1e3:g} ms period")
    return r


def control_rows() -> list:
    from controllers.registry import CONTROLLERS

    rows = []
    for name, spec in CONTROLLERS.items():
        if spec.closed_loop:
            key = name.replace("-", "_")
            rows += [(f"{name}: update time, median us", f"update_{key}_median_us", ""),
                     (f"{name}: update time, worst us", f"update_{key}_max_us", ""),
                     (f"{name}: worst update, % of the control period", f"update_{key}_max_pct_of_period", "<< 100")]
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    ap.add_argument("--quick", action="store_true", help="shorter runs (a smoke test, less precise)")
    ap.add_argument("--docs", type=Path, metavar="PAGE.md",
                    help="also write the table as a docs results page (docs/results/speed.md, or "
                         "control.md etc. with --only), stamped with the commit and the date")
    ap.add_argument("--only", choices=("all", "learning", "identify", "control", "sweep", "startup", "mechanisms"),
                    default="all",
                    help="'learning': only the environment and Ray figures (section 8); "
                         "'sweep': only the sweep on 1 and 2 cores (section 6); "
                         "'identify': only the identification (section 9); "
                         "'control': only the controllers' update time (section 10); "
                         "'startup': only the whole-process start-up (section 7, beside the bare import); "
                         "'mechanisms': only the finger and batched mechanisms (docs/mechanisms.md)")
    args = ap.parse_args()
    log = (lambda *a: print(*a, file=sys.stderr)) if args.json else print
    quick = args.quick
    base = JointParams()  # the default: slaved scheme, Table 2 literal, no inertia scaling
    full = full_model()
    dt, full_dt = base.sim.timestep_s, full.sim.timestep_s
    stair_s = 20.0 if quick else 60.0
    r = {"scheme": base.sim.scheme, "timestep_s": dt, "full_timestep_s": full_dt}
    # The rates below are of compiled kernels; a process compiles them once its work pays for it
    # (core/kernels.py), which a short timed call would not reach. Compiled here, before any pool
    # forks, every timing and every worker runs them compiled from its first step.
    kernels.compile_all()
    if args.only == "learning":
        r.update(learning_and_cluster(quick, log))
        return report(r, args, rows=LEARNING_ROWS)
    if args.only == "identify":
        r.update(identify_bench(quick, log))
        return report(r, args, rows=IDENTIFY_ROWS)
    if args.only == "control":
        r.update(control_bench(log))
        return report(r, args, rows=control_rows())
    if args.only == "sweep":
        r.update(sweep_bench(2.0 if quick else 5.0, log))
        return report(r, args, rows=SWEEP_ROWS)
    if args.only == "mechanisms":
        r.update(mechanism_bench(quick, log))
        return report(r, args, rows=MECHANISM_ROWS)
    if args.only == "startup":
        r.update(startup())
        log_startup(r, log)
        return report(r, args, rows=[row for row in MAIN_ROWS if row[1].startswith("startup_")])

    # 1. the limit of the literal full model: bare mj_step
    n_bare = 20_000 if quick else 200_000
    r["bare_steps_per_s"], r["bare_python_loop_steps_per_s"] = bare_steps_per_s(n_bare)
    r["bare_mj_step_joint_s_per_wall_s"] = r["bare_steps_per_s"] * full_dt
    log(f"bare mj_step (full model, {full_dt * 1e3:g} ms): {r['bare_steps_per_s']:.0f} steps/s = "
        f"{r['bare_mj_step_joint_s_per_wall_s']:.1f} joint-s per wall-s")

    # 2. the closed-loop staircase (sensor model, PI, recording): the default and the full model
    SimJoint(base).advance(0.01, 0, 0)  # compile / load the cache outside the timings
    SimJoint(full).advance(0.01, 0, 0)
    # interleaved with bare mj_step, so that both see the same moments of a loaded machine
    wall = math.inf
    for _ in range(REPEAT):
        wall = min(wall, staircase(base, stair_s, repeat=1)[1])
        bare, _ = bare_steps_per_s(n_bare // 2)
        r["bare_steps_per_s"] = max(r["bare_steps_per_s"], bare)
    r["bare_mj_step_joint_s_per_wall_s"] = r["bare_steps_per_s"] * full_dt
    r["staircase_wall_s"] = wall
    r["staircase_x_realtime"] = stair_s / wall
    r["loop_steps_per_s"] = stair_s / dt / wall
    _, wall_full = staircase(full, stair_s, repeat=2)
    r["full_staircase_x_realtime"] = stair_s / wall_full
    r["full_loop_ratio"] = stair_s / full_dt / wall_full / r["bare_steps_per_s"]
    r["staircase_x_realtime_vs_bare_full"] = r["staircase_x_realtime"] / r["bare_mj_step_joint_s_per_wall_s"]
    _, wall_py = staircase(base.with_overrides({"sim": {"stepping": "python"}}), 5.0, repeat=1)
    r["python_path_x_realtime"] = 5.0 / wall_py
    log(f"staircase {stair_s:g} s: {r['staircase_x_realtime']:.0f}x real time (slaved, {dt * 1e3:g} ms); full "
        f"model {r['full_staircase_x_realtime']:.0f}x ({r['full_loop_ratio']:.2f} of bare mj_step); bare mj_step "
        f"alone {r['bare_mj_step_joint_s_per_wall_s']:.0f}x; per-step Python path {r['python_path_x_realtime']:.1f}x")

    # 3. accuracy against the full model at dt = 10 us (exact sensor for the open loop)
    fine = with_dt(full, 1e-5)
    ol = run_experiment("open-loop", SimPlant(exact_sensor(base)), exact_sensor(base))
    ol_fine = run_experiment("open-loop", SimPlant(exact_sensor(fine)), exact_sensor(fine))
    ol_full = run_experiment("open-loop", SimPlant(exact_sensor(full)), exact_sensor(full))
    r["open_loop_rms_err_deg"] = rms(ol.recording["theta_true_deg"], ol_fine.recording["theta_true_deg"])
    r["full_open_loop_rms_err_deg"] = rms(ol_full.recording["theta_true_deg"], ol_fine.recording["theta_true_deg"])
    st = run_experiment("step", SimPlant(base), base, duration=stair_s)
    st_today = run_experiment("step", SimPlant(full), full, duration=stair_s)
    st_fine = run_experiment("step", SimPlant(fine), fine, duration=stair_s)
    r["staircase_rmse_deg"] = st.metrics["rmse_deg"]
    r["staircase_rmse_today_deg"] = st_today.metrics["rmse_deg"]
    r["staircase_rmse_full_10us_deg"] = st_fine.metrics["rmse_deg"]
    r["staircase_rmse_change_deg"] = abs(st.metrics["rmse_deg"] - st_today.metrics["rmse_deg"])
    r["staircase_rms_err_deg"] = rms(st.recording["theta_true_deg"], st_fine.recording["theta_true_deg"])
    log(f"accuracy vs the full model at 10 us: open loop {r['open_loop_rms_err_deg']:.4f} deg RMS (full model at "
        f"0.2 ms: {r['full_open_loop_rms_err_deg']:.4f}); staircase RMSE {r['staircase_rmse_deg']:.3f} deg "
        f"(today {r['staircase_rmse_today_deg']:.3f}, full at 10 us {r['staircase_rmse_full_10us_deg']:.3f}); "
        f"angle {r['staircase_rms_err_deg']:.3f} deg RMS")

    # 3b. the `fast` preset (dt = 1 ms)
    from smajoint_mj.core.params import PRESETS

    fast_p = PRESETS["fast"]
    ol_fast = run_experiment("open-loop", SimPlant(exact_sensor(fast_p)), exact_sensor(fast_p))
    r["fast_open_loop_rms_err_deg"] = rms(ol_fast.recording["theta_true_deg"], ol_fine.recording["theta_true_deg"])
    _, wall_fast = staircase(fast_p, stair_s)
    r["fast_staircase_x_realtime"] = stair_s / wall_fast
    log(f"preset fast: open-loop error {r['fast_open_loop_rms_err_deg']:.3f} deg; staircase "
        f"{r['fast_staircase_x_realtime']:.0f}x real time")

    # 4. the reduced-order ODE (Eq. 15) at the time step that gives our open-loop accuracy
    from smajoint_mj.sim.model import load_model, transmission_m_per_rad

    k = transmission_m_per_rad(load_model(base))
    target = r["open_loop_rms_err_deg"]
    ode_ref = run_experiment("open-loop", reduced_plant(exact_sensor(base), 1e-5, k), exact_sensor(base))
    chosen = None
    for ode_dt in (2e-3, 1e-3, 5e-4, 4e-4, 1e-2 / 30, 2.5e-4, 2e-4, 1e-4, 5e-5):  # all divide 10 ms
        ode = run_experiment("open-loop", reduced_plant(exact_sensor(base), ode_dt, k), exact_sensor(base))
        err = rms(ode.recording["theta_true_deg"], ode_ref.recording["theta_true_deg"])
        log(f"  reduced ODE dt = {ode_dt:g} s: open-loop error {err:.4f} deg")
        if err <= target:
            chosen = (ode_dt, err)
            break
    ode_dt, ode_err = chosen if chosen else (5e-5, math.nan)
    _, ode_wall = staircase(base, stair_s, make_plant=lambda: reduced_plant(base, ode_dt, k), repeat=2)
    r["reduced_ode_dt_s"] = ode_dt
    r["reduced_ode_open_loop_err_deg"] = ode_err
    r["reduced_ode_staircase_wall_s"] = ode_wall
    r["reduced_ode_speedup"] = ode_wall / r["staircase_wall_s"]
    log(f"reduced ODE at dt = {ode_dt:g} s (error {ode_err:.4f} <= {target:.4f} deg): staircase in "
        f"{ode_wall:.2f} s; ours is {r['reduced_ode_speedup']:.2f}x faster")

    # 5. batched variants on one core (run_batch as a whole: model set-up, sensor, PI, recording)
    batch_s = 2.0 if quick else 5.0
    run_batch("step", [base], duration=0.1)  # warm up
    thr = {}
    for n in (1, 16, 64) if quick else (1, 16, 64, 256):
        _, wall = timed(lambda n=n: run_batch("step", [base] * n, duration=batch_s), 2)
        thr[n] = n * batch_s / wall
        r[f"batch_joint_s_per_wall_s_per_core_N{n}"] = thr[n]
        log(f"batch N = {n:3d}: {thr[n]:7.1f} joint-seconds per wall second per core")
    r["batch_speedup_64"] = thr[64] / thr[1]
    for n in (1, 64):
        r[f"bare_mj_step_joint_s_per_wall_s_N{n}"] = n * bare_batch_steps_per_s(n, 2_000 if n > 1 else 50_000) * full_dt
    log(f"bare mj_step on a full model of 64 joints: {r['bare_mj_step_joint_s_per_wall_s_N64']:.1f} joint-s per "
        f"wall-s (1 joint: {r['bare_mj_step_joint_s_per_wall_s_N1']:.1f})")

    # 6. worker processes: the same 2 x 64 variants on 1 and on 2 cores
    r.update(sweep_bench(batch_s, log))

    # 7. start-up and smajoint paper as whole processes (imports, compilation, figures, files)
    r.update(startup())
    log_startup(r, log)

    def paper(*extra):
        def once():
            with tempfile.TemporaryDirectory() as tmp:
                subprocess.run([sys.executable, "-m", "smajoint_mj", "paper", "--out", tmp, *extra],
                               check=True, capture_output=True, cwd=ROOT)
        return timed(once, 2)[1]

    r["paper_wall_s"] = paper()
    r["paper_jobs"] = min(os.cpu_count() or 1, 4)
    r["paper_wall_1core_s"] = paper("--jobs", "1")
    r["paper_full_model_wall_s"] = paper("--preset", "full")
    log(f"smajoint paper: {r['paper_wall_s']:.1f} s wall ({r['paper_jobs']} processes), "
        f"{r['paper_wall_1core_s']:.1f} s with --jobs 1, {r['paper_full_model_wall_s']:.1f} s on the full model")

    # the limit is the fastest bare stepping seen in this run: measure it again at the end
    again, _ = bare_steps_per_s(n_bare)
    r["bare_steps_per_s"] = max(r["bare_steps_per_s"], again)
    r["bare_mj_step_joint_s_per_wall_s"] = r["bare_steps_per_s"] * full_dt
    r["full_loop_ratio"] = stair_s / full_dt / wall_full / r["bare_steps_per_s"]
    r["staircase_x_realtime_vs_bare_full"] = r["staircase_x_realtime"] / r["bare_mj_step_joint_s_per_wall_s"]
    log(f"bare mj_step again: {again:.0f} steps/s")

    r.update(learning_and_cluster(quick, log))
    r.update(identify_bench(quick, log))  # 9. fitting the twin to logs
    r.update(control_bench(log))  # 10. the controllers' update time
    r.update(mechanism_bench(quick, log))  # 11. any mechanism: the finger, batched mechanisms
    return report(r, args, rows=MAIN_ROWS + LEARNING_ROWS + IDENTIFY_ROWS + control_rows() + MECHANISM_ROWS)


def report(r: dict, args, rows) -> int:
    if args.json:
        print(json.dumps(r, indent=2))
        return 0
    lines = [f"{'measure':52s} {'value':>10s}  target"]
    lines += [f"{name:52s} {r[key]:10.3f}  {target}" for name, key, target in rows if key in r]
    if "mechanism_vs_joint_batch_slaved" in r and any(key == "mechanism_vs_joint_batch_slaved" for _, key, _ in rows):
        lines += ["", *textwrap.wrap(SCHEMES_NOTE.format(**r), 100)]
    print()
    print("\n".join(lines))
    if args.docs is not None:
        from smajoint_mj.io.results_page import code, write_page

        flags = [f for f, on in (("--quick", args.quick), (f"--only {args.only}", args.only != "all")) if on]
        command = " ".join(["python scripts/bench.py", *flags, f"--docs {args.docs}"])
        write_page(args.docs, "Speed and accuracy", command,
                   "One run of the bench on one machine: absolute rates depend on that machine and on what else "
                   "it ran at the time; the ratios (against bare `mj_step` of the full model, N = 64 against "
                   "N = 1, two cores against one) are between numbers of the same run and move much less. What "
                   "each row measures: the bench's docstring and [simulation](../simulation.md#speed).",
                   code("\n".join(lines)))
    return 0


def learning_and_cluster(quick: bool, log) -> dict:
    """8. The gymnasium environment (one env step = one control period); sweeps and tune on Ray."""
    import logging

    from smajoint_mj.envs.env import JointEnv
    from smajoint_mj.envs.vector import JointVectorEnv

    r = {}
    steps = 500 if quick else 2000
    env = JointEnv(reference="sine-0.1")
    env.reset(seed=0)
    a = np.array([0.3, 0.3], np.float32)

    def single():
        env.reset(seed=0)
        for _ in range(steps):
            env.step(a)
    _, wall = timed(single, 2)
    r["env_steps_per_s"] = steps / wall
    n = 64
    vec = JointVectorEnv(n, reference="sine-0.1")
    actions = np.tile(a, (n, 1))
    vsteps = steps // 4

    def vector():
        vec.reset(seed=0)
        for _ in range(vsteps):
            vec.step(actions)
    _, wall = timed(vector, 2)
    r["vector_env_steps_per_s_64"] = n * vsteps / wall
    r["vector_env_speedup_64"] = r["vector_env_steps_per_s_64"] / r["env_steps_per_s"]
    log(f"env: {r['env_steps_per_s']:.0f} env steps/s alone, {r['vector_env_steps_per_s_64']:.0f} in the "
        f"vector env at N = 64 ({r['vector_env_speedup_64']:.1f}x)")

    try:
        import ray
    except ImportError:
        log("sweep on Ray: skipped (pip install '.[ray]')")
        return r
    base = JointParams()
    variants = [base.with_overrides({"wire": {"prestress_mpa": 40.0 + i * 0.1}}) for i in range(32 if quick else 128)]
    dur = 1.0 if quick else 3.0
    # `smajoint tune`: generations x population candidates of the PI on a 0.1 Hz sine, each
    # generation one map of the executor (2 batches on 2 workers), as `tune --jobs 2 [--ray]` runs it
    gens, pop = 2, (8 if quick else 16)

    def tune_run(ray_address=None):
        return tune("pi", "sine", base, generations=gens, population=pop, duration=dur, freq=0.1, jobs=2,
                    ray=ray_address)
    _, w_local = timed(lambda: run_sweep("step", variants, duration=dur, jobs=2), 2)
    tuned_local, w_tune_local = timed(tune_run, 2)
    t0 = time.perf_counter()
    ray.init(address="local", num_cpus=2, logging_level=logging.ERROR, log_to_driver=False, include_dashboard=False)
    r["ray_start_s"] = time.perf_counter() - t0
    try:
        _, w_ray = timed(lambda: run_sweep("step", variants, duration=dur, jobs=2, ray="local"), 2)
        tuned_ray, w_tune_ray = timed(lambda: tune_run("local"), 2)
    finally:
        ray.shutdown()
    assert tuned_ray.history == tuned_local.history  # the same candidates and numbers on both paths
    r["tune_candidates_per_s_local"] = gens * pop / w_tune_local
    r["tune_candidates_per_s_ray"] = gens * pop / w_tune_ray
    r["tune_ray_overhead_ratio"] = w_tune_ray / w_tune_local
    log(f"tune of {gens} x {pop} PI candidates x {dur:g} s on 2 workers: local processes {w_tune_local:.2f} s, "
        f"Ray {w_tune_ray:.2f} s -> Ray / local = {r['tune_ray_overhead_ratio']:.2f}")
    r["sweep_variants_per_s_local"] = len(variants) / w_local
    r["sweep_variants_per_s_ray"] = len(variants) / w_ray
    r["ray_overhead_ratio"] = w_ray / w_local
    log(f"sweep of {len(variants)} variants x {dur:g} s on 2 workers: local processes {w_local:.2f} s, Ray "
        f"{w_ray:.2f} s -> Ray / local = {r['ray_overhead_ratio']:.2f} (runtime start {r['ray_start_s']:.1f} s, "
        "not included)")
    return r


LEARNING_ROWS = [
    ("env steps/s, one env", "env_steps_per_s", ""),
    ("env steps/s, vector env N=64", "vector_env_steps_per_s_64", ""),
    ("vector env N=64 / one env", "vector_env_speedup_64", ""),
    ("sweep variants/s, local processes (2)", "sweep_variants_per_s_local", ""),
    ("sweep variants/s, Ray local runtime (2)", "sweep_variants_per_s_ray", ""),
    ("Ray / local sweep wall time", "ray_overhead_ratio", ""),
    ("Ray local runtime start, s", "ray_start_s", ""),
    ("tune candidate runs/s, local processes (2)", "tune_candidates_per_s_local", ""),
    ("tune candidate runs/s, Ray local runtime (2)", "tune_candidates_per_s_ray", ""),
    ("Ray / local tune wall time", "tune_ray_overhead_ratio", ""),
]
MAIN_ROWS = [
    ("bare mj_step (full model), joint-s per wall-s", "bare_mj_step_joint_s_per_wall_s", ""),
    ("staircase, x real time (slaved default)", "staircase_x_realtime", ">= 150"),
    ("  the same / bare mj_step of the full model", "staircase_x_realtime_vs_bare_full", ""),
    ("staircase on the full model, x real time", "full_staircase_x_realtime", ""),
    ("full model closed loop / bare mj_step", "full_loop_ratio", ""),
    ("open-loop RMS error vs full at 10 us, deg", "open_loop_rms_err_deg", "<= 0.1"),
    ("staircase RMSE, deg", "staircase_rmse_deg", ""),
    ("staircase RMSE change vs today's, deg", "staircase_rmse_change_deg", "<= 0.05"),
    ("preset fast (1 ms): staircase, x real time", "fast_staircase_x_realtime", ""),
    ("preset fast: open-loop error vs full at 10 us, deg", "fast_open_loop_rms_err_deg", "<= 0.1"),
    ("vs reduced ODE at equal accuracy, x", "reduced_ode_speedup", ">= 2"),
    *[(f"batch N={n}: joint-s per wall-s per core", f"batch_joint_s_per_wall_s_per_core_N{n}",
       ">= 200" if n == 64 else "") for n in (1, 16, 64, 256)],
    ("batch N=64 / N=1", "batch_speedup_64", ""),
    ("bare mj_step, 64 full joints: joint-s/wall-s", "bare_mj_step_joint_s_per_wall_s_N64", ""),
    *SWEEP_ROWS,
    ("smajoint step --duration 0.5, whole process, s", "startup_step_0p5_s", "<= 1.0"),
    ("  the same, CPU s", "startup_step_0p5_cpu_s", ""),
    ("  imports (both processes: the command and its figure), s", "startup_import_s", ""),
    ("  numba cache load of a compiled process (a short run skips it), s", "startup_compile_s", ""),
    ("  bare python -c 'import mujoco, numpy', s", "startup_bare_import_s", ""),
    ("  the same, CPU s", "startup_bare_import_cpu_s", ""),
    ("  step / bare import, wall", "startup_vs_bare_import", ""),
    ("  step / bare import, CPU", "startup_vs_bare_import_cpu", ""),
    ("smajoint paper, wall s (2 cores)", "paper_wall_s", "<= 3"),
    ("smajoint paper --jobs 1, wall s", "paper_wall_1core_s", "<= 5"),
    ("smajoint paper --preset full, wall s", "paper_full_model_wall_s", ""),
]



IDENTIFY_ROWS = [
    ("identify 6 params, 3 x 60 s logs, wall s", "identify_wall_s", "<= 60"),
    ("identify: variant-log replays per s", "identify_model_evals_per_s", ""),
]

if __name__ == "__main__":
    sys.exit(main())
