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

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .arm import Arm
from .errors import InvalidInput, UnreachableTarget
from .fk import check_finite, check_positive
from .workspace import (
    REACH_TOL_M,
    format_point,
    reach_of,
    unreachable_message,
    wrist_reach_of,
)

PI = np.pi
TWO_PI = 2.0 * np.pi

PLANAR2_BRANCHES = ("down", "up")
DESK3_BRANCHES = ("front-up", "front-down", "back-up", "back-down")
ARM6_BRANCHES = tuple(f"{s}-{e}-{w}" for s in ("front", "back") for e in ("up", "down")
                      for w in ("noflip", "flip"))
CLOSED_FORM_ARMS = ("planar2", "desk3", "arm6")

SINGULAR_TOL = 1e-12
"""Below this (m for a radial distance, unitless for sin q5) a joint angle is undetermined and
the hint is used: the base yaw when the target is on the yaw axis, the wrist roll when the
wrist is straight. The other joints then absorb whatever the hint leaves, so FK still matches."""

ORTHONORMAL_TOL = 1e-6
"""How far ``RᵀR`` may be from the identity for a rotation to be accepted by
:func:`analytic_solutions`."""

_CHUNK = 1 << 14  # planar2_ik works through big batches this many targets at a time
_CHUNK_POSES = 4096  # arm6_ik's block size
_HUGE_M = 1e100  # positions beyond this are scaled down (same direction) so squares can't overflow


# ---------------------------------------------------------------------------------------------
# The planar two-link core
# ---------------------------------------------------------------------------------------------

def _fix_minus_pi(a: np.ndarray) -> None:
    """In place: atan2 and negation can give exactly −π; the convention is (−π, π]."""
    np.copyto(a, PI, where=a == -PI)


def _wrap(a):
    """Angles wrapped to (−π, π]."""
    w = PI - np.remainder(PI - np.asarray(a, dtype=float), TWO_PI)
    return np.where(w <= -PI, w + TWO_PI, w)


def _two_link(l1: float, l2: float, x, y, tol_m: float = REACH_TOL_M, out=None):
    """Both branches of the planar 2R triangle, batched over ``x, y`` [m].

    Returns ``(t1_pos, t2_pos, t1_neg, t2_neg, reachable)``: ``t2_pos = atan2(+√(1−D²), D)``
    in [0, π] and ``t2_neg = −t2_pos``; the shoulder angles use the rotation identity
    ``θ1 = arg((x + iy) · conj(L1 + L2 cos θ2 + i L2 sin θ2))``: one atan2 per branch, already
    in [−π, π] (an exact −π becomes π). ``out`` optionally gives the four output arrays (views
    allowed), so callers can write straight into interleaved ``(B, 2)`` results.
    """
    x, y = np.broadcast_arrays(np.atleast_1d(np.asarray(x, dtype=float)),
                               np.atleast_1d(np.asarray(y, dtype=float)))
    if out is None:
        out = tuple(np.empty(x.shape) for _ in range(4))
    t1p, t2p, t1n, t2n = out
    inner, outer = abs(l1 - l2), l1 + l2
    lo2 = max(inner - tol_m, 0.0) ** 2
    hi2 = (outer + tol_m) ** 2
    with np.errstate(over="ignore"):          # x² → inf just clips D to 1
        r2 = np.multiply(x, x)
        tmp = np.multiply(y, y)
        r2 += tmp
        reachable = r2 <= hi2
        reachable &= r2 >= lo2
        # D = (r² − L1² − L2²) / (2 L1 L2), clipped: inside the tolerance band this is round-off,
        # outside it gives the closest pose (stretched at D = 1, folded at D = −1).
        d = np.subtract(r2, l1 * l1 + l2 * l2, out=r2)
        d *= 1.0 / (2.0 * l1 * l2)
        np.clip(d, -1.0, 1.0, out=d)
        s = np.multiply(d, d, out=tmp)
        np.subtract(1.0, s, out=s)
        np.sqrt(s, out=s)
        np.arctan2(s, d, out=t2p)
        np.negative(t2p, out=t2n)
        _fix_minus_pi(t2n)                       # folded: θ2 = π on both branches
        a = np.multiply(d, l2, out=d)
        a += l1                                  # a = L1 + L2 cos θ2
        b = np.multiply(s, l2, out=s)            # b = L2 sin θ2 (≥ 0 on the positive branch)
        ya = y * a
        xb = x * b
        xa = np.multiply(x, a, out=a)
        yb = np.multiply(y, b, out=b)
        # (x + iy)·(a − ib) for θ2 ≥ 0 and (x + iy)·(a + ib) for θ2 ≤ 0.
        num_p = ya - xb
        num_n = np.add(ya, xb, out=ya)
        den_p = np.add(xa, yb, out=xb)
        den_n = np.subtract(xa, yb, out=xa)
        np.arctan2(num_p, den_p, out=t1p)
        np.arctan2(num_n, den_n, out=t1n)
    _fix_minus_pi(t1p)
    _fix_minus_pi(t1n)
    return t1p, t2p, t1n, t2n, reachable


