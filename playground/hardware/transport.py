"""Serial transport: open any pyserial URL exclusively, and turn the failures people actually
meet (missing, busy, permission denied, nothing listening) into errors that say what to do.

URLs: a device path (``/dev/ttyUSB0``, ``COM3``) or a pyserial URL (``socket://host:port``,
``loop://``, ``rfc2217://…``). Device paths are opened with ``exclusive=True`` (an advisory
flock on POSIX): a second mirror, or any program that also takes the lock, is refused as
busy. A program that opens the port without locking it (a terminal, ModemManager) is not
stopped, and would read our replies: close it first.
"""

from __future__ import annotations

import errno
import sys
from dataclasses import dataclass

from .errors import (
    PortBusy,
    PortError,
    PortMissing,
    PortPermissionDenied,
    PortUnavailable,
)

DEFAULT_BAUD = 115200
PERMISSION_HINT = (
    "add yourself to the 'dialout' group (sudo usermod -aG dialout $USER, then log out and "
    "back in) or install a udev rule granting access to the device")


def is_url(port: str) -> bool:
    return "://" in port


def classify_serial_error(url: str, exc: BaseException) -> PortError:
    """The PortError subclass (with a message that says what to do) for a failure on ``url``."""
    code = getattr(exc, "errno", None)
    for inner in (exc.__cause__, exc.__context__):
        if code is None and inner is not None:
            code = getattr(inner, "errno", None)
    text = str(exc)
    low = text.lower()
    if code in (errno.ENOENT, errno.ENODEV, errno.ENXIO) or "no such file" in low or \
            "filenotfound" in low:
        return PortMissing(f"serial port {url!r} does not exist ({text}); is the device plugged "
                           f"in? `ik-playground ports` lists the ports present", url=url)
    if code in (errno.EACCES, errno.EPERM) or "permission denied" in low:
        return PortPermissionDenied(f"permission denied opening {url!r} ({text}): "
                                    f"{PERMISSION_HINT}", url=url)
    if code in (errno.EBUSY, errno.EAGAIN, errno.EWOULDBLOCK) or "exclusively lock" in low or \
            "resource busy" in low:
        return PortBusy(f"serial port {url!r} is busy ({text}): another program has it open "
                        f"(a serial monitor, the Arduino IDE, ModemManager?); close it "
                        f"(`lsof {url}` shows who)", url=url)
    if "connection refused" in low or code == errno.ECONNREFUSED:
        return PortUnavailable(f"nothing is listening at {url!r} ({text})", url=url)
    return PortUnavailable(f"serial port {url!r} failed: {text or type(exc).__name__}", url=url)


def open_port(url: str, *, baudrate: int = DEFAULT_BAUD, write_timeout_s: float = 0.5):
    """Open ``url`` non-blocking for reads (timeout 0) with a bounded write timeout.

    Raises a :class:`~playground.hardware.errors.PortError` subclass: PortMissing, PortBusy,
    PortPermissionDenied or PortUnavailable. An unknown URL scheme is PortUnavailable.
    """
    import serial  # pyserial; only the transport and the mirror import it

    kwargs = dict(baudrate=baudrate, timeout=0, write_timeout=write_timeout_s)
    if not is_url(url):
        kwargs["exclusive"] = True
    try:
        return serial.serial_for_url(url, **kwargs)
    except ValueError as exc:  # unknown protocol, bad baud rate
        raise PortUnavailable(f"cannot open {url!r}: {exc}; give a device path "
                              f"(/dev/ttyUSB0), socket://HOST:PORT, loop:// or emulator",
                              url=url) from None
    except (OSError, serial.SerialException) as exc:
        raise classify_serial_error(url, exc) from None


@dataclass(frozen=True)
class PortInfo:
    """One serial port as the operating system lists it."""

    device: str
    description: str
    vid: int | None
    pid: int | None
    serial_number: str | None
    manufacturer: str | None = None

    @property
    def vid_pid(self) -> str:
        if self.vid is None or self.pid is None:
            return "-"
        return f"{self.vid:04X}:{self.pid:04X}"

    @property
    def guess(self) -> str:
        """What the USB vendor id suggests is on the other end."""
        return KNOWN_VENDORS.get(self.vid, "") if self.vid is not None else ""


KNOWN_VENDORS = {
    0x1FFB: "Pololu (a Maestro: use its command port with --device maestro)",
    0x2341: "Arduino",
    0x2A03: "Arduino",
    0x1A86: "CH340 USB-serial (Arduino clones)",
    0x0403: "FTDI USB-serial",
    0x10C4: "Silicon Labs CP210x USB-serial",
    0x239A: "Adafruit",
    0x2E8A: "Raspberry Pi (RP2040)",
    0x303A: "Espressif (ESP32)",
}


def list_serial_ports() -> list[PortInfo]:
    """The serial ports present, sorted by device name."""
    from serial.tools import list_ports

    out = []
    for p in list_ports.comports():
        out.append(PortInfo(device=p.device, description=p.description or "",
                            vid=p.vid, pid=p.pid, serial_number=p.serial_number,
                            manufacturer=p.manufacturer))
    return sorted(out, key=lambda p: p.device)


def format_ports(ports: list[PortInfo]) -> str:
    """A table for `ik-playground ports`, or a sentence when there are none."""
    if not ports:
        hint = "" if sys.platform.startswith("win") else \
            " (plug the board in; on Linux check `dmesg | tail` for a new /dev/ttyUSB* or " \
            "/dev/ttyACM*)"
        return "no serial ports found" + hint
    rows = [("DEVICE", "DESCRIPTION", "VID:PID", "SERIAL", "")]
    for p in ports:
        rows.append((p.device, p.description or "-", p.vid_pid, p.serial_number or "-",
                     p.guess))
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    return "\n".join(("  ".join(c.ljust(w) for c, w in zip(r[:4], widths)) + (
        f"  {r[4]}" if r[4] else "")).rstrip() for r in rows)
