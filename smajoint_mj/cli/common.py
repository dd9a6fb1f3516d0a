"""The parts every ``smajoint`` command module shares (a leaf: it imports no command module).

``smajoint_mj.cli.main`` (the simulated commands) and ``smajoint_mj.cli.hardware`` (the board commands) both import
this module at the top; the hardware commands register themselves through :func:`command_group`.
A user's mistake anywhere is a :class:`UserError`, turned into one line on stderr and exit status 2
by :func:`run_main`, the only place that prints errors and picks the exit status.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Callable
from pathlib import Path

from controllers.registry import CONTROLLERS, ControllerParamError, load_controller_file
from smajoint_mj.cli.checks import CheckError, check_out_dir, check_out_file, check_viewer, path_arg
from smajoint_mj.core import signals
from smajoint_mj.core.params import PRESETS, JointParams, ParamError
from smajoint_mj.experiments.paper import (
    EXPERIMENTS,
    PAPER_VALUES,
    make_controller,
    n_ticks,
    run_experiment,
    run_notes,
)
from smajoint_mj.studies.executor import ClusterError

# --- reliability bounds: a run never outgrows memory or time unasked -------------
MAX_DURATION_S = 3600.0  # --duration: an hour of simulated or board time
MAX_TICKS = 360_000  # control ticks of one run (an hour at the 10 ms period); every tick is kept in memory
MAX_JOBS = 64  # worker processes


class UserError(Exception):
    """A mistake in what the user asked for; printed as one line, exit status ``code``."""

    def __init__(self, message: str, code: int = 2) -> None:
        super().__init__(message)
        self.code = code


class Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, not argparse's usage dump
        raise UserError(message)


def number(name: str, lo: float = 0.0, hi: float = math.inf, inclusive_lo: bool = False,
           integer: bool = False) -> Callable[[str], float]:
    """An argparse type: a finite number in (lo, hi] (or [lo, hi]), with a one-line error."""
    def parse(text: str):
        try:
            v = int(text) if integer else float(text)
        except ValueError:
            kind = "an integer" if integer else "a number"
            raise argparse.ArgumentTypeError(f"{name} must be {kind}, got '{text}'") from None
        ok = math.isfinite(v) and (v >= lo if inclusive_lo else v > lo) and v <= hi
        if not ok:
            if lo == 0 and hi == math.inf:
                want = "a non-negative" if inclusive_lo else "a positive"
                raise argparse.ArgumentTypeError(
                    f"{name} must be {want} {'integer' if integer else 'number'}, got '{text}'")
            raise argparse.ArgumentTypeError(
                f"{name} must be in {'[' if inclusive_lo else '('}{lo:g}, {hi:g}], got '{text}'")
        return v
    return parse


# --- parameters ------------------------------------------------------------------------
def parse_set(items: list[str]) -> dict[str, object]:
    import tomllib

    from smajoint_mj.core.files import unreadable

    out: dict[str, object] = {}
    for item in items:
        if "=" not in item:
            raise UserError(f"--set expects section.key=value, got '{item}'")
        key, text = item.split("=", 1)
        try:
            value = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            value = text  # a bare word: a string
        except (RecursionError, ValueError, MemoryError) as err:  # e.g. thousands of brackets
            raise UserError(f"--set {key.strip()}: cannot read the value ({unreadable(err)})") from None
        out[key.strip()] = value
    return out


def load_params(args) -> JointParams:
    params = PRESETS[args.preset] if getattr(args, "preset", None) else JointParams()
    if getattr(args, "params", None):
        params = JointParams.from_toml(args.params, base=params)
    if getattr(args, "set", None):
        params = params.with_overrides(parse_set(args.set), origin="--set")
    return params


def add_param_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--params", type=path_arg("--params"), help="TOML file overriding any parameters")
    p.add_argument("--preset", choices=sorted(PRESETS), help="named parameter set (default: table2)")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override one parameter, e.g. --set wire.length_mm=100 (repeatable)")


def add_common(p: argparse.ArgumentParser, duration: bool = True, viewer: bool = True) -> None:
    """--out, the parameter options, --duration, --no-figure and the rerun flags."""
    p.add_argument("--out", type=path_arg("--out"), help="output folder (default: a new folder under runs/)")
    add_param_options(p)
    if duration:
        p.add_argument("--duration", type=number("--duration", hi=MAX_DURATION_S), help="simulated seconds")
    p.add_argument("--no-figure", action="store_true", help="skip the PNG figure")
    if viewer:
        add_viewer(p)


def add_jobs(p: argparse.ArgumentParser, default: str = "all cores", what: str = "worker processes") -> None:
    """--jobs, bounded by MAX_JOBS for every command (a huge value once left hundreds of workers)."""
    p.add_argument("--jobs", type=number("--jobs", lo=1, hi=MAX_JOBS, inclusive_lo=True, integer=True),
                   help=f"{what} (default: {default})")


def add_ray(p: argparse.ArgumentParser, what: str = "chunks") -> None:
    """--ray [ADDRESS], the same for sweep, tune and identify (:mod:`smajoint_mj.studies.executor`): alone, a
    local Ray runtime; ``auto`` or HOST:PORT, a running cluster; absent, local processes. An
    unreachable address is a :class:`~smajoint_mj.studies.executor.ClusterError`: one line, exit 2 (run_main)."""
    p.add_argument("--ray", nargs="?", const="local", metavar="ADDRESS",
                   help=f"run the {what} as Ray tasks: alone, on a local Ray runtime; with ADDRESS (HOST:PORT or "
                        "auto), on a running cluster")


def add_docs(p: argparse.ArgumentParser, what: str) -> None:
    """--docs PAGE.md: also write the results page of the docs site (:mod:`smajoint_mj.io.results_page`)."""
    p.add_argument("--docs", type=path_arg("--docs"), metavar="PAGE.md",
                   help=f"also write {what} as a docs results page (e.g. docs/results/NAME.md), "
                        "stamped with the commit and the date")


def docs_page(args) -> Path | None:
    """``--docs``, checked writable before any work (None if not given)."""
    return check_out_file(args.docs, "--docs") if getattr(args, "docs", None) is not None else None


def command_line(name: str, args, *options: str) -> str:
    """The command that reproduces a results page: ``name``, the command's own ``options`` that
    were given, and the parameter options."""
    parts = [f"smajoint {name}", *options]
    if getattr(args, "preset", None):
        parts.append(f"--preset {args.preset}")
    if getattr(args, "params", None):
        parts.append(f"--params {args.params}")
    parts += [f"--set {s}" for s in getattr(args, "set", None) or ()]
    return " ".join(parts + [f"--docs {args.docs}"])


def add_viewer(p: argparse.ArgumentParser) -> None:
    """rerun flags; without them nothing of rerun is imported."""
    g = p.add_argument_group("visual logging (rerun)")
    g.add_argument("--rrd", type=path_arg("--rrd"), metavar="FILE", help="write a rerun recording (headless)")
    g.add_argument("--spawn", action="store_true", help="open a rerun viewer and stream the run live")
    g.add_argument("--connect", metavar="ADDR",
                   help="stream to a running rerun viewer (e.g. rerun+http://127.0.0.1:9876/proxy)")
    g.add_argument("--video", action="store_true", help="also log rendered camera frames (MuJoCo offscreen, headless)")


def add_run_options(p: argparse.ArgumentParser, experiment: str | None = None) -> None:
    """The options of experiment ``experiment`` (or of any experiment, when it is chosen later)."""
    exp = EXPERIMENTS[experiment] if experiment else None
    if exp is None or "freq_hz" in exp.options:
        default = f" (default {exp.defaults.freq_hz:g})" if exp else ""
        p.add_argument("--freq", type=number("--freq"), help=f"frequency in Hz{default}")
    if exp is None or "seed" in exp.options:
        p.add_argument("--seed", type=number("--seed", lo=0, hi=2**32 - 1, inclusive_lo=True, integer=True),
                       help="seed of the experiment's random signals")
    if exp is None or exp.closed_loop:
        p.add_argument("--controller", metavar="NAME",
                       help=f"controller (default: the experiment's; see `smajoint controllers`: "
                            f"{', '.join(n for n, c in CONTROLLERS.items() if c.closed_loop)}), "
                            "or a learned policy file POLICY.npz")
        p.add_argument("--controller-params", type=path_arg("--controller-params"), metavar="FILE.toml",
                       help="the controller's parameters (e.g. as `smajoint tune` writes them)")
        p.add_argument("--design-params", type=Path, metavar="FILE.toml",
                       help="the joint model a model-based controller is designed on (default: the run's "
                            "parameters; e.g. a fitted parameter file)")
        add_warmup(p)
    add_guard(p)


def add_warmup(p: argparse.ArgumentParser) -> None:
    """--warmup S: seconds the controller holds the reference's first value before the reference starts."""
    p.add_argument("--warmup", type=number("--warmup", hi=MAX_DURATION_S, inclusive_lo=True), metavar="S",
                   help="seconds the controller holds the reference's first value before the reference starts "
                        "(default 0; recorded with negative time, metrics over t >= 0)")


