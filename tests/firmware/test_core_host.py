"""The firmware's protocol core (static/firmware/ikfw_core.c), compiled for this machine.

The C test program static/firmware/test/test_core.c holds the cases (golden frames with
hand-computed checksums, bad checksum, truncated frames, field counts, ranges, seq wrap,
watchdog timing, slew limit, random bytes); here it is built with gcc under the address and
undefined-behaviour sanitizers and run, and the run fails on any non-zero exit.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

from .conftest import APT_HINT
from .rig import FIRMWARE_DIR, build, missing_tools


@pytest.fixture(scope="module")
def test_binary(tmp_path_factory: pytest.TempPathFactory) -> Path:
    if missing_tools("make", "gcc"):
        pytest.skip(f"make/gcc not installed (Debian: apt-get install make gcc; {APT_HINT})")
    out = tmp_path_factory.mktemp("core-host")
    build(str(out / "test_core"), out)
    return out / "test_core"


def test_core_unit_tests_pass(test_binary: Path) -> None:
    proc = subprocess.run([str(test_binary)], capture_output=True, text=True, timeout=60)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, f"test_core failed ({proc.returncode}):\n{out}"
    m = re.search(r"^(\d+) passed, (\d+) failed$", proc.stdout, re.M)
    assert m, f"no summary line in:\n{out}"
    assert int(m.group(2)) == 0
    assert int(m.group(1)) >= 200, "the C test program ran fewer checks than it holds"
    assert "runtime error" not in out and "AddressSanitizer" not in out, out


def test_core_has_no_arduino_or_avr_dependency() -> None:
    """The core is plain C: it must build and be tested without any board headers."""
    for name in ("ikfw_core.c", "ikfw_core.h"):
        text = (FIRMWARE_DIR / name).read_text()
        includes = re.findall(r'^\s*#\s*include\s*[<"]([^>"]+)[>"]', text, re.M)
        assert set(includes) <= {"ikfw_core.h", "stddef.h", "stdint.h"}, (name, includes)
        for forbidden in ("atoi", "strtol", "parseInt", "float", "double", "printf"):
            assert not re.search(rf"\b{forbidden}\b", text.split("*/", 1)[1]), (name, forbidden)


def test_core_builds_warning_free_as_cxx(tmp_path: Path) -> None:
    """The Arduino IDE may compile the core next to C++; it must be clean as C++ too."""
    if missing_tools("g++"):
        pytest.skip("g++ not installed (Debian: apt-get install g++)")
    proc = subprocess.run(["g++", "-x", "c++", "-std=c++11", "-Wall", "-Wextra", "-Werror",
                           "-c", str(FIRMWARE_DIR / "ikfw_core.c"), "-o", str(tmp_path / "c.o")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stdout + proc.stderr
