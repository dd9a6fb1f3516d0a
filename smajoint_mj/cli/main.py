"""The ``smajoint`` command line: the paper's experiments, headless.

    smajoint open-loop | step | sine --freq HZ | design-sweep | paper | params

Every experiment writes a folder (``--out``, default a new one under ``runs/``)
with a CSV, ``summary.json`` and a PNG figure, and prints a summary table.
A user's mistake gives one line on stderr and exit status 2, never a traceback.
"""
from __future__ import annotations

import math
import os
import sys
import time
from pathlib import Path

import smajoint_mj.cli.control  # noqa: F401  (registers tune and compare-controllers)
import smajoint_mj.cli.hardware  # noqa: F401  (registers the board commands: hil, firmware, calibrate, jog)
import smajoint_mj.cli.identify  # noqa: F401  (registers identify)
from smajoint_mj.cli import (
    env,  # noqa: F401  (registers `smajoint env`, the gymnasium environment's baseline)
    mechanisms,  # registers `smajoint mechanisms`; --mechanism on the experiments
    serve,  # --serve on the experiments: the live operator page
    shadow,  # registers `smajoint shadow`; --shadow and --fault on the experiments
)
from smajoint_mj.cli.checks import check_viewer, path_arg
from smajoint_mj.cli.common import (
    MAX_DURATION_S,
    UserError,
    add_common,
    add_docs,
    add_guard,
    add_jobs,
    add_param_options,
    add_ray,
    add_run_options,
    check_run_length,
    command_group,
    command_line,
    controller_from_args,
    docs_page,
    finish,
    guard_from_args,
    load_params,
    make_sink,
    number,
    out_dir,
    print_paper_table,
    run_main,
    run_options,
    run_with_progress,
    warmup_arg,
    write_paper_page,
)
from smajoint_mj.core import signals
from smajoint_mj.core.params import JointParams, param_table
from smajoint_mj.experiments.paper import EXPERIMENTS, design_sweep
from smajoint_mj.io import figure_process


@command_group(order=0)
def register(sub) -> None:
    for name, exp in EXPERIMENTS.items():
        p = sub.add_parser(name, help=exp.summary.replace("%", "%%"))  # argparse formats help with %
        add_common(p)
        add_run_options(p, name)
        if name in mechanisms.MECHANISM_EXPERIMENTS:
            mechanisms.add_mechanism_options(p, name)
        shadow.add_fault_options(p)
        shadow.add_shadow_options(p)
        serve.add_serve_option(p)
        p.set_defaults(handler=cmd_experiment, experiment=name)
    p = sub.add_parser("design-sweep", help="Fig. 3: rotation vs wire length and radius difference")
    add_common(p, duration=False)
    p.set_defaults(handler=cmd_design_sweep)
    p = sub.add_parser("paper", help="all the paper's experiments and the comparison with the paper")
    add_common(p, duration=False)
    add_jobs(p, default="one per core, at most 4")
    add_docs(p, "the comparison table")
    add_guard(p)
    p.set_defaults(handler=cmd_paper)
    p = sub.add_parser("sweep", help="run an experiment over combinations of parameters, on all cores")
    p.add_argument("experiment", choices=list(EXPERIMENTS))
    p.add_argument("--vary", action="append", default=[], metavar="SECTION.KEY=A:B:N|V1,V2",
                   help="a parameter and its values (repeatable; the sweep is every combination)")
    add_jobs(p, what="worker processes, and the number of chunks the variants are split into")
    add_ray(p, "chunks of variants")
    p.add_argument("--metric", help="metric to plot (default: the experiment's)")
    p.add_argument("--out", type=path_arg("--out"), help="output folder (default: a new folder under runs/)")
    add_param_options(p)
    p.add_argument("--duration", type=number("--duration", hi=MAX_DURATION_S), help="simulated seconds")
    add_run_options(p)
    p.add_argument("--mechanism", metavar="NAME|DIR",
                   help="sweep a mechanism (docs/mechanisms.md): --vary its description's keys, e.g. "
                        "bundle.mcp.length_mm=200:300:3")
    p.set_defaults(handler=cmd_sweep)
    p = sub.add_parser("params", help="print every parameter with its value and source")
    add_param_options(p)
    p.set_defaults(handler=cmd_params)
    p = sub.add_parser("experiments", help="list the experiments")
    p.set_defaults(handler=cmd_experiments)
    p = sub.add_parser("controllers", help="list the controllers and their parameters")
    p.set_defaults(handler=cmd_controllers)


