"""The closed forms of one target, compiled: desk3 (yaw + 2R) and arm6 (yaw + 2R to the wrist
center, then an X-Y-X wrist), step for step the batched numpy forms of
:mod:`playground.kinematics.analytic_desk` and :mod:`playground.kinematics.analytic_wrist`
(the math and the branch order are there; a test holds the two to the same answers). Through
``solve()`` one target at a time, numpy's per-call cost would dominate these few dozen flops.

Angles come back wrapped to (−π, π], an exact −π as π.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

PI = math.pi
TWO_PI = 2.0 * math.pi
SINGULAR_TOL = 1e-12      # analytic_shape.SINGULAR_TOL
HUGE_M = 1e100            # analytic_shape._HUGE_M


@njit(cache=True)
def fix_minus_pi(a):
    return PI if a == -PI else a


@njit(cache=True)
def wrap(a):
    """``a`` wrapped to (−π, π] (numpy's remainder: the sign of the divisor, as ``%``)."""
    w = PI - (PI - a) % TWO_PI
    return w + TWO_PI if w <= -PI else w


@njit(cache=True)
def flip_pi(a):
    """``a + π`` wrapped to (−π, π], for ``a`` already in (−π, π]."""
    return fix_minus_pi(a - PI if a > 0.0 else a + PI)


@njit(cache=True)
def two_link(l1, l2, x, y):
    """Both branches of the planar 2R triangle: ``(θ1+, θ2+, θ1−, θ2−)`` (see ``_two_link``)."""
    r2 = x * x + y * y
    d = (r2 - (l1 * l1 + l2 * l2)) * (1.0 / (2.0 * l1 * l2))
    d = min(1.0, max(-1.0, d))
    s = math.sqrt(1.0 - d * d)
    t2p = math.atan2(s, d)
    t2n = fix_minus_pi(-t2p)
    a = d * l2 + l1
    b = s * l2
    t1p = math.atan2(y * a - x * b, x * a + y * b)
    t1n = math.atan2(y * a + x * b, x * a - y * b)
    return fix_minus_pi(t1p), t2p, fix_minus_pi(t1n), t2n


@njit(cache=True)
def tame(p):
    """``p`` scaled down along its own direction when beyond 1e100 m (no overflow in x²)."""
    big = 0.0
    for v in p:
        big = max(big, abs(v))
    if big > HUGE_M:
        p = p * (HUGE_M / big)
    return p


@njit(cache=True)
def yaw_toward(x, y, has_hint, hint):
    """Base yaw toward ``(x, y)`` (the hint, or 0, on the axis), its cos and sin, and the
    signed radius."""
    yaw = fix_minus_pi(math.atan2(y, x))
    if math.hypot(x, y) < SINGULAR_TOL:
        yaw = wrap(hint if has_hint else 0.0)
    c, s = math.cos(yaw), math.sin(yaw)
    return yaw, c, s, x * c + y * s


@njit(cache=True)
def desk3(h0, l1, l2, p, has_hint, yaw_hint, q):
    """The four desk3 solutions into ``q`` (4, 3), in ``DESK3_BRANCHES`` order."""
    p = tame(p)
    yaw, _, _, rho = yaw_toward(p[0], p[1], has_hint, yaw_hint)
    h = p[2] - h0
    for side in range(2):
        t1p, t2p, t1n, t2n = two_link(l1, l2, rho if side == 0 else -rho, h)
        y = yaw if side == 0 else flip_pi(yaw)
        q[2 * side, 0], q[2 * side, 1], q[2 * side, 2] = y, t1n, t2n          # up
        q[2 * side + 1, 0], q[2 * side + 1, 1], q[2 * side + 1, 2] = y, t1p, t2p  # down


@njit(cache=True)
def arm6(d1, a2, a3, d4, d6, R, p, has_hint, hint1, hint4, q):
    """The eight arm6 solutions into ``q`` (8, 6), in ``ARM6_BRANCHES`` order."""
    w = np.empty(3)
    for i in range(3):
        w[i] = p[i] - d6 * R[i, 0]
    w = tame(w)
    q1, c1, s1, rho = yaw_toward(w[0], w[1], has_hint, hint1)
    h = w[2] - d1
    l2 = math.hypot(d4, a3)
    gamma = math.atan2(d4, a3)
    f1p, f2p, f1n, f2n = two_link(a2, l2, h, rho)
    b1p, b2p, b1n, b2n = two_link(a2, l2, h, -rho)
    q2s = (f1p, f1n, b1p, b1n)           # front-up, front-down, back-up, back-down
    t2s = (f2p, f2n, b2p, b2n)
    back = flip_pi(q1)
    for k in range(4):
        sd = 1.0 if k < 2 else -1.0
        q1k = q1 if k < 2 else back
        q2 = q2s[k]
        q3 = wrap(t2s[k] - gamma)
        # A = Rz(q1)ᵀ R (facing away negates its first two rows), then M = Ry(q2 + q3)ᵀ A.
        a00 = (c1 * R[0, 0] + s1 * R[1, 0]) * sd
        a01 = (c1 * R[0, 1] + s1 * R[1, 1]) * sd
        a02 = (c1 * R[0, 2] + s1 * R[1, 2]) * sd
        m10 = (c1 * R[1, 0] - s1 * R[0, 0]) * sd
        m11 = (c1 * R[1, 1] - s1 * R[0, 1]) * sd
        m12 = (c1 * R[1, 2] - s1 * R[0, 2]) * sd
        t = q2 + q3
        ct, st = math.cos(t), math.sin(t)
        m00 = ct * a00 - st * R[2, 0]
        m20 = st * a00 + ct * R[2, 0]
        m21 = st * a01 + ct * R[2, 1]
        m22 = st * a02 + ct * R[2, 2]
        q4 = fix_minus_pi(math.atan2(m10, -m20))
        if math.hypot(m10, m20) < SINGULAR_TOL:
            q4 = fix_minus_pi(wrap(hint4 if has_hint else 0.0))
        c4, s4 = math.cos(q4), math.sin(q4)
        n11 = c4 * m11 + s4 * m21
        n12 = c4 * m12 + s4 * m22
        n20 = c4 * m20 - s4 * m10
        q5 = math.atan2(-n20, m00)
        q6 = fix_minus_pi(math.atan2(-n12, n11))
        for wr in range(2):
            r = 2 * k + wr
            q[r, 0], q[r, 1], q[r, 2] = q1k, q2, q3
            if wr == 0:
                q[r, 3], q[r, 4], q[r, 5] = q4, q5, q6
            else:
                q[r, 3], q[r, 4], q[r, 5] = flip_pi(q4), fix_minus_pi(-q5), flip_pi(q6)


@njit(cache=True)
def shift_into_limits(q, lo, hi, tol, out, within):
    """Each angle of ``q`` (S, n) moved by whole turns into its limits where one fits, into
    ``out``; ``within[s]``: every joint of solution s fits (``analytic.shift_into_limits``)."""
    for s in range(q.shape[0]):
        fits_all = True
        for i in range(q.shape[1]):
            a, lo_i, hi_i = q[s, i], lo[i] - tol, hi[i] + tol
            if a < lo_i:
                cand = a + TWO_PI * math.ceil((lo_i - a) / TWO_PI)
            elif a > hi_i:
                cand = a + TWO_PI * math.floor((hi_i - a) / TWO_PI)
            else:
                cand = a
            fits = lo_i <= cand <= hi_i
            out[s, i] = cand if fits else a
            fits_all = fits_all and fits
        within[s] = fits_all


@njit(cache=True)
def nearest_representative(q, near, lo, hi, out):
    """Each angle of ``q`` (S, n) shifted by whole turns to the copy nearest ``near`` (n,)
    within the limits, into ``out`` (``select.nearest_representative``; round half to even,
    as Python's ``round``)."""
    for s in range(q.shape[0]):
        for i in range(q.shape[1]):
            a, c = q[s, i], near[i]
            base = a + TWO_PI * np.rint((c - a) / TWO_PI)
            best, best_rank = base, math.inf
            for k in range(-2, 3):          # the same candidates, in the same order
                o = base + TWO_PI * k
                rank = abs(o - c) + (0.0 if lo[i] - 1e-9 <= o <= hi[i] + 1e-9 else 1e9)
                if rank < best_rank:
                    best, best_rank = o, rank
            out[s, i] = best


@njit(cache=True)
def nearest_inside(q, near, lo, hi, out, inside):
    """:func:`nearest_representative` into ``out``, and into ``inside`` (S,) whether each row
    of ``out`` is within the limits (to 1e-9 rad, ``Arm.within_limits_one``)."""
    nearest_representative(q, near, lo, hi, out)
    for s in range(q.shape[0]):
        ok = True
        for i in range(q.shape[1]):
            if not (lo[i] - 1e-9 <= out[s, i] <= hi[i] + 1e-9):
                ok = False
        inside[s] = ok


@njit(cache=True)
def shift_and_pick(q, lo, hi, tol, near, shifted, within, reps, inside):
    """:func:`shift_into_limits` of the solutions ``q`` (S, n) into ``shifted``/``within``,
    then :func:`nearest_inside` of those near ``near`` into ``reps``/``inside``: what a
    closed-form solve does between its closed form and its choice, in one call."""
    shift_into_limits(q, lo, hi, tol, shifted, within)
    nearest_inside(shifted, near, lo, hi, reps, inside)
