"""Closed-form inverse kinematics: the planar 2R arm, the yaw + 2R desk arm, the 6R spherical wrist.

All three reduce to one planar two-link triangle. For links ``L1, L2`` and a target ``(X, Y)``
in the arm's plane, the law of cosines gives the elbow, and the shoulder is the direction to the
target minus the angle the triangle opens at the shoulder::

    D  = (X² + Y² − L1² − L2²) / (2·L1·L2)          (= cos θ2)
    θ2 = atan2(±√(1 − D²), D)                       (both signs: the two elbow branches)
    θ1 = atan2(Y, X) − atan2(L2·sin θ2, L1 + L2·cos θ2)

``D`` is clipped into [−1, 1] only for targets within ``REACH_TOL_M`` of the reach annulus.
Outside it the target is unreachable (the mask says so) and the angles returned are the closest
reachable pose: stretched toward the target, or folded toward it inside the hole. Nothing here
returns NaN for finite input. Angles come back wrapped to (−π, π]; :func:`shift_into_limits`
moves them by multiples of 2π into joint limits wider than ±π.

Branch names (the order the batched kernels use along their solution axis):

* ``planar2``: ``PLANAR2_BRANCHES = ('down', 'up')`` — ``down`` has θ2 ≥ 0, ``up`` θ2 ≤ 0.
* ``desk3``: ``DESK3_BRANCHES`` — ``front``/``back``: yaw faces the target, or faces away
  (yaw + π) and reaches over the top; ``up``/``down``: elbow angle ≤ 0 / ≥ 0 (at home the
  elbow is −90°, i.e. ``up``: for a front solution the elbow sits above the shoulder→target
  line; for a back solution the same bend looks mirrored in the world).
* ``arm6``: ``ARM6_BRANCHES`` — ``front``/``back`` as above (base yaw toward the wrist
  center or away from it), ``up``/``down`` the elbow bend of the home pose (q3 + γ ∈ [0, π],
  γ = atan2(d4, a3)) or its mirror, ``noflip``/``flip`` wrist pitch q5 ≥ 0 / q5 < 0.

>>> q_down, q_up, ok = planar2_ik(0.20, 0.15, 0.212028, 0.244889)
>>> np.round(np.degrees(q_down), 4), np.round(np.degrees(q_up), 4), bool(ok)
(array([30.0001, 44.9999]), array([ 68.2271, -44.9999]), True)
>>> from playground.kinematics.arm import get_arm
>>> [s.branch for s in analytic_solutions(get_arm("desk3"), [0.15, 0.05, 0.12])]
['front-up', 'front-down', 'back-up', 'back-down']
"""


from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# The closed forms live in one module per arm family; their public names (and the private ones
# the tests hold to the math) are re-exported here, where callers have always imported them.
from .analytic_desk import DESK3_BRANCHES as DESK3_BRANCHES
from .analytic_desk import desk3_ik as desk3_ik
from .analytic_planar import _CHUNK as _CHUNK
from .analytic_planar import PI as PI
from .analytic_planar import PLANAR2_BRANCHES as PLANAR2_BRANCHES
from .analytic_planar import TWO_PI as TWO_PI
from .analytic_planar import _fix_minus_pi as _fix_minus_pi
from .analytic_planar import _two_link as _two_link
from .analytic_planar import _two_link_one as _two_link_one
from .analytic_planar import _wrap as _wrap
from .analytic_planar import closest_reachable_planar2 as closest_reachable_planar2
from .analytic_planar import planar2_ik as planar2_ik
from .analytic_shape import _HUGE_M as _HUGE_M
from .analytic_shape import CLOSED_FORM_ARMS as CLOSED_FORM_ARMS
from .analytic_shape import SINGULAR_TOL as SINGULAR_TOL
from .analytic_shape import _flip_pi as _flip_pi
from .analytic_shape import _geometry as _geometry
from .analytic_shape import _tame as _tame
from .analytic_shape import _yaw as _yaw
from .analytic_wrist import _CHUNK_POSES as _CHUNK_POSES
from .analytic_wrist import ARM6_BRANCHES as ARM6_BRANCHES
from .analytic_wrist import _arm6_block as _arm6_block
from .analytic_wrist import arm6_ik as arm6_ik
from .arm import Arm
from .errors import InvalidInput, UnreachableTarget
from .fk import check_finite
from .kernel import arm_data, compiled
from .records import quick_init
from .workspace import (
    format_point,
    reach_of,
    unreachable_message,
    wrist_reach_of,
)

ORTHONORMAL_TOL = 1e-6
"""How far ``RᵀR`` may be from the identity for a rotation to be accepted by
:func:`analytic_solutions`."""


