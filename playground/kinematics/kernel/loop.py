"""The solve loop, compiled: one start, restarts from the seed table, and a batch (a loop over
the single solve, so both take the same steps).

How a start ends (``why``): :data:`CONVERGED`, :data:`CAP` (the iteration cap),
:data:`STALLED` (12 iterations without 0.1 % improvement), :data:`PINNED` (held at a joint
limit), :data:`CRAWLING` (fixed-λ DLS in its linear crawl, see :func:`crawl_need`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .chain import chain, jacobian, rotation_figures, rotation_vector
from .linalg import svd
from .step import DLS, LAM, NO_OBJECTIVE, TOL_M, TOL_RAD, full_step, objective_gradient

CONVERGED, CAP, STALLED, PINNED, CRAWLING = 0, 1, 2, 3, 4
WHY = ("converged", "cap", "stalled", "pinned", "crawling")
CRAWL_STEADY = 8
"""Iterations in a row whose error ratio must hold steady before a crawl is called."""
CRAWL_MARGIN = 4.0
"""A crawl stops a start when it would need this many times the iterations the cap leaves.
A crawl can still escape: σ_min grows as the arm moves along the weak direction, and the
ratio falls. On the benchmark's 2,000 targets per arm (dls, cold and warm), 3 steady
iterations and 1× the cap lost 3 arm6 successes, 3 and 2× lost one (a start at ratio 0.974
that converged at iteration 51 instead of the 330 predicted); 8 and 4× lose none."""
MAX_ITER, STALL_ITER, RESTARTS, SOLVER = range(4)
SOLVED, IMPROPER_ROTATION, NEAR_SHELL = 0, 1, 2
"""What :func:`solve_one` did: solved, or left the target to the Python layer's full checks."""
POSE, RECORD, CHECKED = 1, 2, 4
""":func:`solve_one`'s flags: a pose target, record the history, the target is checked."""
HEADER = 12
"""Arm pack header: n, rows, then the reach shell of position targets and of pose targets
(the wrist center's, else the same), each center (3), inner and outer radius [m]."""
TURN = 2.0 * math.pi


@njit(cache=True)
def keep_in_limits(q, lo, hi, wrap):
    """Clamp ``q`` into the limits in place; full-turn joints wrap around instead."""
    for i in range(q.shape[0]):
        v = q[i]
        if v < lo[i] or v > hi[i]:
            q[i] = lo[i] + (v - lo[i]) % TURN if wrap[i] else min(max(v, lo[i]), hi[i])


@njit(cache=True)
def within_limits(q, lo, hi):
    for i in range(q.shape[0]):
        if not (lo[i] - 1e-9 <= q[i] <= hi[i] + 1e-9):
            return False
    return True


@njit(cache=True)
def task_error(origins, axes, tool, rows, pose, p_t, R_t, q, pts, zs, T, J, e):
    """Fill ``J`` and ``e`` at ``q``; returns ``(‖e_p‖, ‖e_o‖)``."""
    chain(origins, axes, tool, q, pts, zs, T)
    jacobian(pts, zs, rows, pose, J)
    err_p = 0.0
    for r in range(rows):
        e[r] = p_t[r] - T[r, 3]
        err_p += e[r] * e[r]
    err_o = 0.0
    if pose:
        eo = np.empty(3)
        rotation_vector(R_t, T, eo)
        for r in range(3):
            e[rows + r] = eo[r]
            err_o += eo[r] * eo[r]
    return math.sqrt(err_p), math.sqrt(err_o)


@njit(cache=True)
def crawl_need(J, lam, ratio, err_p, err_o, of):
    """Iterations a fixed-λ DLS start in its linear crawl still needs, or 0 if it is not one.

    Near a singular answer DLS shrinks the error along the weakest direction by
    ``ρ = λ²/(σ_min² + λ²)`` per iteration, once the other directions have converged: the
    error then falls by a steady ratio near ρ, and reaching the tolerance takes
    ``log(tol/err)/log(ratio)`` more iterations. This is that count when the observed
    ``ratio`` (already steady, and ≥ 0.5) lies within a quarter of ``1 − ρ`` of ρ, for
    σ_min of the J at hand.
    """
    s = svd(J)[1]
    s_min = s[s.shape[0] - 1]
    rho = lam * lam / (s_min * s_min + lam * lam)
    if not abs(ratio - rho) <= 0.25 * (1.0 - rho):
        return 0.0, s_min
    need = 0.0
    if err_p >= of[TOL_M]:
        need = math.log(of[TOL_M] / err_p) / math.log(ratio)
    if err_o >= of[TOL_RAD]:
        need = max(need, math.log(of[TOL_RAD] / err_o) / math.log(ratio))
    return need, s_min


