"""The controller-design commands of ``smajoint``: ``tune`` and ``compare-controllers``.

    smajoint tune EXPERIMENT --controller NAME [--freq HZ] [--controller-params START.toml] ...
    smajoint compare-controllers [--plants nominal,h0x2,...] [--runs step,sine-0.1] ...
"""
from __future__ import annotations

import csv
import json
import math
import sys
import time
from pathlib import Path

from smajoint_mj.cli.common import (
    UserError,
    add_docs,
    add_guard,
    add_jobs,
    add_param_options,
    add_ray,
    add_warmup,
    command_group,
    command_line,
    docs_page,
    load_params,
    number,
    out_dir,
    progress_bar,
    say,
)
from smajoint_mj.experiments.paper import EXPERIMENTS
from smajoint_mj.io.output import json_safe

# compare-controllers' exit status when every run finished but the true wire temperature of at least
# one (controller, run, plant) passed control.wire_limit_c (the tables are written either way)
OVER_LIMIT = 3
DEFAULT_RUNS = "step,sine-0.05,sine-0.1,sine-0.2,disturbance,bandwidth"  # studies.compare.RUNS (runs_text)


def _design_params(args, fallback):
    from smajoint_mj.core.params import JointParams

    path = getattr(args, "design_params", None)
    return JointParams.from_toml(path) if path is not None else fallback


@command_group(order=5)
def register(sub) -> None:
    p = sub.add_parser("tune", help="optimise a controller's gains for an experiment on the twin (all cores)")
    p.add_argument("experiment", choices=[n for n, e in EXPERIMENTS.items() if e.closed_loop])
    p.add_argument("--controller", default="pi", metavar="NAME", help="controller to tune (default: pi)")
    p.add_argument("--controller-params", type=Path, metavar="FILE.toml", help="starting gains")
    p.add_argument("--freq", type=number("--freq"), help="frequency of a sine, Hz")
    p.add_argument("--duration", type=number("--duration"), help="simulated seconds per candidate")
    p.add_argument("--generations", type=number("--generations", lo=1, inclusive_lo=True, integer=True), default=4)
    p.add_argument("--population", type=number("--population", lo=2, inclusive_lo=True, integer=True), default=16)
    p.add_argument("--seed", type=number("--seed", lo=0, inclusive_lo=True, integer=True), default=0)
    p.add_argument("--temp-limit-c", type=number("--temp-limit-c", lo=20, hi=200), default=110.0,
                   help="wire temperature above which the objective is penalised (default 110)")
    add_warmup(p)  # each candidate's, as the run it is tuned for will have: the objective over t >= 0
    add_jobs(p, what="worker processes, and the number of batches a generation is split into")
    add_ray(p, "batches of candidates")
    p.add_argument("--out", type=Path, help="output folder (default: a new folder under runs/)")
    add_param_options(p)
    p.set_defaults(handler=cmd_tune)

    p = sub.add_parser("compare-controllers",
                       help="every controller on the staircase and the sines, nominal and perturbed plants")
    p.add_argument("--runs", default=DEFAULT_RUNS, help=f"runs (default: {DEFAULT_RUNS})")
    p.add_argument("--plants", help="plants, comma-separated (default: all; see docs/controllers.md)")
    p.add_argument("--add", action="append", default=[], metavar="LABEL=NAME[:FILE.toml]",
                   help="another controller row (repeatable)")
    p.add_argument("--only", help="only these rows, comma-separated labels")
    p.add_argument("--design-params", type=Path, metavar="FILE.toml",
                   help="the model the controllers are designed on (default: the nominal parameters)")
    p.add_argument("--duration", type=number("--duration"), help="simulated seconds per run (default: each run's)")
    add_warmup(p)
    add_guard(p)
    add_jobs(p)
    p.add_argument("--out", type=Path, help="output folder (default: a new folder under runs/)")
    p.add_argument("--no-figure", action="store_true", help="skip the PNG figure")
    add_param_options(p)
    add_docs(p, "the tables")
    p.set_defaults(handler=cmd_compare)


def _experiment_and_freq(args):
    exp = EXPERIMENTS[args.experiment]
    if args.freq is not None and "freq_hz" not in exp.options:
        raise UserError(f"--freq does not apply to the {args.experiment} experiment")
    return exp.resolve(None).freq_hz if args.freq is None else args.freq