def add_guard(p: argparse.ArgumentParser) -> None:
    """--no-guard: run without the thermal guard (controllers/guard.py)."""
    p.add_argument("--no-guard", action="store_true",
                   help="run without the thermal guard that caps each wire's duty below control.wire_limit_c")


def guard_from_args(args, params: JointParams):
    """The thermal guard of a run: off with --no-guard, else on the design model (--design-params, or
    the run's parameters) with the run's limit and margin (``[control]``)."""
    if getattr(args, "no_guard", False):
        return False
    from smajoint_mj.experiments.paper import make_guard

    design = getattr(args, "design_params", None)
    if design is None:
        return make_guard(params)
    import dataclasses

    return make_guard(dataclasses.replace(JointParams.from_toml(design), control=params.control))


def run_options(args, experiment: str) -> dict:
    """``freq`` and ``seed`` of the command line, checked against what ``experiment`` takes."""
    exp = EXPERIMENTS[experiment]
    out = {}
    for flag, key in (("freq", "freq_hz"), ("seed", "seed")):
        value = getattr(args, flag, None)
        if value is not None and key not in exp.options:
            raise UserError(f"--{flag} does not apply to the {experiment} experiment")
        out[flag] = value
    return out


def warmup_arg(args, experiment: str) -> float | None:
    """``--warmup``, refused for an open-loop program."""
    value = getattr(args, "warmup", None)
    if value and not EXPERIMENTS[experiment].closed_loop:
        raise UserError(f"--warmup does not apply to the {experiment} experiment (an open-loop program)")
    return value


