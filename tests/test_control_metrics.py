"""The comparison's metrics on traces whose answers are known by construction."""
from __future__ import annotations

import math

import numpy as np
import pytest

from smajoint_mj.control_metrics import ONE_COUNT_DEG, electrical_energy_j, step_response
from smajoint_mj.params import JointParams

T = np.round(np.arange(0, 10.0 + 1e-9, 0.01), 10)


def _staircase(levels, period=5.0):
    return np.array([levels[min(int(t // period), len(levels) - 1)] for t in T])


def test_overshoot_settling_and_ripple_of_a_built_response():
    ref = _staircase([10.0, 20.0])
    theta = np.zeros_like(T)
    # step 1: 0 -> 10 deg, first order with 0.2 s, plus a 1.5 deg bump at t = 1 s decaying by 2 s
    s1 = T < 5
    theta[s1] = 10 * (1 - np.exp(-T[s1] / 0.2)) + 1.5 * np.exp(-((T[s1] - 1.0) / 0.3) ** 2)
    # step 2: 10 -> 20 deg, reaches 20 in 0.5 s, then a 1.5 deg peak-to-peak oscillation for ever (> 3 counts)
    s2 = ~s1
    tt = T[s2] - 5
    theta[s2] = 10 + 10 * np.minimum(tt / 0.5, 1.0) + 0.75 * np.sin(2 * math.pi * 2 * tt) * (tt > 0.5)
    m = step_response(T, theta, ref, 5.0)
    # the bump on the nearly settled first step (1.5 - 10 e^-5 at t = 1 s) beats step 2's 0.75
    assert m["overshoot_max_deg"] == pytest.approx(1.5 - 10 * math.exp(-5), abs=0.005)
    assert m["limit_cycle"] == 1.0 and m["hold_ripple_max_deg"] == pytest.approx(1.5, abs=0.01)
    assert m["settle_one_count_max_s"] > 4.9  # step 2 leaves the band until the end of its hold
    # step 1 alone: within 0.352 deg once the bump has gone (1.5 exp(-x^2) < 0.35 at |x| > 1.2, t > 1.36 s)
    first = T <= 5.0  # up to and including t = 5 s: one complete step
    m1 = step_response(T[first], theta[first], ref[first], 5.0)
    assert 1.3 < m1["settle_one_count_max_s"] < 1.45
    assert m1["limit_cycle"] == 0.0


def test_a_step_down_overshoots_downwards():
    ref = _staircase([0.0, -10.0])
    theta = np.where(T < 5, 0.0, -10 - 0.8 * np.exp(-((T - 5.5) / 0.2) ** 2))
    m = step_response(T, theta, ref, 5.0)
    assert m["overshoot_max_deg"] == pytest.approx(0.8, abs=0.01)
    assert ONE_COUNT_DEG == pytest.approx(0.3515625)


def test_energy_by_hand():
    """Two wires per side in series on 4.5 V, R = 12.2 ohm/m x 80 mm: (4.5/2)^2 / 0.976 = 5.19 W per wire."""
    p = JointParams()
    t = np.arange(0, 2.0, 0.01)  # 200 ticks of 10 ms
    left = np.full_like(t, 0.5)
    right = np.zeros_like(t)
    per_wire = (0.5 * 2.25) ** 2 / 0.976  # Eq. 19: V = duty V_IN, per wire half of it
    assert electrical_energy_j(t, left, right, p) == pytest.approx(2 * per_wire * 2.0, rel=1e-9)
    pwm = p.with_overrides({"drive": {"power_model": "pwm"}})
    assert electrical_energy_j(t, left, right, pwm) == pytest.approx(2 * 0.5 * 2.25**2 / 0.976 * 2.0, rel=1e-9)
