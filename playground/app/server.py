"""The playground's server: viser bound to loopback, one session per browser tab, one worker.

``serve()`` is what ``ik-playground`` (and ``make run``) start. The worker thread is the only
place that solves: viser's callbacks just record requests (see :mod:`.session`).
"""

from __future__ import annotations

import errno
import ipaddress
import os
import socket
import sys
import threading
import traceback
from dataclasses import replace
from pathlib import Path

import viser

from ..i18n import N_, check_lang
from ..kinematics.arm import BUILT_IN, PRESETS, get_arm, register_arm
from ..kinematics.errors import InvalidInput
from .balance import TabCounts
from .clock import ControlClock
from .guard import Origin, Policy, primary_address
from .scene import load_urdf_model
from .session import Session
from .tokens import Tokens
from .viser_seam import (
    Gate,
    build_guarded,
    check_gui_updates,
    hand_wakeups_to_loop,
    refuse_uploads,
)

LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "::1")
SWITCH_INTERVAL_S = 0.001
OPERATOR_ONLY = N_("only a tab opened with the operator URL can take control")


class LocalOnlyViserServer(viser.ViserServer):
    """A viser server that never opens a public share link, whoever asks for one."""

    def request_share_url(self, verbose: bool = True) -> None:
        print("ik-playground: refused a request for a public share link", file=sys.stderr)
        return None

    def disconnect_share_url(self) -> None:
        return None


class Worker:
    """One thread that solves the newest request of every session that has one.

    ``notify(session)`` marks a session dirty; the thread takes dirty sessions in arrival
    order and calls ``session.process()``, which solves only the newest settings. A session
    that changes again while being solved is simply marked dirty again — requests are never
    queued, so a burst of 30 dragging clients cannot build a backlog.
    """

    def __init__(self) -> None:
        self._dirty: dict[int, Session] = {}
        self._cv = threading.Condition()
        self._stop = False
        self.errors = 0
        self._thread = threading.Thread(target=self._run, name="ik-solver", daemon=True)
        self._thread.start()

    def notify(self, session: Session) -> None:
        with self._cv:
            self._dirty[id(session)] = session
            self._cv.notify()

    def forget(self, session: Session) -> None:
        with self._cv:
            self._dirty.pop(id(session), None)

    def stop(self) -> None:
        with self._cv:
            self._stop = True
            self._cv.notify()
        self._thread.join(timeout=2.0)

    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._dirty and not self._stop:
                    self._cv.wait()
                if self._stop:
                    return
                key = next(iter(self._dirty))   # the longest waiting: round-robin
                session = self._dirty.pop(key)
            if session.closed or not getattr(session, "built", True):
                continue                        # gone, or not whole yet: no work
            try:
                session.process()
            except Exception:  # a bug must not kill the worker for every other tab
                self.errors += 1
                traceback.print_exc()


