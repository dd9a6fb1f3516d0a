"""Hardware-in-the-loop runs: the paper's experiments on the serial plant.

``open_serial_plant`` gives the same :class:`~hardware.serial_plant.SerialPlant` for a
real board (a port, wall clock) and for the emulated one (the harness's pty,
lockstep :class:`~hardware.cosim.CoSimClock`); ``run_hil`` runs an experiment of
``smajoint_mj.experiments`` on it, PC-side or with the PI on the board.
"""
from __future__ import annotations

import contextlib
import csv
import dataclasses
import math
import os
import time
from pathlib import Path

from smajoint_mj.params import JointParams

from . import protocol as P
from .board import UNO, Board
from .calibration import Calibration
from .serial_plant import SampleRecord, SerialPlant


def safety_for(experiment: str, base: P.SafetyConfig | None = None) -> P.SafetyConfig:
    """The firmware's safety settings for ``experiment``: its registry entry's full-power budget
    (e.g. open-loop holds full power for 2 s, above the firmware's 1 s default; the firmware caps
    it at 3 s), never less than ``base``."""
    from smajoint_mj.experiments import EXPERIMENTS

    base = base or P.SafetyConfig()
    need = EXPERIMENTS[experiment].full_power_s
    if need is not None and base.max_full_ms < round(need * 1000):
        return dataclasses.replace(base, max_full_ms=round(need * 1000))
    return base


class OnboardPI:
    """Stands in for the controller when the board runs the PI: forwards the reference,
    reports the duties the board applied (so the run loop logs them), computes nothing."""

    def __init__(self, plant: SerialPlant) -> None:
        self.plant = plant

    def update(self, theta_ref_deg: float, theta_deg: float, dt: float) -> tuple[float, float]:
        self.plant.set_reference(theta_ref_deg)
        s = self.plant.last_sample
        return (s.duty_left / 255.0, s.duty_right / 255.0) if s else (0.0, 0.0)

    def terms(self) -> dict[str, float]:
        return {}

    def reset(self) -> None:
        pass


def pi_gains(experiment: str) -> tuple[float, float, float]:
    """(kp, ki, kc) of the experiment's PC-side controller, for the on-board PI."""
    from smajoint_mj.experiments import EXPERIMENTS, make_controller

    exp = EXPERIMENTS[experiment]
    if exp.controller != "pi":
        raise ValueError(f"--onboard needs an experiment whose controller is the PI, not '{experiment}'")
    c = make_controller(experiment)
    return c.left.kp, c.left.ki, c.left.kc


def check_params_for_board(params: JointParams, board: Board = UNO) -> None:
    """Refuse, in one line (ValueError), a setting the board cannot honour.

    The simulation can model any ADC or PWM resolution; the firmware reads a 10-bit ADC on
    a 5 V reference and writes 8-bit PWM. A run with other values would read nonsense
    (a 12-bit model on a 10-bit board reads -90 deg at rest) instead of failing.
    """
    s, d = params.sensor, params.drive
    wrong = [(name, have, want) for name, have, want in (
        ("sensor.adc_bits", s.adc_bits, board.adc_bits),
        ("sensor.adc_vref_v", s.adc_vref_v, board.adc_vref_v),
        ("drive.pwm_levels", d.pwm_levels, board.pwm_levels),
        ("sensor.quantize", s.quantize, True),
    ) if have != want]
    if wrong:
        name, have, want = wrong[0]
        raise ValueError(f"{name} = {have} cannot be run on the {board.name} (it has {want}); "
                         f"hil runs need {name} = {want}")


@contextlib.contextmanager
def open_serial_plant(*, emulate: bool = False, port: str | None = None, params: JointParams | None = None,
                      calibration: Calibration | None = None, safety: P.SafetyConfig | None = None,
                      onboard_pi: tuple[float, float, float] | None = None, baud: int = 115200,
                      session_seed: int | None = None, samples_csv: Path | None = None, **kwargs):
    """A connected SerialPlant (closed, and the emulator stopped, on the way out).

    Settings the board cannot honour are refused first (ValueError, before any I/O).
    With ``samples_csv``, every sample goes to that file as it arrives (memory stays flat).
    """
    params = params or JointParams()
    check_params_for_board(params, kwargs.get("board", UNO))
    with contextlib.ExitStack() as stack:
        if emulate:
            from .cosim import CoSimClock
            from .emulator import Emulator

            emu = stack.enter_context(Emulator())
            clock = CoSimClock(emu, params)
            port = emu.pty
            # The emulated board reads through the encoder model: its calibration is exact.
            calibration = calibration or Calibration.from_sensor(params.sensor)
            session_seed = 0 if session_seed is None else session_seed  # reproducible runs
        else:
            if not port:
                raise ValueError("give --port (e.g. /dev/ttyACM0) or --emulate")
            from .clocks import WallClock

            clock = WallClock()
        plant = SerialPlant(port, calibration=calibration, clock=clock, baud=baud, safety=safety,
                            onboard_pi=onboard_pi, period_s=params.control.period_s,
                            session_seed=session_seed, **kwargs)
        stack.callback(plant.close)  # runs before the emulator stops: BYE gets through
        plant.open()
        if samples_csv is not None:
            plant.set_sample_sink(SampleCSV(samples_csv))
        yield plant


