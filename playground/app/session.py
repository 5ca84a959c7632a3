"""One browser tab's playground: its arm, target, settings, scene and panels.

Threading: every callback only records the newest request in :attr:`Session.settings` and
asks the worker to look at this session. Recording never waits, so the callbacks are coroutines
on viser's event loop, in the order the browser sent its messages (viser would run plain
``def`` callbacks on a thread pool, possibly out of order). The worker
(:class:`~playground.app.server.Worker`) calls :meth:`Session.process`, which solves the
newest settings and pushes the whole update inside ``client.atomic()``. Settings that arrive
while a solve runs replace each other; only the newest is ever solved, so nothing queues up.
Values the worker writes into GUI handles fire their callbacks with ``client_id`` None; those
are ignored.
"""

from __future__ import annotations

import functools
import itertools
import math
import operator
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, fields, replace

import numpy as np
import viser

from ..kinematics.arm import PRESETS, Arm, get_arm
from ..kinematics.errors import PlaygroundError
from ..kinematics.fk import fk_pose
from ..kinematics.kernel import kernel_for
from ..kinematics.metrics import metrics
from ..kinematics.numeric import (
    MAX_TOL_M,
    IKResult,
    NullSpaceObjective,
    SolverOptions,
    Status,
    self_motion,
)
from ..kinematics.redundancy import objective_climb
from ..kinematics.rotations import matrix_to_wxyz, wxyz_to_matrix
from ..kinematics.solve import ANALYTIC_ARMS, solve
from ..lessons import TEXTBOOK_MAX_ITER, TEXTBOOK_TOL_M, textbook_options
from . import scene as sc
from .extras import Extras
from .readouts import Readout, readout_html

SOLVER_LABELS = {"adaptive": "adaptive DLS", "dls": "DLS (fixed λ)", "pinv": "pseudoinverse",
                 "analytic": "analytic"}
OBJECTIVES = ("none", "limits", "manipulability", "obstacle")
PLOT_SECONDS = 10.0
PLOT_PERIOD_S = 0.1
ELLIPSE_SCALE_M = 0.25      # a 1 m/rad semi-axis of the velocity ellipse is drawn 0.25 m long
SELF_MOTION_MAX_RAD = 1.5   # the self-motion slider's range
OBJECTIVE_STEPS_PER_TICK = 8   # null-space objective steps per 40 ms frame while it climbs
DISPLAY_LIMIT_M = 100.0     # targets farther than this are drawn at this distance (same ray)
DEFAULT_MAX_ITER = 100      # the max-iterations slider's default
MAX_ITER_LIMIT = 1000       # the most iterations a (websocket) client may ask for
RESTARTS = 2                # seed poses a failed solve retries from, at the default cap and up


@dataclass(frozen=True)
class Settings:
    """The newest request of one session: what the user has asked for, nothing computed."""

    arm: str
    target_m: tuple[float, float, float]
    target_wxyz: tuple[float, float, float, float]
    solver: str = "adaptive"
    lam: float = 0.04
    max_iter: int = DEFAULT_MAX_ITER
    tol_m: float = 1e-6
    branch: str = "nearest"
    textbook: bool = False      # no step cap, no restarts: the article's (and lessons') iteration
    objective: str = "none"
    gain: float = 0.5
    obstacle_m: tuple[float, float, float] = (0.12, 0.12, 0.0)
    self_motion_rad: float = 0.0
    show_ghosts: bool = True
    show_ellipse: bool = True
    reset: int = 0
    rejected: str = ""          # why the last gizmo update was ignored, if it was
    tick: int = 0               # bumped to keep a null-space objective flowing
    lesson: str = ""            # "lang/slug" of the lesson to open
    lesson_seq: int = 0         # bumped by "open lesson"
    replay: bool = False        # show the replay ghost of the last numeric solve
    replay_k: int = 0           # which iterate it shows
    compare: bool = False       # pinv vs DLS ghosts
    map_metric: str = "off"     # workspace heat map
    recording: bool = False
    mirror_tick: int = 0        # bumped by the mirror monitor: redraw the hardware panel

    def but(self, **changes) -> Settings:
        """A copy with some fields changed: ``dataclasses.replace`` without re-running
        ``__init__`` (this runs for every gizmo event of every tab)."""
        if not _SETTINGS_FIELDS.issuperset(changes):
            unknown = changes.keys() - _SETTINGS_FIELDS
            raise TypeError(f"Settings has no field(s) {', '.join(sorted(unknown))}")
        new = object.__new__(Settings)
        new.__dict__.update(self.__dict__)
        new.__dict__.update(changes)
        return new


_ORDERED_FIELDS = tuple(f.name for f in fields(Settings))
_SETTINGS_FIELDS = frozenset(_ORDERED_FIELDS)
# Settings that only change what is drawn: changing them never re-solves.
VIEW_ONLY = dict(self_motion_rad=0.0, show_ghosts=True, show_ellipse=True, rejected="", tick=0,
                 lesson="", lesson_seq=0, replay=False, replay_k=0, compare=False,
                 map_metric="off", recording=False, mirror_tick=0)
