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
from pathlib import Path

from smajoint_mj.params import JointParams

from . import protocol as P
from .calibration import Calibration
from .serial_plant import SerialPlant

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


@contextlib.contextmanager
def open_serial_plant(*, emulate: bool = False, port: str | None = None, params: JointParams | None = None,
                      calibration: Calibration | None = None, safety: P.SafetyConfig | None = None,
                      onboard_pi: tuple[float, float, float] | None = None, baud: int = 115200,
                      session_seed: int | None = None, **kwargs):
    """A connected SerialPlant (closed, and the emulator stopped, on the way out)."""
    params = params or JointParams()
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
        "safety": dataclasses.asdict(plant.applied_safety) if plant.applied_safety else None,
        "calibration": dataclasses.asdict(plant.calibration),
        "link": stats,
    }


SAMPLE_COLUMNS = ("host_time_s", "time_s", "session", "seq", "time_ms", "counts", "theta_deg",
                  "duty_left", "duty_right", "flags", "ack_seq", "ref_deg")


def write_samples(plant: SerialPlant, path: Path) -> None:
    """Every sample the board sent, as received (the run's CSV has one row per control tick)."""
    import math

    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(SAMPLE_COLUMNS)
        for r in plant.samples:
            w.writerow([f"{r.host_time_s:.4f}", f"{r.time_s:.4f}", r.session, r.seq, r.time_ms, r.counts,
                        f"{math.degrees(r.theta_rad):.4f}", r.duty_left, r.duty_right, r.flags, r.ack_seq,
                        f"{r.ref_cdeg / 100:.2f}"])
