"""Where the request guard sits in viser 1.1: the ``process_request`` of its websockets server.

viser 1.1 has no hook for checking requests. It builds its HTTP and websocket server inside
``viser.infra._infra.WebsockServer._background_worker`` as
``websockets.asyncio.server.serve(ws_handler, host, port, process_request=viser_http_server,
…)``, and ``ViserServer(...)`` returns only once that server is bound. ``process_request`` is
websockets' public, documented hook: it sees every HTTP request and every websocket handshake
first and may answer with a response of its own. So while a ``ViserServer`` is being
constructed, :func:`build_guarded` replaces ``websockets.asyncio.server.serve`` with a wrapper
that puts a :class:`Gate` in front of viser's ``process_request`` — for calls made from
viser's module only — and puts the original back as soon as the constructor returns.

The same wrapper records what each websocket's handshake was admitted as (its tokens, see
:mod:`.tokens`), and :meth:`Gate.admission_of` finds it again for a viser client through
viser's table of live connections (``WebsockServer._live_connections``, client id →
connection). Should that table move, every tab is admitted as no operator: fail closed.

The same wrapper caps what one websocket message may carry (``max_size`` of websockets'
``serve``: :data:`MAX_MESSAGE_BYTES`; viser asks for 50 MB): a bigger frame closes that socket
(1009) before its payload is read. And viser 1.1 accepts file uploads aimed at *any* GUI input
(``FileTransferStartUpload`` then ``FileTransferPart`` messages, buffered whole until the last
part, then written over the input's value); the playground has no upload input, so
:func:`refuse_uploads` takes those two handlers out of each connection's handler table
(``WebsockMessageHandler._incoming_handlers``): an upload is then dropped as an unknown message.
Every other frame must fit viser's own message types before viser's reader sees it
(:func:`.inbound.guard_messages`, in front of viser's websocket handler).

viser 1.1's ``AsyncMessageBuffer.push`` sets its ``message_event`` (an ``asyncio.Event``) directly
from whatever thread pushes, and the worker pushes every readout. ``asyncio.Event`` is not
thread-safe: ``set()`` walks the event's deque of waiters while the event loop adds and removes
them (``RuntimeError: deque mutated during iteration`` in the worker: a lost update), and wakes
them with the loop's non-thread-safe ``call_soon``. :func:`hand_wakeups_to_loop` turns each
buffer's event into a :class:`LoopEvent`, whose ``set()`` from another thread is handed to the
event loop with ``call_soon_threadsafe``; the message itself is still buffered at once, under
viser's lock, so ``server.atomic()`` keeps its meaning.

The seam fails loudly. If viser no longer calls ``serve`` that way while it is constructed
(an upgrade moved it), :func:`build_guarded` stops the server it got and raises
:class:`SeamMoved`: a server without the guard never runs. The calls also tell which ports
viser tried, so a busy ``--port`` (viser silently moves on, up to 1,000 ports) is caught.
"""

from __future__ import annotations

import asyncio
import contextlib
import http
import socket
import sys
import threading
import weakref
from collections.abc import Callable, Iterator
from typing import TypeVar

from ..kinematics.errors import PlaygroundError
from .guard import Policy, RefusalLog, Verdict
from .inbound import DropLog, guard_messages
from .tokens import OPEN, Admission, Tokens

VISER_MODULE = "viser.infra._infra"   # the module that calls websockets' serve()
MAX_MESSAGE_BYTES = 1 << 20   # the most one browser message may carry [bytes]; real ones are < 4 kB
KNOWN_GOOD = "viser 1.1.x with websockets ≥ 13"

S = TypeVar("S")
_INSTALL_LOCK = threading.Lock()     # one server built at a time: the wrapper is global


class SeamMoved(PlaygroundError):
    """viser no longer starts its server where the guard expects it (see module docstring)."""


