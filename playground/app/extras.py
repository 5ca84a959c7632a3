"""The playground's teaching panels: lessons, solver replay, pinv-vs-DLS ghosts, workspace maps
and recordings.

Each panel builds its GUI in the session's panel, records requests through
``session.request`` (never solving in a callback), and updates its scene nodes from
:meth:`Session.process` on the worker thread, through the ``after_solve`` hook.
"""

from __future__ import annotations

import html
import io
import threading
import time
import traceback
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import viser

from ..kinematics.arm import Arm
from ..kinematics.errors import PlaygroundError
from ..kinematics.jacobian import position_jacobian
from ..kinematics.maps import planar_metric_map
from ..kinematics.numeric import IKResult, step_figures
from ..lessons import load_lessons, render
from ..recording import Recording
from ..tables import CONTROL_RATE_HZ, DAMPING_STEP_M
from . import scene as sc
from .readouts import KAPPA_SINGULAR, fmt

if TYPE_CHECKING:
    from .session import Session, Settings

PINV_COLOR = (234, 88, 12)
DLS_COLOR = (8, 145, 178)
REPLAY_COLOR = (147, 51, 234)
MAP_METRICS = ("off", "manipulability", "condition", "sigma_min")
MAP_LABELS = {"manipulability": "w", "condition": "κ (log10)", "sigma_min": "σ_min"}
MAP_CELLS = 256             # grid points per side of a workspace map
MAP_CACHE_SIZE = 16         # maps kept for all tabs (the presets have 12: 2 arms × 3 × 2)

# A perceptual dark-to-light map (viridis-like anchors), interpolated.
_CMAP = np.array([(68, 1, 84), (59, 82, 139), (33, 145, 140), (94, 201, 98), (253, 231, 37)],
                 dtype=float)