def _two_link_one(l1: float, l2: float, x: float, y: float) -> tuple[tuple, tuple]:
    """:func:`_two_link` for one target in plain floats: ``((θ1, θ2) down, (θ1, θ2) up)``.

    The same operations in the same order (numpy's per-call cost dominates a single target);
    a test holds the two to the same answers.
    """
    r2 = x * x + y * y                       # may overflow to inf: D then clips to 1
    d = (r2 - (l1 * l1 + l2 * l2)) * (1.0 / (2.0 * l1 * l2))
    d = min(1.0, max(-1.0, d))
    s = math.sqrt(1.0 - d * d)
    t2p = math.atan2(s, d)
    t2n = -t2p if t2p != PI else PI          # folded: θ2 = π on both branches
    a = d * l2 + l1
    b = s * l2
    ya, xb, xa, yb = y * a, x * b, x * a, y * b
    t1p = math.atan2(ya - xb, xa + yb)
    t1n = math.atan2(ya + xb, xa - yb)
    return (t1p if t1p != -PI else PI, t2p), (t1n if t1n != -PI else PI, t2n)


def planar2_ik(l1_m: float, l2_m: float, x, y, tol_m: float = REACH_TOL_M):
    """Both elbow branches of the planar 2-link arm, batched.

    Args:
        l1_m, l2_m: link lengths [m].
        x, y: target coordinates [m], scalars or arrays of one shape (e.g. ``(B,)``).
        tol_m: how far outside the reach annulus ``|L1 − L2| ≤ r ≤ L1 + L2`` still counts as on it.

    Returns:
        ``(q_down, q_up, reachable)``: angles ``(θ1, θ2)`` [rad] of shape ``x.shape + (2,)``,
        wrapped to (−π, π]; ``down`` has θ2 ≥ 0, ``up`` θ2 ≤ 0. ``reachable`` is a bool array of
        ``x``'s shape. Where it is False both branches hold the closest reachable pose (see
        :func:`closest_reachable_planar2`); they are always finite.
    """
    l1_m = check_positive("l1_m", l1_m, "m")
    l2_m = check_positive("l2_m", l2_m, "m")
    x = check_finite("x", x, "target coordinates in m")
    y = check_finite("y", y, "target coordinates in m")
    x, y = np.broadcast_arrays(x, y)
    shape = x.shape
    q_down = np.empty((x.size, 2))
    q_up = np.empty((x.size, 2))
    reachable = np.empty(x.size, dtype=bool)
    xf, yf = x.reshape(-1), y.reshape(-1)
    # Chunks keep the temporaries in cache (and spare a big batch fresh pages for them).
    for i in range(0, x.size, _CHUNK):
        j = min(i + _CHUNK, x.size)
        *_, reachable[i:j] = _two_link(float(l1_m), float(l2_m), xf[i:j], yf[i:j], tol_m,
                                       out=(q_down[i:j, 0], q_down[i:j, 1],
                                            q_up[i:j, 0], q_up[i:j, 1]))
    reachable = reachable.reshape(shape)
    return q_down.reshape(shape + (2,)), q_up.reshape(shape + (2,)), reachable[()]


