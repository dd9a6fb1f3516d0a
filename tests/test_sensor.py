"""The encoder (0-5 V over one turn) and the UNO's 10-bit ADC."""
from __future__ import annotations

import math

import numpy as np
import pytest

from smajoint_mj.params import SensorParams
from smajoint_mj.sensor import Encoder


def test_counts_follow_analogread():
    enc = Encoder()
    assert enc.counts(0.0) == 0 and enc.counts(5.0) == 1023 and enc.counts(2.5) == 512
    assert enc.counts(-0.1) == 0 and enc.counts(1.0) == 204  # floor(1 * 1024 / 5)


def test_measurement_is_quantised_to_one_count():
    enc = Encoder()
    lsb = math.radians(360 / 1024)
    assert enc.resolution_rad == pytest.approx(lsb)
    thetas = np.linspace(-0.6, 0.6, 2001)
    meas = np.array([enc.measure(t) for t in thetas])
    assert np.max(np.abs(meas - thetas)) <= lsb / 2 + 1e-12
    assert len(np.unique(meas)) == pytest.approx(1.2 / lsb, abs=2)


def test_noise_is_seeded_and_has_its_rms():
    p = SensorParams(noise_v_rms=0.01, seed=3, quantize=False)
    a, b = Encoder(p), Encoder(p)
    sa = np.array([a.measure(0.1) for _ in range(4000)])
    sb = np.array([b.measure(0.1) for _ in range(4000)])
    assert np.array_equal(sa, sb)  # same seed, same sequence
    volts_rms = np.std(sa) * a.volts_per_rad
    assert volts_rms == pytest.approx(0.01, rel=0.05)
    other = Encoder(SensorParams(noise_v_rms=0.01, seed=4, quantize=False))
    assert other.measure(0.1) != sa[0]


def test_direction_and_exact_mode():
    enc = Encoder(SensorParams(encoder_direction=-1, quantize=False))
    assert enc.measure(0.3) == 0.3
    assert enc.volts(0.1) < 2.5


def test_scalar_fast_path_equals_the_array_path():
    """measure() on one float takes a shortcut (once per control tick); it must give exactly what
    the step-by-step volts -> counts -> angle path gives for an array."""
    enc = Encoder()
    thetas = np.random.default_rng(0).uniform(-3.5, 3.5, 5000)
    scalar = np.array([enc.measure(float(t)) for t in thetas])
    np.testing.assert_array_equal(scalar, enc.measure(thetas))
    assert len(np.unique(scalar)) > 500  # many different counts were hit