def cmd_tune(args) -> int:
    from controllers.registry import ControllerParamError, load_gains, spec
    from smajoint_mj.studies.executor import Executor
    from smajoint_mj.studies.tune import gains_toml, tune

    try:
        s = spec(args.controller)
        if not s.closed_loop:
            raise ControllerParamError(f"'{args.controller}' is an open-loop controller")
        start = load_gains(args.controller_params) if args.controller_params else {}
        s.check(start, str(args.controller_params or ""))
    except ControllerParamError as err:
        raise UserError(str(err)) from None
    if not start and args.controller == EXPERIMENTS[args.experiment].controller:
        start = dict(EXPERIMENTS[args.experiment].gains)  # from the experiment's own gains
    freq = _experiment_and_freq(args)
    params = load_params(args)
    out = out_dir(args, f"tune-{args.controller}-{args.experiment}")
    total = args.generations * args.population
    with Executor(args.jobs, args.ray) as ex:  # an unreachable --ray fails here, before any folder or work
        out.mkdir(parents=True, exist_ok=True)
        bar = progress_bar(total, f"tune {args.controller}", unit="candidate")
        t0 = time.perf_counter()
        try:
            result = tune(args.controller, args.experiment, params, start=start, generations=args.generations,
                          population=args.population, seed=args.seed, duration=args.duration, freq=freq,
                          temp_limit_c=args.temp_limit_c, progress=bar.update, executor=ex, warmup_s=args.warmup)
        finally:
            bar.close()
        wall = time.perf_counter() - t0
    what = f" {freq:g} Hz" if freq is not None else ""
    note = (f"{what}, {args.generations} x {args.population} candidates, seed {args.seed}"
            + (f", warm-up {args.warmup:g} s" if args.warmup else ""))
    toml_path = out / f"{args.controller}.toml"
    toml_path.write_text(gains_toml(result, note))
    with open(out / "history.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(result.history[0]))
        w.writeheader()
        w.writerows(result.history)
    (out / "summary.json").write_text(json.dumps(json_safe({
        "controller": args.controller, "experiment": args.experiment, "freq_hz": freq, "start": result.start,
        "best": result.best, "start_metrics": result.start_metrics, "best_metrics": result.best_metrics,
        "wall_s": wall, "backend": f"ray ({args.ray})" if args.ray else "local"}), indent=2, default=lambda v: None) + "\n")
    print(f"{'':14s} {'objective':>10s} {'rmse_deg':>9s} {'peak_deg':>9s} {'T_peak_c':>9s}  gains")
    for label, g, m in (("start", result.start, result.start_metrics), ("best", result.best, result.best_metrics)):
        peak = m.get("overshoot_max_deg") if args.experiment == "step" else m.get("peak_abs_error_after_start_deg")
        gains = ", ".join(f"{k}={v:.4g}" for k, v in g.items() if math.isfinite(v))
        print(f"{label:14s} {m['objective']:10.3f} {m['rmse_deg']:9.3f} {peak:9.3f} {m['peak_temp_c']:9.1f}  {gains}")
    where = f" on ray ({args.ray})" if args.ray else ""
    print(f"{total} candidates in {wall:.1f} s{where}; wrote {toml_path} (use it with --controller-params)")
    return 0


def _entries(args, runs):
    from controllers.registry import ControllerParamError, load_gains, spec
    from smajoint_mj.studies.compare import Entry, default_entries

    entries = default_entries(runs)
    for item in args.add:
        if "=" not in item:
            raise UserError(f"--add expects LABEL=NAME[:FILE.toml], got '{item}'")
        label, rest = item.split("=", 1)
        name, _, path = rest.partition(":")
        try:
            gains = load_gains(Path(path)) if path else {}
            spec(name).check(gains, path)
        except ControllerParamError as err:
            raise UserError(str(err)) from None
        entries.append(Entry(label, name, gains, path or "defaults"))
    if args.only:
        want = args.only.split(",")
        unknown = [w for w in want if w not in {e.label for e in entries}]
        if unknown:
            raise UserError(f"--only: unknown row '{unknown[0]}' (rows: {', '.join(e.label for e in entries)})")
        entries = [e for e in entries if e.label in want]
    return entries


def _runs(text: str):
    out = []
    for item in text.split(","):
        name, _, freq = item.partition("-")
        if name not in EXPERIMENTS or not EXPERIMENTS[name].closed_loop:
            raise UserError(f"--runs: unknown run '{item}' (e.g. step, sine-0.05, sine-0.1)")
        try:
            f = float(freq) if freq else None
        except ValueError:
            raise UserError(f"--runs: '{item}' is not NAME or NAME-FREQ") from None
        if (f is not None) != ("freq_hz" in EXPERIMENTS[name].options) or (f is not None and not f > 0):
            raise UserError(f"--runs: '{item}' needs {'a' if f is None else 'no'} frequency")
        out.append((name, f))
    return out


def cmd_compare(args) -> int:
    from smajoint_mj.studies.compare import (
        PERTURBATIONS,
        compare,
        guard_table,
        nominal_table,
        over_limit_rows,
        plot,
        robustness_table,
    )
    from smajoint_mj.studies.executor import Executor

    params = load_params(args)
    design = _design_params(args, params)
    runs = _runs(args.runs)
    which = None
    if args.plants:
        which = args.plants.split(",")
        known = [p for p, _ in PERTURBATIONS]
        bad = [w for w in which if w not in known]
        if bad:
            raise UserError(f"--plants: unknown plant '{bad[0]}' (known: {', '.join(known)})")
        if "nominal" not in which:
            which = ["nominal"] + which  # the ratios need it
    entries = _entries(args, runs)
    docs = docs_page(args)
    out = out_dir(args, "compare-controllers")
    out.mkdir(parents=True, exist_ok=True)
    n_tasks = len(entries) * len(runs)
    bar = progress_bar(n_tasks, "compare-controllers", unit="run")
    t0 = time.perf_counter()
    try:
        with Executor(args.jobs) as ex:
            result = compare(entries, params, design, runs=runs, which=which, duration=args.duration,
                             progress=lambda t: bar.update(1), executor=ex, warmup_s=args.warmup,
                             guard=not args.no_guard)
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    rows = result["rows"]
    start = f"{args.warmup:g} s warm-up" if args.warmup else "cold start"
    guard_line = ("thermal guard off (--no-guard)" if args.no_guard else
                  f"thermal guard on the design model, limit {params.control.wire_limit_c:g} C, convection margin "
                  f"{params.control.guard_conv_margin:g}")
    guarded = guard_table(rows, result["plants"])
    over = over_limit_rows(rows)
    names = list(dict.fromkeys(k for r in rows for k in r))
    with open(out / "compare.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=names)
        w.writeheader()
        w.writerows(rows)
    (out / "summary.json").write_text(json.dumps({
        "entries": [{"label": e.label, "controller": e.controller, "gains": e.gains, "per_run": e.per_run,
                     "source": e.source}
                    for e in entries],
        "plants": result["plants"], "runs": [list(r) for r in runs], "update_time_us": result["timing"],
        "warmup_s": args.warmup or 0.0, "guard": guard_line,
        "over_limit": [{k: r[k] for k in ("controller", "run", "plant", "peak_temp_c")} for r in over],
        "wall_s": wall}, indent=2, default=lambda v: None) + "\n")
    if not args.no_figure:
        plot(result, out / "compare.png")
    nominal, robust = nominal_table(rows), robustness_table(rows, result["plants"])
    timing = "\n".join(f"  {label:10s} {t['median_us']:8.1f} / {t['max_us']:8.1f} us"
                       for label, t in result["timing"].items())
    print(f"nominal plant (10-bit ADC, {start}; {guard_line}):")
    print(nominal)
    print("\nRMSE (deg) on every plant ('*': more than twice the nominal; '~': limit cycle in a hold; "
          "'!': a plant's true wire temperature passed the limit):")
    print(robust)
    print("\nseconds the thermal guard capped a duty ('-': never):")
    print(guarded)
    print("\nupdate time per control tick (this PC, median / worst of a replayed 0.1 Hz sine):")
    print(timing)
    if docs is not None:
        from smajoint_mj.io.results_page import code, write_page

        given = [f"--runs {args.runs}" if args.runs != DEFAULT_RUNS else "",
                 f"--plants {args.plants}" if args.plants else "", *(f"--add {a}" for a in args.add),
                 f"--only {args.only}" if args.only else "",
                 f"--design-params {args.design_params}" if args.design_params else "",
                 f"--duration {args.duration:g}" if args.duration is not None else "",
                 f"--warmup {args.warmup:g}" if args.warmup else "", "--no-guard" if args.no_guard else ""]
        write_page(docs, "The controller benchmark", command_line("compare-controllers", args, *filter(None, given)),
                   "Every controller row on the staircase, the sines and the load pulse, on the nominal plant and on the plants "
                   "moved away from the design model; what the rows and columns are: "
                   "[controllers](../controllers.md#the-benchmark).",
                   f"## Nominal plant (10-bit ADC, {start}; {guard_line})", code(nominal),
                   "## RMSE (deg) on every plant\n\n'*': more than twice the nominal RMSE; '~': a limit cycle in a hold.",
                   code(robust),
                   "## Seconds the thermal guard capped a duty\n\n'-': never.", code(guarded),
                   "## Update time per control tick\n\nMedian / worst of a replayed 0.1 Hz sine, on the machine "
                   "that ran the command (the times depend on it; their ratio to the 10 ms period is what matters).",
                   code(timing))
    print(f"\n{n_tasks} runs x {len(result['plants'])} plants in {wall:.1f} s; wrote {out}/", file=sys.stdout)
    if over:
        first = over[0]
        say(f"smajoint: {len(over)} run(s) passed the wire temperature limit {params.control.wire_limit_c:g} C "
            f"(first: {first['controller']} {first['run']} on {first['plant']}, {first['peak_temp_c']:.1f} C)")
        return OVER_LIMIT
    return 0
