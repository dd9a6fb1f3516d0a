"""Identifying a mechanism (``smajoint identify --mechanism NAME LOG.csv``): its bundles' parameters
fitted per bundle to the measured joints of its runs.

A mechanism's run CSV (:func:`~smajoint_mj.experiments.mechanism.joint_columns`) has every measured
joint's position (``theta_<joint>_deg`` or ``position_<joint>_mm``) and every channel's duty
(``duty_<channel>``). The log's duties are replayed, open loop, through variants of the mechanism
stepped in one world (:class:`~smajoint_mj.sim.mechanism.MechanismSim` of variants), each joint
read through an exact sensor (no quantiser: see :mod:`~smajoint_mj.studies.identify.replay`);
the residual is every joint's position minus the measured one (deg or mm), log after log. The fit
itself is :mod:`~smajoint_mj.studies.identify.fit`'s, over keys of the description
(``bundle.NAME.max_recoverable_strain``, ``channel.NAME.efficiency`` ...): one value per bundle.
"""
from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controllers.open_loop import RecordedDuties
from smajoint_mj.core.files import read_csv, read_toml, unreadable
from smajoint_mj.core.mechanism import BUNDLE_WIRE_KEYS, DESCRIPTION, Mechanism, apply_overrides
from smajoint_mj.core.params import ParamError
from smajoint_mj.studies.identify.fit import KNOWN_BOUNDS, FitParam, Problem
from smajoint_mj.studies.identify.logs import LogError

# The default set, per bundle: what the angle of an excitation tells of each wire (as the joint's
# DEFAULT_FIT): its recoverable strain (the settled angles), its transformation temperatures (when
# the joint starts to move) and its channel's heating rate; the fan's forced convection once.
BUNDLE_FIT = ("max_recoverable_strain", "transformation_shift_c")
CHANNEL_FIT = ("efficiency",)
FAN_FIT = ("h0_forced_w_m2_c",)
_SECTION_OF = {"bundle": "wire", "material": "wire", "channel": "drive", "fan": "thermal"}


def default_fit(mech: Mechanism) -> list[str]:
    keys = [f"bundle.{b.name}.{k}" for b in mech.bundles for k in BUNDLE_FIT]
    keys += [f"channel.{c}.{k}" for c in mech.channels for k in CHANNEL_FIT]
    return keys + [f"fan.{f}.{k}" for f in mech.fans for k in FAN_FIT if f in _fans_with_tables(mech)]


def _fans_with_tables(mech: Mechanism) -> set[str]:
    data = read_toml(mech.folder / DESCRIPTION, "mechanism description", ParamError)
    return set(data.get("fan", {}))


def start_value(mech: Mechanism, key: str) -> float:
    """The value of a description's key in ``mech`` (``bundle.NAME.key`` ...), a float."""
    section, name, field_name = key.split(".")
    if section == "bundle":
        params = next((b.params for b in mech.bundles if b.name == name), None)
        field_name = BUNDLE_WIRE_KEYS.get(field_name, field_name)
    elif section == "channel":
        params = mech.bundle_on(name).params if name in mech.channels else None
    elif section == "fan":
        params = next((b.params for b in mech.bundles if b.fan == name), None)
    else:
        raise ParamError(f"--fit: '{key}': a mechanism fits bundle.NAME.KEY, channel.NAME.KEY or fan.NAME.KEY")
    if params is None:
        raise ParamError(f"--fit: '{key}': {mech.name} has no {section} '{name}'")
    value = getattr(getattr(params, _SECTION_OF[section]), field_name, None)
    if not isinstance(value, float):
        raise ParamError(f"--fit: '{key}' is not a number key of a {section} (docs/mechanisms.md)")
    return value


