"""Controllers that run in the firmware (``hil --onboard [--controller NAME]``): what the board is sent.

The UNO runs one of three laws at its 10 ms sample period, on the angle it reads itself, with
no host in the loop (hardware/firmware/smajoint_fw.ino, "on-board control"), each a float32 copy
of the host's class:

* ``pi`` (MODE 1): :class:`controllers.pi.AntagonisticPI`, the paper's PI per side (Eq. 16-19);
* ``signed-pi`` (MODE 2): :class:`controllers.pi.DifferentialPI`;
* ``safe-bias-pi`` (MODE 3): :class:`controllers.cascade.SafeBiasPI`: the wire-model observer
  (:mod:`smajoint_mj.core.sma`, Eq. 4-9), the heat-law inverse, the safe bias and the window
  bound, over the signed PI;

and under any of them the thermal guard (:class:`controllers.guard.ThermalGuard`: the pessimistic
heat law, the cap to the largest 8-bit level that stays below the limit), when the run has one.

A program is made from the host's own controller object (:func:`program`), so the gains, the
design model and the guard the board runs are exactly the ones the same command would run on the
PC: the registry checked the gains against its bounds when it made the object. The board checks
every value again against :data:`PARAMS` (a NaN, an infinity, a value outside the range: ERROR
BAD_VALUE), so a host that skips the registry still cannot send nonsense. The firmware's table of
indices and bounds, ``hardware/firmware/onboard_params.h``, is generated from :data:`PARAMS` by
``python -m hardware.onboard > hardware/firmware/onboard_params.h`` (a test holds the two equal).

On the wire (hardware/PROTOCOL.md): PI_CONFIG carries kP, kI, kC and the calibration, one
PARAM frame per value (index u8, f32), then MODE selects the law; the board refuses a MODE whose
values were not all sent in this session.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from controllers.cascade import SafeBiasPI
from controllers.pi import AntagonisticPI, DifferentialPI
from controllers.registry import CONTROLLERS
from smajoint_mj.core.params import ZERO_C_K, ControlParams

# The firmware's timing of an on-board law (smajoint_fw.ino; tests/test_hw_onboard.py holds them equal):
# its duties act ACTUATION_DELAY_MS after their sample, every tick alike (the PC's latency, which the
# twin models as control.actuation_delay_s); a computation longer than CTRL_BUDGET_US (half the
# period) counts as a tick overrun.
ACTUATION_DELAY_MS = 6
CTRL_BUDGET_US = 5000


class OnboardError(ValueError):
    """A controller the board cannot run; one line for the user."""


@dataclass(frozen=True)
class Param:
    name: str  # the firmware's P_<NAME>
    lo: float
    hi: float
    doc: str


def _gain(name: str, key: str, doc: str, offset: float = 0.0) -> Param:
    g = CONTROLLERS["safe-bias-pi"].gains[key]
    return Param(name, g.lo + offset, g.hi + offset, doc + " (bounds: the registry's)")


def _control(name: str, key: str, doc: str, offset: float = 0.0) -> Param:
    lo, hi = next(f for f in dataclasses.fields(ControlParams) if f.name == key).metadata["bounds"]
    return Param(name, lo + offset, hi + offset, doc + " (bounds: [control] " + key + ")")


# Index = position. The design model's constants are those of smajoint_mj.core.sma.WireConstants
# (SI); their bounds only refuse garbage (a real NiTi wire is well inside each).
PARAMS: tuple[Param, ...] = (
    _gain("KFF", "kff", "signed PI: feed-forward of the reference's rate, duty per deg/s"),
    _gain("MARGIN_K", "margin_k", "safe-bias-pi: bias below the stress-shifted A_s, K"),
    _gain("CONV_MARGIN", "conv_margin", "safe-bias-pi: the lowest convection the bias is safe on, share"),
    _gain("T_MAX_K", "t_max_c", "safe-bias-pi: no bias above this, K", ZERO_C_K),
    _gain("PREHEAT_DEG", "preheat_deg", "safe-bias-pi: full bias within this of 0, deg"),
    _gain("WINDOW_RATE_KPS", "window_rate_kps", "safe-bias-pi: fastest heating in the window, K/s (0: none)"),
    _gain("WINDOW_GAIN", "window_gain", "safe-bias-pi: window heating per degree of error, K/(s deg)"),
    _control("GUARD_LIMIT_K", "wire_limit_c", "guard: the wire temperature limit, K", ZERO_C_K),
    _control("GUARD_CONV_MARGIN", "guard_conv_margin", "guard: its observer's share of the convection"),
    Param("E_A", 1e9, 1e12, "austenite modulus, Pa"),
    Param("E_M", 1e9, 1e12, "martensite modulus, Pa"),
    Param("EPS_L", 1e-4, 0.2, "maximum recoverable strain"),
    Param("AS", 173.0, 573.0, "austenite start, K"),
    Param("AF", 173.0, 573.0, "austenite finish, K"),
    Param("MS", 173.0, 573.0, "martensite start, K"),
    Param("MF", 173.0, 573.0, "martensite finish, K"),
    Param("C_A", 1e4, 1e9, "stress influence on A, Pa/K"),
    Param("C_M", 1e4, 1e9, "stress influence on M, Pa/K"),
    Param("HEAT_CAP", 1e-8, 1.0, "one wire's m c_p, J/K"),
    Param("FULL_POWER", 1e-4, 1e3, "one wire's power at duty 1, W"),
    Param("SURFACE", 1e-9, 1e-2, "one wire's surface, m^2"),
    Param("H0_FORCED", 0.0, 1e4, "convection h0, fan on, W/(m^2 K)"),
    Param("H2_FORCED", 0.0, 10.0, "convection h2, fan on, W/(m^2 K^3)"),
    Param("H0_NATURAL", 0.0, 1e4, "convection h0, fan off, W/(m^2 K)"),
    Param("H2_NATURAL", 0.0, 10.0, "convection h2, fan off, W/(m^2 K^3)"),
    Param("T_AMB", 223.0, 373.0, "ambient, K"),
    Param("PWM_POWER", 0.0, 1.0, "1: P = duty P_full, 0: P = duty^2 P_full (Eq. 19)"),
    Param("PRESTRESS", 0.0, 1e9, "the wires' pre-stress, Pa"),
    Param("STRAIN0", 0.0, 0.2, "the wires' strain at theta = 0"),
    Param("STRAIN_PER_RAD", 0.0, 1.0, "strain change per radian, (r1 - r2) / 2 l (Eq. 10-12)"),
)
INDEX = {p.name: i for i, p in enumerate(PARAMS)}
MODES = {"pi": 1, "signed-pi": 2, "safe-bias-pi": 3}
_MODEL = [p.name for p in PARAMS[INDEX["E_A"]:]]
_HEAT = ["HEAT_CAP", "FULL_POWER", "SURFACE", "H0_FORCED", "H2_FORCED", "H0_NATURAL", "H2_NATURAL", "T_AMB",
         "PWM_POWER"]
# the values each law needs (the board refuses its MODE until all were sent); the guard needs its own
REQUIRED = {1: [], 2: ["KFF"], 3: [p.name for p in PARAMS[:INDEX["GUARD_LIMIT_K"]]] + _MODEL}
GUARD_REQUIRED = ["GUARD_LIMIT_K", "GUARD_CONV_MARGIN"] + _HEAT


@dataclass(frozen=True)
class OnboardProgram:
    """What a session sends before the board runs its law: PI_CONFIG's gains, the PARAM values, MODE."""

    law: str
    kp: float
    ki: float
    kc: float
    values: tuple[tuple[int, float], ...] = ()
    guard: bool = False

    @property
    def mode(self) -> int:
        return MODES[self.law]

    def value(self, name: str) -> float | None:
        """The value sent as PARAMS[``name``], or None."""
        return dict(self.values).get(INDEX[name])

    @property
    def guard_limit_c(self) -> float | None:
        v = self.value("GUARD_LIMIT_K")
        return None if v is None else v - ZERO_C_K

    @property
    def guard_conv_margin(self) -> float | None:
        return self.value("GUARD_CONV_MARGIN")


