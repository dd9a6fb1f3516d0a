"""A mechanism description: which tendons of an MJCF model are SMA bundles, how they are driven,
and which joints are measured (the format is documented in docs/mechanisms.md).

A mechanism is a folder with an MJCF file and ``mechanism.toml``; no Python. The TOML file names,
for each SMA bundle, its tendon, its wires and their material, its drive channel and its fan; for
each measured joint, its sensor and the channels that drive it. Every value reuses a parameter
dataclass of :mod:`smajoint_mj.core.params` (a bundle's wire is a :class:`WireParams`, a channel a
:class:`DriveParams`, a fan a :class:`ThermalParams`, a sensor a :class:`SensorParams`), so its
checks, bounds and sources are the joint's, and its SI values come from :meth:`JointParams.si`.

This module reads and checks the file alone; :mod:`smajoint_mj.sim.mechanism` checks it against
the MJCF (a tendon or joint that does not exist) and steps it.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from smajoint_mj.core.files import read_toml
from smajoint_mj.core.params import (
    PRESETS,
    ControlParams,
    DriveParams,
    JointParams,
    ParamError,
    SensorParams,
    SiParams,
    ThermalParams,
    WireParams,
    _coerce,
)

DESCRIPTION = "mechanism.toml"
# A bundle's keys that are WireParams fields under a name of their own (the rest keep the field's name).
BUNDLE_WIRE_KEYS = {"wires": "wires_per_side", "diameter_mm": "diameter_mm", "length_mm": "length_mm",
                    "prestress_mpa": "prestress_mpa", "initial_strain": "initial_strain", "wiring": "wiring"}
BUNDLE_LINKS = ("tendon", "channel", "fan", "material")
# The material is what a wire is made of: WireParams' fields that are neither geometry, nor the
# initial state, nor the tendon's damping (the MJCF's own, like every mechanical property).
MATERIAL_KEYS = tuple(f.name for f in dataclasses.fields(WireParams)
                      if f.name not in {*BUNDLE_WIRE_KEYS.values(), "damping_n_s_per_m"})
JOINT_LINKS = ("mjcf_joint", "flexor", "extensor", "reference_span_deg", "reference_span_mm")
SLIDE_RANGE_KEY = "encoder_range_mm"  # a slide's sensor spans millimetres where a hinge's spans degrees
# The reference an experiment gives a joint spans this much (deg or mm) unless its table says:
# Section 4.3-4.4's +-30 deg (the staircase's top level, the sine's amplitude).
DEFAULT_REFERENCE_SPAN = 30.0
MAX_REFERENCE_SPAN = 3600.0
MECHANISM_KEYS = ("name", "summary", "mjcf", "timestep_s", "control_period_s", "actuation_delay_s")
SECTIONS = ("mechanism", "material", "channel", "fan", "bundle", "joint")


@dataclass(frozen=True)
class Bundle:
    """One SMA bundle: ``n`` wires on one tendon, driven by one channel, cooled by one fan.

    ``params`` is a whole parameter set whose ``wire``, ``drive`` and ``thermal`` sections are the
    bundle's (the rest are Table 2's and unused): its :meth:`~JointParams.si` is what the wire model takes."""

    name: str
    tendon: str
    channel: str
    fan: str
    material: str
    params: JointParams

    def si(self) -> SiParams:
        return self.params.si()


@dataclass(frozen=True)
class MeasuredJoint:
    """A joint with a sensor; ``flexor`` / ``extensor``: the channels that drive it positive /
    negative (a controller's ``duty_left`` / ``duty_right``), or "" for none (a spring returns it)."""

    name: str
    mjcf_joint: str
    flexor: str
    extensor: str
    sensor: SensorParams
    slide: bool  # the sensor's range was given in mm (``encoder_range_mm``): a slide joint
    reference_span: float = DEFAULT_REFERENCE_SPAN  # deg (hinge) or mm (slide): an experiment's reference
    span_key: str = "reference_span_deg"  # the key it was given as (checked against the MJCF's joint)

    @property
    def unit(self) -> str:
        """The unit the joint's position is in at the edges: "mm" for a slide, "deg" for a hinge."""
        return "mm" if self.slide else "deg"

    @property
    def one_sided(self) -> bool:
        """Driven one way only (a spring returns it): its references stay in [0, span]."""
        return not (self.flexor and self.extensor)


@dataclass(frozen=True)
class Mechanism:
    """A mechanism description, checked. ``bundles`` are in the order of ``channels`` (one bundle per
    channel): channel ``i``'s duty heats bundle ``i``."""

    name: str
    summary: str
    folder: Path
    mjcf: Path
    timestep_s: float | None  # None: the MJCF's own <option timestep>
    control: ControlParams
    channels: tuple[str, ...]
    fans: tuple[str, ...]
    bundles: tuple[Bundle, ...]
    joints: tuple[MeasuredJoint, ...]
    overrides: tuple[tuple[str, Any], ...] = ()  # the values given over the file's (a sweep's, a fit's)

    def with_overrides(self, overrides: dict[str, Any], origin: str = "override") -> Mechanism:
        """The mechanism read again with ``{"bundle.NAME.key": value, ...}`` over its file's values
        (checked as the file is; an error names ``origin`` and the key)."""
        return read_mechanism(self.folder, {**dict(self.overrides), **overrides}, origin)

    def joint_index(self, name: str) -> int:
        return [j.name for j in self.joints].index(name)

    def channel_index(self, name: str) -> int:
        return self.channels.index(name)

    def bundle_on(self, channel: str) -> Bundle:
        return self.bundles[self.channels.index(channel)]

    def joint_params(self, joint: int = 0) -> JointParams:
        """The parameter set an experiment runs a measured joint with: the mechanism's control loop,
        the joint's sensor, and its flexor's wire, drive and fan (the channel it runs open loop on)."""
        j = self.joints[joint]
        b = self.bundle_on(j.flexor or j.extensor or self.channels[0])
        return dataclasses.replace(b.params, control=self.control, sensor=j.sensor)


def models_dir(package_dir: Path = Path(__file__).resolve().parents[1]) -> Path:
    """The MJCF folder: ``models/`` beside the package in a checkout (and an editable install),
    else the copy a wheel carries as ``smajoint_mj/models/`` (the package ``smajoint_mj.models``,
    mapped onto the top-level ``models/`` by pyproject.toml's ``package-dir``)."""
    checkout = package_dir.parent / "models"
    return checkout if (checkout / "smajoint.xml").is_file() else package_dir / "models"


def shipped_mechanisms(models: Path | None = None) -> dict[str, Path]:
    """The mechanisms shipped in ``models/``: folder name -> folder, sorted by name."""
    models = models if models is not None else models_dir()
    return {p.parent.name: p.parent for p in sorted(models.glob(f"*/{DESCRIPTION}"))}


def _table(data: dict, key: str, where: str) -> dict[str, Any]:
    value = data.get(key, {})
    if not isinstance(value, dict):
        raise ParamError(f"{where}: '{key}' must be a table ([{key}] ...), got {type(value).__name__}")
    return value


def _named_tables(data: dict, section: str, where: str) -> dict[str, dict[str, Any]]:
    """``[section.NAME]`` tables, each a dict."""
    tables = _table(data, section, where)
    for name, value in tables.items():
        if not isinstance(value, dict):
            raise ParamError(f"{where}: '{section}.{name}' must be a table ([{section}.{name}]), "
                             f"got {type(value).__name__}")
    return tables


def _fields(cls, values: dict[str, Any], prefix: str, where: str, rename: dict[str, str] | None = None,
            allowed: tuple[str, ...] | None = None, base=None):
    """``base`` (or the dataclass's defaults) with ``values`` applied, each checked as
    :mod:`~smajoint_mj.core.params` checks it; an error names ``prefix.key``."""
    rename = rename or {}
    known = {f.name: f for f in dataclasses.fields(cls)}
    changes = {}
    for key, value in values.items():
        field_name = rename.get(key, key)
        if field_name not in known or (allowed is not None and key not in allowed):
            choices = ", ".join(allowed if allowed is not None else known)
            raise ParamError(f"{where}: unknown key '{prefix}.{key}' (keys: {choices})")
        changes[field_name] = _coerce(f"{prefix}.{key}", known[field_name], value, where)
    return dataclasses.replace(base if base is not None else cls(), **changes)


def _string(table: dict, key: str, prefix: str, where: str, required: bool = True) -> str:
    if key not in table:
        if required:
            raise ParamError(f"{where}: '{prefix}' has no '{key}'")
        return ""
    value = table[key]
    if not isinstance(value, str) or (required and not value):
        raise ParamError(f"{where}: '{prefix}.{key}' must be a name (a non-empty string), got {value!r}")
    return value


def _materials(data: dict, where: str) -> dict[str, WireParams]:
    """The named materials: every preset's wire (``table2`` = Table 2's NiTi), and the file's own
    ``[material.NAME]`` (Table 2's NiTi with the keys given, or a preset's with ``base = NAME``)."""
    out = {name: p.wire for name, p in PRESETS.items()}
    for name, table in _named_tables(data, "material", where).items():
        table = dict(table)
        base_name = table.pop("base", "table2")
        if base_name not in out:
            raise ParamError(f"{where}: 'material.{name}.base' = {base_name!r} is not a material "
                             f"(materials: {', '.join(out)})")
        out[name] = _fields(WireParams, table, f"material.{name}", where, allowed=MATERIAL_KEYS, base=out[base_name])
    return out


def _pick(tables: dict, name: str, key: str, what: str, where: str):
    if name not in tables:
        raise ParamError(f"{where}: '{key}' = {name!r} is not a {what} of this file ({what}s: {', '.join(tables)})")
    return tables[name]


def apply_overrides(data: dict, overrides: dict[str, Any], origin: str, where: str) -> dict:
    """``data`` (a description as read) with ``{"section.NAME.key": value}`` (``mechanism.key``
    for the head) put over it; a key must name a table the file has."""
    import copy

    data = copy.deepcopy(data)
    for key, value in overrides.items():
        parts = key.split(".")
        if parts[0] == "mechanism" and len(parts) == 2:
            data.setdefault("mechanism", {})[parts[1]] = value
            continue
        if len(parts) != 3 or parts[0] not in SECTIONS[1:]:
            raise ParamError(f"{origin}: '{key}' is not SECTION.NAME.KEY of a mechanism (sections: "
                             f"{', '.join(SECTIONS[1:])}; or mechanism.KEY)")
        section, name, field_name = parts
        tables = data.get(section, {})
        if section == "material" and name not in tables:  # a named material not in the file: a preset's
            tables = data.setdefault("material", {})
            tables[name] = {"base": name}
        if name not in tables:
            raise ParamError(f"{origin}: '{key}': {where} has no [{section}.{name}] "
                             f"({section} tables: {', '.join(tables) or 'none'})")
        tables[name][field_name] = value
    return data


def read_mechanism(folder: str | Path, overrides: dict[str, Any] | None = None,
                   origin: str = "override") -> Mechanism:
    """The mechanism in ``folder`` (its ``mechanism.toml``), checked; a :class:`ParamError` of one
    line naming the key otherwise. ``overrides`` (``{"bundle.NAME.length_mm": 250.0}``) go over the
    file's values and are checked as they are."""
    folder = Path(folder)
    path = folder / DESCRIPTION
    where = str(path)
    data = read_toml(path, "mechanism description", ParamError)
    if not overrides:
        return _read(folder, data, where, ())
    data = apply_overrides(data, overrides, origin, where)
    try:
        return _read(folder, data, where, tuple(overrides.items()))
    except ParamError as err:  # a value given over the file's: say who gave it
        raise ParamError(f"{origin}: {err}") from None


def _read(folder: Path, data: dict, where: str, overrides: tuple) -> Mechanism:
    for section in data:
        if section not in SECTIONS:
            raise ParamError(f"{where}: unknown section [{section}] (sections: {', '.join(SECTIONS)})")
    head = _table(data, "mechanism", where)
    for key in head:
        if key not in MECHANISM_KEYS:
            raise ParamError(f"{where}: unknown key 'mechanism.{key}' (keys: {', '.join(MECHANISM_KEYS)})")
    mjcf_name = _string(head, "mjcf", "mechanism", where)
    mjcf = (folder / mjcf_name).resolve()
    if not mjcf.is_file():
        raise ParamError(f"{where}: 'mechanism.mjcf' = {mjcf_name!r}: no such file beside the description")
    name = _string(head, "name", "mechanism", where, required=False) or folder.resolve().name
    summary = head.get("summary", "")
    if not isinstance(summary, str):
        raise ParamError(f"{where}: 'mechanism.summary' must be a string")
    sim_fields = {f.name: f for f in dataclasses.fields(JointParams().sim)}
    timestep = None
    if "timestep_s" in head:
        timestep = _coerce("mechanism.timestep_s", sim_fields["timestep_s"], head["timestep_s"], where)
    control = _fields(ControlParams, {k: head[k] for k in ("control_period_s", "actuation_delay_s") if k in head},
                      "mechanism", where, rename={"control_period_s": "period_s"})
    if control.actuation_delay_s >= control.period_s:
        raise ParamError(f"{where}: 'mechanism.actuation_delay_s' = {control.actuation_delay_s:g} must be below "
                         f"'mechanism.control_period_s' = {control.period_s:g}")
    if timestep is not None and timestep > control.period_s:
        raise ParamError(f"{where}: 'mechanism.timestep_s' = {timestep:g} must not exceed "
                         f"'mechanism.control_period_s' = {control.period_s:g}")

    materials = _materials(data, where)
    channels = {n: _fields(DriveParams, t, f"channel.{n}", where)
                for n, t in _named_tables(data, "channel", where).items()}
    fans = {n: _fields(ThermalParams, t, f"fan.{n}", where) for n, t in _named_tables(data, "fan", where).items()}
    bundle_tables = _named_tables(data, "bundle", where)
    if not bundle_tables:
        raise ParamError(f"{where}: no SMA bundle: add a [bundle.NAME] table with its tendon")
    if not channels:
        raise ParamError(f"{where}: no drive channel: add a [channel.NAME] table")
    bundles: dict[str, Bundle] = {}  # by channel
    for bname, table in bundle_tables.items():
        prefix = f"bundle.{bname}"
        wire_values = {k: v for k, v in table.items() if k not in BUNDLE_LINKS}
        tendon = _string(table, "tendon", prefix, where)
        channel = _string(table, "channel", prefix, where)
        drive = _pick(channels, channel, f"{prefix}.channel", "channel", where)
        if channel in bundles:
            raise ParamError(f"{where}: '{prefix}.channel' = {channel!r} is used twice (also by bundle "
                             f"'{bundles[channel].name}'); one channel drives one bundle")
        fan_name = _string(table, "fan", prefix, where, required=bool(fans)) if fans else ""
        thermal = _pick(fans, fan_name, f"{prefix}.fan", "fan", where) if fans else ThermalParams()
        material = _string(table, "material", prefix, where, required=False) or "table2"
        # a bundle may also set any material constant of its own (a fit per bundle)
        wire = _fields(WireParams, wire_values, prefix, where, rename=BUNDLE_WIRE_KEYS,
                       allowed=(*BUNDLE_WIRE_KEYS, *MATERIAL_KEYS), base=_pick(materials, material, f"{prefix}.material",
                                                                   "material", where))
        try:
            params = JointParams(wire=wire, thermal=thermal, drive=drive)
        except ParamError as err:
            raise ParamError(f"{where}: bundle '{bname}': {err}") from None
        bundles[channel] = Bundle(bname, tendon, channel, fan_name or "fan", material, params)
    unused = [c for c in channels if c not in bundles]
    if unused:
        raise ParamError(f"{where}: 'channel.{unused[0]}' drives no bundle (name it in a bundle's 'channel')")
    tendons = [b.tendon for b in bundles.values()]
    for b in bundles.values():
        if tendons.count(b.tendon) > 1:
            raise ParamError(f"{where}: 'bundle.{b.name}.tendon' = {b.tendon!r} carries two bundles; "
                             "give each bundle its own tendon")

    joints = []
    for jname, table in _named_tables(data, "joint", where).items():
        prefix = f"joint.{jname}"
        mjcf_joint = _string(table, "mjcf_joint", prefix, where)
        links = {}
        for key in ("flexor", "extensor"):
            links[key] = _string(table, key, prefix, where, required=False)
            if links[key]:
                _pick(channels, links[key], f"{prefix}.{key}", "channel", where)
        sensor_values = {k: v for k, v in table.items() if k not in JOINT_LINKS}
        slide = SLIDE_RANGE_KEY in sensor_values
        span, span_key = _reference_span(table, prefix, slide, where)
        if slide and "encoder_range_deg" in sensor_values:
            raise ParamError(f"{where}: '{prefix}' gives both 'encoder_range_deg' and '{SLIDE_RANGE_KEY}'; "
                             "a hinge's sensor spans degrees, a slide's millimetres")
        sensor = _fields(SensorParams, sensor_values, prefix, where, rename={SLIDE_RANGE_KEY: "encoder_range_deg"})
        if sensor.encoder_zero_v > sensor.adc_vref_v:
            raise ParamError(f"{where}: '{prefix}.encoder_zero_v' = {sensor.encoder_zero_v:g} must not exceed "
                             f"'{prefix}.adc_vref_v' = {sensor.adc_vref_v:g}")
        joints.append(MeasuredJoint(jname, mjcf_joint, links["flexor"], links["extensor"], sensor, slide, span, span_key))
    if not joints:
        raise ParamError(f"{where}: no measured joint: add a [joint.NAME] table with its 'mjcf_joint'")
    driven: dict[str, str] = {}
    for j in joints:
        for key in ("flexor", "extensor"):
            channel = getattr(j, key)
            if channel and channel in driven:
                raise ParamError(f"{where}: 'joint.{j.name}.{key}' = {channel!r} already drives joint "
                                 f"'{driven[channel]}'; a controller per joint needs a channel per joint")
            if channel:
                driven[channel] = j.name
    order = tuple(channels)
    return Mechanism(name=name, summary=summary, folder=folder, mjcf=mjcf, timestep_s=timestep, control=control,
                     channels=order, fans=tuple(fans) or ("fan",), bundles=tuple(bundles[c] for c in order),
                     joints=tuple(joints), overrides=overrides)


def _reference_span(table: dict, prefix: str, slide: bool, where: str) -> tuple[float, str]:
    """``reference_span_deg`` (a hinge) or ``reference_span_mm`` (a slide), checked; which of the
    two matches the joint is checked against the MJCF with the sensor's range (sim/mechanism.py)."""
    given = [k for k in ("reference_span_deg", "reference_span_mm") if k in table]
    if len(given) > 1:
        raise ParamError(f"{where}: '{prefix}' gives both 'reference_span_deg' and 'reference_span_mm'")
    key = given[0] if given else ("reference_span_mm" if slide else "reference_span_deg")
    value = table.get(key, DEFAULT_REFERENCE_SPAN)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 < value <= MAX_REFERENCE_SPAN:
        raise ParamError(f"{where}: '{prefix}.{key}' = {value!r} must be a number in (0, {MAX_REFERENCE_SPAN:g}]")
    return float(value), key
