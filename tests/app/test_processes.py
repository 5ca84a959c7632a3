"""``serve --processes N``: one port, N processes, each tab wholly inside one of them.

Which process takes a new connection is the kernel's choice (whichever accepts first), so the
tests choose for it: a process held with SIGSTOP accepts nothing, and the tab lands in the
other one. Everything runs for real: the CLI in a process of its own, its helper, websockets.
"""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from playground.app.balance import DEFER_S, GONE, BalancedSocket, TabCounts
from playground.app.processes import HelperConfig, check_processes, listen_socket
from playground.app.tokens import cookie_name
from playground.kinematics.errors import InvalidInput

from .procfs import children, tabs_held
from .test_security import http_get, ws_status
from .wsclient import FakeBrowser

TARGET = (0.25, 0.12, 0.0)


def alive(pid: int) -> bool:
    try:
        return state(pid) != "Z"
    except OSError:
        return False


def state(pid: int) -> str:
    return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]


def hold(pid: int) -> None:
    """SIGSTOP ``pid`` and wait until it is stopped (the signal lands a moment after kill()
    returns; until then the process could still accept a connection)."""
    os.kill(pid, signal.SIGSTOP)
    deadline = time.monotonic() + 10
    while state(pid) != "T":
        assert time.monotonic() < deadline, f"{pid} did not stop"
        time.sleep(0.005)


def wait_gone(pid: int, timeout: float = 15.0) -> bool:
    deadline = time.monotonic() + timeout
    while alive(pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    return not alive(pid)


class Served:
    """``ik-playground serve --processes 2 …`` on a free port."""

    def __init__(self, *args: str):
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "playground.cli", "serve", "--port", "0",
             "--processes", "2", *args],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.lines = []
        line = "x"
        while line and "in a browser" not in line:
            line = self.proc.stdout.readline()
            self.lines.append(line)
        if not line:
            self.proc.kill()
            raise AssertionError(f"serve ended before serving: {self.proc.communicate()[1]}")
        m = re.search(r"open (http://127\.0\.0\.1:(\d+)/\S*) in a browser", line)
        self.url, self.port = m[1], int(m[2])
        kids = children(self.proc.pid)
        assert len(kids) == 1, kids
        self.helper = kids[0]

    def stop(self) -> str:
        for pid in (self.proc.pid, self.helper):
            try:
                os.kill(pid, signal.SIGCONT)
            except ProcessLookupError:
                pass
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            _, err = self.proc.communicate(timeout=30)
        finally:
            self.proc.kill()
            if alive(self.helper):
                os.kill(self.helper, signal.SIGKILL)
        return err


@pytest.fixture
def served():
    s = Served()
    yield s
    s.stop()


def tab_answers(port: int, target=TARGET, **kw) -> None:
    """A new tab gets its first readout and the readout of one drag."""
    with FakeBrowser(port, **kw) as b:
        b.wait_readout(timeout=30)
        mark = b.readout_mark()
        b.drag(target)
        r = b.wait_readout(lambda r: r.get("ro-target", "").startswith("(0.2500, 0.1200"),
                           since=mark, timeout=30, what="the readout of the drag")
        assert "converged" in r["ro-status"], r.cells


def test_each_process_serves_whole_tabs_on_the_one_port(served):
    hold(served.helper)                           # the first process takes this tab
    tab_answers(served.port)
    os.kill(served.helper, signal.SIGCONT)
    hold(served.proc.pid)                         # and the helper this one
    try:
        tab_answers(served.port)
        status, body, _ = http_get(served.port, f"127.0.0.1:{served.port}")
        assert status == 200 and b"<html" in body.lower()   # the page, from the helper
    finally:
        os.kill(served.proc.pid, signal.SIGCONT)
    err = served.stop()
    assert served.proc.returncode == 0, err
    assert "ik-playground: stopped" in err
    assert wait_gone(served.helper), "the helper outlived Ctrl-C"


def test_a_helper_asks_for_the_first_processes_tokens():
    s = Served("--require-token")
    try:
        token = re.search(r"token=([\w-]{32})", s.url)[1]
        hold(s.proc.pid)                          # only the helper answers
        assert ws_status(s.port) == 403
        tab_answers(s.port, headers={"Cookie": f"{cookie_name('join', s.port)}={token}"})
    finally:
        s.stop()


def test_no_helper_outlives_the_first_process(served):
    os.kill(served.proc.pid, signal.SIGKILL)      # no shutdown at all: its pipes just close
    assert wait_gone(served.helper), "the helper outlived the first process"


def test_a_helper_that_dies_is_said_and_the_first_process_serves_on(served):
    os.kill(served.helper, signal.SIGKILL)
    assert wait_gone(served.helper)
    tab_answers(served.port)
    served.proc.send_signal(signal.SIGINT)
    _, err = served.proc.communicate(timeout=30)
    assert re.search(r"process 2 of 2 exited with status -9; its tabs were closed", err), err
    assert served.proc.returncode == 0, err