def _design(si) -> dict[str, float]:
    from smajoint_mj.core.power import wire_power

    return {"E_A": si.E_A, "E_M": si.E_M, "EPS_L": si.eps_L, "AS": si.As, "AF": si.Af, "MS": si.Ms, "MF": si.Mf,
            "C_A": si.C_A, "C_M": si.C_M, "HEAT_CAP": si.mass * si.cp,
            "FULL_POWER": float(wire_power(1.0, si)) / si.n_wires, "SURFACE": si.surface,
            "H0_FORCED": si.h0_forced, "H2_FORCED": si.h2_forced, "H0_NATURAL": si.h0_natural,
            "H2_NATURAL": si.h2_natural, "T_AMB": si.T_ambient, "PWM_POWER": float(si.pwm_power),
            "PRESTRESS": si.prestress, "STRAIN0": si.initial_strain,
            "STRAIN_PER_RAD": 0.5 * (si.r1 - si.r2) / si.length}


def program(controller, guard=None, name: str | None = None) -> OnboardProgram:
    """The program that makes the board run ``controller`` (a host controller object; ``name``: its
    registry name, for messages) under ``guard`` (a :class:`~controllers.guard.ThermalGuard`, or
    None/False: no guard)."""
    values: dict[str, float] = {}
    if isinstance(controller, SafeBiasPI):
        law, pi = "safe-bias-pi", controller.pi
        values.update(KFF=pi.kff, MARGIN_K=controller.margin, CONV_MARGIN=controller.conv_margin,
                      T_MAX_K=controller.t_max, PREHEAT_DEG=controller.preheat,
                      WINDOW_RATE_KPS=controller.window_rate, WINDOW_GAIN=controller.window_gain)
        values.update(_design(controller.si))
        gains = (pi.kp, pi.ki, pi.kc)
    elif isinstance(controller, DifferentialPI):
        law = "signed-pi"
        values["KFF"] = controller.kff
        gains = (controller.kp, controller.ki, controller.kc)
    elif isinstance(controller, AntagonisticPI):
        law = "pi"
        left, right = controller.left, controller.right
        if (left.kp, left.ki, left.kc) != (right.kp, right.ki, right.kc):
            raise OnboardError("--onboard: the board's PI has one set of gains for both sides")
        gains = (left.kp, left.ki, left.kc)
    else:
        what = f"'{name}'" if name else type(controller).__name__
        raise OnboardError(f"--onboard runs {', '.join(MODES)} on the board; {what} runs on the PC only")
    if guard:
        # the guard's design model: its pessimistic one with the convection scaled back (the board
        # scales it by GUARD_CONV_MARGIN itself, so one set of heat constants serves both laws)
        heat = {k: v for k, v in _design(guard.models[0].si()).items() if k in _HEAT}
        for k in ("H0_FORCED", "H2_FORCED", "H0_NATURAL", "H2_NATURAL"):
            heat[k] /= guard.conv_margin
        for k, v in heat.items():
            if k in values and not math.isclose(values[k], v, rel_tol=1e-9, abs_tol=1e-12):
                raise OnboardError(f"--onboard: the guard's design model and the controller's differ "
                                   f"({k.lower()}: {v:g} against {values[k]:g}); the board holds one")
            values[k] = v
        values.update(GUARD_LIMIT_K=guard.limit_k, GUARD_CONV_MARGIN=guard.conv_margin)
    out = []
    for name, v in values.items():
        v = float(v)
        p = PARAMS[INDEX[name]]
        if not (math.isfinite(v) and p.lo <= v <= p.hi):
            raise OnboardError(f"--onboard: {name.lower()} = {v:g} is outside what the board takes [{p.lo:g}, {p.hi:g}]")
        out.append((INDEX[name], v))
    kp, ki, kc = (float(g) for g in gains)
    return OnboardProgram(law, kp, ki, kc, tuple(out), guard=bool(guard))