def colorize(values: np.ndarray, mask: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """RGBA uint8 image of ``values`` scaled from ``lo`` to ``hi``; masked cells transparent."""
    span = hi - lo if hi > lo else 1.0
    t = np.clip((np.where(mask, values, lo) - lo) / span, 0.0, 1.0) * (len(_CMAP) - 1)
    i = np.minimum(t.astype(int), len(_CMAP) - 2)
    f = (t - i)[..., None]
    rgb = _CMAP[i] * (1 - f) + _CMAP[i + 1] * f
    alpha = np.where(mask, 200, 0)[..., None]
    return np.concatenate([rgb, alpha], axis=-1).astype(np.uint8)


def legend_html(label: str, lo: float, hi: float) -> str:
    stops = ", ".join(f"rgb{tuple(int(c) for c in row)}" for row in _CMAP)
    return (f'<div id="map-legend" style="font-size:0.8em">{label}: '
            f'<span id="map-min">{fmt(lo, ".4g")}</span>'
            f'<span style="display:inline-block;width:50%;height:0.8em;margin:0 6px;'
            f'background:linear-gradient(to right, {stops})"></span>'
            f'<span id="map-max">{fmt(hi, ".4g")}</span></div>')


@dataclass(frozen=True)
class MapImage:
    """A workspace map ready to draw: the RGBA image (rows from max y down), its colour scale,
    its side [m] and the singular circles' radii; or, if it could not be made, why."""

    image: np.ndarray | None
    lo: float = 0.0
    hi: float = 1.0
    size_m: float = 0.0
    radii_m: tuple[float, ...] = ()
    error: str = ""


def make_map_image(arm: Arm, which: str, branch: str, n: int = MAP_CELLS) -> MapImage:
    m = planar_metric_map(arm, which, branch=branch, n=n)
    values = m.values
    if which == "condition":
        values = np.log10(np.where(np.isfinite(values), values, 1e12))
    lo, hi = (float(values[m.mask].min()), float(values[m.mask].max())) if m.mask.any() \
        else (0.0, 1.0)
    if which == "condition":
        hi = min(hi, float(np.log10(KAPPA_SINGULAR)))  # and beyond all read as "singular"
    image = colorize(values, m.mask, lo, hi)[::-1]  # image rows run top (max y) down
    image.setflags(write=False)
    return MapImage(image, lo, hi, 2 * m.extent_m, tuple(m.singular_radii_m))


_maps: OrderedDict[tuple, tuple[Arm, MapImage]] = OrderedDict()
_maps_waiting: dict[tuple, list[Callable[[], None]]] = {}
_maps_lock = threading.Lock()


def shared_map(arm: Arm, which: str, branch: str, n: int,
               ready: Callable[[], None]) -> MapImage | None:
    """The map for these settings, shared by every tab (the last MAP_CACHE_SIZE used).

    A map computed before comes back at once. Otherwise this returns None, computes it on a
    thread of its own (once, however many tabs ask) and then calls each asker's ``ready()``:
    a 256² map takes 0.1–0.3 s, which the solver worker would otherwise make every tab wait.
    """
    key = (arm.name, which, branch, n)
    with _maps_lock:
        hit = _maps.get(key)
        if hit is not None and hit[0] is arm:
            _maps.move_to_end(key)
            return hit[1]
        computing = key in _maps_waiting
        waiting = _maps_waiting.setdefault(key, [])
        if ready not in waiting:
            waiting.append(ready)
    if not computing:
        threading.Thread(target=_compute_map, args=(key, arm), name="workspace-map",
                         daemon=True).start()
    return None


def _compute_map(key: tuple, arm: Arm) -> None:
    _, which, branch, n = key
    try:
        made = make_map_image(arm, which, branch, n)
    except PlaygroundError as exc:
        made = MapImage(None, error=str(exc))
    except Exception as exc:  # a bug: say so once instead of retrying on every update
        traceback.print_exc()
        made = MapImage(None, error=f"could not compute the map ({type(exc).__name__}: {exc})")
    with _maps_lock:
        _maps[key] = (arm, made)
        _maps.move_to_end(key)
        while len(_maps) > MAP_CACHE_SIZE:
            _maps.popitem(last=False)
        waiting = _maps_waiting.pop(key, [])
    for ready in waiting:
        ready()


@dataclass(frozen=True)
class StepComparison:
    """One control step from ``q`` for a commanded tool step, pinv against DLS (the article's
    damping table): the poses it leads to, |Δq| [°], its speed [°/s] and the tool motion
    |J·Δq| [mm] it actually makes."""

    q: np.ndarray
    q_pinv: np.ndarray
    q_dls: np.ndarray
    pinv_deg: float
    dls_deg: float
    pinv_speed_deg_s: float
    dls_speed_deg_s: float
    pinv_mm: float
    dls_mm: float
    lam: float


def compare_step(arm: Arm, q: np.ndarray, step_m: np.ndarray, lam: float) -> StepComparison:
    """``J⁺e`` against ``Jᵀ(JJᵀ + λ²I)⁻¹e`` at ``q`` for the tool step ``e = step_m``, computed
    from J and e as the article does (not by solving to a target)."""
    J = position_jacobian(arm, q)
    p = step_figures(J, step_m, 0.0, CONTROL_RATE_HZ)
    d = step_figures(J, step_m, lam, CONTROL_RATE_HZ)
    return StepComparison(q, q + p.dq_rad, q + d.dq_rad, p.size_deg, d.size_deg,
                          p.speed_deg_s, d.speed_deg_s, p.motion_mm, d.motion_mm, lam)


def commanded_step(arm: Arm) -> np.ndarray:
    """The article's commanded tool step, 1 mm in x, in the arm's task coordinates [m]."""
    step = np.zeros(arm.position_dim)
    step[:2] = DAMPING_STEP_M
    return step


def plot_png(history: list[tuple[float, float, float, float]], width: int = 640,
             height: int = 320) -> bytes:
    """σ1, σ2 and w over time as a PNG (drawn with Pillow, which viser already depends on)."""
    from PIL import Image, ImageDraw

    img = Image.new("RGB", (width, height), "white")
    d = ImageDraw.Draw(img)
    pad = 40
    d.rectangle([pad, 10, width - 10, height - pad], outline=(120, 120, 120))
    if len(history) >= 2:
        a = np.array(history, dtype=float)
        t = a[:, 0]
        top = float(np.max(a[:, 1:])) or 1.0
        # ASCII labels: Pillow's built-in font has no Greek (σ came out as a box)
        for col, color, name in ((1, (37, 99, 235), "sigma1"), (2, (220, 38, 38), "sigma2"),
                                 (3, (22, 163, 74), "w")):
            xs = pad + (t - t[0]) / max(t[-1] - t[0], 1e-9) * (width - pad - 10)
            ys = (height - pad) - a[:, col] / top * (height - pad - 10)
            d.line(list(zip(xs.tolist(), ys.tolist())), fill=color, width=2)
            d.text((pad + 10 + 60 * (col - 1), height - pad + 8), name, fill=color)
        d.text((4, 10), f"{top:.3g}", fill=(60, 60, 60))
        d.text((4, height - pad - 10), "0", fill=(60, 60, 60))
        d.text((width - 90, height - pad + 8), f"{t[-1] - t[0]:.1f} s", fill=(60, 60, 60))
    buf = io.BytesIO()
    img.save(buf, format="PNG")
    return buf.getvalue()


def save_file(client, name: str, data: bytes) -> None:
    """Have the browser save ``data`` as ``name`` at once (viser's default only shows a
    notification with a link to click)."""
    try:
        client.send_file_download(name, data, save_immediately=True)
    except TypeError:         # a viser 1.1.x without the option: the link, then
        client.send_file_download(name, data)


class Extras:
    """The teaching panels of one session."""

    def __init__(self, session: Session, tabs):
        self.s = session
        gui = session.client.gui
        self.lessons = {lang: load_lessons(lang) for lang in ("en", "ko")}
        with tabs.add_tab("Lesson"):
            self.lang_dd = gui.add_dropdown("language", ("en", "ko"), initial_value="en")
            self.lesson_dd = gui.add_dropdown("lesson", self._titles("en"),
                                              initial_value=self._titles("en")[0])
            self.open_btn = gui.add_button("open lesson")
            self.lesson_md = gui.add_markdown("", visible=False)
        explore = tabs.add_tab("Explore")
        with explore, gui.add_folder("Replay & compare"):
            self.replay_cb = gui.add_checkbox("replay iterates", False,
                                              hint="step through the last numeric solve")
            self.replay_sl = gui.add_slider("iterate", min=0, max=1, step=1, initial_value=0)
            self.replay_md = gui.add_html("")
            self.compare_cb = gui.add_checkbox("pinv vs DLS", False,
                                               hint="one control step asking the hand for 1 mm "
                                                    "in x, both ways, from where the arm was "
                                                    "when the target was set")
            self.compare_md = gui.add_html("")
        with explore, gui.add_folder("Workspace map"):
            self.map_dd = gui.add_dropdown("map", MAP_METRICS, initial_value="off")
            self.map_md = gui.add_html("")
        with explore, gui.add_folder("Recording"):
            self.rec_btn = gui.add_button("start recording")
            self.save_btn = gui.add_button("save recording (CSV)")
            self.targets_btn = gui.add_button("save targets for the mirror (CSV)")
            self.replay_rec_btn = gui.add_button("replay recording")
            self.png_btn = gui.add_button("export σ/w plot (PNG)")
            self.rec_md = gui.add_html("")
        self.recording: Recording | None = None
        self._recording_on = False
        self._rec_note = ""   # why the recording stopped or missed a sample, or its replay
        self._rec_t0 = 0.0
        self._map_key = None
        self.map_image = None
        self._cmp_from: np.ndarray | None = None   # where the arm was when the target was set
        self._cmp_target = None                    # … that target
        self._cmp_key = None                       # what the comparison shown was made of
        self._wire()

    def _titles(self, lang: str) -> tuple[str, ...]:
        return tuple(lesson.title for lesson in self.lessons[lang])

    # --- callbacks: record requests only ---------------------------------------------------

    def _wire(self) -> None:
        from .session import MAX_ITER_LIMIT, _boolean, _one_of, _whole

        s = self.s

        @self.lang_dd.on_update
        async def _(event: viser.GuiEvent) -> None:  # no waiting: safe on the event loop
            if event.client_id is None:
                return
            v = event.target.value
            if v not in self.lessons:
                s.request(rejected=f"ignored language = {v!r}: expected one of "
                                   f"{', '.join(self.lessons)}")
                return
            s.request(rejected="")
            self.lesson_dd.options = self._titles(v)
            self.lesson_dd.value = self._titles(v)[0]

        @self.open_btn.on_click
        async def _(event: viser.GuiEvent) -> None:  # records only: in order with drags
            lang = self.lang_dd.value
            titles = self._titles(lang) if lang in self.lessons else ()
            if self.lesson_dd.value not in titles:
                s.request(rejected=f"ignored lesson = {self.lesson_dd.value!r}: expected the "
                                   f"title of a lesson in {lang!r}")
                return
            slug = self.lessons[lang][titles.index(self.lesson_dd.value)].slug
            s.request(lesson=f"{lang}/{slug}", lesson_seq=s.settings.lesson_seq + 1)

        # The iterate slider runs up to the last iterate of a solve of at most MAX_ITER_LIMIT.
        s.control(self.replay_cb, "replay iterates", _boolean, lambda v: {"replay": v})
        s.control(self.replay_sl, "iterate", _whole(0, MAX_ITER_LIMIT),
                  lambda v: {"replay_k": v})
        s.control(self.compare_cb, "pinv vs DLS", _boolean, lambda v: {"compare": v})
        s.control(self.map_dd, "map", _one_of(MAP_METRICS), lambda v: {"map_metric": v})

        @self.rec_btn.on_click
        async def _(event: viser.GuiEvent) -> None:  # records only: in order with drags
            s.request(recording=not s.settings.recording, rejected="")

        @self.save_btn.on_click
        def _(event: viser.GuiEvent) -> None:
            self._download(event.client, "recording.csv",
                           lambda r: r.to_csv_text().encode())

        @self.targets_btn.on_click
        def _(event: viser.GuiEvent) -> None:
            self._download(event.client, "targets.csv",
                           lambda r: r.targets_csv_text().encode())

        @self.png_btn.on_click
        def _(event: viser.GuiEvent) -> None:
            if event.client is not None:
                save_file(event.client, "sigma_w.png", plot_png(list(s.plot_history)))

        @self.replay_rec_btn.on_click
        def _(event: viser.GuiEvent) -> None:
            rec = self.recording
            if rec is None or len(rec) == 0:
                self.rec_md.content = "<i>nothing recorded yet</i>"
                return
            self._start_replay(rec)

    def _download(self, client, name: str, encode) -> None:
        rec = self.recording
        if client is None:
            return
        if rec is None or len(rec) == 0:
            self.rec_md.content = "<i>nothing recorded yet</i>"
            return
        try:
            save_file(client, name, encode(rec))
        except PlaygroundError as exc:
            self.rec_md.content = f"<i>{exc}</i>"

    def _start_replay(self, rec: Recording) -> None:
        """Feed the recorded targets back at their recorded times (a short-lived thread)."""
        import threading

        samples = list(rec)
        s = self.s
        self._say(f"replaying {len(samples)} samples…")

        def run() -> None:
            t0 = time.perf_counter()
            for sample in samples:
                delay = sample.time_s - (time.perf_counter() - t0)
                if delay > 0:
                    time.sleep(delay)
                target = tuple(sample.target_m) + (0.0,) * (3 - len(sample.target_m))
                s.request(target_m=target, self_motion_rad=0.0, rejected="")
                s.gizmo.position = target
            self._say(f"replayed {len(samples)} samples")

        threading.Thread(target=run, name="replay", daemon=True).start()

    def _say(self, note: str) -> None:
        """Show ``note`` under the recording's sample count until the next note (a new
        recording clears it). The worker draws it with the count, so the next solve keeps it
        instead of writing over it."""
        self._rec_note = note
        self.s.redraw()

    # --- worker side -----------------------------------------------------------------------

    def open_lesson(self, spec: str):
        """(lesson, rendered Markdown) of ``"lang/slug"``."""
        lang, slug = spec.split("/", 1)
        lesson = next(ls for ls in self.lessons[lang] if ls.slug == slug)
        return lesson, render(lesson)

    def show_lesson(self, markdown: str) -> None:
        self.lesson_md.content = markdown
        self.lesson_md.visible = True

    def on_arm(self, arm: Arm) -> None:
        """The scene was rebuilt for ``arm``: make this panel's nodes anew."""
        scene = self.s.client.scene
        self.replay_ghost = sc.ArmVisual(scene, arm, "/replay", opacity=0.45,
                                         color=REPLAY_COLOR)
        self.pinv_ghost = sc.ArmVisual(scene, arm, "/cmp_pinv", opacity=0.45, color=PINV_COLOR)
        self.dls_ghost = sc.ArmVisual(scene, arm, "/cmp_dls", opacity=0.45, color=DLS_COLOR)
        for g in (self.replay_ghost, self.pinv_ghost, self.dls_ghost):
            g.set_visible(False)
        if self.map_image is not None:
            self.map_image.remove()
            self.map_image = None
        self._map_key = None
        self.map_dd.disabled = arm.task != "xy"
        self._cmp_from, self._cmp_target, self._cmp_key = None, None, None
        if self._recording_on:  # the session stops it (see Session._apply_reset)
            self._rec_note = (f"stopped: the arm changed to {arm.name}, and a recording holds "
                              f"one arm's samples; start a new one to record this arm")

    def remove_nodes(self) -> None:
        for g in (self.replay_ghost, self.pinv_ghost, self.dls_ghost):
            g.remove()

    def after_solve(self, arm: Arm, st: Settings, result: IKResult, q_prev: np.ndarray,
                    new_solve: bool) -> None:
        self._replay(arm, st, result, new_solve)
        self._compare(arm, st, q_prev)
        self._map(arm, st, result)
        self._record(arm, st, result, new_solve)

    def _replay(self, arm: Arm, st: Settings, result: IKResult, new_solve: bool) -> None:
        hist = result.history or ()
        if new_solve:
            top = max(len(hist) - 1, 1)
            k = max(len(hist) - 1, 0)
            sc.put(self.replay_sl, "max", top)
            if self.replay_sl.value != k:
                self.replay_sl.value = k
            if st.replay_k != k:
                self.s.note(replay_k=k)
        else:
            k = st.replay_k
        show = st.replay and len(hist) > 0
        self.replay_ghost.set_visible(show)
        if not show:
            sc.put(self.replay_md, "content", "<i>numeric solves only</i>" if st.replay else "")
            return
        k = int(np.clip(k, 0, len(hist) - 1))
        it = hist[k]
        self.replay_ghost.update(it.q)
        self.replay_md.content = (
            f'<div id="replay" style="font-size:0.85em">iterate <b id="replay-k">{k}</b> of '
            f"{len(hist) - 1}: error <span id='replay-error'>{it.error_m * 1000:.4g}</span> mm, "
            f"step <span id='replay-step'>{it.step_rad:.4g}</span> rad, "
            f"λ <span id='replay-lambda'>{it.lam:.4g}</span>, σ_min {it.sigma_min:.4g}</div>")

    def _compare(self, arm: Arm, st: Settings, q_prev: np.ndarray) -> None:
        target = (st.target_m, st.reset, st.lesson_seq)  # a reset or lesson sets it anew
        if target != self._cmp_target or self._cmp_from is None:
            self._cmp_from, self._cmp_target = q_prev.copy(), target
        show = st.compare and arm.task != "pose"
        self.pinv_ghost.set_visible(show)
        self.dls_ghost.set_visible(show)
        if not show:
            sc.put(self.compare_md, "content", "")
            self._cmp_key = None
            return
        lam = st.lam if st.lam > 0 else 0.01
        key = (self._cmp_from.tobytes(), lam)
        if key == self._cmp_key:  # shown already
            return
        self._cmp_key = key
        c = compare_step(arm, self._cmp_from, commanded_step(arm), lam)
        self.pinv_ghost.update(c.q_pinv)
        self.dls_ghost.update(c.q_dls)
        pose = ", ".join(f"{fmt(v, '.3f')}°" for v in np.degrees(c.q))
        self.compare_md.content = (
            '<div id="compare" style="font-size:0.85em">asking the hand for 1 mm in x at '
            f"<span id='cmp-from'>({pose})</span>, where the arm was when this target was "
            f"set, in one {CONTROL_RATE_HZ:g} Hz period:<br>"
            f"<span style='color:rgb{PINV_COLOR}'>pinv</span> "
            f"<span id='cmp-pinv'>{c.pinv_deg:.4f}° → {c.pinv_speed_deg_s:.1f} °/s, "
            f"moves {c.pinv_mm:.4f} mm</span><br>"
            f"<span style='color:rgb{DLS_COLOR}'>DLS λ={lam:g}</span> "
            f"<span id='cmp-dls'>{c.dls_deg:.4f}° → {c.dls_speed_deg_s:.1f} °/s, "
            f"moves {c.dls_mm:.4f} mm</span></div>")

    def _map(self, arm: Arm, st: Settings, result: IKResult) -> None:
        if st.map_metric == "off" or arm.task != "xy":
            if self.map_image is not None:
                sc.put(self.map_image, "visible", False)
            sc.put(self.map_md, "content", "" if arm.task == "xy" else "<i>planar arms only</i>")
            return
        branch = "down" if result.q[1] >= 0 else "up"
        key = (arm.name, st.map_metric, branch)
        if key == self._map_key:
            sc.put(self.map_image, "visible", True)
            return
        made = shared_map(arm, st.map_metric, branch, MAP_CELLS, self.s.redraw)
        if made is None or made.image is None:  # not ready yet (redrawn when it is), or failed
            if self.map_image is not None:
                sc.put(self.map_image, "visible", False)
            sc.put(self.map_md, "content", f"<i>{html.escape(made.error)}</i>" if made else
                   f"<i>computing the {MAP_LABELS[st.map_metric]} map…</i>")
            return
        if self.map_image is not None:
            self.map_image.remove()
        self.map_image = self.s.client.scene.add_image(
            "/workspace_map", made.image, render_width=made.size_m, render_height=made.size_m,
            format="png", position=(0.0, 0.0, -0.002), cast_shadow=False, receive_shadow=False)
        self._map_key = key
        radii = ", ".join(f"{r:.3f}" for r in made.radii_m)
        self.map_md.content = (legend_html(MAP_LABELS[st.map_metric], made.lo, made.hi) +
                               f"<div style='font-size:0.8em'>branch {branch}; det J = 0 on "
                               f"the circles r = {radii} m</div>")

    def _record(self, arm: Arm, st: Settings, result: IKResult, new_solve: bool) -> None:
        if st.recording and not self._recording_on:      # start: a fresh recording
            self.recording = Recording()
            self._rec_t0 = time.perf_counter()
            self._rec_note = ""
            self.rec_btn.label = "stop recording"
        elif not st.recording and self._recording_on:    # stop: keep it for saving
            self.rec_btn.label = "start recording"
        self._recording_on = st.recording
        if st.recording and new_solve:
            target = st.target_m[: arm.position_dim]
            try:
                self.recording.record_result(time.perf_counter() - self._rec_t0, arm, result,
                                             target_m=target)
            except PlaygroundError as exc:  # never worth breaking the solve's update for
                self._rec_note = f"a sample was not recorded: {exc}"
        if self.recording is not None:
            state = "recording" if st.recording else "stopped"
            note = f"<br><i id='rec-note'>{html.escape(self._rec_note)}</i>" \
                if self._rec_note else ""
            sc.put(self.rec_md, "content", f"<span id='rec-count'>{len(self.recording)}</span> "
                                   f"samples ({state}){note}")
