"""Fixtures for the firmware tests: the tools, and builds shared by the whole session."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from .rig import build, missing_tools, simavr_headers_present

APT_HINT = ("apt-get install gcc-avr avr-libc simavr libsimavr-dev libelf-dev pkg-config "
            "arduino-core-avr")
ARDUINO_AVR = Path("/usr/share/arduino/hardware/arduino/avr")
# WString.cpp of Debian's arduino-core-avr 1.8.7 needs a newer avr-libc (DECIMAL_DIG) than
# Debian's; the sketch uses no String, so the core archive is built without it.
ARDUINO_CORE_SKIP = {"WString.cpp"}


def _need(*tools: str) -> None:
    missing = missing_tools(*tools)
    if missing:
        pytest.skip(f"{', '.join(missing)} not installed (Debian: {APT_HINT})")


@pytest.fixture(scope="session")
def firmware_build(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """static/firmware built for the Uno (default settings): ``<dir>/ik_servo.elf``, ``.hex``."""
    _need("make", "avr-gcc", "avr-g++", "avr-objcopy", "avr-size")
    out = tmp_path_factory.mktemp("fw-default")
    build("firmware", out)
    return out


@pytest.fixture(scope="session")
def firmware_release_build(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The same firmware set to release the servos on $S and on a watchdog trip."""
    _need("make", "avr-gcc", "avr-g++", "avr-objcopy", "avr-size")
    out = tmp_path_factory.mktemp("fw-release")
    build("firmware", out, fw_defs="-DIKFW_FAILSAFE=IKFW_RELEASE")
    return out


@pytest.fixture(scope="session")
def sim_harness(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """static/firmware/sim/ikfw_sim.c built against libsimavr."""
    _need("make", "gcc")
    if not simavr_headers_present():
        pytest.skip(f"libsimavr-dev not installed (Debian: {APT_HINT})")
    out = tmp_path_factory.mktemp("sim")
    build("sim", out)
    return out / "ikfw_sim"


def _run(cmd: list[str]) -> None:
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    if proc.returncode != 0:
        raise AssertionError(f"{' '.join(cmd)}\n{proc.stdout}{proc.stderr}")


@pytest.fixture(scope="session")
def arduino_ide_build(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The sketch built the way the Arduino IDE builds it: ``make arduino`` stages the sketch
    folder, each file is compiled with the Uno's flags against the Arduino AVR core
    (``#include <Arduino.h>`` prepended to the .ino, ARDUINO defined, so the core's own
    main() and Timer0 millis interrupt are in), and linked with the core as an archive.
    Returns the .elf."""
    _need("make", "avr-gcc", "avr-g++", "avr-gcc-ar")
    core, variant = ARDUINO_AVR / "cores" / "arduino", ARDUINO_AVR / "variants" / "standard"
    if not (core / "main.cpp").exists():
        pytest.skip(f"the Arduino AVR core is not installed (Debian: {APT_HINT})")
    out = tmp_path_factory.mktemp("arduino-ide")
    build("arduino", out)
    sketch = out / "arduino" / "ik_servo"
    flags = ["-mmcu=atmega328p", "-DF_CPU=16000000L", "-DARDUINO=10807", "-DARDUINO_AVR_UNO",
             "-DARDUINO_ARCH_AVR", "-Os", "-ffunction-sections", "-fdata-sections",
             f"-I{core}", f"-I{variant}", f"-I{sketch}"]
    cxx = ["avr-g++", *flags, "-std=gnu++11", "-fno-exceptions", "-fno-threadsafe-statics"]
    objs = out / "core"
    objs.mkdir()
    for src in sorted(core.iterdir()):
        if src.name in ARDUINO_CORE_SKIP or src.suffix not in (".c", ".cpp", ".S"):
            continue
        compiler = cxx if src.suffix == ".cpp" else ["avr-gcc", *flags]
        _run([*compiler, "-w", "-c", str(src), "-o", str(objs / (src.name + ".o"))])
    _run(["avr-gcc-ar", "rcs", str(out / "core.a"), *map(str, sorted(objs.iterdir()))])
    ino = out / "ik_servo.ino.cpp"
    ino.write_text('#include <Arduino.h>\n#line 1 "ik_servo.ino"\n' +
                   (sketch / "ik_servo.ino").read_text())
    own = []
    for src in [ino, *sorted(sketch.glob("*.cpp")), *sorted(sketch.glob("*.c"))]:
        obj = out / (src.name + ".o")
        compiler = cxx if src.suffix == ".cpp" else ["avr-gcc", *flags, "-std=gnu11"]
        _run([*compiler, "-Wall", "-Wextra", "-Werror", "-c", str(src), "-o", str(obj)])
        own.append(str(obj))
    elf = out / "ik_servo_ide.elf"
    _run(["avr-gcc", "-mmcu=atmega328p", "-Os", "-Wl,--gc-sections", *own, str(out / "core.a"),
          "-lm", "-o", str(elf)])
    return elf
