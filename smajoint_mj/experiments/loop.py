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
    """Columns of equal length, one row per control tick; ``interrupted`` if the run was cut short.

    A batched run (a plant over N variants) has a column of shape (ticks, N) for every quantity
    that differs between the variants and one of (ticks,) for what they share (time, reference,
    a controller's one value for all); :meth:`variant` is variant ``i``'s own recording."""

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

    def since(self, t0_s: float = 0.0) -> Recording:
        """The rows with ``time_s >= t0_s`` (a warm-up's rows have negative time): itself if that is all."""
        t = self.columns.get("time_s")
        if t is None or len(t) == 0 or t[0] >= t0_s:
            return self
        keep = t >= t0_s - 1e-9
        cols = {k: v[keep] for k, v in self.columns.items()}
        return Recording(cols, self.interrupted, self.error, self.traceback, self.stopped_by, self.planned_ticks,
                         self.error_reported)

    def variant(self, i: int) -> Recording:
        """Variant ``i`` of a batched run: its own columns, the shared ones as they are."""
        cols = {k: v[:, i].copy() if v.ndim == 2 else v for k, v in self.columns.items()}
        return Recording(cols, self.interrupted, self.error, self.traceback, self.stopped_by, self.planned_ticks)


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
    times=None,
    keep_partial: bool = True,
    guard=None,
    warmup_s: float = 0.0,
    commands=None,
) -> Recording:
    """Run ``controller`` on ``plant`` for ``duration_s`` at ``period_s``; always leaves zero duty.

    ``on_tick(k, row)`` is called after every tick with that tick's values (a progress
    bar, a live viewer). A Ctrl-C or an error in the plant ends the run early: what was recorded so far is
    returned (``interrupted`` / ``error`` set) so that it can still be written out. SIGTERM and
    SIGHUP do the same under the CLI (:mod:`smajoint_mj.core.signals`); from the end of the loop on, a
    signal waits until the results are written. A tick whose state is not finite ends the run with
    an error naming the quantity (:class:`NonFiniteState`); the rows before it are kept.

    A plant over N variants (:class:`~smajoint_mj.sim.plant.BatchPlant`) reads arrays of N and the
    controller answers arrays (or one value for all): the same tick, recorded in columns of
    (ticks, N) (:meth:`Recording.variant`). There a variant whose values turn non-finite keeps them in
    its own columns and the others go on (each moves as it would alone).

    ``times`` (optional) are the tick instants, s, instead of k * ``period_s`` (a log's own time base);
    the controller still gets ``period_s`` as its ``dt``. ``keep_partial=False`` (a study's batched
    run, which has no partial result to write) lets a signal or an error propagate, once the plant
    is closed, and holds no signal.

    ``guard`` (optional, a :class:`~controllers.guard.ThermalGuard`) sits between the controller and
    the plant: every tick it caps the duties the controller asked for (never raises them) and the
    capped duties are what the plant gets and the ``duty_*`` columns record; its terms
    (``guard_*``) are columns too. One place for every plant: twin, batch, emulated board, board.

    ``warmup_s`` > 0 runs that many seconds (whole ticks) before the reference starts, with the
    reference held at its first value ``reference(0)``: the warm-up rows are recorded with
    negative ``time_s`` (the reference's own time base; ``plant_time_s`` is the plant's clock,
    which starts at the first warm-up tick), so metrics over ``time_s >= 0``
    (:meth:`Recording.since`) see the reference's own run only.

    ``commands`` (optional, :class:`~smajoint_mj.experiments.operator.OperatorCommands`) are the
    operator's: applied once per tick, right after the wait (a stop ends the run as Ctrl-C does).

    A controller with a ``preview(ref_next)`` method is told the reference of the next tick before
    each ``update``: a controller on the board (:class:`~smajoint_mj.experiments.board.OnboardController`)
    sends it as the set-point the board's next sample uses, so the board's law sees the reference of
    its own instant, as the PC's law does. One with a ``finish()`` method is told when the run is
    complete, before the plant closes.
    """
    n_warm = round(warmup_s / period_s) if warmup_s > 0 else 0
    if n_warm and times is not None:
        raise ValueError("a warm-up needs the loop's own time base, not a log's times")
    n_ticks = (tick_count(duration_s, period_s) if times is None else len(times)) + n_warm
    rows: _Rows | _BatchRows | None = None
    rec = Recording(planned_ticks=n_ticks)
    if commands is not None:
        reference = commands.reference(reference)  # the operator's set-point, once given
    preview = getattr(controller, "preview", None)
    try:
        signals.moment("run")  # the plant is built, the first tick is next
        for k in range(n_ticks):
            t_plant = k * period_s if times is None else float(times[k])
            t = (k - n_warm) * period_s if times is None else t_plant  # the reference's time: < 0 in the warm-up
            plant.wait_until(t_plant)
            if commands is not None:
                commands.apply(t, controller)
            sample = plant.read()
            theta = sample.theta_rad
            theta_deg = np.degrees(theta) if isinstance(theta, np.ndarray) else math.degrees(theta)
            ref = reference(t if t > 0.0 else 0.0)
            if preview is not None:
                t_next = t + period_s if times is None or k + 1 >= len(times) else float(times[k + 1]) - t_plant + t
                preview(reference(t_next if t_next > 0.0 else 0.0))
            duty_left, duty_right = controller.update(ref, theta_deg, period_s)
            fan_on = fan_command(controller, fan)
            if guard is not None:
                duty_left, duty_right = guard.limit(duty_left, duty_right, theta_deg, fan_on, period_s)
            plant.write(duty_left, duty_right, fan_on)
            row = {
                "time_s": t, "plant_time_s": sample.time_s, "theta_deg": theta_deg,
                "theta_ref_deg": ref, "error_deg": ref - theta_deg,
                "duty_left": duty_left, "duty_right": duty_right, "fan": float(fan_on),
                **controller.terms(), **(guard.terms() if guard is not None else {}), **plant.telemetry(),
            }
            if rows is None:
                rows = _BatchRows(n_ticks) if isinstance(theta, np.ndarray) else _Rows()
            rows.add(t, row)
            if on_tick is not None:
                on_tick(k, row)
        finish = getattr(controller, "finish", None)
        if finish is not None:  # the run is complete: a controller on the board reads its counters
            finish()
    except KeyboardInterrupt as err:
        if not keep_partial:
            raise
        rec.interrupted = True
        rec.stopped_by = getattr(err, "stopped_by", "") or (str(err) if str(err).startswith("SIG") else "SIGINT")
    except (OSError, RuntimeError) as err:  # a lost port, an emulator that died
        if not keep_partial:
            raise
        rec.interrupted, rec.error = True, f"{type(err).__name__}: {err}"
        rec.error_reported = bool(getattr(err, "reported", False))
    except Exception as err:  # a bug: keep the data recorded so far, and the traceback for a report
        if not keep_partial:
            raise
        rec.interrupted, rec.error = True, f"{type(err).__name__}: {err}"
        rec.traceback = traceback.format_exc()
    finally:
        if keep_partial:
            signals.hold()  # from here until the results are written, a signal only is noted
        plant.close()
    rec.columns = rows.columns() if rows is not None else {}
    return rec