solve_key = operator.attrgetter(*(f for f in _ORDERED_FIELDS if f not in VIEW_ONLY))
"""The settings a solve depends on, as a tuple (cheap to compare on every update)."""
_all_but_mirror = operator.attrgetter(*(f for f in _ORDERED_FIELDS if f != "mirror_tick"))


def home_settings(arm: Arm, **changes) -> Settings:
    """Settings with the target at the arm's home tool pose."""
    T = fk_pose(arm, arm.home)
    solver = "analytic" if arm.name in ("planar2",) else "adaptive"
    base = Settings(arm=arm.name, target_m=tuple(float(v) for v in T[:3, 3]),
                    target_wxyz=tuple(float(v) for v in matrix_to_wxyz(T[:3, :3])),
                    solver=solver)
    return replace(base, **changes)


class Session:
    """The state and the views of one connected browser tab."""

    def __init__(self, client: viser.ClientHandle, arm_name: str,
                 notify: Callable[[Session], None], urdf_paths: dict | None = None,
                 mirror_hub=None):
        self.client = client
        self.closed = False  # set by the server when the tab disconnects
        self.mirror_hub = mirror_hub
        self.mirror_panel = None
        self.urdf_paths = dict(urdf_paths or {})
        self.urdf_view = None
        self._notify = notify
        self._lock = threading.Lock()
        arm = get_arm(arm_name)
        self.settings = home_settings(arm)
        self.version = 1
        self.solved_version = 0
        self.arm: Arm | None = None
        self.q = arm.home.copy()
        self.last_result: IKResult | None = None
        self.last_readout: Readout | None = None
        self._reset_seen = 0
        self._lesson_seen = 0
        self._last_settings: Settings | None = None
        self._noted: dict = {}
        self._sent: dict = {}   # last values of rarely-changing scene properties
        self._base: IKResult | None = None   # the last solve, before any self-motion swing
        self._last_key: tuple | None = None   # solve_key() of the last solve
        self._last_target: tuple | None = None
        self._t0 = time.perf_counter()
        self._hist: deque = deque(maxlen=400)
        self._plot_sent = -1.0
        self._build_gui()
        self.extras = Extras(self, self.tabs)
        if mirror_hub is not None:
            from .mirror_panel import MirrorPanel

            self.mirror_panel = MirrorPanel(self, mirror_hub, self.tabs)
        self._build_scene(arm)

    # --- requests (called from viser's callback threads) ----------------------------------

    def request(self, **changes) -> None:
        """Record a change of settings and wake the worker; never solves here."""
        if self.closed:  # a late timer or monitor tick after the tab went away
            return
        with self._lock:
            self.settings = self.settings.but(**changes)
            self.version += 1
        self._notify(self)

    def note(self, **changes) -> None:
        """Worker side: record a value the worker itself put into a control (e.g. the replay
        scrubber jumping to the newest iterate), without asking for another update. Keeps
        the settings equal to what the controls show, so the user's next move registers."""
        with self._lock:
            self.settings = self.settings.but(**changes)
        self._noted.update(changes)

    def snapshot(self) -> tuple[Settings, int]:
        with self._lock:
            return self.settings, self.version

    # --- GUI -------------------------------------------------------------------------------

    def _build_gui(self) -> None:
        gui = self.client.gui
        s = self.settings
        # Docked, the panel takes its width from the 3D view instead of floating over it, so
        # the camera's view (centred on the workspace) is not hidden behind it: floating, the
        # panel covered the hand of the arm in a 1024 px wide window.
        gui.main_panel.dock_right()
        with gui.add_folder("Arm"):
            self.arm_dd = gui.add_dropdown("arm", tuple(PRESETS), initial_value=s.arm)
            self.reset_btn = gui.add_button("reset")
        with gui.add_folder("Readouts"):
            self.readout = gui.add_html("<div id='readouts'>solving…</div>")
        self.tabs = gui.add_tab_group()
        with self.tabs.add_tab("Solve"):
            with gui.add_folder("Solver"):
                self.solver_dd = gui.add_dropdown("solver", tuple(SOLVER_LABELS.values()),
                                                  initial_value=SOLVER_LABELS[s.solver])
                self.lam_sl = gui.add_slider("λ", min=0.0, max=0.1, step=0.001,
                                             initial_value=s.lam,
                                             hint="damping: DLS uses it as λ, adaptive as λ_max; "
                                                  "0 makes DLS the pseudoinverse")
                self.iter_sl = gui.add_slider("max iterations", min=1, max=200, step=1,
                                              initial_value=s.max_iter,
                                              hint="1 = one Newton step per frame from the "
                                                   "pose shown: watch it fight. Below 100 a "
                                                   "failed solve is not retried from other "
                                                   "poses")
                self.tol_dd = gui.add_dropdown("tolerance", ("1e-3 m", "1e-4 m", "1e-5 m", "1e-6 m",
                                                             "1e-8 m"), initial_value="1e-6 m")
                self.textbook_cb = gui.add_checkbox(
                    "textbook iteration", s.textbook,
                    hint="no 0.5 rad cap on each joint's step and no restarts from seed poses: "
                         "the plain iteration of the article, which the lessons' figures use")
                self.branch_dd = gui.add_dropdown("branch", ("nearest", "up", "down"),
                                                  initial_value=s.branch,
                                                  hint="analytic solves: which elbow; nearest "
                                                       "keeps the current one")
            self.redundancy_folder = gui.add_folder("Redundancy")
            with self.redundancy_folder:
                self.obj_dd = gui.add_dropdown("null-space objective", OBJECTIVES,
                                               initial_value="none")
                self.gain_sl = gui.add_slider("gain", min=0.0, max=2.0, step=0.05,
                                              initial_value=self.settings.gain)
                self.self_sl = gui.add_slider("self-motion [rad]", min=-1.5, max=1.5, step=0.01,
                                              initial_value=0.0,
                                              hint="swing the joints along the null space; the "
                                                   "tip stays put")
            with gui.add_folder("View"):
                self.ghost_cb = gui.add_checkbox("other solutions (ghosts)", True)
                self.ellipse_cb = gui.add_checkbox("manipulability ellipse", True)
        with self.tabs.add_tab("Plots"):
            self.sigma_plot = gui.add_uplot(
                data=(np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2)),
                series=({"label": "t [s]"}, {"label": "σ1", "stroke": "#2563eb", "width": 1.5},
                        {"label": "σ2", "stroke": "#dc2626", "width": 1.5},
                        {"label": "w", "stroke": "#16a34a", "width": 1.5}),
                scales={"x": {"time": False}}, title="σ1, σ2, w while dragging", aspect=1.6)
            self.err_plot = gui.add_uplot(
                data=(np.arange(2.0), np.ones(2)),
                series=({"label": "iteration"}, {"label": "error [mm]", "stroke": "#9333ea",
                                                  "width": 1.5}),
                scales={"x": {"time": False}, "y": {"distr": 3}},
                title="error per iteration (last numeric solve)", aspect=1.6)
        self._wire_gui()

    def _wire_gui(self) -> None:
        labels_to_solver = {v: k for k, v in SOLVER_LABELS.items()}
        on = self.control
        on(self.arm_dd, "arm", _one_of(tuple(PRESETS)), lambda v: {"arm": v})
        on(self.solver_dd, "solver", _one_of(tuple(labels_to_solver)),
           lambda v: {"solver": labels_to_solver[v]})
        on(self.lam_sl, "λ", _number(0.0, 1.0), lambda v: {"lam": v})
        on(self.iter_sl, "max iterations", _whole(1, MAX_ITER_LIMIT), lambda v: {"max_iter": v})
        on(self.tol_dd, "tolerance", _tolerance, lambda v: {"tol_m": v})
        on(self.textbook_cb, "textbook iteration", _boolean, lambda v: {"textbook": v})
        on(self.branch_dd, "branch", _one_of(("nearest", "up", "down")),
           lambda v: {"branch": v})
        # An objective climbs from the pose it is switched on at: the slider's swing goes.
        on(self.obj_dd, "null-space objective", _one_of(OBJECTIVES),
           lambda v: {"objective": v} if v == "none" else {"objective": v, "self_motion_rad": 0.0})
        on(self.gain_sl, "gain", _number(0.0, 10.0), lambda v: {"gain": v})
        on(self.self_sl, "self-motion", _number(-SELF_MOTION_MAX_RAD, SELF_MOTION_MAX_RAD),
           lambda v: {"self_motion_rad": v})
        on(self.ghost_cb, "ghosts", _boolean, lambda v: {"show_ghosts": v})
        on(self.ellipse_cb, "ellipse", _boolean, lambda v: {"show_ellipse": v})

        @self.reset_btn.on_click
        async def _(event: viser.GuiEvent) -> None:
            with self._lock:
                count = self.settings.reset + 1
            self.request(reset=count, rejected="")

    def control(self, handle, label: str, check, apply) -> None:
        """Wire a control: validate what the browser sent (a websocket peer can send anything),
        then record ``apply(value)``; a value that fails ``check`` is reported, not recorded.

        Like the gizmo's, these callbacks only record, so they run on viser's event loop: a
        value changed before a drag is then recorded before that drag. (A value of the wrong
        type for a slider, such as "abc", is dropped by viser itself before this sees it.)"""
        @handle.on_update
        async def _(event: viser.GuiEvent) -> None:
            if event.client_id is None:  # written by the worker, not the user
                return
            value = event.target.value
            try:
                clean = check(value)
            except (TypeError, ValueError, KeyError):
                self.request(rejected=f"ignored {label} = {_value_text(value)}: expected "
                                      f"{check.__doc__}")
                return
            self.request(rejected="", **apply(clean))

    # --- scene -----------------------------------------------------------------------------

    def _build_scene(self, arm: Arm) -> None:
        """(Re)create every scene node for ``arm``; the gizmo's axes depend on the arm."""
        scene = self.client.scene
        if self.arm is not None:
            for h in self._scene_nodes:
                h.remove()
            self.visual.remove()
            for g in self.ghosts:
                g.remove()
            self.extras.remove_nodes()
        self.arm = arm
        self._sent = {}
        planar = arm.task == "xy"
        self.redundancy_folder.visible = _has_null_space(arm)
        r = arm.reach.outer_m
        nodes = []
        nodes.append(scene.add_grid("/ground", width=3 * r, height=3 * r, cell_size=r / 10,
                                    section_size=r / 2, position=(0.0, 0.0, -0.001)))
        nodes.append(scene.add_box("/base", color=(71, 85, 105),
                                   dimensions=(0.12 * r, 0.12 * r, 0.04 * r),
                                   position=(0.0, 0.0, -0.035 * r)))
        self.visual = sc.ArmVisual(scene, arm, "/arm", opacity=None, show_frame=True)
        if self.urdf_view is not None:
            self.urdf_view.remove()
            self.urdf_view = None
        if arm.name in self.urdf_paths:
            self.urdf_view = sc.UrdfView(self.client, arm, self.urdf_paths[arm.name])
        n_ghosts = {"planar2": 1, "desk3": 3, "arm6": 7}.get(arm.name, 0)
        self.ghosts = [sc.ArmVisual(scene, arm, f"/ghost{i}", opacity=0.25, color=sc.GHOST_COLOR)
                       for i in range(n_ghosts)]
        if planar:
            for name, radius in (("outer", arm.reach.outer_m), ("inner", arm.reach.inner_m)):
                if radius > 0:
                    seg = sc.circle_segments(arm.reach.center_m, radius)
                    nodes.append(scene.add_line_segments(f"/reach/{name}", seg,
                                                         sc.colors_for(seg, sc.REACH_COLOR),
                                                         thickness=2.0,
                                                         thickness_units="screen"))
        seg = sc.circle_segments((0, 0, 0), 0.01)
        self.ellipse = scene.add_line_segments("/ellipse", seg, sc.colors_for(seg,
                                               sc.ELLIPSE_COLOR), thickness=2.5,
                                               thickness_units="screen")
        self.miss_line = scene.add_line_segments("/miss", np.zeros((1, 2, 3), np.float32),
                                                 sc.colors_for(np.zeros((1, 2, 3)),
                                                               sc.TARGET_BAD),
                                                 thickness=2.0, thickness_units="screen",
                                                 visible=False)
        nodes += [self.ellipse, self.miss_line]
        s = self.settings
        self.target_mark = scene.add_icosphere("/target_mark", radius=0.02 * r / 0.35,
                                               color=sc.TARGET_OK, subdivisions=2)
        self.gizmo = scene.add_transform_controls(
            "/target", scale=0.35 * r, position=s.target_m, wxyz=s.target_wxyz,
            active_axes=(True, True, not planar), disable_rotations=arm.task != "pose",
            disable_sliders=False, depth_test=False)
        self.obstacle = scene.add_icosphere("/obstacle", radius=0.02, color=(239, 68, 68),
                                            position=s.obstacle_m, visible=False)
        self.obstacle_gizmo = scene.add_transform_controls(
            "/obstacle_ctl", scale=0.1, position=s.obstacle_m, active_axes=(True, True, False),
            disable_rotations=True, visible=False)
        nodes += [self.target_mark, self.gizmo, self.obstacle, self.obstacle_gizmo]
        self._scene_nodes = nodes

        # Like the GUI callbacks, the gizmo's only record, so they run on viser's event loop
        # (no thread-pool hop for each of the 20 updates a second of every dragging tab).
        def on_pose(handle, what: str, record) -> None:
            # viser echoes a dragged gizmo's pose to the *other* viewers of its scene. This
            # scene has one viewer, this tab, so the echo would be two messages per drag event
            # for nobody (and could coalesce away the restore of a rejected pose).
            handle._impl_aux.sync_cb = None

            @handle.on_update
            async def _(event: viser.TransformControlsEvent) -> None:
                t = event.target
                if not _finite_pose(t.position, t.wxyz):
                    self.request(rejected=_rejected_text(what, t.position, t.wxyz))
                    return
                self.request(rejected="", **record(t))

        on_pose(self.gizmo, "target", lambda t: dict(
            target_m=tuple(float(v) for v in t.position),
            target_wxyz=tuple(float(v) for v in t.wxyz), self_motion_rad=0.0))
        on_pose(self.obstacle_gizmo, "obstacle", lambda t: dict(
            obstacle_m=tuple(float(v) for v in t.position)))

        self.extras.on_arm(arm)
        if self.mirror_panel is not None:
            self.mirror_panel.on_arm(arm)
        self.client.camera.position = (0.15 * r, -1.15 * r, 1.25 * r) if planar \
            else (1.8 * r, -1.8 * r, 1.4 * r)
        self.client.camera.look_at = (0.0, 0.0, 0.0) if planar else (0.0, 0.0, 0.3 * r)
        self.client.camera.up_direction = (0.0, 0.0, 1.0)

    # --- the worker's side -------------------------------------------------------------------

    def process(self) -> None:
        """Solve the newest settings and push scene + readouts (worker thread only)."""
        s, version = self.snapshot()
        if version == self.solved_version:
            return
        if self._last_settings is not None and \
                _all_but_mirror(s) == _all_but_mirror(self._last_settings):
            # Only the mirror's state moved on: redraw its panel, nothing else.
            if self.mirror_panel is not None:
                with self.client.atomic():
                    self.mirror_panel.push()
                self.client.flush()
            self.solved_version = version
            return
        arm_changed = self.arm is None or s.arm != self.arm.name
        if s.lesson_seq != self._lesson_seen:
            self._lesson_seen = s.lesson_seq
            s = self._open_lesson(s)
        elif arm_changed or s.reset != self._reset_seen:
            self._reset_seen = s.reset
            s = self._apply_reset(get_arm(s.arm), rebuild=arm_changed)
        arm = self.arm
        if s.solver == "analytic" and arm.name not in ANALYTIC_ARMS:
            s = self._no_closed_form(arm, s)
        q_prev = self.q.copy()
        t0 = time.perf_counter()
        key = solve_key(s)  # what needs a new solve
        target_moved = self._last_key is None or s.target_m != self._last_target
        if key == self._last_key and self._base is not None:
            result = self._base  # only the view or the self-motion changed: no new solve
        else:
            # A new target starts from the pose on screen (swing included) and zeroes the
            # swing; any other change re-solves from the unswung pose, so swings don't add up.
            start = self.q if target_moved or self._base is None else self._base.q
            result = self._solve(arm, s, start)
            objective_on = s.objective != "none" and (
                self._last_settings is None or s.objective != self._last_settings.objective)
            if target_moved or objective_on:
                self._zero_self_motion()
        new_solve = result is not self._base
        self._base, self._last_key, self._last_target = result, key, s.target_m
        result, drift_mm = self._swing(arm, s, result)
        solve_ms = (time.perf_counter() - t0) * 1000
        if s.rejected:
            result = replace(result, message=f"{s.rejected}. {result.message}")
            self._restore_gizmos(s)
        m = metrics(arm, result.q)
        readout = Readout(arm.name, arm.joint_names, s.target_m[: arm.position_dim], result, m,
                          solve_ms, _last_lambda(result), drift_mm)
        # The session's state first, then what the browser sees: whoever reads the session
        # after a readout arrived finds the pose that readout shows.
        self.q = result.q.copy()
        self.last_result, self.last_readout = result, readout
        with self.client.atomic():
            self._push(arm, s, result, m, readout)
            self.extras.after_solve(arm, s, result, q_prev, new_solve)
            if self.mirror_panel is not None:
                self.mirror_hub.submit(self, result)
                self.mirror_panel.push()
        # Send now: viser otherwise holds a window's messages for up to 1/60 s.
        self.client.flush()
        self._last_settings = s.but(**self._noted)
        self._noted = {}
        self.solved_version = version
        self._keep_objective_flowing(arm, s, result)

    def _apply_reset(self, arm: Arm, rebuild: bool) -> Settings:
        """Back to the home pose (and, on an arm change, a fresh scene for the new arm)."""
        if rebuild:
            self._build_scene(arm)
        self.q = arm.home.copy()
        self._base, self._last_key = None, None
        with self._lock:
            keep = {k: getattr(self.settings, k) for k in (
                "show_ghosts", "show_ellipse", "reset", "lam", "max_iter", "tol_m", "textbook",
                "lesson", "lesson_seq", "replay", "compare", "map_metric", "recording")}
            if rebuild:  # a recording holds one arm's samples: a new arm stops it
                keep["recording"] = False
            solver = self.settings.solver
            if solver == "analytic" and arm.name not in ANALYTIC_ARMS:
                solver = "adaptive"
            self.settings = home_settings(arm, solver=solver, **keep)
            s = self.settings
        # Every control whose setting went back to its default shows that default again (and
        # the arm: a lesson may have changed it).
        self.arm_dd.value = s.arm
        self.gizmo.position = s.target_m
        self.gizmo.wxyz = s.target_wxyz
        self.obstacle_gizmo.position = s.obstacle_m
        self.solver_dd.value = SOLVER_LABELS[s.solver]
        self.branch_dd.value = s.branch
        self.obj_dd.value = s.objective
        self.gain_sl.value = s.gain
        self.self_sl.value = s.self_motion_rad
        self._hist.clear()
        return s

    def _no_closed_form(self, arm: Arm, s: Settings) -> Settings:
        """"analytic" was picked for an arm without a closed form: keep the solver it had (the
        dropdown goes back to it) and say so."""
        last = self._last_settings.solver if self._last_settings is not None else "adaptive"
        keep = last if last != "analytic" else "adaptive"
        why = (f"ignored solver = 'analytic': {arm.name} has no closed-form solution, so it "
               f"stays {SOLVER_LABELS[keep]}")
        self.note(solver=keep, rejected=why)
        self.solver_dd.value = SOLVER_LABELS[keep]
        return s.but(solver=keep, rejected=why)

    def _solve(self, arm: Arm, s: Settings, start: np.ndarray) -> IKResult:
        position = np.array(s.target_m[: arm.position_dim])
        rotation = wxyz_to_matrix(s.target_wxyz) if arm.task == "pose" else None
        solver = s.solver
        objective = None
        if s.objective != "none" and _has_null_space(arm):
            objective = NullSpaceObjective(s.objective, gain=s.gain,
                                           obstacle_m=s.obstacle_m[: arm.position_dim])
        opts = _options(solver, s.lam, s.tol_m, s.max_iter, s.textbook)
        try:
            # The branch control stays set across solvers; only the closed form takes it.
            branch = s.branch if solver == "analytic" else "nearest"
            result = solve(arm, position, rotation, solver=solver, q0=start, branch=branch,
                           options=opts, objective=objective, history=solver != "analytic")
        except PlaygroundError as exc:  # e.g. a branch this arm doesn't have: say so, hold
            result = IKResult(status=Status.NOT_CONVERGED, q=start.copy(), iterations=0,
                              error_m=0.0, message=str(exc), solver=solver)
        if not np.all(np.isfinite(result.q)):  # the core never does this; never show it
            result = replace(result, q=start.copy())
        return result

    def _swing(self, arm: Arm, s: Settings, result: IKResult) -> tuple[IKResult, float | None]:
        """Apply the self-motion slider: swing along the null space, tool held still."""
        if not (s.self_motion_rad and _has_null_space(arm)):
            return result, None
        q = result.q
        tip0 = fk_pose(arm, q)[: arm.position_dim, 3]
        steps = max(1, math.ceil(abs(s.self_motion_rad) / 0.05))
        for _ in range(steps):
            q, _ = self_motion(arm, q, s.self_motion_rad / steps)
        drift_m = float(np.linalg.norm(fk_pose(arm, q)[: arm.position_dim, 3] - tip0))
        return replace(result, q=q), drift_m * 1000

    def _open_lesson(self, s: Settings) -> Settings:
        """Set the playground up as the lesson says and show its text, figures filled in."""
        try:
            lesson, markdown = self.extras.open_lesson(s.lesson)
        except (PlaygroundError, StopIteration, ValueError, KeyError) as exc:
            self.request(rejected=f"could not open lesson {s.lesson!r}: {exc}")
            return s
        setup = lesson.setup
        arm = get_arm(setup.arm)
        self._apply_reset(arm, rebuild=self.arm is None or arm.name != self.arm.name)
        target = tuple(float(v) for v in setup.target_m) + (0.0,) * (3 - len(setup.target_m))
        # The lesson's figures come from the textbook iteration: solve the same way, so the
        # readouts show the numbers the text quotes.
        with self._lock:
            self.settings = self.settings.but(target_m=target, solver=setup.solver,
                                    lam=float(setup.lam) if setup.solver in ("dls", "adaptive")
                                    else self.settings.lam,
                                    branch=setup.branch if setup.branch in
                                    ("nearest", "up", "down") else "nearest",
                                    tol_m=TEXTBOOK_TOL_M, max_iter=TEXTBOOK_MAX_ITER,
                                    textbook=True)
            s = self.settings
        if setup.start_rad is not None:
            self.q = np.array(setup.start_rad, dtype=float)
        self.gizmo.position = target
        self.solver_dd.value = SOLVER_LABELS[s.solver]
        self.lam_sl.value = s.lam
        self.branch_dd.value = s.branch
        self.tol_dd.value = next(o for o in self.tol_dd.options if _tolerance(o) == s.tol_m)
        self.iter_sl.value = s.max_iter
        self.textbook_cb.value = True
        self.extras.show_lesson(markdown)
        return s

    def _restore_gizmos(self, s: Settings) -> None:
        """Put a gizmo that was sent a rejected pose back on the last good one."""
        for handle, position, wxyz in ((self.gizmo, s.target_m, s.target_wxyz),
                                       (self.obstacle_gizmo, s.obstacle_m, None)):
            if not _finite_pose(handle.position, handle.wxyz):
                # viser stores whatever arrays the browser sent; a pose of the wrong length
                # cannot be assigned into, so give the handle fresh ones first (viser 1.1).
                handle._impl.position = np.zeros(3)
                handle._impl.wxyz = np.array([1.0, 0.0, 0.0, 0.0])
                handle.position = position
                handle.wxyz = wxyz or (1.0, 0.0, 0.0, 0.0)

    def request_mirror_refresh(self) -> None:
        """Called by the mirror monitor: redraw the hardware panel (via the worker)."""
        with self._lock:
            tick = self.settings.mirror_tick + 1
        self.request(mirror_tick=tick)

    def redraw(self) -> None:
        """Ask the worker for a fresh update of this tab without a new solve (any thread)."""
        with self._lock:
            tick = self.settings.tick + 1
        self.request(tick=tick)

    def _zero_self_motion(self) -> None:
        """A new target starts from the swung pose; the slider goes back to 0."""
        if self.self_sl.value != 0.0:
            self.self_sl.value = 0.0

    def _keep_objective_flowing(self, arm: Arm, s: Settings, result: IKResult) -> None:
        """While a null-space objective still improves, step it again in 40 ms."""
        if s.objective == "none" or not _has_null_space(arm) or not result.converged:
            return
        objective = NullSpaceObjective(s.objective, gain=s.gain,
                                       obstacle_m=s.obstacle_m[: arm.position_dim])
        # A few steps per frame: near the top each step is small (z = gain · ∇h shrinks with
        # the gradient), and one per frame took up to 40 s to settle at the default gain.
        q_next, _ = objective_climb(arm, self._base.q, objective, OBJECTIVE_STEPS_PER_TICK)
        if np.array_equal(q_next, self._base.q):
            return   # settled where it is; a climb that settled after moving shows that first
        self._base = replace(self._base, q=q_next)
        timer = threading.Timer(0.04, self.redraw)
        timer.daemon = True
        timer.start()

    def _push(self, arm: Arm, s: Settings, result: IKResult, m, readout: Readout) -> None:
        self.visual.update(result.q)
        if self.urdf_view is not None:
            self.urdf_view.update(result.q)
        tip = np.array(kernel_for(arm)(result.q.tolist())[2])
        target = np.array(s.target_m)
        if arm.task == "xy":
            target[2] = 0.0
        far = float(np.max(np.abs(target)))
        if far > DISPLAY_LIMIT_M:  # float32 on the wire: keep absurd targets drawable
            target = target / far * DISPLAY_LIMIT_M
        ok = result.converged
        mark = tuple(target.tolist())
        if mark != self._sent.get("mark"):
            self._sent["mark"] = mark
            sc.send_pose(self.target_mark, position=mark)
        # Only what changed goes out: every property set costs a message or a comparison.
        self._set_once("mark_ok", ok, lambda: setattr(
            self.target_mark, "color", sc.TARGET_OK if ok else sc.TARGET_BAD))
        if not ok:
            self.miss_line.points = np.array([[tip, target]], dtype=np.float32)
        sc.put(self.miss_line, "visible", not ok)
        self._push_ghosts(arm, s, result)
        if s.show_ellipse:
            seg = sc.manipulability_segments(tip[: arm.position_dim], m.ellipsoid_axes,
                                             m.position_sigma, ELLIPSE_SCALE_M)
            self.ellipse.points = seg
            self._set_once("ellipse_n", seg.shape, lambda: setattr(
                self.ellipse, "colors", sc.colors_for(seg, sc.ELLIPSE_COLOR)))
        sc.put(self.ellipse, "visible", s.show_ellipse)
        show_obstacle = s.objective == "obstacle" and arm.name == "planar3"
        sc.put(self.obstacle, "visible", show_obstacle)
        sc.put(self.obstacle_gizmo, "visible", show_obstacle)
        if show_obstacle:
            self.obstacle.position = s.obstacle_m
        sc.put(self.readout, "content", readout_html(readout))
        self._push_plots(m, result)

    def _set_once(self, key: str, value, apply) -> None:
        """Run ``apply`` only when ``value`` differs from the last one seen under ``key``."""
        if self._sent.get(key, _UNSET) != value:
            self._sent[key] = value
            apply()

    def _push_ghosts(self, arm: Arm, s: Settings, result: IKResult) -> None:
        others = []
        if s.show_ghosts and self.ghosts:
            sols = result.solutions or _analytic_for_display(arm, s)
            q = result.q.tolist()
            for sol in sols:  # the solutions other than the one shown (angles mod 2π)
                if len(others) < len(self.ghosts) and max(
                        abs(_wrap_one(a - b)) for a, b in zip(sol.q.tolist(), q)) > 1e-6:
                    others.append(sol.q)
        for ghost, q in zip(self.ghosts, others):
            ghost.update(q)
        for i, ghost in enumerate(self.ghosts):
            ghost.set_visible(i < len(others))

    @property
    def plot_history(self) -> list:
        """(t [s], σ1, σ2, w) of the last seconds, for the plot and its PNG export."""
        return list(self._hist)

    def _push_plots(self, m, result: IKResult) -> None:
        t = time.perf_counter() - self._t0
        sigma = m.sigma.tolist()
        self._hist.append((t, sigma[0], sigma[1] if len(sigma) > 1 else 0.0,
                           float(m.manipulability)))
        while self._hist and self._hist[0][0] < t - PLOT_SECONDS:
            self._hist.popleft()
        # The plot re-sends its whole window each time: 10 Hz is smooth enough to watch.
        if len(self._hist) >= 2 and t - self._plot_sent >= PLOT_PERIOD_S:
            self._plot_sent = t
            flat = np.fromiter(itertools.chain.from_iterable(self._hist), float,
                               4 * len(self._hist))
            self.sigma_plot.data = tuple(np.ascontiguousarray(flat[k::4]) for k in range(4))
        if result.history:
            err = np.maximum([h.error_m * 1000 for h in result.history], 1e-9)
            k = np.arange(len(err), dtype=float)
            if len(err) == 1:
                k, err = np.array([0.0, 1.0]), np.array([err[0], err[0]])
            self.err_plot.data = (k, np.asarray(err, dtype=float))


