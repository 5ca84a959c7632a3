"""Even tabs across the processes of ``serve --processes N``.

Every process accepts on the one shared socket, and the kernel wakes them all for a new
connection: whichever calls ``accept`` first gets it. With the processes idle that is a coin
toss, and 30 tabs came out 13/17, 17/13 and 18/12 in three runs, the busier process then
nearer its limit than it need be. So each process keeps its count of open tabs in a slot of
a small shared memory (a memfd every process maps; each writes only its own slot), and one
holding more tabs than the emptiest other declines a connection for up to
:data:`DEFER_S`, leaving it to that process. Past that (the other one is busy, stopped or
gone) it takes the connection after all: nobody is refused, a tab only waits.

The decline is asyncio's own "nothing to accept" (``BlockingIOError`` from ``accept``), so the
event loop simply tries again on its next round; that costs a little CPU for as long as the
other process takes to accept (well under a millisecond when it is idle).
"""

from __future__ import annotations

import mmap
import os
import socket
import struct
import tempfile
import threading
import time

DEFER_S = 0.2
NEW_CONNECTION_GAP_S = 0.01
GONE = 1 << 30         # the count of a process that exited: never the emptiest
_SLOT = struct.Struct("<i")


class TabCounts:
    """Open tabs per process, shared: ``counts[i]`` is process i's (process 0: the first)."""

    def __init__(self, fd: int, n: int, slot: int):
        self.fd, self.n, self.slot = fd, n, slot
        self._map = mmap.mmap(fd, _SLOT.size * n)
        self._lock = threading.Lock()   # this process's connects and disconnects

    @classmethod
    def create(cls, n: int) -> TabCounts:
        """The first process's view of new counts for ``n`` processes (all 0): in a memfd on
        Linux, elsewhere in a temporary file unlinked at once (its descriptor is handed down
        to the helpers either way)."""
        if hasattr(os, "memfd_create"):
            fd = os.memfd_create("ik-playground-tabs", 0)
        else:
            handle, path = tempfile.mkstemp(prefix="ik-playground-tabs-")
            os.unlink(path)
            fd = handle
        os.ftruncate(fd, _SLOT.size * n)
        return cls(fd, n, 0)

    def counts(self) -> list[int]:
        return [_SLOT.unpack_from(self._map, i * _SLOT.size)[0] for i in range(self.n)]

    def add(self, delta: int) -> None:
        """This process opened (+1) or closed (−1) a tab."""
        with self._lock:
            now = _SLOT.unpack_from(self._map, self.slot * _SLOT.size)[0]
            _SLOT.pack_into(self._map, self.slot * _SLOT.size, now + delta)

    def retire(self, slot: int) -> None:
        """Process ``slot`` exited: it takes no more tabs."""
        _SLOT.pack_into(self._map, slot * _SLOT.size, GONE)

    def fuller_than_another(self) -> bool:
        counts = self.counts()
        mine = counts.pop(self.slot)
        return bool(counts) and mine > min(counts)


class BalancedSocket(socket.socket):
    """A listening socket whose ``accept`` declines, for a while, a connection that an
    emptier process should take (see the module's docstring)."""

    counts: TabCounts | None = None
    _declining_since = 0.0
    _last_try = -1.0

    @classmethod
    def wrap(cls, sock: socket.socket, counts: TabCounts) -> BalancedSocket:
        balanced = cls(sock.family, sock.type, sock.proto, fileno=sock.detach())
        balanced.counts = counts
        return balanced

    def accept(self):
        if self.counts is not None and self.counts.fuller_than_another():
            now = time.monotonic()
            # The event loop asks again at once while a connection waits; a pause since the
            # last ask means this is another connection (the last one went elsewhere).
            if now - self._last_try > NEW_CONNECTION_GAP_S:
                self._declining_since = now
            self._last_try = now
            if now - self._declining_since < DEFER_S:
                raise BlockingIOError("left to an emptier process")
        return super().accept()
