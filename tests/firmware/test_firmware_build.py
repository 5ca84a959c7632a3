"""The Uno sketch (static/firmware/ik_servo/) builds with Debian's avr-gcc + avr-libc.

Checks the .elf is an AVR image that fits an ATmega328P behind the Uno bootloader, carries
the interrupt handlers the design relies on (Timer1 compare A for the servo pulses, USART
receive and data-register-empty for the serial link), and that the other settings and the
Arduino IDE staging build as well.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

from .rig import build, missing_tools

UNO_FLASH_BYTES = 32256        # 32 KiB less the 512-byte Optiboot bootloader
UNO_SRAM_BYTES = 2048
STACK_RESERVE_BYTES = 512      # what .data + .bss must leave for the stack

# ATmega328P vector numbers (datasheet table 11-6, counted from 0 = reset)
VECTOR_TIMER1_COMPA = 11
VECTOR_USART_RX = 18
VECTOR_USART_UDRE = 19


def _sizes(elf: Path) -> dict[str, int]:
    out = subprocess.run(["avr-size", "-A", str(elf)], capture_output=True, text=True,
                         check=True).stdout
    return {m.group(1): int(m.group(2)) for m in re.finditer(r"^(\.\w+)\s+(\d+)", out, re.M)}


def _symbols(elf: Path) -> set[str]:
    out = subprocess.run(["avr-nm", str(elf)], capture_output=True, text=True, check=True).stdout
    return {line.split()[-1] for line in out.splitlines() if line.strip()}


def test_elf_and_hex_for_the_uno(firmware_build: Path) -> None:
    elf, hexfile = firmware_build / "ik_servo.elf", firmware_build / "ik_servo.hex"
    header = elf.read_bytes()[:20]
    assert header[:4] == b"\x7fELF"
    assert int.from_bytes(header[18:20], "little") == 83, "e_machine is not EM_AVR"
    lines = hexfile.read_text().split()
    assert lines and all(line.startswith(":") for line in lines)
    assert lines[-1] == ":00000001FF", "Intel HEX must end with an EOF record"
    # every record's checksum: the bytes sum to 0 mod 256
    for line in lines:
        data = bytes.fromhex(line[1:])
        assert sum(data) % 256 == 0, line


def test_fits_the_atmega328p(firmware_build: Path) -> None:
    s = _sizes(firmware_build / "ik_servo.elf")
    flash = s[".text"] + s.get(".data", 0)
    ram = s.get(".data", 0) + s.get(".bss", 0)
    assert flash <= UNO_FLASH_BYTES, f"{flash} bytes of flash"
    assert ram <= UNO_SRAM_BYTES - STACK_RESERVE_BYTES, f"{ram} bytes of static RAM"


def test_interrupt_handlers_present(firmware_build: Path) -> None:
    syms = _symbols(firmware_build / "ik_servo.elf")
    for vector in (VECTOR_TIMER1_COMPA, VECTOR_USART_RX, VECTOR_USART_UDRE):
        assert f"__vector_{vector}" in syms, f"no handler for vector {vector}"
    # no floating point (no NaN can exist on the device) and no atoi-style parsing
    for bad in ("__addsf3", "__fixsfsi", "__floatsisf", "atoi", "strtol", "strtod"):
        assert bad not in syms, bad


def test_other_settings_build(tmp_path: Path) -> None:
    if missing_tools("make", "avr-gcc", "avr-g++"):
        pytest.skip("gcc-avr/avr-libc not installed (Debian: apt-get install gcc-avr avr-libc)")
    build("firmware", tmp_path / "four", fw_defs="-DIKFW_CHANNELS=4 -DIKFW_FAILSAFE=IKFW_RELEASE")
    assert (tmp_path / "four" / "ik_servo.hex").exists()
    with pytest.raises(AssertionError, match="IKFW_CHANNELS must be 1..6"):
        build("firmware", tmp_path / "seven", fw_defs="-DIKFW_CHANNELS=7")


def test_arduino_ide_staging(tmp_path: Path) -> None:
    if missing_tools("make"):
        pytest.skip("make not installed")
    build("arduino", tmp_path)
    sketch = tmp_path / "arduino" / "ik_servo"
    names = {p.name for p in sketch.iterdir()}
    assert {"ik_servo.ino", "ikfw_core.c", "ikfw_core.h", "servo_timer.cpp", "uart.cpp",
            "avr_main.cpp"} <= names
    # under the IDE (ARDUINO defined) our main() must vanish: the core brings its own
    if not missing_tools("avr-g++"):
        proc = subprocess.run(["avr-g++", "-mmcu=atmega328p", "-DARDUINO=10819", "-Os", "-c",
                               str(sketch / "avr_main.cpp"), "-o", str(tmp_path / "m.o")],
                              capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
        nm = subprocess.run(["avr-nm", str(tmp_path / "m.o")], capture_output=True, text=True)
        assert "main" not in nm.stdout


def test_builds_against_the_arduino_core_like_the_ide(arduino_ide_build: Path) -> None:
    """No clash with the Arduino core (its main(), Timer0 millis ISR, HardwareSerial) and
    still within the Uno's flash and RAM."""
    syms = _symbols(arduino_ide_build)
    assert {"main", "setup", "loop", "__vector_11", "__vector_18", "__vector_19"} <= syms
    assert "__vector_16" in syms, "expected the core's Timer0 overflow (millis) handler"
    s = _sizes(arduino_ide_build)
    assert s[".text"] + s.get(".data", 0) <= UNO_FLASH_BYTES
    assert s.get(".data", 0) + s.get(".bss", 0) <= UNO_SRAM_BYTES - STACK_RESERVE_BYTES