def closest_reachable_planar2(l1_m: float, l2_m: float, x, y, branch: str = "down"):
    """The pose whose tip is closest to ``(x, y)``, and that tip, batched.

    Inside the annulus that is the exact solution of ``branch``; beyond the outer reach it is the
    arm stretched toward the target (θ2 = 0, θ1 = atan2(y, x)); inside the inner hole it is the
    arm folded (θ2 = π) with its tip on the target's side (at the origin any direction will do).

    Returns:
        ``(q, tip)``: angles [rad] ``x.shape + (2,)`` and the tip they reach [m], same shape.
    """
    if branch not in PLANAR2_BRANCHES:
        raise InvalidInput(f"branch must be one of {PLANAR2_BRANCHES}, got {branch!r}")
    q_down, q_up, _ = planar2_ik(l1_m, l2_m, x, y)
    q = q_down if branch == "down" else q_up
    t1, t12 = q[..., 0], q[..., 0] + q[..., 1]
    tip = np.stack([l1_m * np.cos(t1) + l2_m * np.cos(t12),
                    l1_m * np.sin(t1) + l2_m * np.sin(t12)], axis=-1)
    return q, tip


# ---------------------------------------------------------------------------------------------
# Geometry read from the arm (and checked: the closed forms assume a structure)
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Geometry:
    lengths: tuple[float, ...]


def _is_translation(t: np.ndarray, expected_mask: tuple[bool, bool, bool]) -> bool:
    """``t`` is a pure translation with zeros where ``expected_mask`` is False."""
    if not np.allclose(t[:3, :3], np.eye(3), atol=1e-12) or not np.allclose(t[3], [0, 0, 0, 1]):
        return False
    return all(keep or abs(t[i, 3]) < 1e-12 for i, keep in enumerate(expected_mask))


_Z, _Y, _X, _NY = (0, 0, 1), (0, 1, 0), (1, 0, 0), (0, -1, 0)
_STRUCTURE = {
    # name: per joint (axis, which translation components may be nonzero), tool mask.
    "planar2": (((_Z, (False, False, False)), (_Z, (True, False, False))), (True, False, False)),
    "desk3": (((_Z, (False, False, False)), (_NY, (False, False, True)),
               (_NY, (True, False, False))), (True, False, False)),
    "arm6": (((_Z, (False, False, False)), (_Y, (False, False, True)), (_Y, (False, False, True)),
              (_X, (True, False, True)), (_Y, (False, False, False)),
              (_X, (False, False, False))), (True, False, False)),
}


@lru_cache(maxsize=64)
def _geometry(arm: Arm, expected: str) -> _Geometry:
    """The lengths the closed form for ``expected`` needs, after checking ``arm`` has its shape.

    planar2: (L1, L2); desk3: (shoulder height, L1, L2); arm6: (d1, a2, a3, d4, d6).
    """
    joints_spec, tool_mask = _STRUCTURE[expected]
    ok = arm.dof == len(joints_spec) and _is_translation(arm.tool, tool_mask)
    if ok:
        for joint, (axis, mask) in zip(arm.joints, joints_spec, strict=True):
            ok &= bool(np.allclose(joint.axis, axis, atol=1e-12)) and _is_translation(
                joint.origin, mask)
    if not ok:
        raise InvalidInput(f"arm {arm.name!r} does not have the {expected} geometry its closed "
                           f"form assumes; closed forms exist for "
                           f"{', '.join(CLOSED_FORM_ARMS)} (as built by arm.py)")
    o = [j.origin for j in arm.joints]
    if expected == "planar2":
        lengths = (o[1][0, 3], arm.tool[0, 3])
    elif expected == "desk3":
        lengths = (o[1][2, 3], o[2][0, 3], arm.tool[0, 3])
    else:
        lengths = (o[1][2, 3], o[2][2, 3], o[3][2, 3], o[3][0, 3], arm.tool[0, 3])
    return _Geometry(tuple(float(v) for v in lengths))


def _tame(p: np.ndarray) -> np.ndarray:
    """Positions beyond 1e100 m scaled down along their own direction (no overflow in x²)."""
    big = np.max(np.abs(p), axis=-1, keepdims=True)
    if np.all(big <= _HUGE_M):
        return p
    return p * np.where(big > _HUGE_M, _HUGE_M / np.maximum(big, _HUGE_M), 1.0)


def _yaw(x: np.ndarray, y: np.ndarray, hint) -> tuple[np.ndarray, ...]:
    """Base yaw toward ``(x, y)`` (the hint on the axis), its cos and sin, and the signed radius."""
    on_axis = np.hypot(x, y) < SINGULAR_TOL
    yaw = np.arctan2(y, x)
    _fix_minus_pi(yaw)
    if np.any(on_axis):
        hint = _wrap(0.0 if hint is None else hint)
        yaw = np.where(on_axis, hint, yaw)
    c, s = np.cos(yaw), np.sin(yaw)
    return yaw, c, s, x * c + y * s


