"""Using a redundant arm's spare freedom while its tool stays put.

A null-space objective ``h(q)`` (see :class:`~playground.kinematics.numeric.NullSpaceObjective`)
is climbed by ``Δq = (I − J⁺J) · gain · ∇h``: to first order the tool does not move. Each
step here is followed by pseudoinverse corrections that pull the tool back onto the point it
started from, so repeated steps don't accumulate the second-order drift.

>>> import numpy as np
>>> from playground.kinematics.arm import get_arm
>>> from playground.kinematics.numeric import NullSpaceObjective
>>> arm = get_arm("planar3")
>>> obj = NullSpaceObjective("limits", gain=1.0)
>>> q, moved = objective_step(arm, np.radians([100.0, 150.0, 160.0]), obj)
>>> bool(obj.value(arm, q) > obj.value(arm, np.radians([100.0, 150.0, 160.0])))
True
"""

from __future__ import annotations

import numpy as np

from .arm import Arm
from .fk import check_q, fk_position
from .jacobian import position_jacobian
from .numeric import NullSpaceObjective, _keep_in_limits, hold_tip, null_space_projector


def objective_step(arm: Arm, q, objective: NullSpaceObjective,
                   max_step_rad: float = 0.02) -> tuple[np.ndarray, float]:
    """One null-space step up ``objective`` with the tool held in place.

    Returns ``(q_new, |Δq|)``; ``|Δq|`` near zero means the objective is at a (constrained)
    optimum. The step is ``N · gain · ∇h`` clipped to ``max_step_rad`` [rad].
    """
    q = check_q(arm, q)
    tip = fk_position(arm, q)
    N = null_space_projector(position_jacobian(arm, q))
    dq = N @ (objective.gain * objective.gradient(arm, q))
    norm = float(np.linalg.norm(dq))
    if norm > max_step_rad:
        dq *= max_step_rad / norm
    q_new = hold_tip(arm, _keep_in_limits(arm, q + dq), tip)
    return q_new, min(norm, max_step_rad)


OBJECTIVE_REL_TOL = 1e-4
"""A climb has settled once even a full-length step could gain less than this fraction of
``|h|`` (to first order): the projected gradient is then what is left at the optimum."""


def objective_climb(arm: Arm, q, objective: NullSpaceObjective, steps: int,
                    max_step_rad: float = 0.02) -> tuple[np.ndarray, bool]:
    """Up to ``steps`` steps of :func:`objective_step`; returns ``(q, settled)``. A settled
    climb returns the pose it settled at (the step that found it settled is not taken).

    Settled means at a (constrained) optimum: a full ``max_step_rad`` step along the
    projected gradient ``g = N ∇h`` would gain ``|g| · max_step_rad ≤ OBJECTIVE_REL_TOL ·
    max(|h|, 10⁻³)``, or a step no longer improves ``h`` (a kink of the obstacle distance,
    where the nearest link changes, would otherwise dither). The test is on ``|g|``, not on
    the gain a step achieved: with a small gain each step gains little long before the top,
    and a rule on the achieved gain stopped climbs of w that had 2 % left, some before the
    first step.
    """
    q = check_q(arm, q)
    if objective.gain == 0.0:
        return q, True
    h = float(objective.value(arm, q))
    for _ in range(steps):
        q_new, moved = objective_step(arm, q, objective, max_step_rad)
        slope = moved / abs(objective.gain)   # |g| at q: exact below the cap, a bound at it
        if moved < max_step_rad and slope * max_step_rad <= OBJECTIVE_REL_TOL * max(abs(h),
                                                                                     1e-3):
            return q, True
        h_new = float(objective.value(arm, q_new))
        if h_new <= h:
            return q, True
        q, h = q_new, h_new
    return q, False
