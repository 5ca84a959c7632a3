"""The teaching panels: lessons, solver replay, pinv-vs-DLS, the workspace map, recordings."""

from __future__ import annotations

import time

import numpy as np

from playground.app import extras
from playground.app.extras import compare_step
from playground.app.scene import frame_names, local_rotations_wxyz
from playground.kinematics.arm import get_arm
from playground.lessons import load_lessons, render
from playground.recording import Recording, read_targets_csv_text

from .test_server import drag_and_wait, set_and_wait
from .wsclient import FakeBrowser, number, numbers

PLANAR2 = get_arm("planar2")


# These read the client's state directly: call them inside ``b.wait_for`` predicates (which run
# on the client's loop thread), or through ``b._call`` from the test thread.

def html_with(b: FakeBrowser, marker: str) -> str:
    """The latest content of the GUI html element containing ``marker``."""
    htmls = [str(el.props.get("content", "")) for el in b.c.gui.values()
             if el.type == "GuiHtmlMessage" and not el.removed]
    return next((h for h in reversed(htmls) if marker in h), "")


def markdown_text(b: FakeBrowser) -> list[str]:
    return [str(el.props.get("_markdown", el.props.get("markdown", "")))
            for el in b.c.gui.values() if el.type == "GuiMarkdownMessage"]


def node_wxyz(b: FakeBrowser, name: str) -> np.ndarray:
    return np.array(b.c.node(name).wxyz)


def same_rotation(wxyz_a, wxyz_b, atol: float) -> bool:
    a, c = np.asarray(wxyz_a, float), np.asarray(wxyz_b, float)
    return bool(min(np.abs(a - c).max(), np.abs(a + c).max()) <= atol)  # q and −q agree


def test_opening_a_lesson_sets_up_the_arm_and_shows_live_figures(playground, browser):
    b = browser()
    b.wait_readout()
    lesson = load_lessons("en")[3]                      # singularities: (30°, 2°), pinv
    b.set_value("lesson", lesson.title)
    m = b.readout_mark()
    b.click("open lesson")
    target = lesson.setup.target_m
    r = b.wait_readout(lambda r: np.allclose(numbers(r["ro-target"]), target, atol=5e-5),
                       since=m, what="the lesson's target")
    assert b.element("solver").value == "pseudoinverse"
    body = render(lesson)
    b.wait_for(lambda: any(body[:200] in t for t in markdown_text(b)), 3.0,
               "the lesson text with its figures")
    # σ2 at θ2 = 2°, computed by the library when the lesson opened.
    assert any("0.002750" in t for t in b._call(lambda: markdown_text(b)))
    assert r["ro-status"] == "converged"


