"""What a tab may send: every websocket message is checked before viser reads it.

viser 1.1 trusts its browser. Its reader decodes each binary frame (msgpack) and builds the
message dataclass its ``type`` names, casting numbers by the field annotations; anything else
raises inside the connection's reader task, which prints a traceback and closes the socket:
a text frame, an unknown ``type``, a missing or extra field, a string where a number goes.
What does decode is stored as sent: a gizmo sent a position of 1, 5 or 1,000 numbers keeps
that array as its own, and every later assignment to the gizmo from the solver's thread fails.
A GUI update whose ``uuid`` is a list raises in viser's dispatch, and one that names
``update_cb``, ``sync_cb`` or ``removed`` instead of ``value`` replaces that attribute of the
input (its callbacks then raise, or the input goes deaf).

:func:`problem` judges one frame against viser's own message types and their annotations,
field by field: ``float`` a real number (NaN and ±inf included: the tab rejects those itself
and says so in its readout), ``int`` an integer, ``str`` a string, ``Tuple[float, float, float]``
exactly three real numbers, ``Dict[str, Any]`` a map with string keys, ``Optional[…]`` also
nil, ``Literal[…]`` one of its values; no field unknown and none missing; a GUI update
carries a value and nothing else (what viser's client sends; viser would set any attribute of
the input's state the update names, ``update_cb`` and ``removed`` among them). The checks are
built once per message type. Where a type has a field these do not cover (a nested dataclass:
only server→client types have one), viser's own decoder must accept the frame too; elsewhere a
second decode would only repeat the work (a test holds that whatever passes, viser reads).
:func:`guard_messages`
puts it in front of viser's websocket handler (see :mod:`.viser_seam`): a frame with a problem
is dropped before viser sees it, and the first one on each connection is said once on stderr.

>>> import msgpack
>>> problem(msgpack.packb({"type": "TransformControlsUpdateMessage", "name": "/target",
...                        "owner": "0", "wxyz": [1, 0, 0, 0], "position": [0.2, 0.1]}))
'TransformControlsUpdateMessage.position: expected 3 numbers, got a list of 2'
>>> problem(msgpack.packb({"type": "GuiUpdateMessage", "uuid": "a", "updates": {"value": 1}}))
"""

from __future__ import annotations

import dataclasses
import functools
import sys
import threading
import typing
from collections.abc import Callable
from typing import Any

from .guard import shown

SAID_MAX = 100        # connections whose first dropped message is said on stderr (then quiet)


def _what(value) -> str:
    """A received value, briefly: its type, and its length for a sequence."""
    if isinstance(value, (list, tuple)):
        return f"a list of {len(value)}"
    if isinstance(value, (bytes, str)):
        return f"{type(value).__name__} {shown(value if isinstance(value, str) else repr(value))}"
    if isinstance(value, bool) or value is None:
        return repr(value)
    if isinstance(value, (int, float)):
        return f"{type(value).__name__} {value!r}"
    return f"a {type(value).__name__}"


def _real(v) -> bool:
    """An int or a float (msgpack's numbers; a bool is not one)."""
    return isinstance(v, (int, float)) and not isinstance(v, bool)


Check = Callable[[Any, str], "str | None"]   # (value, where) → why it does not fit, or None


def _number(value, where):
    return None if _real(value) else f"{where}: expected a number, got {_what(value)}"


def _integer(value, where):
    return None if isinstance(value, int) and not isinstance(value, bool) else \
        f"{where}: expected an integer, got {_what(value)}"


def _anything(value, where):
    return None


@functools.cache
def _compiled(annotation) -> tuple[Check, bool]:
    """The check of one annotation, built once per annotation: ``(check, complete)``, where
    ``complete`` is False if some part of it is not a type this checks (``Any`` is; a nested
    dataclass is not), and viser's own reader must then be asked too."""
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if annotation is float:
        return _number, True
    if annotation is int:
        return _integer, True
    if annotation is bool or annotation is str or annotation is bytes:
        kind = annotation

        def exact(value, where):
            return None if isinstance(value, kind) else \
                f"{where}: expected {kind.__name__}, got {_what(value)}"
        return exact, True
    if annotation is Any:
        return _anything, True
    if origin is typing.Union:
        optional = type(None) in args
        parts = [_compiled(a) for a in args if a is not type(None)]
        checks = [c for c, _ in parts]

        def union(value, where):
            if value is None and optional:
                return None
            found = [c(value, where) for c in checks]
            return None if any(f is None for f in found) else found[0]
        return union, all(ok for _, ok in parts)
    if origin is typing.Literal:
        allowed = ", ".join(map(repr, args))

        def literal(value, where):
            return None if value in args else \
                f"{where}: expected one of {allowed}, got {_what(value)}"
        return literal, True
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            each, ok = _compiled(args[0])

            def any_length(value, where):
                if not isinstance(value, (list, tuple)):
                    return f"{where}: expected a list, got {_what(value)}"
                for i, v in enumerate(value):
                    found = each(v, f"{where}[{i}]")
                    if found is not None:
                        return found
                return None
            return any_length, ok
        parts = [_compiled(a) for a in args]
        checks = [c for c, _ in parts]
        kinds = {a.__name__ if isinstance(a, type) else str(a) for a in args}
        kind = "numbers" if kinds <= {"float", "int"} else "values"
        numbers = all(c is _number for c in checks)

        def fixed(value, where):
            if not isinstance(value, (list, tuple)):
                return f"{where}: expected a list, got {_what(value)}"
            if len(value) != len(checks):
                return f"{where}: expected {len(checks)} {kind}, got {_what(value)}"
            if numbers and all(type(v) is float for v in value):
                return None           # the gizmo's poses: plain floats, nothing to look at
            for i, (v, c) in enumerate(zip(value, checks)):
                found = c(v, f"{where}[{i}]")
                if found is not None:
                    return found
            return None
        return fixed, all(ok for _, ok in parts)
    if origin is dict:
        def text_keys(value, where):
            if not isinstance(value, dict) or not all(isinstance(k, str) for k in value):
                return f"{where}: expected a map with text keys, got {_what(value)}"
            return None
        return text_keys, True
    return _anything, False