def _flip_pi(a: np.ndarray) -> np.ndarray:
    """``a + π`` wrapped to (−π, π], for ``a`` already in (−π, π]."""
    out = np.where(a > 0.0, a - PI, a + PI)
    _fix_minus_pi(out)                          # 1e-17 − π rounds to −π
    return out


# ---------------------------------------------------------------------------------------------
# desk3: base yaw + a vertical 2R
# ---------------------------------------------------------------------------------------------

def desk3_ik(arm: Arm, p, yaw_hint=None):
    """All four closed-form solutions of the ``desk3`` arm, batched.

    The yaw ψ turns the arm's vertical plane toward the target; in that plane, with radial
    ``ρ = x cos ψ + y sin ψ`` and height ``h = z − h_shoulder``, shoulder and elbow are the planar
    2R pair for ``(ρ, h)`` (both pitch about −Y, so positive angles lift). Facing away
    (ψ + π) mirrors the radial coordinate: the same solve for ``(−ρ, h)``.

    Args:
        p: tool position(s) [m], shape ``(3,)`` or ``(B, 3)``.
        yaw_hint: yaw [rad] to use when the target is on the yaw axis (x = y = 0), where any yaw
            works; default 0. A scalar or shape ``(B,)``.

    Returns:
        ``(q, valid)``: ``q`` of shape ``(4, 3)`` / ``(B, 4, 3)`` [rad] in ``DESK3_BRANCHES``
        order, wrapped to (−π, π]; ``valid`` ``(4,)`` / ``(B, 4)``: the target is in the reach
        shell (joint limits are not applied; see :func:`shift_into_limits`).
    """
    h0, l1, l2 = _geometry(arm, "desk3").lengths
    p = np.asarray(p, dtype=float)
    batch = p.shape[:-1]
    p = _tame(p.reshape(-1, 3))
    hint = None if yaw_hint is None else np.broadcast_to(yaw_hint, batch).reshape(-1)
    yaw, _, _, rho = _yaw(p[:, 0], p[:, 1], hint)
    h = p[:, 2] - h0
    radial = np.stack([rho, -rho], axis=-1)                       # (..., 2): front, back
    t1p, t2p, t1n, t2n, ok = _two_link(l1, l2, radial, np.broadcast_to(h[..., None], radial.shape))
    yaws = np.stack([yaw, _flip_pi(yaw)], axis=-1)
    q = np.empty((p.shape[0], 2, 2, 3))                          # (B, side, elbow, joint)
    q[..., 0] = yaws[..., None]
    q[..., 0, 1], q[..., 0, 2] = t1n, t2n                         # up: elbow ≤ 0
    q[..., 1, 1], q[..., 1, 2] = t1p, t2p                         # down: elbow ≥ 0
    valid = np.repeat(ok[:, :1], 4, axis=-1)
    return q.reshape(batch + (4, 3)), valid.reshape(batch + (4,))


# ---------------------------------------------------------------------------------------------
# arm6: yaw + 2R to the wrist center, then an X-Y-X wrist
# ---------------------------------------------------------------------------------------------

