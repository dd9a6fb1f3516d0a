"""The parameter set: Tables 1-2 of Zhu et al. (2024) with the source of every value.

The parameter set is what a user edits, so its fields are in the units of the
paper's tables, with the unit in the name (``length_mm``, ``austenite_start_c``).
Physics code never reads these fields directly: it takes the SI values from
:meth:`JointParams.si` (metres, pascals, kelvin, kilograms, seconds).

A TOML file overrides any subset::

    [wire]
    length_mm = 100
    [joint]
    r2_mm = 10.2

Unknown sections or keys, wrong types and physically impossible values are
rejected with a :class:`ParamError` whose one-line message names the key.
"""
from __future__ import annotations

import dataclasses
import math
import reprlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ZERO_C_K = 273.15
# A control tick runs this many physics steps at most: one compiled call per tick stays short
# (~45 ms at ~4.5 us a step), so a run answers Ctrl-C and SIGTERM within a tick at any setting.
MAX_STEPS_PER_TICK = 10_000
GUARD_CONV_MARGIN = 0.8  # control.guard_conv_margin's default (its source text says why)
_show = reprlib.Repr()
_show.maxlevel, _show.maxstring, _show.maxother = 3, 60, 60


class ParamError(ValueError):
    """A parameter file or override is wrong; the message is one line naming the key."""


def _p(default: Any, source: str, check: str = "", choices: tuple = (), bounds: tuple | None = None) -> Any:
    """A parameter field: default value, where it comes from, a validity check and physical bounds.

    ``check`` is one of "", ">0", ">=0", "0..1", "int>=1". ``bounds`` (lo, hi) is the range,
    inclusive, that a real joint of this kind can have (shown by ``smajoint params``); a value
    outside it is refused before any run, because the model is not built for it (1e300 mm wires,
    2000-bit ADCs and 1e-12 s time steps give NaN, overflow or runs that never end).
    """
    return field(default=default, metadata={"source": source, "check": check, "choices": choices,
                                            "bounds": bounds})


@dataclass(frozen=True)
class WireParams:
    """One SMA wire (Table 2 unless stated) and how a side's wires are connected."""

    young_austenite_gpa: float = _p(78.0, "Table 2 (E_A)", ">0", bounds=(1.0, 500.0))
    young_martensite_gpa: float = _p(23.0, "Table 2 (E_M)", ">0", bounds=(1.0, 500.0))
    max_recoverable_strain: float = _p(0.02, "Table 2 (eps_L)", "0..1", bounds=(1e-4, 0.1))
    wires_per_side: int = _p(2, "Table 2 (n)", "int>=1", bounds=(1, 100))
    diameter_mm: float = _p(0.31, "Table 1, Table 2 (d)", ">0", bounds=(0.01, 5.0))
    length_mm: float = _p(80.0, "Table 1, Table 2 (l)", ">0", bounds=(5.0, 2000.0))
    austenite_start_c: float = _p(80.0, "Table 2 (A_s)", bounds=(-100.0, 300.0))
    austenite_finish_c: float = _p(98.0, "Table 2 (A_f)", bounds=(-100.0, 300.0))
    martensite_start_c: float = _p(78.0, "Table 2 (M_s)", bounds=(-100.0, 300.0))
    martensite_finish_c: float = _p(60.0, "Table 2 (M_f)", bounds=(-100.0, 300.0))
    stress_coeff_austenite_mpa_per_c: float = _p(15.0, "Table 2 (C_A)", ">0", bounds=(0.1, 100.0))
    stress_coeff_martensite_mpa_per_c: float = _p(15.0, "Table 2 (C_M)", ">0", bounds=(0.1, 100.0))
    density_kg_m3: float = _p(6450.0, "Table 2 (rho)", ">0", bounds=(1000.0, 25000.0))
    specific_heat_j_per_kg_c: float = _p(837.0, "Table 2 (c_p)", ">0", bounds=(100.0, 5000.0))
    resistance_ohm_per_m: float = _p(12.2, "Table 2 (R_0)", ">0", bounds=(0.01, 10000.0))
    damping_n_s_per_m: float = _p(2.0, "Table 2 (b_1, b_2); unit not printed, N s/m from Eq. 14", ">=0", bounds=(0.0, 1000.0))
    wiring: str = _p(
        "series",
        "assumption from Section 2: the wires are soldered only at PCB 2/4 and merely fixed at "
        "PCB 1/3, so one wire loops through PCB 1 and the two strands carry the same current",
        choices=("series", "parallel"),
    )
    prestress_mpa: float = _p(50.0, "assumption: not given in the paper (set by the adjustment units)", ">=0", bounds=(0.0, 1000.0))
    initial_strain: float = _p(0.02, "Eq. 12: both wires sit at eps_L when theta = 0", ">=0", bounds=(0.0, 0.1))
    transformation_shift_c: float = _p(
        0.0,
        "identification parameter: added to all four of A_s, A_f, M_s, M_f (a wire batch's own "
        "transformation temperatures); 0 = Table 2", bounds=(-50.0, 50.0))


