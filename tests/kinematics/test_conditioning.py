"""The compiled single-pose conditioning (``metrics()``'s path) against numpy's and LAPACK's.

Tolerances from the math: both paths are backward stable, so each computes the σ of some
``J + E`` with ``‖E‖ ≤ c·ε·‖J‖`` (c a small multiple of the size; the two Jacobians also
differ by a few ulps of FK). Hence, with ``δ = 16·max(m, n)·ε·σ1``:
σ_i agree within δ (Weyl), left singular vectors within ``√2·δ / gap_i`` (Wedin's sin θ
theorem, ``gap_i`` the distance from σ_i to the other σ), ``det J`` within
``n·δ·σ1^(n−1)`` (its gradient is the adjugate, ``‖adj J‖ ≤ σ1^(n−1)``).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from playground.kinematics.arm import PRESETS, Arm, Joint, Reach, get_arm, translation
from playground.kinematics.metrics import conditioning_numpy, conditioning_one, metrics

EPS = float(np.finfo(float).eps)


def two_joint_xyz_arm() -> Arm:
    """Fewer joints than position rows: U is 3×3 but only two σ exist (numpy's path)."""
    joints = (Joint("yaw", translation(0, 0, 0.1), (0.0, 0.0, 1.0), -3.0, 3.0),
              Joint("pitch", translation(0.2), (0.0, 1.0, 0.0), -3.0, 3.0))
    return Arm(name="yaw-pitch", description="test chain", joints=joints,
               tool=translation(0.15), task="xyz", home_rad=(0.0, 0.5), link_lengths_m=(0.2,),
               reach=Reach((0, 0, 0.1), 0.0, 0.35))


def poses(arm, count, seed):
    qs = list(np.random.default_rng(seed).uniform(arm.lower_rad, arm.upper_rad,
                                                  (count, arm.dof)))
    return qs + [np.zeros(arm.dof)]   # every preset is singular or near it at zero


def assert_same_conditioning(fast, ref, n):
    sigma, psig, u, det = fast
    r_sigma, r_psig, r_u, r_det = ref
    for got, want in ((sigma, r_sigma), (psig, r_psig)):
        assert got.shape == want.shape
        delta = 16 * max(len(want), n, u.shape[0]) * EPS * want[0]
        np.testing.assert_allclose(got, want, rtol=0, atol=delta)
    assert np.all(np.diff(sigma) <= 0) and np.all(np.diff(psig) <= 0)
    np.testing.assert_allclose(u.T @ u, np.eye(u.shape[0]), rtol=0, atol=1e-13)
    delta = 16 * max(u.shape[0], n) * EPS * r_psig[0]
    for i in range(u.shape[0]):
        gap = min(abs(r_psig[i] - r_psig[j]) for j in range(len(r_psig)) if j != i)
        if gap <= 1e3 * delta:
            continue   # the direction is not determined by J to better than ~1e-3
        sign = 1.0 if u[:, i] @ r_u[:, i] >= 0 else -1.0
        assert np.linalg.norm(u[:, i] - sign * r_u[:, i]) <= math.sqrt(2) * delta / gap
    if r_det is None:
        assert det is None
    else:
        s1 = r_sigma[0]
        assert abs(det - r_det) <= n * 16 * n * EPS * s1 * s1 ** (n - 1)


@pytest.mark.parametrize("name", list(PRESETS))
@pytest.mark.parametrize("task", [None, "pose", "xyz"])
def test_the_compiled_path_equals_numpys_on_random_poses(name, task):
    arm = get_arm(name)
    pose = (task or arm.task) == "pose"
    for q in poses(arm, 200, 1501):
        assert_same_conditioning(conditioning_one(arm, q, pose), conditioning_numpy(arm, q, pose),
                                 arm.dof)


@pytest.mark.parametrize("name", list(PRESETS))
def test_metrics_reads_the_same_from_either_path(name):
    """κ, w and the gear ratios are functions of σ: the compiled path's readout is the numpy
    path's within the relative error σ carries (δ/σ_min)."""
    arm = get_arm(name)
    for q in poses(arm, 100, 1502):
        m = metrics(arm, q)
        sigma, psig, _, _ = conditioning_numpy(arm, q, arm.task == "pose")
        delta = 16 * 6 * EPS * sigma[0]
        rel = delta / sigma[-1] if sigma[-1] > 0 else math.inf
        if rel < 1e-6:   # well away from the singular rule's threshold
            assert m.condition == pytest.approx(sigma[0] / sigma[-1], rel=4 * rel)
            assert m.manipulability == pytest.approx(np.prod(sigma), rel=4 * len(sigma) * rel)
        prel = 16 * 6 * EPS * psig[0] / psig[-1] if psig[-1] > 0 else math.inf
        if prel < 1e-6:
            assert m.deg_per_mm_worst == pytest.approx(math.degrees(1e-3 / psig[-1]),
                                                       rel=4 * prel)


def test_fewer_joints_than_position_rows_take_numpys_path():
    arm = two_joint_xyz_arm()
    for q in poses(arm, 20, 1503):
        m = metrics(arm, q)
        sigma, psig, u, det = conditioning_numpy(arm, q, False)
        np.testing.assert_array_equal(m.position_sigma, psig)
        np.testing.assert_array_equal(m.ellipsoid_axes, u)
        assert m.ellipsoid_axes.shape == (3, 3) and m.det is None
        assert math.isinf(m.deg_per_mm_worst)   # a direction no joint motion reaches


def test_determinant_by_pivoting_is_exact_on_permutations_and_zero_when_singular():
    from playground.kinematics.kernel import compiled

    det = compiled().conditioning.det
    P = np.eye(4)[[2, 0, 3, 1]]                    # one odd cycle of length 4: det = −1
    assert det(P) == -1.0
    D = np.diag([2.0, -3.0, 0.5])
    assert det(D[[1, 0, 2]]) == 3.0                # 2·(−3)·0.5, one swap
    S = np.array([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 1.0, 1.0]])
    assert det(S) == 0.0                           # row 2 = 2·row 1: eliminated exactly
    A = np.random.default_rng(1504).normal(size=(6, 6))
    assert det(A) == pytest.approx(np.linalg.det(A), rel=1e-12)
