"""The hardware subcommands of ``smajoint`` (registered by smajoint_mj.cli.main through ``register``).

    smajoint hil (--emulate | --port DEV) {open-loop,step,sine} [--freq HZ] [--onboard] ...
    smajoint firmware build | flash --port DEV
    smajoint calibrate --port DEV [--out calibration.json]
    smajoint jog (--port DEV | --emulate) --side left --duty 0.3 --seconds 0.5

A user's mistake gives one line on stderr and exit status 2, never a traceback.
Every way out of a run (end, error, Ctrl-C, SIGTERM, lost port) leaves both duties at zero.
"""
from __future__ import annotations

import argparse
import functools
import math
import shutil
import subprocess
from pathlib import Path

from smajoint_mj.cli import mechanisms, serve, shadow
from smajoint_mj.cli.checks import check_out_dir, check_out_file, check_viewer, path_arg
from smajoint_mj.cli.common import (
    UserError,
    add_common,
    add_run_options,
    check_run_length,
    command_group,
    controller_from_args,
    exit_status,
    guard_from_args,
    load_params,
    make_sink,
    number,
    print_metrics,
    run_options,
    run_with_progress,
    say,
    warmup_arg,
)
from smajoint_mj.core import signals
from smajoint_mj.experiments.paper import EXPERIMENTS

JOG_MAX_SECONDS = 2.0
JOG_MAX_DUTY = 1.0
# `hil`'s status when the run is complete but the link was lost and re-established meanwhile: the
# board restarted (its DTR reset), so the data has a gap (docs/errors-signals.md)
RECONNECTED = 3


def _fail(message: str, code: int = 2):
    raise UserError(message, code)


# SIGTERM and SIGHUP end a run like Ctrl-C, through the finally blocks that zero the duties: the
# one signal policy of every command, installed by cli_common.run_main (smajoint_mj/core/signals.py).


def _add_link(p: argparse.ArgumentParser, emulate: bool = True) -> None:
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--port", help="serial device or pyserial URL of the UNO, e.g. /dev/ttyACM0")
    if emulate:
        g.add_argument("--emulate", action="store_true",
                       help="run the compiled firmware in simavr, in lockstep with the simulated joint")
    p.add_argument("--baud", type=number("--baud", lo=300, hi=2_000_000, inclusive_lo=True, integer=True),
                   default=115200, help="baud rate (firmware: 115200)")
    p.add_argument("--calibration", type=path_arg("--calibration"),
                   help="encoder calibration JSON (default: the encoder model's)")


@command_group(order=10)
def register(subparsers) -> None:
    p = subparsers.add_parser("hil", help="an experiment on the board (or the emulated board)")
    p.add_argument("experiment", choices=list(EXPERIMENTS))
    _add_link(p)
    add_common(p)
    add_run_options(p)
    p.add_argument("--onboard", action="store_true",
                   help="the firmware runs the controller (the experiment's PI, or --controller pi, signed-pi "
                        "or safe-bias-pi) and the thermal guard; the PC sends set-points and logs")
    p.add_argument("--watchdog-ms", type=int, default=250, help="firmware command watchdog (20..1000 ms)")
    p.add_argument("--max-full-power-s", type=number("--max-full-power-s", hi=3.0),
                   help="continuous full power per side before the firmware trips it (default 1 s; "
                        "more where the experiment needs it, e.g. open-loop: 2.2 s)")
    shadow.add_shadow_options(p)
    shadow.add_fault_options(p)
    serve.add_serve_option(p)
    mechanisms.add_mechanism_options(p)
    p.set_defaults(handler=cmd_hil)

    p = subparsers.add_parser("firmware", help="build or flash the UNO firmware")
    fsub = p.add_subparsers(dest="firmware_command", required=True, parser_class=type(p))
    b = fsub.add_parser("build", help="compile with avr-gcc and the Arduino core; print the size")
    b.add_argument("--clean", action="store_true", help="rebuild from scratch")
    b.set_defaults(handler=cmd_firmware_build)
    f = fsub.add_parser("flash", help="upload with avrdude (the UNO's bootloader)")
    f.add_argument("--port", required=True, help="serial device of the UNO, e.g. /dev/ttyACM0")
    f.set_defaults(handler=cmd_firmware_flash)

    p = subparsers.add_parser("calibrate", help="measure the encoder calibration at two known angles")
    _add_link(p, emulate=False)
    p.add_argument("--out", type=path_arg("--out"), default=Path("calibration.json"), help="where to write it")
    angle = number("angle", lo=-360, hi=360, inclusive_lo=True)
    p.add_argument("--angle-a-deg", type=angle, default=0.0, help="first reference angle (default 0)")
    p.add_argument("--angle-b-deg", type=angle, default=30.0, help="second reference angle (default 30)")
    p.add_argument("--samples", type=number("--samples", lo=1, hi=10_000, inclusive_lo=True, integer=True),
                   default=50, help="samples averaged per position")
    p.set_defaults(handler=cmd_calibrate)

    p = subparsers.add_parser("jog", help="one short, limited pulse on one side")
    _add_link(p)
    p.add_argument("--side", choices=("left", "right"), required=True)
    p.add_argument("--duty", type=number("--duty", hi=JOG_MAX_DUTY), required=True, help="0 < duty <= 1")
    p.add_argument("--seconds", type=number("--seconds", hi=JOG_MAX_SECONDS), required=True,
                   help=f"pulse length, at most {JOG_MAX_SECONDS:g} s")
    p.add_argument("--fan", action=argparse.BooleanOptionalAction, default=True)
    shadow.add_fault_options(p)
    p.set_defaults(handler=cmd_jog)


