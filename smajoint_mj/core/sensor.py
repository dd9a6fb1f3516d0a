"""The paper's angle sensor: a BRT38 rotary encoder's 0-5 V output read by the UNO's ADC.

Section 4.1: the encoder gives a 0-5 V analog signal over one turn, the Arduino
UNO samples it with its 10-bit ADC. The same conversion is used three ways: the
simulated plant measures through it, the firmware-in-the-loop harness injects
:meth:`Encoder.volts` into the emulated ADC, and a hardware calibration inverts it.
"""
from __future__ import annotations

import math

import numpy as np

from smajoint_mj.core.params import SensorParams


def one_count_deg(p: SensorParams) -> float:
    """The angle one ADC count stands for: the encoder's range over 2^bits (Section 4.1's BRT38
    over the UNO's 10 bits: 360 / 1024 = 0.352 deg). The narrowest band the sensor resolves."""
    return p.encoder_range_deg / 2**p.adc_bits


class Encoder:
    """Angle -> volts -> ADC counts -> measured angle, with optional noise.

    Every method takes a float or an array of angles (many joints at once).
    """

    def __init__(self, p: SensorParams | None = None) -> None:
        self.p = p or SensorParams()
        self.full_scale = 2**self.p.adc_bits
        self.volts_per_rad = self.p.adc_vref_v / math.radians(self.p.encoder_range_deg)
        self._rng = np.random.default_rng(self.p.seed)
        self._scalar_fast = self.p.quantize and self.p.noise_v_rms == 0
        # a sensor fault (smajoint_mj/sim/faults.py): the ADC reads this many counts more than the angle gives
        self.offset_counts = 0

    def volts(self, theta_rad: float) -> float:
        """The encoder's output voltage at angle theta (wraps over one turn like the real part)."""
        v = self.p.encoder_zero_v + self.p.encoder_direction * theta_rad * self.volts_per_rad
        v = v % self.p.adc_vref_v
        if self.p.noise_v_rms > 0:
            v = v + self._rng.normal(0.0, self.p.noise_v_rms, np.shape(v) or None)
        return v

    def counts(self, volts: float) -> int:
        """What ``analogRead`` returns: floor(V * 2^bits / Vref), clipped to the ADC's range."""
        if isinstance(volts, np.ndarray):
            c = np.floor(volts * self.full_scale / self.p.adc_vref_v) + self.offset_counts  # ufuncs, not np.clip
            return np.minimum(np.maximum(c, 0), self.full_scale - 1)
        c = math.floor(volts * self.full_scale / self.p.adc_vref_v) + self.offset_counts
        return min(max(c, 0), self.full_scale - 1)

    def theta_from_counts(self, counts: float) -> float:
        """The angle a count stands for (the centre of the count's voltage bin)."""
        v = (counts + 0.5) * self.p.adc_vref_v / self.full_scale
        return self.p.encoder_direction * (v - self.p.encoder_zero_v) / self.volts_per_rad

    def measure(self, theta_rad: float) -> float:
        """The angle the controller sees for a true angle ``theta_rad``."""
        if self._scalar_fast and type(theta_rad) is float:
            # volts -> counts -> angle for one float, the same arithmetic as volts / counts /
            # theta_from_counts in the same order (identical results), without their checks:
            # this runs once per control tick
            p = self.p
            v = (p.encoder_zero_v + p.encoder_direction * theta_rad * self.volts_per_rad) % p.adc_vref_v
            c = min(max(math.floor(v * self.full_scale / p.adc_vref_v) + self.offset_counts, 0), self.full_scale - 1)
            return p.encoder_direction * ((c + 0.5) * p.adc_vref_v / self.full_scale - p.encoder_zero_v) / self.volts_per_rad
        if not self.p.quantize:
            theta_rad = theta_rad + self.p.encoder_direction * self.offset_counts * self.resolution_rad
            if self.p.noise_v_rms > 0:
                noise = self._rng.normal(0.0, self.p.noise_v_rms, np.shape(theta_rad) or None)
                return theta_rad + self.p.encoder_direction * noise / self.volts_per_rad
            return theta_rad
        return self.theta_from_counts(self.counts(self.volts(theta_rad)))

    @property
    def resolution_rad(self) -> float:
        return math.radians(one_count_deg(self.p))
