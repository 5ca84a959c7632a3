"""The conditioning of one pose, compiled: FK, the Jacobian, its singular values, the position
ellipsoid's axes and det J in one call (the math is in :mod:`playground.kinematics.metrics`).

With ``J = U Σ Vᵀ``: the task rows' σ (all six rows for a pose task), the position rows' σ
and ``U`` (the ellipsoid's principal directions), and ``det J`` when J is square. Two
position rows take the closed form (:func:`.linalg.two_row_svd`); more take the one-sided
Jacobi SVD of ``J_pᵀ``, whose accumulated rotation is ``U`` (orthogonal even where a σ is
0, which the thin left vectors of ``J_p`` itself would not be).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .chain import chain, jacobian
from .linalg import svd, two_row_svd


@njit(cache=True)
def det(A):
    """``det A`` of a square matrix by Gaussian elimination with partial pivoting (as LAPACK's
    ``getrf``, which ``np.linalg.det`` uses); 2×2 directly, ``ad − bc``."""
    n = A.shape[0]
    if n == 2:
        return A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    M = A.copy()
    d = 1.0
    for c in range(n):
        p = c
        for r in range(c + 1, n):
            if abs(M[r, c]) > abs(M[p, c]):
                p = r
        if M[p, c] == 0.0:
            return 0.0
        if p != c:
            for k in range(n):
                M[c, k], M[p, k] = M[p, k], M[c, k]
            d = -d
        d *= M[c, c]
        for r in range(c + 1, n):
            f = M[r, c] / M[c, c]
            for k in range(c + 1, n):
                M[r, k] -= f * M[c, k]
    return d


@njit(cache=True)
def conditioning(origins, axes, tool, q, prows, pose, sigma, psig, U):
    """σ of the task Jacobian into ``sigma``, σ of its ``prows`` position rows into ``psig``
    and their left singular vectors into ``U`` (prows, prows); returns ``det J`` (NaN when J
    is not square). Needs ``prows ≤ n`` (fewer joints than position rows: numpy's path)."""
    n = q.shape[0]
    pts = np.empty((n + 1, 3))
    zs = np.empty((n, 3))
    T = np.empty((4, 4))
    full = np.empty((6, n))
    chain(origins, axes, tool, q, pts, zs, T)
    jacobian(pts, zs, 3, True, full)
    jp = full[:prows]
    if prows == 2:
        s1, s2, ct, st = two_row_svd(jp)
        psig[0], psig[1] = s1, s2
        U[0, 0], U[0, 1], U[1, 0], U[1, 1] = ct, -st, st, ct
    else:
        _, s, V = svd(np.ascontiguousarray(jp.T))   # J_pᵀ = W S Vᵀ, so J_p = V S Wᵀ
        for i in range(prows):
            psig[i] = s[i]
            for j in range(prows):
                U[i, j] = V[i, j]
    m = 6 if pose else prows
    if pose:
        s = svd(full)[1]
        for i in range(s.shape[0]):
            sigma[i] = s[i]
    else:
        for i in range(prows):
            sigma[i] = psig[i]
    if m != n:
        return math.nan
    return det(full if pose else np.ascontiguousarray(jp))
