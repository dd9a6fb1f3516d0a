"""The parameters' validation on its edges: the range text users see, the relations between
fields (with the message a user reads), and the SI view, each against a value worked out by hand."""
from __future__ import annotations

import dataclasses
import math

import pytest

from smajoint_mj.core.params import (
    MAX_STEPS_PER_TICK,
    ZERO_C_K,
    JointParams,
    ParamError,
    PulleyParams,
    SensorParams,
    WireParams,
    _check_value,
    _p,
    bounds_text,
)


def _field(cls, name):
    return next(f for f in dataclasses.fields(cls) if f.name == name)


def test_bounds_text_for_a_range_choices_an_int_and_a_flag():
    assert bounds_text(_field(WireParams, "length_mm")) == "[5, 2000]"  # floats as %g
    assert bounds_text(_field(WireParams, "max_recoverable_strain")) == "[0.0001, 0.1]"
    assert bounds_text(_field(WireParams, "wires_per_side")) == "[1, 100]"  # ints as ints
    assert bounds_text(_field(SensorParams, "seed")) == f"[0, {2**32 - 1}]"
    assert bounds_text(_field(WireParams, "wiring")) == "{series, parallel}"
    assert bounds_text(_field(SensorParams, "encoder_direction")) == "{1, -1}"
    assert bounds_text(_field(SensorParams, "quantize")) == "true/false"
    assert bounds_text(_field(PulleyParams, "r1_mm")) == "[1, 40]"


def test_bounds_text_of_a_field_without_a_range_is_empty():
    # every field of the set has a range, choices or is a flag; a new field without any shows nothing
    @dataclasses.dataclass(frozen=True)
    class Extra:
        label: str = _p("x", "test")
        gain: float = _p(1.0, "test", ">0")

    assert bounds_text(_field(Extra, "label")) == "" and bounds_text(_field(Extra, "gain")) == ""
    # and _p keeps what it was given: the default, the source and the check (none unless asked)
    assert Extra() == Extra("x", 1.0)
    label, gain = _field(Extra, "label"), _field(Extra, "gain")
    assert (label.metadata["source"], label.metadata["check"], label.metadata["choices"]) == ("test", "", ())
    assert gain.metadata["check"] == ">0" and gain.metadata["bounds"] is None
    _check_value("extra.label", label, "anything")  # no check: any value
    with pytest.raises(ParamError, match=r"^'extra.gain' = -1.0 must be > 0$"):
        _check_value("extra.gain", gain, -1.0)


def test_steps_per_tick_limit_is_inclusive_and_named_in_one_line():
    # 0.01 s / 1 us = 10 000 steps per tick: exactly the limit, allowed
    assert MAX_STEPS_PER_TICK == 10_000
    JointParams().with_overrides({"sim.timestep_s": 1e-6})
    # the tolerance is relative 1e-9: a tick of exactly 10 000 (1 + 1e-9) steps is still allowed
    # (0.010000000010000001 / 1e-6 is that number to the last bit; checked when written)
    edge = 0.010000000010000001
    assert edge / 1e-6 == MAX_STEPS_PER_TICK * (1 + 1e-9)
    JointParams().with_overrides({"sim.timestep_s": 1e-6, "control.period_s": edge})
    # 15 000 steps (below twice the limit) is refused, and the message gives the count
    with pytest.raises(ParamError) as err:
        JointParams().with_overrides({"sim.timestep_s": 1e-6, "control.period_s": 0.015})
    assert str(err.value) == ("override: 'sim.timestep_s' = 1e-06 gives 1.5e+04 physics steps per control tick "
                              "('control.period_s' = 0.015); at most 10000")


def test_time_step_above_the_control_period_is_refused_with_both_values():
    with pytest.raises(ParamError) as err:
        JointParams().with_overrides({"sim.timestep_s": 0.005, "control.period_s": 0.004,
                                      "control.actuation_delay_s": 0.0}, origin="f.toml")
    assert str(err.value) == "f.toml: 'sim.timestep_s' = 0.005 must not exceed 'control.period_s' = 0.004"
    JointParams().with_overrides({"sim.timestep_s": 0.004, "control.period_s": 0.004,
                                  "control.actuation_delay_s": 0.0})  # equal: allowed


def test_the_actuation_delay_must_end_before_the_next_sample():
    ok = JointParams().with_overrides({"control.period_s": 0.01, "control.actuation_delay_s": 0.0099})
    assert ok.control.actuation_delay_s == 0.0099
    with pytest.raises(ParamError) as err:  # equal to the period: the duty would act at the next sample
        JointParams().with_overrides({"control.period_s": 0.006})  # the default delay is 6 ms
    assert str(err.value) == ("override: 'control.actuation_delay_s' = 0.006 must be below 'control.period_s' = "
                              "0.006 (a duty acts before the next sample)")


def test_encoder_zero_may_reach_but_not_pass_the_adc_reference():
    assert JointParams().with_overrides({"sensor.encoder_zero_v": 5.0}).sensor.encoder_zero_v == 5.0
    with pytest.raises(ParamError) as err:
        JointParams().with_overrides({"sensor.encoder_zero_v": 5.5})
    assert str(err.value) == "override: 'sensor.encoder_zero_v' = 5.5 must not exceed 'sensor.adc_vref_v' = 5.0"


def test_a_flag_given_a_number_names_the_value():
    with pytest.raises(ParamError) as err:
        JointParams().with_overrides({"sensor.quantize": 1}, origin="f.toml")
    assert str(err.value) == "f.toml: 'sensor.quantize' must be true or false, got 1"


def test_a_too_deeply_nested_file_is_one_line(tmp_path):
    f = tmp_path / "deep.toml"
    f.write_text("a = " + "[" * 5000 + "]" * 5000 + "\n")  # tomllib recurses: RecursionError
    with pytest.raises(ParamError) as err:
        JointParams.from_toml(f)
    assert str(err.value) == f"{f}: not a parameter file (nested too deeply)"


def test_the_transformation_shift_raises_all_four_temperatures():
    si = JointParams().with_overrides({"wire.transformation_shift_c": 5.0}).si()
    # Table 2: A_s 80, A_f 98, M_s 78, M_f 60 degC, each + 5 degC, in kelvin
    assert (si.As, si.Af, si.Ms, si.Mf) == pytest.approx(
        (85 + ZERO_C_K, 103 + ZERO_C_K, 83 + ZERO_C_K, 65 + ZERO_C_K), abs=1e-9)


def test_the_drive_efficiency_reaches_the_si_view():
    assert JointParams().si().drive_efficiency == 1.0
    assert JointParams().with_overrides({"drive.efficiency": 0.8}).si().drive_efficiency == 0.8
    assert math.isclose(JointParams().with_overrides({"drive.efficiency": 1.5}).si().drive_efficiency, 1.5)
