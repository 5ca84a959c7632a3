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

    Where no copy is within the joint's limits, the angle closest to ``near`` is kept (and the
    caller's limit check will reject the solution).
    """
    two_pi = 2 * math.pi
    out = []
    for qi, ni, lo, hi in zip(np.asarray(q, dtype=float).tolist(),
                              np.asarray(near, dtype=float).tolist(),
                              arm.lower_rad.tolist(), arm.upper_rad.tolist()):
        base = qi + two_pi * round((ni - qi) / two_pi)
        options = [base + two_pi * k for k in (-2, -1, 0, 1, 2)]
        inside = [v for v in options if lo - 1e-9 <= v <= hi + 1e-9]
        out.append(min(inside or options, key=lambda v: abs(v - ni)))
    return np.array(out)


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
    feasible = []
    for s in solutions:
        q = nearest_representative(arm, s.q, current)
        if arm.within_limits(q):
            feasible.append((s, q))
    if prefer != "nearest":
        feasible = [(s, q) for s, q in feasible if _matches(s.branch, prefer)]
    if not feasible:
        return None
    s, q = min(feasible, key=lambda sq: joint_distance(sq[1], current))
    return Candidate(s.branch, q)


def _matches(branch: str, prefer: str) -> bool:
    """``prefer`` names the branch or one of its dash-separated parts (``up`` ⊂ ``front-up``)."""
    return branch == prefer or prefer in branch.split("-")