@dataclass(frozen=True)
class ThermalParams:
    """Convection h = h0 + h2 T^2 (Eq. 9), with T in degrees Celsius."""

    h0_forced_w_m2_c: float = _p(80.0, "Table 2 (h_0); all of Section 4's runs had the fan on", ">=0", bounds=(0.0, 10000.0))
    h2_forced_w_m2_c3: float = _p(0.001, "Table 2 (h_2)", ">=0", bounds=(0.0, 1.0))
    h0_natural_w_m2_c: float = _p(
        40.0, "assumption: fan off; thin-wire natural convection, Nu ~ 0.5 at d = 0.31 mm", ">=0", bounds=(0.0, 10000.0),
    )
    h2_natural_w_m2_c3: float = _p(0.001, "assumption: same curvature as Table 2", ">=0", bounds=(0.0, 1.0))
    ambient_c: float = _p(20.0, "Table 2 (T_0)", bounds=(-100.0, 200.0))


@dataclass(frozen=True)
class PulleyParams:
    """The pulley set (Tables 1-2); the section is called [joint] in a file."""

    r1_mm: float = _p(13.2, "Table 1, Table 2 (r_1)", ">0", bounds=(1.0, 40.0))
    r2_mm: float = _p(11.2, "Table 1, Table 2 (r_2)", ">0", bounds=(0.5, 40.0))
    r3_mm: float = _p(4.2, "Table 1 (V-groove bearing radius r_3)", ">0", bounds=(0.5, 20.0))
    inertia_kg_mm2: float = _p(1.52, "Table 2 (J_1)", ">0", bounds=(0.01, 10000.0))
    movable_pulley_mass_g: float = _p(2.56, "Table 2 (m_1)", ">0", bounds=(0.01, 1000.0))
    gravity_m_s2: float = _p(9.81, "standard gravity (Eq. 14 has m_1 g)", ">=0", bounds=(0.0, 100.0))
    theta_limit_deg: float = _p(100.0, "model choice: the wrap paths stay unambiguous to about 120 deg", ">0", bounds=(1.0, 120.0))


@dataclass(frozen=True)
class DriveParams:
    """The MOSFET drive (Section 4.1, Eq. 19)."""

    supply_voltage_v: float = _p(4.5, "Section 4.1 (V_IN)", ">0", bounds=(0.1, 48.0))
    power_model: str = _p(
        "average_voltage",
        "Eq. 19: V = V_IN * duty, so P = (duty V_IN)^2 / R; 'pwm' gives P = duty V_IN^2 / R, "
        "what a switched MOSFET delivers on average",
        choices=("average_voltage", "pwm"),
    )
    pwm_levels: int = _p(255, "Arduino analogWrite: 8-bit duty", "int>=1", bounds=(1, 65535))
    efficiency: float = _p(
        1.0,
        "identification parameter: the fraction of Eq. 19's electrical power that heats the wires "
        "(MOSFET, lead and contact losses; above 1: a supply above the nominal V_IN); 1 = Eq. 19 as stated",
        ">0", bounds=(0.05, 2.0))


@dataclass(frozen=True)
class SensorParams:
    """The rotary encoder (BRT38, 0-5 V over one turn) read by the UNO's 10-bit ADC."""

    encoder_range_deg: float = _p(360.0, "Section 4.1: BRT38 analog output, 0-5 V over one turn", ">0", bounds=(1.0, 3600.0))
    encoder_zero_v: float = _p(
        2.50244140625,
        "assumption: mounted with theta = 0 at mid-scale, in the middle of count 512 "
        "(512.5 * 5 V / 1024) so that a joint at rest does not flicker between two counts",
        ">=0", bounds=(0.0, 50.0),
    )
    encoder_direction: int = _p(1, "assumption: +1 if the voltage rises with theta", choices=(1, -1))
    adc_vref_v: float = _p(5.0, "Arduino UNO: AVCC reference", ">0", bounds=(0.1, 50.0))
    adc_bits: int = _p(10, "Arduino UNO ADC (and Section 4.1: 10-bit encoder)", "int>=1", bounds=(1, 24))
    noise_v_rms: float = _p(0.0, "model choice: off by default; set to model jitter", ">=0", bounds=(0.0, 10.0))
    quantize: bool = _p(True, "model choice: False gives the exact angle")
    seed: int = _p(0, "model choice: seed of the noise generator", bounds=(0, 2**32 - 1))


