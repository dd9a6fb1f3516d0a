"""A run's CSV as the input of an identification: the duties that went in, the angle that came out.

Any run's CSV works (``smajoint NAME``, ``smajoint hil --emulate NAME``, ``smajoint hil --port DEV NAME``):
it needs ``time_s``, ``theta_deg``, ``duty_left``, ``duty_right``, and uses ``fan`` if present (else
the fan is taken as on, as in every experiment of Section 4). A board's log also has
``duty_left_applied`` / ``duty_right_applied``, the duties the firmware reported as applied after its
own limits (maximum duty, full-power budget, watchdog); those are what heated the wires, so they
are used, on the board's time base (see :func:`read_log`).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from smajoint_mj.core.files import read_csv, unreadable

REQUIRED = ("time_s", "theta_deg", "duty_left", "duty_right")
BOARD_FLAG_FAN = 32  # hardware/protocol.py F_FAN: the sample's flags say the fan pin is on


class LogError(ValueError):
    """A log that cannot be identified from; the message is one line naming the file."""


@dataclass
class Log:
    """One recorded run: per tick k, the angle measured at time[k] and the drive held until time[k+1]."""

    name: str
    time_s: np.ndarray
    theta_deg: np.ndarray
    duty_left: np.ndarray
    duty_right: np.ndarray
    fan: np.ndarray  # 1.0 on, 0.0 off
    source: str  # "commanded" (a simulated run: the plant quantises them) or "applied" (a board)

    def __len__(self) -> int:
        return len(self.time_s)

    @property
    def duration_s(self) -> float:
        return float(self.time_s[-1] - self.time_s[0])


def _columns(path: Path) -> dict[str, np.ndarray]:
    header, rows = read_csv(path, "run's CSV", LogError)
    missing = [c for c in REQUIRED if c not in header]
    if missing:
        raise LogError(f"{path}: missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)} "
                       f"(a run's CSV has {', '.join(REQUIRED)})")
    wanted = [c for c in (*REQUIRED, "fan", "duty_left_applied", "duty_right_applied", "board_flags")
              if c in header]
    out = {}
    for name in wanted:
        j = header.index(name)
        try:
            out[name] = np.array([float(r[j]) if j < len(r) and r[j].strip() else np.nan for r in rows])
        except ValueError as err:
            raise LogError(f"{path}: column {name} holds a value that is not a number ({unreadable(err)})") from None
    return out


def read_log(path: str | Path) -> Log:
    """The log at ``path``, checked: time strictly increasing, no NaN, some excitation."""
    path = Path(path)
    c = _columns(path)
    n = len(c["time_s"])
    if n < 10:
        raise LogError(f"{path}: {n} rows; a log needs at least 10")
    for name in (*REQUIRED, "fan"):
        if name in c and not np.isfinite(c[name]).all():
            k = int(np.nonzero(~np.isfinite(c[name]))[0][0])
            what = "NaN" if np.isnan(c[name][k]) else f"{c[name][k]:g}"
            raise LogError(f"{path}: row {k + 2} has no finite number in {name} ({what})")
    dt = np.diff(c["time_s"])
    if (dt <= 0).any():
        k = int(np.nonzero(dt <= 0)[0][0])
        raise LogError(f"{path}: time goes backwards or stands still at row {k + 3} "
                       f"({c['time_s'][k]:g} -> {c['time_s'][k + 1]:g} s)")
    source = "commanded"
    left, right, fan = c["duty_left"], c["duty_right"], c.get("fan", np.ones(n))
    applied = [c.get("duty_left_applied"), c.get("duty_right_applied")]
    if all(a is not None for a in applied) and np.isfinite(applied[0][1:]).all() and np.isfinite(applied[1][1:]).all():
        # The firmware applies a command as soon as it arrives (control.actuation_delay_s after row
        # k's sample; the replay applies it then) and reports, with each 10 ms sample, the duties on
        # its pins. So the drive of row k is what row k+1 reports, after the board's limits. The fan likewise: the
        # flags of row k+1's sample say whether its pin was on.
        left = np.append(applied[0][1:], applied[0][-1])
        right = np.append(applied[1][1:], applied[1][-1])
        source = "applied"
        if "board_flags" in c and np.isfinite(c["board_flags"]).all():
            flags = np.append(c["board_flags"][1:], c["board_flags"][-1]).astype(int)
            fan = ((flags & BOARD_FLAG_FAN) > 0).astype(float)
    for name, d in (("duty_left", left), ("duty_right", right)):
        if (d < -1e-9).any() or (d > 1 + 1e-9).any():
            raise LogError(f"{path}: {name} outside [0, 1]")
    if not ((left > 0).any() or (right > 0).any()):
        raise LogError(f"{path}: no excitation (every duty is zero): the angle cannot tell any parameter")
    return Log(f"{path.parent.name}/{path.name}", c["time_s"] - c["time_s"][0], c["theta_deg"], np.clip(left, 0, 1), np.clip(right, 0, 1),
               (fan > 0.5).astype(float), source)
