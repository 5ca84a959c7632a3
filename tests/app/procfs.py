"""What ``/proc`` says about a server's processes (Linux): its helpers, and the websockets
each process holds. Used by the process tests and by ``benchmarks/bench_server.py``."""

from __future__ import annotations

import os
from pathlib import Path


def children(pid: int) -> list[int]:
    """The child processes of ``pid`` (``serve --processes N``'s helpers)."""
    kids = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            kids += [int(k) for k in (task / "children").read_text().split()]
        except OSError:
            pass
    return kids


def tabs_held(pids: list[int], port: int) -> list[int]:
    """How many websockets (established TCP connections on ``port``) each process holds,
    found by their socket inodes."""
    inodes = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            f = line.split()
            if int(f[1].rsplit(":", 1)[1], 16) == port and f[3] == "01":   # ESTABLISHED
                inodes.add(f[9])
    held = []
    for pid in pids:
        n = 0
        for fd in Path(f"/proc/{pid}/fd").iterdir():
            try:
                target = os.readlink(fd)
            except OSError:
                continue
            n += target.startswith("socket:[") and target[8:-1] in inodes
        held.append(n)
    return held
