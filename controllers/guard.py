"""The thermal guard: a supervisor between any controller and the plant that keeps each wire below
a temperature limit (``control.wire_limit_c``, default 120 C).

It knows what a board knows: the duties sent (after its own cap, as the board applies them, 8 bit),
the fan, and the measured angle. From them a wire-model observer (:class:`~controllers.thermal.WireObserver`,
the one the model-based controllers use) estimates each wire's temperature, on the design model with
its convection scaled by ``control.guard_conv_margin`` (<= 1): the estimate is that of a joint that
loses heat more slowly than the design says, so it runs ahead of the real wire. Each tick the duty of a
wire is capped at the largest 8-bit level that, on that pessimistic heat law (Eq. 9, 19), keeps the
estimate at or below the limit by the next tick (:meth:`~controllers.thermal.HeatLaw.duty_to_reach`).

What it guarantees: a plant whose convection is at least ``guard_conv_margin`` times the design's
(h0 and h2, fan on or off) and whose ambient is the design's stays below the limit, whatever the
controller asks; an ambient higher by dT is covered as long as
``guard_conv_margin <= 1 - dT / (limit - ambient)`` (0.8 covers +20 K at 120 C), because at a hold
the power the guard allows is ``margin h(T_lim) S (T_lim - T_amb)``. The wire model has no latent
heat (Section 3.1), so the temperature estimate does not depend on the angle; the angle sets the
observer's stress estimate, logged beside it.

What it costs: on a plant that cools faster than the design (h0 x2), the estimate runs far ahead
of the wire and the cap starves it (docs/guard.md has the numbers). A bound on the temperature
from the angle (a wire still partly martensite is below A_f + sigma / C_A) was tried and left
out: it needs the other wire's state, which outside the margin the observer gets wrong, and there
it let wires reach 254 C where the heat law alone held them at 144 C.

It only ever lowers a duty (``min(asked, cap)``, a NaN stays NaN and the plant applies 0) and never
raises one. The firmware's full-power budget stays the last line below it (:mod:`hardware.protocol`).
Its columns: ``guard_cap_left``/``_right`` (the cap, duty), ``guard_cut_left``/``_right`` (how much
duty it took away, >= 0), ``guard_active`` (1 on a tick where it lowered either duty) and
``t_guard_left_c``/``_right_c`` (its estimate). Works on floats or on arrays of N variants.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from controllers.thermal import HeatLaw, WireObserver
from smajoint_mj.core.params import ZERO_C_K, JointParams


def pessimistic(params: JointParams, conv_margin: float) -> JointParams:
    """``params`` with every convection coefficient (fan on and off, h0 and h2) times ``conv_margin``."""
    t = params.thermal
    return dataclasses.replace(params, thermal=dataclasses.replace(
        t, h0_forced_w_m2_c=t.h0_forced_w_m2_c * conv_margin, h2_forced_w_m2_c3=t.h2_forced_w_m2_c3 * conv_margin,
        h0_natural_w_m2_c=t.h0_natural_w_m2_c * conv_margin, h2_natural_w_m2_c3=t.h2_natural_w_m2_c3 * conv_margin))


class ThermalGuard:
    """See the module docstring. ``design`` is the joint the guard's observer models (one, or one per
    variant of a batch); the limit and the margin come from ``design[0].control`` unless given."""

    def __init__(self, design: JointParams | list[JointParams], limit_c: float | None = None,
                 conv_margin: float | None = None) -> None:
        variants = design if isinstance(design, list) else [design]
        self.batch = isinstance(design, list)
        ctrl = variants[0].control
        self.limit_c = ctrl.wire_limit_c if limit_c is None else float(limit_c)
        self.conv_margin = ctrl.guard_conv_margin if conv_margin is None else float(conv_margin)
        self.models = [pessimistic(p, self.conv_margin) for p in variants]
        self.observer = WireObserver([p.si() for p in self.models])
        self.levels = variants[0].drive.pwm_levels
        self.limit_k = self.limit_c + ZERO_C_K
        self._heat = {fan: _stacked([HeatLaw.from_params(p, fan) for p in self.models]) for fan in (True, False)}
        self._terms: dict = {}

    def _cap(self, temp: np.ndarray, fan, dt: float) -> np.ndarray:
        """(joints, 2): the largest level whose duty keeps the estimate at or below the limit next tick."""
        on = self._heat[True].duty_to_reach(temp, self.limit_k, dt)
        if np.all(fan):
            cap = on
        else:
            off = self._heat[False].duty_to_reach(temp, self.limit_k, dt)
            cap = np.where(np.reshape(np.broadcast_to(np.asarray(fan, bool), (self.observer.n,)), (-1, 1)), on, off)
        # a wire already above the limit (estimate) gets nothing; floor: rounding never lands above the cap
        cap = np.where(temp >= self.limit_k, 0.0, cap)
        return np.floor(cap * self.levels + 1e-9) / self.levels

    def limit(self, duty_left, duty_right, theta_deg, fan, dt: float):
        """The duties to send: each at most its cap; then the observer advances on what is sent."""
        temp = self.observer.temp
        cap = self._cap(temp, fan, dt)
        asked = np.stack([np.broadcast_to(np.asarray(duty_left, float), (self.observer.n,)),
                          np.broadcast_to(np.asarray(duty_right, float), (self.observer.n,))], axis=1)
        sent = np.where(asked > cap, cap, asked)  # NaN > cap is False: a NaN stays NaN (the plant applies 0)
        applied = np.round(np.clip(np.nan_to_num(sent, nan=0.0), 0.0, 1.0) * self.levels) / self.levels
        cut = np.maximum(np.clip(np.nan_to_num(asked, nan=0.0), 0.0, 1.0) - applied, 0.0)
        cut = np.where(asked > cap, cut, 0.0)
        self.observer.step(theta_deg, applied[:, 0], applied[:, 1], dt, fan)
        sigma = self.observer.sigma
        self._terms = {"guard_cap_left": cap[:, 0], "guard_cap_right": cap[:, 1],
                       "guard_cut_left": cut[:, 0], "guard_cut_right": cut[:, 1],
                       "guard_active": np.any(asked > cap, axis=1).astype(float),
                       "t_guard_left_c": temp[:, 0] - ZERO_C_K, "t_guard_right_c": temp[:, 1] - ZERO_C_K,
                       "sigma_guard_left_mpa": sigma[:, 0] * 1e-6, "sigma_guard_right_mpa": sigma[:, 1] * 1e-6}
        if not self.batch:
            self._terms = {k: float(v[0]) for k, v in self._terms.items()}
            return _scalar(sent[0, 0], duty_left), _scalar(sent[0, 1], duty_right)
        return sent[:, 0], sent[:, 1]

    def terms(self) -> dict:
        return self._terms


def _scalar(value: float, asked):
    """A float back for a float asked (a duty the guard left alone is returned as it came)."""
    v = float(value)
    return asked if (isinstance(asked, float) and (v == asked or (math.isnan(v) and math.isnan(asked)))) else v


def _stacked(laws: list[HeatLaw]) -> HeatLaw:
    """One heat law over (joints, 1) arrays of the variants' coefficients (they broadcast against 2 wires)."""
    first = laws[0]
    if all(law == first for law in laws):
        return first
    col = {f.name: np.array([[getattr(law, f.name)] for law in laws]) for f in dataclasses.fields(HeatLaw)
           if f.name not in ("pwm_power", "levels")}
    return dataclasses.replace(first, **col)
