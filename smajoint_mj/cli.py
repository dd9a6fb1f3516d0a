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

from .params import JointParams, ParamError, PRESETS, source_table

EXPERIMENTS = ("open-loop", "step", "sine")


class UserError(Exception):
    """A mistake in what the user asked for; printed as one line."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, not argparse's usage dump
        raise UserError(message)


def _positive(name: str):
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got '{text}'") from None
        if not (math.isfinite(v) and v > 0):
            raise argparse.ArgumentTypeError(f"{name} must be a positive number, got '{text}'")
        return v
    return parse


def _parse_set(items: list[str]) -> dict[str, object]:
    import tomllib

    out: dict[str, object] = {}
    for item in items:
        if "=" not in item:
            raise UserError(f"--set expects section.key=value, got '{item}'")
        key, text = item.split("=", 1)
        try:
            value = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            value = text  # a bare word: a string
        out[key.strip()] = value
    return out


def load_params(args) -> JointParams:
    params = PRESETS[args.preset] if getattr(args, "preset", None) else JointParams()
    if getattr(args, "params", None):
        params = JointParams.from_toml(args.params, base=params)
    if getattr(args, "set", None):
        params = params.with_overrides(_parse_set(args.set), origin="--set")
    return params


def add_common(p: argparse.ArgumentParser, duration: bool = True) -> None:
    p.add_argument("--out", type=Path, help="output folder (default: a new folder under runs/)")
    p.add_argument("--params", type=Path, help="TOML file overriding any parameters")
    p.add_argument("--preset", choices=sorted(PRESETS), help="named parameter set (default: table2)")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override one parameter, e.g. --set wire.length_mm=100 (repeatable)")
    if duration:
        p.add_argument("--duration", type=_positive("--duration"), help="simulated seconds")
    p.add_argument("--no-figure", action="store_true", help="skip the PNG figure")
    add_viewer(p)


def add_viewer(p: argparse.ArgumentParser) -> None:
    """rerun flags; without them nothing of rerun is imported."""
    g = p.add_argument_group("visual logging (rerun)")
    g.add_argument("--rrd", type=Path, metavar="FILE", help="write a rerun recording (headless)")
    g.add_argument("--spawn", action="store_true", help="open a rerun viewer and stream the run live")
    g.add_argument("--connect", metavar="ADDR", help="stream to a running rerun viewer (e.g. rerun+http://127.0.0.1:9876/proxy)")
    g.add_argument("--video", action="store_true", help="also log rendered camera frames (MuJoCo offscreen, headless)")


def make_sink(args, params, name: str, rrd: Path | None = None, hardware: bool = False):
    """A rerun sink if any rerun flag was given, else None (and rerun is never imported)."""
    rrd = rrd if rrd is not None else getattr(args, "rrd", None)
    if getattr(args, "spawn", False) and getattr(args, "connect", None):
        raise UserError("give --spawn or --connect, not both")
    if not (rrd or getattr(args, "spawn", False) or getattr(args, "connect", None)):
        if getattr(args, "video", False):
            raise UserError("--video needs --rrd, --spawn or --connect")
        return None
    from .rerun_log import RerunSink

    return RerunSink(params, name=name, rrd=rrd, spawn=args.spawn, connect=args.connect,
                     video=args.video, hardware=hardware)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="smajoint", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    p = sub.add_parser("open-loop", help="Fig. 8: left wires at 4.5 V for 2 s, 15 s in all")
    add_common(p)
    p = sub.add_parser("step", help="Fig. 9: the step staircase 0 -> 30 -> -30 -> 0 deg")
    add_common(p)
    p = sub.add_parser("sine", help="Fig. 10-11: 30 deg sinusoid tracking")
    add_common(p)
    p.add_argument("--freq", type=_positive("--freq"), default=0.05, help="frequency in Hz (default 0.05)")
    p = sub.add_parser("design-sweep", help="Fig. 3: rotation vs wire length and radius difference")
    add_common(p, duration=False)
    p = sub.add_parser("paper", help="all four experiments and the comparison with the paper")
    add_common(p, duration=False)
    p.add_argument("--jobs", type=int, help="worker processes (default: one per core, at most 4)")
    p = sub.add_parser("sweep", help="run an experiment over combinations of parameters, on all cores")
    p.add_argument("experiment", choices=EXPERIMENTS)
    p.add_argument("--vary", action="append", default=[], metavar="SECTION.KEY=A:B:N|V1,V2",
                   help="a parameter and its values (repeatable; the sweep is every combination)")
    p.add_argument("--freq", type=_positive("--freq"), help="sine frequency in Hz (default 0.05)")
    p.add_argument("--jobs", type=int, help="worker processes (default: all cores)")
    p.add_argument("--metric", help="metric to plot (default: peak_angle_deg or rmse_deg)")
    p.add_argument("--out", type=Path, help="output folder (default: a new folder under runs/)")
    p.add_argument("--params", type=Path)
    p.add_argument("--preset", choices=sorted(PRESETS))
    p.add_argument("--set", action="append", default=[])
    p.add_argument("--duration", type=_positive("--duration"))
    p = sub.add_parser("params", help="print every parameter with its value and source")
    p.add_argument("--params", type=Path)
    p.add_argument("--preset", choices=sorted(PRESETS))
    p.add_argument("--set", action="append", default=[])
    try:
        from hardware.cli import register
    except ImportError:
        register = None
    if register is not None:
        register(sub)
    return parser


# --- running ---------------------------------------------------------------------------
def _progress_bar(total: int, label: str, position: int = 0):
    from tqdm import tqdm

    return tqdm(total=total, desc=label, unit="tick", leave=False, disable=None, mininterval=0.5,
                file=sys.stderr, position=position)


def run_with_progress(name: str, plant, params: JointParams, duration=None, freq=None, label=None,
                      sink=None, position: int = 0, runner=None, stream=None):
    """One experiment on ``plant`` with a progress bar and, if given, a rerun sink.

    ``runner`` (default ``run_experiment``) is called as runner(name, plant, params, duration=...,
    freq=..., on_tick=...); ``smajoint hil`` passes its own. ``stream`` (a
    :class:`~smajoint_mj.output.RowStreamer`) gets every row as it comes.
    """
    from .experiments import n_ticks, run_experiment

    runner = runner or run_experiment
    total = n_ticks(name, params, duration, freq)
    bar = _progress_bar(total, label or name, position)

    def on_tick(k: int, row: dict) -> None:
        bar.update(1)
        if sink is not None:
            sink.on_tick(k, row)
        if stream is not None:
            stream.on_tick(k, row)

    try:
        run = runner(name, plant, params, duration=duration, freq=freq, on_tick=on_tick)
    finally:
        bar.close()
    if sink is not None:
        sink.finish(run)
    return run


def run_simulated(name: str, params: JointParams, duration=None, freq=None, label=None, sink=None,
                  position: int = 0):
    """One experiment on a fresh simulated joint."""
    from .sim_plant import SimPlant

    return run_with_progress(name, SimPlant(params), params, duration, freq, label, sink, position)


def _out_dir(args, name: str) -> Path:
    from .output import new_run_dir

    return args.out if args.out is not None else new_run_dir(name)


def print_metrics(run, file=None) -> None:
    file = file or sys.stdout
    from .experiments import PAPER_VALUES

    paper = PAPER_VALUES.get(run.paper_key, {})
    print(f"{run.paper_key}:", file=file)
    print(f"  {'metric':32s} {'ours':>10s} {'paper':>10s}", file=file)
    for k, v in run.metrics.items():
        p = f"{paper[k][0]:10.3g}" if k in paper else f"{'':10s}"
        print(f"  {k:32s} {v:10.3f} {p}", file=file)


def print_paper_table(runs, file=None) -> None:
    file = file or sys.stdout
    from .experiments import PAPER_VALUES

    header = f"{'experiment':14s} {'metric':28s} {'ours':>9s} {'paper':>9s}  source"
    print(header, file=file)
    print("-" * len(header), file=file)
    for run in runs:
        for key, (value, source) in PAPER_VALUES.get(run.paper_key, {}).items():
            ours = run.metrics.get(key, math.nan)
            print(f"{run.paper_key:14s} {key:28s} {ours:9.2f} {value:9.2f}  {source.split(':')[0]}", file=file)


def _finish(run, out: Path, params, args) -> int:
    from .output import write_run

    write_run(run, out, params, figure=not args.no_figure)
    print_metrics(run)
    print(f"wrote {out}/")
    return exit_status(run)


def exit_status(run) -> int:
    """0, or say on stderr why the run ended early (its data is written either way)."""
    if run.recording.error:
        where = " (traceback in error.txt beside the data)" if run.recording.traceback else ""
        print(f"smajoint: error: run stopped early: {run.recording.error}{where}", file=sys.stderr)
        return 1
    if run.recording.interrupted:
        print("smajoint: interrupted; the data up to the interruption was written", file=sys.stderr)
        return 130
    return 0


def cmd_experiment(args) -> int:
    params = load_params(args)
    freq = getattr(args, "freq", None)
    sink = make_sink(args, params, args.command if freq is None else f"sine-{freq:g}hz")
    run = run_simulated(args.command, params, duration=args.duration, freq=freq, sink=sink)
    return _finish(run, _out_dir(args, args.command if freq is None else f"sine-{freq:g}hz"), params, args)


def cmd_design_sweep(args) -> int:
    from .experiments import design_sweep

    params = load_params(args)
    run = design_sweep(params)
    return _finish(run, _out_dir(args, "design-sweep"), params, args)


PAPER_PLAN = [("step", None), ("sine", 0.05), ("sine", 0.1), ("open-loop", None)]  # longest first


def _paper_job(name, freq, params, folder, rrd, spawn, connect, video, figure, position=0):
    """One experiment of ``smajoint paper``: run, write its folder, return the result (a worker process)."""
    from argparse import Namespace

    from .output import write_run

    label = name if freq is None else f"sine {freq:g} Hz"
    sink = make_sink(Namespace(rrd=rrd, spawn=spawn, connect=connect, video=video), params, folder.name)
    run = run_simulated(name, params, freq=freq, label=label, sink=sink, position=position)
    write_run(run, folder, params, figure=figure)
    return run


def cmd_paper(args) -> int:
    from concurrent.futures import ProcessPoolExecutor

    from .experiments import design_sweep
    from .output import write_run

    params = load_params(args)
    out = _out_dir(args, "paper")
    jobs = args.jobs if args.jobs is not None else min(os.cpu_count() or 1, len(PAPER_PLAN))
    if jobs < 1:
        raise UserError(f"--jobs must be >= 1, got {jobs}")
    if args.spawn or args.connect:
        jobs = 1  # one live viewer stream at a time
    t0 = time.perf_counter()
    tasks = []
    for i, (name, freq) in enumerate(PAPER_PLAN):
        folder = out / (name if freq is None else f"sine-{freq:g}hz")
        # --rrd NAME writes NAME into each experiment's folder.
        rrd = folder / args.rrd.name if args.rrd else None
        tasks.append((name, freq, params, folder, rrd, args.spawn, args.connect, args.video, not args.no_figure,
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
    order = {key: k for k, key in enumerate(["open-loop", "step", "sine-0.05", "sine-0.1"])}
    runs = sorted(runs, key=lambda r: order.get(r.paper_key, 99)) + [sweep]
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

    from .sweep import DEFAULT_METRIC, common_stable_timestep, make_variants, parse_axis, plot_sweep, run_sweep

    if not args.vary:
        raise UserError("sweep needs at least one --vary section.key=values")
    if args.jobs is not None and args.jobs < 1:
        raise UserError(f"--jobs must be >= 1, got {args.jobs}")
    params = load_params(args)
    axes = [parse_axis(v) for v in args.vary]
    settings, variants = make_variants(params, axes)
    dt = common_stable_timestep(variants)
    if dt is not None:
        print(f"note: time step lowered to {dt:.4g} s, stable for every variant", file=sys.stderr)
        variants = [v.with_overrides({"sim": {"timestep_s": dt}}) for v in variants]
    metric = args.metric or DEFAULT_METRIC[args.experiment]
    out = _out_dir(args, f"sweep-{args.experiment}")
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with tqdm(total=len(variants), desc=f"sweep {args.experiment}", unit="variant", disable=None,
              file=sys.stderr) as bar:
        metrics = run_sweep(args.experiment, variants, duration=args.duration, freq=args.freq,
                            jobs=args.jobs, progress=bar.update)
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
        "wall_s": wall, "metric": metric}, indent=2) + "\n")
    plot_sweep(settings, metrics, axes, metric, out / "sweep.png", f"{args.experiment}: {metric}")
    width = max(len(k) for k in keys) + 2
    print("  ".join(f"{k:>{width}s}" for k in keys) + f"  {metric:>16s}")
    for s_, m in zip(settings, metrics):
        print("  ".join(f"{s_[k]!s:>{width}s}" for k in keys) + f"  {m.get(metric, math.nan):16.3f}")
    print(f"{len(variants)} variants in {wall:.1f} s; wrote {out}/")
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


COMMANDS = {"open-loop": cmd_experiment, "step": cmd_experiment, "sine": cmd_experiment,
            "design-sweep": cmd_design_sweep, "paper": cmd_paper, "params": cmd_params, "sweep": cmd_sweep}


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        handler = getattr(args, "handler", None) or COMMANDS[args.command]
        return handler(args)
    except (UserError, ParamError) as err:
        print(f"smajoint: error: {err}", file=sys.stderr)
        return 2
    except OSError as err:  # e.g. an output folder that cannot be written
        where = f" '{err.filename}'" if err.filename else ""
        print(f"smajoint: error: {err.strerror or err}{where}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("smajoint: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # stdout closed early (| head): not an error of ours
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1


if __name__ == "__main__":
    sys.exit(main())
