"""A scalar fast path: forward kinematics and the Jacobian of ONE configuration in plain floats.

numpy pays a few microseconds per call on tiny arrays, which dominates a single interactive
solve (a 6-joint chain costs ~60 µs per iteration through the batched kernels). This module
walks the same chain as :mod:`playground.kinematics.fk` — ``T_i = T_{i-1} · origin_i ·
Rot(axis_i, q_i)`` — with Python floats, keeping each rotation as its three columns, and
builds the geometric Jacobian ``J_v[:, i] = z_i × (p − p_i)``, ``J_ω[:, i] = z_i``.
It is tested against the batched kernels on random configurations of every preset.
"""

from __future__ import annotations

import math

import numpy as np

from .arm import Arm

_AXES = {(1.0, 0.0, 0.0): "x", (0.0, 1.0, 0.0): "y", (0.0, 0.0, 1.0): "z",
         (-1.0, 0.0, 0.0): "-x", (0.0, -1.0, 0.0): "-y", (0.0, 0.0, -1.0): "-z"}


def _mat_cols(R: np.ndarray) -> tuple | None:
    """Columns of a 3x3 rotation as tuples, or None for the identity."""
    if np.allclose(R, np.eye(3), atol=0, rtol=0):
        return None
    return tuple(tuple(float(v) for v in R[:, k]) for k in range(3))


def _apply(cx, cy, cz, v):
    """``R @ v`` for ``R`` given by its columns."""
    return (cx[0] * v[0] + cy[0] * v[1] + cz[0] * v[2],
            cx[1] * v[0] + cy[1] * v[1] + cz[1] * v[2],
            cx[2] * v[0] + cy[2] * v[1] + cz[2] * v[2])


class ChainKernel:
    """Callable ``kernel(q) -> (J_v, J_ω, tip, tool rotation columns)`` for one arm."""

    def __init__(self, arm: Arm):
        self.n = arm.dof
        self.joints = []
        for j in arm.joints:
            axis = tuple(float(a) for a in j.axis)
            kind = _AXES.get(axis, "general")
            sign = -1.0 if kind[0] == "-" else 1.0
            self.joints.append((tuple(float(v) for v in j.origin[:3, 3]),
                                _mat_cols(j.origin[:3, :3]), kind.lstrip("-"), sign, axis))
        self.tool_p = tuple(float(v) for v in arm.tool[:3, 3])
        self.tool_R = _mat_cols(arm.tool[:3, :3])

    def __call__(self, q):
        cx, cy, cz = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)
        p = (0.0, 0.0, 0.0)
        points, axes = [], []
        for (po, ro, kind, sign, axis), qi in zip(self.joints, q):
            x, y, w = po
            p = (p[0] + cx[0] * x + cy[0] * y + cz[0] * w,
                 p[1] + cx[1] * x + cy[1] * y + cz[1] * w,
                 p[2] + cx[2] * x + cy[2] * y + cz[2] * w)
            if ro is not None:
                cx, cy, cz = _apply(cx, cy, cz, ro[0]), _apply(cx, cy, cz, ro[1]), \
                    _apply(cx, cy, cz, ro[2])
            c, s = math.cos(qi), sign * math.sin(qi)
            if kind == "z":
                z = (sign * cz[0], sign * cz[1], sign * cz[2])
                (a0, a1, a2), (b0, b1, b2) = cx, cy
                cx = (c * a0 + s * b0, c * a1 + s * b1, c * a2 + s * b2)
                cy = (c * b0 - s * a0, c * b1 - s * a1, c * b2 - s * a2)
            elif kind == "y":
                z = (sign * cy[0], sign * cy[1], sign * cy[2])
                (a0, a1, a2), (b0, b1, b2) = cx, cz
                cx = (c * a0 - s * b0, c * a1 - s * b1, c * a2 - s * b2)
                cz = (s * a0 + c * b0, s * a1 + c * b1, s * a2 + c * b2)
            elif kind == "x":
                z = (sign * cx[0], sign * cx[1], sign * cx[2])
                (a0, a1, a2), (b0, b1, b2) = cy, cz
                cy = (c * a0 + s * b0, c * a1 + s * b1, c * a2 + s * b2)
                cz = (c * b0 - s * a0, c * b1 - s * a1, c * b2 - s * a2)
            else:
                z = _apply(cx, cy, cz, axis)
                rot = _rodrigues_cols(axis, qi)
                cx, cy, cz = _apply(cx, cy, cz, rot[0]), _apply(cx, cy, cz, rot[1]), \
                    _apply(cx, cy, cz, rot[2])
            points.append(p)
            axes.append(z)
        d = _apply(cx, cy, cz, self.tool_p)
        tip = (p[0] + d[0], p[1] + d[1], p[2] + d[2])
        if self.tool_R is not None:
            r = self.tool_R
            cx, cy, cz = _apply(cx, cy, cz, r[0]), _apply(cx, cy, cz, r[1]), \
                _apply(cx, cy, cz, r[2])
        jv = []
        for (px, py, pz), (zx, zy, zz) in zip(points, axes):
            rx, ry, rz = tip[0] - px, tip[1] - py, tip[2] - pz
            jv.append((zy * rz - zz * ry, zz * rx - zx * rz, zx * ry - zy * rx))
        return jv, axes, tip, (cx, cy, cz)


