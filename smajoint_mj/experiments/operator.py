"""The operator's commands to a running loop: stop, a new set-point, new controller gains.

A page in a browser (:mod:`smajoint_mj.io.serve`) or any other thread submits commands; the loop
(:func:`smajoint_mj.experiments.loop.run_loop`) applies them once per tick, in its own thread,
through :meth:`OperatorCommands.apply`. Nothing but this object crosses the threads: the loop
never waits on the page, and the page never touches the plant.

Every command is checked when it is submitted (a gain outside the registry's bounds is refused
at once, with the registry's message) and logged when it is applied, with the run time and who
asked: :attr:`OperatorCommands.log` goes into the run's summary.json (``meta.operator``).
"""
from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from controllers.registry import ControllerParamError, retune, spec


class OperatorStop(KeyboardInterrupt):
    """The operator's stop: the loop ends as on Ctrl-C (the plant is closed: both duties 0)."""

    stopped_by = "operator"


class CommandRefused(ValueError):
    """A command the run cannot take; its message is one line for the operator."""


@dataclass(frozen=True)
class RunControls:
    """What the operator may change in this run: the controller's name in the registry (None: no
    gain can be changed, e.g. the PI runs on the board) and whether the run has a set-point."""

    controller: str | None
    setpoint: bool
    live_gains: tuple[str, ...] = ()

    def bounds(self) -> dict[str, tuple[float, float, str]]:
        """(lo, hi, unit) of each gain the operator may change, from the registry."""
        if self.controller is None:
            return {}
        gains = spec(self.controller).gains
        return {k: (gains[k].lo, gains[k].hi, gains[k].unit) for k in self.live_gains}


class OperatorCommands:
    """A small thread-safe queue of the operator's commands, read by the loop once per tick."""

    def __init__(self, controls: RunControls, clock: Callable[[], float] = time.time) -> None:
        self.controls = controls
        self.clock = clock
        self.log: list[dict] = []
        self.setpoint_deg: float | None = None  # the operator's set-point, once given (deg)
        self.stop_requested_at: float | None = None  # wall time of the first stop request (s)
        self.tick_t = math.nan  # the run time of the last tick the loop applied commands at (s)
        self._lock = threading.Lock()
        self._pending: list[tuple[str, object, str, float]] = []

    # ---- any thread ------------------------------------------------------------------------
    def submit(self, action: str, value=None, who: str = "") -> None:
        """Queue ``action`` ("stop", "setpoint" with deg, "gains" with {name: value}); refuse a
        command the run cannot take (:class:`CommandRefused`, logged) without queueing it."""
        try:
            value = self._check(action, value)
        except CommandRefused as err:
            self._note(action, value, who, self.clock(), f"refused: {err}")
            raise
        with self._lock:
            if action == "stop" and self.stop_requested_at is None:
                self.stop_requested_at = self.clock()
            self._pending.append((action, value, who, self.clock()))

    def _check(self, action: str, value):
        c = self.controls
        if action == "stop":
            return None
        if action == "setpoint":
            if not c.setpoint:
                raise CommandRefused("this run has no set-point to change (a set-point run: step, single-step)")
            try:
                v = float(value)
            except (TypeError, ValueError):
                raise CommandRefused(f"the set-point must be a number of degrees, got {value!r}") from None
            if not math.isfinite(v):
                raise CommandRefused(f"the set-point must be finite, got {value!r}")
            return v
        if action == "gains":
            if c.controller is None or not c.live_gains:
                raise CommandRefused("this run's controller gains cannot be changed while it runs")
            if not isinstance(value, dict) or not value:
                raise CommandRefused("give the gains as {name: value}")
            unknown = [k for k in value if k not in c.live_gains]
            if unknown:
                raise CommandRefused(f"'{unknown[0]}' cannot be changed while the run goes on "
                                     f"(live: {', '.join(c.live_gains)})")
            try:
                spec(c.controller).check(value)  # the registry's bounds and its message
            except ControllerParamError as err:
                raise CommandRefused(str(err)) from None
            return {k: float(v) for k, v in value.items()}
        raise CommandRefused(f"unknown command '{action}'")

    def note(self, action: str, who: str, result: str) -> None:
        """Log an action that does not reach the loop (a tab taking or releasing control)."""
        self._note(action, None, who, self.clock(), result)

    def _note(self, action: str, value, who: str, wall: float, result: str, t_s: float | None = None) -> None:
        if t_s is None:  # not applied by the loop: the run time of the last tick, if any
            t_s = self.tick_t if math.isfinite(self.tick_t) else None
        entry = {"action": action, "who": who, "wall_time": wall, "t_s": t_s, "result": result}
        if value is not None:
            entry["value"] = value
        with self._lock:
            self.log.append(entry)

    # ---- the loop's thread ------------------------------------------------------------------
    def reference(self, reference: Callable[[float], float]) -> Callable[[float], float]:
        """``reference``, or the operator's set-point once one is given."""
        return lambda t: reference(t) if self.setpoint_deg is None else self.setpoint_deg

    def apply(self, t: float, controller) -> None:
        """Apply what was submitted since the last tick (at run time ``t``); a stop raises
        :class:`OperatorStop` after it is logged."""
        self.tick_t = t
        if not self._pending:  # read without the lock: a command that comes now waits one tick
            return
        with self._lock:
            pending, self._pending = self._pending, []
        stop = False
        for action, value, who, wall in pending:
            if action == "stop":
                if not stop:
                    self._note(action, value, who, wall, "applied: duties 0, the run ends", t)
                stop = True
            elif action == "setpoint":
                self.setpoint_deg = value
                self._note(action, value, who, wall, "applied", t)
            elif action == "gains":
                retune(controller, self.controls.controller, value)
                self._note(action, value, who, wall, "applied", t)
        if stop:
            raise OperatorStop("operator")