class _Rows:
    """One plant's ticks: columns of float64 (8 bytes a value), not a dict per row (~3 kB a tick), so
    that a long hil run's memory stays small. A key that appears late is NaN before it appears, and
    after it stops. A tick whose state is not finite raises :class:`NonFiniteState`."""

    def __init__(self) -> None:
        self.cols: dict[str, array] = {}
        self.n_rows = 0

    def add(self, t: float, row: dict) -> None:
        bad = first_non_finite(row)
        if bad is not None:
            raise NonFiniteState(f"the state became non-finite at t = {t:.3f} s: {bad} = {row[bad]}")
        cols, n_rows = self.cols, self.n_rows
        for name, value in row.items():
            col = cols.get(name)
            if col is None:
                col = cols[name] = array("d", [math.nan]) * n_rows
            col.append(value)
        self.n_rows = n_rows = n_rows + 1
        if len(cols) != len(row):
            for col in cols.values():
                if len(col) < n_rows:
                    col.append(math.nan)

    def columns(self) -> dict[str, np.ndarray]:
        # A tick cut mid-way (a Ctrl-C between two appends) is dropped: every column gets n_rows.
        return {name: _fit(col, self.n_rows) for name, col in self.cols.items()}


class _BatchRows:
    """N variants' ticks: a column of (ticks, N) per quantity, or of (ticks,) for a value shared by
    all; made when the quantity first appears (NaN before), widened if it later differs by variant."""

    def __init__(self, n_ticks: int) -> None:
        self.n_ticks = n_ticks
        self.cols: dict[str, np.ndarray] = {}
        self.n_rows = 0
        self._keys = None  # the last row's keys and their columns in its order: the common case
        self._order: list[np.ndarray] = []

    def add(self, t: float, row: dict) -> None:
        cols, k = self.cols, self.n_rows
        keys = tuple(row)
        if keys == self._keys:  # the same quantities in the same order as the last tick: no look-ups
            try:
                for col, value in zip(self._order, row.values()):
                    col[k] = value
                self.n_rows = k + 1
                return
            except ValueError:  # a column to widen: the general path below
                pass
        for name, value in row.items():
            col = cols.get(name)
            if col is None:
                col = cols[name] = np.full((self.n_ticks, *np.shape(value)), np.nan)
            try:
                col[k] = value
            except ValueError:  # one value for all so far, one per variant now
                col = cols[name] = np.repeat(col[:, None], np.size(value), axis=1)
                col[k] = value
        self._keys, self._order = keys, [cols[name] for name in keys]
        self.n_rows = k + 1

    def columns(self) -> dict[str, np.ndarray]:
        return {name: col[:self.n_rows] for name, col in self.cols.items()}


def _fit(col: array, n: int) -> np.ndarray:
    out = np.full(n, np.nan)
    m = min(len(col), n)
    out[:m] = np.frombuffer(col, dtype=float, count=m)
    return out