_KERNELS: dict[int, tuple[Arm, ChainKernel]] = {}


def kernel_for(arm: Arm) -> ChainKernel:
    """The scalar kernel of ``arm``, built once per arm object."""
    hit = _KERNELS.get(id(arm))
    if hit is None or hit[0] is not arm:
        hit = (arm, ChainKernel(arm))
        _KERNELS[id(arm)] = hit
    return hit[1]


def full_jacobian_one(arm: Arm, q) -> np.ndarray:
    """``[J_v; J_ω]`` (6, n) of one configuration, on the scalar kernel."""
    jv, jw, _, _ = kernel_for(arm)(np.asarray(q, dtype=float).tolist())
    return np.array([a + b for a, b in zip(jv, jw)]).T


def _rodrigues_cols(axis, angle):
    x, y, z = axis
    c, s = math.cos(angle), math.sin(angle)
    C = 1.0 - c
    return ((c + x * x * C, y * x * C + z * s, z * x * C - y * s),
            (x * y * C - z * s, c + y * y * C, z * y * C + x * s),
            (x * z * C + y * s, y * z * C - x * s, c + z * z * C))


def rotation_vector_cols(tx, ty, tz, cx, cy, cz):
    """log(R_t · Rᵀ) for rotations given by columns, as a 3-tuple (world frame)."""
    # M = R_t Rᵀ = Σ_k t_k c_kᵀ
    m = [[tx[i] * cx[j] + ty[i] * cy[j] + tz[i] * cz[j] for j in range(3)] for i in range(3)]
    tr = m[0][0] + m[1][1] + m[2][2]
    cos = max(-1.0, min(1.0, (tr - 1.0) / 2.0))
    theta = math.acos(cos)
    vx, vy, vz = m[2][1] - m[1][2], m[0][2] - m[2][0], m[1][0] - m[0][1]
    sin = math.sin(theta)
    if sin > 1e-6:
        k = theta / (2.0 * sin)
        return (vx * k, vy * k, vz * k)
    if cos > 0:
        k = 0.5 + theta * theta / 12.0
        return (vx * k, vy * k, vz * k)
    # θ ≈ π: M ≈ 2kkᵀ − I; take k from the largest diagonal entry's column.
    i = max(range(3), key=lambda r: m[r][r])
    col = [m[r][i] + (1.0 if r == i else 0.0) for r in range(3)]
    norm = math.sqrt(sum(v * v for v in col))
    return tuple(theta * v / norm for v in col)
