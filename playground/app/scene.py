"""What the playground draws: arms (solid and ghost), reach circles, ellipses, target marks.

Everything here takes poses computed by the kinematics core and turns them into viser scene
nodes of one client. Nothing here solves anything.
"""

from __future__ import annotations

import numpy as np
import viser

from ..kinematics.arm import Arm
from ..kinematics.fk import joint_frames
from ..kinematics.rotations import matrix_to_wxyz

LINK_COLORS = ((52, 120, 246), (234, 88, 12), (22, 163, 74), (147, 51, 234), (219, 39, 119),
               (8, 145, 178))
JOINT_COLOR = (40, 44, 52)
GHOST_COLOR = (120, 130, 150)
SENT_COLOR = (250, 204, 21)
TARGET_OK = (22, 163, 74)
TARGET_BAD = (220, 38, 38)
ELLIPSE_COLOR = (147, 51, 234)
REACH_COLOR = (100, 116, 139)


def _z_to(direction: np.ndarray) -> np.ndarray:
    """Quaternion (w, x, y, z) turning +Z onto ``direction`` (unit)."""
    z = np.array([0.0, 0.0, 1.0])
    c = float(z @ direction)
    if c < -1 + 1e-12:
        return np.array([0.0, 1.0, 0.0, 0.0])
    axis = np.cross(z, direction)
    q = np.array([1.0 + c, *axis])
    return q / np.linalg.norm(q)


def arm_points(arm: Arm, q: np.ndarray) -> np.ndarray:
    """Joint origins then the tool point, shape (n + 1, 3) [m]."""
    return joint_frames(arm, q)[:, :3, 3]


def link_segments(arm: Arm) -> list[tuple[int, int]]:
    """Index pairs of consecutive points that are a visible link (zero-length ones skipped)."""
    pts = arm_points(arm, arm.home)
    return [(i, i + 1) for i in range(len(pts) - 1) if np.linalg.norm(pts[i + 1] - pts[i]) > 1e-6]



class ArmVisual:
    """An arm drawn as cylinders (links) and spheres (joints); solid or ghost."""

    def __init__(self, scene: viser.SceneApi, arm: Arm, prefix: str, *, opacity: float | None,
                 color: tuple[int, int, int] | None = None, show_frame: bool = False):
        self.arm = arm
        self.segments = link_segments(arm)
        r = 0.012 * arm.reach.outer_m / 0.35
        pts = arm_points(arm, arm.home)
        self.links = []
        for k, (i, j) in enumerate(self.segments):
            length = float(np.linalg.norm(pts[j] - pts[i]))
            self.links.append(scene.add_cylinder(
                f"{prefix}/link{k}", radius=r, height=length,
                color=color or LINK_COLORS[k % len(LINK_COLORS)], opacity=opacity,
                cast_shadow=False, receive_shadow=False))
        self.joints = [scene.add_icosphere(f"{prefix}/joint{i}", radius=1.5 * r,
                                           color=color or JOINT_COLOR, opacity=opacity,
                                           subdivisions=2, cast_shadow=False)
                       for i in range(arm.dof)]
        self.frame = (scene.add_frame(f"{prefix}/tool", axes_length=3.5 * r, axes_radius=0.25 * r)
                      if show_frame else None)
        self.visible = True

    def update(self, q: np.ndarray) -> None:
        frames = joint_frames(self.arm, q)
        pts = frames[:, :3, 3]
        for handle, (i, j) in zip(self.links, self.segments):
            d = pts[j] - pts[i]
            handle.position = tuple(0.5 * (pts[i] + pts[j]))
            handle.wxyz = tuple(_z_to(d / np.linalg.norm(d)))
        for handle, p in zip(self.joints, pts[:-1]):
            handle.position = tuple(p)
        if self.frame is not None:
            self.frame.position = tuple(pts[-1])
            self.frame.wxyz = tuple(matrix_to_wxyz(frames[-1, :3, :3]))

    def set_visible(self, visible: bool) -> None:
        if visible == self.visible:
            return
        self.visible = visible
        for h in self.links + self.joints + ([self.frame] if self.frame else []):
            h.visible = visible

    def remove(self) -> None:
        for h in self.links + self.joints + ([self.frame] if self.frame else []):
            h.remove()


def circle_segments(center, radius: float, n: int = 96, normal: str = "z") -> np.ndarray:
    """A circle as (n, 2, 3) line segments in the plane normal to ``normal``."""
    t = np.linspace(0, 2 * np.pi, n + 1)
    c, s = np.cos(t) * radius, np.sin(t) * radius
    zeros = np.zeros_like(t)
    pts = {"z": np.stack([c, s, zeros], -1), "y": np.stack([c, zeros, s], -1),
           "x": np.stack([zeros, c, s], -1)}[normal] + np.asarray(center, dtype=float)
    return np.stack([pts[:-1], pts[1:]], axis=1).astype(np.float32)


def ellipse_segments(center: np.ndarray, axes: np.ndarray, n: int = 64) -> np.ndarray:
    """An ellipse ``center + axes @ (cos t, sin t)`` as (n, 2, 3) segments; axes is (3, 2)."""
    t = np.linspace(0, 2 * np.pi, n + 1)
    pts = center + (axes @ np.stack([np.cos(t), np.sin(t)])).T
    return np.stack([pts[:-1], pts[1:]], axis=1).astype(np.float32)


def manipulability_segments(tip: np.ndarray, U: np.ndarray, sigma: np.ndarray,
                            scale_m: float) -> np.ndarray:
    """The velocity ellipse (planar) or ellipsoid (3D, as its three principal ellipses).

    ``J_p = U Σ Vᵀ`` maps the unit ball of joint speeds onto an ellipsoid with semi-axes
    ``σ_i u_i``; ``scale_m`` is how long a 1 m/rad semi-axis is drawn. A zero σ collapses the
    ellipse to a line, as at a singularity.
    """
    dim = U.shape[0]
    axes = np.zeros((3, dim))
    axes[:dim, :] = U * sigma[None, :dim] * scale_m
    tip3 = np.zeros(3)
    tip3[: tip.shape[0]] = tip
    if dim == 2:
        return ellipse_segments(tip3, axes)
    pairs = ((0, 1), (1, 2), (0, 2))
    return np.concatenate([ellipse_segments(tip3, axes[:, [a, b]]) for a, b in pairs])


def colors_for(segments: np.ndarray, rgb: tuple[int, int, int]) -> np.ndarray:
    return np.broadcast_to(np.array(rgb, dtype=np.uint8), segments.shape).copy()