# ---- helpers ----------------------------------------------------------------------------------
def _calibration(args):
    from hardware.calibration import Calibration, CalibrationError

    if getattr(args, "calibration", None) is None:
        return None
    try:
        return Calibration.load(args.calibration)
    except CalibrationError as err:
        _fail(str(err))


def _open(args, params, **kwargs):
    """The plant context, with every expected failure turned into one line."""
    import serial

    from hardware.connect import open_serial_plant
    from hardware.emulator import EmulatorError
    from hardware.serial_plant import ProtocolError

    if "calibration" not in kwargs:
        kwargs["calibration"] = _calibration(args)
    faults = shadow.faults_from_args(args)
    if faults and not getattr(args, "emulate", False):
        _fail("--fault / --faults act on the emulated board's joint: give --emulate (a real board's faults are real)")
    kwargs["faults"] = faults
    ctx = open_serial_plant(emulate=getattr(args, "emulate", False), port=args.port, params=params,
                            baud=args.baud, **kwargs)
    try:
        return ctx, ctx.__enter__()
    except (serial.SerialException, ProtocolError, EmulatorError, ValueError) as err:
        _fail(str(err).splitlines()[0] if str(err) else type(err).__name__)


def _link_line(plant) -> str:
    s = plant.stats
    return (f"link: {s.samples} samples, {s.samples_lost} lost, {s.samples_repeated} repeated, "
            f"{plant.parser.stats.rejected} corrupt, {s.late} late, {s.stale_frames} stale, "
            f"{s.device_errors} rejected by the board, {s.reconnects} reconnects, "
            f"{s.watchdog_trips} watchdog trips, {s.full_power_trips} full-power trips")