def parse_fit(spec: str | None, mech: Mechanism) -> list[FitParam]:
    """``KEY,KEY=LO:HI,...`` over the description (None: :func:`default_fit`), checked against ``mech``."""
    items = default_fit(mech) if not spec else [s.strip() for s in spec.split(",") if s.strip()]
    out, seen = [], set()
    for item in items:
        key, _, bounds = (s.strip() for s in item.partition("="))
        if key.count(".") != 2:
            raise ParamError(f"--fit: '{key}' is not SECTION.NAME.KEY of {mech.name}'s description")
        if key in seen:
            raise ParamError(f"--fit: '{key}' given twice")
        seen.add(key)
        x0 = start_value(mech, key)
        section, _, field_name = key.split(".")
        known = KNOWN_BOUNDS.get(f"{_SECTION_OF[section]}.{BUNDLE_WIRE_KEYS.get(field_name, field_name)}")
        if bounds:
            try:
                lo, hi = (float(v) for v in bounds.split(":"))
            except ValueError:
                raise ParamError(f"--fit: bounds of '{key}' must be LO:HI, got '{bounds}'") from None
        elif known is not None:
            lo, hi = known
        elif x0 > 0:
            lo, hi = x0 / 4, x0 * 4
        else:
            raise ParamError(f"--fit: '{key}' starts at {x0:g}: give its bounds as {key}=LO:HI")
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi and lo <= x0 <= hi):
            raise ParamError(f"--fit: bounds {lo:g}:{hi:g} of '{key}' must be finite, LO < HI, around its start {x0:g}")
        out.append(FitParam(key, x0, lo, hi))
    mech.with_overrides({p.key: p.start for p in out}, origin="--fit")  # every key is one the reader takes
    return out


@dataclass
class MechanismLog:
    """One recorded run of a mechanism: per tick, every joint's measured position and every channel's duty."""

    name: str
    time_s: np.ndarray
    positions: np.ndarray  # (ticks, joints), deg or mm
    duties: np.ndarray  # (ticks, channels)
    fan: np.ndarray

    def __len__(self) -> int:
        return len(self.time_s)

    @property
    def duration_s(self) -> float:
        return float(self.time_s[-1] - self.time_s[0])


def position_column(joint) -> str:
    return f"position_{joint.name}_mm" if joint.slide else f"theta_{joint.name}_deg"


def read_mechanism_log(path: str | Path, mech: Mechanism) -> MechanismLog:
    """A run of ``mech`` (its CSV), checked: a position column per joint, a duty per channel."""
    path = Path(path)
    header, rows = read_csv(path, "run's CSV", LogError)
    wanted = ["time_s", *(position_column(j) for j in mech.joints), *(f"duty_{c}" for c in mech.channels)]
    missing = [c for c in wanted if c not in header]
    if missing:
        raise LogError(f"{path}: missing column {missing[0]} (a run of {mech.name} has {', '.join(wanted)})")
    cols = {}
    for name in wanted + (["fan"] if "fan" in header else []):
        j = header.index(name)
        try:
            cols[name] = np.array([float(r[j]) if j < len(r) and r[j].strip() else np.nan for r in rows])
        except ValueError as err:
            raise LogError(f"{path}: column {name} holds a value that is not a number ({unreadable(err)})") from None
        if not np.isfinite(cols[name]).all():
            raise LogError(f"{path}: row {int(np.argmax(~np.isfinite(cols[name]))) + 2} has no finite number in {name}")
    t = cols["time_s"]
    if len(t) < 10 or (np.diff(t) <= 0).any():
        raise LogError(f"{path}: a log needs at least 10 rows with time increasing")
    duties = np.column_stack([cols[f"duty_{c}"] for c in mech.channels])
    if (duties < -1e-9).any() or (duties > 1 + 1e-9).any():
        raise LogError(f"{path}: a duty outside [0, 1]")
    if not (duties > 0).any():
        raise LogError(f"{path}: no excitation (every duty is zero): the positions cannot tell any parameter")
    return MechanismLog(f"{path.parent.name}/{path.name}", t - t[0],
                        np.column_stack([cols[position_column(j)] for j in mech.joints]),
                        np.clip(duties, 0, 1), (cols.get("fan", np.ones(len(t))) > 0.5).astype(float))


def _no_reference(t: float) -> float:
    return 0.0


