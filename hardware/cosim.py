"""Lockstep co-simulation: the emulated firmware and the MuJoCo joint share one clock.

Each 1 ms step: the joint's angle goes through the encoder model into the emulated
ADC (``Encoder.volts``), the chip runs 1 ms, the PWM duties it left on D9/D10 and
the fan pin drive the simulated SMA wires for the same 1 ms, and the serial plant
reads whatever the firmware sent. Nothing depends on the wall clock, so runs are
reproducible byte for byte.
"""
from __future__ import annotations

import math
from collections.abc import Callable

from hardware.clocks import Link
from hardware.emulator import Emulator, StepResult
from smajoint_mj.core.params import JointParams
from smajoint_mj.core.sensor import Encoder
from smajoint_mj.sim.joint import SimJoint

STEP_MS = 1
ADC_CHANNEL = 0  # A0
VREF_MV = 5000


def adc_mv_for_counts(counts: int) -> int:
    """The millivolts that make simavr's ADC read ``counts``.

    simavr 1.6 converts floor(mV * 1023 / Vref) where the ATmega328P gives
    floor(V * 1024 / Vref) (checked over 0-5 V in tests/test_hw_emulation.py). The
    co-simulation injects the smallest voltage of the wanted count's bin, so the emulated
    ADC has the real chip's transfer function and the encoder model's counts.
    """
    return -(-counts * VREF_MV // 1023)  # ceil


class CoSimClock:
    def __init__(self, emulator: Emulator, params: JointParams | None = None, joint: SimJoint | None = None,
                 dtr_reset: bool = True) -> None:
        self.emu = emulator
        self.params = params or JointParams()
        self.joint = joint if joint is not None else SimJoint(self.params)
        # The encoder model gives the voltage (and its noise, if configured).
        self.encoder = Encoder(self.params.sensor)
        self.dtr_reset = dtr_reset  # the UNO resets when its port is opened
        self.t_ms = 0
        self.pwm = (0, 0)
        self.fan = False
        self.steps = 0
        # called after every emulated millisecond with (its start, ms; the harness's reply): a probe
        # of the board's timing (hardware/latency.py), None in a normal run
        self.on_step: Callable[[int, StepResult], None] | None = None
        # a FaultInjector (smajoint_mj/sim/faults.py): the joint's and the encoder's faults, set every millisecond
        self.faults = None
        # an external torque on the joint's hinge, N m, as a function of this clock's time (set_load)
        self.load: Callable[[float], float] | None = None

    def set_load(self, torque_at: Callable[[float], float] | None) -> None:
        """A load disturbance on the simulated joint: ``torque_at(t)`` N m at this clock's ``t`` (s),
        held over each emulated millisecond (taken at its middle)."""
        self.load = torque_at

    def now(self) -> float:
        return self.t_ms * 1e-3

    def step(self, link: Link) -> None:
        if self.faults is not None:
            self.faults.apply(self.joint, self.encoder, self.now())
        counts = self.encoder.counts(self.encoder.volts(self.joint.theta_rad))
        self.emu.set_adc_mv(ADC_CHANNEL, adc_mv_for_counts(counts))
        r = self.emu.step(STEP_MS, host_tx_total=link.tx_bytes)
        if self.on_step is not None:
            self.on_step(self.t_ms, r)
        o = r.outputs
        self.pwm, self.fan = (o.pwm_left, o.pwm_right), o.fan
        if self.load is not None:
            self.joint.set_load_torque(self.load((self.t_ms + 0.5 * STEP_MS) * 1e-3))
        self.joint.advance(STEP_MS * 1e-3, o.pwm_left / 255.0, o.pwm_right / 255.0, o.fan)
        self.t_ms += STEP_MS
        self.steps += 1
        link.pump(min_rx_total=r.tx_total)

    def advance(self, until_s: float, link: Link) -> None:
        # Whole milliseconds: until_s is rounded up so that "at least until" holds.
        target = math.ceil(until_s * 1000.0 - 1e-6)
        while self.t_ms < target:
            self.step(link)

    def port_opened(self, link: Link) -> None:
        if self.dtr_reset:
            self.emu.reset()
        # Opening a port flushes its input: bytes the harness wrote before are gone, and
        # the host's own earlier bytes have all reached the harness. Re-base both counters.
        r = self.emu.step(0)
        link.tx_bytes = r.rx_total
        link.rx_bytes = r.tx_total

    def telemetry(self) -> dict[str, float]:
        out = self.joint.telemetry()
        out["theta_true_deg"] = math.degrees(self.joint.theta_rad)
        out["pwm_left_pin"] = float(self.pwm[0])
        out["pwm_right_pin"] = float(self.pwm[1])
        if isinstance(self.joint, SimJoint):  # the paper joint behind the emulated board: a viewer replays its scene
            out["qpos_hinge_rad"], out["qpos_pulley_1_m"], out["qpos_pulley_2_m"] = self.joint.data.qpos[:3].tolist()
        return out
