"""A helper process of ``serve --processes N`` (see :mod:`.processes`): ``python -m
playground.app.helper_process SOCKET_FD COUNTS_FD SLOT N``, its
:class:`.processes.HelperConfig` on stdin."""

from __future__ import annotations

import os
import socket
import sys
import threading

from ..stop_signals import StopSignals
from .balance import BalancedSocket, TabCounts
from .processes import READY, HelperConfig
from .server import SWITCH_INTERVAL_S, Playground, warm_kernel_in_background
from .tokens import Tokens


def helper_main(fd: int, counts_fd: int, slot: int, n: int) -> int:
    """A helper process: read its :class:`HelperConfig` from stdin, serve the inherited
    socket ``fd`` (its tabs counted in ``slot`` of the :class:`.balance.TabCounts` in
    ``counts_fd``, for ``n`` processes) until SIGTERM/SIGINT or until stdin closes."""
    config = HelperConfig.from_json(sys.stdin.readline())
    ready_out, sys.stdout = sys.stdout, open(os.devnull, "w")  # viser's banner: once is enough
    counts = TabCounts(counts_fd, n, slot)
    sock = BalancedSocket.wrap(socket.socket(fileno=fd), counts)
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    warm_kernel_in_background()
    orphaned = threading.Event()

    def watch_stdin() -> None:   # EOF: the first process is gone (or stopping us)
        sys.stdin.read()
        orphaned.set()

    threading.Thread(target=watch_stdin, name="stdin-watch", daemon=True).start()
    with StopSignals() as stop:
        tokens = Tokens(*config.tokens) if config.tokens is not None else None
        app = Playground(config.host, sock.getsockname()[1], config.arm_name, config.urdf,
                         config.tip_link, allow_origins=config.allow_origins,
                         require_token=config.require_token,
                         package_roots=config.package_roots or None, lang=config.lang,
                         listen_socket=sock, tokens=tokens, quiet=True,
                         tab_counts=counts)
        try:
            print(READY, file=ready_out, flush=True)
            while not orphaned.is_set():
                stop.sleep(0.2)
        except KeyboardInterrupt:
            pass
        finally:
            app.stop()
    return 0


if __name__ == "__main__":
    sys.exit(helper_main(*(int(a) for a in sys.argv[1:5])))