class Playground:
    """The viser server, the worker and the sessions, wired together."""

    def __init__(self, host: str = "127.0.0.1", port: int = 8080, arm_name: str = "planar2",
                 urdf: str | None = None, tip_link: str | None = None,
                 mirror: str | None = None, calibration: str | None = None,
                 mirror_device: str = "firmware", allow_origins: tuple[str, ...] = (),
                 require_token: bool | None = None,
                 package_roots: dict[str, str] | None = None, lang: str = "en",
                 listen_socket: socket.socket | None = None, tokens: Tokens | None = None,
                 quiet: bool = False, tab_counts: TabCounts | None = None):
        """``package_roots``: where ``package://NAME/…`` meshes of ``urdf`` live (NAME → folder);
        ``allow_origins``: origins accepted besides the page's own (``--allow-origin``);
        ``require_token``: ask every page and websocket for the join token, and only
        operators may take the mirror (None, the default: when ``host`` is not loopback);
        ``listen_socket``: serve on this bound socket (shared by the processes of
        ``serve --processes``) instead of binding ``host``:``port``; ``tokens``: the tokens to
        ask for (the first process's), instead of new ones; ``quiet``: say nothing at
        start-up (a helper process: the first one has said it); ``tab_counts``: the
        :class:`.balance.TabCounts` this process keeps its number of open tabs in."""
        # viser fails on its own thread for a bad port, and the server then never starts.
        if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
            raise InvalidInput(f"port must be 1 to 65535 (or 0 for any free port), got {port!r}")
        if listen_socket is None:
            check_host(host, port)
        allow_origins = tuple(allow_origins)
        for origin in allow_origins:
            Origin.parse(origin)  # a bad --allow-origin fails here, naming it
        self.urdf_paths: dict[str, Path] = {}
        if urdf is not None:
            from ..robots import arm_from_urdf
            from ..robots.urdf_checks import check_urdf

            roots = {k: Path(v) for k, v in (package_roots or {}).items()}
            check_urdf(Path(urdf), roots)   # every number, every mesh path: once, here
            arm = arm_from_urdf(Path(urdf), tip_link)
            load_urdf_model(Path(urdf), roots)   # parsed once, shared by every tab
            if arm.name in BUILT_IN:     # e.g. a preset written by export-urdf, loaded back
                taken, arm = arm.name, replace(arm, name=f"{arm.name}-urdf")
                if not quiet:
                    print(f"ik-playground: {urdf} names its robot {taken!r}, a built-in "
                          f"preset; serving it as {arm.name!r}", file=sys.stderr)
            if arm.name not in PRESETS or PRESETS[arm.name] is not arm:
                register_arm(arm)
            self.urdf_paths[arm.name] = Path(urdf).resolve()
            arm_name = arm.name
        get_arm(arm_name)  # fail early, with the list of known arms
        self.arm_name = arm_name
        self.lang = check_lang(lang)   # each new tab's language (``serve --lang``)
        self.mirror_hub = None
        if mirror is not None:
            from ..hardware.calibration import load_calibration
            from ..hardware.mirror import Mirror
            from .mirror_panel import MirrorHub

            arm = get_arm(arm_name)
            if mirror_device == "feetech" and calibration:   # LeRobot's JSON, as `mirror`
                from ..hardware.feetech_calibration import load_lerobot_calibration
                cal, safety = load_lerobot_calibration(calibration, arm), {}
            else:
                cal, safety = load_calibration(calibration, arm) if calibration else (None, {})
            self.mirror_hub = MirrorHub(Mirror(arm, mirror, device=mirror_device,
                                               calibration=cal, **safety).start(),
                                        may_take=self._may_take)
        # Every HTTP request and websocket handshake passes the Origin/Host checks first,
        # then (off loopback, or asked for) the join token; see guard.py and tokens.py.
        self.host = host
        if require_token is None:
            require_token = not is_loopback(host)
        self.tokens = (tokens or Tokens.new()) if require_token else None
        self._operators: dict[int, bool] = {}   # client id → its websocket had the token
        self.gate = Gate(lambda bound: Policy.for_server(host, bound, allow_origins),
                         tokens=self.tokens)
        self.server, tried = build_guarded(
            lambda: LocalOnlyViserServer(host=host, port=port, verbose=False), self.gate,
            listen_socket)
        if port != 0 and len(tried) > 1:  # taken since check_host: viser moved to another
            self.server.stop()
            if self.mirror_hub is not None:
                self.mirror_hub.close()
            raise port_in_use(port)
        refuse_uploads(self.server._websock_server)   # the app has no upload input
        check_gui_updates(self.server._websock_server)
        hand_wakeups_to_loop(self.server._websock_server.get_message_buffer())
        self.server.gui.configure_theme(show_share_button=False, control_width="large",
                                        titlebar_content=None)
        self.server.scene.set_up_direction("+z")
        self.worker = Worker()
        self.clock = ControlClock()   # control mode's ticks, every tab's, at their own rates
        self.sessions: dict[int, Session] = {}
        self.tab_counts = tab_counts
        self._gone: set[int] = set()  # tabs that closed while their session was being built
        self._lock = threading.Lock()
        self.server.on_client_connect(self._refuse_uploads)   # first, on the event loop
        self.server.on_client_connect(self._connect)
        self.server.on_client_disconnect(self._disconnect)

    @property
    def port(self) -> int:
        return self.server.get_port()

    def url(self, operator: bool = False, host: str | None = None) -> str:
        """The address to open, with the join (``operator``: and operator) token if needed."""
        url = browser_url(host or self.host, self.port)
        if self.tokens is not None:
            url += self.tokens.operator_query() if operator else self.tokens.join_query()
        return url

    def _may_take(self, session: Session) -> str | None:
        """None if ``session``'s tab may take the mirror, else the one-line reason."""
        return None if self._operators.get(session.client.client_id) else OPERATOR_ONLY

    # viser runs these two on its thread pool, possibly at the same time: a tab that closes
    # while its session is still being built (tens of ms) is disconnected before it was ever
    # added. The lock makes "add" and "remove" one step each; _gone remembers such tabs.

    async def _refuse_uploads(self, client: viser.ClientHandle) -> None:
        """On viser's event loop, before the tab's session (and any input) exists: an upload
        aimed at any of its inputs is dropped unread, and so is a GUI value viser could not
        cast (see :func:`.viser_seam.refuse_uploads`, :func:`.viser_seam.check_gui_updates`).
        And before the tab's first message: the worker's pushes wake its sender thread-safely
        (:func:`.viser_seam.hand_wakeups_to_loop`)."""
        refuse_uploads(client._websock_connection)
        check_gui_updates(client._websock_connection)
        hand_wakeups_to_loop(client._websock_connection.get_message_buffer())

    def _connect(self, client: viser.ClientHandle) -> None:
        with self._lock:   # closed before viser ran this (a connect/close storm): build nothing
            if client.client_id in self._gone:
                self._gone.discard(client.client_id)
                return
        # Before the session (and its Hardware panel) is built: may this tab take control?
        self._operators[client.client_id] = \
            self.gate.admission_of(self.server, client.client_id).operator
        session = Session(client, self.arm_name, self.worker.notify, self.urdf_paths,
                          self.mirror_hub, self.clock, lang=self.lang)
        with self._lock:
            gone = client.client_id in self._gone
            self._gone.discard(client.client_id)
            if not gone:
                self.sessions[client.client_id] = session
                if self.tab_counts is not None:
                    self.tab_counts.add(+1)
                if self.mirror_hub is not None:
                    self.mirror_hub.attach(session)
                self.worker.notify(session)
        if gone:
            self._forget(session)

    def _disconnect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            session = self.sessions.pop(client.client_id, None)
            if session is None:  # still being built: _connect drops it when done
                self._gone.add(client.client_id)
            elif self.tab_counts is not None:
                self.tab_counts.add(-1)
        if session is not None:
            self._forget(session)

    def _forget(self, session: Session) -> None:
        session.closed = True  # late timers and ticks must not wake it again
        self.worker.forget(session)
        self._operators.pop(session.client.client_id, None)
        if self.mirror_hub is not None:
            self.mirror_hub.detach(session)

    def stop(self) -> int | None:
        """Stop the mirror (it sends the device a stop first), the worker and the server.
        With a mirror: the seq of that stop frame, None if it could not be sent."""
        self.clock.stop()   # first: no more ticks for the mirror
        stop_seq = self.mirror_hub.close() if self.mirror_hub is not None else None
        self.worker.stop()
        self.server.stop()
        return stop_seq


