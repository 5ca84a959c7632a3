"""The checks a numeric solve makes inside its one compiled call (``kernel/loop.py``'s
``solve_one``) against the Python layer's: the same targets pass, and the rest take the
Python layer's full treatment and its messages."""

from __future__ import annotations

import numpy as np
import pytest

from playground.kinematics.arm import PRESETS, get_arm
from playground.kinematics.errors import InvalidInput
from playground.kinematics.fk import fk_pose
from playground.kinematics.kernel import arm_pack, compiled
from playground.kinematics.rotations import rpy_to_matrix
from playground.kinematics.solve import solve
from playground.kinematics.targets import _surely_within, _wrist_center


@pytest.mark.parametrize("name", list(PRESETS))
def test_the_compiled_reach_test_is_the_python_one(name):
    """Points from the center out past the outer radius, along random directions, with
    radii a hair either side of each margin (1 µm inside each radius): both tests say
    the same, except within round-off of a margin, which neither side can tell apart."""
    arm = get_arm(name)
    pack, _ = arm_pack(arm)
    within = compiled().loop.surely_within
    rng = np.random.default_rng(1601)
    for pose in ([False, True] if arm.task == "pose" else [False]):
        shell = (arm.wrist_reach or arm.reach) if pose else arm.reach
        rows = 3 if pose else arm.position_dim
        center = np.array(shell.center_m[:rows])
        margins = [shell.inner_m + 1e-6, shell.outer_m - 1e-6]
        radii = list(rng.uniform(0, 1.2 * shell.outer_m, 200)) + [
            m + d for m in margins for d in (-1e-9, 1e-9)]
        for r in radii:
            u = rng.normal(size=rows)
            point = center + r * u / np.linalg.norm(u)
            R = rpy_to_matrix(*rng.uniform(-np.pi, np.pi, 3)) if pose else np.eye(3)
            # The target whose wrist center (pose) or position is that point.
            p = point + R @ arm.tool[:3, 3] if pose else point
            want = _surely_within(shell, _wrist_center(arm, p, R) if pose else p.tolist())
            assert within(pack, pose, np.ascontiguousarray(p), np.ascontiguousarray(R)) == want


@pytest.mark.parametrize("R", [np.diag([1.0, 1.0, -1.0]),          # a reflection, det −1
                               np.diag([1.0, 1.0, 1.0 + 1e-5]),     # not orthonormal
                               np.zeros((3, 3))])
def test_an_improper_rotation_is_refused_with_the_python_layers_message(R):
    arm = get_arm("arm6")
    p = fk_pose(arm, arm.home)[:3, 3]
    for solver in ("pinv", "dls", "adaptive"):
        with pytest.raises(InvalidInput, match="not a proper rotation matrix"):
            solve(arm, p, R, solver=solver)


def test_a_target_near_the_shell_is_solved_as_before():
    """1 µm inside, on and 1 mm outside planar2's outer radius: the compiled test leaves
    the first two to the full reach check (reachable, solved) and the last one too
    (unreachable, solved toward the closest point, its miss named)."""
    arm = get_arm("planar2")
    outer = arm.reach.outer_m
    u = np.array([np.cos(0.3), np.sin(0.3)])
    for r, status in ((outer - 5e-7, "converged"), (outer, "converged"),
                      (outer + 1e-3, "unreachable")):
        res = solve(arm, r * u)
        assert res.status.value == status, res.message
        if status == "unreachable":
            assert "1.0 mm beyond" in res.message
            # the miss, plus at most the solver's tolerance to the stand-in (1e-6 m)
            assert res.error_m == pytest.approx(1e-3, abs=1e-6)
