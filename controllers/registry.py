"""The controller registry: every controller a command can run, by name, with its parameters.

``--controller NAME`` and ``--controller-params FILE.toml`` on every closed-loop command read it;
``smajoint controllers`` lists it. A controller is added with one :class:`ControllerSpec` entry.
Each parameter has a default and physical bounds; a file with an unknown or out-of-range value is
refused with one line naming it (:class:`ControllerParamError`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

from .open_loop import OpenLoopPulse
from .pi import AntagonisticPI


class ControllerParamError(ValueError):
    """A wrong controller name or parameter; its message is one line for the user."""


@dataclass(frozen=True)
class Gain:
    default: float
    lo: float
    hi: float
    unit: str = ""
    doc: str = ""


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
            if not (math.isfinite(v) and g.lo <= v <= g.hi):
                raise ControllerParamError(f"{where}'{k}' = {v!r} is outside [{g.lo:g}, {g.hi:g}]")
            out[k] = float(v)
        return out


def _make_pi(params=None, kp: float = 0.3, ki: float = 0.1, kc: float = math.nan) -> AntagonisticPI:
    return AntagonisticPI(kp, ki, None if math.isnan(kc) else kc)


def _make_pulse(params=None, on_time_s: float = 2.0, duty: float = 1.0, side: float = 0.0) -> OpenLoopPulse:
    return OpenLoopPulse(on_time_s=on_time_s, duty=duty, side="left" if side == 0 else "right")


CONTROLLERS: dict[str, ControllerSpec] = {}


def register(spec: ControllerSpec) -> ControllerSpec:
    if spec.name in CONTROLLERS:
        raise ValueError(f"controller '{spec.name}' is already registered")
    CONTROLLERS[spec.name] = spec
    return spec


register(ControllerSpec(
    "pi", "the paper's PI per side with back-calculation anti-windup (Section 3.3, Eq. 16-19)", _make_pi,
    {"kp": Gain(0.3, 0.0, 100.0, "1/deg", "proportional gain"),
     "ki": Gain(0.1, 0.0, 100.0, "1/(deg s)", "integral gain"),
     "kc": Gain(math.nan, 0.0, 1e4, "1/s", "back-calculation gain (default kI / kP)")}))
register(ControllerSpec(
    "pulse", "open loop: one side at a fixed duty for a while, then off (Section 4.2)", _make_pulse,
    {"on_time_s": Gain(2.0, 0.0, 60.0, "s"), "duty": Gain(1.0, 0.0, 1.0),
     "side": Gain(0.0, 0.0, 1.0, "", "0 = left, 1 = right")}, closed_loop=False))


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
    import tomllib

    from smajoint_mj.userfile import read_text

    text = read_text(path, "controller parameter file", ControllerParamError)  # one line: FIFO, not UTF-8...
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ControllerParamError(f"{path}: not a TOML file ({str(err).splitlines()[0]})") from None
    except RecursionError:
        raise ControllerParamError(f"{path}: not a controller parameter file (nested too deeply)") from None
    if isinstance(data.get("controller"), dict):  # [controller] table, as `smajoint tune` writes it
        data = {k: v for k, v in data["controller"].items() if k != "name"}
    return data