def check_run_length(experiment: str, params: JointParams, duration: float | None, freq: float | None = None,
                     seed: int | None = None, warmup_s: float | None = None) -> int:
    """The run's tick count, checked (before any work) against :data:`MAX_TICKS`; ``freq`` against
    the control rate (a sinusoid above half of it is not sampled)."""
    period = params.control.period_s
    if freq is not None and freq > 0.5 / period:
        raise UserError(f"--freq {freq:g} Hz is above half the control rate ({0.5 / period:g} Hz at "
                        f"'control.period_s' = {period:g} s)")
    ticks = n_ticks(experiment, params, duration, freq, seed, warmup_s)
    if ticks > MAX_TICKS:
        d = ticks * period
        raise UserError(f"the run would be {ticks:.3g} control ticks ({d:.3g} s at {period:g} s); at most "
                        f"{MAX_TICKS} (give a shorter --duration)")
    return ticks


def controller_from_args(args, experiment: str, params: JointParams):
    """The controller ``--controller`` / ``--controller-params`` ask for, or None (the experiment's own)."""
    name = getattr(args, "controller", None)
    path = getattr(args, "controller_params", None)
    design = getattr(args, "design_params", None)
    if name is None and path is None:
        if design is not None:
            raise UserError("--design-params needs --controller (the experiment's PI has no model)")
        return None
    if design is not None:
        params = JointParams.from_toml(design)
    if name is not None and name.endswith(".npz"):  # a learned policy (scripts/train_sb3.py writes one)
        return learned_controller(name, path, params)
    exp = EXPERIMENTS[experiment]
    try:
        named, gains = load_controller_file(path) if path is not None else (None, {})
        if name is not None and named is not None and named != name:
            raise ControllerParamError(f"{path}: the file is for controller '{named}', not '{name}'")
        name = name or named
        if name is not None and not CONTROLLERS.get(name, CONTROLLERS[exp.controller]).closed_loop:
            raise ControllerParamError(f"'{name}' is an open-loop controller")
        return make_controller(experiment, name, gains, params=params)
    except ControllerParamError as err:
        raise UserError(str(err)) from None