def port_in_use(port: int) -> InvalidInput:
    return InvalidInput(f"port {port} is in use; pass --port N or --port 0 for any free port")


def check_host(host: str, port: int) -> None:
    """Fail at once, naming ``host``, when it cannot be served on (viser would try 1000 ports
    without a word and then hang), and naming ``port`` when that is taken or not allowed
    (viser would silently serve on the next free one)."""
    expected = "an address of this machine, such as 127.0.0.1, ::1 or 0.0.0.0"
    try:
        family, kind, proto, _, address = socket.getaddrinfo(
            host, 0, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)[0]
    except socket.gaierror as exc:
        raise InvalidInput(f"cannot serve on host {host!r}: it does not resolve "
                           f"({exc.strerror}); expected {expected}") from None
    with socket.socket(family, kind, proto) as probe:
        if os.name == "posix":   # as asyncio's server binds: a port in TIME_WAIT is free
            probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind((address[0], port, *address[2:]))
        except OSError as exc:
            if exc.errno in (errno.EADDRNOTAVAIL, errno.EAFNOSUPPORT):
                raise InvalidInput(f"cannot serve on host {host!r}: binding {address[0]} "
                                   f"fails ({exc.strerror}); expected {expected}") from None
            if exc.errno == errno.EADDRINUSE:
                raise port_in_use(port) from None
            if exc.errno == errno.EACCES:
                raise InvalidInput(f"port {port} may not be bound here ({exc.strerror}; below "
                                   f"1024 that takes privileges); pass --port N or --port 0 "
                                   f"for any free port") from None


def browser_url(host: str, port: int) -> str:
    """The address to open for a server bound to ``host`` (IPv6 literals in brackets)."""
    shown = "127.0.0.1" if host in ("0.0.0.0", "::") else host
    if ":" in shown:
        shown = f"[{shown}]"
    return f"http://{shown}:{port}/"


def is_loopback(host: str) -> bool:
    if host in LOOPBACK_HOSTS:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _warm_kernel() -> None:
    from ..kinematics.kernel import warm

    try:
        warm()
    except Exception:  # a failure here shows again, with its message, at the first solve
        traceback.print_exc()


