"""``serve --processes N``: one port served by N processes, each tab wholly inside one.

Why whole tabs: a drag costs the server about 1.6 ms on viser's event loop (reading the frame,
viser's dispatch, serializing and sending the answer) and about 1.9 ms on the worker (the
solve, the metrics, drawing), all under one GIL (see the README's server benchmark). At 30
tabs dragging at 20 Hz that is more than one core. A solve in another process would move
only the solve (a few hundred µs of it); the rest has to run where viser's handles live. So
the first process binds the port and every process accepts on that one socket: the kernel
hands each new connection to whichever process accepts it first (an idle one, usually),
and that process owns the tab until it closes. Tabs share nothing but the arm, the options
and the tokens, which go to each helper process once, on its stdin. A mirror stays with one
process (only one can own the serial port), so ``--mirror`` takes ``--processes 1``.

A helper (:mod:`.helper_process`) stops when told (SIGTERM, or Ctrl-C to the terminal's
process group) and when its stdin closes: the first process died, however it died, and no
helper outlives it.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
from dataclasses import asdict, dataclass, field

from ..kinematics.errors import InvalidInput
from .balance import TabCounts

READY = "ik-playground-helper: ready"
START_TIMEOUT_S = 120.0   # a helper's start: imports, the URDF check, viser (a few s here)
STOP_TIMEOUT_S = 5.0
MAX_PROCESSES = 16


@dataclass(frozen=True)
class HelperConfig:
    """What a helper process needs to serve tabs exactly as the first process does."""

    host: str
    arm_name: str
    urdf: str | None = None
    tip_link: str | None = None
    allow_origins: tuple[str, ...] = ()
    require_token: bool | None = None
    tokens: tuple[str, str] | None = None      # (join, operator): the first process's
    package_roots: dict[str, str] = field(default_factory=dict)
    lang: str = "en"

    def to_json(self) -> str:
        return json.dumps(asdict(self))

    @classmethod
    def from_json(cls, text: str) -> HelperConfig:
        d = json.loads(text)
        d["allow_origins"] = tuple(d["allow_origins"])
        d["tokens"] = tuple(d["tokens"]) if d["tokens"] is not None else None
        return cls(**d)


def check_processes(n, mirror: str | None) -> int:
    """``--processes``: a whole number 1 … MAX_PROCESSES, and 1 beside ``--mirror``."""
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_PROCESSES:
        raise InvalidInput(f"--processes must be a whole number from 1 to {MAX_PROCESSES}, "
                           f"got {n!r}")
    if n > 1 and os.name != "posix":   # the socket and the counts are handed down as fds
        raise InvalidInput(f"--processes {n} needs Linux or macOS (the processes share the "
                           f"listening socket by file descriptor); use --processes 1")
    if n > 1 and mirror is not None:
        raise InvalidInput(f"--processes {n} cannot go with --mirror: only one process can own "
                           f"the serial port; drop --processes (or use --processes 1)")
    return n


def listen_socket(host: str, port: int) -> socket.socket:
    """``host``:``port`` bound and listening, to be served by several processes (call
    :func:`.server.check_host` first: it names a bad host or a taken port)."""
    family, kind, proto, _, address = socket.getaddrinfo(
        host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)[0]
    sock = socket.socket(family, kind, proto)
    try:
        if os.name == "posix":   # as asyncio binds its own: a port in TIME_WAIT is free
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        if family == socket.AF_INET6:
            sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_V6ONLY, 1)
        sock.bind(address)
        sock.listen(512)
    except BaseException:
        sock.close()
        raise
    return sock


class Helpers:
    """The helper processes serving the first process's socket alongside it."""

    def __init__(self, procs: list[subprocess.Popen], counts: TabCounts):
        self.procs = procs
        self.counts = counts
        self._said: set[int] = set()

    @classmethod
    def start(cls, config: HelperConfig, sock: socket.socket, n: int,
              counts: TabCounts) -> Helpers:
        """Start ``n`` helpers on ``sock`` (helper i keeping its tabs in slot i of ``counts``)
        and wait until each serves (or raise, naming why, with every one started stopped
        again)."""
        helpers = cls([], counts)
        try:
            for slot in range(1, n + 1):
                proc = subprocess.Popen(
                    [sys.executable, "-m", "playground.app.helper_process", str(sock.fileno()),
                     str(counts.fd), str(slot), str(counts.n)],
                    stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                    pass_fds=(sock.fileno(), counts.fd))
                helpers.procs.append(proc)
                proc.stdin.write(config.to_json() + "\n")
                proc.stdin.flush()
            for i, proc in enumerate(helpers.procs, start=2):
                helpers._wait_ready(proc, i)
        except BaseException:
            helpers.stop()
            raise
        return helpers

    def _wait_ready(self, proc: subprocess.Popen, number: int) -> None:
        line: list[str] = []
        reader = threading.Thread(target=lambda: line.append(proc.stdout.readline()),
                                  daemon=True)
        reader.start()
        reader.join(START_TIMEOUT_S)
        if not line or line[0].strip() != READY:
            status = proc.poll()
            why = f"exited with status {status}" if status is not None else \
                f"did not start within {START_TIMEOUT_S:.0f} s"
            raise InvalidInput(f"serve --processes: process {number} {why} (its error, if "
                               f"any, is above)")
        # Nothing more is read from its stdout; a helper prints nothing else there.

    def check(self) -> list[str]:
        """One line for each helper that exited since the last call (its tabs are gone; the
        other processes go on serving)."""
        lines = []
        for i, proc in enumerate(self.procs, start=2):
            status = proc.poll()
            if status is not None and i not in self._said:
                self._said.add(i)
                self.counts.retire(i - 1)     # no more tabs are left to it
                lines.append(f"ik-playground: process {i} of {len(self.procs) + 1} exited with "
                             f"status {status}; its tabs were closed, the other processes go "
                             f"on serving")
        return lines

    def stop(self) -> None:
        """Stop every helper: stdin closed and SIGTERM, then SIGKILL after STOP_TIMEOUT_S."""
        for proc in self.procs:
            try:
                proc.stdin.close()
            except OSError:
                pass
            if proc.poll() is None:
                proc.terminate()
        deadline = time.monotonic() + STOP_TIMEOUT_S
        for proc in self.procs:
            try:
                proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            if proc.stdout is not None:
                proc.stdout.close()