def run_simulated(name: str, params: JointParams, duration=None, freq=None, label=None, sink=None,
                  position: int = 0, seed=None, controller=None, faults=None, wrap=None, warmup_s=None,
                  guard=True, page=None, commands=None):
    """One experiment on a fresh simulated joint (with ``faults``, a FaultSchedule, injected;
    ``wrap(plant)`` gives the plant the loop runs, e.g. with the shadow twin beside it; ``warmup_s``
    and ``guard`` as :func:`~smajoint_mj.experiments.paper.run_experiment` takes them; ``page`` and
    ``commands``: the operator page's, :mod:`smajoint_mj.cli.serve`)."""
    from smajoint_mj.sim.plant import SimPlant

    plant = SimPlant(params)
    if faults:
        from smajoint_mj.sim.faults import FaultInjector

        plant.faults = FaultInjector(faults)
    plant = wrap(plant) if wrap is not None else plant
    return run_with_progress(name, plant, params, duration, freq, label, sink, position,
                             seed=seed, controller=controller, warmup_s=warmup_s, guard=guard, page=page,
                             commands=commands)


def cmd_experiment(args) -> int:
    if getattr(args, "mechanism", None) or getattr(args, "channel", None) or getattr(args, "joint", None):
        if getattr(args, "serve", None) is not None:
            raise UserError("--serve does not apply to a --mechanism run (it serves the joint's own runs)")
        return mechanisms.cmd_mechanism_experiment(args)
    name = args.experiment
    exp = EXPERIMENTS[name]
    params = load_params(args)
    opts = run_options(args, name)
    warmup = warmup_arg(args, name)
    label = exp.label(exp.resolve(_opts(opts)))
    check_run_length(name, params, args.duration, **opts, warmup_s=warmup)
    controller = controller_from_args(args, name, params)
    guard = guard_from_args(args, params)
    faults = shadow.faults_from_args(args)
    twin = shadow.shadow_twin(args)
    check_viewer(args)
    out = out_dir(args, label)  # every check is done before the run: nothing fails only when saving
    figures = None if args.no_figure else figure_process.take()  # matplotlib loads beside the run
    page = None
    try:
        sink = make_sink(args, params, label)
        page, commands = serve.operator_page(args, name, label)
        plants = []  # the plant the loop ran (the shadow's summary is on it)
        run = run_simulated(name, params, duration=args.duration, sink=sink, controller=controller,
                            faults=faults, page=page, commands=commands,
                            wrap=lambda p: plants.append(shadow.shadowed(p, twin, args, page)) or plants[0],
                            **opts, warmup_s=warmup, guard=guard)
        shadow.record(run, plants[0], faults, args)
        serve.record(run, commands)
        return finish(run, out, params, args, figures)
    finally:
        if page is not None:
            page.close()
        if figures is not None:
            figures.close()


def _opts(opts: dict):
    from smajoint_mj.experiments.spec import RunOptions

    return RunOptions(freq_hz=opts.get("freq"), seed=opts.get("seed"))


def cmd_design_sweep(args) -> int:
    params = load_params(args)
    out = out_dir(args, "design-sweep")
    figures = None if args.no_figure else figure_process.take()
    try:
        run = design_sweep(params)
        return finish(run, out, params, args, figures)
    finally:
        if figures is not None:
            figures.close()


def paper_plan() -> list[tuple[str, object]]:
    """Every (experiment, options) the paper reports, longest first (they run in parallel)."""
    plan = [(name, o) for name, exp in EXPERIMENTS.items() for o in exp.paper_runs]
    return sorted(plan, key=lambda p: -EXPERIMENTS[p[0]].duration_s(EXPERIMENTS[p[0]].resolve(p[1])))


def _paper_job(task):
    """One run of ``smajoint paper`` (an executor task): run, write its folder, return the result.
    A run a signal cut is written, then the signal goes on (``KeyboardInterrupt``): nothing after it runs."""
    from argparse import Namespace

    from smajoint_mj.io.output import write_run

    name, opts, params, folder, rrd, spawn, connect, video, figure, position, guard = task
    if name == "design-sweep":
        run = design_sweep(params)
    else:
        sink = make_sink(Namespace(rrd=rrd, spawn=spawn, connect=connect, video=video), params, folder.name)
        run = run_simulated(name, params, freq=opts.freq_hz, seed=opts.seed, label=folder.name, sink=sink,
                            position=position, guard=guard)
    write_run(run, folder, params, figure=figure)
    if run.recording.stopped_by:
        raise KeyboardInterrupt(run.recording.stopped_by)
    return run


