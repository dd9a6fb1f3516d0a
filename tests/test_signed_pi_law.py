"""The signed PI's law at its edges (controllers/pi.py: DifferentialPI, registry "signed-pi"): the
default back-calculation gain where kP = 0, a given kC, the first tick's feed-forward, the logged
terms, and batched gains against scalar controllers. Every number is worked out by hand."""
from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from controllers.pi import DifferentialPI
from controllers.registry import make_controller, spec


def _batched(**gains):
    """The signed PI with array gains, as a batch of variants builds it (the registry's make)."""
    full = {"kp": 0.8, "ki": 0.5, "kc": math.nan, "kff": 0.0, **gains}
    return spec("signed-pi").make(None, **full)


def test_one_tick_by_hand_and_its_terms():
    c = make_controller("signed-pi", {"kp": 0.5, "ki": 0.2, "kff": 0.1})
    assert isinstance(c.kc, float) and c.kc == pytest.approx(0.4)  # kC = kI / kP, a plain float
    # first tick: no earlier reference, so no rate (not a jump from 0): u = 0.5 * 1.2 = 0.6
    assert c.update(3.2, 2.0, 0.01) == pytest.approx((0.6, 0.0))
    assert c.terms() == pytest.approx({"p": 0.6, "i": 0.0, "ff": 0.0, "u": 0.6})
    assert c.integral == pytest.approx(0.01 * 0.2 * 1.2)  # not saturated: no back-calculation
    # second tick: the reference moved -0.2 deg in 10 ms (-20 deg/s): ff = 0.1 * -20 = -2 -> u = -1 (clipped)
    e = 3.0 - 2.5
    u = 0.5 * e + 0.0024 - 2.0
    left, right = c.update(3.0, 2.5, 0.01)
    assert (left, right) == (0.0, 1.0)
    assert c.terms() == pytest.approx({"p": 0.25, "i": 0.0024, "ff": -2.0, "u": -1.0})
    assert c.integral == pytest.approx(0.0024 + 0.01 * (0.2 * e + 0.4 * (-1.0 - u)))


def test_a_given_back_calculation_gain_is_used_scalar_or_batched():
    for c in (make_controller("signed-pi", {"kp": 1.0, "ki": 1.0, "kc": 2.0, "kff": 0.5}),
              _batched(kp=np.array([1.0, 1.0]), ki=1.0, kc=2.0, kff=0.5)):
        c.update(0.0, 0.0, 0.01)
        left, _ = c.update(5.0, 0.0, 0.01)  # +500 deg/s of reference: ff 250, u = 5 + 250 -> 1
        u = 5.0 + 0.5 * 500.0
        np.testing.assert_allclose(left, 1.0)
        np.testing.assert_allclose(c.integral, 0.01 * (1.0 * 5.0 + 2.0 * (1.0 - u)), rtol=1e-12)


def test_without_proportional_gain_there_is_no_back_calculation_and_no_warning():
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no divide-by-zero from kI / kP at kP = 0
        scalar = make_controller("signed-pi", {"kp": 0.0, "ki": 0.5})
        batched = _batched(kp=np.array([0.0, 0.5]), ki=0.5)
        direct = DifferentialPI(np.array([0.0, 0.5]), 0.5)
    assert scalar.kc == 0.0 and isinstance(scalar.kc, float)
    np.testing.assert_array_equal(batched.kc, [0.0, 1.0])
    np.testing.assert_array_equal(direct.kc, [0.0, 1.0])
    for _ in range(300):  # 3 s of a 10 deg error: u = I grows past 1, nothing pulls I back at kP = 0
        scalar.update(10.0, 0.0, 0.01)
    assert scalar.integral == pytest.approx(0.5 * 10.0 * 3.0, rel=1e-9)
    assert scalar.update(10.0, 0.0, 0.01) == (1.0, 0.0)


def test_batched_gains_run_as_the_scalar_controllers():
    gains = {"kp": np.array([0.5, 0.0, 0.8]), "ki": np.array([0.2, 0.3, 0.1]),
             "kc": np.array([math.nan, math.nan, 3.0]), "kff": np.array([0.1, 0.0, 0.05])}
    batched = _batched(**gains)
    scalars = [make_controller("signed-pi", {k: float(v[i]) for k, v in gains.items()}) for i in range(3)]
    np.testing.assert_allclose(batched.kc, [0.4, 0.0, 3.0])
    refs = [0.0, 2.0, 2.5, 2.5, -1.0, -1.0]
    for k, ref in enumerate(refs):
        theta = 0.3 * k
        left, right = batched.update(ref, theta, 0.01)
        want = [s.update(ref, theta, 0.01) for s in scalars]
        np.testing.assert_allclose(left, [w[0] for w in want], rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(right, [w[1] for w in want], rtol=1e-12, atol=1e-15)
    # one array gain is enough to batch, the back-calculation gain too
    only_kc = _batched(kc=np.array([1.0, 2.0]))
    np.testing.assert_array_equal(only_kc.kc, [1.0, 2.0])
    assert np.shape(only_kc.update(1.0, 0.0, 0.01)[0]) == (2,)
