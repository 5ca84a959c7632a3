"""Targets of a numeric solve: checked, reach-checked (a stand-in on the reach shell when out of
reach), and the tool's error to one."""

from __future__ import annotations

import math

import numpy as np

from .arm import Arm
from .errors import InvalidInput
from .fk import check_finite
from .kernel import arm_pack, compiled
from .workspace import reach_of, unreachable_message, wrist_reach_of


def check_target(arm: Arm, position, rotation, *,
                 proper: bool = True) -> tuple[np.ndarray, np.ndarray | None, str]:
    """``(position, rotation or None, task)`` as float arrays, checked: finite, the shapes
    the arm takes, and (unless ``proper`` is False: the caller checks it) the rotation
    proper, ``|RRᵀ − I| ≤ 1e-6`` and ``det R ≥ 0``."""
    pd = arm.position_dim
    p = check_finite("target", position, f"{pd} coordinates in m for {arm.name}")
    if p.shape[-1:] != (pd,) or p.ndim > 2:
        raise InvalidInput(f"{arm.name} takes targets of {pd} coordinates (m); got shape "
                           f"{p.shape}")
    if rotation is None:
        return p, None, ("xy" if pd == 2 else "xyz")
    if arm.task != "pose":
        raise InvalidInput(f"{arm.name} solves position targets only; an orientation was given")
    R = check_finite("target rotation", rotation, "a 3x3 rotation matrix")
    if R.shape[-2:] != (3, 3):
        raise InvalidInput(f"target rotation must be 3x3, got shape {R.shape}")
    if not proper:
        return p, R, "pose"
    if R.ndim == 2:   # one rotation, compiled: numpy's per-call cost would dominate
        orth, det = compiled().chain.rotation_figures(np.ascontiguousarray(R))
        bad = not (orth <= 1e-6 and det >= 0)
    else:
        orth = np.abs(R @ np.swapaxes(R, -1, -2) - np.eye(3)).max()
        det = np.linalg.det(R)
        bad = not (orth <= 1e-6 and np.all(det >= 0))
    if bad:
        raise InvalidInput(f"target rotation is not a proper rotation matrix "
                           f"(|RRᵀ − I| = {orth:.2g}, det = {det})")
    return p, R, "pose"


def closest_target(arm: Arm, p: np.ndarray, R: np.ndarray | None):
    """The reach check, and a reachable stand-in target on the shell when the target is not."""
    if p.ndim == 1 and _surely_within(arm.reach if R is None else (arm.wrist_reach or arm.reach),
                                      p.tolist() if R is None else _wrist_center(arm, p, R)):
        return p, None
    if R is None:
        check = reach_of(arm, p)
        if check.reachable:
            return p, None
        return check.closest_m, unreachable_message(arm, p, check)
    d6 = arm.tool[:3, 3]
    wc = p - R @ d6
    check = wrist_reach_of(arm, wc)
    if check.reachable:
        return p, None
    msg = unreachable_message(arm, wc, check, what="wrist center")
    return check.closest_m + R @ d6, msg


def _wrist_center(arm: Arm, p: np.ndarray, R: np.ndarray) -> list:
    """``p − R · d_tool`` in floats, ``d_tool`` the tool's offset from the last joint."""
    d0, d1, d2 = arm.tool[:3, 3].tolist()
    return [pi - (a * d0 + b * d1 + c * d2) for pi, (a, b, c) in zip(p.tolist(), R.tolist())]


def _surely_within(shell, point: list) -> bool:
    """The reach shell's test for a point well inside it, in floats (the common case of every
    solve; anything near or past a radius takes :func:`reach_of`'s full treatment)."""
    d = math.hypot(*[a - b for a, b in zip(point, shell.center_m)])
    return shell.inner_m + 1e-6 < d < shell.outer_m - 1e-6


def tool_error(arm: Arm, q: np.ndarray, p: np.ndarray, R: np.ndarray | None) -> tuple:
    """(‖p − p(q)‖ [m], rotation error [rad] or 0) of one configuration, by one compiled
    call; the norm by ``math.hypot`` (it scales: no overflow for absurdly far targets),
    saturating at the largest float as ``workspace.safe_norm`` does."""
    pack, _ = arm_pack(arm)
    p = np.asarray(p, dtype=float)
    d0, d1, d2, angle = compiled().loop.tool_offsets(
        pack, np.ascontiguousarray(q, dtype=float), R is not None,
        p if p.flags.c_contiguous else np.ascontiguousarray(p),
        _EYE if R is None else np.ascontiguousarray(R, dtype=float))
    err_p = math.hypot(d0, d1) if arm.position_dim == 2 else math.hypot(d0, d1, d2)
    return min(err_p, _FLOAT_MAX), (0.0 if R is None else angle)


_EYE = np.eye(3)
_FLOAT_MAX = float(np.finfo(float).max)
