"""The closed-loop bandwidth: the stepped-sine reference, the frequency-response fit against an
analytic first-order system, and the run on the twin."""
from __future__ import annotations

import math

import numpy as np
import pytest

from smajoint_mj.core.metrics import bandwidth_hz, frequency_response, sine_component
from smajoint_mj.experiments import paper as X


def test_sine_component_recovers_amplitude_and_phase_beside_an_offset():
    t = np.arange(0.0, 10.0, 0.01)
    x = 3.0 * np.sin(2 * math.pi * 0.4 * t - 0.7) + 1.5
    c = sine_component(t, x, 0.4)
    assert abs(c) == pytest.approx(3.0, rel=1e-9)
    assert math.atan2(c.imag, c.real) == pytest.approx(-0.7, abs=1e-9)


def _first_order_run(tau_s: float, amplitude: float, period_s: float = 0.01):
    """The stepped sine through T(s) = 1 / (1 + s tau) in steady state at each frequency."""
    segs = X.stepped_sine_segments()
    t = np.arange(0.0, segs[-1][1], period_s)
    ref = np.array([X.stepped_sine(segs, amplitude)(x) for x in t])
    theta = np.zeros_like(t)
    for start, end, f in segs:
        m = (t >= start) & (t < end)
        g = 1.0 / complex(1.0, 2 * math.pi * f * tau_s)
        theta[m] = abs(g) * amplitude * np.sin(2 * math.pi * f * (t[m] - start) + math.atan2(g.imag, g.real))
    return t, theta, ref, segs


def test_the_bandwidth_of_a_first_order_system_is_its_corner_frequency():
    f_c = 0.45  # Hz, between two of the stepped sine's frequencies
    tau = 1.0 / (2 * math.pi * f_c)
    t, theta, ref, segs = _first_order_run(tau, 10.0)
    resp = frequency_response(t, theta, ref, segs)
    for f, g, ph in resp:
        exact = 1.0 / complex(1.0, 2 * math.pi * f * tau)
        assert g == pytest.approx(abs(exact), rel=1e-6)
        assert ph == pytest.approx(math.degrees(math.atan2(exact.imag, exact.real)), abs=1e-4)
    # interpolated in (log f, dB) between 0.4 and 0.5 Hz: within 1 % of the exact corner
    assert bandwidth_hz(resp) == pytest.approx(f_c, rel=0.01)


def test_bandwidth_outside_the_measured_range():
    assert bandwidth_hz([(0.1, 1.0, 0.0), (1.0, 0.9, -10.0)]) == math.inf
    assert bandwidth_hz([(0.1, 0.5, 0.0), (1.0, 0.2, -10.0)]) == 0.0
    assert math.isnan(bandwidth_hz([]))


def test_the_stepped_sine_is_continuous_and_zero_outside_its_segments():
    segs = X.stepped_sine_segments()
    ref = X.stepped_sine(segs)
    assert ref(-1.0) == 0.0 and ref(segs[-1][1] + 1.0) == 0.0
    for (a, b, f), (a2, _, _) in zip(segs, segs[1:]):
        assert b == pytest.approx(a2)
        assert b - a == pytest.approx(X.BANDWIDTH_PERIODS / f)
        assert abs(ref(b - 1e-6) - ref(b + 1e-6)) < 1e-3  # each ends and starts at phase 0
    top = max(abs(ref(x)) for x in np.arange(0.0, segs[-1][1], 0.005))
    assert top == pytest.approx(X.BANDWIDTH_AMPLITUDE_DEG, rel=1e-3)


def test_the_paper_pi_on_the_twin_follows_slowly_and_falls_behind_a_fast_swing():
    from smajoint_mj.core.params import JointParams
    from smajoint_mj.experiments.batch import run_batch

    m = run_batch("bandwidth", [JointParams()])[0].metrics
    assert abs(m["gain_0p1hz_db"]) < 1.5  # integral action: the slow swing is followed
    phases = [m[f"phase_{f:g}hz_deg".replace(".", "p", 1)] for f in X.BANDWIDTH_FREQS_HZ]
    assert all(p < 0 for p in phases)  # a causal loop lags
    assert phases[-1] < phases[0] - 45.0  # the wires' thermal lag: far more at the top of the range
    assert m["gain_1p6hz_db"] < -10.0  # the heating and cooling cannot follow 1.6 Hz at +-10 deg
    assert 0.1 < m["bandwidth_hz"] < X.BANDWIDTH_FREQS_HZ[-1]
    # the -3 dB point lies between the two measured frequencies whose gains straddle -3 dB
    below = next(f for f in X.BANDWIDTH_FREQS_HZ if m[f"gain_{f:g}hz_db".replace(".", "p", 1)] < -3.0)
    above = X.BANDWIDTH_FREQS_HZ[X.BANDWIDTH_FREQS_HZ.index(below) - 1]
    assert above <= m["bandwidth_hz"] <= below
