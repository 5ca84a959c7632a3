"""Rotations: roll-pitch-yaw, quaternions (w, x, y, z) and the rotation-vector log map.

Roll-pitch-yaw follows URDF: ``R = Rz(yaw) · Ry(pitch) · Rx(roll)`` (fixed axes X, Y, Z).

>>> import numpy as np
>>> R = rpy_to_matrix(0.0, 0.0, np.pi / 2)
>>> np.round(R @ [1.0, 0.0, 0.0], 12).tolist()
[0.0, 1.0, 0.0]
"""

from __future__ import annotations

import numpy as np


def rpy_to_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """``Rz(yaw) · Ry(pitch) · Rx(roll)`` for angles in [rad]."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def matrix_to_rpy(R: np.ndarray) -> tuple[float, float, float]:
    """Inverse of :func:`rpy_to_matrix`, accurate to round-off everywhere (atan2 throughout).

    Pitch is in [−π/2, π/2]; at ±π/2 (gimbal lock) roll is taken as 0.
    """
    R = np.asarray(R, dtype=float)
    cp = float(np.hypot(R[0, 0], R[1, 0]))
    pitch = float(np.arctan2(-R[2, 0], cp))
    if cp > 1e-12:
        return float(np.arctan2(R[2, 1], R[2, 2])), pitch, float(np.arctan2(R[1, 0], R[0, 0]))
    return 0.0, pitch, float(np.arctan2(-R[0, 1], R[1, 1]))


def matrix_to_wxyz(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z), w ≥ 0, of a rotation matrix (Shepperd's method)."""
    R = np.asarray(R, dtype=float)
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(max(1.0 + R[i, i] - R[j, j] - R[k, k], 1e-300))
        q = [0.0, 0.0, 0.0, 0.0]
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    q = np.array(q)
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def wxyz_to_matrix(wxyz) -> np.ndarray:
    """Rotation matrix of a quaternion (w, x, y, z); normalised first."""
    w, x, y, z = np.asarray(wxyz, dtype=float) / np.linalg.norm(wxyz)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def rotation_vector(R: np.ndarray) -> np.ndarray:
    """The axis-angle vector ``θ·k`` of rotation matrices ``R`` (..., 3, 3), θ in [0, π]."""
    tr = np.trace(R, axis1=-2, axis2=-1)
    cos = np.clip((tr - 1.0) / 2.0, -1.0, 1.0)
    theta = np.arccos(cos)
    vee = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0],
                    R[..., 1, 0] - R[..., 0, 1]], axis=-1)
    sin = np.sin(theta)
    small = sin < 1e-6
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(small, 0.5 + theta**2 / 12.0, theta / (2.0 * np.where(small, 1, sin)))
    out = vee * scale[..., None]
    near_pi = small & (cos < 0)
    if np.any(near_pi):
        # θ ≈ π: R ≈ 2kkᵀ − I, so take k from the largest diagonal entry.
        Rn = R[near_pi]
        diag = np.diagonal(Rn, axis1=-2, axis2=-1)
        i = np.argmax(diag, axis=-1)
        cols = np.take_along_axis(Rn, i[:, None, None], axis=-1)[..., 0] + np.eye(3)[i]
        k = cols / np.linalg.norm(cols, axis=-1, keepdims=True)
        out[near_pi] = k * theta[near_pi][:, None]
    return out


def rotation_error(R_target: np.ndarray, R: np.ndarray) -> np.ndarray:
    """World-frame rotation vector taking ``R`` to ``R_target``: log(R_target · Rᵀ)."""
    return rotation_vector(R_target @ np.swapaxes(R, -1, -2))