class Gate:
    """The guard as websockets' ``process_request``: refuses with HTTP 403, logs once.

    ``policy_for(port)`` builds the :class:`~.guard.Policy` for the port the server is bound
    to (known only once bound, e.g. with ``--port 0``); each request is judged by the policy
    of the port it arrived on, then, with ``tokens``, by its join and operator tokens.
    """

    def __init__(self, policy_for: Callable[[int], Policy], log: RefusalLog | None = None,
                 tokens: Tokens | None = None):
        self.policy_for = policy_for
        self.log = log if log is not None else RefusalLog()
        self.tokens = tokens
        self.drops = DropLog()    # messages viser would fail on, dropped (see .inbound)
        self._policies: dict[int, Policy] = {}
        self._admitted: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
        self._lock = threading.Lock()

    def policy(self, port: int) -> Policy:
        with self._lock:
            if port not in self._policies:
                self._policies[port] = self.policy_for(port)
            return self._policies[port]

    def wrap(self, inner):
        """``process_request`` that checks first, then hands allowed requests to ``inner``."""

        def process_request(connection, request):
            verdict, admission = self.judge(connection, request)
            if not verdict.allowed:
                return self.refuse(connection, request, verdict)
            if not admission.allowed:   # logged once per reason (no token, a wrong one)
                return self.refuse(connection, request, Verdict(False, admission.reason,
                                                                admission.reason))
            with self._lock:
                self._admitted[connection] = admission
            response = None if inner is None else inner(connection, request)
            if response is not None and hasattr(response, "headers"):
                for cookie in admission.set_cookies:
                    response.headers["Set-Cookie"] = cookie
                if admission.set_cookies:     # the answer carries a token: keep no copy
                    response.headers["Cache-Control"] = "no-store"
            return response

        return process_request

    def judge(self, connection, request) -> tuple[Verdict, Admission]:
        try:
            port = connection.local_address[1]
        except (AttributeError, IndexError, TypeError, OSError):
            return Verdict(False, "the server could not tell which port it was reached on",
                           "no local address"), OPEN
        verdict = self.policy(port).check(request.path, request.headers)
        if not verdict.allowed or self.tokens is None:
            return verdict, OPEN
        return verdict, self.tokens.admit(request.path, request.headers, port)

    def admission_of(self, server, client_id: int) -> Admission:
        """What viser client ``client_id``'s websocket was admitted as; a client whose
        connection cannot be found (gone already, or viser moved its table) is no operator."""
        connections = getattr(getattr(server, "_websock_server", None), "_live_connections",
                              None)
        connection = connections.get(client_id) if isinstance(connections, dict) else None
        with self._lock:
            found = self._admitted.get(connection) if connection is not None else None
        return found if found is not None else Admission(True, operator=False)

    def refuse(self, connection, request, verdict: Verdict):
        websocket = request.headers.get("Upgrade", "").lower() == "websocket"
        self.log.note("a websocket" if websocket else "an HTTP request", verdict)
        return connection.respond(http.HTTPStatus.FORBIDDEN,
                                  f"ik-playground refused this request: {verdict.reason}\n")


def build_guarded(build: Callable[[], S], gate: Gate,
                  sock: socket.socket | None = None) -> tuple[S, tuple[int, ...]]:
    """``build()`` (which constructs a ``viser.ViserServer``) with ``gate`` in front of the
    server it starts. Returns the server and the ports viser tried to bind, in order (more
    than one: the ones before the last were taken). With ``sock`` (a bound, listening socket,
    possibly shared with other processes) viser serves on it instead of binding its own.
    Raises :class:`SeamMoved` if viser never called websockets' ``serve`` with a
    ``process_request`` while ``build()`` ran."""
    import websockets.asyncio.server as ws_server

    tried: list[int] = []
    with _INSTALL_LOCK:
        real = ws_server.serve

        def serve(handler, *args, **kwargs):
            if sys._getframe(1).f_globals.get("__name__") != VISER_MODULE \
                    or "process_request" not in kwargs:
                return real(handler, *args, **kwargs)
            kwargs["process_request"] = gate.wrap(kwargs["process_request"])
            kwargs["max_size"] = MAX_MESSAGE_BYTES
            guarded = guard_messages(handler, gate.drops)
            if sock is not None:    # host and port are the socket's: serve on it as it is
                tried.append(sock.getsockname()[1])
                kwargs.pop("host", None)
                kwargs.pop("port", None)
                return real(guarded, sock=sock, **kwargs)
            tried.append(args[1] if len(args) > 1 else kwargs.get("port"))
            return real(guarded, *args, **kwargs)

        ws_server.serve = serve
        try:
            server = build()
        finally:
            ws_server.serve = real
    if not tried:
        stop = getattr(server, "stop", None)
        if callable(stop):
            stop()
        import viser

        raise SeamMoved(
            f"viser {viser.__version__} did not start its server through "
            f"websockets.asyncio.server.serve(..., process_request=...) from {VISER_MODULE}, "
            f"where ik-playground checks Origin and Host; refusing to serve without those "
            f"checks (known good: {KNOWN_GOOD})")
    return server, tuple(tried)


