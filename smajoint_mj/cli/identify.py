"""``smajoint identify``: fit the twin to recorded runs (or to the paper's numbers), validate it.

    smajoint identify LOG.csv [LOG.csv ...] --out DIR [--fit KEY,KEY=LO:HI,...] [--validate LOG.csv ...]
    smajoint identify --targets paper --out DIR

Writes ``fitted.toml`` (accepted by every command's ``--params``), ``identify.json`` and ``identify.png``.
Exit status 0 on a converged fit, 1 when the fit stopped before converging (its best set and report
are written all the same), 2 on bad input.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

from smajoint_mj.cli.common import (
    UserError,
    add_jobs,
    add_param_options,
    add_ray,
    command_group,
    load_params,
    number,
    out_dir,
)


@command_group(order=5)
def register(sub) -> None:
    p = sub.add_parser("identify", help="fit the twin's parameters to recorded runs (or --targets paper)")
    p.add_argument("logs", nargs="*", type=Path, metavar="LOG.csv", help="runs to fit (any run's CSV)")
    p.add_argument("--fit", metavar="KEY,KEY=LO:HI,...",
                   help="parameters to fit, optionally with bounds (default: the set in "
                        "smajoint_mj/studies/identify/fit.py DEFAULT_FIT)")
    p.add_argument("--validate", nargs="+", type=Path, default=[], metavar="LOG.csv",
                   help="held-out runs to predict with the fitted set")
    p.add_argument("--targets", choices=("paper",), help="fit the paper's reported numbers instead of logs")
    p.add_argument("--max-evals", type=number("--max-evals", lo=1, inclusive_lo=True, integer=True), default=25,
                   help="at most this many Jacobians (each one batched run of k + 1 variants; default 25)")
    add_jobs(p, what="worker processes, and the number of chunks each Jacobian's variants are split into")
    add_ray(p, "replays of each Jacobian")
    p.add_argument("--out", type=Path, help="output folder (default: a new folder under runs/)")
    p.add_argument("--no-figure", action="store_true", help="skip identify.png")
    add_param_options(p)
    p.add_argument("--mechanism", metavar="NAME|DIR",
                   help="identify a mechanism's bundles from its runs (docs/mechanisms.md); writes fitted/mechanism.toml")
    p.set_defaults(handler=cmd_identify)


def _progress(total: int, label: str):
    from tqdm import tqdm

    return tqdm(total=total, desc=label, unit="jacobian", disable=None, file=sys.stderr, leave=False)


def cmd_identify(args) -> int:
    from smajoint_mj.studies.executor import Executor
    from smajoint_mj.studies.identify import replay as R
    from smajoint_mj.studies.identify.fit import parse_fit, run_fit, with_values
    from smajoint_mj.studies.identify.logs import LogError, read_log

    if args.mechanism:
        return cmd_identify_mechanism(args)
    if args.targets:
        if args.logs or args.validate:
            raise UserError("--targets paper fits the paper's numbers: give no logs")

        return cmd_targets(args)
    if not args.logs:
        raise UserError("identify needs at least one LOG.csv (or --targets paper)")
    base = load_params(args)
    fit = parse_fit(args.fit, base)
    try:
        logs = [read_log(p) for p in args.logs]
        val_logs = [read_log(p) for p in args.validate]
    except LogError as err:
        raise UserError(str(err)) from None
    out = out_dir(args, "identify")
    from smajoint_mj.studies.identify.problems import log_problem, rms_per_log

    # one pool (or Ray runtime) for every Jacobian; an unreachable --ray fails first
    with Executor(args.jobs, args.ray) as ex:
        problem = log_problem(base, fit, logs, ex)
        bar = _progress(args.max_evals + 1, "identify")
        try:
            result = run_fit(problem, max_evals=args.max_evals, on_eval=lambda: bar.update(1))
            fitted = with_values(base, fit, result.x)
            t0 = time.perf_counter()
            val_traces = R.replay([base, fitted], val_logs, ex) if val_logs else []
            val_wall = time.perf_counter() - t0
        finally:
            bar.close()
    return write_log_report(args, out, base, fitted, fit, logs, val_logs, result, val_traces, val_wall,
                            rms_per_log)


def write_log_report(args, out, base, fitted, fit, logs, val_logs, result, val_traces, val_wall, rms_per_log):
    import numpy as np

    from smajoint_mj.studies.identify.report import params_toml, plot, write_json

    out.mkdir(parents=True, exist_ok=True)
    rms_before = rms_per_log(result.start.residual, logs)
    rms_after = rms_per_log(result.best.residual, logs)
    validation = []
    panels = []
    for log, rb, ra, tb, ta in zip(logs, rms_before, rms_after, result.start.extra, result.best.extra):
        panels.append({"role": "fitted on", "name": log.name, "time_s": log.time_s, "measured": log.theta_deg,
                       "before": tb, "after": ta, "rms_before": rb, "rms_after": ra})
    for log, tr in zip(val_logs, val_traces):
        rb = float(np.sqrt(np.mean((tr[0] - log.theta_deg) ** 2)))
        ra = float(np.sqrt(np.mean((tr[1] - log.theta_deg) ** 2)))
        validation.append({"log": str(log.name), "rms_before_deg": rb, "rms_after_deg": ra, "rows": len(log)})
        panels.append({"role": "held out", "name": log.name, "time_s": log.time_s, "measured": log.theta_deg,
                       "before": tr[0], "after": tr[1], "rms_before": rb, "rms_after": ra})
    status = "converged" if result.converged else "did not converge"
    header = [f"smajoint identify: fitted to {', '.join(str(p) for p in args.logs)}",
              f"{status} after {result.n_evals} Jacobians; use with --params {out / 'fitted.toml'}",
              "not determined by these logs (kept, but not to be trusted): "
              + (", ".join(result.stats["undetermined"]) or "none")]
    (out / "fitted.toml").write_text(params_toml(fitted, header))
    report = {
        "logs": [{"path": str(p), "rows": len(log), "duration_s": log.duration_s, "duties": log.source,
                  "rms_before_deg": rb, "rms_after_deg": ra}
                 for p, log, rb, ra in zip(args.logs, logs, rms_before, rms_after)],
        "validation": validation,
        "converged": result.converged, "message": result.message,
        "optimizer": "scipy.optimize.least_squares (trf, bounds), batched forward-difference Jacobian",
        "jacobians": result.n_evals, "model_evals": result.model_evals, "wall_s": result.wall_s,
        "model_evals_per_s": result.model_evals / max(result.eval_wall_s, 1e-9),
        "validation_wall_s": val_wall,
        **result.stats,
        "start_params": base.to_dict(),
    }
    write_json(report, out / "identify.json")
    if not args.no_figure:
        plot(panels, out / "identify.png", f"identify: {len(fit)} parameters, {status}")
    return print_fit(result, status, out, list(zip(args.logs, rms_before, rms_after)),
                     [(v["log"], v["rms_before_deg"], v["rms_after_deg"]) for v in validation], "deg")


def print_fit(result, status: str, out, fitted, held, units: str, note: str = "") -> int:
    """The end of a fit on the terminal, one printer for the joint and a mechanism: the statistics,
    each log's RMS before and after (``fitted``, ``held``: (log, before, after)), the status line.
    Returns the exit status: 1, with a warning, when the fit did not converge."""
    from smajoint_mj.studies.identify.report import print_table

    print_table(result.stats)
    print()
    for p, before, after in fitted:
        print(f"fitted on {p}: RMS {before:.3f} {units} before, {after:.3f} {units} after{note}")
    for p, before, after in held:
        print(f"held out  {p}: RMS {before:.3f} {units} before, {after:.3f} {units} after")
    print(f"{status}: {result.message}; {result.n_evals} Jacobians, {result.model_evals} model runs, "
          f"{result.wall_s:.1f} s; wrote {out}/")
    if not result.converged:
        print(f"smajoint: warning: the fit did not converge; its best set and report are in {out}/", file=sys.stderr)
        return 1
    return 0


def cmd_targets(args) -> int:
    """``smajoint identify --targets paper``: the fit to the paper's reported numbers, and its report."""
    from smajoint_mj.studies.executor import Executor
    from smajoint_mj.studies.identify.fit import parse_fit, run_fit, with_values
    from smajoint_mj.studies.identify.report import params_toml, print_table, write_json
    from smajoint_mj.studies.identify.targets import PAPER_FIT, target_problem, target_table

    base = load_params(args)
    fit = parse_fit(args.fit or PAPER_FIT, base)
    out = out_dir(args, "identify-paper")
    from tqdm import tqdm

    bar = tqdm(total=args.max_evals + 1, desc="identify --targets paper", unit="jacobian", disable=None,
               file=sys.stderr, leave=False)
    t0 = time.perf_counter()
    try:
        # one pool (or Ray runtime) for every Jacobian; an unreachable --ray fails first
        with Executor(args.jobs, args.ray) as ex:
            result = run_fit(target_problem(base, fit, ex), max_evals=args.max_evals,
                             on_eval=lambda: bar.update(1))
    finally:
        bar.close()
    fitted = with_values(base, fit, result.x)
    rows = target_table(result.start.extra, result.best.extra)
    out.mkdir(parents=True, exist_ok=True)
    status = "converged" if result.converged else "did not converge"
    (out / "fitted.toml").write_text(params_toml(fitted, [
        "smajoint identify --targets paper: fitted to the paper's reported numbers (Section 4.2-4.4)",
        f"{status} after {result.n_evals} Jacobians"]))
    write_json({"targets": rows, "converged": result.converged, "message": result.message,
                "jacobians": result.n_evals, "model_evals": result.model_evals,
                "wall_s": time.perf_counter() - t0, **result.stats}, out / "identify.json")
    print_table(result.stats)
    print()
    print(f"{'run':10s} {'metric':28s} {'paper':>8s} {'before':>8s} {'fitted':>8s} {'residual':>9s}")
    for r in rows:
        print(f"{r['run']:10s} {r['metric']:28s} {r['paper']:8.3f} {r['before']:8.3f} {r['after']:8.3f} "
              f"{r['residual_after']:+9.3f}")
    print(f"{status}: {result.message}; wrote {out}/")
    return 0 if result.converged else 1