def arm6_ik(arm: Arm, T, q_hint=None):
    """All eight closed-form solutions of the ``arm6`` arm (spherical wrist), batched.

    Position: the wrist center is ``w = p − d6 · R[:, 0]``. The base yaw q1 faces it (or faces
    away, q1 + π, mirroring the radial coordinate ρ). In that vertical plane, with ``h = w_z − d1``
    and angles measured from +Z toward the radial direction (``Ry(α)`` tilts +z toward +x), the
    shoulder and elbow are a planar 2R with ``L1 = a2``, ``L2 = hypot(d4, a3)``:
    ``q2 = θ1``, ``q3 = θ2 − γ`` with ``γ = atan2(d4, a3)``, the forearm's built-in angle from the
    upper arm's axis (equivalently, ``π/2 − atan2(a3, d4)`` measured from its perpendicular).

    Orientation: ``R03 = Rz(q1)·Ry(q2 + q3)`` and ``M = R03ᵀ R = Rx(q4)·Ry(q5)·Rx(q6)``, so
    ``cos q5 = M00``, ``(M10, M20) = sin q5 · (sin q4, −cos q4)``. Then q4 = atan2(M10, −M20), and
    q5, q6 come from ``Rx(q4)ᵀ M = Ry(q5)·Rx(q6)``, which stays exact near the singularity. The
    flipped wrist is ``(q4 + π, −q5, q6 + π)``. At ``sin q5 = 0`` only q4 ± q6 is determined: q4 is
    taken from the hint (default 0). On the Z axis (shoulder singularity) q1 is the hint.

    Args:
        T: tool pose(s), ``(4, 4)`` or ``(B, 4, 4)`` rigid transforms (not checked here).
        q_hint: the current configuration ``(6,)`` or ``(B, 6)`` [rad]; only q1 and q4 are used,
            and only at the singularities. Default zeros.

    Returns:
        ``(q, valid)``: ``(8, 6)`` / ``(B, 8, 6)`` [rad] in ``ARM6_BRANCHES`` order, wrapped to
        (−π, π]; ``valid`` ``(8,)`` / ``(B, 8)``: the wrist center is in the 2R annulus (joint
        limits are not applied).
    """
    lengths = _geometry(arm, "arm6").lengths
    T = np.asarray(T, dtype=float)
    batch = T.shape[:-2]
    T = T.reshape(-1, 4, 4)
    if q_hint is not None:
        q_hint = np.broadcast_to(np.asarray(q_hint, dtype=float), batch + (6,)).reshape(-1, 6)
    n = T.shape[0]
    q = np.empty((n, 8, 6))
    valid = np.empty((n, 8), dtype=bool)
    # Blocks of a few thousand poses keep the ~60 temporaries in cache (twice the speed).
    for i in range(0, n, _CHUNK_POSES):
        j = min(i + _CHUNK_POSES, n)
        q[i:j], valid[i:j] = _arm6_block(lengths, T[i:j],
                                         None if q_hint is None else q_hint[i:j])
    return q.reshape(batch + (8, 6)), valid.reshape(batch + (8,))


def _arm6_block(lengths, T: np.ndarray, q_hint: np.ndarray | None):
    """:func:`arm6_ik` for ``T`` of shape ``(B, 4, 4)`` and hints ``(B, 6)`` or None."""
    d1, a2, a3, d4, d6 = lengths
    R = T[:, :3, :3]
    w = _tame(T[:, :3, 3] - d6 * R[:, :, 0])
    hint1 = hint4 = None
    if q_hint is not None:
        hint1, hint4 = q_hint[:, 0], q_hint[:, 3]
    q1, c1, s1, rho = _yaw(w[..., 0], w[..., 1], hint1)
    h = w[..., 2] - d1
    l2 = float(np.hypot(d4, a3))
    gamma = float(np.arctan2(d4, a3))
    radial = np.stack([rho, -rho], axis=-1)                      # (..., 2): front, back
    t1p, t2p, t1n, t2n, ok = _two_link(a2, l2, np.broadcast_to(h[..., None], radial.shape), radial)

    # Arm branches along one axis of 4: front-up, front-down, back-up, back-down.
    q1s = np.stack([q1, q1, _flip_pi(q1), _flip_pi(q1)], axis=-1)
    q2s = np.stack([t1p[..., 0], t1n[..., 0], t1p[..., 1], t1n[..., 1]], axis=-1)
    t2s = np.stack([t2p[..., 0], t2n[..., 0], t2p[..., 1], t2n[..., 1]], axis=-1)
    q3s = _wrap(t2s - gamma)
    side = np.array([1.0, 1.0, -1.0, -1.0])

    # A = Rz(q1)ᵀ R (facing away negates its first two rows), then M = Ry(q2 + q3)ᵀ A.
    r0, r1, r2 = R[..., 0, :], R[..., 1, :], R[..., 2, :]
    a0 = (c1[..., None] * r0 + s1[..., None] * r1)[..., None, :] * side[:, None]   # (..., 4, 3)
    a1 = (c1[..., None] * r1 - s1[..., None] * r0)[..., None, :] * side[:, None]
    a2r = r2[..., None, :]
    t = q2s + q3s
    ct, st = np.cos(t), np.sin(t)
    m00 = ct * a0[..., 0] - st * a2r[..., 0]
    m20 = st * a0[..., 0] + ct * a2r[..., 0]
    m21 = st * a0[..., 1] + ct * a2r[..., 1]
    m22 = st * a0[..., 2] + ct * a2r[..., 2]
    m10, m11, m12 = a1[..., 0], a1[..., 1], a1[..., 2]

    q4 = np.arctan2(m10, -m20)
    _fix_minus_pi(q4)
    straight = np.hypot(m10, m20) < SINGULAR_TOL
    if np.any(straight):
        h4 = _wrap(0.0 if hint4 is None else hint4)
        q4 = np.where(straight, np.asarray(h4)[..., None] if np.ndim(h4) else h4, q4)
        _fix_minus_pi(q4)
    c4, s4 = np.cos(q4), np.sin(q4)
    n11 = c4 * m11 + s4 * m21
    n12 = c4 * m12 + s4 * m22
    n20 = c4 * m20 - s4 * m10
    q5 = np.arctan2(-n20, m00)
    q6 = np.arctan2(-n12, n11)
    _fix_minus_pi(q6)
    q5f = -q5
    _fix_minus_pi(q5f)

    q = np.empty((T.shape[0], 4, 2, 6))                          # (B, arm branch, wrist, joint)
    for k, (a, b) in enumerate(((q1s, q1s), (q2s, q2s), (q3s, q3s), (q4, _flip_pi(q4)),
                                (q5, q5f), (q6, _flip_pi(q6)))):
        q[..., 0, k] = a
        q[..., 1, k] = b
    return q.reshape(-1, 8, 6), np.repeat(ok[:, :1], 8, axis=-1)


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


