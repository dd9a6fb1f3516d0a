"""The duty quantiser both plants apply: what the UNO's 8-bit analogWrite can output."""
from __future__ import annotations

import numpy as np
import pytest

from smajoint_mj.core.plant import quantize_duty


@pytest.mark.parametrize("duty, want", [
    (0.0, 0.0), (1.0, 1.0), (-0.3, 0.0), (1.7, 1.0),  # clipped to [0, 1] first
    (0.5, 128 / 255),  # analogWrite(round(127.5)): Python rounds half to even -> 128
    (0.3, 76 / 255),  # round(76.5) -> 76
    (0.301, 77 / 255),
])
def test_scalar_duties_go_through_255_levels(duty, want):
    assert quantize_duty(duty) == pytest.approx(want, abs=1e-15)


def test_arrays_and_other_resolutions():
    duties = np.array([-1.0, 0.0, 0.3, 0.5, 0.301, 1.0, 3.0])
    np.testing.assert_allclose(quantize_duty(duties), [0, 0, 76 / 255, 128 / 255, 77 / 255, 1, 1], atol=1e-15)
    np.testing.assert_allclose(quantize_duty(duties), [quantize_duty(float(d)) for d in duties], atol=1e-15)
    assert quantize_duty(0.3, levels=1023) == pytest.approx(307 / 1023)
    assert quantize_duty(0.6, levels=1) == 1.0 and quantize_duty(0.4, levels=1) == 0.0


def test_nan_duty_heats_nothing_scalar_or_array():
    from smajoint_mj.core.plant import duty_level

    assert duty_level(float("nan")) == 0 and quantize_duty(float("nan")) == 0.0
    np.testing.assert_array_equal(duty_level(np.array([np.nan, 0.5, np.inf, -np.inf])), [0, 128, 255, 0])
    assert duty_level(1.0) == 255 and duty_level(np.array([1.0]))[0] == 255  # 8 bits by default


def test_the_actuation_delay_in_whole_physics_steps():
    from smajoint_mj.core.plant import delay_steps

    assert delay_steps(0.006, 5e-4) == 12  # the measured 6 ms at the default 0.5 ms step
    assert delay_steps(0.0062, 5e-4) == 12 and delay_steps(0.0063, 5e-4) == 13  # rounded to the nearest
    assert delay_steps(0.0, 5e-4) == 0
