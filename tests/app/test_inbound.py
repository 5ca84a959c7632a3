"""Messages viser would fail on are dropped before it reads them (playground/app/inbound.py).

Each frame below made viser 1.1 raise in its reader (a traceback in the server's log and the
tab's socket closed with 1011) or store a pose the solver's thread could not assign into. Each
must be named by :func:`problem`, and on a real server the tab must stay connected, answer its
next drag, and the log must say it once, on one line, with no traceback.
"""

from __future__ import annotations

import logging
import math
import time
import typing

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from playground.app.inbound import SAID_MAX, DropLog, _message_types, _plan, problem

from .test_server import drag_and_wait

GIZMO = {"type": "TransformControlsUpdateMessage", "name": "/target", "owner": "0",
         "wxyz": [1.0, 0.0, 0.0, 0.0], "position": [0.2, 0.1, 0.0]}
GUI = {"type": "GuiUpdateMessage", "uuid": "abc", "updates": {"value": 1.0}}

BAD = {
    "unknown-type": ({"type": "Nope"}, "unknown message type str 'Nope'"),
    "no-type": ({"name": "/target"}, "unknown message type None"),
    "not-a-map": ([1, 2, 3], "expected a msgpack map with a 'type', got a list of 3"),
    "extra-field": ({**GIZMO, "extra": 1}, "TransformControlsUpdateMessage has no field "
                                           "str 'extra'"),
    "missing-field": ({k: v for k, v in GIZMO.items() if k != "position"},
                      "TransformControlsUpdateMessage is missing its field 'position'"),
    "short-position": ({**GIZMO, "position": [0.2]},
                       "TransformControlsUpdateMessage.position: expected 3 numbers, got a "
                       "list of 1"),
    "long-position": ({**GIZMO, "position": list(range(1000))},
                      "position: expected 3 numbers, got a list of 1000"),
    "text-coordinate": ({**GIZMO, "position": ["a", 0.1, 0.0]},
                        "position[0]: expected a number, got str 'a'"),
    "nested": ({**GIZMO, "wxyz": [[1.0], 0.0, 0.0, 0.0]},
               "wxyz[0]: expected a number, got a list of 1"),
    "bool-coordinate": ({**GIZMO, "position": [True, 0.1, 0.0]},
                        "position[0]: expected a number, got True"),
    "nil-position": ({**GIZMO, "position": None}, "position: expected a list, got None"),
    "number-name": ({**GIZMO, "name": 7}, "TransformControlsUpdateMessage.name: expected str, "
                                          "got int 7"),
    "list-uuid": ({**GUI, "uuid": ["x"]}, "GuiUpdateMessage.uuid: expected str, got a list"),
    "updates-not-a-map": ({**GUI, "updates": 5}, "GuiUpdateMessage.updates: expected a map "
                                                 "with text keys, got int 5"),
    "number-keys": ({**GUI, "updates": {1: 2}}, "expected a map with text keys"),
    "gui-callbacks": ({**GUI, "updates": {"update_cb": 5}},
                      "GuiUpdateMessage.updates: expected only a value, got 'update_cb'"),
    "gui-removed": ({**GUI, "updates": {"value": 1, "removed": True}},
                    "expected only a value, got 'value', 'removed'"),
    "gui-nothing": ({**GUI, "updates": {}}, "expected only a value, got nothing"),
    "camera-empty": ({"type": "ViewerCameraMessage"}, "ViewerCameraMessage is missing its field"),
}


@pytest.mark.parametrize("msg,reason", BAD.values(), ids=BAD.keys())
def test_a_malformed_frame_is_named(msg, reason):
    found = problem(msgpack.packb(msg))
    assert found is not None and reason in found, found
    assert "\n" not in found and len(found) < 300


def test_frames_that_are_not_msgpack_maps_are_named():
    assert problem("text").startswith("a text frame")
    assert problem(b"\xc1").startswith("not msgpack")
    assert problem(msgpack.packb(list(range(100_000))))[:40] == \
        "expected a msgpack map with a 'type', go"


GOOD = {
    "drag": GIZMO,
    "int-coordinates": {**GIZMO, "position": [0, 1, 2]},         # JSON numbers: ints too
    "nan-pose": {**GIZMO, "position": [math.nan, math.inf, -math.inf]},  # the tab rejects it
    "gui-any-value": {**GUI, "updates": {"value": [None, "x", {"a": 1}]}},
    "drag-start": {"type": "TransformControlsDragStartMessage", "name": "/target", "owner": "0"},
    "camera": {"type": "ViewerCameraMessage", "wxyz": [1, 0, 0, 0], "position": [1, 2, 3],
               "fov": 1.3, "near": 0.01, "far": 1000.0, "image_height": 600,
               "image_width": 800, "look_at": [0, 0, 0], "up_direction": [0, 0, 1]},
}


@pytest.mark.parametrize("msg", GOOD.values(), ids=GOOD.keys())
def test_what_a_browser_sends_passes(msg):
    assert problem(msgpack.packb(msg)) is None


def test_the_drop_log_says_each_connection_once_and_is_bounded(capsys):
    log = DropLog()
    for i in range(SAID_MAX + 50):
        log.note(f"reason {i}", first_on_connection=True)
        log.note(f"again {i}", first_on_connection=False)
    err = capsys.readouterr().err.splitlines()
    assert len(err) == SAID_MAX and log.dropped == 2 * (SAID_MAX + 50)
    assert err[0] == ("ik-playground: dropped a websocket message viser would fail on: "
                      "reason 0 (said once per connection)")