def test_replay_shows_exactly_the_solvers_iterates(playground, browser):
    b = browser()
    b.wait_readout()
    set_and_wait(b, "solver", "pseudoinverse")
    b.set_value("replay iterates", True)
    drag_and_wait(b, (0.10, 0.30, 0.0))
    session = next(iter(playground.sessions.values()))
    hist = session.last_result.history
    assert hist and len(hist) >= 3
    names = frame_names(PLANAR2, "/replay")
    for k in (0, len(hist) // 2, len(hist) - 1):
        b.set_value("iterate", k)
        want = local_rotations_wxyz(PLANAR2, hist[k].q)
        # float32 on the wire: quaternion components to ~1e-7.
        b.wait_for(lambda want=want: all(same_rotation(node_wxyz(b, n), w, 1e-6)
                                         for n, w in zip(names[:-1], want)), 3.0,
                   f"iterate {k}")
        text = b._call(lambda: html_with(b, 'id="replay"'))
        assert f'id="replay-k">{k}<' in text
        err_mm = number(text.split("id='replay-error'>")[1])
        assert abs(err_mm - hist[k].error_m * 1000) <= 5e-4 * max(1.0, err_mm)  # 4 digits


def test_pinv_against_dls_shows_the_article_trade_off(playground, browser):
    b = browser()
    b.wait_readout()
    set_and_wait(b, "solver", "DLS (fixed λ)")
    b.set_value("λ", 0.01)
    # Near the stretched pose, then one more millimeter outward along x.
    start = drag_and_wait(b, (0.3499, 0.0, 0.0))
    session = next(iter(playground.sessions.values()))
    q_prev = session.q.copy()
    b.set_value("pinv vs DLS", True)
    target = (0.3495, 0.001, 0.0)
    drag_and_wait(b, target)
    c = compare_step(PLANAR2, q_prev, np.array(target[:2]), 0.01)
    text = b.wait_for(lambda: html_with(b, 'id="compare"') or None, 3.0, "the comparison")
    pinv_speed = numbers(text.split("id='cmp-pinv'>")[1].split("</span>")[0])[1]
    dls_speed = numbers(text.split("id='cmp-dls'>")[1].split("</span>")[0])[1]
    assert abs(pinv_speed - c.pinv_speed_deg_s) <= 0.5 + 1e-6 * c.pinv_speed_deg_s
    assert abs(dls_speed - c.dls_speed_deg_s) <= 0.5
    assert c.pinv_speed_deg_s > c.dls_speed_deg_s   # damping buys joint speed
    assert start["ro-status"] == "converged"


def test_the_workspace_map_is_drawn_with_its_legend(playground, browser):
    b = browser()
    b.wait_readout()
    b.set_value("map", "manipulability")
    b.wait_for(lambda: "/workspace_map" in b.c.nodes, 5.0, "the map image")
    legend = b.wait_for(lambda: html_with(b, 'id="map-legend"') or None, 3.0, "the legend")
    lo = number(legend.split('id="map-min">')[1])
    hi = number(legend.split('id="map-max">')[1])
    # w = L1·L2·|sin θ2| ranges over [0, L1·L2] = [0, 0.03] on the reachable annulus.
    assert 0.0 <= lo < 1e-3 and abs(hi - 0.03) < 1e-3
    assert "0.050, 0.350" in b._call(lambda: html_with(b, "det J = 0"))


def test_a_recording_round_trips_to_the_mirror_targets_file(playground, browser):
    b = browser()
    b.wait_readout()
    b.click("start recording")
    targets = [(0.20, 0.10, 0.0), (0.22, 0.12, 0.0), (0.24, 0.14, 0.0)]
    for t in targets:
        drag_and_wait(b, t)
    b.click("stop recording")                         # the same button, relabelled
    session = next(iter(playground.sessions.values()))
    b.wait_for(lambda: not session.settings.recording, 3.0, "the recording to stop")
    rec = session.extras.recording
    assert len(rec) >= len(targets)
    rows = read_targets_csv_text(rec.targets_csv_text())
    for t in targets:
        assert any(np.allclose(row, t[:2], atol=1e-12) for row in rows), (t, rows)
    time.sleep(0.1)
    count = b._call(lambda: html_with(b, "rec-count"))
    assert number(count.split("rec-count'>")[1]) == len(rec)


def test_an_arm_change_stops_the_recording_and_says_so(playground, browser):
    """A recording holds one arm's samples: switching the arm (or opening a lesson on another
    arm) stops it, the panel says why, and solving goes on."""
    b = browser()
    b.wait_readout()
    session = next(iter(playground.sessions.values()))
    b.click("start recording")
    for t in [(0.20, 0.10, 0.0), (0.22, 0.12, 0.0)]:
        drag_and_wait(b, t)
    before = len(session.extras.recording)
    assert before >= 2
    set_and_wait(b, "arm", "planar3", lambda r: "ro-q-theta3" in r.cells)
    for t in [(0.25, 0.10, 0.0), (0.26, 0.11, 0.0)]:
        r = drag_and_wait(b, t)
        assert r["ro-status"] == "converged"
    assert playground.worker.errors == 0, "the worker raised after the arm change"
    assert not session.settings.recording
    assert b.element("start recording").label == "start recording"
    note = b.wait_for(lambda: "rec-note" in html_with(b, "rec-count") and
                      html_with(b, "rec-count"), 3.0, "the recording panel's note")
    assert "planar3" in note and "(stopped)" in note
    rec = session.extras.recording
    assert len(rec) == before and rec.dof == PLANAR2.dof     # planar2's samples, kept to save
    # A new recording records the new arm.
    b.click("start recording")
    drag_and_wait(b, (0.24, 0.12, 0.0))
    b.wait_for(lambda: session.extras.recording is not rec and
               len(session.extras.recording) >= 1, 3.0, "a new recording")
    assert session.extras.recording.dof == 3
    assert "rec-note" not in b._call(lambda: html_with(b, "rec-count"))
    # Opening a lesson on planar2 stops it too.
    lesson = load_lessons("en")[0]
    assert lesson.setup.arm == "planar2"
    b.set_value("lesson", lesson.title)
    m = b.readout_mark()
    b.click("open lesson")
    b.wait_readout(lambda r: "ro-q-theta3" not in r.cells, since=m, what="planar2's readout")
    drag_and_wait(b, (0.20, 0.10, 0.0))
    assert playground.worker.errors == 0
    assert not session.settings.recording
    assert session.extras.recording.dof == 3


def test_a_sample_the_recording_refuses_is_reported_not_raised(playground, browser):
    b = browser()
    b.wait_readout()
    session = next(iter(playground.sessions.values()))
    b.click("start recording")
    drag_and_wait(b, (0.20, 0.10, 0.0))
    b.wait_quiet(0.2)
    # A recording that already holds a sample of another shape (a 3-D target, 3 joints):
    # planar2's next sample does not fit it, and Recording says so with an InvalidInput.
    other = Recording()
    other.record(0.0, (0.1, 0.1, 0.1), (0.0, 0.0, 0.0), "converged", (0.3, 0.2, 0.1), 0.006)
    session.extras.recording = other
    r = drag_and_wait(b, (0.22, 0.12, 0.0))
    assert r["ro-status"] == "converged"
    assert playground.worker.errors == 0
    note = b.wait_for(lambda: "rec-note" in html_with(b, "rec-count") and
                      html_with(b, "rec-count"), 3.0, "the recording panel's note")
    assert "not recorded" in note and "target coordinates" in note, note
    assert len(other) == 1


def test_the_workspace_map_is_computed_once_for_all_tabs(playground, browser):
    a, b = browser(), browser()
    a.wait_readout()
    b.wait_readout()
    key = (PLANAR2.name, "condition", "down", extras.MAP_CELLS)   # home has θ2 = 45° > 0
    a.set_value("map", "condition")
    a.wait_for(lambda: "/workspace_map" in a.c.nodes, 10.0, "tab A's map")
    first = extras._maps[key]
    b.set_value("map", "condition")
    b.wait_for(lambda: "/workspace_map" in b.c.nodes, 10.0, "tab B's map")
    assert extras._maps[key] is first, "tab B's map was computed again"
    sent = [np.asarray(t.node("/workspace_map").props["_data"]) for t in (a, b)]
    assert np.array_equal(sent[0], sent[1])
    # κ's colour scale tops out at the "singular" threshold, log10(1e3) = 3, or below it.
    legend = b.wait_for(lambda: html_with(b, 'id="map-legend"') or None, 3.0, "the legend")
    assert 0.0 <= number(legend.split('id="map-min">')[1]) < number(
        legend.split('id="map-max">')[1]) <= 3.0        # κ ≥ 1: log10 κ ≥ 0
    # Going back to a map shown before is a cache hit too.
    b.set_value("map", "manipulability")
    b.wait_for(lambda: "map-legend" in html_with(b, "w: "), 10.0, "the w map")
    b.set_value("map", "condition")
    b.wait_for(lambda: "κ (log10)" in html_with(b, "map-legend"), 10.0, "the κ map again")
    assert extras._maps[key] is first


def test_the_map_cache_is_bounded_and_tells_every_asker():
    """shared_map on its own: each asker of a map being computed hears once when it is ready;
    only the MAP_CACHE_SIZE most recently used maps are kept."""
    import threading

    done: dict[int, threading.Event] = {}
    sizes = range(8, 8 + extras.MAP_CACHE_SIZE + 3)         # small grids: fast to compute
    for n in sizes:
        done[n] = threading.Event()
        assert extras.shared_map(PLANAR2, "sigma_min", "up", n, done[n].set) is None
        # A second asker while it is computing is told too (no second computation).
        again = threading.Event()
        made = extras.shared_map(PLANAR2, "sigma_min", "up", n, again.set)
        assert (made is None and again.wait(10.0)) or made is not None
        assert done[n].wait(10.0), f"never told that the {n}² map is ready"
        made = extras.shared_map(PLANAR2, "sigma_min", "up", n, lambda: None)
        assert made is not None and made.image.shape == (n, n, 4)
    # The most recently used ones, whatever was there before.
    assert set(extras._maps) == {("planar2", "sigma_min", "up", n)
                                 for n in sizes[-extras.MAP_CACHE_SIZE:]}
