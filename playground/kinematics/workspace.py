"""Reachability: the shell a target must lie in, the miss distance, and the closest point.

A position target ``p`` is geometrically reachable when ``inner ≤ ‖p − c‖ ≤ outer`` for the
arm's :class:`~playground.kinematics.arm.Reach` shell about ``c``. Outside, the miss distance is
``‖p − c‖ − outer`` (beyond) or ``inner − ‖p − c‖`` (inside the hole).

>>> from playground.kinematics.arm import get_arm
>>> r = reach_of(get_arm("planar2"), [0.40, 0.0])
>>> r.side, round(r.miss_m * 1000, 1), round(r.reach_m * 1000, 1)
('beyond', 50.0, 350.0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .arm import Arm, Reach
from .errors import UnreachableTarget
from .fk import check_finite

# A target this close to the shell counts as on it: FK round-off at full stretch is ~1e-16 m,
# and the analytic solvers accept the same distance margin on the radius.
REACH_TOL_M = 1e-9


_FLOAT_MAX = float(np.finfo(float).max)


def safe_norm(v) -> float:
    """‖v‖ without overflow for absurdly far points (|v| ~ 1e200 m): scale, then measure.

    A norm beyond the largest float (finite coordinates near 1.8e308) saturates there rather
    than becoming inf: nothing non-finite leaves the core for finite input.
    """
    # math.hypot scales internally, so it neither overflows nor pays numpy's call overhead.
    return min(math.hypot(*np.ravel(v).tolist()), _FLOAT_MAX)


def _num(v: float) -> str:
    """4 decimals for everyday values, scientific notation for absurd ones."""
    v = float(v)
    return f"{v:.4f}" if abs(v) < 1e6 else f"{v:.3e}"


@dataclass(frozen=True)
class ReachCheck:
    """Where a point sits relative to a reach shell."""

    reachable: bool
    side: str            # "ok", "beyond" or "inside"
    miss_m: float        # 0 when reachable
    reach_m: float       # the radius missed (outer for beyond, inner for inside)
    distance_m: float    # distance from the shell's center
    closest_m: np.ndarray  # the closest point on or in the shell


def _check(shell: Reach, point: np.ndarray) -> ReachCheck:
    center = np.asarray(shell.center_m[: point.shape[-1]])
    d = point - center
    dist = safe_norm(d)
    if dist > shell.outer_m + REACH_TOL_M:
        # Scale by the largest coordinate first: beyond ~1.3e308 m the norm saturates at the
        # largest float, and d · (outer / dist) would fall short of the shell.
        unit = d / float(np.max(np.abs(d)))
        closest = center + unit * (shell.outer_m / safe_norm(unit))
        return ReachCheck(False, "beyond", dist - shell.outer_m, shell.outer_m, dist, closest)
    if dist < shell.inner_m - REACH_TOL_M:
        # Inside the hole: push out radially (any direction works at the very center).
        direction = d / dist if dist > 1e-12 else np.eye(point.shape[-1])[0]
        closest = center + direction * shell.inner_m
        return ReachCheck(False, "inside", shell.inner_m - dist, shell.inner_m, dist, closest)
    return ReachCheck(True, "ok", 0.0, 0.0, dist, point.copy())


def _finite_point(name: str, point) -> np.ndarray:
    """``point`` as floats; InvalidInput (from check_finite) unless every coordinate is finite.

    Plain floats for the check: this runs on every solve, where numpy's per-call cost shows.
    """
    try:
        p = np.asarray(point, dtype=float)
        ok = all(map(math.isfinite, p.ravel().tolist()))
    except (TypeError, ValueError):
        ok = False
    if not ok:
        check_finite(name, point, "coordinates in m")   # raises, naming what it got
    return p


def reach_of(arm: Arm, point) -> ReachCheck:
    """Check a position target against the arm's reach shell."""
    return _check(arm.reach, _finite_point("point", point))


def wrist_reach_of(arm: Arm, wrist_center) -> ReachCheck:
    """Check a wrist-center point against the arm's wrist shell (pose targets of arm6)."""
    shell = arm.wrist_reach or arm.reach
    return _check(shell, _finite_point("wrist center", wrist_center))


def format_point(point) -> str:
    return "(" + ", ".join(_num(v) for v in np.asarray(point, dtype=float)) + ") m"


def _mm(v_m: float) -> str:
    if v_m < 1e6:
        return f"{v_m * 1000:.1f}"
    # v_m · 1000 overflows to inf beyond ~1.8e305 m: shift the exponent in the text instead.
    mantissa, exponent = f"{v_m:.3e}".split("e")
    return f"{mantissa}e{int(exponent) + 3:+03d}"


def unreachable_message(arm: Arm, point, check: ReachCheck, what: str = "target") -> str:
    """One line: which point, by how many millimeters it misses, and the reach it missed."""
    if check.side == "beyond":
        where = f"beyond the {check.reach_m * 1000:.1f} mm reach"
    else:
        where = f"inside the {check.reach_m * 1000:.1f} mm inner reach"
    return (f"{what} {format_point(point)} is unreachable for {arm.name}: "
            f"{_mm(check.miss_m)} mm {where}")


def require_reachable(arm: Arm, point, what: str = "target") -> ReachCheck:
    """Raise :class:`UnreachableTarget` unless ``point`` lies in the arm's reach shell."""
    check = reach_of(arm, point)
    if not check.reachable:
        raise UnreachableTarget(unreachable_message(arm, point, check, what),
                                miss_m=check.miss_m, reach_m=check.reach_m, side=check.side)
    return check


def planar_grid(arm: Arm, n: int = 256, margin: float = 1.05) -> tuple[np.ndarray, np.ndarray]:
    """An ``n × n`` grid of XY points covering the planar arm's outer reach (for metric maps).

    Returns ``(xs, points)``: the 1-D axis coordinates [m] and the points, shape ``(n, n, 2)``.
    """
    r = arm.reach.outer_m * margin
    xs = np.linspace(-r, r, n)
    gx, gy = np.meshgrid(xs, xs, indexing="xy")
    return xs, np.stack([gx, gy], axis=-1)
