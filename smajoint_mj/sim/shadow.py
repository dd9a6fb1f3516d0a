"""The shadow twin: the fitted twin running beside a plant, fed the duties the plant applied.

:class:`ShadowTwin` is a :class:`~smajoint_mj.sim.plant.SimPlant` of the fitted parameters and a
:class:`~smajoint_mj.core.shadow.ResidualMonitor`. Each tick it takes the drive the joint had since
the last tick and advances to the tick's time (so it predicts the angle of the same instant as the
sample), then compares. The drive is what the board reports as applied with this tick's sample
(its pins, after the firmware's limits: the drive of the previous tick, as
``smajoint_mj/studies/identify/logs.py`` reads a board's log), or, on a simulated plant, the
previous tick's command. The twin holds it for ``control.actuation_delay_s`` like the plant.
The prediction is the twin's exact angle (no quantiser, no noise: the expectation of the reading).

:class:`ShadowedPlant` wraps any plant: the run loop and its controller see the plant itself; the
telemetry gains ``theta_shadow_deg``, ``residual_deg``, ``shadow_cusum`` and ``shadow_gain_cusum``
(the two tests' sums, :mod:`smajoint_mj.core.shadow`). With ``stop=True`` an
alarm ends the run (:class:`ShadowStop`, a RuntimeError the loop records; its ``finally`` closes the
plant, which leaves both duties at zero).
"""
from __future__ import annotations

import math
from collections.abc import Callable

from smajoint_mj.core.params import JointParams
from smajoint_mj.core.sensor import one_count_deg
from smajoint_mj.core.shadow import Alarm, ResidualMonitor, detector_settings
from smajoint_mj.sim.plant import SimPlant

BOARD_FLAG_FAN = 32  # hardware/protocol.py F_FAN: the sample's flags say the fan pin is on


class ShadowStop(RuntimeError):
    """The shadow's alarm stopped the run (``--shadow-stop``); the message is the alarm's line."""

    reported = True  # said in one line when it was raised


class ShadowTwin:
    def __init__(self, params: JointParams, sigma_deg: float) -> None:
        self.params = params
        self.plant = SimPlant(params)
        self.monitor = ResidualMonitor(sigma_deg, one_count_deg(params.sensor), params.control.period_s)
        self.started = False

    def step(self, t: float, theta_deg: float, drive: tuple[float, float, bool]) -> tuple[dict, Alarm | None]:
        """The tick at ``t``: the twin driven by ``drive`` since the last tick, compared with ``theta_deg``."""
        plant = self.plant
        if self.started:
            plant.write(*drive)
        self.started = True
        plant.wait_until(t)
        predicted = math.degrees(plant.joint.theta_rad)
        residual = theta_deg - predicted
        alarm = self.monitor.update(t, residual, predicted)
        return {"theta_shadow_deg": predicted, "residual_deg": residual, "shadow_cusum": self.monitor.statistic,
                "shadow_gain_cusum": self.monitor.gain_statistic}, alarm


def applied_drive(telemetry: dict) -> tuple[float, float, bool] | None:
    """The duties and fan a board reports applied with its latest sample, or None (not a board)."""
    left, right = telemetry.get("duty_left_applied"), telemetry.get("duty_right_applied")
    if left is None or right is None or not (math.isfinite(left) and math.isfinite(right)):
        return None
    flags = telemetry.get("board_flags", math.nan)
    fan = bool(int(flags) & BOARD_FLAG_FAN) if math.isfinite(flags) else True
    return left, right, fan


class ShadowedPlant:
    """``plant`` with the shadow twin beside it (the Plant protocol, forwarded)."""

    def __init__(self, plant, twin: ShadowTwin, stop: bool = False,
                 on_alarm: Callable[[Alarm], None] | None = None) -> None:
        self.plant = plant
        self.twin = twin
        self.stop = stop
        self.on_alarm = on_alarm
        self.alarms: list[Alarm] = []
        self._t = 0.0
        self._command = (0.0, 0.0, True)
        self._row: dict = {}

    def __getattr__(self, name):  # the wrapped plant's own attributes (a board's stats, its link)
        return getattr(self.plant, name)

    def wait_until(self, t: float) -> None:
        self.plant.wait_until(t)
        self._t = t

    def read(self):
        sample = self.plant.read()
        telemetry = self.plant.telemetry()
        drive = applied_drive(telemetry) or self._command
        self._row, alarm = self.twin.step(self._t, math.degrees(sample.theta_rad), drive)
        if alarm is not None:
            self.alarms.append(alarm)
            if self.on_alarm is not None:
                self.on_alarm(alarm)
            if self.stop:
                raise ShadowStop(f"stopped by the shadow twin: {alarm.line()}")
        return sample

    def write(self, duty_left, duty_right, fan) -> None:
        self._command = (duty_left, duty_right, bool(fan))
        self.plant.write(duty_left, duty_right, fan)

    def telemetry(self) -> dict:
        return {**self.plant.telemetry(), **self._row}

    def close(self) -> None:
        self.plant.close()

    def summary(self) -> dict:
        m = self.twin.monitor
        return {"params": self.twin.params.to_dict(), "residual_level_deg": m.sigma, **detector_settings(),
                "alarms": [a.to_dict() for a in self.alarms]}
