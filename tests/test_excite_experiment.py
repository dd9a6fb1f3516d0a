"""The identification run's entry: its metrics on a built record, and the seed reaching its program."""
from __future__ import annotations

import numpy as np
import pytest

from controllers import PI_PRESETS
from smajoint_mj.experiments.loop import Recording
from smajoint_mj.experiments.paper import WIRE_TEMP_CEILING_C, default_controller, excite_metrics
from smajoint_mj.experiments.spec import RunOptions


def _record(with_temps=True, n=101):
    t = np.round(np.arange(n) * 0.01, 10)
    cols = {"time_s": t, "theta_deg": np.linspace(-5.0, 12.0, n),
            "duty_left": np.where(np.arange(n) < 30, 0.6, 0.0),
            "duty_right": np.where((np.arange(n) >= 50) & (np.arange(n) < 60), 1.0, 0.0)}
    if with_temps:
        left, right = np.full(n, 90.0), np.full(n, 95.0)
        if n > 71:
            left[[10, 11, 12]] = [151.0, 155.0, 150.0]  # 150.0 itself is not over the ceiling
            right[[70, 71]] = [152.0, 153.0]
        cols.update(temp_left_c=left, temp_right_c=right)
    return Recording(cols)


def test_excite_metrics_of_a_built_record():
    assert WIRE_TEMP_CEILING_C == 150.0
    m = excite_metrics(_record(), RunOptions(seed=0))
    assert m["angle_min_deg"] == -5.0 and m["angle_max_deg"] == 12.0
    assert m["heated_fraction"] == pytest.approx(40 / 101)  # 30 ticks left, 10 right, never both
    assert m["wire_temp_ceiling_c"] == 150.0
    assert m["peak_wire_temp_c"] == 155.0 and m["wire_temp_margin_c"] == -5.0
    # over the ceiling: 151, 155 (left) and 152, 153 (right): 4 ticks of 10 ms
    assert m["time_over_ceiling_s"] == pytest.approx(0.04, abs=1e-12)
    cooler = _record()
    cooler.columns["temp_left_c"] = np.full(101, 60.0)  # the peak is the right side's
    m = excite_metrics(cooler, RunOptions(seed=0))
    assert m["peak_wire_temp_c"] == 153.0 and m["time_over_ceiling_s"] == pytest.approx(0.02, abs=1e-12)


def test_time_over_the_ceiling_of_a_log_that_starts_late_or_has_two_samples():
    late = _record()
    late.columns["time_s"] = late.columns["time_s"] + 5.0  # a board's log starts where its clock was
    assert excite_metrics(late, RunOptions(seed=0))["time_over_ceiling_s"] == pytest.approx(0.04, abs=1e-12)
    two = _record(n=2)
    two.columns["temp_left_c"][:] = 151.0
    assert excite_metrics(two, RunOptions(seed=0))["time_over_ceiling_s"] == pytest.approx(0.02, abs=1e-12)


def test_excite_metrics_without_temperatures_or_with_one_sample():
    m = excite_metrics(_record(with_temps=False), RunOptions(seed=0))
    assert set(m) == {"angle_min_deg", "angle_max_deg", "heated_fraction", "wire_temp_ceiling_c"}
    one = _record(n=1)
    one.columns["temp_left_c"][:] = 160.0
    one = excite_metrics(one, RunOptions(seed=0))  # no interval: no time over the ceiling
    assert one["time_over_ceiling_s"] == 0.0 and one["heated_fraction"] == 1.0 and one["peak_wire_temp_c"] == 160.0


def test_the_seed_reaches_the_excitation_program_and_only_it():
    program = default_controller("excite", RunOptions(seed=3))
    assert program.seed == 3
    other = default_controller("excite", RunOptions(seed=4))
    duties = [[p.update(0.0, 0.0, 0.01) for _ in range(3000)] for p in (program, other)]
    assert duties[0] != duties[1]  # a different order of segments within the first 30 s
    pi = default_controller("step", RunOptions(seed=3))  # the PI has no seed: ignored
    g = PI_PRESETS["step"]
    assert (pi.left.kp, pi.left.ki, pi.right.kp, pi.right.ki) == (g.kp, g.ki, g.kp, g.ki)
    assert default_controller("excite", RunOptions()).seed == 0  # no seed given: the program's default
