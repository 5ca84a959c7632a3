"""Fixtures for the hardware mirror tests, and the opt-in real-hardware options.

Real hardware: ``pytest tests/hardware --hw-port /dev/ttyUSB0 [--hw-device maestro]
[--hw-arm desk3]``. Without ``--hw-port`` those tests are skipped, saying why (see options.py
for ``pytest --hw-port`` from the project root).
"""

from __future__ import annotations

import pytest

from playground.hardware.emulator import EmulatorConfig, PtyEmulator

from ._helpers import TcpDevice
from .options import add_hw_options


def pytest_addoption(parser):
    add_hw_options(parser)


@pytest.fixture
def hw(request):
    """(port, device, arm, baud) of the real board, or skip."""
    port = request.config.getoption("--hw-port", default=None)
    if not port:
        pytest.skip("real-hardware test: pass --hw-port /dev/ttyUSB0 (and --hw-device, "
                    "--hw-arm) to run it against a connected board")
    return (port, request.config.getoption("--hw-device", default="firmware"),
            request.config.getoption("--hw-arm", default="desk3"),
            request.config.getoption("--hw-baud", default=115200))


@pytest.fixture
def emulator():
    """A 2-channel firmware emulator on a pty (for planar2)."""
    with PtyEmulator(EmulatorConfig(channels=2)) as emu:
        yield emu


@pytest.fixture
def tcp_device():
    """A 2-channel firmware device behind a real TCP socket on 127.0.0.1."""
    dev = TcpDevice(EmulatorConfig(channels=2)).start()
    yield dev
    dev.stop()
