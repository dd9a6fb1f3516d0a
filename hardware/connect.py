"""Connecting to a board: a SerialPlant for a real UNO or the emulated one, and its sample log.

``open_serial_plant`` gives the same :class:`~hardware.serial_plant.SerialPlant` for a
real board (a port, wall clock) and for the emulated one (the harness's pty,
lockstep :class:`~hardware.cosim.CoSimClock`).
"""
from __future__ import annotations

import contextlib
import csv
import dataclasses
import math
import os
import time
from pathlib import Path
from typing import TYPE_CHECKING

from hardware import protocol as P
from hardware.board import UNO, Board
from hardware.calibration import Calibration
from hardware.serial_plant import SampleRecord, SerialPlant
from smajoint_mj.core.faults import FaultSchedule
from smajoint_mj.core.params import JointParams

if TYPE_CHECKING:  # the controllers are imported only by a run that sends one to the board
    from hardware.onboard import OnboardProgram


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
                      onboard: OnboardProgram | None = None, baud: int = 115200,
                      session_seed: int | None = None, samples_csv: Path | None = None,
                      faults: FaultSchedule | None = None, sim_joint=None, **kwargs):
    """A connected SerialPlant (closed, and the emulator stopped, on the way out).

    Settings the board cannot honour are refused first (ValueError, before any I/O).
    With ``samples_csv``, every sample goes to that file as it arrives (memory stays flat).
    ``faults`` (emulated board only) act on the joint behind the emulated board, on the run's clock.
    ``sim_joint`` (emulated board only): what the board's pins drive, with the simulated joint's
    surface (default the paper's joint on ``params``; a mechanism: ``sim.mechanism_plant.BoardMechanism``).
    """
    params = params or JointParams()
    check_params_for_board(params, kwargs.get("board", UNO))
    if faults and not emulate:
        raise ValueError("faults are injected into the emulated board's joint (--emulate); a real board's are real")
    with contextlib.ExitStack() as stack:
        if emulate:
            from hardware.cosim import CoSimClock
            from hardware.emulator import Emulator

            emu = stack.enter_context(Emulator())
            clock = CoSimClock(emu, params, joint=sim_joint)
            port = emu.pty
            # The emulated board reads through the encoder model: its calibration is exact.
            calibration = calibration or Calibration.from_sensor(params.sensor)
            session_seed = 0 if session_seed is None else session_seed  # reproducible runs
        else:
            if not port:
                raise ValueError("give --port (e.g. /dev/ttyACM0) or --emulate")
            from hardware.clocks import WallClock

            clock = WallClock()
        plant = SerialPlant(port, calibration=calibration, clock=clock, baud=baud, safety=safety,
                            onboard=onboard, period_s=params.control.period_s,
                            session_seed=session_seed, **kwargs)
        stack.callback(plant.close)  # runs before the emulator stops: BYE gets through
        plant.open()
        if faults:
            from smajoint_mj.sim.faults import FaultInjector

            clock.faults = FaultInjector(faults, t0=plant.t0)
        if samples_csv is not None:
            plant.set_sample_sink(SampleCSV(samples_csv))
        yield plant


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
        # every time the link was lost mid-run and re-established (the board restarted: a gap in the data)
        "reconnects": list(plant.link.reconnect_reasons),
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
        from smajoint_mj.core import signals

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
    from smajoint_mj.core import signals
    from smajoint_mj.core.files import atomic_path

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
