"""The controllers that run in the firmware (hardware/onboard.py, `hil --onboard --controller NAME`).

What is checked: the firmware's table is the generated one; a program carries exactly the host
object's gains, design model and guard, and refuses what the board cannot run; through the real
compiled firmware in simavr, each law's duties equal the host's Python law fed the board's own
samples (the float32 port against the float64 original, sample by sample), the on-board guard caps
like the host's, the board refuses a law whose values were not sent or are out of bounds, and a
closed loop on the board tracks like the same controller on the twin.
"""
import math

import numpy as np
import pytest
from hw_support import RawLink

from controllers.cascade import SafeBiasPI, ThermalCascade
from controllers.guard import ThermalGuard
from controllers.pi import AntagonisticPI, DifferentialPI
from controllers.registry import CONTROLLERS, load_controller_file, make_controller
from hardware import onboard
from hardware import protocol as P
from hardware.emulator import FIRMWARE_DIR
from smajoint_mj.core.params import ZERO_C_K, JointParams

TUNED = FIRMWARE_DIR.parents[1] / "controllers" / "tuned"


# ---- the program (no toolchain needed) ---------------------------------------------------------
def test_the_firmware_header_is_the_generated_table():
    text = (FIRMWARE_DIR / "onboard_params.h").read_text()
    assert text == onboard.c_header(), "regenerate: python -m hardware.onboard > hardware/firmware/onboard_params.h"


def test_the_boards_timing_is_the_twins():
    from test_hw_enums import firmware_const

    assert firmware_const("ACTUATION_DELAY_MS") == onboard.ACTUATION_DELAY_MS
    assert firmware_const("CTRL_BUDGET_US") == onboard.CTRL_BUDGET_US
    assert onboard.ACTUATION_DELAY_MS == round(JointParams().control.actuation_delay_s * 1000)


def test_the_three_laws_share_the_gain_bounds_the_board_checks():
    """PI_CONFIG's kP, kI, kC are checked against one set of bounds (KP_MAX ...): the registry's
    bounds of the three on-board laws must be that one set."""
    for key in ("kp", "ki", "kc"):
        bounds = {(CONTROLLERS[n].gains[key].lo, CONTROLLERS[n].gains[key].hi) for n in onboard.MODES}
        assert len(bounds) == 1, (key, bounds)


def test_a_program_carries_the_host_objects_values():
    p = JointParams()
    pi = onboard.program(AntagonisticPI(0.3, 0.1))
    assert (pi.law, pi.mode, pi.values, pi.guard) == ("pi", 1, (), False)
    assert (pi.kp, pi.ki) == (0.3, 0.1) and math.isclose(pi.kc, 0.1 / 0.3)
    signed = onboard.program(DifferentialPI(0.8, 0.5, kff=0.02))
    assert signed.mode == 2 and signed.value("KFF") == 0.02
    name, gains = load_controller_file(TUNED / "safe-bias-pi-sine-0.1.toml")
    law = make_controller(name, gains, p)
    guard = ThermalGuard(p)
    prog = onboard.program(law, guard)
    sent = {onboard.PARAMS[i].name for i, _ in prog.values}
    assert set(onboard.REQUIRED[3]) | set(onboard.GUARD_REQUIRED) <= sent
    si = p.si()
    # against the parameters themselves, not the code that sends them
    assert math.isclose(prog.value("T_MAX_K"), gains["t_max_c"] + ZERO_C_K)
    assert math.isclose(prog.value("MARGIN_K"), gains["margin_k"])
    assert math.isclose(prog.value("AS"), si.As) and math.isclose(prog.value("C_A"), si.C_A)
    assert math.isclose(prog.value("HEAT_CAP"), si.mass * si.cp)
    assert math.isclose(prog.value("STRAIN_PER_RAD"), (si.r1 - si.r2) / (2 * si.length))
    # the guard's convection is sent unscaled: the board scales it by the margin itself
    assert math.isclose(prog.value("H0_FORCED"), si.h0_forced)
    assert math.isclose(prog.value("GUARD_LIMIT_K"), p.control.wire_limit_c + ZERO_C_K)
    assert math.isclose(prog.value("GUARD_CONV_MARGIN"), p.control.guard_conv_margin)
    assert prog.guard_limit_c == pytest.approx(p.control.wire_limit_c)


def test_a_program_refuses_what_the_board_cannot_run():
    with pytest.raises(onboard.OnboardError, match="'cascade' runs on the PC only"):
        onboard.program(ThermalCascade(), name="cascade")
    with pytest.raises(onboard.OnboardError, match="one set of gains"):
        pi = AntagonisticPI(0.3, 0.1)
        pi.right.kp = 0.5
        onboard.program(pi)
    law = SafeBiasPI()
    law.window_gain = np.asarray(5000.0)  # past the registry's bound (the board's too)
    with pytest.raises(onboard.OnboardError, match="window_gain = 5000"):
        onboard.program(law)
    other = JointParams().with_overrides({"thermal": {"h0_forced_w_m2_c": 120.0}})
    with pytest.raises(onboard.OnboardError, match="design model"):
        onboard.program(SafeBiasPI(JointParams()), ThermalGuard(other))


