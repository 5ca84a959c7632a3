"""Pololu Maestro compact protocol: the user's guide's own example bytes, unit conversions,
and a round trip through a real pyserial loop://."""

from __future__ import annotations

import pytest
import serial

from playground.hardware import maestro
from playground.hardware.errors import ProtocolError


def test_documented_set_target_example():
    # Maestro user's guide, "Set Target": channel 2 to 1500 µs; 1500 × 4 = 6000
    #   = 0b01011101110000 → low 7 bits 1110000 = 0x70, high 7 bits 0101110 = 0x2E
    assert maestro.set_target(2, 1500) == bytes([0x84, 0x02, 0x70, 0x2E])
    # the same command in the Pololu protocol for device number 12 (the guide's example)
    assert maestro.pololu(12, maestro.set_target(2, 1500)) == \
        bytes([0xAA, 0x0C, 0x04, 0x02, 0x70, 0x2E])


def test_documented_set_speed_example():
    # "Set Speed": channel 5 to 140 (3.5 µs/ms): 140 = 0b1_0001100 → 0x0C, 0x01
    assert maestro.set_speed(5, 140) == bytes([0x87, 0x05, 0x0C, 0x01])


def test_other_commands():
    # Set Acceleration, channel 1, 100 = 0b1100100 → 0x64, 0x00
    assert maestro.set_acceleration(1, 100) == bytes([0x89, 0x01, 0x64, 0x00])
    # 255 = 0b1_1111111 → 0x7F, 0x01
    assert maestro.set_acceleration(0, 255) == bytes([0x89, 0x00, 0x7F, 0x01])
    assert maestro.get_position(3) == bytes([0x90, 0x03])
    assert maestro.get_moving_state() == bytes([0x93])
    assert maestro.get_errors() == bytes([0xA1])
    assert maestro.go_home() == bytes([0xA2])
    # target 0 = stop sending pulses; 2000 µs = 8000 = 0b0111110_1000000 → 0x40, 0x3E
    assert maestro.set_target_quarter_us(0, 0) == bytes([0x84, 0x00, 0x00, 0x00])
    assert maestro.set_target(0, 2000) == bytes([0x84, 0x00, 0x40, 0x3E])


def test_replies_are_low_byte_first():
    assert maestro.decode_u16(bytes([0x70, 0x17])) == 0x1770 == 6000   # 1500 µs
    assert maestro.error_names(maestro.decode_u16(bytes([0x10, 0x00]))) == \
        ("serial protocol error",)
    assert maestro.error_names(0x0201) == ("serial signal error", "bit 9")
    with pytest.raises(ProtocolError, match="2-byte"):
        maestro.decode_u16(b"\x01")


@pytest.mark.parametrize("call", [
    lambda: maestro.set_target(24, 1500),            # channel beyond 23
    lambda: maestro.set_target(0, 4096),             # 16384 quarter-µs > 14 bits
    lambda: maestro.set_target(0, 1500.0),           # not an integer
    lambda: maestro.set_target(0, float("nan")),
    lambda: maestro.set_acceleration(0, 256),
    lambda: maestro.set_speed(True, 10),
    lambda: maestro.pololu(0, b"\x04\x00"),           # not a compact command
])
def test_refuses_out_of_range(call):
    with pytest.raises(ProtocolError):
        call()


def test_unit_conversions():
    # 400 °/s on a 500–2500 µs / 180° servo: 400 × 2000/180 = 4444.4 µs/s;
    # one speed unit is 0.25 µs / 10 ms = 25 µs/s → 177.8 → 177 (rounded down)
    assert maestro.speed_units(400 * 2000 / 180) == 177
    # one accel unit is 0.25 µs / 10 ms / 80 ms = 312.5 µs/s²; 4000 °/s² → 44444 µs/s² → 142
    assert maestro.accel_units(4000 * 2000 / 180) == 142
    assert maestro.accel_units(1e9) == 255 and maestro.speed_units(0.1) == 1


def test_loop_round_trip():
    port = serial.serial_for_url("loop://", timeout=0.5)
    try:
        data = maestro.set_target(2, 1500) + maestro.set_speed(5, 140) + maestro.get_errors()
        port.write(data)
        assert port.read(len(data)) == data
    finally:
        port.close()