@njit(cache=True)
def solve_start(origins, axes, tool, lo, hi, wrap, rows, pose, p_t, R_t, q0, of, oi,
                kind, gain, point, record, hq, hf, hJ):
    """One start from ``q0`` (already within the limits). Returns ``(q, converged, k,
    err_p, err_o, why, crawl)``, ``crawl`` = (σ_min, the error ratio, the iterations it
    would still need) where fixed-λ DLS stopped in its linear crawl: it does so when the
    iterations it would still need (:func:`crawl_need`) are over :data:`CRAWL_MARGIN` times
    what the cap leaves. The error is
    checked before each step, so a start already within tolerance takes 0 iterations. With
    ``record``, iterate k goes to ``hq[k]`` (q), ``hf[k]`` (err_p, err_o, λ, ‖Δq‖) and
    ``hJ[k]`` (J)."""
    n = q0.shape[0]
    m = rows + (3 if pose else 0)
    solver, max_iter, stall_iter = oi[SOLVER], oi[MAX_ITER], oi[STALL_ITER]
    q = q0.copy()
    pts = np.empty((n + 1, 3))
    zs = np.empty((n, 3))
    T = np.empty((4, 4))
    J = np.empty((m, n))
    e = np.empty(m)
    step = np.empty(n)
    z = np.empty(n if kind != NO_OBJECTIVE else 0)
    best = math.inf
    stall = 0
    crawl = np.zeros(3)
    last_err = math.inf
    last_ratio = 2.0
    steady = 0
    for k in range(max_iter + 1):
        err_p, err_o = task_error(origins, axes, tool, rows, pose, p_t, R_t, q, pts, zs, T,
                                  J, e)
        err = err_p + 0.1 * err_o   # 0.1 m per rad: a characteristic length for stall checks
        converged = err_p < of[TOL_M] and err_o < of[TOL_RAD]
        if err < best * (1 - 1e-3):
            stall = 0
        else:
            stall += 1
        best = min(best, err)
        crawling = False
        if solver == DLS and of[LAM] > 0 and not converged and k < max_iter:
            ratio = err / last_err
            steady = steady + 1 if abs(ratio - last_ratio) <= 0.1 * (1.0 - ratio) else 0
            last_err, last_ratio = err, ratio
            if steady >= CRAWL_STEADY and 0.5 <= ratio < 1.0:
                need, s_min = crawl_need(J, of[LAM], ratio, err_p, err_o, of)
                if need > CRAWL_MARGIN * (max_iter - k):
                    crawling = True
                    crawl[0], crawl[1], crawl[2] = s_min, ratio, need
        if converged or stall >= stall_iter or k == max_iter or crawling:
            if record:
                hq[k] = q
                hf[k, 0], hf[k, 1], hf[k, 2], hf[k, 3] = err_p, err_o, 0.0, 0.0
                hJ[k] = J
            why = CONVERGED if converged else (
                CAP if k == max_iter else (CRAWLING if crawling else STALLED))
            return q, converged, k, err_p, err_o, why, crawl
        if kind != NO_OBJECTIVE:
            objective_gradient(kind, origins, axes, tool, lo, hi, rows, point, q, z)
            for i in range(n):
                z[i] *= gain
        lam, pinned = full_step(J, e, q, lo, hi, wrap, solver, of, z, step)
        if record:
            hq[k] = q
            hf[k, 0], hf[k, 1], hf[k, 2] = err_p, err_o, 0.0 if pinned else lam
            hf[k, 3] = 0.0 if pinned else math.sqrt(step @ step)
            hJ[k] = J
        if pinned:   # the last iterate: no step is taken from it
            return q, False, k, err_p, err_o, PINNED, crawl
        for i in range(n):
            q[i] += step[i]
        keep_in_limits(q, lo, hi, wrap)
    return q, False, max_iter, math.inf, math.inf, CAP, crawl   # not reached


