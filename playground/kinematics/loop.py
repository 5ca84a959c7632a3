"""The numeric solve, single target and batched: validation, the reach check and the result
types around the compiled solve loop (:mod:`playground.kinematics.kernel.loop`), which
iterates the damped step until converged, stalled, held at a limit or capped, and restarts
from seed poses. A batch is a loop over the same compiled single solve.
"""

from __future__ import annotations

import math
import threading

import numpy as np

from .arm import Arm
from .errors import InvalidInput
from .fk import check_q
from .kernel import arm_data, arm_pack, compiled, seed_data
from .nullspace import NullSpaceObjective
from .options import SolverOptions, Status
from .results import BatchResult, IKResult, Iterate
from .targets import check_target, closest_target, tool_error

_NO_ROTATION = np.eye(3)
_OBJECTIVE_KINDS = {kind: i for i, kind in enumerate(NullSpaceObjective.KINDS)}
_NO_OBJECTIVE = np.array([-1.0, 0.0, 0.0, 0.0, 0.0])   # (kind, gain, point): none
_BUFFERS = threading.local()


def _history_buffers(arm: Arm, S: int, K: int, m: int) -> tuple:
    """Buffers for ``S`` starts of up to ``K`` iterates, kept per thread and reused (the
    history is copied out of them before the solve returns)."""
    key = (id(arm), S, K, m)
    cached = getattr(_BUFFERS, "hit", None)
    if cached is None or cached[0] != key:
        n = arm.dof
        cached = (key, (np.empty((S, K, n)), np.empty((S, K, 4)), np.empty((S, K, m, n))))
        _BUFFERS.hit = cached
    return cached[1]


def _solve_compiled(arm: Arm, p_goal, R, q_start, opts: SolverOptions, objective, record,
                    checked: bool = True):
    """The compiled solve with restarts; ``(q, converged, within the limits, iterations,
    err_p, err_o, why, starts, history, crawl)``, ``crawl`` = (σ_min, error ratio,
    iterations it would need) of a best start that ended crawling, else None. Unless
    ``checked``, the kernel first checks the rotation and the reach itself, and None means
    it left the target to :func:`check_target` and :func:`closest_target`."""
    k = compiled().loop
    pack, seeds = arm_pack(arm)
    pose = R is not None
    n, m = arm.dof, (3 if pose else 0) + (2 if arm.task == "xy" else 3)
    if objective is not None and n > m:
        ob = np.asarray(objective.obstacle_m, dtype=float)
        obj = np.zeros(5)
        obj[0], obj[1] = _OBJECTIVE_KINDS[objective.kind], float(objective.gain)
        obj[2: 2 + ob.shape[-1]] = ob
    else:
        obj = _NO_OBJECTIVE
    of, oi = opts.packed
    if record:
        hq, hf, hJ = _history_buffers(arm, opts.restarts + 1, opts.max_iter + 1, m)
    else:   # never written: the compiled loop records nothing
        hq, hf, hJ = arm_data(arm).no_history[m]
    flags = (k.POSE if pose else 0) | (k.RECORD if record else 0) | (k.CHECKED if checked else 0)
    q = np.empty(n)
    (code, within, conv, total, err_p, err_o, why, tried, best, last, c_sigma, c_ratio,
     c_need) = k.solve_one(
        pack, seeds, flags, p_goal if p_goal.flags.c_contiguous else np.ascontiguousarray(p_goal),
        _NO_ROTATION if R is None else np.ascontiguousarray(R, dtype=float),
        q_start if q_start.flags.c_contiguous else np.ascontiguousarray(q_start),
        of, oi, obj, hq, hf, hJ, q)
    if code != k.SOLVED:
        return None
    hist = []
    if record:
        qs = hq[best, : last + 1].copy()
        figures = hf[best, : last + 1].tolist()
        jacobians = hJ[best, : last + 1].tolist()
        hist = [Iterate(qs[i], *figures[i], jacobians[i]) for i in range(last + 1)]
    crawled = None
    if why == k.CRAWLING:
        crawled = (c_sigma, c_ratio, int(last + math.ceil(c_need)))
    return q, conv, within, total, err_p, err_o, k.WHY[why], tried, hist, crawled