_SMALL = 64  # up to this many angles (8 solutions of 6 joints), plain floats are faster


def _shift_into_limits_small(arm: Arm, q: np.ndarray, tol_rad: float):
    """:func:`shift_into_limits` in plain floats: the same steps, one angle at a time."""
    lo = [v - tol_rad for v in arm.lower_floats_rad]
    hi = [v + tol_rad for v in arm.upper_floats_rad]
    rows, within = [], []
    for pose in q.reshape(-1, q.shape[-1]).tolist():
        row, fits_all = [], True
        for a, lo_i, hi_i in zip(pose, lo, hi):
            if a < lo_i:
                cand = a + TWO_PI * math.ceil((lo_i - a) / TWO_PI)
            elif a > hi_i:
                cand = a + TWO_PI * math.floor((hi_i - a) / TWO_PI)
            else:
                cand = a
            fits = lo_i <= cand <= hi_i
            row.append(cand if fits else a)
            fits_all = fits_all and fits
        rows.append(row)
        within.append(fits_all)
    return (np.array(rows, dtype=float).reshape(q.shape),
            np.array(within).reshape(q.shape[:-1])[()])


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
    err = float(np.max(np.abs(r.T @ r - np.eye(3))))
    det = float(np.linalg.det(r))
    if err > ORTHONORMAL_TOL or det < 0.0:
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

    if arm.name == "planar2":
        l1, l2 = _geometry(arm, "planar2").lengths
        check = _reach(reach_of, arm, p)
        if not check.reachable:
            _raise_unreachable(arm, p, check)
        qs, names = np.array(_two_link_one(l1, l2, float(p[0]), float(p[1]))), PLANAR2_BRANCHES
    elif arm.name == "desk3":
        _geometry(arm, "desk3")
        check = _reach(reach_of, arm, p)
        if not check.reachable:
            _raise_unreachable(arm, p, check)
        qs, _ = desk3_ik(arm, p, yaw_hint=None if hint is None else hint[0])
        names = DESK3_BRANCHES
    else:
        d6 = _geometry(arm, "arm6").lengths[4]
        if rotation is None:
            raise InvalidInput("arm6 takes a full pose: a position and a 3x3 rotation matrix; "
                               "got no rotation")
        r = _check_rotation(rotation)
        check = _reach(reach_of, arm, p)
        if not check.reachable:
            _raise_unreachable(arm, p, check)
        wc = p - d6 * r[:, 0]
        check = _reach(wrist_reach_of, arm, wc)
        if not check.reachable:
            _raise_unreachable(arm, wc, check, what="wrist center",
                               suffix=f" (tool target {format_point(p)})")
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = r, p
        qs, _ = arm6_ik(arm, T, q_hint=hint)
        names = ARM6_BRANCHES
    shifted, within = shift_into_limits(arm, qs)
    out = []
    for name, q, ok in zip(names, shifted, within, strict=True):
        q = q.copy()
        q.setflags(write=False)
        out.append(Solution(name, q, bool(ok)))
    return out
