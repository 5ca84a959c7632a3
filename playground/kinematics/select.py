"""Choosing among solutions: drop what the joints can't do, then the nearest, or a fixed branch.

The rules, in order: (1) discard solutions outside the joint limits; (2) among the rest take the
one closest to the current pose (so a dragged arm stays on its branch instead of flipping);
(3) or, when a fixed preference is asked for, take that branch.

>>> import numpy as np
>>> from playground.kinematics.arm import get_arm
>>> arm = get_arm("planar2")
>>> sols = [Candidate("down", np.radians([30, 45])), Candidate("up", np.radians([68.2, -45]))]
>>> choose(arm, sols, current=np.radians([60, -40])).branch
'up'
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from .arm import Arm
from .errors import InvalidInput


class HasBranch(Protocol):
    branch: str
    q: np.ndarray


@dataclass(frozen=True)
class Candidate:
    """A minimal solution record (analytic.Solution has the same two fields)."""

    branch: str
    q: np.ndarray


def nearest_representative(arm: Arm, q: np.ndarray, near: np.ndarray) -> np.ndarray:
    """Shift each angle by whole turns to the copy closest to ``near`` that is within limits.

    ``q`` is one pose ``(n,)`` or several ``(S, n)``. Where no copy is within a joint's limits,
    the copy closest to ``near`` is kept (and the caller's limit check rejects the solution).
    """
    q = np.asarray(q, dtype=float)
    near = np.asarray(near, dtype=float)
    if q.size <= _SMALL and near.ndim == 1:
        return _nearest_representative_small(arm, q, near)
    return _nearest_representative_batched(arm, q, near)


def _nearest_representative_batched(arm: Arm, q: np.ndarray, near: np.ndarray) -> np.ndarray:
    two_pi = 2 * math.pi
    base = q + two_pi * np.round((near - q) / two_pi)
    options = base[..., None] + two_pi * np.arange(-2, 3)           # (..., n, 5)
    inside = ((options >= arm.lower_rad[:, None] - 1e-9)
              & (options <= arm.upper_rad[:, None] + 1e-9))
    dist = np.abs(options - near[..., None])
    # Prefer copies inside the limits: push the others behind every inside copy.
    rank = np.where(inside, dist, dist + 1e9)
    pick = np.argmin(rank, axis=-1)
    return np.take_along_axis(options, pick[..., None], axis=-1)[..., 0]


_SMALL = 64  # up to this many angles (8 solutions of 6 joints), the compiled loop below


def _nearest_representative_small(arm: Arm, q: np.ndarray, near: np.ndarray) -> np.ndarray:
    """:func:`nearest_representative` for a few poses near one pose, compiled (numpy's
    per-call cost would dominate): the same candidates, in the same order."""
    from .kernel import arm_data, compiled

    a = arm_data(arm)
    qq = np.ascontiguousarray(np.atleast_2d(q), dtype=float)
    out = np.empty(qq.shape)
    compiled().closed.nearest_representative(qq, np.ascontiguousarray(near, dtype=float),
                                             a.lo, a.hi, out)
    return out if q.ndim == 2 else out[0]


def joint_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Euclidean distance between two poses in joint space [rad]."""
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b)))


def choose(arm: Arm, solutions: list[HasBranch], current: np.ndarray | None = None,
           prefer: str = "nearest") -> HasBranch | None:
    """The solution to use, or None when no solution respects the joint limits.

    Args:
        current: the arm's pose now [rad]; the home pose if None.
        prefer: ``"nearest"``, or a branch name (``"up"``, ``"down"``, ``"front-up"``, …).
    """
    current = arm.home if current is None else np.asarray(current, dtype=float)
    if prefer != "nearest" and solutions and not any(_matches(s.branch, prefer)
                                                     for s in solutions):
        names = sorted({s.branch for s in solutions})
        raise InvalidInput(f"unknown branch {prefer!r} for {arm.name}; expected nearest or "
                           f"one of {', '.join(names)}")
    if not solutions:
        return None
    qs = np.array([s.q for s in solutions])
    branch, q = choose_row(arm, qs, [s.branch for s in solutions], current, prefer)
    return None if branch is None else Candidate(branch, q)


def choose_row(arm: Arm, qs: np.ndarray, branches, current: np.ndarray,
               prefer: str = "nearest") -> tuple[str | None, np.ndarray | None]:
    """:func:`choose` over solutions given as rows ``qs`` (S, n) named by ``branches``:
    ``(branch, its nearest whole-turn copy)``, or ``(None, None)``; ``prefer`` as checked
    by :func:`choose`."""
    current = np.asarray(current, dtype=float)
    if qs.size <= _SMALL:   # compiled: the copies, and which are within the limits
        from .kernel import arm_data, compiled

        a = arm_data(arm)
        reps = np.empty(qs.shape)
        inside = np.empty(qs.shape[0], dtype=bool)
        compiled().closed.nearest_inside(np.ascontiguousarray(qs, dtype=float), current,
                                         a.lo, a.hi, reps, inside)
        inside = inside.tolist()
    else:
        reps = _nearest_representative_batched(arm, qs, current)
        inside = [arm.within_limits_one(rep) for rep in reps.tolist()]
    return pick_nearest(branches, reps, inside, current, prefer)


def pick_nearest(branches, reps: np.ndarray, inside: list, current: np.ndarray,
                 prefer: str = "nearest") -> tuple[str | None, np.ndarray | None]:
    """The last step of :func:`choose_row`: among the copies ``reps`` (S, n) that are
    ``inside`` the limits (and match ``prefer``), the one nearest ``current``."""
    # A few solutions of a few joints: plain floats (this runs on every interactive solve).
    cur = current.tolist()
    best, best_dist = None, math.inf
    for i, (name, rep) in enumerate(zip(branches, reps.tolist())):
        if not inside[i] or (prefer != "nearest" and not _matches(name, prefer)):
            continue
        dist = math.dist(rep, cur)
        if dist < best_dist:  # ties go to the first listed branch
            best, best_dist = i, dist
    return (None, None) if best is None else (branches[best], reps[best])


def _matches(branch: str, prefer: str) -> bool:
    """``prefer`` names the branch or one of its dash-separated parts (``up`` ⊂ ``front-up``)."""
    return branch == prefer or prefer in branch.split("-")
