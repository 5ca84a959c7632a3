"""Null-space objective climbs: they hold the tool, improve the objective, and settle at its top."""

from __future__ import annotations

import numpy as np
import pytest

from playground.kinematics.arm import get_arm
from playground.kinematics.fk import fk_position
from playground.kinematics.numeric import NullSpaceObjective, self_motion
from playground.kinematics.redundancy import OBJECTIVE_REL_TOL, objective_climb

PLANAR3 = get_arm("planar3")
LESSON6_Q = np.radians([-7.5005, 67.2642, 15.0619])   # the article's null-space answer
OBSTACLE_M = (0.1, 0.1)


def climb_until_settled(q, objective, calls=400):
    for _ in range(calls):
        q, settled = objective_climb(PLANAR3, q, objective, 8)
        if settled:
            return q
    pytest.fail(f"{objective.kind} did not settle in {calls * 8} steps")


def uphill_top(q, objective, step_rad=0.002):
    """The best h along the self-motion curve through q, walking uphill from q until h falls:
    the local maximum a gradient climb in the one-dimensional null space must reach."""
    h0 = float(objective.value(PLANAR3, q))
    best = h0
    for sign in (1.0, -1.0):
        p, h = q, h0
        for _ in range(3000):
            p, _ = self_motion(PLANAR3, p, sign * step_rad)
            h_next = float(objective.value(PLANAR3, p))
            if h_next <= h:
                break
            h = h_next
        best = max(best, h)
    return best


# The lesson's pose, and random ones: at gain 0.5 the old rule (stop once a step gained less
# than 0.01 %) stopped 1 % below the top from the lesson's pose, and before the first step
# from some of these.
STARTS = [LESSON6_Q] + list(PLANAR3.random_q(np.random.default_rng(0), 6))


@pytest.mark.parametrize("gain", [0.5, 2.0])
@pytest.mark.parametrize("kind", ["manipulability", "limits", "obstacle"])
@pytest.mark.parametrize("start", range(len(STARTS)))
def test_a_climb_settles_at_the_top_of_its_objective(kind, gain, start):
    q0 = STARTS[start]
    objective = NullSpaceObjective(kind, gain=gain, obstacle_m=OBSTACLE_M)
    tip = fk_position(PLANAR3, q0)
    q = climb_until_settled(q0, objective)
    assert np.linalg.norm(fk_position(PLANAR3, q) - tip) < 1e-6   # hold_tip's tolerance
    assert PLANAR3.within_limits(q)
    h, h0 = float(objective.value(PLANAR3, q)), float(objective.value(PLANAR3, q0))
    top = uphill_top(q0, objective)
    assert h >= h0
    # Settled means |∇h along the null space| · 0.02 rad ≤ 10⁻⁴ |h|. Along the curve a smooth
    # top is h* − c s²/2 with |∇h| = c|s|, so what is left is (∇h)²/(2c); this bound holds
    # for curvatures c ≥ 0.05 |h| per rad², far flatter than any of these tops. The walk
    # that finds the top errs by c · (0.002 rad)²/2 itself.
    slack = (OBJECTIVE_REL_TOL * max(abs(h), 1e-3) / 0.02) ** 2 / (2 * 0.05 * abs(h)) \
        + 0.5 * 0.002**2 * abs(h)
    if kind == "obstacle":
        slack += 1e-4   # the link distance has kinks where the nearest link changes
    assert h >= top - slack, (h, top, h - top)


def test_a_settled_climb_stays_put():
    objective = NullSpaceObjective("manipulability", gain=0.5)
    q = climb_until_settled(LESSON6_Q, objective)
    again, settled = objective_climb(PLANAR3, q, objective, 8)
    assert settled
    np.testing.assert_array_equal(again, q)


def test_zero_gain_settles_at_once():
    q, settled = objective_climb(PLANAR3, LESSON6_Q, NullSpaceObjective("limits", gain=0.0), 8)
    assert settled
    np.testing.assert_array_equal(q, LESSON6_Q)
