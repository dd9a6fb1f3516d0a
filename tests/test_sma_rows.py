"""The SMA model's named rows: every SI value lands in its row, and the initial state is the hand value.

(The compiled kernels that read these rows are checked against analytic solutions in test_sma.py.)
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from smajoint_mj.core.params import JointParams
from smajoint_mj.core.sma import CONST_FIELDS, IDLE, STATE_FIELDS, WireConstants, WireState


def test_every_si_value_lands_in_its_row():
    a = JointParams().si()
    b = JointParams().with_overrides({"wire.length_mm": 100.0, "wire.wiring": "parallel",
                                      "drive.power_model": "pwm", "thermal.ambient_c": 25.0}).si()
    c = WireConstants.from_si([a, b])
    for j, s in enumerate((a, b)):
        want = {name: getattr(s, name) for name in CONST_FIELDS if hasattr(s, name)}
        # (V_IN / k)^2 / R_0 l per wire at duty 1, k = 2 in series, 1 in parallel (Eq. 9, 19)
        v = 4.5 / (2 if s.series else 1)
        want.update(heat_capacity=s.mass * s.cp, full_power=v * v / (12.2 * s.length), pwm_power=float(s.pwm_power))
        assert set(want) == set(CONST_FIELDS)
        for name in CONST_FIELDS:
            assert getattr(c, name)[j] == pytest.approx(want[name], rel=1e-12), name
    assert c.n == 2 and c.length[1] == pytest.approx(0.1) and c.pwm_power[1] == 1.0
    assert c.full_power[1] == pytest.approx(4.5**2 / (12.2 * 0.1))  # parallel: each wire sees all 4.5 V


def test_initial_state_by_hand():
    c = WireConstants.from_si([JointParams().si()] * 3)
    s = WireState.initial(c, prestress=[50e6, 0.0, -10e6], strain=0.02, xi=0.7)
    assert s.array.shape == (len(STATE_FIELDS), 3)
    np.testing.assert_allclose(s.temp, 293.15)
    np.testing.assert_allclose(s.xi, 0.7)
    np.testing.assert_allclose(s.xi_M, 0.7)  # heating anchor: the phase it starts from
    np.testing.assert_allclose(s.one_minus_xi_A, 0.3)  # cooling anchor, kept as 1 - xi_A
    assert np.all(s.mode == IDLE)
    np.testing.assert_allclose(s.stress, [50e6, 0.0, -10e6])
    np.testing.assert_allclose(s.strain, 0.02)
    np.testing.assert_allclose(s.sigma, [50e6, 0.0, 0.0])  # a slack wire carries nothing
    # reduced temperatures T - sigma / C (C_A = C_M = 15 MPa/K): 50 MPa -> 3.33 K lower
    np.testing.assert_allclose(s.reduced_A, [293.15 - 50 / 15, 293.15, 293.15])
    np.testing.assert_allclose(s.reduced_M, [293.15 - 50 / 15, 293.15, 293.15])
    assert list(s.reduced_A[1:]) == list(s.temp[1:]) == list(s.reduced_M[1:])  # exactly: no stress, no shift


def test_copy_is_independent_and_unknown_rows_are_attribute_errors():
    c = WireConstants.from_si([JointParams().si()])
    s = WireState.initial(c, 50e6, 0.02)
    t = s.copy()
    t.temp = 400.0
    assert s.temp[0] == pytest.approx(293.15) and t.temp[0] == 400.0
    with pytest.raises(AttributeError, match="^nope$"):
        _ = s.nope
    assert math.isfinite(c.heating_power_w(1.0)[0])


def test_drive_losses_scale_the_full_power():
    """P = eta V^2 / R: an efficiency of 0.8 puts 80 % of the power in the full-power row."""
    base = JointParams().si()
    lossy = JointParams().with_overrides({"drive.efficiency": 0.8}).si()
    c = WireConstants.from_si([base, lossy])
    assert c.full_power[0] == pytest.approx(2.25**2 / (12.2 * 0.08), rel=1e-12)
    assert c.full_power[1] == pytest.approx(0.8 * 2.25**2 / (12.2 * 0.08), rel=1e-12)
    power = c.heating_power_w(np.array([1.0, 1.0]))
    assert power[1] / power[0] == pytest.approx(0.8, rel=1e-12)
