"""The controller registry: every controller a command can run, by name, with its parameters.

``--controller NAME`` and ``--controller-params FILE.toml`` on every closed-loop command read it;
``smajoint controllers`` lists it. A controller is added with one :class:`ControllerSpec` entry.
Each parameter has a default and physical bounds; a file with an unknown or out-of-range value is
refused with one line naming it (:class:`ControllerParamError`).
"""
from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from controllers.cascade import BiasedPI, SafeBiasPI, ThermalCascade
from controllers.excitation import ExcitationProgram
from controllers.open_loop import OpenLoopPulse
from controllers.pi import AntagonisticPI, DifferentialPI, back_calculation_gain


class ControllerParamError(ValueError):
    """A wrong controller name or parameter; its message is one line for the user."""


@dataclass(frozen=True)
class Gain:
    default: float
    lo: float
    hi: float
    unit: str = ""
    doc: str = ""
    search: tuple[float, float] | None = None  # the range `smajoint tune` searches (None: not tuned)


@dataclass(frozen=True)
class ControllerSpec:
    name: str
    summary: str  # one line for `smajoint controllers`
    make: Callable[..., Any]  # make(params: JointParams | None, **gains) -> controller
    gains: Mapping[str, Gain]
    closed_loop: bool = True

    def check(self, gains: Mapping[str, Any], origin: str = "") -> dict[str, float]:
        """The full gain set: defaults, then ``gains`` (names and ranges checked)."""
        where = f"{origin}: " if origin else ""
        out = {k: g.default for k, g in self.gains.items()}
        for k, v in gains.items():
            if k not in self.gains:
                raise ControllerParamError(
                    f"{where}'{k}' is not a parameter of controller '{self.name}' (known: {', '.join(self.gains)})")
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ControllerParamError(f"{where}'{k}' must be a number, got {v!r}")
            g = self.gains[k]
            if math.isnan(v) and math.isnan(g.default):  # "not set": the controller's own rule
                continue
            if not (math.isfinite(v) and g.lo <= v <= g.hi):
                raise ControllerParamError(f"{where}'{k}' = {v!r} is outside [{g.lo:g}, {g.hi:g}]")
            out[k] = float(v)
        return out


def _make_pi(params=None, kp: float = 0.3, ki: float = 0.1, kc: float = math.nan) -> AntagonisticPI:
    if np.ndim(kp) or np.ndim(ki) or np.ndim(kc):  # one gain per batched variant (smajoint tune)
        kp, ki, kc = np.broadcast_arrays(*(np.asarray(g, float) for g in (kp, ki, kc)))
        return AntagonisticPI(kp, ki, back_calculation_gain(kp, ki, kc))
    return AntagonisticPI(kp, ki, None if math.isnan(kc) else kc)


def _make_differential_pi(params=None, kp: float = 0.8, ki: float = 0.5, kc: float = math.nan,
                          kff: float = 0.0) -> DifferentialPI:
    if np.ndim(kp) or np.ndim(ki) or np.ndim(kc) or np.ndim(kff):  # one gain per batched variant
        kp, ki, kc, kff = np.broadcast_arrays(*(np.asarray(g, float) for g in (kp, ki, kc, kff)))
        kc = back_calculation_gain(kp, ki, kc)
        return DifferentialPI(kp, ki, kc, kff)
    return DifferentialPI(kp, ki, None if math.isnan(kc) else kc, kff)


def _make_cascade(params=None, **gains) -> ThermalCascade:
    return ThermalCascade(params, **gains)


def _make_biased_pi(params=None, **gains) -> BiasedPI:
    return BiasedPI(params, **gains)


def _make_safe_bias_pi(params=None, **gains) -> SafeBiasPI:
    return SafeBiasPI(params, **gains)


def _make_pulse(params=None, on_time_s: float = 2.0, duty: float = 1.0, side: float = 0.0) -> OpenLoopPulse:
    return OpenLoopPulse(on_time_s=on_time_s, duty=duty, side="left" if side == 0 else "right")


CONTROLLERS: dict[str, ControllerSpec] = {}

# parameters several controllers share, with one meaning and one range
KC = Gain(math.nan, 0.0, 1e4, "1/s", "back-calculation gain (default kI / kP)")
MARGIN = Gain(2.0, 0.0, 30.0, "K", "bias below the stress-shifted A_s", search=(0.0, 8.0))
STRESS_COMP = Gain(0.0, 0.0, 1.0, "", "share of the observer's stress the bias follows (0: the static model's "
                   "stress at the reference)", search=(0.0, 0.6))