def learned_controller(policy: str, controller_params, params: JointParams):
    """``--controller POLICY.npz``: the policy as a controller on any plant (its observer runs on
    ``params``, the design model); a file that is missing or not a policy is one line."""
    from smajoint_mj.envs.learned import LearnedController

    if controller_params is not None:
        raise UserError("--controller-params does not apply to a policy file (its weights are the file)")
    if not Path(policy).is_file():
        raise UserError(f"--controller: no policy file '{policy}'")
    try:
        return LearnedController(policy, params)
    except (OSError, ValueError, KeyError) as err:
        raise UserError(f"--controller: '{policy}' is not a policy file ({type(err).__name__}: {err})") from None


# --- running ---------------------------------------------------------------------------
def make_sink(args, params, name: str, rrd: Path | None = None, hardware: bool = False, mechanism=None,
              joints: list[str] | None = None):
    """A rerun sink if any rerun flag was given, else None (and rerun is never imported); a run on
    ``mechanism`` (its ``joints``) is logged with its own scene and names (io/rerun/mechanism.py)."""
    rrd = rrd if rrd is not None else getattr(args, "rrd", None)
    check_viewer(args, rrd)
    if not (rrd or getattr(args, "spawn", False) or getattr(args, "connect", None)):
        return None
    if mechanism is not None:
        from smajoint_mj.io.rerun.mechanism import MechanismSink

        return MechanismSink(mechanism, joints, name=name, rrd=rrd, spawn=args.spawn, connect=args.connect,
                             video=args.video, hardware=hardware)
    from smajoint_mj.io.rerun.log import RerunSink

    return RerunSink(params, name=name, rrd=rrd, spawn=args.spawn, connect=args.connect,
                     video=args.video, hardware=hardware)


def progress_bar(total: int, label: str, position: int = 0, unit: str = "tick"):
    from tqdm import tqdm

    return tqdm(total=total, desc=label, unit=unit, leave=False, disable=None, mininterval=0.5,
                file=sys.stderr, position=position)


def run_with_progress(name: str, plant, params: JointParams, duration=None, freq=None, label=None,
                      sink=None, position: int = 0, runner=None, stream=None, seed=None, controller=None,
                      warmup_s=None, guard=True, page=None, commands=None):
    """One experiment on ``plant`` with a progress bar and, if given, a rerun sink.

    ``runner`` (default ``run_experiment``) is called as runner(name, plant, params, duration=...,
    freq=..., seed=..., controller=..., on_tick=...); ``smajoint hil`` passes its own. ``stream`` (a
    :class:`~smajoint_mj.io.output.RowStreamer`) gets every row as it comes; so does ``page`` (the
    operator page, :mod:`smajoint_mj.io.serve`), whose ``commands`` the loop reads once per tick.
    """
    runner = runner or run_experiment
    bar = progress_bar(n_ticks(name, params, duration, freq, seed, warmup_s), label or name, position)

    def on_tick(k: int, row: dict) -> None:
        signals.check_stop()  # in a worker process: the pool was asked to stop
        bar.update(1)
        if sink is not None:
            sink.on_tick(k, row)
        if stream is not None:
            stream.on_tick(k, row)
        if page is not None:
            page.on_tick(k, row)

    extra = {"commands": commands} if commands is not None else {}
    try:
        run = runner(name, plant, params, duration=duration, freq=freq, seed=seed, controller=controller,
                     on_tick=on_tick, warmup_s=warmup_s, guard=guard, **extra)
    finally:
        bar.close()
    if sink is not None:
        sink.finish(run)
    if page is not None:
        page.finish(run)
    return run