@pytest.mark.parametrize("value, mirror, says", [
    (0, None, "got 0"), (17, None, "got 17"), (-2, None, "got -2"), (True, None, "got True"),
    (2.0, None, "got 2.0"), (2, "emulator", "cannot go with --mirror")])
def test_processes_is_checked(value, mirror, says):
    with pytest.raises(InvalidInput, match="--processes") as exc:
        check_processes(value, mirror)
    assert says in str(exc.value)


def test_one_process_with_a_mirror_is_fine():
    assert check_processes(1, "emulator") == 1


def test_the_helper_config_survives_its_trip_over_stdin():
    c = HelperConfig("0.0.0.0", "desk3", "/x/arm.urdf", "tool", ("https://a.example",), True,
                     ("j" * 32, "o" * 32), {"pkg": "/x"}, "ko")
    assert HelperConfig.from_json(c.to_json()) == c


def test_the_shared_socket_names_a_taken_port():
    with listen_socket("127.0.0.1", 0) as first:
        port = first.getsockname()[1]
        with pytest.raises(OSError):
            listen_socket("127.0.0.1", port).close()


def test_a_helper_serves_the_urdf_arm_and_says_nothing_twice(tmp_path):
    urdf = tmp_path / "desk3.urdf"
    subprocess.run([sys.executable, "-m", "playground.cli", "export-urdf", "--arm", "desk3",
                    "-o", str(urdf)], check=True, capture_output=True)
    s = Served("--urdf", str(urdf))
    try:
        hold(s.proc.pid)                          # only the helper answers
        with FakeBrowser(s.port) as b:
            b.wait_readout(timeout=30)
            assert b.element("arm").value == "desk3-urdf"
    finally:
        err = s.stop()
    assert err.count("serving it as 'desk3-urdf'") == 1, err


def test_tabs_opened_one_after_another_split_evenly(served):
    browsers = []
    try:
        for _ in range(6):
            b = FakeBrowser(served.port)
            browsers.append(b)
            b.wait_readout(timeout=30)
        assert tabs_held([served.proc.pid, served.helper], served.port) == [3, 3]
        for b in browsers[:3]:
            b.close()
        browsers = browsers[3:]
        for _ in range(3):                        # refilled where tabs closed
            b = FakeBrowser(served.port)
            browsers.append(b)
            b.wait_readout(timeout=30)
        assert tabs_held([served.proc.pid, served.helper], served.port) == [3, 3]
    finally:
        for b in browsers:
            b.close()


def test_the_tab_counts_say_who_is_fuller():
    counts = TabCounts.create(3)
    other = TabCounts(counts.fd, 3, 1)
    assert counts.counts() == [0, 0, 0] and not counts.fuller_than_another()
    counts.add(+1)
    assert other.counts() == [1, 0, 0]           # the same memory, seen from another slot
    assert counts.fuller_than_another() and not other.fuller_than_another()
    other.add(+1)
    TabCounts(counts.fd, 3, 2).add(+1)
    assert not counts.fuller_than_another()
    counts.retire(2)
    counts.add(-1)
    assert counts.counts() == [0, 1, GONE] and other.fuller_than_another()
    os.close(counts.fd)


def test_a_fuller_process_leaves_a_connection_then_takes_it_if_nobody_does():
    counts = TabCounts.create(2)
    counts.add(+1)                                # this process is fuller than slot 1
    sock = BalancedSocket.wrap(listen_socket("127.0.0.1", 0), counts)
    sock.setblocking(False)
    client = socket.create_connection(sock.getsockname(), timeout=5)
    try:
        start = time.monotonic()
        with pytest.raises(BlockingIOError):
            sock.accept()
        while True:                               # as the event loop asks, again and again
            try:
                conn, _ = sock.accept()
                break
            except BlockingIOError:
                time.sleep(0.001)
        assert time.monotonic() - start >= DEFER_S
        conn.close()
        counts.add(-1)                            # now as empty as the other: no waiting
        client2 = socket.create_connection(sock.getsockname(), timeout=5)
        deadline = time.monotonic() + 5
        while True:
            try:
                conn, _ = sock.accept()
                break
            except BlockingIOError:
                assert time.monotonic() < deadline
        conn.close()
        client2.close()
    finally:
        client.close()
        sock.close()
        os.close(counts.fd)


def test_without_memfd_the_counts_live_in_an_unlinked_file(monkeypatch):
    monkeypatch.delattr(os, "memfd_create", raising=False)    # as on macOS
    counts = TabCounts.create(2)
    try:
        TabCounts(counts.fd, 2, 1).add(+1)
        assert counts.counts() == [0, 1]
        assert not os.path.exists(os.readlink(f"/proc/self/fd/{counts.fd}"))
    finally:
        os.close(counts.fd)
