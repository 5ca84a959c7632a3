"""Pololu Maestro servo controllers, compact protocol (Maestro user's guide, "Serial Servo
Commands").

Every command is a command byte (MSB set) followed by data bytes (MSB clear); a 14-bit value
goes as its low 7 bits, then its high 7 bits. Targets are in quarter-microseconds::

    set_target(2, 1500 µs): 1500 × 4 = 6000 = 0b0101110_1110000
        → 0x84, 0x02, 0x70 (low 7 bits 1110000), 0x2E (high 7 bits 0101110)

======================  ============================================  ====================
command                 bytes                                         reply
======================  ============================================  ====================
Set Target              0x84, channel, target low7, target high7      —
Set Speed               0x87, channel, speed low7, speed high7        —
Set Acceleration        0x89, channel, accel low7, accel high7        —
Get Position            0x90, channel                                 low byte, high byte
Get Moving State        0x93                                          0x00 or 0x01
Get Errors              0xA1                                          bits 0–7, bits 8–15
Go Home                 0xA2                                          —
======================  ============================================  ====================

Units: target [0.25 µs] (0 = stop sending pulses); speed [0.25 µs / 10 ms] (0 = unlimited);
acceleration [0.25 µs / 10 ms / 80 ms], 0…255 (0 = unlimited). The Pololu protocol wraps the
same commands as ``0xAA, device, command & 0x7F, data…``.

>>> set_target(2, 1500).hex(" ")
'84 02 70 2e'
"""

from __future__ import annotations

import math

from .errors import ProtocolError

SET_TARGET = 0x84
SET_SPEED = 0x87
SET_ACCELERATION = 0x89
GET_POSITION = 0x90
GET_MOVING_STATE = 0x93
GET_ERRORS = 0xA1
GO_HOME = 0xA2
POLOLU_START = 0xAA
MAX_CHANNEL = 23          # the Mini Maestro 24 has channels 0…23
MAX_VALUE_14BIT = 0x3FFF

ERROR_BITS = (
    "serial signal error", "serial overrun error", "serial buffer full", "serial CRC error",
    "serial protocol error", "serial timeout", "script stack error", "script call stack error",
    "script program counter error",
)
"""Meaning of the Get Errors bits 0…8 (reading them clears them)."""


def _channel(channel: int) -> int:
    if isinstance(channel, bool) or not isinstance(channel, int) or \
            not 0 <= channel <= MAX_CHANNEL:
        raise ProtocolError(f"Maestro channel must be an integer in 0…{MAX_CHANNEL}, "
                            f"got {channel!r}")
    return channel


def _split14(value: int, what: str) -> tuple[int, int]:
    if isinstance(value, bool) or not isinstance(value, int) or \
            not 0 <= value <= MAX_VALUE_14BIT:
        raise ProtocolError(f"{what} must be an integer in 0…{MAX_VALUE_14BIT}, got {value!r}")
    return value & 0x7F, (value >> 7) & 0x7F


def set_target_quarter_us(channel: int, target_qus: int) -> bytes:
    """Set Target with the target already in quarter-µs (0 = stop sending pulses)."""
    lo, hi = _split14(target_qus, "target (quarter-µs)")
    return bytes((SET_TARGET, _channel(channel), lo, hi))


def set_target(channel: int, pulse_us: int) -> bytes:
    """Set Target of ``channel`` to ``pulse_us`` [µs] (integer; sent as 4 × pulse_us)."""
    if isinstance(pulse_us, bool) or not isinstance(pulse_us, int):
        raise ProtocolError(f"pulse width must be an integer in µs, got {pulse_us!r}")
    return set_target_quarter_us(channel, 4 * pulse_us)


def set_speed(channel: int, speed: int) -> bytes:
    """Set Speed in units of 0.25 µs / 10 ms (0 = no limit)."""
    lo, hi = _split14(speed, "speed (0.25 µs/10 ms)")
    return bytes((SET_SPEED, _channel(channel), lo, hi))


def set_acceleration(channel: int, accel: int) -> bytes:
    """Set Acceleration in units of 0.25 µs / 10 ms / 80 ms, 0…255 (0 = no limit)."""
    if isinstance(accel, bool) or not isinstance(accel, int) or not 0 <= accel <= 255:
        raise ProtocolError(f"acceleration must be an integer in 0…255, got {accel!r}")
    lo, hi = _split14(accel, "acceleration")
    return bytes((SET_ACCELERATION, _channel(channel), lo, hi))


def get_position(channel: int) -> bytes:
    return bytes((GET_POSITION, _channel(channel)))


def get_moving_state() -> bytes:
    return bytes((GET_MOVING_STATE,))


def get_errors() -> bytes:
    return bytes((GET_ERRORS,))


def go_home() -> bytes:
    return bytes((GO_HOME,))


def pololu(device: int, compact: bytes) -> bytes:
    """The same command in the Pololu protocol: ``0xAA, device, cmd & 0x7F, data…``."""
    if not 0 <= device <= 127:
        raise ProtocolError(f"device number must be 0…127, got {device!r}")
    if not compact or compact[0] < 0x80:
        raise ProtocolError(f"not a compact command: {compact.hex(' ')!r}")
    return bytes((POLOLU_START, device, compact[0] & 0x7F)) + compact[1:]


def decode_u16(reply: bytes) -> int:
    """A two-byte reply (Get Position, Get Errors): low byte first."""
    if len(reply) != 2:
        raise ProtocolError(f"expected a 2-byte reply, got {len(reply)} bytes: {reply.hex(' ')}")
    return reply[0] | (reply[1] << 8)


def error_names(bits: int) -> tuple[str, ...]:
    """Names of the error bits set in a Get Errors value."""
    names = [name for i, name in enumerate(ERROR_BITS) if bits & (1 << i)]
    names += [f"bit {i}" for i in range(len(ERROR_BITS), 16) if bits & (1 << i)]
    return tuple(names)


def speed_units(speed_us_s: float) -> int:
    """µs/s → Maestro speed units (0.25 µs per 10 ms): ``units = speed_us_s · 4 / 100``,
    rounded down (so the device limit is never looser than asked), at least 1."""
    return int(min(MAX_VALUE_14BIT, max(1, math.floor(speed_us_s * 0.04))))


def accel_units(accel_us_s2: float) -> int:
    """µs/s² → Maestro acceleration units (0.25 µs / 10 ms / 80 ms):
    ``units = accel · 4 · 0.01 · 0.08``, rounded down, clamped to 1…255."""
    return int(min(255, max(1, math.floor(accel_us_s2 * 0.0032))))
