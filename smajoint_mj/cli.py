"""The ``smajoint`` command line: the paper's experiments, headless.

    smajoint open-loop | step | sine --freq HZ | design-sweep | paper | params

Every experiment writes a folder (``--out``, default a new one under ``runs/``)
with a CSV, ``summary.json`` and a PNG figure, and prints a summary table.
A user's mistake gives one line on stderr and exit status 2, never a traceback.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import hardware.cli  # noqa: F401  (registers the board commands: hil, firmware, calibrate, jog)

from . import env_cli  # noqa: F401  (registers `smajoint env`, the gymnasium environment's baseline)

from .cli_common import (UserError, add_common, add_param_options, add_run_options, command_group,
                         controller_from_args, finish, load_params, make_sink, out_dir, print_paper_table,
                         run_main, run_options, run_with_progress, number)
from .experiments import EXPERIMENTS, design_sweep
from .params import JointParams, source_table


@command_group(order=0)
def register(sub) -> None:
    for name, exp in EXPERIMENTS.items():
        p = sub.add_parser(name, help=exp.summary)
        add_common(p)
        add_run_options(p, name)
        p.set_defaults(handler=cmd_experiment, experiment=name)
    p = sub.add_parser("design-sweep", help="Fig. 3: rotation vs wire length and radius difference")
    add_common(p, duration=False)
    p.set_defaults(handler=cmd_design_sweep)
    p = sub.add_parser("paper", help="all the paper's experiments and the comparison with the paper")
    add_common(p, duration=False)
    p.add_argument("--jobs", type=number("--jobs", lo=1, inclusive_lo=True, integer=True),
                   help="worker processes (default: one per core, at most 4)")
    p.set_defaults(handler=cmd_paper)
    p = sub.add_parser("sweep", help="run an experiment over combinations of parameters, on all cores")
    p.add_argument("experiment", choices=list(EXPERIMENTS))
    p.add_argument("--vary", action="append", default=[], metavar="SECTION.KEY=A:B:N|V1,V2",
                   help="a parameter and its values (repeatable; the sweep is every combination)")
    p.add_argument("--jobs", type=number("--jobs", lo=1, inclusive_lo=True, integer=True),
                   help="worker processes, and the number of chunks the variants are split into (default: all cores)")
    p.add_argument("--ray", nargs="?", const="local", metavar="ADDRESS",
                   help="run the chunks as Ray tasks: alone, on a local Ray runtime; with ADDRESS (HOST:PORT or "
                        "auto), on a running cluster")
    p.add_argument("--metric", help="metric to plot (default: the experiment's)")
    p.add_argument("--out", type=Path, help="output folder (default: a new folder under runs/)")
    add_param_options(p)
    p.add_argument("--duration", type=number("--duration"), help="simulated seconds")
    add_run_options(p)
    p.set_defaults(handler=cmd_sweep)
    p = sub.add_parser("params", help="print every parameter with its value and source")
    add_param_options(p)
    p.set_defaults(handler=cmd_params)
    p = sub.add_parser("experiments", help="list the experiments")
    p.set_defaults(handler=cmd_experiments)
    p = sub.add_parser("controllers", help="list the controllers and their parameters")
    p.set_defaults(handler=cmd_controllers)


def run_simulated(name: str, params: JointParams, duration=None, freq=None, label=None, sink=None,
                  position: int = 0, seed=None, controller=None):
    """One experiment on a fresh simulated joint."""
    from .sim_plant import SimPlant

    return run_with_progress(name, SimPlant(params), params, duration, freq, label, sink, position,
                             seed=seed, controller=controller)


def cmd_experiment(args) -> int:
    name = args.experiment
    exp = EXPERIMENTS[name]
    params = load_params(args)
    opts = run_options(args, name)
    label = exp.label(exp.resolve(_opts(opts)))
    controller = controller_from_args(args, name, params)
    sink = make_sink(args, params, label)
    run = run_simulated(name, params, duration=args.duration, sink=sink, controller=controller, **opts)
    return finish(run, out_dir(args, label), params, args)


def _opts(opts: dict):
    from .registry import RunOptions

    return RunOptions(freq_hz=opts.get("freq"), seed=opts.get("seed"))


def cmd_design_sweep(args) -> int:
    params = load_params(args)
    run = design_sweep(params)
    return finish(run, out_dir(args, "design-sweep"), params, args)


def paper_plan() -> list[tuple[str, object]]:
    """Every (experiment, options) the paper reports, longest first (they run in parallel)."""
    plan = [(name, o) for name, exp in EXPERIMENTS.items() for o in exp.paper_runs]
    return sorted(plan, key=lambda p: -EXPERIMENTS[p[0]].duration_s(EXPERIMENTS[p[0]].resolve(p[1])))


def _paper_job(name, opts, params, folder, rrd, spawn, connect, video, figure, position=0):
    """One experiment of ``smajoint paper``: run, write its folder, return the result (a worker process)."""
    from argparse import Namespace

    from .output import write_run

    sink = make_sink(Namespace(rrd=rrd, spawn=spawn, connect=connect, video=video), params, folder.name)
    run = run_simulated(name, params, freq=opts.freq_hz, seed=opts.seed, label=folder.name, sink=sink,
                        position=position)
    write_run(run, folder, params, figure=figure)
    return run


def cmd_paper(args) -> int:
    from concurrent.futures import ProcessPoolExecutor

    from .output import write_run

    params = load_params(args)
    out = out_dir(args, "paper")
    plan = paper_plan()
    jobs = args.jobs if args.jobs is not None else min(os.cpu_count() or 1, len(plan))
    if args.spawn or args.connect:
        jobs = 1  # one live viewer stream at a time
    t0 = time.perf_counter()
    tasks = []
    for i, (name, opts) in enumerate(plan):
        exp = EXPERIMENTS[name]
        folder = out / exp.label(exp.resolve(opts))
        # --rrd NAME writes NAME into each experiment's folder.
        rrd = folder / args.rrd.name if args.rrd else None
        tasks.append((name, opts, params, folder, rrd, args.spawn, args.connect, args.video, not args.no_figure,
                      i % jobs))
    if jobs == 1:
        runs = [_paper_job(*t) for t in tasks]
    else:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            futures = [pool.submit(_paper_job, *t) for t in tasks]
            sweep = design_sweep(params)  # meanwhile, here
            runs = [f.result() for f in futures]
    if jobs == 1:
        sweep = design_sweep(params)
    write_run(sweep, out / "design-sweep", params, figure=not args.no_figure)
    order = {name: k for k, name in enumerate(EXPERIMENTS)}  # the table in the registry's order
    runs = sorted(runs, key=lambda r: (order[r.name], r.meta.get("freq_hz") or 0)) + [sweep]
    wall = time.perf_counter() - t0
    interrupted = [r for r in runs if r.recording.interrupted]
    if interrupted:
        print(f"smajoint: interrupted; the data so far is in {out}/", file=sys.stderr)
        return 130
    print_paper_table(runs)
    print(f"\nwall time {wall:.1f} s on {jobs} process{'es' if jobs > 1 else ''}; wrote {out}/")
    return 0


def cmd_sweep(args) -> int:
    import csv
    import json

    from tqdm import tqdm

    from .parallel import ClusterError
    from .sweep import common_stable_timestep, make_variants, parse_axis, plot_sweep, run_sweep

    if not args.vary:
        raise UserError("sweep needs at least one --vary section.key=values")
    opts = run_options(args, args.experiment)
    if args.controller or args.controller_params:
        raise UserError("sweep runs the experiment's own controller; --controller is not supported here yet")
    params = load_params(args)
    axes = [parse_axis(v) for v in args.vary]
    settings, variants = make_variants(params, axes)
    dt = common_stable_timestep(variants)
    if dt is not None:
        print(f"note: time step lowered to {dt:.4g} s, stable for every variant", file=sys.stderr)
        variants = [v.with_overrides({"sim": {"timestep_s": dt}}) for v in variants]
    metric = args.metric or EXPERIMENTS[args.experiment].sweep_metric
    out = out_dir(args, f"sweep-{args.experiment}")
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with tqdm(total=len(variants), desc=f"sweep {args.experiment}", unit="variant", disable=None,
              file=sys.stderr) as bar:
        try:
            metrics = run_sweep(args.experiment, variants, duration=args.duration, freq=opts["freq"],
                                jobs=args.jobs, progress=bar.update, seed=opts["seed"], ray=args.ray)
        except ClusterError as err:
            raise UserError(str(err)) from None
    wall = time.perf_counter() - t0
    if metric not in metrics[0]:
        raise UserError(f"--metric {metric}: not a metric of {args.experiment} ({', '.join(metrics[0])})")
    keys = [a.key for a in axes]
    names = keys + list(metrics[0])
    with open(out / "sweep.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(names)
        for s_, m in zip(settings, metrics):
            w.writerow([s_[k] for k in keys] + [f"{m.get(k, math.nan):.6g}" for k in metrics[0]])
    (out / "summary.json").write_text(json.dumps({
        "experiment": args.experiment, "vary": {a.key: a.values for a in axes}, "variants": len(variants),
        "wall_s": wall, "metric": metric, "backend": metrics.backend, "retries": metrics.retries}, indent=2) + "\n")
    plot_sweep(settings, metrics, axes, metric, out / "sweep.png", f"{args.experiment}: {metric}")
    width = max(len(k) for k in keys) + 2
    print("  ".join(f"{k:>{width}s}" for k in keys) + f"  {metric:>16s}")
    for s_, m in zip(settings, metrics):
        print("  ".join(f"{s_[k]!s:>{width}s}" for k in keys) + f"  {m.get(metric, math.nan):16.3f}")
    retried = f", {metrics.retries} chunk(s) retried after a worker died" if metrics.retries else ""
    print(f"{len(variants)} variants in {wall:.1f} s on {metrics.backend}{retried}; wrote {out}/")
    return 0


def cmd_params(args) -> int:
    from .params import PRESET_NOTES

    params = load_params(args)
    for key, value, source in source_table(params):
        print(f"{key:42s} {value!s:>14s}  {source}")
    print("\npresets (--preset NAME):")
    for name, note in PRESET_NOTES.items():
        print(f"  {name:8s} {note}")
    return 0


def cmd_experiments(args) -> int:
    for name, exp in EXPERIMENTS.items():
        print(f"{name:14s} {exp.summary}")
    return 0


def cmd_controllers(args) -> int:
    from controllers.registry import CONTROLLERS

    for name, spec in CONTROLLERS.items():
        print(f"{name:14s} {spec.summary}")
        for key, g in spec.gains.items():
            unit = f" {g.unit}" if g.unit else ""
            print(f"  {key:12s} default {g.default:g}{unit}, in [{g.lo:g}, {g.hi:g}]{'  ' + g.doc if g.doc else ''}")
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_main(argv, __doc__.split("\n\n")[0])


if __name__ == "__main__":
    sys.exit(main())