def cmd_paper(args) -> int:
    from smajoint_mj.studies.executor import Executor

    params = load_params(args)
    plan = paper_plan()
    jobs = min(args.jobs if args.jobs is not None else (os.cpu_count() or 1), len(plan))
    if args.spawn or args.connect:
        jobs = 1  # one live viewer stream at a time
    if args.rrd is not None and args.rrd.name != str(args.rrd):
        raise UserError(f"--rrd {args.rrd}: paper writes the recording into each experiment's folder; "
                        f"give a file name (e.g. run.rrd), not a path")
    check_viewer(args, rrd=Path(args.rrd.name) if args.rrd else None)
    docs = docs_page(args)
    out = out_dir(args, "paper")
    t0 = time.perf_counter()
    tasks = []
    for i, (name, opts) in enumerate(plan):
        exp = EXPERIMENTS[name]
        folder = out / exp.label(exp.resolve(opts))
        # --rrd NAME writes NAME into each experiment's folder.
        rrd = folder / args.rrd.name if args.rrd else None
        tasks.append((name, opts, params, folder, rrd, args.spawn, args.connect, args.video, not args.no_figure,
                      i % jobs, not args.no_guard))
    tasks.append(("design-sweep", None, params, out / "design-sweep", None, False, False, None, not args.no_figure,
                  0, False))
    with Executor(jobs) as ex:
        # a signal: every worker ends its run at the next tick and writes what it has; runs not begun are dropped
        done = ex.map(_paper_job, tasks, keep=True)
    if done.stopped_by:
        print(f"smajoint: interrupted ({done.stopped_by}); the runs so far are in {out}/", file=sys.stderr)
        return 130
    *runs, sweep = done
    order = {name: k for k, name in enumerate(EXPERIMENTS)}  # the table in the registry's order
    runs = sorted(runs, key=lambda r: (order[r.name], r.meta.get("freq_hz") or 0)) + [sweep]
    wall = time.perf_counter() - t0
    failed = [r for r in runs if r.recording.error]
    if failed:  # e.g. a state that became non-finite: never a table of NaN reported as a success
        print(f"smajoint: error: {failed[0].paper_key} stopped early: {failed[0].recording.error} "
              f"(its data is in {out}/)", file=sys.stderr)
        return 1
    print_paper_table(runs)
    if docs is not None:
        write_paper_page(docs, runs, command_line("paper", args, *(["--no-guard"] if args.no_guard else [])), args.preset)
    print(f"\nwall time {wall:.1f} s on {jobs} process{'es' if jobs > 1 else ''}; wrote {out}/"
          + (f" and {docs}" if docs is not None else ""))
    return 0


