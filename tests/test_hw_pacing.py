"""The serial plant's pure parts, without a board: pacing, sequence numbers, the Board record,
the duty quantiser, the board-settings check, and a constructor that does no I/O."""
import math
import os
import tty

import numpy as np
import pytest
import serial
from hypothesis import given, settings
from hypothesis import strategies as st

from hardware import protocol as P
from hardware.board import UNO, Board
from hardware.connect import check_params_for_board
from hardware.pacing import Command, CommandPacer
from hardware.serial_plant import SerialPlant
from smajoint_mj.core.params import JointParams, SensorParams
from smajoint_mj.core.plant import duty_level, quantize_duty

SET = Command(P.SET, P.set_payload(1, 2, False))  # 11 bytes on the line


def test_set_frame_size_is_what_goes_on_the_line():
    assert SET.size == len(P.encode(P.SET, 7, 1234, SET.payload)) == 11


def test_window_holds_four_sets_then_latest_wins():
    p = CommandPacer(48)
    sent = []
    for k in range(10):
        c = p.submit(Command(P.SET, P.set_payload(k, 0, False)), now=0.0)
        if c is not None:
            p.sent(k + 1, c.size, 0.0)
            sent.append(c.payload[0])
    assert sent == [0, 1, 2, 3]  # 4 x 11 = 44 <= 48 < 55
    assert p.inflight_bytes == 44 and p.coalesced == 5  # 4..9 waited; each newer one replaced the last
    assert p.waiting.payload[0] == 9
    # The board acknowledges up to seq 2: room for the newest waiting command only.
    c = p.acked(2, now=0.001)
    assert c is not None and c.payload[0] == 9 and p.waiting is None


def test_a_lost_command_frees_its_room_after_the_ack_timeout():
    p = CommandPacer(22, ack_timeout_s=0.03)
    for seq in (1, 2):
        p.sent(seq, SET.size, 0.0)
    assert p.submit(SET, now=0.01) is None  # full
    # A sample acknowledges seq 1 only: seq 2 (20 ms old) keeps its room, the waiting one gets seq 1's.
    c = p.acked(1, now=0.02)
    assert c is not None and p.inflight_bytes == 11 and p.unacked == 0
    p = CommandPacer(22, ack_timeout_s=0.03)
    for seq in (1, 2):
        p.sent(seq, SET.size, 0.0)
    p.submit(SET, now=0.0)
    c = p.acked(0xFFFE, now=0.031)  # an old ack (before both) after 31 ms: both were lost
    assert c is not None and p.unacked == 2 and p.inflight_bytes == 0


def test_without_samples_inflight_expires():
    p = CommandPacer(11, ack_timeout_s=0.03, expire_s=0.5)
    p.sent(1, 11, 0.0)
    assert p.submit(SET, now=0.4) is None
    assert p.submit(SET, now=0.51) is not None and p.unacked == 1


def test_window_too_small_for_any_frame_is_refused():
    with pytest.raises(ValueError):
        CommandPacer(5)


@settings(derandomize=True, database=None, max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(["cmd", "ack", "time"]), st.integers(0, 5)), max_size=80))
def test_window_is_never_exceeded_and_every_command_is_accounted(ops):
    p = CommandPacer(48)
    seq, now, submitted = 0, 0.0, 0
    for op, arg in ops:
        if op == "cmd":
            submitted += 1
            c = p.submit(Command(P.SET, P.set_payload(arg, 0, False)), now)
        elif op == "ack":
            c = p.acked(max(seq - arg, 1), now)
        else:
            now += arg * 0.01
            c = None
        if c is not None:
            seq = P.next_seq(seq)
            p.sent(seq, c.size, now)
        assert p.inflight_bytes <= 48
    waiting = 1 if p.waiting is not None else 0
    assert submitted == p.sent_count + p.coalesced + waiting


