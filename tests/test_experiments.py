"""The experiments' definitions against the paper's text (Section 4.2-4.4).

Each definition is checked through what a run actually uses (the reference evaluated at the
loop's sample times, the open-loop controller's duties tick by tick, the default durations,
the controller an experiment builds), not only through the constants, so that a mistake
in either is caught. The expected values are rebuilt here from the paper's words.
"""
from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from controllers import PI_PRESETS, AntagonisticPI, OpenLoopPulse
from smajoint_mj.core.params import PRESETS, JointParams
from smajoint_mj.experiments import paper as X
from smajoint_mj.experiments.loop import Recording, tick_count

PERIOD_S = JointParams().control.period_s  # 10 ms


def sample_times(duration_s: float) -> np.ndarray:
    return np.arange(tick_count(duration_s, PERIOD_S)) * PERIOD_S


def section_4_3_levels() -> list[float]:
    """Section 4.3, word for word: 'gradually increasing the rotation angle from 0 deg in increments
    of 10 deg every 5 s until it attained 30 deg. Afterward, the angle was decreased from 30 deg in
    decrements of 10 deg every 5 s until it reached -30 deg. Ultimately, it was increased from
    -30 deg in increments of 10 deg every 5 s until it returned to 0 deg.'"""
    levels, angle = [], 0
    for target, inc in ((30, 10), (-30, -10), (0, 10)):
        while angle != target:
            angle += inc
            levels.append(angle)
    return levels


# --- Section 4.3: the staircase ----------------------------------------------------------
def test_section_4_3_staircase_levels_and_period():
    levels = section_4_3_levels()
    assert levels == [10, 20, 30, 20, 10, 0, -10, -20, -30, -20, -10, 0]
    assert list(X.STEP_LEVELS_DEG) == levels
    assert X.STEP_PERIOD_S == 5.0  # "every 5 s"
    assert X.default_duration("step") == 5.0 * len(levels)  # 60 s: every level held for 5 s


