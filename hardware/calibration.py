"""The encoder calibration: ADC counts -> joint angle, stored as a small JSON file.

    theta_deg = direction * ((counts + 0.5) - offset_counts) / counts_per_deg

``counts + 0.5`` is the centre of the count's voltage bin, so the default
calibration (:meth:`Calibration.from_sensor`) is exactly the inverse of
``smajoint_mj.core.sensor.Encoder``: offset 512 counts (2.5 V at theta = 0), 1024/360
counts per degree, direction +1. The firmware's on-board laws use the same formula.
"""
from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

from smajoint_mj.core.params import SensorParams


class CalibrationError(ValueError):
    """A calibration file or measurement is unusable; the message is one line."""


@dataclass(frozen=True)
class Calibration:
    offset_counts: float = 512.0
    counts_per_deg: float = 1024.0 / 360.0
    direction: int = 1

    def __post_init__(self) -> None:
        if not (math.isfinite(self.offset_counts) and math.isfinite(self.counts_per_deg)):
            raise CalibrationError("calibration values must be finite numbers")
        if not self.counts_per_deg > 0:
            raise CalibrationError(f"counts_per_deg = {self.counts_per_deg} must be > 0")
        if self.direction not in (1, -1):
            raise CalibrationError(f"direction = {self.direction} must be 1 or -1")

    @classmethod
    def from_sensor(cls, p: SensorParams | None = None) -> Calibration:
        """The calibration the encoder model implies (what the emulated board reads)."""
        p = p or SensorParams()
        full = 2**p.adc_bits
        return cls(offset_counts=p.encoder_zero_v / p.adc_vref_v * full,
                   counts_per_deg=full / p.encoder_range_deg, direction=p.encoder_direction)

    @classmethod
    def from_two_points(cls, counts_a: float, angle_a_deg: float, counts_b: float,
                        angle_b_deg: float) -> Calibration:
        """From the mean counts read at two known angles (what ``smajoint calibrate`` measures)."""
        if angle_a_deg == angle_b_deg:
            raise CalibrationError("the two calibration angles must differ")
        slope = (counts_b - counts_a) / (angle_b_deg - angle_a_deg)  # counts per degree, signed
        if abs(slope) < 0.1:
            raise CalibrationError(
                f"the encoder barely moved ({counts_a:.1f} -> {counts_b:.1f} counts): is it connected to A0?")
        direction = 1 if slope > 0 else -1
        # counts + 0.5 = offset + direction * cpd * theta
        offset = counts_a + 0.5 - slope * angle_a_deg
        return cls(offset_counts=offset, counts_per_deg=abs(slope), direction=direction)

    def theta_deg(self, counts: float) -> float:
        return self.direction * ((counts + 0.5) - self.offset_counts) / self.counts_per_deg

    def theta_rad(self, counts: float) -> float:
        return math.radians(self.theta_deg(counts))

    # ---- file ----------------------------------------------------------------------------
    def save(self, path: str | Path) -> None:
        from smajoint_mj.core.files import write_text_atomic

        write_text_atomic(Path(path), json.dumps(asdict(self), indent=2) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> Calibration:
        from smajoint_mj.core.files import read_json

        path = Path(path)
        data = read_json(path, "calibration file", CalibrationError)
        if not isinstance(data, dict):
            raise CalibrationError(f"{path}: expected a JSON object with offset_counts, counts_per_deg, direction")
        known = {"offset_counts", "counts_per_deg", "direction"}
        extra = set(data) - known
        if extra:
            raise CalibrationError(f"{path}: unknown key '{sorted(extra)[0]}' (keys: {', '.join(sorted(known))})")
        for key in known & set(data):
            if isinstance(data[key], bool) or not isinstance(data[key], (int, float)):
                raise CalibrationError(f"{path}: '{key}' must be a number, got {data[key]!r}")
        try:
            return cls(**data)
        except CalibrationError as err:
            raise CalibrationError(f"{path}: {err}") from None
