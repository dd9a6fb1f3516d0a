"""The plant interface the controllers see (ros2_control's split).

A controller loop only ever calls :meth:`Plant.read`, :meth:`Plant.write` and
:meth:`Plant.wait_until`. The simulated plant (:mod:`smajoint_mj.sim.plant`: one joint, or N
variants at once with arrays of N in place of the floats) and the serial plant
(:mod:`hardware.serial_plant`) are its implementations.

Units are SI: seconds, radians. Duties are fractions in [0, 1].
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np


def duty_level(duty, levels: int = 255):
    """The ``analogWrite`` value for a duty: ``round(clip(duty, 0, 1) * levels)``; NaN gives 0.

    The one rule for every plant: a NaN from a broken controller heats nothing (an infinite
    duty is a number, clipped like any other). Takes a float or an array (many joints)."""
    if isinstance(duty, np.ndarray):
        d = np.fmax(np.minimum(duty, 1.0), 0.0)  # NaN -> 0: fmax takes the number (two ufuncs, not np.clip)
        return np.rint(d * levels)  # half to even, as round(); rint is np.round's own kernel, without its wrapper
    if duty != duty:  # NaN
        return 0
    return round(min(max(duty, 0.0), 1.0) * levels)


def quantize_duty(duty, levels: int = 255):
    """The duty a UNO applies, as a fraction: ``duty_level(duty, levels) / levels`` (NaN gives 0)."""
    return duty_level(duty, levels) / levels


def delay_steps(actuation_delay_s: float, timestep_s: float) -> int:
    """Whole physics steps between a sample and the instant its duty acts (``control.actuation_delay_s``)."""
    return round(actuation_delay_s / timestep_s)


@dataclass(frozen=True)
class LoadPulse:
    """A load disturbance: an external torque ``torque_nm`` (N m, positive towards +theta) on the hinge
    from ``start_s`` for ``duration_s``, in the plant's clock (0 at the run's first tick); 0 outside.

    An input of a simulated plant (:meth:`smajoint_mj.sim.plant.JointPlant.set_load`) and of the
    emulated board's joint (:meth:`hardware.serial_plant.SerialPlant.set_load`); a real board takes
    none from software."""

    torque_nm: float
    start_s: float
    duration_s: float

    def torque_at(self, t: float) -> float:
        return self.torque_nm if self.start_s <= t < self.start_s + self.duration_s else 0.0

    def edges(self) -> tuple[float, float]:
        """The instants the torque changes, s."""
        return self.start_s, self.start_s + self.duration_s

    def shifted(self, dt_s: float) -> LoadPulse:
        """The same pulse ``dt_s`` later (a warm-up before the reference starts)."""
        return LoadPulse(self.torque_nm, self.start_s + dt_s, self.duration_s)


@dataclass(frozen=True, slots=True)
class Sample:
    """One sensor reading: the plant's clock and the measured joint angle."""

    time_s: float
    theta_rad: float


@runtime_checkable
class Plant(Protocol):
    """What a controller may touch.

    - ``read()`` returns the latest measured sample (through the sensor model on a
      simulated plant, through the ADC on the real board).
    - ``write(duty_left, duty_right, fan)`` commands both MOSFET duties and the fan;
      the duties are clipped to [0, 1] by the plant.
    - ``wait_until(t)`` lets plant time reach ``t`` seconds: the simulation steps
      its physics, a hardware plant waits for real time to pass.
    - ``telemetry()`` returns the extra signals the plant can see (wire temperature,
      phase fraction, frame counters ...), for logging only; controllers must not use it.
    - ``close()`` leaves both duties at zero; it is safe to call twice.
    """

    def read(self) -> Sample: ...

    def write(self, duty_left: float, duty_right: float, fan: bool) -> None: ...

    def wait_until(self, t: float) -> None: ...

    def telemetry(self) -> dict[str, float]: ...

    def close(self) -> None: ...


# The state a run must keep finite; a tick whose value of one of these is NaN or infinite ends the
# run (a plant's counters, e.g. a board's ``adc_counts`` before its first sample, may be NaN).
STATE_COLUMNS = (
    "theta_deg", "theta_true_deg", "duty_left", "duty_right", "temp_left_c", "temp_right_c", "xi_left",
    "xi_right", "stress_left_mpa", "stress_right_mpa", "strain_left", "strain_right", "tension_left_n",
    "tension_right_n", "qpos_hinge_rad", "qpos_pulley_1_m", "qpos_pulley_2_m",
)


class NonFiniteState(RuntimeError):
    """The simulated state became NaN or infinite (the message names the first such quantity)."""


def first_non_finite(row: dict) -> str | None:
    """The first of :data:`STATE_COLUMNS` in ``row`` that is not a finite number, or None."""
    for name in STATE_COLUMNS:
        v = row.get(name)
        if v is not None and not math.isfinite(v):
            return name
    return None
