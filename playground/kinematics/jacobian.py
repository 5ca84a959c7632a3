"""The geometric Jacobian, analytic and batched.

For revolute joint ``i`` with world axis ``z_i`` through the point ``p_i``, and the tool at ``p``:

    J_v[:, i] = z_i × (p − p_i)        (linear velocity rows)
    J_ω[:, i] = z_i                    (angular velocity rows)

Position tasks use ``J_v`` (its x, y rows for planar arms); pose tasks stack ``[J_v; J_ω]``.
For the article's 2-link arm this gives ``det J = L1·L2·sin θ2``.

>>> from playground.kinematics.arm import get_arm
>>> J = position_jacobian(get_arm("planar2"), np.radians([30.0, 90.0]))
>>> round(float(np.linalg.det(J)), 7)
0.03
"""

from __future__ import annotations

import numpy as np

from .arm import Arm
from .fk import joint_frames


def _parts(arm: Arm, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(J_v, J_ω, tool pose) with shapes (..., 3, n), (..., 3, n), (..., 4, 4)."""
    frames = joint_frames(arm, q)
    rot = frames[..., : arm.dof, :3, :3]
    axes_world = np.einsum("...ij,...j->...i", rot, np.broadcast_to(arm.axes, rot.shape[:-1]))
    points = frames[..., : arm.dof, :3, 3]
    tip = frames[..., -1, :3, 3]
    jv = np.cross(axes_world, tip[..., None, :] - points)
    return np.swapaxes(jv, -1, -2), np.swapaxes(axes_world, -1, -2), frames[..., -1, :, :]


def full_jacobian(arm: Arm, q: np.ndarray) -> np.ndarray:
    """``[J_v; J_ω]``, shape ``(..., 6, n)``: tool linear [m/rad] and angular [rad/rad] rows."""
    jv, jw, _ = _parts(arm, q)
    return np.concatenate([jv, jw], axis=-2)


def position_jacobian(arm: Arm, q: np.ndarray) -> np.ndarray:
    """Rows of the tool's linear velocity: ``(..., 2, n)`` planar, ``(..., 3, n)`` otherwise."""
    jv, _, _ = _parts(arm, q)
    return jv[..., : arm.position_dim, :]


def task_jacobian(arm: Arm, q: np.ndarray, task: str | None = None) -> np.ndarray:
    """The Jacobian of ``task`` (default: the arm's own): position rows, or all six for a pose."""
    task = task or arm.task
    if task == "pose":
        return full_jacobian(arm, q)
    return position_jacobian(arm, q)


def jacobian_and_pose(arm: Arm, q: np.ndarray, task: str) -> tuple[np.ndarray, np.ndarray]:
    """The task Jacobian and the tool pose from one pass of forward kinematics (solver hot path)."""
    jv, jw, pose = _parts(arm, q)
    if task == "pose":
        return np.concatenate([jv, jw], axis=-2), pose
    return jv[..., : arm.position_dim, :], pose