def test_section_4_3_reference_at_every_sample_of_the_run():
    levels = section_4_3_levels()
    ref = X.make_reference("step")
    t = sample_times(X.default_duration("step"))
    got = np.array([ref(x) for x in t])
    want = np.array([levels[min(int(round(x, 6) // 5.0), len(levels) - 1)] for x in t], float)
    np.testing.assert_array_equal(got, want)
    assert got[-1] == 0.0  # the run ends back at 0 deg ("until it returned to 0 deg")
    assert got[0] == 10.0  # the first step (0 -> 10 deg) is at t = 0, from the joint at rest at 0
    # each level lasts exactly 500 ticks of 10 ms (the last one 501: it includes t = 60 s)
    assert [int(np.sum(got[(t >= 5 * k - 1e-9) & (t < 5 * (k + 1) - 1e-9)] == lvl))
            for k, lvl in enumerate(levels)] == [500] * len(levels)
    assert X.staircase(1e6) == 0.0  # held after the last step


def test_section_4_3_phases_follow_the_staircase():
    # "the increase process in the first phase ... the decrease process in the second phase ...
    # the increase process in the third phase": the phases are the runs of steps in one direction.
    levels = [0] + section_4_3_levels()
    direction = [np.sign(b - a) for a, b in itertools.pairwise(levels)]
    assert [direction[i] for i in X.STEP_PHASES["increase_1"]] == [1, 1, 1]
    assert [direction[i] for i in X.STEP_PHASES["decrease"]] == [-1] * 6
    assert [direction[i] for i in X.STEP_PHASES["increase_2"]] == [1, 1, 1]
    covered = sorted(i for r in X.STEP_PHASES.values() for i in r)
    assert covered == list(range(12))


def test_section_4_3_step_experiment_uses_the_step_gains():
    pi = X.make_controller("step")
    assert isinstance(pi, AntagonisticPI)
    # "kP1 = kP2 = 0.125 and kI1 = kI2 = 0.0004", kC = kI / kP (Section 3.3)
    for side in (pi.left, pi.right):
        assert (side.kp, side.ki) == (0.125, 0.0004) and side.kc == pytest.approx(0.0004 / 0.125)
    left, right = pi.update(4.0, 0.0, PERIOD_S)  # a 4 deg error: u = 0.125 * 4 = 0.5 on the left
    assert (left, right) == (pytest.approx(0.5), 0.0)
    assert pi.left.integral == pytest.approx(0.0004 * 4.0 * PERIOD_S)


# --- Section 4.4: the sines --------------------------------------------------------------
@pytest.mark.parametrize("freq", [0.05, 0.1])  # "frequencies ... were 0.05 Hz and 0.1 Hz"
def test_section_4_4_sine_amplitude_frequency_and_phase(freq):
    assert X.SINE_AMPLITUDE_DEG == 30.0  # "amplitudes set to 30 deg for both frequencies"
    ref = X.make_reference("sine", freq)
    duration = X.default_duration("sine", freq)
    assert duration == pytest.approx(2.0 / freq)  # two periods (the paper's figures show two)
    t = sample_times(duration)
    got = np.array([ref(x) for x in t])
    # The paper gives no phase: the choice is a sine, at 0 deg and rising at t = 0, so that the
    # joint starts at rest on its reference.
    np.testing.assert_allclose(got, 30.0 * np.sin(2 * np.pi * freq * t), atol=1e-12)
    assert got.max() == pytest.approx(30.0, abs=1e-6) and got.min() == pytest.approx(-30.0, abs=1e-6)
    assert got[0] == 0.0 and got[1] > 0
    assert t[np.argmax(got)] == pytest.approx(0.25 / freq, abs=PERIOD_S)  # peak a quarter period in
    np.testing.assert_allclose([X.sinusoid(freq)(x) for x in t], got, atol=0)


def test_section_4_4_sine_experiment_uses_the_tracking_gains():
    pi = X.make_controller("sine")
    # "kP1 = kP2 = 0.3 and kI1 = kI2 = 0.1"
    for side in (pi.left, pi.right):
        assert (side.kp, side.ki) == (0.3, 0.1) and side.kc == pytest.approx(0.1 / 0.3)
    left, right = pi.update(0.0, 2.0, PERIOD_S)  # 2 deg above: the right side pulls, 0.3 * 2
    assert (left, right) == (0.0, pytest.approx(0.6))


def test_pi_presets_are_the_papers_gains():
    assert (PI_PRESETS["step"].kp, PI_PRESETS["step"].ki) == (0.125, 0.0004)  # Section 4.3
    assert (PI_PRESETS["tracking"].kp, PI_PRESETS["tracking"].ki) == (0.3, 0.1)  # Section 4.4
    assert "4.3" in PI_PRESETS["step"].source and "4.4" in PI_PRESETS["tracking"].source


# --- Section 4.2: the open-loop pulse ----------------------------------------------------
def test_section_4_2_open_loop_pulse_side_voltage_and_length():
    # "single-sided SMA wires heating at an actuating voltage of 4.5 V, over a total time of 15 s.
    # During this period, the power-on heating time was 2 s"
    assert X.OPEN_LOOP_ON_S == 2.0 and X.OPEN_LOOP_DURATION_S == 15.0
    assert X.default_duration("open-loop") == 15.0
    ctrl = X.make_controller("open-loop")
    assert isinstance(ctrl, OpenLoopPulse)
    t = sample_times(X.default_duration("open-loop"))
    duties = np.array([ctrl.update(0.0, 0.0, PERIOD_S) for _ in t])
    on = t < 2.0 - 1e-9
    assert np.all(duties[on, 0] == 1.0) and np.all(duties[~on, 0] == 0.0)  # left: 2 s at full duty
    assert np.all(duties[:, 1] == 0.0)  # the right side is never powered
    assert int(on.sum()) == 200 and len(t) == 1501
    # full duty on the 4.5 V supply (Section 4.1, 4.2) is the 4.5 V the paper applies
    assert JointParams().drive.supply_voltage_v * ctrl.duty == 4.5
    assert X.make_reference("open-loop")(3.0) == 0.0


def test_open_loop_metrics_read_the_power_off_time():
    t = sample_times(15.0)
    theta = np.where(t < 4.0, 10.0 * t, 0.0)
    rec = Recording({"time_s": t, "theta_deg": theta, "theta_ref_deg": 0 * t})
    out = X.compute_metrics("open-loop", rec, None, JointParams())
    assert out["angle_at_power_off_deg"] == pytest.approx(20.0)  # at t = 2 s, Section 4.2
    assert out["peak_angle_deg"] == pytest.approx(39.9) and out["final_angle_deg"] == 0.0


def test_step_metrics_read_the_staircase_period_and_phases():
    t = sample_times(60.0)
    ref = np.array([X.staircase(x) for x in t])
    rec = Recording({"time_s": t, "theta_deg": ref - 1.0, "theta_ref_deg": ref})
    out = X.compute_metrics("step", rec, None, JointParams())
    assert out["rmse_deg"] == pytest.approx(1.0)
    assert "response_time_step12_s" in out and "response_time_step13_s" not in out
    assert {"response_time_increase_1_s", "response_time_decrease_s", "response_time_increase_2_s"} <= set(out)


def test_paper_values_are_the_numbers_printed_in_section_4():
    pv = {k: {m: v for m, (v, _) in d.items()} for k, d in X.PAPER_VALUES.items()}
    assert pv["step"] == {"rmse_deg": 2.84, "response_time_mean_s": 0.77, "response_time_increase_1_s": 0.37,
                          "response_time_decrease_s": 0.95, "response_time_increase_2_s": 0.78}  # 4.3
    assert pv["sine-0.05"] == {"rmse_deg": 0.77, "peak_abs_error_deg": 2.56}  # Section 4.4, Fig. 10
    assert pv["sine-0.1"] == {"rmse_deg": 0.93, "peak_abs_error_deg": 2.77}  # Section 4.4, Fig. 11
    assert pv["open-loop"] == {"peak_angle_deg": 30.0, "final_angle_deg": 0.0}  # Section 4.2, Fig. 8
    for key, d in X.PAPER_VALUES.items():
        for metric, (_, source) in d.items():
            assert "Section" in source, (key, metric)


def test_unknown_experiment_names_are_refused():
    for fn in (X.default_duration, X.make_controller, X.make_reference):
        with pytest.raises(KeyError, match="unknown experiment 'nope'"):
            fn("nope")


# --- the registry entries (what every command reads) ---------------------------------------
def test_registry_entries_match_the_papers_runs():
    reg = X.EXPERIMENTS
    assert list(reg)[:3] == ["open-loop", "step", "sine"]  # the paper's; others may follow
    # Section 4.4: 0.05 and 0.1 Hz are the runs `smajoint paper` makes; 0.05 Hz is the default
    assert [o.freq_hz for o in reg["sine"].paper_runs] == [0.05, 0.1]
    assert reg["sine"].resolve().freq_hz == 0.05
    assert reg["sine"].key(reg["sine"].resolve()) == "sine-0.05"
    # Section 4: forced convection in every experiment (4.3, 4.4 say so; 4.2 does not say)
    assert all(e.fan for e in reg.values())
    assert [reg[n].figure for n in ("open-loop", "step", "sine")] == ["Fig. 8", "Fig. 9", "Fig. 10-11"]
    # only the paper's four runs are in `smajoint paper` (Section 4.2-4.4)
    assert [(e.name, o.freq_hz) for e in reg.values() for o in e.paper_runs] == [
        ("open-loop", None), ("step", None), ("sine", 0.05), ("sine", 0.1)]
    # Section 4.2's pulse: left side (0), full duty, 2 s; the board's budget must allow 2 s of it
    assert dict(reg["open-loop"].gains) == {"on_time_s": 2.0, "duty": 1.0, "side": 0.0}
    assert reg["open-loop"].full_power_s >= 2.0 and not reg["open-loop"].closed_loop
    assert dict(reg["step"].gains) == {"kp": 0.125, "ki": 0.0004}  # Section 4.3
    assert dict(reg["sine"].gains) == {"kp": 0.3, "ki": 0.1}  # Section 4.4
    # the single step is Section 4.3's first: 0 -> 10 deg, held one step period, the step gains
    single = reg["single-step"]
    assert single.duration_s(single.resolve()) == 5.0 and dict(single.gains) == dict(reg["step"].gains)
    assert {single.reference(single.resolve())(x) for x in sample_times(5.0)} == {10.0}
    for name, e in reg.items():  # the entry's own duration and reference are the ones tested above
        opts = e.resolve()
        assert e.duration_s(opts) == X.default_duration(name)
        assert [e.reference(opts)(x) for x in (0.0, 7.3, 42.0)] == [X.make_reference(name)(x)
                                                                    for x in (0.0, 7.3, 42.0)]


# --- the same definitions through a real run ---------------------------------------------
@pytest.fixture(scope="module")
def fast_params():
    return PRESETS["fast"]  # the definitions do not depend on the physics; 2.5x fewer steps


def test_open_loop_run_drives_the_left_side_for_two_seconds(fast_params):
    from smajoint_mj.sim.plant import SimPlant

    run = X.run_experiment("open-loop", SimPlant(fast_params), fast_params, guard=False)
    t, left, right = run.recording["time_s"], run.recording["duty_left"], run.recording["duty_right"]
    assert t[-1] == pytest.approx(15.0) and len(t) == 1501
    np.testing.assert_array_equal(left, np.where(t < 2.0 - 1e-9, 1.0, 0.0))
    assert not right.any()
    assert np.all(run.recording["fan"] == 1.0)  # Section 4: forced convection throughout
    assert run.meta["duration_s"] == 15.0 and run.paper_key == "open-loop"
    # with the thermal guard (the default) the 2 s at full power is cut where the wire would pass
    # 120 C: the program asks the same, the pins get less, the wire stays below the limit
    guarded = X.run_experiment("open-loop", SimPlant(fast_params), fast_params)
    g = guarded.meta["guard"]
    assert g["on"] and 0 < g["guard_first_active_s"] < 2.0 and g["guard_max_cut"] > 0.5
    assert np.all(guarded.recording["duty_left"] <= left) and g["peak_temp_c"] <= 120.0
    assert run.meta["guard"]["peak_temp_c"] > 200.0  # unguarded, Fig. 8's pulse takes it far past


def test_step_and_sine_runs_follow_their_references(fast_params):
    from smajoint_mj.sim.plant import SimPlant

    run = X.run_experiment("step", SimPlant(fast_params), fast_params)
    t = run.recording["time_s"]
    levels = section_4_3_levels()
    want = [levels[min(int(round(x, 6) // 5.0), 11)] for x in t]
    assert t[-1] == pytest.approx(60.0)
    np.testing.assert_array_equal(run.recording["theta_ref_deg"], want)
    assert run.metrics["rmse_deg"] == pytest.approx(
        math.sqrt(np.mean((run.recording["theta_ref_deg"] - run.recording["theta_deg"]) ** 2)))

    sine = X.run_experiment("sine", SimPlant(fast_params), fast_params, duration=2.0)
    assert sine.meta["freq_hz"] == 0.05 and sine.paper_key == "sine-0.05"  # the default frequency
    ts = sine.recording["time_s"]
    np.testing.assert_allclose(sine.recording["theta_ref_deg"], 30 * np.sin(2 * np.pi * 0.05 * ts), atol=1e-12)


# --- how the experiment functions pass their options on (each found by a surviving mutant) ----
def test_options_refuse_what_an_experiment_does_not_take():
    for fn in (X.options, X.default_duration, X.make_reference):
        with pytest.raises(ValueError, match="step takes no seed option"):
            fn("step", seed=3)
        with pytest.raises(ValueError, match="open-loop takes no freq option"):
            fn("open-loop", freq=0.1)
    assert X.options("sine", freq=0.1).freq_hz == 0.1 and X.options("sine").freq_hz == 0.05
    assert X.default_duration("sine", 0.5) == 4.0


def test_experiment_gains_apply_only_to_its_own_controller():
    pulse = X.make_controller("step", controller="pulse")  # the step's kp/ki are not the pulse's
    assert isinstance(pulse, OpenLoopPulse) and (pulse.on_time_s, pulse.duty, pulse.side) == (2.0, 1.0, "left")
    pi = X.make_controller("step", gains={"kp": 0.5})  # gains override the experiment's
    assert (pi.left.kp, pi.left.ki) == (0.5, 0.0004)
    right = X.make_controller("open-loop", gains={"side": 1.0})
    assert right.update(0.0, 0.0, PERIOD_S) == (0.0, 1.0)


def test_n_ticks_of_the_default_and_given_durations():
    p = JointParams()
    assert X.n_ticks("step", p, None) == 6001  # 60 s at 10 ms, both ends included
    assert X.n_ticks("open-loop", p, None) == 1501
    assert X.n_ticks("sine", p, None, 0.1) == 2001  # two periods of 0.1 Hz
    assert X.n_ticks("sine", p, 1.0) == 101
    with pytest.raises(ValueError, match="step takes no seed option"):
        X.n_ticks("step", p, None, seed=2)


def test_compute_metrics_of_an_empty_and_a_one_row_recording():
    p = JointParams()
    assert X.compute_metrics("open-loop", Recording({"time_s": np.array([]), "theta_deg": np.array([])}), None, p) == {}
    one = X.compute_metrics("open-loop", Recording({"time_s": np.array([0.0]), "theta_deg": np.array([3.0])}), None, p)
    assert one["peak_angle_deg"] == 3.0 and one["final_angle_deg"] == 3.0


def test_design_sweep_rows_and_meta():
    p = JointParams()
    run = X.design_sweep(p, lengths_mm=(80, 100), dr_mm=(2.0, 4.0))
    rec = run.recording
    assert run.name == "design-sweep" and run.meta == {"experiment": "design-sweep", "strain": 0.02}
    assert all(rec[k].dtype == np.float64 for k in rec.columns)
    assert list(rec["length_mm"]) == [80, 80, 100, 100] and list(rec["dr_mm"]) == [2.0, 4.0, 2.0, 4.0]
    # Eq. 12: theta = 2 l eps / (r1 - r2): 80 mm, 2 %, 2 mm -> 91.67 deg
    assert rec["angle_eq12_deg"][0] == pytest.approx(math.degrees(2 * 0.08 * 0.02 / 0.002))
    # the model's own transmission, per radius difference: ~ (r1 - r2) / 2 x 1.0109 (the strands
    # converge on the bearing; tests/test_model.py measures 1.0109 at 2 mm)
    tr = rec["transmission_mm_per_rad"]
    assert tr[0] == pytest.approx(1.0 * 1.0109, rel=2e-3) and tr[0] == tr[2]
    assert tr[1] == pytest.approx(2.0 * 1.0109, rel=1e-2)
    assert rec["angle_model_deg"][0] == pytest.approx(math.degrees(0.08 * 0.02 / (tr[0] * 1e-3)))
    other = X.design_sweep(p, lengths_mm=(100, 80), dr_mm=(4.0, 2.0))  # (80, 2) is the last row here
    assert other.metrics["angle_l80_dr2_deg"] == float(other.recording["angle_model_deg"][-1])
    assert set(other.metrics) == {"angle_l80_dr2_deg", "angle_l80_dr2_eq12_deg"}
    assert other.metrics["angle_l80_dr2_deg"] == pytest.approx(run.metrics["angle_l80_dr2_deg"])
    half = X.design_sweep(p, lengths_mm=(80,), dr_mm=(2.0,), strain=0.01)
    assert half.metrics["angle_l80_dr2_eq12_deg"] == pytest.approx(run.metrics["angle_l80_dr2_eq12_deg"] / 2)
    assert half.meta["strain"] == 0.01


def test_run_experiment_passes_its_arguments_on(fast_params):
    from smajoint_mj.sim.plant import SimPlant

    ticks = []
    run = X.run_experiment("sine", SimPlant(fast_params), fast_params, freq=1.0,
                           on_tick=lambda k, row: ticks.append(k))
    t = run.recording["time_s"]
    assert t[-1] == pytest.approx(2.0) and len(t) == 201  # the default: two periods of 1 Hz
    assert ticks == list(range(201))
    np.testing.assert_allclose(run.recording["theta_ref_deg"], 30 * np.sin(2 * np.pi * 1.0 * t), atol=1e-12)
    guard = run.meta.pop("guard")
    assert run.meta == {"experiment": "sine", "duration_s": 2.0, "period_s": 0.01, "interrupted": False,
                        "error": "", "freq_hz": 1.0}
    assert guard["on"] and guard["limit_c"] == 120.0 and guard["peak_temp_c"] <= 120.0
    own = OpenLoopPulse(on_time_s=0.5, side="right")  # a controller given is the one that runs
    run = X.run_experiment("step", SimPlant(fast_params), fast_params, duration=1.0, controller=own)
    assert len(run.recording) == 101
    assert not run.recording["duty_left"].any() and run.recording["duty_right"][:50].min() == 1.0
    with pytest.raises(ValueError, match="step takes no seed option"):
        X.run_experiment("step", SimPlant(fast_params), fast_params, duration=1.0, seed=1)


def test_run_names_and_a_fresh_registry():
    from smajoint_mj.experiments.spec import Registry

    sine, step = X.EXPERIMENTS["sine"], X.EXPERIMENTS["step"]
    assert sine.label(sine.resolve()) == "sine-0.05hz" and sine.key(sine.resolve()) == "sine-0.05"
    assert step.label(step.resolve()) == "step" and step.key(step.resolve()) == "step"
    reg = Registry([step, sine])
    assert list(reg) == ["step", "sine"] and len(reg) == 2 and reg["sine"] is sine
    assert len(Registry()) == 0
    with pytest.raises(KeyError, match=r"unknown experiment 'x' \(known: step, sine\)"):
        reg["x"]


def test_an_experiment_with_a_seed_option_resolves_it():
    import dataclasses

    from smajoint_mj.experiments.spec import Registry, RunOptions

    seeded = dataclasses.replace(X.EXPERIMENTS["step"], name="seeded", options=("seed",),
                                 defaults=RunOptions(seed=5))
    assert seeded.resolve().seed == 5 and seeded.resolve(RunOptions(seed=3)).seed == 3
    assert seeded.resolve(RunOptions(seed=0)).seed == 0  # 0 is a seed, not "unset"
    reg = Registry([seeded])
    with pytest.raises(ValueError) as err:
        reg.add(seeded)
    assert str(err.value) == "experiment 'seeded' is already registered"