@dataclass(frozen=True)
class ControlParams:
    """The discrete control loop."""

    period_s: float = _p(0.01, "assumption: the paper does not give its loop rate; 100 Hz", ">0", bounds=(1e-4, 1.0))
    actuation_delay_s: float = _p(
        0.006,
        "measured on the emulated UNO (scripts/hil_agreement.py, the firmware's pin events in simavr): a new "
        "duty reaches the PWM pin 6 ms after the ADC sample it was computed from, on every change (the "
        "21-byte SAMPLE frame 1.8 ms on the wire at 115200 baud, the host's 2 ms read margin, the 11-byte "
        "SET frame ~1 ms, the firmware's frame handling). The simulated loop holds the previous duty that "
        "long after each sample (rounded to whole physics steps); 0 = the duty acts at the sample. A real "
        "UNO adds its USB bridge's latency and up to one 490 Hz PWM period (the OCR1x double buffer)",
        ">=0", bounds=(0.0, 1.0))
    wire_limit_c: float = _p(
        120.0,
        "assumption, not from the paper: the thermal guard's limit (controllers/guard.py), above A_f plus its "
        "stress shift (~105 C at 100 MPa) and below the ~150 C over which NiTi actuator wires lose their "
        "trained stroke when held there", bounds=(20.0, 300.0))
    guard_conv_margin: float = _p(
        GUARD_CONV_MARGIN,
        "model choice: the thermal guard's observer assumes this fraction of the design model's convection "
        "(h0 and h2), so a plant that cools this much more slowly still stays below wire_limit_c "
        "(docs/controllers.md, 'The thermal guard')", ">0", bounds=(0.05, 1.0))


@dataclass(frozen=True)
class SimParams:
    """Numerical settings of the MuJoCo model."""

    timestep_s: float = _p(
        5e-4,
        "model choice from the step-size study (docs/simulation.md, scripts/step_study.py): on the slaved scheme 0.5 ms "
        "keeps the open-loop angle within 0.02 deg RMS of the full model at 10 us (1 ms: 0.045 deg) and "
        "the staircase RMSE within 0.01 deg; stable to 3.6 ms. The full scheme needs <= 0.21 ms",
        ">0", bounds=(1e-6, 1e-2),
    )
    integrator: str = _p("implicitfast", "model choice", choices=("implicitfast", "implicit", "Euler"))
    pulley_mass_scale: float = _p(
        1.0,
        "model choice: mass scaling, a speed trick of the full scheme (its stable step goes as sqrt(m_1)); "
        "the movable pulleys' inertia is multiplied by this (their weight is not); m_1 is 0.3 % of the "
        "joint's inertia (Eq. 15). The slaved scheme needs none. 1 = Table 2",
        ">0", bounds=(0.1, 1000.0),
    )
    stepping: str = _p(
        "compiled",
        "model choice: 'compiled' runs many steps per call (numba), 'python' one Python call per "
        "step; both give the same trajectory",
        choices=("compiled", "python"),
    )
    scheme: str = _p(
        "slaved",
        "model choice: 'slaved' steps the hinge alone with the movable pulleys slaved to it "
        "through MuJoCo's force-wire geometry (Eq. 11) and their inertia reflected (Eq. 15), removing the "
        "pulley's ~7.6 krad/s mode that caps 'full' at 0.21 ms; 'full' is the 3-DOF MuJoCo model with "
        "the force wires' soft equality constraints, kept as the reference (set sim.timestep_s = 0.0002)",
        choices=("slaved", "full"),
    )