def test_host_sequence_numbers_skip_the_reserved_values():
    seq, seen = 0xFFFC, []
    for _ in range(5):
        seq = P.next_seq(seq)
        seen.append(seq)
    assert seen == [0xFFFD, 0xFFFE, 1, 2, 3]
    assert P.next_seq(0) == 1 and P.next_seq(P.NO_SEQ) == 1
    # The wrap still orders: the ack of seq 1 acknowledges a frame sent as 0xFFFE.
    assert P.seq_delta(1, 0xFFFE) > 0


def test_board_window_is_sized_from_the_reported_receive_buffer():
    assert UNO.window_bytes == 48  # 64 - 16: the PROTOCOL.md window
    hello = P.HelloAck(2, 2, 10, 250, rx_buffer=128, pwm_levels=255, adc_bits=10)
    assert UNO.with_hello(hello).window_bytes == 112
    with pytest.raises(AttributeError):
        UNO.rx_buffer = 32  # frozen
    assert isinstance(UNO, Board)


def test_hello_ack_v2_layout_and_v1_is_read_only_for_its_version():
    payload = bytes([2, 2, 10, 0, 250, 0, 64, 255, 10])
    assert P.HelloAck.parse(payload) == P.HelloAck(2, 2, 10, 250, 64, 255, 10)
    assert P.HelloAck.parse(payload[:7]).proto_version == 2  # a short (v1) reply: refused later by version


def test_one_nan_rule_for_every_plant():
    assert duty_level(math.nan) == 0 and quantize_duty(math.nan) == 0.0
    assert duty_level(0.3) == 76 and duty_level(2.0) == 255 and duty_level(-1.0) == 0
    assert duty_level(math.inf) == 255 and duty_level(-math.inf) == 0  # infinite is a number, clipped
    arr = np.array([math.nan, 0.3, 2.0, -1.0, math.inf])
    np.testing.assert_array_equal(duty_level(arr), [0, 76, 255, 0, 255])
    np.testing.assert_array_equal(quantize_duty(arr), np.array([0, 76, 255, 0, 255]) / 255)


def test_the_simulated_plant_applies_the_same_rule():
    from smajoint_mj.sim.plant import SimPlant

    plant = SimPlant(JointParams())
    plant.write(math.nan, 0.3, False)
    plant.wait_until(0.01)  # the drive acts control.actuation_delay_s after the sample
    assert list(plant.joint.wires.duty[:2]) == [0.0, 76 / 255]


def test_constructor_does_no_io_and_open_connects():
    master, slave = os.openpty()
    tty.setraw(slave)
    try:
        plant = SerialPlant(os.ttyname(slave), session_seed=1)
        os.set_blocking(master, False)
        with pytest.raises(BlockingIOError):
            os.read(master, 100)  # nothing was written
        with pytest.raises(serial.SerialException, match="not open"):
            plant.read()
        plant.close()
    finally:
        os.close(master)
        os.close(slave)
    plant = SerialPlant("/dev/nonexistent-smajoint", session_seed=1)
    with pytest.raises(serial.SerialException, match="cannot open /dev/nonexistent-smajoint"):
        plant.open()


@pytest.mark.parametrize("section, key, value, message", [
    ("sensor", "adc_bits", 12, "sensor.adc_bits = 12 cannot be run on the Arduino UNO (it has 10)"),
    ("sensor", "adc_vref_v", 3.3, "sensor.adc_vref_v = 3.3"),
    ("drive", "pwm_levels", 1023, "drive.pwm_levels = 1023"),
    ("sensor", "quantize", False, "sensor.quantize = False"),
])
def test_settings_the_board_cannot_honour_are_refused_in_one_line(section, key, value, message):
    import dataclasses

    params = JointParams()
    params = dataclasses.replace(params, **{section: dataclasses.replace(getattr(params, section), **{key: value})})
    with pytest.raises(ValueError, match=message.replace(".", r"\.").replace("(", r"\(").replace(")", r"\)")) as info:
        check_params_for_board(params, UNO)
    assert "\n" not in str(info.value)
    check_params_for_board(JointParams(), UNO)  # the defaults are the board's
    check_params_for_board(dataclasses.replace(JointParams(), sensor=SensorParams(noise_v_rms=0.01)), UNO)
