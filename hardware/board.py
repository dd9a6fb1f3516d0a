"""The board's facts in one record: what the host may assume about the microcontroller side.

The firmware reports the ones that size the link (receive buffer, PWM levels, ADC bits)
in HELLO_ACK; :meth:`Board.with_hello` takes them from there, so the command window is
sized from what the board says, not from a constant.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Board:
    name: str
    mcu: str  # avr-gcc -mmcu / avrdude -p
    f_cpu_hz: int
    baud: int
    pwm_levels: int  # analogWrite full scale: duty = value / pwm_levels
    adc_bits: int  # analogRead resolution
    adc_vref_v: float  # the ADC reference the firmware uses (AVCC)
    rx_buffer: int  # the serial receive buffer, bytes
    programmer: str  # avrdude -c (the bootloader's protocol)
    sample_period_ms: int  # the firmware's sample clock

    # Bytes of the receive buffer kept free of paced commands: room for one request sent
    # outside the window (STATUS_REQ, BYE: 8 bytes each) and a byte in the UART itself.
    RX_HEADROOM = 16

    @property
    def window_bytes(self) -> int:
        """The most unacknowledged command bytes the host may have in flight."""
        return max(self.rx_buffer - self.RX_HEADROOM, 0)

    def avrdude_args(self, port: str, hexfile: str) -> list[str]:
        """The avrdude command that flashes ``hexfile`` through the board's bootloader."""
        return ["avrdude", "-p", self.mcu, "-c", self.programmer, "-P", port, "-b", str(self.baud), "-D",
                "-U", f"flash:w:{hexfile}:i"]

    def with_hello(self, hello) -> Board:
        """This board as its firmware describes itself (a HELLO_ACK)."""
        return dataclasses.replace(self, rx_buffer=hello.rx_buffer, pwm_levels=hello.pwm_levels,
                                   adc_bits=hello.adc_bits, sample_period_ms=hello.sample_period_ms)


# The Arduino UNO rev3 (ATmega328P) as the firmware in hardware/firmware/ uses it: the
# core's 64-byte HardwareSerial buffer, 8-bit analogWrite, the 10-bit ADC on AVCC (5 V),
# optiboot at 115200 (avrdude -c arduino).
UNO = Board(name="Arduino UNO", mcu="atmega328p", f_cpu_hz=16_000_000, baud=115200, pwm_levels=255,
            adc_bits=10, adc_vref_v=5.0, rx_buffer=64, programmer="arduino", sample_period_ms=10)