@dataclass(frozen=True)
class JointParams:
    """The whole parameter set of one joint."""

    wire: WireParams = field(default_factory=WireParams)
    thermal: ThermalParams = field(default_factory=ThermalParams)
    joint: PulleyParams = field(default_factory=PulleyParams)
    drive: DriveParams = field(default_factory=DriveParams)
    sensor: SensorParams = field(default_factory=SensorParams)
    control: ControlParams = field(default_factory=ControlParams)
    sim: SimParams = field(default_factory=SimParams)

    def __post_init__(self) -> None:
        _check_relations(self)

    # --- construction -------------------------------------------------------------
    def with_overrides(self, overrides: dict[str, Any], origin: str = "override") -> JointParams:
        """A copy with ``{"section": {"key": value}}`` or ``{"section.key": value}`` applied."""
        nested: dict[str, dict[str, Any]] = {}
        for key, value in overrides.items():
            if isinstance(value, dict):
                nested.setdefault(key, {}).update(value)
            elif "." in key:
                section, name = key.split(".", 1)
                nested.setdefault(section, {})[name] = value
            else:
                raise ParamError(f"{origin}: '{key}' is not inside a section (sections: {', '.join(SECTIONS)})")
        sections = {}
        for section, values in nested.items():
            if section not in SECTIONS:
                raise ParamError(f"{origin}: unknown section [{section}] (sections: {', '.join(SECTIONS)})")
            current = getattr(self, section)
            changes = {}
            known = {f.name: f for f in dataclasses.fields(current)}
            for name, value in values.items():
                if name not in known:
                    raise ParamError(f"{origin}: unknown key '{section}.{name}'")
                changes[name] = _coerce(f"{section}.{name}", known[name], value, origin)
            sections[section] = dataclasses.replace(current, **changes)
        try:
            return dataclasses.replace(self, **sections)
        except ParamError as err:
            raise ParamError(f"{origin}: {err}") from None

    @classmethod
    def from_toml(cls, path: str | Path, base: JointParams | None = None) -> JointParams:
        from smajoint_mj.core.files import read_toml

        path = Path(path)
        data = read_toml(path, "parameter file", ParamError)
        if "preset" in data:
            preset = data.pop("preset")
            if not isinstance(preset, str) or preset not in PRESETS:
                raise ParamError(f"{path}: preset = {_show.repr(preset)} is not a preset name "
                                 f"(presets: {', '.join(PRESETS)})")
            base = PRESETS[preset]
        return (base or cls()).with_overrides(data, origin=str(path))

    def to_dict(self) -> dict[str, dict[str, Any]]:
        return {s: dataclasses.asdict(getattr(self, s)) for s in SECTIONS}

    # --- SI view for the physics ------------------------------------------------------
    def si(self) -> SiParams:
        return SiParams.from_params(self)


SECTIONS = ("wire", "thermal", "joint", "drive", "sensor", "control", "sim")


def _coerce(key: str, f: dataclasses.Field, value: Any, origin: str) -> Any:
    want = f.type if isinstance(f.type, type) else {"float": float, "int": int, "str": str, "bool": bool}[f.type]
    if want is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if want is bool and not isinstance(value, bool):
        raise ParamError(f"{origin}: '{key}' must be true or false, got {_show.repr(value)}")
    if want is not bool and (isinstance(value, bool) or not isinstance(value, want)):
        raise ParamError(f"{origin}: '{key}' must be a {want.__name__}, got {_show.repr(value)}")
    try:
        _check_value(key, f, value)
    except ParamError as err:
        raise ParamError(f"{origin}: {err}") from None
    return value


def _check_value(key: str, f: dataclasses.Field, value: Any) -> None:
    check, choices, bounds = f.metadata["check"], f.metadata["choices"], f.metadata["bounds"]
    if choices and value not in choices:
        raise ParamError(f"'{key}' = {value!r} must be one of {', '.join(map(repr, choices))}")
    if isinstance(value, float) and not math.isfinite(value):
        raise ParamError(f"'{key}' = {value!r} must be a finite number")
    if check == ">0" and not value > 0:
        raise ParamError(f"'{key}' = {value!r} must be > 0")
    if check == ">=0" and not value >= 0:
        raise ParamError(f"'{key}' = {value!r} must be >= 0")
    if check == "0..1" and not 0 < value < 1:
        raise ParamError(f"'{key}' = {value!r} must be between 0 and 1")
    if check == "int>=1" and not value >= 1:
        raise ParamError(f"'{key}' = {value!r} must be >= 1")
    if bounds is not None and not bounds[0] <= value <= bounds[1]:
        raise ParamError(f"'{key}' = {value!r} is outside its physical range {bounds_text(f)}")