def warm_kernel_in_background() -> None:
    """Load the compiled kernel (from its disk cache) while the server starts and the browser
    opens the page, so the first tab's first solve does not pay for it (~0.8 s of CPU)."""
    threading.Thread(target=_warm_kernel, name="kernel-warm", daemon=True).start()


def serve(host: str = "127.0.0.1", port: int = 8080, arm_name: str = "planar2",
          urdf: str | None = None, tip_link: str | None = None, mirror: str | None = None,
          calibration: str | None = None, mirror_device: str = "firmware",
          allow_origins: tuple[str, ...] = (), require_token: bool | None = None,
          package_roots: dict[str, str] | None = None, lang: str = "en",
          processes: int = 1) -> int:
    """Run the playground until Ctrl-C (or SIGTERM/SIGHUP, which stop the same way: with a
    mirror, the servos get their stop frame). ``processes`` > 1: that many processes serve
    the port, each tab in one of them (see :mod:`.processes`)."""
    from ..hardware.commands import stop_report
    from ..stop_signals import StopSignals
    from .balance import BalancedSocket, TabCounts
    from .processes import HelperConfig, Helpers, check_processes, listen_socket

    check_processes(processes, mirror)
    sock = counts = None
    if processes > 1:
        check_host(host, port)
        counts = TabCounts.create(processes)
        sock = BalancedSocket.wrap(listen_socket(host, port), counts)

    # The solver thread and viser's event loop share the GIL. Python hands it over every 5 ms
    # by default, so a drag event could wait that long just to be read; 1 ms keeps a busy
    # worker from holding up the event loop (and the readouts it sends) for long.
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    warm_kernel_in_background()
    helpers = None
    with StopSignals() as stop:  # a signal is acted on in stop.sleep(), never mid-call
        app = Playground(host, port, arm_name, urdf, tip_link, mirror, calibration, mirror_device,
                         allow_origins=allow_origins, require_token=require_token,
                         package_roots=package_roots, lang=lang, listen_socket=sock,
                         tab_counts=counts)
        try:  # from here on, a stop (Ctrl-C, SIGTERM) at any point still runs app.stop()
            if sock is not None:   # before the address is printed: every process serves
                tokens = app.tokens
                helpers = Helpers.start(HelperConfig(
                    host, arm_name, urdf, tip_link,
                    tuple(allow_origins), tokens is not None,
                    (tokens.join, tokens.operator) if tokens is not None else None,
                    dict(package_roots or {}), lang), sock, processes - 1, counts)
            if not is_loopback(host):  # once it is bound: a host that fails gets one line
                print(f"ik-playground: WARNING: binding {host}: anyone who can reach port "
                      f"{app.port} with the join token can steer an arm in the browser. There is "
                      f"no TLS: tokens cross the network in clear (put a TLS reverse proxy in "
                      f"front).", file=sys.stderr)
            if mirror is not None:
                print(f"ik-playground: mirroring {app.arm_name} to {mirror} ({mirror_device}); "
                      f"no tab drives it until one presses take control on the Hardware tab "
                      f"(E-STOP is there too); Ctrl-C stops the servos", flush=True)
                if app.tokens is not None:
                    print(f"ik-playground: operator URL, the only one whose tabs may take control "
                          f"of the servos (keep it to yourself): {app.url(operator=True)}",
                          file=sys.stderr, flush=True)
            others = primary_address() if host in ("0.0.0.0", "::") else None
            if others is not None:
                print(f"ik-playground: from other machines: {app.url(host=others)}", flush=True)
            if helpers is not None:
                print(f"ik-playground: {processes} processes serve this port; each tab "
                      f"is wholly in one of them", flush=True)
            print(f"ik-playground: open {app.url()} in a browser (Ctrl-C stops)", flush=True)
            while True:
                stop.sleep(1.0)
                _say_exited(helpers)
        except KeyboardInterrupt:
            print("\nik-playground: stopped", file=sys.stderr)
        finally:
            if helpers is not None:
                _say_exited(helpers)   # one that died just before the stop, too
                helpers.stop()
            stop_seq = app.stop()
            if app.mirror_hub is not None:
                print(f"ik-playground: {stop_report(app.mirror_hub.mirror, stop_seq)}",
                      file=sys.stderr, flush=True)
    return 0


def _say_exited(helpers) -> None:
    for line in helpers.check() if helpers is not None else ():
        print(line, file=sys.stderr, flush=True)