def _mask(names: list[str]) -> str:
    bits = 0
    for n in names:
        bits |= 1 << INDEX[n]
    return f"0x{bits:08X}UL"


def _c_float(v: float) -> str:
    return f"{v:.9g}f" if ("e" in f"{v:.9g}" or "." in f"{v:.9g}") else f"{v:.9g}.0f"


def c_header() -> str:
    """hardware/firmware/onboard_params.h: the indices, bounds and masks of :data:`PARAMS`."""
    pi = CONTROLLERS["pi"].gains
    lines = ["// Generated by `python -m hardware.onboard` from hardware/onboard.py: do not edit.",
             "// The on-board controllers' PARAM indices, the bounds the board checks each value against,",
             "// and which values each law (MODE) and the guard need.",
             "#pragma once", "#include <avr/pgmspace.h>", "",
             f"static const uint8_t N_PARAMS = {len(PARAMS)};",
             "enum : uint8_t {"]
    lines += [f"  P_{p.name} = {i},  // {p.doc}" for i, p in enumerate(PARAMS)]
    lines += ["};", "static const float PARAM_BOUNDS[N_PARAMS][2] PROGMEM = {"]
    lines += [f"  {{{_c_float(p.lo)}, {_c_float(p.hi)}}},  // {p.name}" for p in PARAMS]
    lines += ["};",
              "// PI_CONFIG's gains (the registry's bounds, the same for pi, signed-pi and safe-bias-pi)",
              f"static const float KP_MAX = {_c_float(pi['kp'].hi)}, KI_MAX = {_c_float(pi['ki'].hi)}, "
              f"KC_MAX = {_c_float(pi['kc'].hi)};",
              f"static const uint32_t REQUIRED_MASK[4] = {{0, {_mask(REQUIRED[1])}, {_mask(REQUIRED[2])}, "
              f"{_mask(REQUIRED[3])}}};",
              f"static const uint32_t GUARD_MASK = {_mask(GUARD_REQUIRED)};", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    print(c_header(), end="")