# ---- commands ---------------------------------------------------------------------------------
def cmd_hil(args) -> int:
    from hardware import protocol as P
    from hardware.connect import write_samples
    from smajoint_mj.experiments.board import onboard_program, run_hil, safety_for
    from smajoint_mj.experiments.spec import RunOptions
    from smajoint_mj.io.output import RowStreamer, new_run_dir, write_run

    exp = EXPERIMENTS[args.experiment]
    opts = run_options(args, args.experiment)
    if not 20 <= args.watchdog_ms <= 1000:
        _fail(f"--watchdog-ms must be in 20..1000, got {args.watchdog_ms}")
    if not getattr(args, "mechanism", None) and (getattr(args, "channel", None) or getattr(args, "joint", None)):
        _fail("--channel and --joint: only with --mechanism")
    # a mechanism the board drives instead of the paper's joint (docs/mechanisms.md): checked here
    mech = mechanisms.hil_run(args) if getattr(args, "mechanism", None) else None
    params = mech.params if mech else load_params(args)
    resolved = exp.resolve(RunOptions(freq_hz=opts["freq"], seed=opts["seed"]))
    freq, seed = resolved.freq_hz, resolved.seed
    controller = None if mech else controller_from_args(args, args.experiment, params)
    warmup = warmup_arg(args, args.experiment)
    guard = mech.guard if mech else guard_from_args(args, params)
    safety = P.SafetyConfig(watchdog_ms=args.watchdog_ms)
    safety = safety_for(args.experiment, safety)
    if mech:
        safety = mech.safety(safety)
    if args.max_full_power_s is not None:
        import dataclasses
        safety = dataclasses.replace(safety, max_full_ms=round(args.max_full_power_s * 1000))
    onboard = None
    if args.onboard:  # the board runs the controller and the guard: the host has nothing to cap
        try:
            onboard = onboard_program(args.experiment, controller, guard, getattr(args, "controller", None))
        except ValueError as err:
            _fail(str(err))
        guard = False
    name = exp.label(resolved) if mech is None else f"{mech.label}-{exp.label(resolved)}"
    check_run_length(args.experiment, params, args.duration, freq, seed, warmup)
    calibration = _calibration(args)
    faults = shadow.faults_from_args(args)
    twin = shadow.shadow_twin(args)
    check_viewer(args)
    # every check before the board is touched: nothing fails only when saving
    out = check_out_dir(args.out if args.out is not None else new_run_dir(f"hil-{name}"))
    sink = make_sink(args, params, f"hil-{name}", hardware=True, mechanism=mech and mech.mechanism)
    # samples_csv: the plant streams every sample there as it comes (memory stays flat; hw branch)
    page, commands = serve.operator_page(args, args.experiment, f"hil {name}")
    try:
        ctx, board = _open(args, params, calibration=calibration, safety=safety, onboard=onboard,
                           samples_csv=out / "samples.csv", sim_joint=mech.board_joint() if mech else None)
    except BaseException:
        if page is not None:
            page.close()
        raise
    plant = shadow.shadowed(board, twin, args, page)  # the board itself without --shadow
    # every row on disk as it comes: a run on the bench that dies still leaves its data
    stream = RowStreamer(out / f"{args.experiment}.partial.csv")
    try:
        where = "emulated UNO (simavr, lockstep)" if args.emulate else args.port
        control = f"on the board ({onboard.law}{', guard' if onboard.guard else ''})" if onboard else "on the PC"
        print(f"hil {name} on {where}, control {control}", flush=True)
        run = run_with_progress(args.experiment, plant, params, duration=args.duration, freq=freq, seed=seed,
                                label=f"hil {name}", sink=sink, stream=stream, controller=controller,
                                runner=mech.runner if mech else functools.partial(run_hil, onboard=args.onboard),
                                warmup_s=warmup,
                                guard=guard, page=page, commands=commands)
    finally:
        ctx.__exit__(None, None, None)
        stream.close(keep=True)
    shadow.record(run, plant, faults, args)
    serve.record(run, commands)
    try:
        write_samples(board, out / "samples.csv")  # before write_run: its summary, written last, says how it ended
        write_run(run, out, params, figure=not args.no_figure)
    finally:
        if page is not None:
            page.close()
    stream.path.unlink(missing_ok=True)  # the complete CSV is written
    try:
        print_metrics(run)
        print(_link_line(board))
        print(f"wrote {out}/", flush=True)
    except OSError:  # a terminal closed under the run (SIGHUP, then EIO): the run's status, not an output error
        if not (run.recording.interrupted or signals.pending()):
            raise
    code = exit_status(run)
    reasons = board.link.reconnect_reasons
    if code == 0 and reasons:
        say(f"smajoint: the run is complete but the link was re-established {len(reasons)} time(s) "
            f"(first at {reasons[0]}); the board restarted each time (summary.json: hil.reconnects)")
        return RECONNECTED
    return code


def cmd_firmware_build(args) -> int:
    from hardware.emulator import FIRMWARE_DIR, EmulatorError, make

    if shutil.which("avr-gcc") is None:
        _fail("avr-gcc not found: apt-get install gcc-avr avr-libc binutils-avr arduino-core-avr")
    try:
        if args.clean:
            make(FIRMWARE_DIR, "clean")
        make(FIRMWARE_DIR)
        size = make(FIRMWARE_DIR, "size")
    except EmulatorError as err:
        _fail(str(err))
    print(size.strip())
    print(f"built {FIRMWARE_DIR / 'build' / 'smajoint_fw.hex'}")
    return 0