# ---------------------------------------------------------------------------------------------
# Joint limits, and the checked single-target entry point
# ---------------------------------------------------------------------------------------------

def shift_into_limits(arm: Arm, q, tol_rad: float = 1e-9):
    """Each angle moved by a multiple of 2π into its joint's limits, where one fits.

    An angle already inside its limits stays; otherwise it moves to the representative inside the
    limits nearest to it (for limits wider than ±π, e.g. a ±360° flange). Angles with no
    representative inside stay as they are.

    Returns:
        ``(q_shifted, within)``: same shape as ``q`` (``(..., n)``), and a bool ``(...)`` that is
        True where every joint is inside its limits (to ``tol_rad``).
    """
    q = np.asarray(q, dtype=float)
    if q.size <= _SMALL:
        return _shift_into_limits_small(arm, q, tol_rad)
    return _shift_into_limits_batched(arm, q, tol_rad)


def _shift_into_limits_batched(arm: Arm, q: np.ndarray, tol_rad: float):
    lo, hi = arm.lower_rad - tol_rad, arm.upper_rad + tol_rad
    up = q + TWO_PI * np.ceil((lo - q) / TWO_PI)        # lowest representative ≥ lo
    down = q + TWO_PI * np.floor((hi - q) / TWO_PI)     # highest representative ≤ hi
    cand = np.where(q < lo, up, np.where(q > hi, down, q))
    fits = (cand >= lo) & (cand <= hi)
    return np.where(fits, cand, q), np.all(fits, axis=-1)


_SMALL = 64  # up to this many angles (8 solutions of 6 joints), the compiled loop below


def _shift_into_limits_small(arm: Arm, q: np.ndarray, tol_rad: float):
    """:func:`shift_into_limits` for a few poses, compiled: the same steps, one angle at a
    time (numpy's per-call cost would dominate)."""
    a = arm_data(arm)
    qq = np.ascontiguousarray(q.reshape(-1, q.shape[-1]), dtype=float)
    out, within = np.empty(qq.shape), np.empty(qq.shape[0], dtype=bool)
    compiled().closed.shift_into_limits(qq, a.lo, a.hi, float(tol_rad), out, within)
    return out.reshape(q.shape), within.reshape(q.shape[:-1])[()]


@quick_init
@dataclass(frozen=True, eq=False)   # eq on arrays is ambiguous; compare .q explicitly
class Solution:
    """One closed-form solution.

    Attributes:
        branch: which branch (``'down'``, ``'front-up'``, ``'back-down-flip'`` …; see the module
            docstring).
        q: joint angles [rad], shape ``(n,)``, shifted into the joint limits where possible.
        within_limits: every joint is inside its limits.
    """

    branch: str
    q: np.ndarray
    within_limits: bool


def _check_rotation(rotation) -> np.ndarray:
    r = check_finite("rotation", rotation, "a 3x3 rotation matrix")
    if r.shape != (3, 3):
        raise InvalidInput(f"rotation must be a 3x3 matrix, got shape {r.shape}")
    err, det = compiled().chain.rotation_figures(np.ascontiguousarray(r.T))   # |RᵀR − I|
    if not (err <= ORTHONORMAL_TOL and det >= 0.0):
        raise InvalidInput(f"rotation must be orthonormal with det +1 (|RᵀR − I| ≤ "
                           f"{ORTHONORMAL_TOL:g}); got |RᵀR − I| = {err:.3g}, det = {det:.6g}: "
                           f"{np.array2string(r, precision=6)}")
    return r


def _reach(check_fn, arm: Arm, point):
    # workspace's norm overflows (to inf, with a warning) beyond ~1e154 m; the verdict stands.
    with np.errstate(over="ignore"):
        return check_fn(arm, point)


def _raise_unreachable(arm: Arm, point, check, what: str = "target", suffix: str = "") -> None:
    raise UnreachableTarget(unreachable_message(arm, point, check, what) + suffix,
                            miss_m=check.miss_m, reach_m=check.reach_m, side=check.side)


