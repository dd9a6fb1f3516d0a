"""One loop runner for every plant: read, control, write, at the control period.

The runner owns the clock only through ``plant.wait_until``: a simulated plant
steps its physics to that time, a hardware plant waits for real time. Every tick
is recorded (the physics and control code return data; writers consume it).
"""
from __future__ import annotations

import math
import traceback
from array import array
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from smajoint_mj.core import signals
from smajoint_mj.core.plant import NonFiniteState, Plant, first_non_finite


class Controller(Protocol):
    """What the loop runs once per control period.

    ``update`` gets the reference and the *measured* angle (degrees) and the period ``dt`` (s),
    and returns the two duties. A controller that also commands the fan sets its ``fan``
    attribute (True/False) in ``update``; without one (or ``None``) the experiment's fan setting holds.
    """

    def update(self, theta_ref_deg: float, theta_deg: float, dt: float) -> tuple[float, float]: ...

    def terms(self) -> dict[str, float]: ...


def fan_command(controller, default: bool) -> bool:
    """The fan the controller asks for (its ``fan`` attribute), else ``default``."""
    fan = getattr(controller, "fan", None)
    return default if fan is None else bool(fan)


@dataclass
class Recording:
    """Columns of equal length, one row per control tick; ``interrupted`` if the run was cut short."""

    columns: dict[str, np.ndarray] = field(default_factory=dict)
    interrupted: bool = False
    error: str = ""
    traceback: str = ""  # for an unexpected error: written beside the data, not shown to the user
    stopped_by: str = ""  # the signal that interrupted the run ("SIGINT", "SIGTERM", "SIGHUP")
    planned_ticks: int = 0  # the ticks the run was to have (0: not a timed run)
    error_reported: bool = False  # the error was said in one line when it happened (a stalled emulator)

    def __len__(self) -> int:
        return len(self.columns.get("time_s", ()))

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]


def tick_count(duration_s: float, period_s: float) -> int:
    """Ticks of a run: t = 0, period, ..., up to and including duration."""
    return int(math.floor(duration_s / period_s + 1e-9)) + 1


def run_loop(
    plant: Plant,
    controller: Controller,
    reference: Callable[[float], float],
    duration_s: float,
    period_s: float,
    fan: bool = True,
    on_tick: Callable[[int, dict[str, float]], None] | None = None,
) -> Recording:
    """Run ``controller`` on ``plant`` for ``duration_s`` at ``period_s``; always leaves zero duty.

    ``on_tick(k, row)`` is called after every tick with that tick's values (a progress
    bar, a live viewer). A Ctrl-C or an error in the plant ends the run early: what was recorded so far is
    returned (``interrupted`` / ``error`` set) so that it can still be written out. SIGTERM and
    SIGHUP do the same under the CLI (:mod:`smajoint_mj.core.signals`); from the end of the loop on, a
    signal waits until the results are written. A tick whose state is not finite ends the run with
    an error naming the quantity (:class:`NonFiniteState`); the rows before it are kept.
    """
    n_ticks = tick_count(duration_s, period_s)
    # Columns of float64 (8 bytes a value), not a dict per row (~3 kB a tick): a long hil run's
    # memory stays small. A key that appears late is NaN before it appears, and after it stops.
    cols: dict[str, array] = {}
    n_rows = 0
    rec = Recording(planned_ticks=n_ticks)
    try:
        signals.moment("run")  # the plant is built, the first tick is next
        for k in range(n_ticks):
            t = k * period_s
            plant.wait_until(t)
            sample = plant.read()
            theta_deg = math.degrees(sample.theta_rad)
            ref = reference(t)
            duty_left, duty_right = controller.update(ref, theta_deg, period_s)
            fan_on = fan_command(controller, fan)
            plant.write(duty_left, duty_right, fan_on)
            row = {
                "time_s": t, "plant_time_s": sample.time_s, "theta_deg": theta_deg,
                "theta_ref_deg": ref, "error_deg": ref - theta_deg,
                "duty_left": duty_left, "duty_right": duty_right, "fan": float(fan_on),
                **controller.terms(), **plant.telemetry(),
            }
            bad = first_non_finite(row)
            if bad is not None:
                raise NonFiniteState(f"the state became non-finite at t = {t:.3f} s: {bad} = {row[bad]}")
            for name, value in row.items():
                col = cols.get(name)
                if col is None:
                    col = cols[name] = array("d", [math.nan]) * n_rows
                col.append(value)
            n_rows += 1
            if len(cols) != len(row):
                for col in cols.values():
                    if len(col) < n_rows:
                        col.append(math.nan)
            if on_tick is not None:
                on_tick(k, row)
    except KeyboardInterrupt as err:
        rec.interrupted = True
        rec.stopped_by = str(err) if str(err).startswith("SIG") else "SIGINT"
    except (OSError, RuntimeError) as err:  # a lost port, an emulator that died
        rec.interrupted, rec.error = True, f"{type(err).__name__}: {err}"
        rec.error_reported = bool(getattr(err, "reported", False))
    except Exception as err:  # a bug: keep the data recorded so far, and the traceback for a report
        rec.interrupted, rec.error = True, f"{type(err).__name__}: {err}"
        rec.traceback = traceback.format_exc()
    finally:
        signals.hold()  # from here until the results are written, a signal only is noted
        plant.close()
    # A tick cut mid-way (a Ctrl-C between two appends) is dropped: every column gets n_rows.
    rec.columns = {name: _fit(col, n_rows) for name, col in cols.items()}
    return rec


def _fit(col: array, n: int) -> np.ndarray:
    out = np.full(n, np.nan)
    m = min(len(col), n)
    out[:m] = np.frombuffer(col, dtype=float, count=m)
    return out