def cmd_firmware_flash(args) -> int:
    from hardware.emulator import FIRMWARE_DIR, EmulatorError, make

    if not Path(args.port).exists():  # the user's mistake first: it does not depend on this machine
        _fail(f"{args.port}: no such device (is the UNO plugged in? try ls /dev/ttyACM*)")
    if shutil.which("avrdude") is None:
        _fail("avrdude not found: apt-get install avrdude")
    try:
        make(FIRMWARE_DIR)
    except EmulatorError as err:
        _fail(str(err))
    hexfile = FIRMWARE_DIR / "build" / "smajoint_fw.hex"
    cmd = ["avrdude", "-p", "atmega328p", "-c", "arduino", "-P", args.port, "-b", "115200", "-D",
           "-U", f"flash:w:{hexfile}:i"]
    print(" ".join(cmd), flush=True)
    proc = subprocess.run(cmd)
    if proc.returncode != 0:
        _fail(f"avrdude failed (exit {proc.returncode}); check the port and that nothing else holds it", 1)
    return 0


def _mean_counts(plant, n: int) -> float:
    from hardware.connect import mean_counts

    return mean_counts(plant, n)


def cmd_calibrate(args) -> int:
    from hardware.calibration import Calibration, CalibrationError
    from smajoint_mj.core.params import JointParams

    if args.angle_a_deg == args.angle_b_deg:
        _fail("--angle-a-deg and --angle-b-deg must differ")
    check_out_file(args.out, "--out")
    ctx, plant = _open(args, JointParams())
    try:
        readings = []
        for angle in (args.angle_a_deg, args.angle_b_deg):
            input(f"Set the joint to {angle:g} deg and press Enter (Ctrl-C to abort) ")
            readings.append(_mean_counts(plant, args.samples))
            print(f"  {readings[-1]:.2f} counts", flush=True)
    except (KeyboardInterrupt, EOFError):
        _fail("calibration aborted; nothing written", 130)
    finally:
        ctx.__exit__(None, None, None)
    try:
        cal = Calibration.from_two_points(readings[0], args.angle_a_deg, readings[1], args.angle_b_deg)
    except CalibrationError as err:
        _fail(str(err))
    cal.save(args.out)
    print(f"offset {cal.offset_counts:.2f} counts, {cal.counts_per_deg:.4f} counts/deg, "
          f"direction {cal.direction:+d}; wrote {args.out}")
    return 0


def cmd_jog(args) -> int:
    from hardware import protocol as P
    from smajoint_mj.core.params import JointParams

    params = JointParams()
    # The pulse is short by construction; the firmware budget is set just above it as a backstop.
    budget_ms = min(1000, round(args.seconds * 1000) + 100)
    safety = P.SafetyConfig(max_full_ms=budget_ms)
    ctx, plant = _open(args, params, safety=safety)
    period = params.control.period_s
    left = args.duty if args.side == "left" else 0.0
    right = args.duty if args.side == "right" else 0.0
    theta = []
    interrupted = False
    try:
        theta.append(math.degrees(plant.read().theta_rad))
        n = round(args.seconds / period)
        for k in range(n):
            plant.write(left, right, args.fan)
            plant.wait_until((k + 1) * period)
            theta.append(math.degrees(plant.read().theta_rad))
        plant.write(0.0, 0.0, args.fan)
        for k in range(n, n + 50):  # watch it for 0.5 s after the pulse
            plant.wait_until((k + 1) * period)
            theta.append(math.degrees(plant.read().theta_rad))
            plant.write(0.0, 0.0, args.fan)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        ctx.__exit__(None, None, None)
    print(f"jog {args.side} at duty {args.duty:g} for {args.seconds:g} s: theta {theta[0]:.1f} deg -> "
          f"max {max(theta):.1f} / min {min(theta):.1f} deg, {theta[-1]:.1f} deg 0.5 s after")
    print(_link_line(plant))
    return 130 if interrupted else 0