_UNSET = object()


def _has_null_space(arm: Arm) -> bool:
    """Spare joints for a null-space objective. A pose task has none here: the objectives
    climb in the position null space, which would turn the tool off its target orientation."""
    return arm.dof > arm.position_dim and arm.task != "pose"


def _finite_pose(position, wxyz) -> bool:
    """A gizmo pose is usable: 3 finite coordinates and a finite, nonzero quaternion."""
    try:
        p = np.asarray(position, dtype=float)
        w = np.asarray(wxyz, dtype=float)
    except (TypeError, ValueError):
        return False
    if p.shape != (3,) or w.shape != (4,):
        return False
    vals = p.tolist() + w.tolist()
    return all(math.isfinite(v) for v in vals) and sum(v * v for v in vals[3:]) > 1e-18


def _numbers_text(values) -> str:
    try:
        return "(" + ", ".join(f"{float(v):.4g}" for v in np.ravel(values)) + ")"
    except (TypeError, ValueError):
        return repr(values)


def _value_text(v) -> str:
    """A value a control received, readably (viser hands a slider's 1e308 over as an int)."""
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return format(v, ".6g")
    return repr(v)


def _rejected_text(what: str, position, wxyz) -> str:
    return (f"ignored a {what} pose that is not 3 finite coordinates and a finite quaternion "
            f"(got position {_numbers_text(position)}, orientation {_numbers_text(wxyz)}); "
            f"holding the last good one")