def crawl_message(lam: float, sigma_min: float, need: int) -> str:
    """What to say when fixed-λ DLS stopped in its linear crawl (error ratio λ²/(σ² + λ²))."""
    much = "≪" if sigma_min < 0.1 * lam else "<"
    return (f"DLS with λ = {lam:g} crawls here: σ_min = {sigma_min:.2g} {much} λ; it would "
            f"need ~{float(f'{need:.2g}'):,.0f} iterations; try adaptive or a smaller λ")


def _finish(arm: Arm, q, converged, err_p, err_o, iters, opts, stand_in_msg,
            why: str, starts: int = 1, crawl=None, within: bool | None = None) -> tuple:
    """(status, message). ``iters`` is the total over all ``starts``; ``why`` says how the
    attempt whose ``q`` is reported (the best one) ended: converged, cap, stalled, pinned or
    crawling (then ``crawl`` = (σ_min, error ratio, iterations it would need)). ``within``:
    whether ``q`` is within the limits, if known."""
    if stand_in_msg is not None:
        return Status.UNREACHABLE, stand_in_msg
    if converged and (arm.within_limits_one(q.tolist()) if within is None else within):
        return Status.CONVERGED, (f"converged in {_iterations(iters)}, error "
                                  f"{err_p * 1000:.3g} mm" + (f", {math.degrees(err_o):.3g}°"
                                                             if err_o else ""))
    at_limit = any(abs(v - a) < 1e-9 or abs(v - b) < 1e-9
                   for v, a, b in zip(q.tolist(), arm.lower_floats_rad, arm.upper_floats_rad))
    cap = f"hit the cap of {opts.max_iter} iteration" + ("s" if opts.max_iter != 1 else "")
    how = {"cap": cap, "pinned": "was held"}.get(why, "stopped improving")
    if at_limit:
        how += " against a joint limit"
    if starts > 1:    # the count is over every start, the ending the best start's own
        how = f"{opts.solver}: the best of {starts} starts {how} ({_iterations(iters)} in all)"
    else:
        how = f"{opts.solver} {how}" + ("" if why == "cap" else f" after {_iterations(iters)}")
    err_text = f"{err_p * 1000:.3g} mm" + (f" and {math.degrees(err_o):.3g}°" if err_o else "")
    if why == "crawling" and not at_limit:
        where = f" (the best of {starts} starts)" if starts > 1 else ""
        return Status.CRAWLING, (f"{crawl_message(opts.lam, crawl[0], crawl[2])}{where}; "
                                 f"stopped after {_iterations(iters)}, error {err_text}")
    if at_limit:
        return Status.JOINT_LIMITS, f"{how}; error {err_text}"
    return Status.NOT_CONVERGED, (f"{how}; error {err_text} (tolerance "
                                  f"{opts.tol_m * 1000:.3g} mm)")


def _iterations(n: int) -> str:
    """``1 iteration``, ``7 iterations``."""
    return f"{n} iteration" + ("" if n == 1 else "s")


