"""Protocol robustness, property-based (hypothesis, derandomized: fixed cases every run).

Against the emulated firmware: garbage, truncated frames, bad CRCs and bursts beyond the
UNO's 64-byte buffer are thrown at the board between normal control periods. The
firmware's own counters must match the Python parser's classification of the very same
byte stream (every fault counted, on both sides), the host must have received every
error report and every sample (sequence numbers contiguous), and the link must still
work afterwards. Against the Python parser: the firmware's real output stream, corrupted.
A port closed mid-run is reconnected; a port gone for good ends the run cleanly.
"""
import os
import tty

import pytest
import serial
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hardware import protocol as P
from hardware.bench import BenchClock, hold
from hardware.emulator import Emulator
from hardware.serial_plant import SerialPlant

pytestmark = pytest.mark.avr  # the real firmware in simavr (tests/conftest.py)

FUZZ = settings(derandomize=True, database=None, deadline=None, max_examples=25,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])

FAULT_TOTALS: dict[str, int] = {}  # summed over all examples, printed at the end (-s)


@pytest.fixture(scope="module")
def emu():
    with Emulator() as e:
        yield e
    if FAULT_TOTALS:
        print("\nfuzz fault totals:", FAULT_TOTALS)


def _set_frame(session, seq, d=(10, 20)):
    return P.encode(P.SET, session, seq, P.set_payload(d[0], d[1], False))


action = st.one_of(
    st.tuples(st.just("period"), st.integers(1, 5)),
    st.tuples(st.just("garbage"), st.binary(min_size=1, max_size=120)),
    st.tuples(st.just("truncated"), st.integers(1, 10)),
    st.tuples(st.just("badcrc"), st.integers(0, 8 * 9 - 1)),
    st.tuples(st.just("burst"), st.integers(6, 40)),
)


