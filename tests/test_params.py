"""The parameter set: Table 1-2 values, TOML overrides, and one-line errors naming the key."""
from __future__ import annotations

import math

import pytest

from smajoint_mj.params import JointParams, ParamError, source_table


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
    for key, value, source in source_table():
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