def upload_messages() -> tuple[type, ...]:
    """viser's upload messages: the start of a transfer and its parts."""
    from viser import _messages

    return (_messages.FileTransferStartUpload, _messages.FileTransferPart)


def refuse_uploads(interface) -> None:
    """Take the upload handlers out of ``interface`` (a viser server's ``_websock_server`` or
    a client's ``_websock_connection``), so an upload to any input is dropped unread.

    Raises :class:`SeamMoved` if viser keeps its handlers elsewhere or registers no upload
    handler there (an upgrade moved uploads: refuse to serve rather than accept them)."""
    handlers = getattr(interface, "_incoming_handlers", None)
    if not isinstance(handlers, dict):
        import viser

        raise SeamMoved(f"viser {viser.__version__} keeps no _incoming_handlers table on "
                        f"{type(interface).__name__}, where ik-playground refuses file uploads "
                        f"(known good: {KNOWN_GOOD})")
    for message_cls in upload_messages():
        handlers.pop(message_cls, None)


def _castable(current, new) -> bool:
    """Whether viser 1.1's ``GuiApi._handle_gui_updates`` can cast ``new`` to the type of an
    input's ``current`` value (the same casts: a tuple element-wise, else ``type(current)``)."""
    try:
        if isinstance(current, tuple):
            if not isinstance(new, (list, tuple)):
                return False
            if current:
                typ = type(current[0])
                tuple(typ(x) for x in new)
        else:
            type(current)(new)
    except (TypeError, ValueError, OverflowError):
        return False
    return True


def check_gui_updates(interface) -> None:
    """Put a check in front of each ``GuiUpdateMessage`` handler of ``interface``: an update
    naming a property the input does not have, or a value viser cannot cast to the input's
    type (a list for a slider, None for a checkbox), is dropped here. viser would raise in
    its handler (an asyncio task: a traceback in the server's log for every such message)."""
    from viser import _messages

    handlers = getattr(interface, "_incoming_handlers", None)
    if not isinstance(handlers, dict):
        import viser

        raise SeamMoved(f"viser {viser.__version__} keeps no _incoming_handlers table on "
                        f"{type(interface).__name__} (known good: {KNOWN_GOOD})")
    callbacks = handlers.get(_messages.GuiUpdateMessage, [])
    handlers[_messages.GuiUpdateMessage] = [_checked(cb) for cb in callbacks]


def _checked(cb):
    if getattr(cb, "_ik_checked", False):
        return cb
    api = getattr(cb, "__self__", None)

    async def checked(client_id, message) -> None:
        table = getattr(api, "_gui_input_handle_from_uuid", None)
        handle = table.get(message.uuid) if isinstance(table, dict) else None
        state = getattr(handle, "_impl", None)
        if state is not None:
            updates = message.updates if isinstance(message.updates, dict) else {}
            if not updates or any(not isinstance(k, str) or not hasattr(state, k)
                                  for k in updates):
                return
            if "value" in updates and not _castable(state.value, updates["value"]):
                return
        result = cb(client_id, message)
        if hasattr(result, "__await__"):
            await result

    checked._ik_checked = True
    return checked