@FUZZ
@given(st.lists(action, min_size=1, max_size=12))
def test_firmware_counts_every_fault_and_the_link_recovers(emu, actions):
    clock = BenchClock(emu)
    plant = SerialPlant(emu.pty, clock=clock, session_seed=len(actions)).open()
    try:
        plant.tx_tap = bytearray()
        for kind, arg in actions:
            if kind == "period":
                hold(plant, 0.01 * arg, 0.2, 0.1)
            elif kind == "garbage":
                plant.inject(arg)
            elif kind == "truncated":
                plant.inject(_set_frame(plant.session, 7)[:arg])
            elif kind == "badcrc":
                raw = bytearray(P.cobs_decode(_set_frame(plant.session, 7)[:-1]))
                raw[arg // 8] ^= 1 << (arg % 8)
                plant.inject(P.cobs_encode(bytes(raw)) + b"\x00")
            elif kind == "burst":  # far beyond 64 bytes, unpaced
                plant.inject(b"".join(_set_frame(plant.session, 100 + i) for i in range(arg)))
            hold(plant, 0.01, 0.2, 0.1)
        plant.inject(b"\x00")  # ends whatever partial frame the garbage left
        hold(plant, 0.05, 0.4, 0.0)
        # The link works: the last command is on the pins, the session is the same one.
        assert (clock.outputs.pwm_left, clock.outputs.pwm_right) == (102, 0)
        assert plant.stats.reconnects == 0
        status = plant.status()
        stream = bytes(plant.tx_tap)  # includes the STATUS_REQ, which the firmware counted
        hold(plant, 0.03)  # lets the last error report (one per sample period) arrive
    finally:
        plant.close()

    # The firmware saw exactly what the Python parser sees in the same bytes.
    py = P.FrameParser()
    py.feed(stream)
    s = py.stats
    assert status["crc_errors"] == s.crc_errors
    assert status["cobs_errors"] == s.cobs_errors
    assert status["oversize"] == s.oversize
    assert status["too_short"] == s.too_short
    assert status["rx_frames"] == s.frames + 1  # + the CONFIG of the handshake (before the tap)
    # Every rejected frame was reported back to the host (rate-limited reports carry counts).
    assert plant.stats.device_errors == s.rejected
    # No sample silently dropped: sequence numbers contiguous, nothing lost or repeated.
    seqs = [r.seq for r in plant.samples if r.session == plant.last_session]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    assert plant.stats.samples_lost == plant.stats.samples_repeated == 0
    for key, value in (("frames_sent_rejected", s.rejected), ("garbage_bytes", s.garbage_bytes),
                       ("device_errors_reported", plant.stats.device_errors), ("samples", len(seqs))):
        FAULT_TOTALS[key] = FAULT_TOTALS.get(key, 0) + value


def test_pacing_never_overfills_the_uno_buffer(emu):
    clock = BenchClock(emu)
    with SerialPlant(emu.pty, clock=clock, session_seed=11) as plant:
        peak = 0
        for k in range(200):  # a controller writing far faster than the link can carry
            plant.write(0.1 + (k % 5) / 10, 0.0, False)
            peak = max(peak, plant.pacer.inflight_bytes)
            if k % 10 == 0:
                clock.step(plant)
        hold(plant, 0.05, 0.3, 0.0)
        assert peak <= plant.window_bytes <= 64 - 8
        assert plant.stats.commands_coalesced > 100
        assert clock.outputs.pwm_left == round(0.3 * 255)  # the newest command won
        status = plant.status()
    assert status["crc_errors"] == status["cobs_errors"] == status["oversize"] == 0


# ---- the Python parser against the firmware's real output, corrupted -------------------------
@pytest.fixture(scope="module")
def device_stream(emu):
    clock = BenchClock(emu, 1700)
    with SerialPlant(emu.pty, clock=clock, session_seed=12) as plant:
        plant.rx_tap = bytearray()
        hold(plant, 0.4, 0.3, 0.2)
        data = bytes(plant.rx_tap)
    frames = [f + b"\x00" for f in data.split(b"\x00") if f]
    assert len(frames) >= 39
    return frames


@FUZZ
@given(st.data())
def test_python_parser_on_corrupted_firmware_stream_over_a_pty(device_stream, data):
    ops = data.draw(st.lists(st.sampled_from(["keep", "keep", "keep", "flip", "truncate", "garbage", "drop"]),
                             min_size=len(device_stream), max_size=len(device_stream)))
    out = bytearray()
    intact = []  # frames that must come out: unmodified and starting right after a delimiter
    clean_boundary = True
    for frame, op in zip(device_stream, ops):
        if op == "keep":
            if clean_boundary:
                intact.append(frame[:-1])
            out += frame
            clean_boundary = True
        elif op == "flip":
            pos = data.draw(st.integers(0, len(frame) - 2))
            bad = bytearray(frame)
            bad[pos] ^= 1 << data.draw(st.integers(0, 7))
            out += bad
            clean_boundary = bad[-1] == 0 and 0 not in bad[:-1]
        elif op == "truncate":
            out += frame[: data.draw(st.integers(1, len(frame) - 2))]
            clean_boundary = False
        elif op == "garbage":
            g = data.draw(st.binary(min_size=1, max_size=50))
            out += g
            clean_boundary = g.endswith(b"\x00")
        # "drop": the frame never arrives (a sequence gap)
    out += b"\x00"
    master, slave = os.openpty()
    tty.setraw(slave)
    port = serial.Serial(os.ttyname(slave), 115200, timeout=0.5)
    try:
        os.write(master, bytes(out))
        got = bytearray()
        while len(got) < len(out):
            chunk = port.read(len(out) - len(got))
            assert chunk, "the pty lost bytes"
            got += chunk
    finally:
        port.close()
        os.close(master)
        os.close(slave)
    parser = P.FrameParser()
    frames = parser.feed(bytes(got))
    decoded = [P.encode(f.type, f.session, f.seq, f.payload)[:-1] for f in frames]
    for frame in intact:
        assert frame in decoded
    # Nothing invented: every decoded frame is one the firmware sent.
    originals = {f[:-1] for f in device_stream}
    assert all(d in originals for d in decoded)
    # Sequence accounting: what was not decoded shows up as gaps; no sample is unaccounted.
    seqs = [f.seq for f in frames if f.type == P.SAMPLE]
    assert seqs == sorted(seqs)
    if seqs:
        gaps = sum(P.seq_delta(b, a) - 1 for a, b in zip(seqs, seqs[1:]))
        assert len(seqs) + gaps == seqs[-1] - seqs[0] + 1


# ---- lost ports ---------------------------------------------------------------------------------
def test_port_closed_mid_run_reconnects_and_keeps_counting():
    from controllers.pi import AntagonisticPI
    from hardware.connect import hil_summary, open_serial_plant
    from smajoint_mj.core.params import JointParams
    from smajoint_mj.experiments.loop import run_loop

    params = JointParams()
    with open_serial_plant(emulate=True, params=params) as plant:
        pi = AntagonisticPI.preset("step")

        class Unplug:  # pulls the cable at t = 1 s (the port object dies under the plant)
            k = 0

            def update(self, ref, theta, dt):
                self.k += 1
                if self.k == 100:
                    plant.ser.close()
                return pi.update(ref, theta, dt)

            def terms(self):
                return {}

        rec = run_loop(plant, Unplug(), lambda t: 10.0, 2.5, 0.01)
        stats = plant.stats
        sessions = sorted({r.session for r in plant.samples})
        summary = hil_summary(plant, onboard=False)
    assert not rec.interrupted and rec.error == ""
    assert stats.reconnects == 1 and len(sessions) == 2
    # the run says it reconnected: when (plant time: the tick of the unplugging, 0.99 s) and why, once (what `hil` exits 3 on)
    assert len(summary["reconnects"]) == 1 and summary["reconnects"][0].startswith("t = 0.990 s: "), summary["reconnects"]
    # Within each session no sample was lost; the outage shows as late reads, not silence.
    for sess in sessions:
        seqs = [r.seq for r in plant.samples if r.session == sess]
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    assert stats.late >= 1
    assert (rec["plant_time_s"][1:] >= rec["plant_time_s"][:-1]).all()
    assert rec["theta_deg"][-1] > 5  # control resumed after the reconnect


def test_port_gone_for_good_ends_the_run_and_the_board_goes_to_zero():
    from hardware.cosim import CoSimClock
    from smajoint_mj.experiments.loop import run_loop

    with Emulator() as emu:
        clock = CoSimClock(emu, dtr_reset=False)
        plant = SerialPlant(emu.pty, clock=clock, session_seed=5, max_reconnects=2, connect_timeout_s=0.2).open()

        class Yank:
            k = 0

            def update(self, ref, theta, dt):
                self.k += 1
                if self.k == 50:
                    plant.port = "/dev/nonexistent-smajoint"
                    plant.ser.close()
                return 0.7, 0.0

            def terms(self):
                return {}

        rec = run_loop(plant, Yank(), lambda t: 0.0, 3.0, 0.01)
        assert rec.interrupted and "reconnects failed" in rec.error
        assert len(rec) < 300
        # The host is gone; the firmware's watchdog has zeroed the duties (no DTR reset here).
        r = emu.step(300)
        assert (r.outputs.pwm_left, r.outputs.pwm_right) == (0, 0)
        assert any(s.duty_left == 178 for s in plant.samples)  # it was driving before the yank


def test_emulator_dying_mid_run_is_an_error_not_a_crash():
    from hardware.connect import open_serial_plant
    from smajoint_mj.core.params import JointParams
    from smajoint_mj.experiments.loop import run_loop

    with open_serial_plant(emulate=True, params=JointParams()) as plant:
        emu = plant.clock.emu

        class Kill:
            k = 0

            def update(self, ref, theta, dt):
                self.k += 1
                if self.k == 20:
                    emu._proc.kill()
                    emu._proc.wait()
                return 0.3, 0.0

            def terms(self):
                return {}

        rec = run_loop(plant, Kill(), lambda t: 0.0, 1.0, 0.01)
    assert rec.interrupted and "harness" in rec.error
