"""Workspace heat maps: how well-conditioned a planar arm is at every point of its plane.

:func:`planar_metric_map` lays an ``n × n`` grid over the XY plane, finds one pose per grid
point with the closed form (all points at once), and evaluates Yoshikawa's manipulability
``w``, the condition number ``κ`` or the smallest singular value ``σ_min`` of the position
Jacobian there (:func:`~playground.kinematics.metrics.metric_map`).

* ``planar2``: the pose is the chosen elbow branch of
  :func:`~playground.kinematics.analytic.planar2_ik`.
  Since ``det J = L1·L2·sin θ2``, the map only depends on the distance from the base: ``w`` is
  zero and ``κ`` infinite on the two singular circles ``r = |L1 − L2|`` (folded, θ2 = π) and
  ``r = L1 + L2`` (stretched, θ2 = 0), the edges of the reachable annulus. Both branches give
  the same map up to the branch's joint limits; the branch matters for the poses (``q_rad``).
* ``planar3``: a 2-D position leaves one joint free, so the map needs a rule that picks one
  pose per point. The rule here holds the last joint at ``theta3_rad`` (default: its home
  angle): links 2 and 3 then form one rigid virtual link of length
  ``L23 = |L2 + L3·e^{iθ3}|`` at the angle ``δ = atan2(L3 sin θ3, L2 + L3 cos θ3)`` from link 2,
  the 2R closed form solves ``(L1, L23)``, and ``θ2 = θ_virtual − δ``. The reachable cells are
  then the annulus ``|L1 − L23| ≤ r ≤ L1 + L23`` — a slice of the arm's workspace, not all of it
  — and the metric is of the full 2×3 Jacobian, which stays full rank on that slice unless
  θ3 is 0 or π (a redundant arm is singular only with every link in one line).

Unreachable cells never hold NaN: ``mask`` is False there and the value is ``MetricMap.fill``:
0 for ``w`` and ``σ_min`` (no motion available), ``+inf`` for ``κ``. A cell counts as reachable
when its point is in the branch's annulus (to ``REACH_TOL_M``) and its pose is inside the joint
limits. Rows are y, columns x: ``values[i, j]`` belongs to the point ``(xs_m[j], ys_m[i])``, so
row 0 is the bottom edge (``ys_m`` ascending).

>>> from playground.kinematics.arm import get_arm
>>> m = planar_metric_map(get_arm("planar2"), "manipulability", n=64)
>>> m.values.shape, bool(m.mask.any()), float(m.values[~m.mask].max())
((64, 64), True, 0.0)
>>> singular_radii(get_arm("planar2"))
(0.05, 0.35)
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from .analytic import PLANAR2_BRANCHES, planar2_ik, shift_into_limits
from .arm import Arm
from .errors import InvalidInput
from .metrics import metric_map

MAP_ARMS = ("planar2", "planar3")
MAP_METRICS = ("manipulability", "condition", "sigma_min")
FILL = {"manipulability": 0.0, "condition": float("inf"), "sigma_min": 0.0}
"""The value of a masked (unreachable) cell, per metric."""

DEFAULT_MARGIN = 1.05
"""The default half-width of the grid: the outer reach times this."""

_STRUCTURE_TOL = 1e-12


@dataclass(frozen=True, eq=False)
class MetricMap:
    """A metric over an ``n × n`` grid of the XY plane.

    Attributes:
        arm: the arm's name.
        which: ``"manipulability"`` (w), ``"condition"`` (κ) or ``"sigma_min"`` (σ_min).
        branch: the elbow branch used (``"down"``: θ2 ≥ 0, or ``"up"``).
        xs_m, ys_m: the grid's x of each column and y of each row [m], ascending, shape ``(n,)``.
        values: the metric, ``(n, n)``; ``values[i, j]`` is at ``(xs_m[j], ys_m[i])``. Never NaN.
        mask: ``(n, n)`` bool, True where the point is reachable with this branch and rule.
        q_rad: ``(n, n, dof)`` the pose of every cell [rad] (where masked: the closest pose
            the closed form gives, for display only).
        fill: the value of masked cells (0, or +inf for κ).
        singular_radii_m: radii of the arm's singular circles (:func:`singular_radii`) [m].
        theta3_rad: planar3 only: the angle the last joint is held at [rad]; None for planar2.
    """

    arm: str
    which: str
    branch: str
    xs_m: np.ndarray
    ys_m: np.ndarray
    values: np.ndarray
    mask: np.ndarray
    q_rad: np.ndarray
    fill: float
    singular_radii_m: tuple[float, ...]
    theta3_rad: float | None = None

    @property
    def n(self) -> int:
        return int(self.xs_m.shape[0])

    @property
    def extent_m(self) -> float:
        """Half-width of the square the grid covers [m]."""
        return float(self.xs_m[-1])

    def finite_range(self) -> tuple[float, float]:
        """(min, max) over reachable cells with finite values, for scaling a color map.

        ``(fill, fill)`` when no reachable cell has a finite value.
        """
        good = self.mask & np.isfinite(self.values)
        if not np.any(good):
            return self.fill, self.fill
        v = self.values[good]
        return float(v.min()), float(v.max())


def planar_lengths(arm: Arm) -> tuple[float, ...]:
    """The link lengths [m] of a planar chain built like :func:`~.arm.planar_arm`.

    That is: every axis +Z, the first joint at the base, each further joint and the tool a pure
    translation along the previous link's x. Anything else raises InvalidInput.
    """
    def pure_x(t: np.ndarray) -> bool:
        return (np.allclose(t[:3, :3], np.eye(3), atol=_STRUCTURE_TOL)
                and abs(t[1, 3]) < _STRUCTURE_TOL and abs(t[2, 3]) < _STRUCTURE_TOL)

    ok = arm.task == "xy" and all(np.allclose(j.axis, (0, 0, 1), atol=_STRUCTURE_TOL)
                                  for j in arm.joints)
    ok = ok and np.allclose(arm.joints[0].origin, np.eye(4), atol=_STRUCTURE_TOL)
    ok = ok and all(pure_x(j.origin) for j in arm.joints[1:]) and pure_x(arm.tool)
    if not ok:
        raise InvalidInput(f"arm {arm.name!r} is not a planar chain of revolute joints about +Z "
                           f"with links along x (as planar_arm builds); workspace maps exist "
                           f"for {', '.join(MAP_ARMS)}")
    lengths = tuple(float(j.origin[0, 3]) for j in arm.joints[1:]) + (float(arm.tool[0, 3]),)
    return lengths


def singular_radii(arm: Arm) -> tuple[float, ...]:
    """Radii [m] of the circles where a planar arm's singular poses put the tool, ascending.

    A planar arm's position Jacobian loses rank exactly when every link lies on one line, so the
    tool is at ``|L1 ± L2 ± …|`` from the base. For planar2 these are ``|L1 − L2|`` and
    ``L1 + L2``, where ``det J = L1·L2·sin θ2 = 0`` (θ2 = π and θ2 = 0): the singular set of the
    planar2 map is exactly these two circles. A redundant arm is singular on its circles only
    in the collinear pose; other poses reaching the same points are not.
    """
    lengths = planar_lengths(arm)
    radii = set()
    for signs in itertools.product((1.0, -1.0), repeat=len(lengths) - 1):
        r = abs(lengths[0] + sum(s * L for s, L in zip(signs, lengths[1:])))
        radii.add(round(r, 12))
    return tuple(sorted(radii))


def _check(arm: Arm, which: str, branch: str, n, extent_m):
    if arm.dof not in (2, 3):
        raise InvalidInput(f"workspace maps exist for {', '.join(MAP_ARMS)}; {arm.name!r} has "
                           f"{arm.dof} joints")
    lengths = planar_lengths(arm)
    if which not in MAP_METRICS:
        raise InvalidInput(f"unknown metric {which!r}; expected one of {', '.join(MAP_METRICS)}")
    if branch not in PLANAR2_BRANCHES:
        raise InvalidInput(f"unknown branch {branch!r}; expected one of "
                           f"{', '.join(PLANAR2_BRANCHES)}")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 2 <= n <= 4096:
        raise InvalidInput(f"n must be a whole number of grid points per side in [2, 4096], "
                           f"got {n!r}")
    if extent_m is None:
        extent_m = DEFAULT_MARGIN * sum(lengths)
    try:
        extent_m = float(extent_m)
    except (TypeError, ValueError):
        raise InvalidInput(f"extent_m must be a number of meters, got {extent_m!r}") from None
    if not (np.isfinite(extent_m) and extent_m > 0):
        raise InvalidInput(f"extent_m must be a finite half-width > 0 [m], got {extent_m!r}")
    return lengths, int(n), extent_m


def planar_poses(arm: Arm, x, y, branch: str = "down", *, theta3_rad: float | None = None):
    """One pose per point for the maps, batched: ``(q, reachable)``.

    ``x, y`` [m] of one shape ``S``; ``q`` has shape ``S + (dof,)`` [rad]; ``reachable`` is True
    where the point is in the branch's annulus and the pose within the joint limits. planar3
    holds θ3 at ``theta3_rad`` (default: the home pose's) as the module docstring describes.
    """
    lengths = planar_lengths(arm)
    if branch not in PLANAR2_BRANCHES:
        raise InvalidInput(f"unknown branch {branch!r}; expected one of "
                           f"{', '.join(PLANAR2_BRANCHES)}")
    x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
    if arm.dof == 2:
        q_down, q_up, ok = planar2_ik(lengths[0], lengths[1], x, y)
        q = q_down if branch == "down" else q_up
    elif arm.dof == 3:
        t3 = float(arm.home[2] if theta3_rad is None else theta3_rad)
        if not np.isfinite(t3):
            raise InvalidInput(f"theta3_rad must be a finite angle [rad], got {theta3_rad!r}")
        l1, l2, l3 = lengths
        l23 = float(np.hypot(l2 + l3 * np.cos(t3), l3 * np.sin(t3)))
        if l23 < 1e-9:
            raise InvalidInput(f"with θ3 = {np.degrees(t3):g}° links 2 and 3 fold onto a point; "
                               f"choose another theta3_rad")
        delta = float(np.arctan2(l3 * np.sin(t3), l2 + l3 * np.cos(t3)))
        q_down, q_up, ok = planar2_ik(l1, l23, x, y)
        qv = q_down if branch == "down" else q_up
        q = np.empty(qv.shape[:-1] + (3,))
        q[..., 0] = qv[..., 0]
        t2 = qv[..., 1] - delta
        q[..., 1] = np.pi - np.remainder(np.pi - t2, 2 * np.pi)     # wrapped to (−π, π]
        q[..., 2] = t3
    else:
        raise InvalidInput(f"workspace maps exist for {', '.join(MAP_ARMS)}; {arm.name!r} has "
                           f"{arm.dof} joints")
    q, within = shift_into_limits(arm, q)
    return q, np.asarray(ok) & within


def planar_metric_map(arm: Arm, which: str = "manipulability", branch: str = "down",
                      n: int = 256, extent_m: float | None = None, *,
                      theta3_rad: float | None = None) -> MetricMap:
    """The metric ``which`` over an ``n × n`` grid of ``[−extent, extent]²`` [m].

    Args:
        arm: planar2 or planar3 (or any planar chain of 2 or 3 joints built the same way).
        which: ``"manipulability"``, ``"condition"`` or ``"sigma_min"``.
        branch: elbow branch, ``"down"`` or ``"up"``.
        n: grid points per side.
        extent_m: half-width of the square [m]; default 1.05 × the outer reach.
        theta3_rad: planar3's held last-joint angle [rad] (default: its home angle).

    256 × 256 takes about 0.1 s (planar2; 0.16 s planar3), most of it the batched Jacobian.
    """
    lengths, n, extent_m = _check(arm, which, branch, n, extent_m)
    xs = np.linspace(-extent_m, extent_m, n)
    gx, gy = np.meshgrid(xs, xs, indexing="xy")
    q, mask = planar_poses(arm, gx, gy, branch, theta3_rad=theta3_rad)
    values = metric_map(arm, q, which)
    fill = FILL[which]
    values = np.where(mask, values, fill)
    t3 = None
    if arm.dof == 3:
        t3 = float(arm.home[2] if theta3_rad is None else theta3_rad)
    for a in (xs, values, mask, q):
        a.setflags(write=False)
    return MetricMap(arm=arm.name, which=which, branch=branch, xs_m=xs, ys_m=xs, values=values,
                     mask=mask, q_rad=q, fill=fill, singular_radii_m=singular_radii(arm),
                     theta3_rad=t3)
