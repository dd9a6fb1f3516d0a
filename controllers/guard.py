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
from smajoint_mj.core.kernels import kernel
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
        n = self.observer.n
        # the heat laws as rows of numbers for the compiled tick: [fan on, fan off] x _COEF x joints
        self._coef = np.array([[np.broadcast_to(np.ravel(np.asarray(getattr(self._heat[fan], name), float)), (n,))
                                for name in _COEF] for fan in (True, False)])
        self._out = np.zeros((11, n))  # asked (2), cap (2), sent (2), applied (2), cut (2), active, per joint
        self._fan = np.ones(n)
        self._terms: dict = {}

    def limit(self, duty_left, duty_right, theta_deg, fan, dt: float):
        """The duties to send: each at most its cap; then the observer advances on what is sent."""
        temp = self.observer.temp
        out = self._out
        out[0], out[1] = duty_left, duty_right  # a float for all or one per joint: assignment broadcasts
        fan_on = self._fan
        fan_on[:] = fan
        _guard_tick(temp, out, fan_on, self._coef, self.limit_k, dt, float(self.levels))
        cap, sent, applied, cut, active = out[2:4], out[4:6], out[6:8], out[8:10], out[10, :]
        self.observer.step(theta_deg, applied[0], applied[1], dt, fan)
        sigma = self.observer.sigma
        if not self.batch:  # floats, without a numpy call per value
            c, k, t, g = cap[:, 0].tolist(), cut[:, 0].tolist(), temp[0].tolist(), sigma[0].tolist()
            self._terms = {"guard_cap_left": c[0], "guard_cap_right": c[1], "guard_cut_left": k[0],
                           "guard_cut_right": k[1], "guard_active": float(active[0]),
                           "t_guard_left_c": t[0] - ZERO_C_K, "t_guard_right_c": t[1] - ZERO_C_K,
                           "sigma_guard_left_mpa": g[0] * 1e-6, "sigma_guard_right_mpa": g[1] * 1e-6}
            return _scalar(float(sent[0, 0]), duty_left), _scalar(float(sent[1, 0]), duty_right)
        self._terms = {"guard_cap_left": cap[0].copy(), "guard_cap_right": cap[1].copy(),
                       "guard_cut_left": cut[0].copy(), "guard_cut_right": cut[1].copy(),
                       "guard_active": active.copy(),
                       "t_guard_left_c": temp[:, 0] - ZERO_C_K, "t_guard_right_c": temp[:, 1] - ZERO_C_K,
                       "sigma_guard_left_mpa": sigma[:, 0] * 1e-6, "sigma_guard_right_mpa": sigma[:, 1] * 1e-6}
        return sent[0].copy(), sent[1].copy()

    def terms(self) -> dict:
        return self._terms


_COEF = ("heat_capacity", "surface", "h0", "h2", "t_ambient", "full_power", "pwm_power")


@kernel
def _guard_tick(temp, out, fan_on, coef, limit_k, dt, levels):
    """One tick of the guard for every joint: the caps (the largest level whose duty keeps the
    estimate at or below ``limit_k`` by the next tick on the pessimistic heat law, Eq. 9, 19:
    :meth:`~controllers.thermal.HeatLaw.duty_to_reach`; 0 for a wire already above it), the duties
    sent (``min(asked, cap)``; a NaN stays NaN), applied (8 bit, NaN as 0), cut and whether it acted.
    ``out`` rows: asked (read), cap, sent, applied, cut (written, left then right), active."""
    for j in range(temp.shape[0]):
        f = 0 if fan_on[j] > 0.5 else 1
        heat_capacity, surface, h0, h2 = coef[f, 0, j], coef[f, 1, j], coef[f, 2, j], coef[f, 3, j]
        t_ambient, full_power, pwm_power = coef[f, 4, j], coef[f, 5, j], coef[f, 6, j]
        acted = 0.0
        for w in range(2):
            t = temp[j, w]
            duty = 0.0
            if t < limit_k:
                t_c = t - ZERO_C_K
                hs = (h0 + h2 * t_c * t_c) * surface
                decay = math.exp(-dt * hs / heat_capacity)
                t_inf = (limit_k - t * decay) / (1.0 - decay)
                x = min(max(hs * (t_inf - t_ambient) / full_power, 0.0), 1.0)
                duty = x if pwm_power > 0.5 else math.sqrt(x)
            cap = math.floor(duty * levels + 1e-9) / levels  # rounding never lands above the cap
            asked = out[w, j]
            over = asked > cap  # False for a NaN
            sent = cap if over else asked
            applied = 0.0 if math.isnan(sent) else np.rint(min(max(sent, 0.0), 1.0) * levels) / levels
            cut = 0.0
            if over:
                acted = 1.0
                cut = max(min(max(asked, 0.0), 1.0) - applied, 0.0)
            out[2 + w, j], out[4 + w, j], out[6 + w, j], out[8 + w, j] = cap, sent, applied, cut
        out[10, j] = acted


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
