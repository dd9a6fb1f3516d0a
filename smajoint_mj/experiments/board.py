"""Hardware-in-the-loop runs: the paper's experiments on the serial plant.

``run_hil`` runs an experiment of :mod:`smajoint_mj.experiments.paper` on a
:class:`~hardware.serial_plant.SerialPlant` (from :func:`hardware.connect.open_serial_plant`),
PC-side or with the controller on the board (:mod:`hardware.onboard`); ``safety_for`` and
``onboard_program`` read the experiment's entry.
"""
from __future__ import annotations

import dataclasses

from hardware import protocol as P
from hardware.connect import hil_summary
from hardware.serial_plant import SerialPlant
from hardware.session import ProtocolError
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


class OnboardController:
    """Stands in for the controller when the board runs it: forwards the reference,
    reports the duties the board applied (so the run loop logs them), computes nothing."""

    def __init__(self, plant: SerialPlant) -> None:
        self.plant = plant
        self.status: dict | str | None = None  # the board's counters at the end of the run

    def finish(self) -> None:
        """The run is complete: read the board's counters (its longest control computation among them)."""
        try:
            self.status = self.plant.status()
        except (ProtocolError, OSError) as err:
            self.status = f"not read: {err}"

    def preview(self, ref_next_deg: float) -> None:
        """The reference of the next tick: the set-point the board's next sample computes with."""
        self.plant.set_reference(ref_next_deg)

    def update(self, theta_ref_deg: float, theta_deg: float, dt: float) -> tuple[float, float]:
        s = self.plant.last_sample
        return (s.duty_left / 255.0, s.duty_right / 255.0) if s else (0.0, 0.0)

    def terms(self) -> dict[str, float]:
        return {}

    def reset(self) -> None:
        pass


class FirstTickAtZero:
    """``controller`` at reference 0 on its first tick, as a law on the board runs: the board computes
    on the sample of plant time 0 before the host has sent any set-point (from the second tick on it
    has the tick's own, :meth:`OnboardController.preview`). With it, the twin runs what the board runs."""

    def __init__(self, controller) -> None:
        self.controller, self.first = controller, True

    def update(self, theta_ref_deg, theta_deg, dt):
        ref, self.first = (0.0 if self.first else theta_ref_deg), False
        return self.controller.update(ref, theta_deg, dt)

    def terms(self) -> dict:
        return self.controller.terms()

    def reset(self) -> None:
        self.first = True
        self.controller.reset()


def onboard_program(experiment: str, controller=None, guard=None, name: str | None = None):
    """What the board runs for ``--onboard`` (:func:`hardware.onboard.program`): ``controller`` (a
    host controller object: ``--controller``), or the experiment's own PI with its gains; under
    ``guard`` (a ThermalGuard, or None/False). A controller the board cannot run: ValueError."""
    from hardware.onboard import program

    if controller is None:
        if not EXPERIMENTS[experiment].closed_loop:
            raise ValueError(f"--onboard needs a closed-loop experiment, not '{experiment}' (an open-loop program)")
        controller = make_controller(experiment)
    return program(controller, guard, name)


def run_hil(experiment: str, plant: SerialPlant, params: JointParams, duration: float | None = None,
            freq: float | None = None, onboard: bool = False, controller=None, **kwargs):
    """Run one experiment on ``plant``; the result's meta carries the link's counters.

    ``kwargs`` go to ``smajoint_mj.experiments.paper.run_experiment`` (e.g. its progress callback).
    """
    board_law = OnboardController(plant) if onboard else None
    controller = board_law or controller
    if onboard:  # the board computes the duties (and runs the guard): there is nothing on the host to cap
        kwargs["guard"] = False
    run = run_experiment(experiment, plant, params, duration=duration, freq=freq, controller=controller,
                         **kwargs)
    run.meta["hil"] = hil_summary(plant, onboard)
    if board_law is not None and plant.onboard is not None:
        prog = plant.onboard
        run.meta["hil"]["onboard"] = {"law": prog.law, "guard": prog.guard, "status": board_law.status}
        if prog.guard and isinstance(run.meta.get("guard"), dict):
            run.meta["guard"].update(on_board=True, limit_c=prog.guard_limit_c, conv_margin=prog.guard_conv_margin)
    return run