@njit(cache=True)
def nearest_seeds(seed_p, seed_R, rows, pose, p_t, R_t, count):
    """Indices of the ``count`` seeds whose tool is nearest the target, nearest first:
    distance ``‖Δp‖ + 0.1 m/rad · angle(R_seedᵀ R_target)``."""
    S = seed_p.shape[0]
    d = np.empty(S)
    for s in range(S):
        acc = 0.0
        for r in range(rows):
            v = seed_p[s, r] - p_t[r]
            acc += v * v
        d[s] = math.sqrt(acc)
        if pose:
            tr = 0.0
            for i in range(3):
                for j in range(3):
                    tr += seed_R[s, i, j] * R_t[i, j]
            d[s] += 0.1 * math.acos(min(1.0, max(-1.0, (tr - 1.0) / 2.0)))
    count = min(count, S)
    out = np.empty(count, dtype=np.int64)
    taken = np.zeros(S, dtype=np.bool_)
    for c in range(count):
        bi = -1
        for s in range(S):
            if not taken[s] and (bi < 0 or d[s] < d[bi]):
                bi = s
        taken[bi] = True
        out[c] = bi
    return out


@njit(cache=True)
def solve(origins, axes, tool, lo, hi, wrap, rows, pose, p_t, R_t, q0, of, oi, kind, gain,
          point, seed_q, seed_p, seed_R, record, hq, hf, hJ):
    """A start from ``q0`` and, while none succeeded, up to ``restarts`` more from the seeds
    nearest the target. Keeps the best attempt (success, else the smallest error
    ``err_p + 0.1·err_o``), not the last. Returns ``(q, converged, total iterations, err_p,
    err_o, why, starts tried, index of the best start, its last iterate, its crawl)``; with
    ``record`` start s is recorded in ``hq[s]``, ``hf[s]``, ``hJ[s]``."""
    q = q0.copy()
    keep_in_limits(q, lo, hi, wrap)
    restarts = oi[RESTARTS]
    seeds = np.empty(0, dtype=np.int64)
    total = 0
    best_i = -1
    bq = q
    bc = False
    bp = math.inf
    bo = math.inf
    bw = CAP
    bk = 0
    bcr = np.zeros(3)
    tried = 0
    for s in range(restarts + 1):
        if s == 1:   # looked up only once the first start has failed
            seeds = nearest_seeds(seed_p, seed_R, rows, pose, p_t, R_t, restarts)
        if s >= 1:
            q = seed_q[seeds[s - 1]].copy()
        r = s if record else 0
        aq, ac, ak, ap, ao, aw, acr = solve_start(origins, axes, tool, lo, hi, wrap, rows, pose,
                                             p_t, R_t, q, of, oi, kind, gain, point, record,
                                             hq[r], hf[r], hJ[r])
        total += ak
        tried += 1
        ok = ac and within_limits(aq, lo, hi)
        if ok or best_i < 0 or ap + 0.1 * ao < bp + 0.1 * bo:
            best_i, bq, bc, bp, bo, bw, bk, bcr = s, aq, ac, ap, ao, aw, ak, acr
        if ok:
            break
    return bq, bc, total, bp, bo, bw, tried, best_i, bk, bcr


@njit(cache=True)
def solve_batch(origins, axes, tool, lo, hi, wrap, rows, pose, P, Rs, Q0, of, oi, seed_q,
                seed_p, seed_R, q_out, ok_out, it_out, ep_out, eo_out):
    """:func:`solve` for every row of ``P`` (B, rows) from ``Q0`` (B, n); ``Rs`` (B, 3, 3)
    for pose targets. ``ok_out``: converged and within the limits."""
    n = Q0.shape[1]
    m = rows + (3 if pose else 0)
    hq = np.empty((1, 1, n))
    hf = np.empty((1, 1, 4))
    hJ = np.empty((1, 1, m, n))
    point = np.zeros(3)
    for b in range(P.shape[0]):
        q, c, k, ep, eo, _, _, _, _, _ = solve(origins, axes, tool, lo, hi, wrap, rows, pose, P[b],
                                         Rs[b], Q0[b], of, oi, NO_OBJECTIVE, 0.0, point,
                                         seed_q, seed_p, seed_R, False, hq, hf, hJ)
        q_out[b] = q
        ok_out[b] = c and within_limits(q, lo, hi)
        it_out[b] = k
        ep_out[b] = ep
        eo_out[b] = eo


@njit(cache=True)
def unpack_arm(A):
    """The arm arrays of a pack (:func:`playground.kinematics.loop._arm_pack`): ``(origins,
    axes, tool, lo, hi, wrap, rows)``, views into ``A`` (``wrap`` a new bool array)."""
    n = int(A[0])
    o = HEADER
    origins = A[o:o + 16 * n].reshape((n, 4, 4))
    o += 16 * n
    axes = A[o:o + 3 * n].reshape((n, 3))
    o += 3 * n
    tool = A[o:o + 16].reshape((4, 4))
    o += 16
    lo = A[o:o + n]
    hi = A[o + n:o + 2 * n]
    wrap = A[o + 2 * n:o + 3 * n] != 0.0
    return origins, axes, tool, lo, hi, wrap, int(A[1])


