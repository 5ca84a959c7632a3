"""The opt-in real-hardware options, registered once however many conftests ask.

tests/hardware/conftest.py registers them, which makes ``pytest tests/hardware --hw-port
/dev/ttyUSB0`` work. pytest only reads options from conftests it loads at startup, so for a
bare ``pytest --hw-port …`` from the project root, tests/conftest.py can add::

    def pytest_addoption(parser):
        from hardware.options import add_hw_options
        add_hw_options(parser)
"""

from __future__ import annotations


def add_hw_options(parser) -> None:
    group = parser.getgroup("hardware", "real hardware for tests/hardware")
    options = [
        ("--hw-port", dict(default=None, metavar="URL",
                           help="serial port of a real board for the opt-in hardware tests "
                                "(e.g. /dev/ttyUSB0); they are skipped without it")),
        ("--hw-device", dict(default="firmware", choices=("firmware", "maestro"),
                             help="what is on --hw-port (default: the project firmware)")),
        ("--hw-arm", dict(default="desk3", help="arm preset wired to it (default desk3)")),
        ("--hw-baud", dict(default=115200, type=int, help="baud rate (default 115200)")),
    ]
    for name, kwargs in options:
        try:
            group.addoption(name, **kwargs)
        except ValueError:      # already registered by another conftest
            pass
