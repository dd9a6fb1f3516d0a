"""The host's protocol constants against the firmware's source: one truth, checked both ways.

The firmware's enums and constants are parsed from hardware/firmware/smajoint_fw.ino (no
toolchain needed) and must equal hardware/protocol.py's IntEnums member for member.
"""
import re

from hardware import protocol as P
from hardware.board import UNO
from hardware.emulator import FIRMWARE_DIR

SOURCE = (FIRMWARE_DIR / "smajoint_fw.ino").read_text()


def _c_value(text: str) -> int:
    text = text.strip()
    m = re.fullmatch(r"1\s*<<\s*(\d+)", text)
    if m:
        return 1 << int(m.group(1))
    return int(text, 0)


def firmware_enum(prefix: str) -> dict[str, int]:
    """NAME -> value for every ``PREFIX_NAME = value`` inside the firmware's enums."""
    out: dict[str, int] = {}
    for body in re.findall(r"enum\s*:\s*uint8_t\s*\{(.*?)\};", SOURCE, re.S):
        for name, value in re.findall(rf"\b{prefix}_(\w+)\s*=\s*([^,}}]+)", body):
            out[name] = _c_value(value)
    return out


def firmware_const(name: str) -> int:
    m = re.search(rf"static const \w+ {name}\s*=\s*([^;]+);", SOURCE)
    assert m, f"{name} not found in the firmware source"
    expr = m.group(1).strip()
    m2 = re.fullmatch(r"(\w+)\s*\+\s*(\d+)", expr)
    if m2:  # e.g. MAX_FRAME + 1
        return firmware_const(m2.group(1)) + int(m2.group(2))
    return _c_value(expr)


def test_message_types_match_the_firmware():
    fw = firmware_enum("T")
    assert len(fw) == 15  # 9 host -> board, 6 board -> host
    assert fw == {t.name: t.value for t in P.MsgType}


def test_error_codes_match_the_firmware():
    fw = firmware_enum("E")
    assert fw == {e.name: e.value for e in P.ErrorCode}
    assert fw["BAD_SEQ"] == 12


def test_sample_flags_match_the_firmware():
    assert firmware_enum("F") == {f.name: f.value for f in P.Flag}


def test_framing_constants_and_version_match_the_firmware():
    assert firmware_const("PROTO_VERSION") == P.PROTO_VERSION == 3
    assert firmware_const("HEADER") == P.HEADER
    assert firmware_const("MAX_FRAME") == P.MAX_FRAME
    assert firmware_const("MAX_ENCODED") == P.MAX_ENCODED == P.MAX_FRAME + 1
    assert firmware_const("NO_SEQ") == P.NO_SEQ
    assert firmware_const("PWM_LEVELS") == UNO.pwm_levels
    assert firmware_const("ADC_BITS") == UNO.adc_bits
    assert firmware_const("SAMPLE_PERIOD_MS") == UNO.sample_period_ms


def test_protocol_md_lists_every_error_code():
    text = (FIRMWARE_DIR.parent / "PROTOCOL.md").read_text()
    for e in P.ErrorCode:
        assert f"{e.value} {e.name}" in text, e
    assert f"version {P.PROTO_VERSION}" in text.splitlines()[0]


def test_board_record_matches_the_firmware_build_and_the_harness():
    make = (FIRMWARE_DIR / "Makefile").read_text()
    assert re.search(r"^MCU\s*:=\s*(\S+)", make, re.M).group(1) == UNO.mcu
    assert int(re.search(r"^F_CPU\s*:=\s*(\d+)", make, re.M).group(1)) == UNO.f_cpu_hz
    assert f"-c {UNO.programmer}" in make and f"-b {UNO.baud}" in make
    harness = (FIRMWARE_DIR.parent / "harness" / "harness.c").read_text()
    assert int(re.search(r"#define F_CPU (\d+)UL", harness).group(1)) == UNO.f_cpu_hz
    assert f'avr_make_mcu_by_name("{UNO.mcu}")' in harness
    assert f"Serial.begin({UNO.baud})" in SOURCE
    cmd = UNO.avrdude_args("/dev/ttyACM0", "fw.hex")
    assert cmd[:5] == ["avrdude", "-p", "atmega328p", "-c", "arduino"]
