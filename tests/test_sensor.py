"""The encoder (0-5 V over one turn) and the UNO's 10-bit ADC."""
from __future__ import annotations

import math

import numpy as np
import pytest

from smajoint_mj.core.params import SensorParams
from smajoint_mj.core.sensor import Encoder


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


def test_counts_of_arrays_match_the_scalar_path():
    enc = Encoder()
    volts = np.array([-0.1, 0.0, 1.0, 2.5, 4.9999, 5.0, 6.0])
    counts = enc.counts(volts)
    assert list(counts) == [enc.counts(float(v)) for v in volts] == [0, 0, 204, 512, 1023, 1023, 1023]


def test_volts_are_mid_scale_at_zero_and_wrap_over_one_turn():
    enc = Encoder()
    assert enc.volts(0.0) == pytest.approx(2.50244140625)  # the middle of count 512
    assert enc.counts(enc.volts(0.0)) == 512
    assert enc.volts(math.radians(90)) == pytest.approx(2.50244140625 + 1.25)  # 5 V per 360 deg
    assert enc.volts(math.radians(200)) == pytest.approx(2.50244140625 + 5 * 200 / 360 - 5.0)  # wrapped
    assert enc.volts(math.radians(-200)) == pytest.approx(2.50244140625 - 5 * 200 / 360 + 5.0)


def test_theta_from_counts_is_the_centre_of_the_count():
    enc = Encoder()
    lsb = 360 / 1024
    assert math.degrees(enc.theta_from_counts(512)) == pytest.approx(0.0, abs=1e-9)
    assert math.degrees(enc.theta_from_counts(513)) == pytest.approx(lsb)
    assert math.degrees(enc.theta_from_counts(0)) == pytest.approx(-512 * lsb)
    rev = Encoder(SensorParams(encoder_direction=-1))
    assert math.degrees(rev.theta_from_counts(513)) == pytest.approx(-lsb)
    assert rev.measure(math.radians(10.0)) == pytest.approx(math.radians(10.0), abs=math.radians(lsb / 2))


def test_measure_of_arrays_and_noise_on_the_quantised_path():
    enc = Encoder()
    thetas = np.radians([-20.0, 0.0, 0.1, 33.3])
    np.testing.assert_allclose(enc.measure(thetas), [enc.measure(float(x)) for x in thetas])
    noisy = Encoder(SensorParams(noise_v_rms=0.02, seed=1))  # ~4 counts of noise before the ADC
    samples = np.array([noisy.measure(0.0) for _ in range(2000)])
    assert len(np.unique(samples)) > 5  # the noise moves the count
    volts_rms = np.std(samples) * noisy.volts_per_rad
    assert volts_rms == pytest.approx(0.02, rel=0.1)  # quantisation adds (5/1024)^2/12: 7 % of it
    batch = Encoder(SensorParams(noise_v_rms=0.02, seed=1)).volts(np.zeros(3))
    assert batch.shape == (3,) and len(set(batch)) == 3


def test_adc_bits_and_range_set_the_resolution():
    enc = Encoder(SensorParams(adc_bits=12, encoder_range_deg=180.0))
    assert enc.full_scale == 4096
    assert enc.resolution_rad == pytest.approx(math.radians(180 / 4096))
    assert enc.counts(5.0) == 4095


def test_noise_is_the_seeded_generators_draws_added_without_bias():
    sigma = 0.01
    exact = Encoder(SensorParams(noise_v_rms=sigma, seed=7, quantize=False))
    draws = np.random.default_rng(7).normal(0.0, sigma, 500)  # the same generator, independently
    got = np.array([exact.measure(0.1) for _ in range(500)])
    np.testing.assert_allclose(got, 0.1 + draws / exact.volts_per_rad, rtol=0, atol=1e-15)
    volts = Encoder(SensorParams(noise_v_rms=sigma, seed=7))
    clean = Encoder().volts(0.1)
    np.testing.assert_allclose([volts.volts(0.1) for _ in range(500)], clean + draws, rtol=0, atol=1e-12)
    arr = exact.measure(np.zeros(400))  # many joints: each gets its own draw
    assert arr.shape == (400,) and np.std(arr) * exact.volts_per_rad == pytest.approx(sigma, rel=0.15)
    assert abs(np.mean(arr)) * exact.volts_per_rad < 4 * sigma / math.sqrt(400)  # unbiased


def test_scalar_fast_path_equals_the_array_path():
    """measure() on one float takes a shortcut (once per control tick); it must give exactly what
    the step-by-step volts -> counts -> angle path gives for an array."""
    enc = Encoder()
    thetas = np.random.default_rng(0).uniform(-3.5, 3.5, 5000)
    scalar = np.array([enc.measure(float(t)) for t in thetas])
    np.testing.assert_array_equal(scalar, enc.measure(thetas))
    assert len(np.unique(scalar)) > 500  # many different counts were hit


def test_the_wrap_where_the_float_modulo_returns_vref_reads_the_last_count():
    """Half a count below -180 deg, zero_v + theta k is a tiny negative number and Python's
    ``% 5.0`` returns 5.0 itself (not a value below it): the ADC must still read 1023, on the
    one-float shortcut as on the array path. (The angle was found by search when this was written.)"""
    enc = Encoder()
    theta = -3.1446606151655647
    assert (enc.p.encoder_zero_v + theta * enc.volts_per_rad) % enc.p.adc_vref_v == 5.0
    assert enc.measure(theta) == enc.theta_from_counts(1023) == float(enc.measure(np.array([theta]))[0])


def test_a_quantised_noisy_sensor_is_noisy_on_the_scalar_path_too():
    noisy = Encoder(SensorParams(noise_v_rms=1.0, seed=0))  # 1 V rms: hundreds of counts
    readings = {noisy.measure(0.0) for _ in range(50)}
    assert len(readings) > 20
