"""The real firmware in simavr: handshake, ADC, PWM, watchdog, full-power limit, reset, on-board PI.

Everything runs in lockstep (emulated time), so timings are exact to the 1 ms step.
"""
import math

import pytest
from hw_support import RawLink

from hardware import protocol as P
from hardware.bench import BenchClock, bench, hold, silent
from hardware.cosim import adc_mv_for_counts
from hardware.emulator import Emulator

pytestmark = pytest.mark.avr  # the real firmware in simavr (tests/conftest.py)


def test_handshake_reports_versions_limits_and_starts_100hz_samples():
    with bench(safety=P.SafetyConfig(watchdog_ms=300, max_duty_left=200)) as (emu, clock, plant):
        h = plant.hello
        assert (h.proto_version, h.fw_version, h.sample_period_ms, h.rx_buffer) == (P.PROTO_VERSION, 3, 10, 64)
        assert (h.pwm_levels, h.adc_bits) == (255, 10) and plant.window_bytes == 64 - 16
        assert plant.applied_safety.watchdog_ms == 300 and plant.applied_safety.max_duty_left == 200
        hold(plant, 0.5)
        times = [r.time_ms for r in plant.samples]
        assert all(b - a == 10 for a, b in zip(times, times[1:]))
        seqs = [r.seq for r in plant.samples]
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
        assert plant.stats.samples_lost == plant.stats.late == plant.parser.stats.rejected == 0


def test_handshake_with_wrong_version_is_refused_and_outputs_stay_zero():
    with Emulator() as emu:
        link = RawLink(emu)
        link.step(5)
        seq = link.frame(P.HELLO, 9, bytes([P.PROTO_VERSION + 1]))
        link.step(20)
        errors = link.take(P.ERROR)
        assert len(errors) == 1 and errors[0].seq == seq and errors[0].session == 9
        assert P.ErrorPayload.parse(errors[0].payload).name == "BAD_VERSION"
        # Not connected: a duty command is refused, nothing is driven, no samples come.
        seq = link.frame(P.SET, 9, P.set_payload(255, 255, True))
        out = link.step(50).outputs
        assert [P.ErrorPayload.parse(f.payload).name for f in link.take(P.ERROR)] == ["NOT_CONNECTED"]
        assert (out.pwm_left, out.pwm_right, out.fan) == (0, 0, False)
        assert link.take(P.SAMPLE) == []
        link.close()


@pytest.mark.parametrize("millivolts", [0, 3, 480, 1234, 2500, 2503, 3333, 4100, 4995, 5000])
def test_sample_counts_match_injected_voltage(millivolts):
    with bench(millivolts) as (emu, clock, plant):
        hold(plant, 0.05)
        expected = min(1023, math.floor(millivolts * 1024 / 5000))  # the ATmega328P's ADC
        assert abs(plant.last_sample.counts - expected) <= 1


def test_cosim_injection_gives_the_encoder_models_exact_counts():
    with bench() as (emu, clock, plant):
        for counts in list(range(0, 1024, 31)) + [511, 512, 1023]:
            clock.millivolts = adc_mv_for_counts(counts)
            hold(plant, 0.02)
            assert plant.last_sample.counts == counts


def test_duty_command_appears_on_the_pwm_pins():
    with bench() as (emu, clock, plant):
        hold(plant, 0.05, 0.3, 0.7, fan=True)
        o = clock.outputs
        assert (o.pwm_left, o.pwm_right, o.fan, o.led) == (round(0.3 * 255), round(0.7 * 255), True, True)
        assert (plant.last_sample.duty_left, plant.last_sample.duty_right) == (o.pwm_left, o.pwm_right)
        hold(plant, 0.05, 1.0, 0.0)  # 255 is a plain digital high on the pin
        assert (clock.outputs.pwm_left, clock.outputs.pwm_right, clock.outputs.fan) == (255, 0, False)
        hold(plant, 0.05, float("nan"), -3.0)  # nonsense duties are never driven
        assert (clock.outputs.pwm_left, clock.outputs.pwm_right) == (0, 0)


def test_max_duty_is_clamped_by_the_firmware():
    with bench(safety=P.SafetyConfig(max_duty_left=100, max_duty_right=50)) as (emu, clock, plant):
        hold(plant, 0.05, 1.0, 0.5)
        assert (clock.outputs.pwm_left, clock.outputs.pwm_right) == (100, 50)
        assert plant.last_sample.flags & P.F_CLAMPED


@pytest.mark.parametrize("watchdog_ms", [250, 100])
def test_watchdog_zeroes_both_duties_within_its_bound(watchdog_ms):
    with bench(safety=P.SafetyConfig(watchdog_ms=watchdog_ms)) as (emu, clock, plant):
        hold(plant, 0.2, 0.5, 0.4, fan=True)
        t_last_ms = plant.last_tx_s * 1000
        clock.events.clear()
        silent(plant, (watchdog_ms + 100) / 1000)
        off = [e for e in clock.events if e.pwm_left == 0 and e.pwm_right == 0]
        latency = off[0].t_us / 1000 - t_last_ms
        print(f"watchdog {watchdog_ms} ms: duties zero {latency:.0f} ms after the last command")
        # Bound: the watchdog, + ~1 ms for the command's bytes at 115200 baud, + the 1 ms tick.
        assert watchdog_ms <= latency <= watchdog_ms + 3
        assert plant.last_sample.flags & P.F_WATCHDOG
        assert plant.stats.watchdog_trips == 1
        # The next valid command clears it.
        hold(plant, 0.05, 0.2, 0.0)
        assert clock.outputs.pwm_left == 51 and not plant.last_sample.flags & P.F_WATCHDOG


