"""Hardware-in-the-loop runs: the paper's experiments on the serial plant.

``run_hil`` runs an experiment of :mod:`smajoint_mj.experiments.paper` on a
:class:`~hardware.serial_plant.SerialPlant` (from :func:`hardware.connect.open_serial_plant`),
PC-side or with the PI on the board; ``safety_for`` and ``pi_gains`` read the experiment's entry.
"""
from __future__ import annotations

import dataclasses

from hardware import protocol as P
from hardware.connect import hil_summary
from hardware.serial_plant import SerialPlant
from smajoint_mj.core.params import JointParams
from smajoint_mj.experiments.paper import EXPERIMENTS, make_controller, run_experiment


def safety_for(experiment: str, base: P.SafetyConfig | None = None) -> P.SafetyConfig:
    """The firmware's safety settings for ``experiment``: its registry entry's full-power budget
    (e.g. open-loop holds full power for 2 s, above the firmware's 1 s default; the firmware caps
    it at 3 s), never less than ``base``."""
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
    exp = EXPERIMENTS[experiment]
    if exp.controller != "pi":
        raise ValueError(f"--onboard needs an experiment whose controller is the PI, not '{experiment}'")
    c = make_controller(experiment)
    return c.left.kp, c.left.ki, c.left.kc


def run_hil(experiment: str, plant: SerialPlant, params: JointParams, duration: float | None = None,
            freq: float | None = None, onboard: bool = False, controller=None, **kwargs):
    """Run one experiment on ``plant``; the result's meta carries the link's counters.

    ``kwargs`` go to ``smajoint_mj.experiments.paper.run_experiment`` (e.g. its progress callback).
    """
    controller = OnboardPI(plant) if onboard else controller
    if onboard:  # the board computes the duties: there is nothing on the host for the guard to cap
        kwargs["guard"] = False
    run = run_experiment(experiment, plant, params, duration=duration, freq=freq, controller=controller,
                         **kwargs)
    run.meta["hil"] = hil_summary(plant, onboard)
    return run