def cmd_identify_mechanism(args) -> int:
    """``smajoint identify --mechanism NAME LOG.csv ...``: the bundles' parameters fitted per bundle."""
    import numpy as np

    from smajoint_mj.cli.mechanisms import mechanism_from_args, refuse_joint_options
    from smajoint_mj.studies.executor import Executor
    from smajoint_mj.studies.identify import mechanism as M
    from smajoint_mj.studies.identify.fit import run_fit, with_values
    from smajoint_mj.studies.identify.logs import LogError
    from smajoint_mj.studies.identify.report import write_json

    if args.targets:
        raise UserError("--targets paper: the paper's numbers are the paper joint's, not a mechanism's")
    if not args.logs:
        raise UserError("identify --mechanism needs at least one LOG.csv (a run of the mechanism)")
    refuse_joint_options(args, "identify")
    mech = mechanism_from_args(args)
    fit = M.parse_fit(args.fit, mech)
    try:
        logs = [M.read_mechanism_log(p, mech) for p in args.logs]
        val_logs = [M.read_mechanism_log(p, mech) for p in args.validate]
    except LogError as err:
        raise UserError(str(err)) from None
    out = out_dir(args, f"identify-{mech.name}")
    with Executor(args.jobs, args.ray) as ex:
        problem = M.mechanism_problem(mech, fit, logs, ex)
        bar = _progress(args.max_evals + 1, f"identify {mech.name}")
        try:
            result = run_fit(problem, max_evals=args.max_evals, on_eval=lambda: bar.update(1))
            fitted = with_values(mech, fit, result.x)
            val = M.replay([mech, fitted], val_logs, ex) if val_logs else []
        finally:
            bar.close()
    out.mkdir(parents=True, exist_ok=True)
    status = "converged" if result.converged else "did not converge"
    (out / "fitted").mkdir(exist_ok=True)
    (out / "fitted" / "mechanism.toml").write_text(M.description_toml(fitted, [
        f"smajoint identify --mechanism {mech.name}: fitted to {', '.join(str(p) for p in args.logs)}",
        f"{status} after {result.n_evals} Jacobians; run it with --mechanism {out / 'fitted'}"]))
    before, after = M.rms_per_log(result.start.residual, logs), M.rms_per_log(result.best.residual, logs)
    validation = [{"log": log.name, "rms_before": float(np.sqrt(np.mean((t[0] - log.positions) ** 2))),
                   "rms_after": float(np.sqrt(np.mean((t[1] - log.positions) ** 2)))} for log, t in zip(val_logs, val)]
    write_json({"mechanism": mech.name, "logs": [{"path": str(p), "rows": len(log), "rms_before": b, "rms_after": a}
                                                 for p, log, b, a in zip(args.logs, logs, before, after)],
                "validation": validation, "converged": result.converged, "message": result.message,
                "jacobians": result.n_evals, "model_evals": result.model_evals, "wall_s": result.wall_s,
                "units": {j.name: j.unit for j in mech.joints}, **result.stats}, out / "identify.json")
    units = "/".join(sorted({j.unit for j in mech.joints}))
    return print_fit(result, status, out, list(zip(args.logs, before, after)),
                     [(v["log"], v["rms_before"], v["rms_after"]) for v in validation], units, " (every joint)")
