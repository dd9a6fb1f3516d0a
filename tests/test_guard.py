"""The thermal guard (controllers/guard.py) on the real twin: it keeps a wire below the limit whatever
the controller asks, never raises a duty, leaves the paper's PI alone, and reports what it did."""
from __future__ import annotations

import json

import numpy as np
import pytest

from controllers.guard import ThermalGuard, pessimistic
from smajoint_mj.cli.main import main
from smajoint_mj.core.params import JointParams
from smajoint_mj.experiments.batch import run_batch
from smajoint_mj.experiments.loop import run_loop
from smajoint_mj.experiments.paper import run_experiment
from smajoint_mj.sim.plant import BatchPlant, SimPlant

LIMIT_C = 120.0


class FullDuty:
    """Asks full duty on both wires forever: the worst controller there is."""

    fan = None

    def update(self, theta_ref_deg, theta_deg, dt):
        return 1.0, 1.0

    def terms(self):
        return {}


class RandomDuty:
    """Asks anything: duties in [-0.5, 1.5], sometimes NaN (a broken controller), from a seeded stream."""

    fan = None

    def __init__(self, n: int | None = None, seed: int = 1) -> None:
        self.rng, self.n = np.random.default_rng(seed), n

    def update(self, theta_ref_deg, theta_deg, dt):
        shape = () if self.n is None else (self.n,)
        d = self.rng.uniform(-0.5, 1.5, size=(2, *shape))
        d[self.rng.random(size=d.shape) < 0.05] = np.nan
        self.asked = d
        return (float(d[0]), float(d[1])) if self.n is None else (d[0].copy(), d[1].copy())

    def terms(self):
        return {"asked_left": self.asked[0], "asked_right": self.asked[1]}


def hottest(rec) -> np.ndarray:
    return np.maximum(rec["temp_left_c"], rec["temp_right_c"])


def test_full_duty_forever_stays_below_the_limit_with_the_guard_and_passes_it_without():
    p = JointParams()
    guarded = run_loop(SimPlant(p), FullDuty(), lambda t: 0.0, 20.0, p.control.period_s, guard=ThermalGuard(p))
    bare = run_loop(SimPlant(p), FullDuty(), lambda t: 0.0, 20.0, p.control.period_s)
    # the nominal twin cools faster than the guard's observer (80 % of its convection): it stays
    # below the limit by more than the margin's share of the hold (at least 0.5 K at the peak)
    assert hottest(guarded).max() <= LIMIT_C - 0.5
    assert hottest(bare).max() > 300.0  # unguarded, the wires run away (Eq. 9's steady state ~350 C)
    # it acted: from the first time the estimate neared the limit on, a cap below full duty
    active = guarded["guard_active"] > 0
    assert active.any() and 0.3 < guarded["time_s"][np.argmax(active)] < 1.0  # ~0.6 s at 159 K/s
    assert np.all(guarded["duty_left"][active] < 1.0)


def test_a_plant_with_exactly_the_margins_convection_meets_the_limit_and_does_not_pass_it():
    p = JointParams()
    margin = p.control.guard_conv_margin
    worst = pessimistic(p, margin)  # the slowest-cooling plant the guard is stated to cover
    rec = run_loop(SimPlant(worst), FullDuty(), lambda t: 0.0, 30.0, p.control.period_s, guard=ThermalGuard(p))
    # the guard's observer is this plant's heat law at the control period (h frozen over 10 ms, the
    # twin's at 0.5 ms, and 6 ms later): the same to 0.05 K
    assert hottest(rec).max() <= LIMIT_C + 0.05
    assert hottest(rec)[-100:].min() > LIMIT_C - 0.5  # and it holds the wire at the limit, not far below


def test_the_guard_never_raises_a_duty_and_a_nan_stays_nan():
    p = JointParams()
    ctrl = RandomDuty()
    rec = run_loop(SimPlant(p), ctrl, lambda t: 0.0, 30.0, p.control.period_s, guard=ThermalGuard(p))
    for side in ("left", "right"):
        asked, sent = rec[f"asked_{side}"], rec[f"duty_{side}"]
        assert np.array_equal(np.isnan(asked), np.isnan(sent))
        ok = ~np.isnan(asked)
        assert np.all(sent[ok] <= asked[ok])
        # lowered exactly to the cap where the controller asked more, left alone elsewhere
        over = ok & (asked > rec[f"guard_cap_{side}"])
        np.testing.assert_array_equal(sent[over], rec[f"guard_cap_{side}"][over])
        np.testing.assert_array_equal(sent[ok & ~over], asked[ok & ~over])
    assert (rec["guard_active"] > 0).any() and hottest(rec).max() <= LIMIT_C


