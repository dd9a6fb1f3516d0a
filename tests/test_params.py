"""The parameter set: Table 1-2 values, TOML overrides, and one-line errors naming the key."""
from __future__ import annotations

import math
import re

import pytest

from smajoint_mj.core.params import PRESETS, JointParams, ParamError, source_table


def test_table2_values_and_si_conversion(params):
    si = params.si()
    assert si.E_A == 78e9 and si.E_M == 23e9 and si.eps_L == 0.02 and si.n_wires == 2
    assert si.As == pytest.approx(80 + 273.15) and si.Mf == pytest.approx(60 + 273.15)
    assert si.C_A == 15e6
    assert si.area == pytest.approx(math.pi * 0.31e-3**2 / 4)
    assert si.resistance == pytest.approx(12.2 * 0.08)  # R = R0 l
    assert si.mass == pytest.approx(si.area * 0.08 * 6450)  # m = A l rho
    assert si.inertia == pytest.approx(1.52e-6)


def test_every_parameter_names_a_source():
    for key, _value, source in source_table():
        assert source, key


def test_toml_overrides_a_subset(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("[wire]\nlength_mm = 100\nwiring = 'parallel'\n[joint]\nr2_mm = 10.2\n")
    p = JointParams.from_toml(f)
    assert p.wire.length_mm == 100.0 and p.wire.wiring == "parallel" and p.joint.r2_mm == 10.2
    assert p.wire.diameter_mm == 0.31  # untouched


@pytest.mark.parametrize("text, needle", [
    ("[wire]\nlenght_mm = 1\n", "unknown key 'wire.lenght_mm'"),
    ("[wires]\nlength_mm = 1\n", "unknown section [wires]"),
    ("[wire]\nlength_mm = 'long'\n", "'wire.length_mm' must be a float"),
    ("[wire]\nlength_mm = -80\n", "'wire.length_mm' = -80.0 must be > 0"),
    ("[wire]\naustenite_start_c = 99\n", "'wire.austenite_start_c' = 99.0 must be below"),
    ("[wire]\nmartensite_finish_c = 90\n", "'wire.martensite_finish_c' = 90.0 must be below"),
    ("[joint]\nr2_mm = 14\n", "'joint.r2_mm' = 14.0 must be smaller"),
    ("[wire]\nwires_per_side = 0\n", "'wire.wires_per_side' = 0 must be >= 1"),
    ("[wire]\nwiring = 'star'\n", "'wire.wiring' = 'star' must be one of"),
    ("[sensor]\nquantize = 1\n", "'sensor.quantize' must be true or false"),
    ("[wire\n", "not valid TOML"),
    ("length_mm = 3\n", "'length_mm' is not inside a section"),
])
def test_bad_files_give_one_line_naming_the_problem(tmp_path, text, needle):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ParamError) as err:
        JointParams.from_toml(f)
    msg = str(err.value)
    assert needle in msg and "\n" not in msg and str(f) in msg


def test_missing_file(tmp_path):
    with pytest.raises(ParamError, match="cannot read parameter file"):
        JointParams.from_toml(tmp_path / "nope.toml")


@pytest.mark.parametrize("override, needle", [
    ({"wire.length_mm": math.inf}, "'wire.length_mm' = inf must be a finite number"),
    ({"wire.length_mm": math.nan}, "'wire.length_mm' = nan must be a finite number"),
    ({"wire.length_mm": 0.0}, "'wire.length_mm' = 0.0 must be > 0"),
    ({"wire.prestress_mpa": -1.0}, "'wire.prestress_mpa' = -1.0 must be >= 0"),
    ({"wire.max_recoverable_strain": 1.0}, "'wire.max_recoverable_strain' = 1.0 must be between 0 and 1"),
    ({"wire.max_recoverable_strain": 0.0}, "'wire.max_recoverable_strain' = 0.0 must be between 0 and 1"),
    ({"drive.pwm_levels": 0}, "'drive.pwm_levels' = 0 must be >= 1"),
    ({"drive.pwm_levels": 2.0}, "'drive.pwm_levels' must be a int, got 2.0"),
    ({"wire.length_mm": True}, "'wire.length_mm' must be a float, got True"),
    ({"sensor.encoder_direction": 0}, "'sensor.encoder_direction' = 0 must be one of 1, -1"),
    ({"sim.timestep_s": 0.02}, "'sim.timestep_s' = 0.02 is outside its physical range [1e-06, 0.01]"),
    ({"thermal.ambient_c": -300.0}, "'thermal.ambient_c' = -300.0 is outside its physical range [-100, 200]"),
    ({"length_mm": 1.0}, "'length_mm' is not inside a section"),
])
def test_overrides_are_checked_with_one_line(override, needle):
    with pytest.raises(ParamError) as err:
        JointParams().with_overrides(override, origin="--set")
    msg = str(err.value)
    assert msg.startswith("--set: ") and needle in msg and "\n" not in msg


def test_edges_that_are_allowed():
    p = JointParams().with_overrides({"wire.prestress_mpa": 0, "drive.pwm_levels": 1,
                                      "thermal.ambient_c": -100.0, "sim.timestep_s": 0.01})
    assert p.wire.prestress_mpa == 0.0 and isinstance(p.wire.prestress_mpa, float)  # int -> float
    assert p.drive.pwm_levels == 1 and p.thermal.ambient_c == -100.0 and p.sim.timestep_s == 0.01
    assert JointParams().with_overrides({"sensor.quantize": False}).sensor.quantize is False