def out_dir(args, name: str) -> Path:
    """The run's folder (``--out``, or a new one under runs/), checked writable (made when the results
    are written): call it before the run, so that a run never fails only when saving."""
    from smajoint_mj.io.output import new_run_dir

    folder = args.out if getattr(args, "out", None) is not None else new_run_dir(name)
    return check_out_dir(folder, "--out")


# --- reporting -------------------------------------------------------------------------
def print_metrics(run, file=None) -> None:
    file = file or sys.stdout
    paper = PAPER_VALUES.get(run.paper_key, {})
    print(f"{run.paper_key}:", file=file)
    print(f"  {'metric':32s} {'ours':>10s}" + (f" {'paper':>10s}" if paper else ""), file=file)
    for k, v in run.metrics.items():
        p = f"{paper[k][0]:10.3g}" if k in paper else (f"{'':10s}" if paper else "")
        # inf: never (a step that never settled); NaN: undefined (e.g. no step was complete)
        ours = f"{v:10.3f}" if math.isfinite(v) else f"{'never' if v == math.inf else 'undefined':>10s}"
        print(f"  {k:32s} {ours} {p}", file=file)
    for line in run_notes(run.meta):
        print(f"  {line}", file=file)


def paper_table_rows(runs) -> list[tuple[str, str, float, float, str]]:
    """(run, metric, ours, paper, source) for every number the paper reports, in the runs' order."""
    return [(run.paper_key, key, run.metrics.get(key, math.nan), value, source.split(":")[0])
            for run in runs for key, (value, source) in PAPER_VALUES.get(run.paper_key, {}).items()]


def print_paper_table(runs, file=None) -> None:
    file = file or sys.stdout
    header = f"{'experiment':14s} {'metric':28s} {'ours':>9s} {'paper':>9s}  source"
    print(header, file=file)
    print("-" * len(header), file=file)
    for run_key, key, ours, value, source in paper_table_rows(runs):
        print(f"{run_key:14s} {key:28s} {ours:9.2f} {value:9.2f}  {source}", file=file)


def write_paper_page(path: Path, runs, command: str, preset: str | None = None) -> None:
    """docs/results/paper.md: the paper table, as ``smajoint paper`` prints it."""
    from smajoint_mj.io.results_page import table, write_page

    rows = [(r, f"`{k}`", f"{ours:.2f}", f"{value:.2f}", source) for r, k, ours, value, source in paper_table_rows(runs)]
    title = "The paper's numbers: ours against the paper" + (f" (preset {preset})" if preset else "")
    write_page(path, title, command,
               "Every number Zhu et al. (2024) report, beside the twin's value for the same run (Table 2 "
               "taken literally unless the command names a preset or parameters). What each metric measures: "
               "[the experiments](../experiments.md); why the open-loop peak is twice Fig. 8's: "
               "[parameters](../parameters.md#fidelity).",
               table(("experiment", "metric", "ours", "paper", "source"), rows))


def exit_status(run) -> int:
    """0, or say on stderr why the run ended early (its data is written either way)."""
    if run.recording.error:
        where = " (traceback in error.txt beside the data)" if run.recording.traceback else ""
        if not run.recording.error_reported:  # one line per event: a stalled emulator said so already
            say(f"smajoint: error: run stopped early: {run.recording.error}{where}")
        return 1
    if run.recording.interrupted:
        by = f" ({run.recording.stopped_by})" if run.recording.stopped_by else ""
        say(f"smajoint: interrupted{by}; the data up to the interruption was written")
        return 130
    late = signals.take_pending()
    if late:
        say(f"smajoint: interrupted ({late}) after the run, while its results were written; they are complete")
        return 130
    return 0