def bounds_text(f: dataclasses.Field) -> str:
    """The range a parameter may take, for messages and ``smajoint params``: ``[5, 2000]``."""
    if f.metadata["choices"]:
        return "{" + ", ".join(map(str, f.metadata["choices"])) + "}"
    b = f.metadata["bounds"]
    if b is None:
        return "true/false" if f.type in (bool, "bool") else ""
    def num(x):
        return str(x) if isinstance(x, int) else f"{x:g}"
    return f"[{num(b[0])}, {num(b[1])}]"


def _check_relations(p: JointParams) -> None:
    for section in SECTIONS:
        sub = getattr(p, section)
        for f in dataclasses.fields(sub):
            _check_value(f"{section}.{f.name}", f, getattr(sub, f.name))
    w, j = p.wire, p.joint
    if not w.austenite_start_c < w.austenite_finish_c:
        raise ParamError(
            f"'wire.austenite_start_c' = {w.austenite_start_c} must be below "
            f"'wire.austenite_finish_c' = {w.austenite_finish_c}"
        )
    if not w.martensite_finish_c < w.martensite_start_c:
        raise ParamError(
            f"'wire.martensite_finish_c' = {w.martensite_finish_c} must be below "
            f"'wire.martensite_start_c' = {w.martensite_start_c}"
        )
    if not j.r2_mm < j.r1_mm:
        raise ParamError(f"'joint.r2_mm' = {j.r2_mm} must be smaller than 'joint.r1_mm' = {j.r1_mm}")
    if p.sim.timestep_s > p.control.period_s:
        raise ParamError(
            f"'sim.timestep_s' = {p.sim.timestep_s} must not exceed 'control.period_s' = {p.control.period_s}"
        )
    if p.control.actuation_delay_s >= p.control.period_s:
        raise ParamError(
            f"'control.actuation_delay_s' = {p.control.actuation_delay_s:g} must be below "
            f"'control.period_s' = {p.control.period_s:g} (a duty acts before the next sample)")
    if p.control.period_s / p.sim.timestep_s > MAX_STEPS_PER_TICK * (1 + 1e-9):
        raise ParamError(
            f"'sim.timestep_s' = {p.sim.timestep_s:g} gives {p.control.period_s / p.sim.timestep_s:.3g} physics "
            f"steps per control tick ('control.period_s' = {p.control.period_s:g}); at most {MAX_STEPS_PER_TICK}")
    if p.sensor.encoder_zero_v > p.sensor.adc_vref_v:
        raise ParamError(f"'sensor.encoder_zero_v' = {p.sensor.encoder_zero_v} must not exceed "
                         f"'sensor.adc_vref_v' = {p.sensor.adc_vref_v}")
    if p.thermal.ambient_c <= -ZERO_C_K:
        raise ParamError(f"'thermal.ambient_c' = {p.thermal.ambient_c} is below absolute zero")


@dataclass(frozen=True)
class SiParams:
    """The SI values the physics uses (m, Pa, K, kg, s, ohm, W/(m^2 K))."""

    E_A: float
    E_M: float
    eps_L: float
    n_wires: int
    area: float  # one wire's cross-section, m^2
    length: float  # one wire, m
    As: float
    Af: float
    Ms: float
    Mf: float
    C_A: float  # Pa/K
    C_M: float
    mass: float  # one wire, kg
    cp: float
    resistance: float  # one wire, ohm
    surface: float  # one wire, m^2
    series: bool
    prestress: float
    initial_strain: float
    damping: float
    h0_forced: float
    h2_forced: float
    h0_natural: float
    h2_natural: float
    T_ambient: float
    r1: float
    r2: float
    r3: float
    inertia: float
    pulley_mass: float
    gravity: float
    theta_limit: float
    supply_voltage: float
    pwm_power: bool
    drive_efficiency: float = 1.0  # fraction of the electrical power that heats the wires

    @classmethod
    def from_params(cls, p: JointParams) -> SiParams:
        w, t, j, d = p.wire, p.thermal, p.joint, p.drive
        diameter = w.diameter_mm * 1e-3
        length = w.length_mm * 1e-3
        area = math.pi * diameter**2 / 4  # Section 3.1.1, A = pi d^2 / 4
        return cls(
            E_A=w.young_austenite_gpa * 1e9,
            E_M=w.young_martensite_gpa * 1e9,
            eps_L=w.max_recoverable_strain,
            n_wires=w.wires_per_side,
            area=area,
            length=length,
            As=w.austenite_start_c + w.transformation_shift_c + ZERO_C_K,
            Af=w.austenite_finish_c + w.transformation_shift_c + ZERO_C_K,
            Ms=w.martensite_start_c + w.transformation_shift_c + ZERO_C_K,
            Mf=w.martensite_finish_c + w.transformation_shift_c + ZERO_C_K,
            C_A=w.stress_coeff_austenite_mpa_per_c * 1e6,
            C_M=w.stress_coeff_martensite_mpa_per_c * 1e6,
            mass=area * length * w.density_kg_m3,  # Section 3.1.3, m = A l rho
            cp=w.specific_heat_j_per_kg_c,
            resistance=w.resistance_ohm_per_m * length,  # Section 3.1.3, R = R_0 l
            surface=math.pi * diameter * length,  # Section 3.1.3, S = pi d l
            series=w.wiring == "series",
            prestress=w.prestress_mpa * 1e6,
            initial_strain=w.initial_strain,
            damping=w.damping_n_s_per_m,
            h0_forced=t.h0_forced_w_m2_c,
            h2_forced=t.h2_forced_w_m2_c3,
            h0_natural=t.h0_natural_w_m2_c,
            h2_natural=t.h2_natural_w_m2_c3,
            T_ambient=t.ambient_c + ZERO_C_K,
            r1=j.r1_mm * 1e-3,
            r2=j.r2_mm * 1e-3,
            r3=j.r3_mm * 1e-3,
            inertia=j.inertia_kg_mm2 * 1e-6,
            pulley_mass=j.movable_pulley_mass_g * 1e-3,
            gravity=j.gravity_m_s2,
            theta_limit=math.radians(j.theta_limit_deg),
            supply_voltage=d.supply_voltage_v,
            pwm_power=d.power_model == "pwm",
            drive_efficiency=d.efficiency,
        )