def _one_of(options: tuple[str, ...]):
    def check(v):
        if v not in options:
            raise ValueError(v)
        return v
    check.__doc__ = "one of " + ", ".join(options)
    return check


def _number(lo: float, hi: float):
    def check(v):
        if isinstance(v, bool):
            raise TypeError(v)
        x = float(v)
        if not (lo <= x <= hi):  # also False for NaN
            raise ValueError(v)
        return x
    check.__doc__ = f"a number from {lo:g} to {hi:g}"
    return check


def _whole(lo: int, hi: int):
    def check(v):
        x = float(v)
        if not (lo <= x <= hi) or x != int(x):
            raise ValueError(v)
        return int(x)
    check.__doc__ = f"a whole number from {lo} to {hi}"
    return check


def _tolerance(v):
    """a tolerance like '1e-6 m' between 1e-12 m and 0.01 m"""
    x = float(str(v).split()[0])
    if not (1e-12 <= x <= MAX_TOL_M):   # the loosest the solver accepts
        raise ValueError(v)
    return x


def _boolean(v):
    """true or false"""
    if not isinstance(v, bool):
        raise TypeError(v)
    return v


def _wrap_one(a: float) -> float:
    """An angle difference wrapped to [−π, π)."""
    return (a + math.pi) % (2 * math.pi) - math.pi