def run_hil(experiment: str, plant: SerialPlant, params: JointParams, duration: float | None = None,
            freq: float | None = None, onboard: bool = False, controller=None, **kwargs):
    """Run one experiment on ``plant``; the result's meta carries the link's counters.

    ``kwargs`` go to ``smajoint_mj.experiments.run_experiment`` (e.g. its progress callback).
    """
    from smajoint_mj.experiments import run_experiment

    controller = OnboardPI(plant) if onboard else controller
    run = run_experiment(experiment, plant, params, duration=duration, freq=freq, controller=controller,
                         **kwargs)
    run.meta["hil"] = hil_summary(plant, onboard)
    return run


def hil_summary(plant: SerialPlant, onboard: bool) -> dict:
    stats = {k: int(v) for k, v in vars(plant.stats).items()}
    stats["frames_corrupt"] = plant.parser.stats.rejected
    stats["garbage_bytes"] = plant.parser.stats.garbage_bytes
    return {
        "port": plant.port,
        "control": "onboard" if onboard else "pc",
        "firmware": dataclasses.asdict(plant.hello) if plant.hello else None,
        "board": dataclasses.asdict(plant.board),
        "safety": dataclasses.asdict(plant.applied_safety) if plant.applied_safety else None,
        "calibration": dataclasses.asdict(plant.calibration),
        "link": stats,
    }


SAMPLE_COLUMNS = ("host_time_s", "time_s", "session", "seq", "time_ms", "counts", "theta_deg",
                  "duty_left", "duty_right", "flags", "ack_seq", "ref_deg")


def _sample_row(r: SampleRecord) -> list:
    return [f"{r.host_time_s:.4f}", f"{r.time_s:.4f}", r.session, r.seq, r.time_ms, r.counts,
            f"{math.degrees(r.theta_rad):.4f}", r.duty_left, r.duty_right, r.flags, r.ack_seq,
            f"{r.ref_cdeg / 100:.2f}"]


class SampleCSV:
    """samples.csv written as the samples arrive (a plant's sample sink); flushed every 0.5 s of wall time."""

    FLUSH_S = 0.5

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        # streamed under a partial name, renamed by close(): a file called samples.csv is always whole,
        # and a run killed outright (SIGKILL, power) still leaves samples.partial.csv
        self.partial = self.path.with_name(f"{self.path.stem}.partial{self.path.suffix}")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = self.partial.open("w", newline="")
        self._w = csv.writer(self._fh)
        self._w.writerow(SAMPLE_COLUMNS)
        self._flushed = time.monotonic()
        self.rows = 0

    def __call__(self, r: SampleRecord) -> None:
        if self._fh.closed:
            return
        self._w.writerow(_sample_row(r))
        self.rows += 1
        if time.monotonic() - self._flushed > self.FLUSH_S:
            self._fh.flush()
            self._flushed = time.monotonic()

    def close(self) -> None:
        """Close the stream and give it its final name (the caller's exit path; signals wait)."""
        from smajoint_mj import signals

        with signals.deferred():
            if not self._fh.closed:
                self._fh.flush()
                os.fsync(self._fh.fileno())
                self._fh.close()
            if self.partial.exists():
                os.replace(self.partial, self.path)


def write_samples(plant: SerialPlant, path: Path) -> None:
    """Every sample the board sent, as received (the run's CSV has one row per control tick).

    If the plant streams to ``path`` already (``open_serial_plant(samples_csv=path)``), that
    file is complete once the plant is closed; otherwise the samples kept in memory are written.
    """
    sink = plant.link.sample_sink
    if isinstance(sink, SampleCSV) and sink.path.resolve() == Path(path).resolve():
        sink.close()
        return
    from smajoint_mj import signals
    from smajoint_mj.output import atomic_path

    with signals.deferred(), atomic_path(Path(path)) as tmp, tmp.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(SAMPLE_COLUMNS)
        for r in plant.samples:
            w.writerow(_sample_row(r))


def mean_counts(plant: SerialPlant, n: int) -> float:
    """The mean ADC counts of the next ``n`` samples, duties held at zero (calibration)."""
    got: list[int] = []
    start = plant.stats.samples
    while plant.stats.samples - start < n:
        plant.write(0.0, 0.0, False)  # keeps the watchdog fed, duties zero
        plant.wait_until(plant.clock.now() - plant.t0 + plant.period_s)
    got = [r.counts for r in plant.samples][-(plant.stats.samples - start):][:n]
    return sum(got) / len(got)