class LoopEvent(asyncio.Event):
    """An ``asyncio.Event`` whose ``set()`` may be called from any thread: off its event loop's
    thread the call is handed to that loop (``call_soon_threadsafe``), at most one at a time,
    so the waiters are only ever touched on the loop. The other methods are the loop's own.

    With ``relayed`` (what :func:`hand_wakeups_to_loop` sets up), a ``set()`` from another
    thread is dropped instead: viser 1.1's ``push`` follows its direct ``set()`` with its own
    ``call_soon_threadsafe(event.set)`` (at once, or when the ``atomic()`` block ends), so a
    second hand-off would only cost a wake-up of the loop (a write to its self-pipe, and the
    GIL handed back and forth: ~8 % of the server's samples with 30 tabs dragging)."""

    _home: asyncio.AbstractEventLoop
    _handoff: bool
    _handoff_lock: threading.Lock
    _relayed: bool = False

    def set(self) -> None:
        if asyncio._get_running_loop() is self._home:
            super().set()
            return
        if self._relayed:
            return
        with self._handoff_lock:
            if self._handoff:       # one is on its way to the loop already: it sets
                return
            self._handoff = True
        try:
            self._home.call_soon_threadsafe(self._set_on_loop)
        except RuntimeError:        # the loop is closed (a push after stop): nobody waits
            with self._handoff_lock:
                self._handoff = False

    def _set_on_loop(self) -> None:
        with self._handoff_lock:
            self._handoff = False
        super().set()


def hand_wakeups_to_loop(buffer, relayed: bool = True) -> None:
    """Make ``buffer``'s (a viser ``AsyncMessageBuffer``) ``message_event`` a
    :class:`LoopEvent` bound to the buffer's event loop, in place: waiters already parked on
    it (a tab that connected a moment ago) stay parked on the same object. ``relayed``: viser
    hands every off-loop ``set()`` to the loop itself (see :class:`LoopEvent`). Raises
    :class:`SeamMoved` if viser keeps its wake-up elsewhere."""
    event = getattr(buffer, "message_event", None)
    loop = getattr(buffer, "event_loop", None)
    if type(event) is not asyncio.Event and not isinstance(event, LoopEvent) \
            or not isinstance(loop, asyncio.AbstractEventLoop):
        import viser

        raise SeamMoved(f"viser {viser.__version__}'s {type(buffer).__name__} has no asyncio "
                        f"message_event and event_loop, whose wake-ups ik-playground hands to "
                        f"the event loop (known good: {KNOWN_GOOD})")
    for name in ("atomic_counter", "buffer_lock", "flush_event"):   # what send_now() uses
        if not hasattr(buffer, name):
            import viser

            raise SeamMoved(f"viser {viser.__version__}'s {type(buffer).__name__} has no "
                            f"{name} (known good: {KNOWN_GOOD})")
    if isinstance(event, LoopEvent):
        return
    event._home = loop
    event._handoff = False
    event._handoff_lock = threading.Lock()
    event._relayed = relayed
    event.__class__ = LoopEvent


@contextlib.contextmanager
def send_now(client) -> Iterator[None]:
    """``with client.atomic(): …`` then ``client.flush()``, with one wake-up of the event loop
    instead of two. The messages pushed inside go out together (the window is held while
    ``atomic_counter`` > 0, as in viser's ``atomic()``), and at the end one
    ``call_soon_threadsafe`` sets both the buffer's message event (a window is ready) and its
    flush event (send it now; viser otherwise holds a window for up to 1/60 s). Each wake-up
    from the worker is a write to the loop's self-pipe and a hand-over of the GIL."""
    buffer = client._websock_connection.get_message_buffer()
    buffer.atomic_start()
    try:
        yield
    finally:
        with buffer.buffer_lock:
            buffer.atomic_counter -= 1
            outermost = buffer.atomic_counter == 0
        try:
            buffer.event_loop.call_soon_threadsafe(_wake, buffer, outermost)
        except RuntimeError:   # the loop is closed (the server stopped): nobody to wake
            pass


def _wake(buffer, ready: bool) -> None:
    if ready:
        buffer.message_event.set()
    buffer.flush_event.set()