def test_a_real_server_drops_them_and_the_tab_keeps_answering(playground, browser, capfd,
                                                                caplog):
    b = browser()
    b.wait_readout(what="the first readout")
    owner = b.gizmo().owner
    for i, (msg, _) in enumerate(BAD.values()):
        msg = dict(msg) if isinstance(msg, dict) else msg
        if isinstance(msg, dict) and msg.get("owner") == "0":
            msg["owner"] = owner
        b.send(msg)
        drag_and_wait(b, (0.20 + 0.001 * i, 0.12, 0.0), timeout=20.0)
    b.send("a text frame")        # what a browser never sends: text instead of msgpack
    drag_and_wait(b, (0.25, 0.05, 0.0), timeout=20.0)
    assert not b.closed, b.c.close_reason
    session = playground.sessions[next(iter(playground.sessions))]
    for gizmo in (session.view.gizmo, session.view.obstacle_gizmo):   # what viser stored
        assert gizmo.position.shape == (3,) and gizmo.wxyz.shape == (4,)
        assert gizmo.position.dtype == gizmo.wxyz.dtype == np.float64
    err = capfd.readouterr().err
    assert "Traceback" not in err, err[-3000:]
    said = [line for line in err.splitlines() if "dropped a websocket message" in line]
    assert said == ["ik-playground: dropped a websocket message viser would fail on: unknown "
                    "message type str 'Nope' (said once per connection)"], said
    assert [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING] == []
    assert playground.gate.drops.dropped == len(BAD) + 1
    assert playground.worker.errors == 0


@pytest.mark.browser
def test_nothing_a_real_browser_sends_is_dropped(playground):
    """viser's own client in Chromium: loading the page, picking a solver, typing λ, ticking
    a checkbox and pressing reset all reach the tab, and the check drops none of it."""
    import os

    from tests.e2e.conftest import CHROMIUM, CHROMIUM_ARGS
    from tests.e2e.test_browser import _number_input, _pick

    if not os.access(CHROMIUM, os.X_OK):
        pytest.skip(f"{CHROMIUM} is not installed (apt-get install chromium)")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.set_default_timeout(60_000)
            page.goto(f"http://127.0.0.1:{playground.port}/")
            page.wait_for_selector("#ro-status")
            session = next(iter(playground.sessions.values()))
            _pick(page, "analytic", "DLS (fixed λ)")
            lam = _number_input(page, "λ")
            lam.fill("0.1")
            lam.press("Enter")
            page.get_by_text("textbook iteration", exact=True).click()

            def settings_become(want, what: str):
                deadline = time.monotonic() + 60
                while time.monotonic() < deadline:
                    s = session.settings
                    if (s.solver, s.lam, s.textbook) == want:
                        return
                    time.sleep(0.05)
                raise AssertionError(f"{what}: the tab has {session.settings}")

            settings_become(("dls", 0.1, True), "after the solver, λ and the checkbox")
            page.get_by_role("button", name="reset").click()
            settings_become(("analytic", 0.04, False), "after reset")
        finally:
            browser.close()
    assert playground.gate.drops.dropped == 0


def _values(annotation):
    """Every kind of value :func:`problem` lets through for ``annotation`` (a strategy)."""
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if annotation is float:
        return st.one_of(st.floats(allow_nan=True), st.integers(-2**63, 2**63 - 1))
    if annotation is int:
        return st.integers(-2**63, 2**63 - 1)
    if annotation is bool:
        return st.booleans()
    if annotation is str:
        return st.text(max_size=8)
    if annotation is bytes:
        return st.binary(max_size=8)
    if annotation is typing.Any:
        small = st.integers(-2**63, 2**63 - 1)
        return st.one_of(st.none(), small, st.text(max_size=4), st.lists(small, max_size=3))
    if origin is typing.Union:
        return st.one_of(*[st.none() if a is type(None) else _values(a) for a in args])
    if origin is typing.Literal:
        return st.sampled_from(args)
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return st.lists(_values(args[0]), max_size=4)
        return st.tuples(*[_values(a) for a in args]).map(list)
    if origin is dict:
        return st.dictionaries(st.text(max_size=4), _values(typing.Any), max_size=3)
    raise AssertionError(f"no values for {annotation!r}")


COMPLETE = sorted(name for name, t in _message_types().items() if _plan(t).complete)


def test_most_message_types_are_checked_without_viser_s_reader():
    """The gizmo's and the GUI's messages (a tab's traffic) skip the second decode."""
    assert {"TransformControlsUpdateMessage", "GuiUpdateMessage",
            "ViewerCameraMessage"} <= set(COMPLETE)


@pytest.mark.parametrize("name", COMPLETE)
@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_what_passes_a_complete_check_viser_reads(name, data):
    """For a type whose check is complete (viser's reader is then not asked), every frame
    the check passes must decode in viser's reader: required fields only, or all of them."""
    from viser.infra._messages import Message, get_type_hints_cached

    message_type = _message_types()[name]
    hints = get_type_hints_cached(message_type)
    plan = _plan(message_type)
    keys = plan.required if data.draw(st.booleans()) else tuple(plan.checks)
    mapping = {"type": name, **{k: data.draw(_values(hints[k]), label=k) for k in keys}}
    if name == "GuiUpdateMessage":
        mapping["updates"] = {"value": mapping["updates"].get("value", 1)}
    raw = msgpack.packb(mapping)
    assert problem(raw) is None, mapping
    Message.deserialize(raw)      # raises if the check let through what viser cannot read