def source_table(p: JointParams | None = None) -> list[tuple[str, Any, str]]:
    """(key, value, source) for every parameter: for docs and ``smajoint params``."""
    return [(key, value, source) for key, value, _, source in param_table(p)]


def param_table(p: JointParams | None = None) -> list[tuple[str, Any, str, str]]:
    """(key, value, range, source) for every parameter (the range as :func:`bounds_text` gives it)."""
    p = p or JointParams()
    rows = []
    for section in SECTIONS:
        sub = getattr(p, section)
        for f in dataclasses.fields(sub):
            rows.append((f"{section}.{f.name}", getattr(sub, f.name), bounds_text(f), f.metadata["source"]))
    return rows


# Named parameter sets. "table2" is the paper taken literally; every other set says
# what it changes and why, beside it, never instead of it.
PRESETS: dict[str, JointParams] = {
    "table2": JointParams(),
    "fig8": JointParams(wire=WireParams(max_recoverable_strain=0.0098)),
    "fast": JointParams(sim=SimParams(timestep_s=1e-3)),
    "full": JointParams(sim=SimParams(scheme="full", timestep_s=2e-4)),
}
PRESET_NOTES: dict[str, str] = {
    "table2": "Table 1-2 taken literally (the default)",
    "fast": (
        "Table 1-2 with dt = 1 ms instead of 0.5 ms: half the physics steps (for long sweeps); open-loop "
        "angle within 0.05 deg RMS of the full model at dt = 10 us (scripts/step_study.py)"
    ),
    "full": (
        "Table 1-2 on the full 3-DOF MuJoCo model (the movable pulleys on their slides, held by the force "
        "wires' soft equality constraints) at 0.2 ms: the reference the slaved default is checked against"
    ),
    "fig8": (
        "eps_L = 0.0098 instead of Table 2's 0.02, fitted so that the open-loop peak is Fig. 8's "
        "~30 deg (the settled angle is linear in eps_L: 0.02 * 30 / 61.0). With it the joint can "
        "no longer reach the +-30 deg of Fig. 10-11: Table 2 cannot match Fig. 8 and Fig. 10-11 at once"
    ),
}


# Named sets fitted by `smajoint identify` ship as TOML files beside this module: each is a
# fitted set with its source, kept next to the literal one, never instead of it.
PRESET_DIR = Path(__file__).with_name("presets")
PRESET_FILES = {
    "paper-fit": (
        "fitted by `smajoint identify --targets paper` to the paper's reported numbers (Fig. 8-11) as a "
        "weighted objective; the residual of every number is in docs/identification.md"
    ),
}
for _name, _note in PRESET_FILES.items():
    if (PRESET_DIR / f"{_name}.toml").exists():
        PRESETS[_name] = JointParams.from_toml(PRESET_DIR / f"{_name}.toml")
        PRESET_NOTES[_name] = _note