def solve_numeric(arm: Arm, position, rotation=None, q0=None,
                  options: SolverOptions | None = None,
                  objective: NullSpaceObjective | None = None,
                  history: bool = False) -> IKResult:
    """Solve one target numerically from ``q0`` (the arm's home pose by default).

    Args:
        position: tool position [m]: 2 coordinates for planar arms, 3 otherwise.
        rotation: optional 3x3 tool orientation (pose targets, arm6).
        q0: the starting pose [rad] — the current pose, for interactive use.
        objective: optional null-space objective (redundant arms).
        history: record every iterate in ``IKResult.history``.

    An unreachable target is solved toward the closest reachable point and reported as
    ``unreachable`` with the miss distance in the message.
    """
    opts = options or SolverOptions()
    p, R, _ = check_target(arm, position, rotation, proper=False)   # the kernel checks R
    if p.ndim != 1:
        raise InvalidInput(f"solve_numeric takes one target; got shape {p.shape} "
                           f"(use solve_numeric_batch)")
    if R is not None and R.ndim != 2:
        raise InvalidInput(f"solve_numeric takes one target: one rotation of shape (3, 3), "
                           f"got {R.shape} (use solve_numeric_batch)")
    q_start = arm.home if q0 is None else check_q(arm, q0)
    if q_start.ndim != 1:
        raise InvalidInput(f"q0 must be one pose of {arm.dof} angles, got shape {q_start.shape}")
    stand_in = None
    solved = _solve_compiled(arm, p, R, q_start, opts, objective, history, checked=False)
    if solved is None:   # an improper rotation (raised here) or a target near the shell
        check_target(arm, position, rotation)
        p_goal, stand_in = closest_target(arm, p, R)
        solved = _solve_compiled(arm, p_goal, R, q_start, opts, objective, history)
    q, converged, within, total, err_p, err_o, why, tried, hist, crawl = solved
    if stand_in is not None:
        # Report the error to the target the user asked for, not the stand-in.
        err_p, err_o = tool_error(arm, q, p, R)
    status, msg = _finish(arm, q, converged, err_p, err_o, total, opts, stand_in, why=why,
                          starts=tried, crawl=crawl, within=within)
    return IKResult(status=status, q=q, iterations=total, error_m=err_p, error_rad=err_o,
                    message=msg, solver=opts.solver,
                    history=tuple(hist) if history else None, target_m=p)


def solve_numeric_batch(arm: Arm, positions, rotations=None, q0=None,
                        options: SolverOptions | None = None) -> BatchResult:
    """Solve many reachable targets at once: the compiled single solve, target by target.

    ``positions`` (B, 2|3) [m], ``rotations`` (B, 3, 3) or None, ``q0`` (B, n) or (n,) [rad].
    Targets are not reach-checked here; call :func:`solve_numeric` for the full treatment.
    """
    opts = options or SolverOptions()
    p, R, _ = check_target(arm, positions, rotations)
    p = np.atleast_2d(p)
    B = p.shape[0]
    if R is not None:
        R = R[None] if R.ndim == 2 else R           # one rotation for one target
        if R.shape != (B, 3, 3):
            raise InvalidInput(f"{B} target(s) need {B} rotation(s) of shape (3, 3); got "
                               f"rotations of shape {R.shape}")
    q_start = arm.home if q0 is None else check_q(arm, q0)
    if q_start.ndim == 2 and q_start.shape[0] != B:
        raise InvalidInput(f"{B} target(s) need q0 of shape ({arm.dof},) or ({B}, {arm.dof}); "
                           f"got {q_start.shape}")
    q_start = np.ascontiguousarray(np.broadcast_to(q_start, (B, arm.dof)), dtype=float)
    k, d = compiled().loop, arm_data(arm)
    Rs = np.broadcast_to(_NO_ROTATION, (B, 3, 3)) if R is None else R
    q, ok = np.empty((B, arm.dof)), np.empty(B, dtype=bool)
    iters, err_p, err_o = np.empty(B, dtype=np.int64), np.empty(B), np.empty(B)
    of, oi = opts.packed
    k.solve_batch(d.origins, d.axes, d.tool, d.lo, d.hi, d.wrap, d.rows, R is not None,
                  np.ascontiguousarray(p, dtype=float), np.ascontiguousarray(Rs, dtype=float),
                  q_start, of, oi, *seed_data(arm), q, ok, iters, err_p, err_o)
    return BatchResult(q=q, converged=ok, iterations=iters, error_m=err_p, error_rad=err_o)
