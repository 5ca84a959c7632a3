"""`serve` as a process: a host that cannot be served on fails at once with one line naming it
(viser alone tries 1000 ports in silence and then hangs), IPv6 hosts print a usable URL,
SIGTERM stops it the way Ctrl-C does, and with a mirror it says whether the stop went out."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import threading
import time
import urllib.request

import pytest

from playground.app.server import Playground, browser_url
from playground.hardware.emulator import EmulatorConfig, PtyEmulator
from playground.kinematics.errors import InvalidInput


def serve(*args: str, timeout: float = 30.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "playground.cli", "serve", *args],
                          capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize("host, why", [
    ("192.0.2.7", "binding 192.0.2.7 fails"),          # TEST-NET-1: never this machine's
    ("nonexistent.invalid", "it does not resolve"),     # .invalid never resolves (RFC 2606)
])
def test_a_host_that_cannot_be_served_on_fails_at_once(host, why):
    proc = serve("--host", host, "--port", "0")
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    err = proc.stderr.strip()
    assert "\n" not in err and "Traceback" not in err, proc.stderr
    assert f"cannot serve on host {host!r}" in err and why in err, err
    assert "expected an address of this machine" in err
    assert "open http" not in proc.stdout


def test_the_playground_checks_its_host_before_anything_starts():
    raised: list[BaseException] = []

    def build() -> None:  # on a thread: without the check this never returns
        try:
            Playground("192.0.2.7", 0).stop()
        except BaseException as exc:
            raised.append(exc)

    t = threading.Thread(target=build, daemon=True)
    t.start()
    t.join(20.0)
    assert not t.is_alive(), "Playground('192.0.2.7', 0) still starting after 20 s"
    assert raised and isinstance(raised[0], InvalidInput), raised
    assert "cannot serve on host '192.0.2.7': binding 192.0.2.7 fails" in str(raised[0])


def test_ipv6_urls_are_bracketed():
    assert browser_url("::1", 8477) == "http://[::1]:8477/"
    assert browser_url("127.0.0.1", 8477) == "http://127.0.0.1:8477/"
    assert browser_url("0.0.0.0", 80) == "http://127.0.0.1:80/"


def test_serve_on_ipv6_loopback_prints_a_url_that_opens():
    proc = subprocess.Popen([sys.executable, "-m", "playground.cli", "serve", "--host", "::1",
                             "--port", "0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        found = threading.Event()
        lines: list[str] = []

        def read() -> None:  # viser prints its own banner first
            for line in proc.stdout:
                lines.append(line)
                if line.startswith("ik-playground: open"):
                    found.set()
                    return

        threading.Thread(target=read, daemon=True).start()
        assert found.wait(30.0), lines
        assert lines[-1].startswith("ik-playground: open http://[::1]:"), lines
        url = lines[-1].split("open ")[1].split()[0]
        with urllib.request.urlopen(url, timeout=10) as page:
            assert page.status == 200
    finally:
        proc.terminate()
        proc.wait(10)


def start_serving(*args: str, preexec_fn=None) -> subprocess.Popen:
    """``serve`` in a process of its own, returned once it says where to browse."""
    proc = subprocess.Popen([sys.executable, "-m", "playground.cli", "serve", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=preexec_fn)
    line = "x"
    while line and "in a browser" not in line:
        line = proc.stdout.readline()
    if not line:
        proc.kill()
        raise AssertionError(f"serve ended before serving: {proc.communicate()[1]}")
    return proc


def test_sigterm_stops_the_server_like_ctrl_c():
    proc = start_serving("--port", "0", "--mirror", "emulator")
    try:
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=20)
    finally:
        proc.kill()
    assert proc.returncode == 0, err           # it ran its shutdown (and the mirror's stop)
    assert "ik-playground: stopped" in err


def _device_seq(emu: PtyEmulator) -> int | None:
    with emu.lock():
        return emu.device.last_seq


@pytest.mark.parametrize("how", [signal.SIGINT, signal.SIGTERM], ids=lambda s: s.name)
def test_serve_says_which_stop_frame_reached_the_board(how):
    with PtyEmulator(EmulatorConfig(channels=2)) as emu:        # planar2, the default arm
        proc = start_serving("--port", "0", "--mirror", emu.path)
        try:
            deadline = time.monotonic() + 10
            while _device_seq(emu) is None and time.monotonic() < deadline:
                time.sleep(0.01)                  # until the board has taken a valid frame
            assert _device_seq(emu) is not None, "the mirror never reached the board"
            proc.send_signal(how)
            _, err = proc.communicate(timeout=20)
        finally:
            proc.kill()
        assert proc.returncode == 0, err
        lines = [ln for ln in err.splitlines() if "stop" in ln and "mirror" in ln]
        assert len(lines) == 1, err
        found = re.fullmatch(rf"ik-playground: mirror: stop sent to {re.escape(emu.path)} "
                             rf"\(seq (\d+)\) and acknowledged, the device holds", lines[0])
        assert found, lines[0]
        deadline = time.monotonic() + 2    # the board reads what the process wrote last
        while not emu.device.stopped and time.monotonic() < deadline:
            time.sleep(0.01)
        with emu.lock():             # the board got that very stop, and nothing after it
            assert emu.device.stopped and emu.device.last_seq == int(found[1])


def test_serve_says_when_the_stop_could_not_be_sent(tmp_path):
    port = str(tmp_path / "ttyNONE")                    # never there: the mirror keeps retrying
    proc = start_serving("--port", "0", "--mirror", port)
    try:
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=20)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    assert f"ik-playground: mirror: the stop could not be sent to {port} (port down); the " \
           f"device watchdog holds after 500 ms\n" in err, err


def test_nohup_keeps_the_server_running_when_the_terminal_closes():
    def ignore_hup():
        signal.signal(signal.SIGHUP, signal.SIG_IGN)     # what nohup does before exec

    proc = start_serving("--port", "0", preexec_fn=ignore_hup)
    try:
        proc.send_signal(signal.SIGHUP)
        time.sleep(1.0)
        assert proc.poll() is None                 # still serving
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == 0
    finally:
        proc.kill()