@dataclasses.dataclass(frozen=True)
class _Plan:
    """How to check one message type: each field's check, the fields it cannot go without,
    and whether the checks cover everything viser's reader could fail on."""

    checks: dict[str, Check]
    required: tuple[str, ...]
    complete: bool


@functools.cache
def _plan(message_type: type) -> _Plan:
    from viser.infra._messages import get_type_hints_cached

    hints = get_type_hints_cached(message_type)
    fields = [f for f in dataclasses.fields(message_type) if f.name in hints]
    compiled = {f.name: _compiled(hints[f.name]) for f in fields}
    required = tuple(f.name for f in fields if f.init and f.default is dataclasses.MISSING
                     and f.default_factory is dataclasses.MISSING)
    return _Plan({k: c for k, (c, _) in compiled.items()}, required,
                 all(ok for _, ok in compiled.values()))


def _message_types() -> dict[str, type]:
    from viser import _messages

    return _messages.Message._subclass_from_type_string()


def problem(raw) -> str | None:
    """Why one client→server websocket frame must not reach viser (one line), or None."""
    import msgspec.msgpack
    from viser import _messages

    if not isinstance(raw, bytes):
        return f"a text frame ({_what(raw)}); viser's messages are binary msgpack"
    try:
        mapping = msgspec.msgpack.decode(raw)
    except Exception as exc:     # msgspec.DecodeError, or a nesting too deep
        return f"not msgpack ({type(exc).__name__}: {shown(str(exc))})"
    if not isinstance(mapping, dict):
        return f"expected a msgpack map with a 'type', got {_what(mapping)}"
    name = mapping.get("type")
    message_type = _message_types().get(name) if isinstance(name, str) else None
    if message_type is None:
        return f"unknown message type {_what(name)}"
    plan = _plan(message_type)
    for key, value in mapping.items():
        if key == "type":
            continue
        check = plan.checks.get(key)
        if check is None:
            return f"{name} has no field {_what(key)}"
        found = check(value, f"{name}.{key}")
        if found is not None:
            return found
    for key in plan.required:
        if key not in mapping:
            return f"{name} is missing its field {key!r}"
    updates = mapping.get("updates")
    if name == "GuiUpdateMessage" and isinstance(updates, dict) and list(updates) != ["value"]:
        # viser's client sends {value} only, but viser sets any attribute the map names
        # on the input's state: its callbacks, its sync hook, "removed", its props
        keys = ", ".join(shown(str(k)) for k in list(updates)[:4])
        return f"GuiUpdateMessage.updates: expected only a value, got {keys or 'nothing'}"
    if not plan.complete:        # a type this does not check: viser's own reader decides
        try:
            _messages.Message.deserialize(raw)
        except Exception as exc:
            return f"{name} does not decode ({type(exc).__name__}: {shown(str(exc))})"
    return None


class DropLog:
    """Says on stderr the first dropped message of each connection (at most :data:`SAID_MAX`
    connections: a client reconnecting in a loop cannot fill the log)."""

    def __init__(self, stream=None):
        self.stream = stream
        self.dropped = 0
        self._said = 0
        self._lock = threading.Lock()

    def note(self, reason: str, first_on_connection: bool) -> None:
        with self._lock:
            self.dropped += 1
            if not first_on_connection or self._said >= SAID_MAX:
                return
            self._said += 1
        print(f"ik-playground: dropped a websocket message viser would fail on: {reason} "
              f"(said once per connection)", file=self.stream or sys.stderr, flush=True)


def guard_messages(handler: Callable, log: DropLog) -> Callable:
    """viser's websocket ``handler(connection)`` reading only frames without a
    :func:`problem`: the connection's ``recv`` (which viser's reader awaits) skips the rest."""

    async def guarded(connection) -> None:
        recv = connection.recv
        dropped = [0]

        async def checked_recv(*args, **kwargs):
            while True:
                raw = await recv(*args, **kwargs)
                reason = problem(raw)
                if reason is None:
                    return raw
                dropped[0] += 1
                log.note(reason, dropped[0] == 1)

        connection.recv = checked_recv
        return await handler(connection)

    return guarded