def say(line: str) -> None:
    """One line on stderr; a terminal closed under the run (SIGHUP, then EIO) does not change its status."""
    try:
        print(line, file=sys.stderr, flush=True)
    except (OSError, ValueError):
        pass


def finish(run, out: Path, params, args, figures=None) -> int:
    """Write the run's folder, print its metrics, return the exit status. ``figures``: the
    command's :class:`~smajoint_mj.io.figure_process.FigureProcess`, if it started one."""
    from smajoint_mj.io.output import write_run

    write_run(run, out, params, figure=not args.no_figure, figures=figures)
    signals.moment("written")
    try:
        print_metrics(run)
        print(f"wrote {out}/", flush=True)
    except OSError:
        # the terminal went away (SIGHUP, and printing fails with EIO): the files are written; the
        # status is the run's (130 if it was interrupted or a signal is pending), not an output error
        if not (run.recording.interrupted or signals.pending()):
            raise
    return exit_status(run)


# --- command groups and the one error path ------------------------------------------------
_GROUPS: list[tuple[int, Callable[[argparse._SubParsersAction], None]]] = []


def command_group(order: int):
    """Add a module's commands to ``smajoint`` (a decorator): ``register(subparsers)`` adds its
    subparsers, each with ``set_defaults(handler=...)``; groups appear in ``--help`` by ``order``."""
    def add(register: Callable[[argparse._SubParsersAction], None]):
        _GROUPS.append((order, register))
        return register
    return add


def build_parser(description: str) -> Parser:
    parser = Parser(prog="smajoint", description=description)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    for _, register in sorted(_GROUPS, key=lambda g: g[0]):
        register(sub)
    return parser


def run_main(argv: list[str] | None, description: str) -> int:
    """Parse, run the chosen command's handler, and turn every expected failure into one line.

    SIGINT, SIGTERM and SIGHUP all take the Ctrl-C path (:mod:`smajoint_mj.core.signals`)."""
    signals.install()
    try:
        return _run(argv, description)
    finally:
        signals.uninstall()


def _interrupted(name: str | None) -> int:
    """The line of a signal that reached the top: what was written by then."""
    by = f" ({name})" if name else ""
    if signals.wrote_anything():
        say(f"smajoint: interrupted{by}; every file written so far is whole")
    else:
        say(f"smajoint: interrupted{by}; nothing was written")
    return 130


def _run(argv: list[str] | None, description: str) -> int:
    try:
        signals.moment("command")  # the policy is on; the command line is next
        args = build_parser(description).parse_args(argv)
        code = args.handler(args)
        late = signals.take_pending()
        if late and code == 0:
            say(f"smajoint: interrupted ({late}); the results were written whole")
            return 130
        return code
    except (UserError, ParamError, ControllerParamError, CheckError, ClusterError) as err:
        say(f"smajoint: error: {err}")
        return getattr(err, "code", 2)
    except KeyboardInterrupt as err:
        return _interrupted(str(err) if str(err).startswith("SIG") else None)
    except BrokenPipeError:  # stdout closed early (| head): not an error of ours, nothing to say
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # Python's own flush at exit stays quiet
        late = signals.take_pending()
        return _interrupted(late) if late else 1
    except OSError as err:  # e.g. an output folder that cannot be written
        late = signals.take_pending()
        if late:  # an output error after a signal (a closed terminal): the signal's status
            return _interrupted(late)
        where = f" '{err.filename}'" if err.filename else ""
        say(f"smajoint: error: {err.strerror or err}{where}")
        return 2
    except Exception as err:  # a signal that surfaced as another error (inside an import): still a signal
        by = signals.caused_by_signal(err)
        if by is None:
            raise
        return _interrupted(by)