@njit(cache=True)
def surely_within(A, pose, p_t, R_t):
    """The reach test for a point well inside the shell (1 µm margin; anything near or past
    a radius takes the Python layer's full treatment): the target's position, or for a pose
    target its wrist center ``p − R·d_tool``, ``d_tool`` the tool's offset."""
    n = int(A[0])
    rows = int(A[1])
    base = 7 if pose else 2
    t = HEADER + 19 * n
    acc = 0.0
    for r in range(rows if not pose else 3):
        v = p_t[r]
        if pose:
            v -= R_t[r, 0] * A[t + 3] + R_t[r, 1] * A[t + 7] + R_t[r, 2] * A[t + 11]
        d = v - A[base + r]
        acc += d * d
    d = math.sqrt(acc)
    return A[base + 3] + 1e-6 < d < A[base + 4] - 1e-6


@njit(cache=True)
def solve_one(A, S, flags, p_t, R_t, q0, of, oi, obj, hq, hf, hJ, q_out):
    """:func:`solve` of one target with the arm and the seeds packed (one compiled call, a
    dozen arguments: numba's dispatch costs per argument). Unless ``flags`` has
    :data:`CHECKED`, first the checks a solve needs compiled: a pose target's rotation is
    proper (:data:`IMPROPER_ROTATION` if not) and the target surely in reach
    (:data:`NEAR_SHELL` if not); either leaves the target unsolved, to the Python layer.
    ``obj``: (kind, gain, point (3)). ``S``: the seed table's q, tool positions and
    rotations, flattened. The answer goes to ``q_out``; returns ``(code, within the limits,
    converged, total iterations, err_p, err_o, why, starts tried, best start, its last
    iterate, its crawl as three floats)``: scalars only, as boxing an array costs more."""
    origins, axes, tool, lo, hi, wrap, rows = unpack_arm(A)
    pose = (flags & POSE) != 0
    n = lo.shape[0]
    if (flags & CHECKED) == 0:
        if pose:
            orth, det = rotation_figures(R_t)
            if not (orth <= 1e-6 and det >= 0):
                return IMPROPER_ROTATION, False, False, 0, 0.0, 0.0, CAP, 0, 0, 0, 0.0, 0.0, 0.0
        if not surely_within(A, pose, p_t, R_t):
            return NEAR_SHELL, False, False, 0, 0.0, 0.0, CAP, 0, 0, 0, 0.0, 0.0, 0.0
    count = S.shape[0] // (n + rows + 9)
    seed_q = S[:count * n].reshape((count, n))
    seed_p = S[count * n:count * (n + rows)].reshape((count, rows))
    seed_R = S[count * (n + rows):].reshape((count, 3, 3))
    point = obj[2:5]
    q, c, total, ep, eo, why, tried, best, last, crawl = solve(
        origins, axes, tool, lo, hi, wrap, rows, pose, p_t, R_t, q0, of, oi, int(obj[0]),
        obj[1], point, seed_q, seed_p, seed_R, (flags & RECORD) != 0, hq, hf, hJ)
    for i in range(n):
        q_out[i] = q[i]
    return SOLVED, c and within_limits(q, lo, hi), c, total, ep, eo, why, tried, best, last, \
        crawl[0], crawl[1], crawl[2]


@njit(cache=True)
def tool_offsets(A, q, pose, p_t, R_t):
    """``(p_t − p(q))`` by component (the third 0 for planar arms) and, for ``pose``, the
    angle [rad] of ``log(R_t · R(q)ᵀ)``: ``(d0, d1, d2, angle)``, the arm packed."""
    origins, axes, tool, lo, hi, wrap, rows = unpack_arm(A)
    n = q.shape[0]
    pts = np.empty((n + 1, 3))
    zs = np.empty((n, 3))
    T = np.empty((4, 4))
    chain(origins, axes, tool, q, pts, zs, T)
    d2 = p_t[2] - T[2, 3] if rows == 3 else 0.0
    angle = 0.0
    if pose:
        eo = np.empty(3)
        rotation_vector(R_t, T, eo)
        angle = math.sqrt(eo[0] * eo[0] + eo[1] * eo[1] + eo[2] * eo[2])
    return p_t[0] - T[0, 3], p_t[1] - T[1, 3], d2, angle