def test_full_power_time_limit_trips_one_side_and_rearms_after_cooldown():
    cfg = P.SafetyConfig(max_full_ms=1000, cooldown_ms=1000)
    with bench(safety=cfg) as (emu, clock, plant):
        t_on = clock.t_ms
        clock.events.clear()
        hold(plant, 1.5, 1.0, 0.5)
        left_off = [e for e in clock.events if e.pwm_left == 0]
        on = [e for e in clock.events if e.pwm_left == 255][0]
        assert left_off, "full power never tripped"
        tripped_after = (left_off[0].t_us - on.t_us) / 1000
        assert 1000 <= tripped_after <= 1003
        assert clock.outputs.pwm_right == 128  # the other side keeps working
        assert plant.last_sample.flags & P.F_TRIP_LEFT and plant.stats.full_power_trips == 1
        # Still full power requested during the cool-down: stays off.
        hold(plant, 0.4, 1.0, 0.5)
        assert clock.outputs.pwm_left == 0
        # After the cool-down, a command below full power re-arms it.
        hold(plant, 0.2, 0.5, 0.5)
        assert clock.outputs.pwm_left == 128 and not plant.last_sample.flags & P.F_TRIP_LEFT
        assert t_on >= 0


def test_full_power_budget_counts_pulsed_full_power():
    """Full power with short breaks still trips: the budget only drains while below it."""
    with bench(safety=P.SafetyConfig(max_full_ms=500)) as (emu, clock, plant):
        for _ in range(8):
            hold(plant, 0.1, 1.0, 0.0)
            hold(plant, 0.02, 0.0, 0.0)
        assert plant.stats.full_power_trips == 1


def test_outputs_zero_from_reset_until_handshake_and_after_reset():
    with Emulator() as emu:
        r = emu.step(500)  # no host at all
        assert all((e.pwm_left, e.pwm_right, e.fan) == (0, 0, False) for e in r.events + [r.outputs])
        clock = BenchClock(emu)
        from hardware.serial_plant import SerialPlant
        plant = SerialPlant(emu.pty, clock=clock, session_seed=3).open()
        hold(plant, 0.1, 0.6, 0.6, fan=True)
        assert clock.outputs.pwm_left == 153
        emu.reset()  # a DTR reset / brown-out mid-run
        r = emu.step(1)
        assert (r.outputs.pwm_left, r.outputs.pwm_right, r.outputs.fan) == (0, 0, False)
        # The host keeps commanding the old session: the rebooted board ignores it.
        for _ in range(10):
            plant.inject(P.encode(P.SET, plant.session, 999, P.set_payload(255, 255, True)))
            r = emu.step(10, plant.tx_bytes)
            assert all((e.pwm_left, e.pwm_right) == (0, 0) for e in r.events + [r.outputs])
        plant.close()


def test_close_sends_bye_and_the_board_drops_to_zero():
    with Emulator() as emu:
        clock = BenchClock(emu)
        from hardware.serial_plant import SerialPlant
        with SerialPlant(emu.pty, clock=clock, session_seed=4) as plant:
            hold(plant, 0.1, 0.8, 0.1, fan=True)
            assert clock.outputs.pwm_left == 204
        assert (clock.outputs.pwm_left, clock.outputs.pwm_right, clock.outputs.fan) == (0, 0, False)
        assert not clock.outputs.led  # session closed
        plant.close()  # idempotent


def test_onboard_pi_matches_the_python_pi_sample_by_sample():
    """The firmware's PI (float32) against controllers.pi on the same counts and references."""
    from controllers.pi import AntagonisticPI
    from hardware.connect import open_serial_plant
    from hardware.onboard import program
    from smajoint_mj.core.params import JointParams

    params = JointParams()
    kp, ki = 0.3, 0.1  # the tracking gains: a large integral term exercises the anti-windup
    with open_serial_plant(emulate=True, params=params, onboard=program(AntagonisticPI(kp, ki))) as plant:
        for k in range(300):  # 3 s of a 15 deg set-point step, then -10 deg
            plant.set_reference(15.0 if k < 150 else -10.0)
            plant.write(0, 0, True)
            plant.wait_until((k + 1) * 0.01)
        samples = [s for s in plant.samples if s.flags & P.F_ONBOARD]
    assert len(samples) >= 295
    py = AntagonisticPI(kp, ki)
    worst = 0
    moved = max(abs(plant.calibration.theta_deg(s.counts)) for s in samples)
    # the duty computed from sample k acts ACTUATION_DELAY_MS later: sample k + 1 reports it
    for s, after in zip(samples, samples[1:]):
        theta = plant.calibration.theta_deg(s.counts)
        left, right = py.update(s.ref_cdeg / 100, theta, 0.01)
        worst = max(worst, abs(round(left * 255) - after.duty_left), abs(round(right * 255) - after.duty_right))
    assert worst <= 1, f"firmware PI differs from Python PI by {worst} duty counts"
    assert moved > 5, "the joint did not move: the comparison would be trivial"
