"""A fault schedule: what goes wrong with the joint, and when (for testing the shadow twin without a board).

Each fault is a change of one of the joint's parameters, or an offset of its sensor, from a time
on (linearly over ``over_s`` where a ramp makes sense). Four kinds:

=========  =================================================  =======================================
kind       what changes                                       its keys (besides ``at_s``)
=========  =================================================  =======================================
fan        the fan stops: forced convection falls to          --
           natural (``thermal.h0/h2_natural``) on both sides
strain     the recoverable strain eps_L (Table 2) drops by    ``drop_percent``, ``over_s``, ``side``
           ``drop_percent`` % over ``over_s`` (fatigue)
slack      one side's bundle gets ``slack_mm`` longer (a      ``side`` (left/right), ``slack_mm``,
           slipped crimp): its strain drops by slack / l      ``over_s``
encoder    the encoder reads ``offset_counts`` ADC counts     ``offset_counts``
           more (it shifted on its shaft)
=========  =================================================  =======================================

A schedule comes from a TOML file (``--faults FILE.toml``, one ``[[fault]]`` table each) or from
``--fault KIND,KEY=VALUE,...`` options, with the same keys (docs/faults.md). This module only reads
and describes; :mod:`smajoint_mj.sim.faults` applies a schedule to a simulated joint.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

KINDS = ("fan", "strain", "slack", "encoder")
SIDES = ("left", "right", "both")
# key: (kinds that take it, default); every fault takes at_s
KEYS: dict[str, tuple[tuple[str, ...], object]] = {
    "at_s": (KINDS, None),
    "over_s": (("strain", "slack"), 0.0),
    "side": (("strain", "slack"), "both"),
    "drop_percent": (("strain",), 10.0),
    "slack_mm": (("slack",), 1.0),
    "offset_counts": (("encoder",), 3),
}


class FaultError(ValueError):
    """A fault schedule that cannot be read; the message is one line naming the fault."""


@dataclass(frozen=True)
class Fault:
    kind: str
    at_s: float
    over_s: float = 0.0
    side: str = "both"
    drop_percent: float = 0.0
    slack_mm: float = 0.0
    offset_counts: int = 0

    def progress(self, t: float) -> float:
        """How far the fault has gone at time ``t``: 0 before ``at_s``, 1 from ``at_s + over_s`` on."""
        if t < self.at_s:
            return 0.0
        if self.over_s <= 0:
            return 1.0
        return min((t - self.at_s) / self.over_s, 1.0)

    def sides(self) -> tuple[int, ...]:
        """The bundles it acts on (0 left, 1 right)."""
        return {"left": (0,), "right": (1,), "both": (0, 1)}[self.side]

    def describe(self) -> str:
        ramp = f" over {self.over_s:g} s" if self.over_s > 0 else ""
        what = {
            "fan": "the fan stops",
            "strain": f"eps_L drops {self.drop_percent:g} % ({self.side}){ramp}",
            "slack": f"the {self.side} bundle goes {self.slack_mm:g} mm slack{ramp}",
            "encoder": f"the encoder reads {self.offset_counts:+d} counts",
        }[self.kind]
        return f"{what} at t = {self.at_s:g} s"


@dataclass(frozen=True)
class FaultSchedule:
    faults: tuple[Fault, ...] = field(default_factory=tuple)

    def __bool__(self) -> bool:
        return bool(self.faults)

    def summary(self) -> list[dict]:
        """The schedule as the run's summary records it."""
        return [{"kind": f.kind, **{k: v for k, v in asdict(f).items() if f.kind in KEYS.get(k, ((),))[0]},
                 "description": f.describe()} for f in self.faults]


def make_fault(values: dict, where: str) -> Fault:
    """One fault from its keys (a TOML table or a --fault option), checked."""
    values = dict(values)
    kind = values.pop("kind", None)
    if kind not in KINDS:
        raise FaultError(f"{where}: kind must be one of {', '.join(KINDS)}, not {kind!r}")
    out: dict = {"kind": kind}
    for key, value in values.items():
        if key not in KEYS or kind not in KEYS[key][0]:
            allowed = ", ".join(k for k, (kinds, _) in KEYS.items() if kind in kinds)
            raise FaultError(f"{where}: a {kind} fault takes {allowed}; not {key!r}")
        out[key] = value
    if "at_s" not in out:
        raise FaultError(f"{where}: a fault needs at_s (when it starts, s)")
    for key, (kinds, default) in KEYS.items():
        if kind in kinds and key not in out and default is not None:
            out[key] = default
    for key in ("at_s", "over_s", "drop_percent", "slack_mm"):
        if key in out:
            v = out[key]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise FaultError(f"{where}: {key} must be a number >= 0, not {v!r}")
            out[key] = float(v)
    if kind == "strain" and not 0 < out["drop_percent"] < 100:
        raise FaultError(f"{where}: drop_percent must be in (0, 100), not {out['drop_percent']:g}")
    if kind == "slack" and out["slack_mm"] <= 0:
        raise FaultError(f"{where}: slack_mm must be > 0")
    if "side" in out and out["side"] not in SIDES:
        raise FaultError(f"{where}: side must be one of {', '.join(SIDES)}, not {out['side']!r}")
    if kind == "slack" and out["side"] == "both":
        raise FaultError(f"{where}: a slack fault is on one side: give side = left or right")
    if kind == "encoder":
        v = out["offset_counts"]
        if isinstance(v, str):
            try:
                v = float(v)
            except ValueError:
                pass
        if isinstance(v, bool) or not isinstance(v, (int, float)) or v != int(v) or v == 0 or abs(v) > 1023:
            raise FaultError(f"{where}: offset_counts must be a whole number of counts, not 0, within +-1023; "
                             f"not {out['offset_counts']!r}")
        out["offset_counts"] = int(v)
    return Fault(**out)


def parse_option(text: str) -> Fault:
    """``KIND,KEY=VALUE,...`` (a ``--fault`` option), e.g. ``strain,at_s=10,drop_percent=10,over_s=60``."""
    where = f"--fault {text}"
    kind, *items = [s.strip() for s in text.split(",")]
    values: dict = {"kind": kind}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise FaultError(f"{where}: {item!r} is not KEY=VALUE")
        key = key.strip()
        value = value.strip()
        if key == "side":
            values[key] = value
        else:
            try:
                values[key] = float(value)
            except ValueError:
                raise FaultError(f"{where}: {key} = {value!r} is not a number") from None
    return make_fault(values, where)


def read_schedule(path: str | Path) -> FaultSchedule:
    """The schedule of a TOML file: a list of ``[[fault]]`` tables."""
    from smajoint_mj.core.files import read_toml

    data = read_toml(path, "fault schedule", FaultError)
    extra = sorted(set(data) - {"fault"})
    if extra:
        raise FaultError(f"{path}: unknown table {extra[0]!r} (a schedule holds [[fault]] tables)")
    tables = data.get("fault", [])
    if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
        raise FaultError(f"{path}: 'fault' must be an array of tables ([[fault]])")
    return FaultSchedule(tuple(make_fault(t, f"{path}: fault {i + 1}") for i, t in enumerate(tables)))


def schedule_from(path: str | Path | None = None, options: list[str] | None = None) -> FaultSchedule:
    """A file's faults, then the options' (a command's --faults and --fault)."""
    faults = list(read_schedule(path).faults) if path else []
    faults += [parse_option(o) for o in options or ()]
    return FaultSchedule(tuple(sorted(faults, key=lambda f: f.at_s)))
