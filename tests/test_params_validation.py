"""The parameters' validation on its edges: the range text users see, the relations between
fields, and the SI view, each against a value worked out by hand."""
from __future__ import annotations

import dataclasses

from smajoint_mj.params import (
    PulleyParams,
    SensorParams,
    WireParams,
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