def test_nested_and_dotted_overrides_agree_and_leave_the_original():
    base = JointParams()
    a = base.with_overrides({"wire": {"length_mm": 100.0}, "joint.r2_mm": 10.2})
    b = base.with_overrides({"wire.length_mm": 100.0, "joint": {"r2_mm": 10.2}})
    assert a == b and a.wire.length_mm == 100.0 and a.joint.r2_mm == 10.2
    assert base.wire.length_mm == 80.0  # frozen: a copy, not a change
    assert a.to_dict()["wire"]["length_mm"] == 100.0 and set(a.to_dict()) == {
        "wire", "thermal", "joint", "drive", "sensor", "control", "sim"}


def test_unknown_section_and_key_in_overrides():
    with pytest.raises(ParamError, match=r"^x: unknown section \[wires\] \(sections: wire, thermal,"):
        JointParams().with_overrides({"wires.length_mm": 1.0}, origin="x")
    with pytest.raises(ParamError, match=r"^x: unknown key 'wire.lenght_mm'$"):
        JointParams().with_overrides({"wire": {"lenght_mm": 1.0}}, origin="x")


def test_relations_are_checked_on_construction():
    from smajoint_mj.core.params import PulleyParams, WireParams

    with pytest.raises(ParamError, match="'joint.r2_mm' = 13.2 must be smaller than 'joint.r1_mm' = 13.2"):
        JointParams(joint=PulleyParams(r2_mm=13.2))
    with pytest.raises(ParamError, match="'wire.austenite_start_c' = 98.0 must be below"):
        JointParams(wire=WireParams(austenite_start_c=98.0))
    with pytest.raises(ParamError, match="'wire.martensite_finish_c' = 78.0 must be below"):
        JointParams(wire=WireParams(martensite_finish_c=78.0))
    with pytest.raises(ParamError, match="'wire.diameter_mm' = -1.0 must be > 0"):
        JointParams(wire=WireParams(diameter_mm=-1.0))


def test_presets_in_a_file(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("preset = 'fig8'\n[wire]\nlength_mm = 90\n")
    p = JointParams.from_toml(f)
    assert p.wire.max_recoverable_strain == 0.0098 and p.wire.length_mm == 90.0
    f.write_text("preset = 'nope'\n")
    known = ", ".join(PRESETS)
    assert known.startswith("table2, fig8, fast")
    with pytest.raises(ParamError, match=re.escape(f"preset = 'nope' is not a preset name (presets: {known})")):
        JointParams.from_toml(f)
    base = JointParams().with_overrides({"wire.length_mm": 70.0})
    f.write_text("[joint]\nr2_mm = 10.2\n")
    assert JointParams.from_toml(f, base=base).wire.length_mm == 70.0  # a file applies over its base


def test_si_view_of_every_field(params):
    si = params.with_overrides({"wire.wiring": "parallel", "drive.power_model": "pwm"}).si()
    assert not si.series and si.pwm_power
    si = params.si()
    assert si.series and not si.pwm_power
    assert si.length == pytest.approx(0.08) and si.Af == pytest.approx(98 + 273.15) and si.Ms == pytest.approx(351.15)
    assert si.C_M == 15e6 and si.cp == 837.0 and si.surface == pytest.approx(math.pi * 0.31e-3 * 0.08)
    assert si.prestress == 50e6 and si.initial_strain == 0.02 and si.damping == 2.0
    assert (si.h0_forced, si.h2_forced, si.h0_natural, si.h2_natural) == (80.0, 0.001, 40.0, 0.001)
    assert si.T_ambient == pytest.approx(293.15) and si.supply_voltage == 4.5
    assert (si.r1, si.r2, si.r3) == pytest.approx((13.2e-3, 11.2e-3, 4.2e-3))
    assert si.pulley_mass == pytest.approx(2.56e-3) and si.gravity == 9.81
    assert si.theta_limit == pytest.approx(math.radians(100.0))


def test_source_table_lists_every_field_with_its_value(params):
    rows = source_table(params)
    keys = [k for k, _, _ in rows]
    assert len(keys) == len(set(keys)) and "wire.length_mm" in keys and "sim.stepping" in keys
    assert {k: v for k, v, _ in rows}["wire.length_mm"] == 80.0
    assert {k: s for k, _, s in rows}["wire.young_austenite_gpa"] == "Table 2 (E_A)"
    longer = params.with_overrides({"wire.length_mm": 100.0})
    assert {k: v for k, v, _ in source_table(longer)}["wire.length_mm"] == 100.0


def test_override_messages_name_their_origin_and_sections():
    with pytest.raises(ParamError) as err:
        JointParams().with_overrides({"length_mm": 1.0})
    assert str(err.value) == ("override: 'length_mm' is not inside a section "
                              "(sections: wire, thermal, joint, drive, sensor, control, sim)")
    with pytest.raises(ParamError) as err:  # only the first dot splits section from key
        JointParams().with_overrides({"wire.length.mm": 1.0})
    assert str(err.value) == "override: unknown key 'wire.length.mm'"
    with pytest.raises(ParamError, match=r"'thermal.ambient_c' = -100.5 is outside its physical range \[-100, 200\]"):
        JointParams().with_overrides({"thermal.ambient_c": -100.5})