def replay_chunk(variants: list[Mechanism], log: MechanismLog, on_tick=None) -> np.ndarray:
    """Positions (deg or mm), shape (len(variants), len(log), joints): each variant driven by the log's duties."""
    from smajoint_mj.core.sensor import Encoder
    from smajoint_mj.experiments.loop import run_loop
    from smajoint_mj.sim.mechanism import MechanismSim
    from smajoint_mj.sim.mechanism_plant import MechanismPlant

    mech = variants[0]
    n, nj = len(variants), len(mech.joints)
    plant = MechanismPlant(MechanismSim(variants))
    exact = [Encoder(dataclasses.replace(v.joints[j].sensor, quantize=False, noise_v_rms=0.0))
             for v in variants for j in range(nj)]
    plant.encoder = exact[0] if plant.single else exact
    plant.state_telemetry = False

    def per_joint(channel: str) -> np.ndarray:
        col = log.duties[:, mech.channel_index(channel)] if channel else np.zeros(len(log))
        return col

    flex = np.tile(np.column_stack([per_joint(j.flexor) for j in mech.joints]), (1, n))
    ext = np.tile(np.column_stack([per_joint(j.extensor) for j in mech.joints]), (1, n))
    if plant.single:
        flex, ext = flex[:, 0], ext[:, 0]
    rec = run_loop(plant, RecordedDuties(flex, ext, log.fan), _no_reference, log.duration_s, mech.control.period_s,
                   times=log.time_s, keep_partial=False, on_tick=on_tick)
    theta = rec["theta_deg"].reshape(len(log), n, nj)
    return np.ascontiguousarray(theta.transpose(1, 0, 2))


def _task(args):
    from smajoint_mj.core import signals

    variants, log = args
    return replay_chunk(variants, log, on_tick=lambda k, row: signals.check_stop())


def replay(variants: list[Mechanism], logs: list[MechanismLog], executor=None) -> list[np.ndarray]:
    """Every variant on every log: one array (len(variants), len(log), joints) per log, in chunks
    over the executor's workers (as :func:`~smajoint_mj.studies.identify.replay.replay`)."""
    from smajoint_mj.studies.executor import using
    from smajoint_mj.studies.identify.replay import _replay

    with using(executor, jobs=1) as ex:
        return _replay(variants, logs, ex, task=_task, join=np.concatenate)


def mechanism_problem(base: Mechanism, fit: list[FitParam], logs: list[MechanismLog], executor=None) -> Problem:
    """Residual: every joint's replayed position minus the measured one, tick by tick, log after log."""
    def evaluate(variants: list[Mechanism]):
        traces = replay(variants, logs, executor)
        residuals = [np.concatenate([(t[v] - log.positions).ravel() for t, log in zip(traces, logs)])
                     for v in range(len(variants))]
        return residuals, [[t[v] for t in traces] for v in range(len(variants))]

    return Problem(base, fit, evaluate, segments=[(log.name, log.positions.size) for log in logs])


def rms_per_log(residual: np.ndarray, logs: list[MechanismLog]) -> list[float]:
    out, i = [], 0
    for log in logs:
        r = residual[i:i + log.positions.size]
        out.append(float(np.sqrt(np.mean(r**2))))
        i += log.positions.size
    return out


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    return repr(v) if isinstance(v, float) else str(v)


def description_toml(mech: Mechanism, header: list[str]) -> str:
    """``mech``'s description with its overrides (a fit's values) written in: a mechanism.toml for a
    folder of its own (its MJCF by absolute path), usable with ``--mechanism DIR``."""
    data = read_toml(mech.folder / DESCRIPTION, "mechanism description", ParamError)
    data = apply_overrides(data, dict(mech.overrides), "fit", str(mech.folder / DESCRIPTION))
    data.setdefault("mechanism", {})["mjcf"] = str(mech.mjcf)
    lines = [f"# {h}" for h in header]
    head = data.pop("mechanism")
    lines += ["[mechanism]"] + [f"{k} = {_toml_value(v)}" for k, v in head.items()]
    for section, tables in data.items():
        for name, table in tables.items():
            lines += ["", f"[{section}.{name}]"] + [f"{k} = {_toml_value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"