def analytic_solutions(arm: Arm, position, rotation=None, *, q_hint=None) -> list[Solution]:
    """Every closed-form solution for one target, checked.

    Args:
        arm: ``planar2``, ``desk3`` or ``arm6`` (other arms raise InvalidInput).
        position: tool position [m]: 2 coordinates for planar2, 3 otherwise.
        rotation: the tool's 3x3 world rotation, required for arm6 and refused otherwise.
        q_hint: the current configuration [rad], used only where a joint is undetermined
            (desk3 / arm6 yaw on the axis, arm6 wrist roll at a straight wrist).

    Returns:
        One :class:`Solution` per branch, in the order of ``PLANAR2_BRANCHES``,
        ``DESK3_BRANCHES`` or ``ARM6_BRANCHES``. At boundaries and singularities some coincide.

    Raises:
        InvalidInput: non-finite or wrongly shaped input, a non-orthonormal rotation, or an arm
            without a closed form.
        UnreachableTarget: the position (or, for arm6, the wrist center) is outside the shell.
    """
    if arm.name not in CLOSED_FORM_ARMS:
        raise InvalidInput(f"no closed-form solution for {arm.name!r}; closed forms exist for "
                           f"{', '.join(CLOSED_FORM_ARMS)} (use the numeric solver)")
    dim = 2 if arm.name == "planar2" else 3
    p = check_finite("position", position, f"{dim} coordinates in m for {arm.name}")
    if p.shape != (dim,):
        raise InvalidInput(f"{arm.name} takes a position of {dim} coordinates [m], got shape "
                           f"{p.shape}: {np.array2string(p)}")
    hint = None
    if q_hint is not None:
        hint = check_finite("q_hint", q_hint, f"{arm.dof} angles in rad for {arm.name}")
        if hint.shape != (arm.dof,):
            raise InvalidInput(f"q_hint must be {arm.dof} angles for {arm.name}, got shape "
                               f"{hint.shape}")
    if arm.name != "arm6" and rotation is not None:
        raise InvalidInput(f"{arm.name} is positioned only ({arm.task}); got a rotation too")

    r = None
    if arm.name == "arm6":
        d6 = _geometry(arm, "arm6").lengths[4]
        if rotation is None:
            raise InvalidInput("arm6 takes a full pose: a position and a 3x3 rotation matrix; "
                               "got no rotation")
        r = _check_rotation(rotation)
    else:
        _geometry(arm, arm.name)
    check = _reach(reach_of, arm, p)
    if not check.reachable:
        _raise_unreachable(arm, p, check)
    if r is not None:
        wc = p - d6 * r[:, 0]
        check = _reach(wrist_reach_of, arm, wc)
        if not check.reachable:
            _raise_unreachable(arm, wc, check, what="wrist center",
                               suffix=f" (tool target {format_point(p)})")
    return _solutions(arm, p, r, hint)


def _solutions(arm: Arm, p: np.ndarray, r: np.ndarray | None, hint) -> list[Solution]:
    """:func:`analytic_solutions` of a target already checked: ``p`` (dim,) in reach, ``r``
    a rotation (arm6) or None, ``hint`` (n,) or None. desk3 and arm6 run compiled."""
    return _records(*_solution_rows(arm, p, r, hint))


def _records(names, shifted: np.ndarray, within: np.ndarray) -> list[Solution]:
    """One :class:`Solution` per row, each ``q`` a read-only row of one copy of ``shifted``."""
    rows = shifted.copy()
    rows.setflags(write=False)
    return [Solution(name, q, ok) for name, q, ok in zip(names, rows, within.tolist(),
                                                         strict=True)]


def _solution_rows(arm: Arm, p: np.ndarray, r: np.ndarray | None, hint) -> tuple:
    """``(branch names, solutions (S, n) shifted into the limits, within the limits (S,))``
    of a checked target (see :func:`_solutions`)."""
    names, qs = _closed_rows(arm, p, r, hint)
    shifted, within = shift_into_limits(arm, qs)
    return names, shifted, np.atleast_1d(within)


def _closed_rows(arm: Arm, p: np.ndarray, r: np.ndarray | None, hint) -> tuple:
    """``(branch names, the closed form's solutions (S, n), wrapped to (−π, π])``."""
    if arm.name == "planar2":
        l1, l2 = _geometry(arm, "planar2").lengths
        qs, names = np.array(_two_link_one(l1, l2, float(p[0]), float(p[1]))), PLANAR2_BRANCHES
    elif arm.name == "desk3":
        h0, l1, l2 = _geometry(arm, "desk3").lengths
        qs = np.empty((4, 3))
        compiled().closed.desk3(h0, l1, l2, np.ascontiguousarray(p, dtype=float),
                                hint is not None, 0.0 if hint is None else float(hint[0]), qs)
        names = DESK3_BRANCHES
    else:
        qs = np.empty((8, 6))
        compiled().closed.arm6(*_geometry(arm, "arm6").lengths,
                               np.ascontiguousarray(r, dtype=float),
                               np.ascontiguousarray(p, dtype=float),
                               hint is not None, 0.0 if hint is None else float(hint[0]),
                               0.0 if hint is None else float(hint[3]), qs)
        names = ARM6_BRANCHES
    return names, qs