def cmd_sweep(args) -> int:
    import csv
    import json

    from tqdm import tqdm

    from smajoint_mj.core.files import atomic_path, write_text_atomic
    from smajoint_mj.studies.executor import Executor
    from smajoint_mj.studies.sweep import (
        MAX_VARIANT_TICKS,
        common_stable_timestep,
        make_variants,
        metric_names,
        parse_axis,
        plot_sweep,
        run_sweep_kept,
    )

    if not args.vary:
        raise UserError("sweep needs at least one --vary section.key=values")
    opts = run_options(args, args.experiment)
    if args.controller or args.controller_params:
        raise UserError("sweep runs the experiment's own controller; --controller is not supported here yet")
    if getattr(args, "warmup", None) or getattr(args, "no_guard", False):
        raise UserError("sweep runs each variant as the experiment defines it (the guard on, no warm-up); "
                        "--warmup and --no-guard are not supported here yet")
    axes = [parse_axis(v) for v in args.vary]
    metric = args.metric or EXPERIMENTS[args.experiment].sweep_metric
    if args.mechanism:  # variants of a mechanism's description, stepped in one world per chunk
        settings, variants, names, metric, ticks = mechanisms.sweep_variants(args, axes, opts, metric)
        dt = None
    else:
        params = load_params(args)
        settings, variants = make_variants(params, axes)
        dt = common_stable_timestep(variants)
        ticks = check_run_length(args.experiment, variants[0], args.duration, **opts)
        names = metric_names(args.experiment, variants[0], args.duration, opts["freq"], opts["seed"])
    if ticks * len(variants) > MAX_VARIANT_TICKS:
        raise UserError(f"{len(variants)} variants x {ticks} ticks is too much for one sweep (at most "
                        f"{MAX_VARIANT_TICKS:.3g}); vary fewer values or give a shorter --duration")
    if metric not in names:  # checked before any work, from the metrics a run of this length reports
        raise UserError(f"--metric {metric}: not a metric of {args.experiment} ({', '.join(names)})")
    out = out_dir(args, f"sweep-{args.mechanism + '-' if args.mechanism else ''}{args.experiment}")
    if dt is not None:
        print(f"note: time step lowered to {dt:.4g} s, stable for every variant", file=sys.stderr)
        variants = [v.with_overrides({"sim": {"timestep_s": dt}}) for v in variants]
    t0 = time.perf_counter()
    with Executor(args.jobs, args.ray) as ex, tqdm(total=len(variants), desc=f"sweep {args.experiment}",
                                                  unit="variant", disable=None, file=sys.stderr) as bar:
        results = run_sweep_kept(args.experiment, variants, duration=args.duration, freq=opts["freq"],
                                 progress=bar.update, seed=opts["seed"], executor=ex)
    stopped_by = results.stopped_by
    wall = time.perf_counter() - t0
    keys = [a.key for a in axes]
    empty = {n: math.nan for n in names}
    metrics = [r[0] if r is not None and not r[1] else empty for r in results]
    problems = {i: r[1] for i, r in enumerate(results) if r is not None and r[1]}
    done = sum(r is not None for r in results)
    with signals.deferred():  # the sweep's files are written whole whatever signal comes now
        out.mkdir(parents=True, exist_ok=True)
        with atomic_path(out / "sweep.csv") as tmp, open(tmp, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(keys + names + ["status"])
            for s_, m, r in zip(settings, metrics, results):
                status = "not run (interrupted)" if r is None else (r[1] or "ok")
                w.writerow([s_[k] for k in keys] + [f"{m.get(k, math.nan):.6g}" for k in names] + [status])
        if done:
            plot_sweep(settings, metrics, axes, metric, out / "sweep.png", f"{args.experiment}: {metric}")
        late = signals.pending()
        cut = {"interrupted": bool(stopped_by or late), "stopped_by": stopped_by or late or "",
               "variants_done": done, "variants_non_finite": len(problems)}
        write_text_atomic(out / "summary.json", json.dumps({
            "experiment": args.experiment, **cut, "vary": {a.key: a.values for a in axes},
            "variants": len(variants), "wall_s": wall, "metric": metric, "backend": results.backend,
            "retries": results.retries,
            "non_finite": {str(i): p for i, p in problems.items()}}, indent=2) + "\n")
    width = max(len(k) for k in keys) + 2
    print("  ".join(f"{k:>{width}s}" for k in keys) + f"  {metric:>16s}")
    for s_, m in zip(settings, metrics):
        print("  ".join(f"{s_[k]!s:>{width}s}" for k in keys) + f"  {m.get(metric, math.nan):16.3f}")
    retried = f", {results.retries} chunk(s) retried after a worker died" if results.retries else ""
    print(f"{done} of {len(variants)} variants in {wall:.1f} s on {results.backend}{retried}; wrote {out}/")
    if stopped_by:
        print(f"smajoint: interrupted ({stopped_by}) after {done} of {len(variants)} variants; "
              f"they are in {out}/sweep.csv", file=sys.stderr)
        return 130
    if problems:
        i, p = next(iter(problems.items()))
        print(f"smajoint: error: {len(problems)} variant(s) became non-finite (variant {i}, "
              f"{settings[i]}: {p}); their metrics are left empty", file=sys.stderr)
        return 1
    return 0


def cmd_params(args) -> int:
    from smajoint_mj.core.params import PRESET_NOTES

    params = load_params(args)
    print(f"{'parameter':42s} {'value':>14s}  {'range':>16s}  source")
    for key, value, bounds, source in param_table(params):
        print(f"{key:42s} {value!s:>14s}  {bounds:>16s}  {source}")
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