def register(spec: ControllerSpec) -> ControllerSpec:
    if spec.name in CONTROLLERS:
        raise ValueError(f"controller '{spec.name}' is already registered")
    CONTROLLERS[spec.name] = spec
    return spec


register(ControllerSpec(
    "pi", "the paper's PI per side with back-calculation anti-windup (Section 3.3, Eq. 16-19)", _make_pi,
    {"kp": Gain(0.3, 0.0, 100.0, "1/deg", "proportional gain", search=(0.05, 5.0)),
     "ki": Gain(0.1, 0.0, 100.0, "1/(deg s)", "integral gain", search=(0.001, 5.0)),
     "kc": Gain(math.nan, 0.0, 1e4, "1/s", "back-calculation gain (default kI / kP)")}))
register(ControllerSpec(
    "signed-pi", "one PI whose signed output heats one wire at a time: no co-contraction from two "
                 "integrators (controllers/pi.py: DifferentialPI)", _make_differential_pi,
    {"kp": Gain(0.8, 0.0, 100.0, "1/deg", "proportional gain", search=(0.05, 5.0)),
     "ki": Gain(0.5, 0.0, 100.0, "1/(deg s)", "integral gain", search=(0.001, 5.0)),
     "kc": KC,
     "kff": Gain(0.0, 0.0, 10.0, "s", "feed-forward of the reference's rate, duty per deg/s", search=(0.0, 0.1))}))
register(ControllerSpec(
    "cascade", "model-based: angle loop in kelvin over wires biased below A_s, heat-law inverse, wire-model "
               "observer on the sent duties and the measured angle (controllers/cascade.py)", _make_cascade,
    {"kp": Gain(2.0, 0.0, 100.0, "K/deg", "temperature command per degree of error", search=(0.3, 20.0)),
     "ki": Gain(5.0, 0.0, 1000.0, "K/(deg s)", "integral gain", search=(0.3, 100.0)),
     "kff": Gain(0.0, 0.0, 10.0, "K s/deg", "feed-forward of the reference's rate", search=(0.0, 1.0)),
     "margin_k": MARGIN,
     "stress_comp": STRESS_COMP,
     "ff_gain": Gain(1.0, 0.0, 3.0, "", "scale of the static-inverse feed-forward", search=(0.0, 1.5)),
     "w_max_k": Gain(30.0, 1.0, 80.0, "K", "largest temperature command above the bias"),
     "t_max_c": Gain(115.0, 40.0, 150.0, "degC", "no wire is commanded above this")}))
register(ControllerSpec(
    "bias-pi", "model-based: the paper's PI on wires held just below their stress-shifted A_s by the heat-law "
               "inverse and a wire-model observer (controllers/cascade.py)", _make_biased_pi,
    {"kp": Gain(0.8, 0.0, 100.0, "1/deg", "proportional gain", search=(0.1, 5.0)),
     "ki": Gain(0.5, 0.0, 100.0, "1/(deg s)", "integral gain", search=(0.01, 5.0)),
     "kc": KC,
     "margin_k": MARGIN,
     "stress_comp": STRESS_COMP,
     "t_max_c": Gain(115.0, 40.0, 150.0, "degC", "no wire is pushed above this")}))
register(ControllerSpec(
    "safe-bias-pi", "model-based: the signed PI on wires biased below A_s at a level that stays below A_s even "
                    "with conv_margin x the design's convection (controllers/cascade.py)", _make_safe_bias_pi,
    {"kp": Gain(0.9, 0.0, 100.0, "1/deg", "proportional gain", search=(0.1, 5.0)),
     "ki": Gain(0.6, 0.0, 100.0, "1/(deg s)", "integral gain", search=(0.01, 5.0)),
     "kc": KC,
     "kff": Gain(0.0, 0.0, 10.0, "s", "feed-forward of the reference's rate, duty per deg/s", search=(0.0, 0.1)),
     "margin_k": Gain(2.0, 0.0, 30.0, "K", "bias below the stress-shifted A_s (before the safety rule)",
                      search=(0.0, 8.0)),
     "conv_margin": Gain(0.5, 0.05, 1.0, "", "the lowest convection, as a share of the design's, on which the "
                         "bias must stay below A_s (1: trust the design model)"),
     "t_max_c": Gain(115.0, 40.0, 150.0, "degC", "no bias above this"),
     "preheat_deg": Gain(0.0, 0.0, 90.0, "deg", "the wire the reference heads for gets the full bias within this of 0"),
     "window_rate_kps": Gain(200.0, 0.0, 1000.0, "K/s", "fastest heating within 2 K of the stress-shifted A_s "
                             "(0: no bound)"),
     "window_gain": Gain(20.0, 0.0, 1000.0, "K/(s deg)", "in the window, heating at most this times |error| "
                         "(at least 20 K/s)")}))