@functools.lru_cache(maxsize=64)
def _options(solver: str, lam: float, tol_m: float, max_iter: int,
             textbook: bool = False) -> SolverOptions:
    """The playground's solver options for these controls (built and checked once each).

    Below the default cap there are no restarts: a solve is then exactly ``max_iter`` steps
    from the pose on screen, so with 1 each frame shows one Newton step. The textbook
    iteration has neither the step cap nor restarts."""
    solver = solver if solver != "analytic" else "adaptive"
    if textbook:
        return textbook_options(solver, lam, tol_m, max_iter)
    restarts = RESTARTS if max_iter >= DEFAULT_MAX_ITER else 0
    return SolverOptions(solver=solver, lam=lam, lam_max=max(lam, 1e-6), tol_m=tol_m,
                         max_iter=max_iter, max_step_rad=0.5, restarts=restarts)


def _last_lambda(result: IKResult) -> float | None:
    if result.history and len(result.history) > 1:
        return result.history[-2].lam
    return None


def _analytic_for_display(arm: Arm, s: Settings) -> tuple:
    """The closed-form solutions of the (reachable stand-in) target, for the ghosts."""
    if arm.name not in ANALYTIC_ARMS:
        return ()
    position = np.array(s.target_m[: arm.position_dim])
    rotation = wxyz_to_matrix(s.target_wxyz) if arm.task == "pose" else None
    try:
        return solve(arm, position, rotation, solver="analytic").solutions
    except PlaygroundError:
        return ()