# ---- through the real firmware ------------------------------------------------------------------
def _board_run(prog, reference, seconds, params=None):
    """The samples of an on-board run of ``prog`` following ``reference(t)`` for ``seconds``."""
    from hardware.connect import open_serial_plant

    params = params or JointParams()
    with open_serial_plant(emulate=True, params=params, onboard=prog) as plant:
        n = round(seconds / 0.01)
        for k in range(n):
            plant.set_reference(reference((k + 1) * 0.01))  # the next tick's, as the run loop sends it
            plant.write(0, 0, True)
            plant.wait_until((k + 1) * 0.01)
            plant.read()
        status = plant.status()
        samples = [s for s in plant.samples if s.flags & P.F_ONBOARD]
        cal = plant.calibration
    return samples, status, cal


def _replay(samples, cal, law, guard=None, reference=None):
    """The host law's duty levels on the board's own samples, and the board's: the duty computed from
    sample k acts ACTUATION_DELAY_MS later, so sample k + 1 reports it. The board's reference at
    sample k is ``reference(k * 0.01)`` (0 at the first: before any set-point), which the sample
    echoes to 0.01 deg."""
    host = []
    for k, s in enumerate(samples):
        theta = cal.theta_deg(s.counts)
        ref = 0.0 if k == 0 or reference is None else reference(k * 0.01)
        if reference is None:
            ref = s.ref_cdeg / 100
        assert abs(ref - s.ref_cdeg / 100) <= 0.005 + 1e-9, (k, ref, s.ref_cdeg)  # the samples' alignment
        left, right = law.update(ref, theta, 0.01)
        if guard is not None:
            left, right = guard.limit(left, right, theta, bool(s.flags & P.F_FAN), 0.01)
        host.append((round(left * 255), round(right * 255)))
    board = [(s.duty_left, s.duty_right) for s in samples]
    return np.array(host[:-1]), np.array(board[1:])


def _sine_then_steps(t):
    return 20.0 * math.sin(2 * math.pi * 0.1 * t) if t < 6 else (15.0 if t < 9 else -10.0)


@pytest.mark.avr
@pytest.mark.parametrize("name", ["signed-pi", "safe-bias-pi"])
def test_each_law_on_the_board_is_the_host_law_sample_by_sample(name):
    p = JointParams()
    gains = load_controller_file(TUNED / f"{name}-sine-0.1.toml")[1]
    samples, status, cal = _board_run(onboard.program(make_controller(name, gains, p), ThermalGuard(p)),
                                      _sine_then_steps, 12.0)
    assert len(samples) > 1150
    host, board = _replay(samples, cal, make_controller(name, gains, p), ThermalGuard(p), _sine_then_steps)
    diff = np.abs(host - board)
    exact = float(np.mean(np.all(diff == 0, axis=1)))
    print(f"{name}: {exact:.2%} of {len(diff)} ticks to the level, worst {diff.max()} level(s); "
          f"longest control computation {status['ctrl_us_max']} us")
    # float32 on the board against float64 on the host: the odd tick one level off (the hold duty
    # amplifies a difference of its target by 1 / (1 - decay) ~ 480, one period of a 4.8 s time constant)
    assert exact > 0.97 and diff.max() <= 1
    assert board[:, 0].max() > 100 and board[:, 1].max() > 100  # both wires worked: not a trivial run
    angles = np.array([cal.theta_deg(s.counts) for s in samples])
    assert angles.max() > 12 and angles.min() < -8
    # the computation fits the 10 ms period (simavr counts the AVR's cycles: not this machine's speed)
    assert 0 < status["ctrl_us_max"] < 10_000


@pytest.mark.avr
def test_the_board_guard_caps_like_the_host_guard():
    """The paper's PI under a guard whose 60 C limit it keeps hitting: the board's capped duties are
    the host guard's, sample by sample."""
    p = JointParams().with_overrides({"control": {"wire_limit_c": 60.0}})
    law = AntagonisticPI(0.3, 0.1)
    samples, _, cal = _board_run(onboard.program(law, ThermalGuard(p)), lambda t: 25.0, 6.0, p)
    guard = ThermalGuard(p)
    host, board = _replay(samples, cal, AntagonisticPI(0.3, 0.1), guard)
    free, _ = _replay(samples, cal, AntagonisticPI(0.3, 0.1))
    # within one level: the cap is the floor of a value the board computes in float32, and while the
    # guard holds a wire at its limit that value sits on a level's edge
    diff = np.abs(host - board)
    print(f"guard: {np.mean(np.all(diff == 0, axis=1)):.2%} of {len(diff)} ticks to the level, worst {diff.max()}")
    assert diff.max() <= 1 and diff.mean() < 0.25
    assert (free[:, 0] - host[:, 0]).max() > 50, "the guard never acted: the comparison would be trivial"


@pytest.fixture
def link():
    from hardware.emulator import Emulator

    with Emulator() as emu:
        emu.step(1)
        link = RawLink(emu)
        link.step(5)
        link.frame(P.HELLO, 9, bytes([P.PROTO_VERSION]))
        link.step(15)
        assert len(link.take(P.HELLO_ACK)) == 1
        link.take()
        yield link
        link.close()