register(ControllerSpec(
    "pulse", "open loop: one side at a fixed duty for a while, then off (Section 4.2)", _make_pulse,
    {"on_time_s": Gain(2.0, 0.0, 60.0, "s"), "duty": Gain(1.0, 0.0, 1.0),
     "side": Gain(0.0, 0.0, 1.0, "", "0 = left, 1 = right")}, closed_loop=False))


register(ControllerSpec(
    "excite", "open loop: the identification program of pulses, holds, cooling and PRBS (controllers/excitation.py)",
    lambda params=None, seed=0.0: ExcitationProgram(seed=int(seed)),
    {"seed": Gain(0.0, 0.0, 2.0**32 - 1, "", "seed of the program's order, lengths and PRBS (--seed)")},
    closed_loop=False))


def spec(name: str) -> ControllerSpec:
    try:
        return CONTROLLERS[name]
    except KeyError:
        raise ControllerParamError(f"unknown controller '{name}' (known: {', '.join(CONTROLLERS)})") from None


def make_controller(name: str, gains: Mapping[str, Any] | None = None, params=None, origin: str = ""):
    """A fresh controller ``name`` with ``gains`` over its defaults (checked)."""
    s = spec(name)
    return s.make(params, **s.check(gains or {}, origin))


def load_gains(path: Path) -> dict[str, float]:
    """A controller parameter file: a flat TOML table of numbers (``kp = 0.6``)."""
    return load_controller_file(path)[1]


def load_controller_file(path: Path) -> tuple[str | None, dict[str, float]]:
    """(the controller the file names, or None; its gains). ``smajoint tune`` writes a [controller]
    table with ``name``; a hand-written file may be a flat table of numbers."""
    from smajoint_mj.core.files import read_toml

    data = read_toml(path, "controller parameter file", ControllerParamError)  # one line: FIFO, not UTF-8...
    if isinstance(data.get("controller"), dict):  # [controller] table, as `smajoint tune` writes it
        table = data["controller"]
        name = table.get("name")
        if name is not None and not isinstance(name, str):
            raise ControllerParamError(f"{path}: 'name' must be a controller name, got {name!r}")
        return name, {k: v for k, v in table.items() if k != "name"}
    return None, data


# The gains a running controller can take without a restart (the operator page): the PI laws'
# own gains, which act on the next tick. The others shape a model's bias or observer and are set
# at the start (--controller-params).
LIVE_GAINS = ("kp", "ki", "kc", "kff")


def live_gains(name: str) -> tuple[str, ...]:
    """The gains of controller ``name`` that :func:`retune` changes in a running controller."""
    if not spec(name).closed_loop:
        return ()
    return tuple(k for k in LIVE_GAINS if k in spec(name).gains)


def retune(controller, name: str, gains: Mapping[str, float]) -> None:
    """Set ``gains`` (checked against controller ``name``'s bounds) in a running ``controller``.

    The integral keeps its value, so the duty does not jump. Unless ``kc`` is given, the
    back-calculation gain follows the new kI / kP (Section 3.3's rule)."""
    s = spec(name)
    s.check(gains)
    unknown = [k for k in gains if k not in live_gains(name)]
    if unknown:
        raise ControllerParamError(f"'{unknown[0]}' of controller '{name}' cannot be changed while it runs")
    target = getattr(controller, "pi", controller)  # the model-based laws run a PI inside
    laws = [target.left, target.right] if hasattr(target, "left") else [target]
    for law in laws:
        for k, v in gains.items():
            if k != "kc":
                setattr(law, k, float(v))
        kc = gains.get("kc", math.nan)
        law.kc = float(back_calculation_gain(law.kp, law.ki, kc))