def test_a_batched_guard_gives_each_variant_its_single_run():
    p = JointParams()
    variants = [p, p.with_overrides({"thermal.h0_forced_w_m2_c": 60.0}), p.with_overrides({"thermal.ambient_c": 30.0})]
    batch = run_loop(BatchPlant(variants), FullDuty(), lambda t: 0.0, 3.0, p.control.period_s,
                     guard=ThermalGuard(variants), keep_partial=False)
    for i, v in enumerate(variants):
        one = run_loop(SimPlant(v), FullDuty(), lambda t: 0.0, 3.0, p.control.period_s, guard=ThermalGuard(v))
        mine = batch.variant(i)
        for col in ("duty_left", "guard_cap_left", "t_guard_left_c", "temp_left_c", "theta_deg"):
            np.testing.assert_allclose(mine[col], one[col], rtol=0, atol=1e-12, err_msg=col)


def test_the_paper_pi_is_untouched_on_the_nominal_twin():
    p = JointParams()
    on = run_experiment("sine", SimPlant(p), p, freq=0.1)
    off = run_experiment("sine", SimPlant(p), p, freq=0.1, guard=False)
    assert on.meta["guard"]["on"] and on.meta["guard"]["guard_active_s"] == 0.0
    assert not off.meta["guard"]["on"]
    assert on.metrics == off.metrics
    assert on.meta["guard"]["peak_temp_c"] == pytest.approx(101.5, abs=1.0) and not on.meta["guard"]["over_limit"]


def test_the_run_summary_reports_the_guard_and_a_run_that_passed_the_limit(tmp_path, capsys):
    assert main(["open-loop", "--out", str(tmp_path / "on"), "--no-figure"]) == 0
    text = capsys.readouterr().out
    assert "thermal guard: capped the duty for" in text and "PASSED" not in text
    g = json.loads((tmp_path / "on" / "summary.json").read_text())["meta"]["guard"]
    assert g["on"] and g["guard_active_s"] > 0 and g["peak_temp_c"] <= LIMIT_C
    assert main(["open-loop", "--out", str(tmp_path / "off"), "--no-figure", "--no-guard"]) == 0
    text = capsys.readouterr().out
    assert "thermal guard: off" in text and "PASSED THE LIMIT" in text
    g = json.loads((tmp_path / "off" / "summary.json").read_text())["meta"]["guard"]
    assert not g["on"] and g["over_limit"] == 1.0 and g["peak_temp_c"] > 200
    # the limit is a parameter: a lower one is met too
    assert main(["open-loop", "--out", str(tmp_path / "low"), "--no-figure", "--set", "control.wire_limit_c=100"]) == 0
    g = json.loads((tmp_path / "low" / "summary.json").read_text())["meta"]["guard"]
    assert g["limit_c"] == 100.0 and g["peak_temp_c"] <= 100.0


def test_compare_controllers_exits_3_when_a_run_passed_the_limit(tmp_path, capsys):
    # plants the guard's margin covers (h0 x 2 cools faster than the design); h0 x 0.5 is outside it
    args = ["compare-controllers", "--add", "hot=pulse", "--only", "hot", "--runs", "sine-0.1", "--plants",
            "h0x2", "--duration", "3", "--jobs", "1", "--no-figure"]
    assert main(args + ["--out", str(tmp_path / "off"), "--no-guard"]) == 3
    err = capsys.readouterr().err
    assert "passed the wire temperature limit 120 C" in err
    summary = json.loads((tmp_path / "off" / "summary.json").read_text())
    assert {r["plant"] for r in summary["over_limit"]} == {"nominal", "h0x2"}
    assert main(args + ["--out", str(tmp_path / "on")]) == 0  # the guard on: the 2 s full-power pulse is cut
    out = capsys.readouterr().out
    assert "seconds the thermal guard capped a duty" in out


def test_a_batch_run_has_the_guard_on_by_default():
    p = JointParams()
    runs = run_batch("sine", [p, p], duration=2.0, freq=0.1)
    assert all(r.meta["guard"]["on"] for r in runs) and "guard_cap_left" in runs[0].recording.columns


def test_a_run_cut_before_its_first_tick_has_a_guard_summary_without_numbers():
    from smajoint_mj.core.metrics import safety_metrics
    from smajoint_mj.experiments.loop import Recording

    assert safety_metrics(Recording(), LIMIT_C) == {}
