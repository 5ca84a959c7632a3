"""One entry point for every solver: analytic closed forms or numeric iteration.

>>> import numpy as np
>>> from playground.kinematics.arm import get_arm
>>> r = solve(get_arm("planar2"), [0.212028, 0.244889], solver="analytic", branch="down")
>>> r.status.value, np.round(np.degrees(r.q), 3).tolist()
('converged', [30.0, 45.0])
"""

from __future__ import annotations

from dataclasses import replace
from functools import cache

import numpy as np

from .analytic import _closed_rows, _records
from .arm import Arm
from .errors import InvalidInput
from .fk import check_q
from .kernel import arm_data, compiled
from .numeric import (
    IKResult,
    NullSpaceObjective,
    SolverOptions,
    Status,
    _keep_in_limits_one,
    check_target,
    closest_target,
    solve_numeric,
    tool_error,
    with_options,
)
from .select import _matches, choose, pick_nearest

ALL_SOLVERS = ("analytic", "pinv", "dls", "adaptive")
ANALYTIC_ARMS = ("planar2", "desk3", "arm6")
DEFAULT_SOLVER = "adaptive"
BRANCH_CHOICES = ("nearest", "up", "down", "all")


def default_options(solver: str = DEFAULT_SOLVER, **changes) -> SolverOptions:
    """The playground's tuned options: the textbook iteration plus a 0.5 rad step cap (a trust
    region against wild Newton steps) and 8 nearest-seed restarts for cold starts.
    ``SolverOptions()`` itself is the plain textbook method (no cap, no restarts)."""
    base = _defaults(solver)
    return replace(base, **changes) if changes else base


@cache
def _defaults(solver: str) -> SolverOptions:
    return SolverOptions(solver=solver, max_step_rad=0.5, restarts=8)  # frozen: safe to share


def solve(arm: Arm, position, rotation=None, *, solver: str = DEFAULT_SOLVER, q0=None,
          branch: str = "nearest", options: SolverOptions | None = None,
          objective: NullSpaceObjective | None = None, history: bool = False) -> IKResult:
    """Solve a target with ``solver`` (``analytic``, ``pinv``, ``dls`` or ``adaptive``).

    ``branch`` applies to analytic solves: ``nearest`` (to ``q0``), a branch name, or ``all``
    (every solution listed in the result; ``q`` is the nearest one). Numeric solves start
    from ``q0`` (the home pose by default) and end where that leads, so for them only
    ``nearest`` is accepted.
    """
    if solver not in ALL_SOLVERS:
        raise InvalidInput(f"unknown solver {solver!r}; expected one of {', '.join(ALL_SOLVERS)}")
    if solver != "analytic":
        if branch != "nearest":
            raise InvalidInput(f"branch {branch!r} needs the analytic solver; {solver} follows "
                               f"its start pose (q0, --from), so its only branch is 'nearest'")
        opts = options or default_options(solver)
        if opts.solver != solver:
            opts = with_options(opts, solver=solver)
        return solve_numeric(arm, position, rotation, q0=q0, options=opts,
                             objective=objective, history=history)
    return solve_analytic(arm, position, rotation, q0=q0, branch=branch)


def solve_analytic(arm: Arm, position, rotation=None, *, q0=None,
                   branch: str = "nearest") -> IKResult:
    """Closed-form solve (planar2, desk3, arm6); out-of-reach targets get the closest pose."""
    if arm.name not in ANALYTIC_ARMS:
        raise InvalidInput(f"{arm.name} has no closed-form solver; arms with one: "
                           f"{', '.join(ANALYTIC_ARMS)} (use pinv, dls or adaptive)")
    p, R, _ = check_target(arm, position, rotation)
    if p.ndim != 1 or (R is not None and R.shape != (3, 3)):
        raise InvalidInput(f"the closed form solves one target: a position of "
                           f"{arm.position_dim} coordinates [m]"
                           + (" and one 3x3 rotation" if R is not None else "")
                           + f", got shape {p.shape}"
                           + (f" and {R.shape}" if R is not None else ""))
    if arm.name == "arm6" and R is None:
        raise InvalidInput("arm6's closed form needs a full pose: give an orientation "
                           "(--rpy R P Y), or use a numeric solver for a position target")
    current = arm.home if q0 is None else check_q(arm, q0)
    if current.ndim != 1:
        raise InvalidInput(f"q0 must be one pose of {arm.dof} angles, got shape {current.shape}")
    # Into range first, as a numeric start is: full-turn joints wrap (400° on a ±180° joint is
    # 40°), the others clamp. Choosing "nearest" to an angle turns away would pick at random.
    current = np.array(_keep_in_limits_one(arm, current.tolist()))
    stand_in, miss_msg = closest_target(arm, p, R)
    # The stand-in lies on the reach shell (within REACH_TOL_M), so it always has solutions.
    # Where a joint is undetermined (yaw on the axis, a straight wrist), keep the current one.
    # Checked above (and the stand-in is in reach): the closed form itself, unchecked again.
    names, qs = _closed_rows(arm, stand_in, R, current)
    # One compiled call: into the limits (analytic.shift_into_limits), then each solution's
    # whole-turn copy nearest the current pose and whether it is within the limits.
    a = arm_data(arm)
    rows, within = np.empty(qs.shape), np.empty(len(qs), dtype=bool)
    reps, inside = np.empty(qs.shape), np.empty(len(qs), dtype=bool)
    compiled().closed.shift_and_pick(qs, a.lo, a.hi, 1e-9, current, rows, within, reps, inside)
    solutions = _records(names, rows, within)
    prefer = "nearest" if branch == "all" else branch
    if prefer != "nearest" and not any(_matches(name, prefer) for name in names):
        choose(arm, solutions, current=current, prefer=prefer)   # raises: an unknown branch
    chosen, q = pick_nearest(names, reps, inside.tolist(), current, prefer)
    if chosen is None:
        # No solution within the limits: keep the nearest one for display, say so.
        q = min(solutions, key=lambda s: float(np.linalg.norm(s.q - current))).q \
            if solutions else current.copy()
        status = Status.UNREACHABLE if miss_msg else Status.JOINT_LIMITS
        msg = miss_msg or (f"no {'' if prefer == 'nearest' else prefer + ' '}solution of "
                           f"{arm.name} is within the joint limits")
        return _result(arm, q, p, R, status, msg, solutions, None)
    status = Status.UNREACHABLE if miss_msg else Status.CONVERGED
    msg = miss_msg or f"{len(solutions)} solutions; chose {chosen}"
    return _result(arm, q, p, R, status, msg, solutions, chosen)


def _result(arm, q, p, R, status, msg, solutions, branch) -> IKResult:
    err_p, err_o = tool_error(arm, q, p, R)
    return IKResult(status=status, q=np.asarray(q, dtype=float), iterations=0, error_m=err_p,
                    error_rad=err_o, message=msg, solver="analytic",
                    solutions=tuple(solutions), branch=branch, target_m=p)