def _reply(link, type_, payload=b""):
    seq = link.frame(type_, 9, payload)
    link.step(25)
    frames = [f for f in link.take() if f.seq == seq and f.type != P.SAMPLE]  # (a SAMPLE's seq is its own)
    assert len(frames) == 1, frames
    f = frames[0]
    return P.ErrorPayload.parse(f.payload).name if f.type == P.ERROR else P.TYPE_NAMES[f.type]


@pytest.mark.avr
def test_the_board_refuses_a_law_it_was_not_given_or_a_value_out_of_bounds(link):
    prog = onboard.program(SafeBiasPI(), ThermalGuard(JointParams()))
    assert _reply(link, P.MODE, bytes([3])) == "BAD_VALUE"  # no values sent in this session
    assert _reply(link, P.MODE, bytes([4])) == "BAD_VALUE"  # no such law
    index = onboard.INDEX["WINDOW_GAIN"]
    hi = onboard.PARAMS[index].hi
    assert _reply(link, P.PARAM, P.param_payload(index, hi * 1.01)) == "BAD_VALUE"
    assert _reply(link, P.PARAM, P.param_payload(index, math.nan)) == "BAD_VALUE"
    assert _reply(link, P.PARAM, P.param_payload(len(onboard.PARAMS), 1.0)) == "BAD_VALUE"
    assert _reply(link, P.PI_CONFIG, P.pi_config_payload(101.0, 0.1, 0.3, 512.0, 1024 / 360, 1)) == "BAD_VALUE"
    assert _reply(link, P.PI_CONFIG, P.pi_config_payload(0.9, 0.6, 0.67, 512.0, 1024 / 360, 1)) == "ACK"
    missing = onboard.INDEX["STRAIN_PER_RAD"]  # safe-bias-pi's observer needs it, the signed PI does not
    for i, v in prog.values:
        if i != missing:
            assert _reply(link, P.PARAM, P.param_payload(i, v)) == "ACK"
    assert _reply(link, P.MODE, bytes([3])) == "BAD_VALUE"  # one value still missing
    assert _reply(link, P.MODE, bytes([2])) == "ACK"  # the signed PI needs only kFF
    last = (missing, prog.value("STRAIN_PER_RAD"))
    assert _reply(link, P.PARAM, P.param_payload(*last)) == "WRONG_MODE"  # not while a law runs
    assert _reply(link, P.MODE, bytes([0])) == "ACK"
    assert _reply(link, P.PARAM, P.param_payload(*last)) == "ACK"
    assert _reply(link, P.MODE, bytes([3])) == "ACK"


@pytest.mark.avr
@pytest.mark.slow
def test_safe_bias_pi_on_the_board_tracks_like_the_twin():
    """The closed loop on the board against the same controller on the twin (the PC's version on the
    emulated board equals the twin: tests/test_hw_closed_loop.py). The traces agree exactly until a
    float32 rounding flips one encoder count; from there the one-count limit cycles drift apart in
    phase, as they do on the PC alone when the reference is merely rounded to the set-point's 0.01 deg
    (docs/results/onboard.md has both numbers). So: the tracking metrics agree, the traces within
    the limit cycle's own scale."""
    from hardware.connect import open_serial_plant
    from smajoint_mj.experiments.board import FirstTickAtZero, onboard_program, run_hil
    from smajoint_mj.experiments.paper import make_guard, run_experiment
    from smajoint_mj.sim.plant import SimPlant

    p = JointParams()
    gains = load_controller_file(TUNED / "safe-bias-pi-sine-0.1.toml")[1]
    sim = run_experiment("sine", SimPlant(p), p, duration=15, freq=0.1, guard=make_guard(p),
                         controller=FirstTickAtZero(make_controller("safe-bias-pi", gains, p)))
    prog = onboard_program("sine", make_controller("safe-bias-pi", gains, p), make_guard(p))
    with open_serial_plant(emulate=True, params=p, onboard=prog) as plant:
        hil = run_hil("sine", plant, p, duration=15, freq=0.1, onboard=True)
    a, b = sim.recording["theta_deg"], hil.recording["theta_deg"]
    assert len(a) == len(b) and not hil.recording.interrupted
    rms = float(np.sqrt(np.mean((a - b) ** 2)))
    first = int(np.argmax(np.abs(a - b) > 0.01))
    print(f"on the board vs the twin: RMS {rms:.3f} deg, identical for the first {first} ticks; RMSE after "
          f"the start {hil.metrics['rmse_after_start_deg']:.3f} vs {sim.metrics['rmse_after_start_deg']:.3f}")
    assert first > 20
    assert abs(hil.metrics["rmse_after_start_deg"] - sim.metrics["rmse_after_start_deg"]) < 0.05
    assert rms < 0.35  # one encoder count
    assert hil.meta["hil"]["onboard"]["status"]["ctrl_us_max"] > 0
    assert hil.meta["hil"]["link"]["late"] == 0
