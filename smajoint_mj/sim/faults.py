"""Applying a fault schedule (:mod:`smajoint_mj.core.faults`) to a simulated joint and its encoder.

A fault changes a wire constant, a bundle's rest strain or the encoder's count offset from its
time on; :meth:`FaultInjector.apply` is called with the plant's clock before each stretch of
physics (every control tick in a simulation, every emulated millisecond behind the emulated
board) and sets the values the schedule gives for that instant, from the joint's own values at
the first call. It works on any joint whose ``wires`` have ``constants`` and ``strain0`` (both
stepping schemes: :class:`~smajoint_mj.sim.slaved.SlavedJoints`, :class:`~smajoint_mj.sim.joint.SmaTendons`).
"""
from __future__ import annotations

import numpy as np

from smajoint_mj.core import sma
from smajoint_mj.core.faults import FaultSchedule
from smajoint_mj.core.sensor import Encoder


class FaultInjector:
    def __init__(self, schedule: FaultSchedule, t0: float = 0.0) -> None:
        self.schedule = schedule
        self.t0 = t0  # the plant's clock at the run's t = 0 (a board's clock starts before its first sample)
        self._base: tuple[np.ndarray, np.ndarray] | None = None
        self._last: tuple | None = None

    def apply(self, joint, encoder: Encoder, t: float) -> None:
        """Set ``joint``'s constants and rest strains and ``encoder``'s offset to the schedule's at ``t``."""
        wires = joint.wires
        c = wires.constants.array
        if self._base is None:
            self._base = (c.copy(), np.array(wires.strain0, copy=True))
        state = tuple(f.progress(t - self.t0) for f in self.schedule.faults)
        if state == self._last:
            return
        self._last = state
        base_c, base_strain0 = self._base
        rows = (sma.C_EPS_L, sma.C_H0_FORCED, sma.C_H2_FORCED)
        c[rows, :] = base_c[rows, :]
        wires.strain0[:] = base_strain0
        offset = 0
        for f, p in zip(self.schedule.faults, state):
            if p <= 0:
                continue
            if f.kind == "fan":  # the fan blows no more: forced convection is natural convection
                c[sma.C_H0_FORCED, :] = base_c[sma.C_H0_NATURAL, :]
                c[sma.C_H2_FORCED, :] = base_c[sma.C_H2_NATURAL, :]
            elif f.kind == "strain":
                for b in f.sides():
                    c[sma.C_EPS_L, b] *= 1.0 - p * f.drop_percent / 100.0
            elif f.kind == "slack":  # a longer bundle at the same pulley position: less strain
                for b in f.sides():
                    wires.strain0[b] -= p * f.slack_mm * 1e-3 / base_c[sma.C_LENGTH, b]
            elif f.kind == "encoder":
                offset += f.offset_counts
        encoder.offset_counts = offset
