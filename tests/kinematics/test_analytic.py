"""Closed-form IK: the article's figures, round trips through FK, branch counts, and no NaN ever."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from playground.kinematics.analytic import (
    ARM6_BRANCHES,
    DESK3_BRANCHES,
    PLANAR2_BRANCHES,
    Solution,
    analytic_solutions,
    arm6_ik,
    closest_reachable_planar2,
    desk3_ik,
    planar2_ik,
    shift_into_limits,
)
from playground.kinematics.arm import ARM6_A3_M, ARM6_D4_M, get_arm
from playground.kinematics.errors import InvalidInput, UnreachableTarget
from playground.kinematics.fk import fk_pose, fk_position
from playground.kinematics.jacobian import full_jacobian, position_jacobian
from playground.kinematics.rotations import wxyz_to_matrix
from playground.kinematics.workspace import REACH_TOL_M, reach_of, wrist_reach_of

L1, L2 = 0.20, 0.15
ARTICLE_TARGET = (0.212028, 0.244889)
GAMMA = float(np.arctan2(ARM6_D4_M, ARM6_A3_M))   # arm6 forearm's built-in angle


def wrapped(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def in_half_open_pi(q) -> bool:
    return bool(np.all((q > -np.pi) & (q <= np.pi)))


def distinct_count(qs: np.ndarray, tol: float = 1e-6) -> int:
    reps: list[np.ndarray] = []
    for q in qs:
        if all(np.abs(wrapped(q - r)).max() > tol for r in reps):
            reps.append(q)
    return len(reps)


# --------------------------------------------------------------------------------------------
# planar2: the article's numbers
# --------------------------------------------------------------------------------------------

def test_article_figures():
    q_down, q_up, ok = planar2_ik(L1, L2, *ARTICLE_TARGET)
    assert ok
    # The article's target is FK(30°, 45°) rounded to 6 digits, i.e. off by up to 5e-7 m per
    # coordinate (|δp| ≤ 5e-7·√2 m). The angles then move by up to |δp| / σ_min, σ_min being the
    # smallest singular value of the position Jacobian there (0.0603 m/rad): 1.2e-5 rad = 6.7e-4°.
    # (So the solve gives 44.99988°, not 45° to 1e-4°: the rounding, not the solver.)
    sigma_min = np.linalg.svd(position_jacobian(get_arm("planar2"), np.radians([30.0, 45.0])),
                              compute_uv=False)[-1]
    tol_deg = np.degrees(5e-7 * np.sqrt(2) / sigma_min)
    assert 6e-4 < tol_deg < 7e-4
    beta = np.degrees(np.arctan2(L2 * np.sin(np.pi / 4), L1 + L2 * np.cos(np.pi / 4)))
    np.testing.assert_allclose(np.degrees(q_down), [30.0, 45.0], atol=tol_deg, rtol=0)
    np.testing.assert_allclose(np.degrees(q_up), [30.0 + 2 * beta, -45.0], atol=tol_deg, rtol=0)
    assert round(30.0 + 2 * beta, 4) == 68.2271
    # The article's printed output, to its four decimals.
    assert np.round(np.degrees(q_down), 4).tolist() == [30.0001, 44.9999]
    assert np.round(np.degrees(q_up), 4).tolist() == [68.2271, -44.9999]
    # Its hand calculation: D = 0.7071068 and both branches land on the target.
    arm = get_arm("planar2")
    for q in (q_down, q_up):
        np.testing.assert_allclose(fk_position(arm, q), ARTICLE_TARGET, atol=1e-12)


def test_article_out_of_reach_message_and_no_nan():
    arm = get_arm("planar2")
    with pytest.raises(UnreachableTarget) as info:
        analytic_solutions(arm, [0.40, 0.0])
    assert "50.0 mm beyond the 350.0 mm reach" in str(info.value)
    assert info.value.side == "beyond"
    assert info.value.miss_m == pytest.approx(0.05)
    assert info.value.reach_m == pytest.approx(0.35)
    q_down, q_up, ok = planar2_ik(L1, L2, 0.40, 0.0)
    assert not ok
    assert np.all(np.isfinite(q_down)) and np.all(np.isfinite(q_up))
    np.testing.assert_allclose(q_down, [0.0, 0.0], atol=0)   # stretched toward the target


@pytest.mark.parametrize("point, miss_mm", [((0.0, 0.0), "50.0"), ((0.01, 0.0), "40.0"),
                                            ((0.0, -0.03), "20.0")])
def test_inside_the_inner_hole(point, miss_mm):
    arm = get_arm("planar2")
    with pytest.raises(UnreachableTarget) as info:
        analytic_solutions(arm, point)
    assert f"{miss_mm} mm inside the 50.0 mm inner reach" in str(info.value)
    assert info.value.side == "inside"
    q_down, q_up, ok = planar2_ik(L1, L2, *point)
    assert not ok and np.all(np.isfinite(q_down)) and np.all(np.isfinite(q_up))


def test_planar2_shapes_and_broadcasting():
    q_down, q_up, ok = planar2_ik(L1, L2, 0.2, 0.1)
    assert q_down.shape == (2,) and q_up.shape == (2,) and np.ndim(ok) == 0
    ys = np.linspace(-0.3, 0.3, 7)
    q_down, q_up, ok = planar2_ik(L1, L2, 0.1, ys)
    assert q_down.shape == (7, 2) and ok.shape == (7,)
    grid = np.zeros((3, 4))
    q_down, _, ok = planar2_ik(L1, L2, grid + 0.2, grid)
    assert q_down.shape == (3, 4, 2) and ok.shape == (3, 4)


def test_planar2_branch_signs_and_wrap():
    rng = np.random.default_rng(3)
    xy = rng.uniform(-0.36, 0.36, size=(2000, 2))
    # signed zeros and exact folds, where atan2 could return −π
    xy = np.vstack([xy, [[-0.05, 0.0], [-0.05, -0.0], [-0.35, -0.0], [0.35, -0.0]]])
    q_down, q_up, ok = planar2_ik(L1, L2, xy[:, 0], xy[:, 1])
    assert np.all(q_down[:, 1] >= 0) and np.all((q_up[:, 1] <= 0) | (q_up[:, 1] == np.pi))
    assert in_half_open_pi(q_down) and in_half_open_pi(q_up)
    arm = get_arm("planar2")
    for q in (q_down[ok], q_up[ok]):
        np.testing.assert_allclose(fk_position(arm, q), xy[ok], atol=1e-12)
    assert np.array_equal(ok, [reach_of(arm, p).reachable for p in xy])


def test_reach_tolerance_band():
    arm = get_arm("planar2")
    just_in = np.array([L1 + L2 + 0.5 * REACH_TOL_M, 0.0])
    sols = analytic_solutions(arm, just_in)
    for s in sols:
        assert np.linalg.norm(fk_position(arm, s.q) - just_in) <= REACH_TOL_M
    with pytest.raises(UnreachableTarget):
        analytic_solutions(arm, [L1 + L2 + 3 * REACH_TOL_M, 0.0])


def test_closest_reachable_planar2():
    q, tip = closest_reachable_planar2(L1, L2, [0.40, 0.4, 0.0, 0.0, 0.2], [0.0, 0.4, 0.01, 0.0,
                                                                              0.1])
    np.testing.assert_allclose(q[0], [0.0, 0.0])
    np.testing.assert_allclose(tip[0], [0.35, 0.0], atol=1e-15)
    np.testing.assert_allclose(q[1], [np.pi / 4, 0.0])                 # stretched toward it
    np.testing.assert_allclose(q[2], [np.pi / 2, np.pi])               # folded, tip its way
    np.testing.assert_allclose(tip[2], [0.0, 0.05], atol=1e-15)
    assert np.all(np.isfinite(q[3])) and np.linalg.norm(tip[3]) == pytest.approx(0.05)
    np.testing.assert_allclose(tip[4], [0.2, 0.1], atol=1e-15)          # reachable: exact
    with pytest.raises(InvalidInput):
        closest_reachable_planar2(L1, L2, 0.1, 0.1, branch="sideways")


# --------------------------------------------------------------------------------------------
# desk3 and arm6: FK -> IK -> FK round trips
# --------------------------------------------------------------------------------------------

def round_trip_cases(arm, n, seed):
    rng = np.random.default_rng(seed)
    q = arm.random_q(rng, n)
    if arm.task == "pose":
        J = full_jacobian(arm, q)
    else:
        J = position_jacobian(arm, q)
    sigma_min = np.linalg.svd(J, compute_uv=False)[:, -1]
    return q, fk_pose(arm, q), sigma_min


def test_desk3_round_trip():
    arm = get_arm("desk3")
    q, T, sigma_min = round_trip_cases(arm, 500, seed=11)
    qs, valid = desk3_ik(arm, T[:, :3, 3])
    assert qs.shape == (500, 4, 3) and valid.shape == (500, 4) and valid.all()
    assert in_half_open_pi(qs)
    np.testing.assert_allclose(fk_pose(arm, qs)[..., :3, 3],
                               np.broadcast_to(T[:, None, :3, 3], (500, 4, 3)), atol=1e-9)
    # The original is one of the four. Recovering angles from a position rounded to ~1e-16 m
    # costs ~1e-16 / σ_min rad (σ_min: smallest singular value of the Jacobian, m/rad);
    # none of these samples is singular enough for that to approach the tolerance.
    dist = np.abs(wrapped(qs - q[:, None, :])).max(axis=-1).min(axis=-1)
    assert np.all(dist <= 1e-9 + 1e-13 / sigma_min)
    # Branch signs: up has the elbow ≤ 0, down ≥ 0; back faces yaw + π.
    assert np.all(qs[:, 0::2, 2] <= 0) and np.all(qs[:, 1::2, 2] >= 0)
    np.testing.assert_allclose(np.abs(wrapped(qs[:, 2, 0] - qs[:, 0, 0])), np.pi)
    # Four distinct solutions at a generic target (none of these is on a boundary).
    generic = sigma_min > 1e-4
    assert generic.sum() > 450
    assert all(distinct_count(qs[i]) == 4 for i in np.flatnonzero(generic))


def test_arm6_round_trip():
    arm = get_arm("arm6")
    q, T, sigma_min = round_trip_cases(arm, 600, seed=12)
    qs, valid = arm6_ik(arm, T)
    assert qs.shape == (600, 8, 6) and valid.shape == (600, 8) and valid.all()
    assert np.all(np.isfinite(qs)) and in_half_open_pi(qs)
    np.testing.assert_allclose(fk_pose(arm, qs), np.broadcast_to(T[:, None], (600, 8, 4, 4)),
                               atol=1e-9)
    # The original q is one of the eight (mod 2π: the flange roll spans ±360°). Near a singularity
    # the angles are only determined to ~1e-16 / σ_min rad (at the wrist singularity sin q5 = 0,
    # only q4 ± q6 is, so q4 comes from the hint). Samples with σ_min < 1e-6 are therefore
    # skipped here (the singular cases have their own tests); the FK check above covers them all.
    usable = sigma_min > 1e-6
    assert usable.sum() >= 590
    dist = np.abs(wrapped(qs - q[:, None, :])).max(axis=-1).min(axis=-1)
    assert np.all(dist[usable] <= 1e-9 + 1e-13 / sigma_min[usable])
    generic = sigma_min > 1e-4
    assert generic.sum() > 500
    assert all(distinct_count(qs[i]) == 8 for i in np.flatnonzero(generic))
    # Branch signs: noflip has q5 ≥ 0; up has q3 + γ in [0, π].
    assert np.all(qs[:, 0::2, 4] >= -1e-12) and np.all(qs[:, 1::2, 4] <= 1e-12)
    bend = wrapped(qs[:, :, 2] + GAMMA)
    up = np.array(["-up-" in b for b in ARM6_BRANCHES])
    assert np.all(bend[:, up] >= -1e-12) and np.all(bend[:, ~up] <= 1e-12)


def test_branch_names_and_counts_through_the_entry_point():
    arm = get_arm("arm6")
    q = np.array([0.3, 0.4, -0.2, 0.5, 0.8, -0.3])
    T = fk_pose(arm, q)
    sols = analytic_solutions(arm, T[:3, 3], T[:3, :3])
    assert [s.branch for s in sols] == list(ARM6_BRANCHES) and len(set(ARM6_BRANCHES)) == 8
    assert all(isinstance(s, Solution) for s in sols)
    assert distinct_count(np.array([s.q for s in sols])) == 8
    hit = [s for s in sols if np.abs(wrapped(s.q - q)).max() < 1e-9]
    assert [s.branch for s in hit] == ["front-up-noflip"] and hit[0].within_limits
    for s in sols:
        assert s.within_limits == bool(arm.within_limits(s.q))
        np.testing.assert_allclose(fk_pose(arm, s.q), T, atol=1e-12)

    desk = get_arm("desk3")
    sols = analytic_solutions(desk, fk_position(desk, desk.home))
    assert [s.branch for s in sols] == list(DESK3_BRANCHES)
    assert np.abs(wrapped(sols[0].q - desk.home)).max() < 1e-9 and sols[0].within_limits
    assert [s.branch for s in analytic_solutions(get_arm("planar2"), ARTICLE_TARGET)] == \
        list(PLANAR2_BRANCHES)


def test_arm6_wrist_singularity():
    arm = get_arm("arm6")
    q = np.array([0.4, 0.3, -0.5, 0.7, 0.0, 0.2])          # sin q5 = 0: only q4 + q6 matters
    T = fk_pose(arm, q)
    qs, valid = arm6_ik(arm, T)
    assert valid.all() and np.all(np.isfinite(qs))
    np.testing.assert_allclose(fk_pose(arm, qs), np.broadcast_to(T, (8, 4, 4)), atol=1e-12)
    assert qs[0, 3] == 0.0                                   # q4 from the default hint
    np.testing.assert_allclose(qs[0, 5], 0.9, atol=1e-12)    # q6 takes q4 + q6
    qs_hint, _ = arm6_ik(arm, T, q_hint=q)
    np.testing.assert_allclose(qs_hint[0], q, atol=1e-12)    # the hint recovers the original
    sols = analytic_solutions(arm, T[:3, 3], T[:3, :3], q_hint=q)
    np.testing.assert_allclose(sols[0].q, q, atol=1e-12)


def test_arm6_shoulder_singularity():
    arm = get_arm("arm6")
    # Upper arm vertical and q3 = −γ: the wrist center sits on the base axis (and the 2R is
    # stretched, too), so q1 is free.
    q = np.array([0.6, 0.0, -GAMMA, 0.3, 0.9, -0.4])
    T = fk_pose(arm, q)
    wc = T[:3, 3] - 0.072 * T[:3, 0]
    assert np.hypot(wc[0], wc[1]) < 1e-15
    qs, valid = arm6_ik(arm, T)
    assert valid.all() and np.all(np.isfinite(qs))
    np.testing.assert_allclose(fk_pose(arm, qs), np.broadcast_to(T, (8, 4, 4)), atol=1e-9)
    assert qs[0, 0] == 0.0
    qs_hint, _ = arm6_ik(arm, T, q_hint=q)
    assert np.abs(wrapped(qs_hint - q)).max(axis=-1).min() < 1e-7


def test_desk3_on_the_yaw_axis_uses_the_hint():
    arm = get_arm("desk3")
    p = np.array([0.0, 0.0, 0.25])
    qs, valid = desk3_ik(arm, p)
    assert qs.shape == (4, 3) and valid.all() and qs[0, 0] == 0.0
    qs, _ = desk3_ik(arm, p, yaw_hint=0.5)
    np.testing.assert_allclose(qs[:2, 0], 0.5)
    np.testing.assert_allclose(qs[2:, 0], 0.5 - np.pi)
    np.testing.assert_allclose(fk_position(arm, qs), np.broadcast_to(p, (4, 3)), atol=1e-12)
    sols = analytic_solutions(arm, p, q_hint=[0.5, 1.0, -1.0])
    assert sols[0].q[0] == pytest.approx(0.5)


def test_shift_into_limits():
    arm = get_arm("arm6")
    q = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 3.0])
    shifted, within = shift_into_limits(arm, q)
    assert within                                            # already inside: unchanged
    np.testing.assert_array_equal(shifted, q)
    far = q.copy()
    far[5] = 3.0 + 4 * np.pi                                 # flange: back into ±360°, the
    shifted, within = shift_into_limits(arm, far)            # nearest turn that fits
    assert within and shifted[5] == pytest.approx(3.0)
    low = q.copy()
    low[5] = 3.0 - 6 * np.pi
    shifted, within = shift_into_limits(arm, low)
    assert within and shifted[5] == pytest.approx(3.0 - 2 * np.pi)
    bad = q.copy()
    bad[0] = 3.0                                             # base ±165°: no turn helps
    shifted, within = shift_into_limits(arm, bad)
    assert not within and shifted[0] == 3.0
    batch, within = shift_into_limits(arm, np.stack([q, bad]))
    assert batch.shape == (2, 6) and within.tolist() == [True, False]


# --------------------------------------------------------------------------------------------
# the checked entry point
# --------------------------------------------------------------------------------------------

def test_arms_without_closed_form():
    with pytest.raises(InvalidInput, match="planar2, desk3, arm6"):
        analytic_solutions(get_arm("planar3"), [0.2, 0.1])
    # A name alone is not enough: the geometry must be the one the closed form assumes.
    impostor = dataclasses.replace(get_arm("planar3"), name="planar2")
    with pytest.raises(InvalidInput, match="geometry"):
        analytic_solutions(impostor, [0.2, 0.1])
    with pytest.raises(InvalidInput, match="geometry"):
        arm6_ik(get_arm("desk3"), np.eye(4))


@pytest.mark.parametrize("arm_name, position, rotation, match", [
    ("planar2", [np.nan, 0.1], None, "position"),
    ("planar2", [0.1, np.inf], None, "finite"),
    ("planar2", [0.1, 0.1, 0.0], None, "2 coordinates"),
    ("desk3", [0.1, 0.1], None, "3 coordinates"),
    ("desk3", [0.1, 0.1, 0.1], np.eye(3), "rotation"),
    ("arm6", [0.4, 0.0, 0.5], None, "rotation"),
    ("arm6", [0.4, 0.0, 0.5], np.eye(3) * 1.1, "orthonormal"),
    ("arm6", [0.4, 0.0, 0.5], np.diag([1.0, 1.0, -1.0]), "det"),
    ("arm6", [0.4, 0.0, 0.5], np.eye(4), "3x3"),
    ("arm6", [0.4, 0.0, 0.5], [[np.nan] * 3] * 3, "rotation"),
])
def test_invalid_input(arm_name, position, rotation, match):
    with pytest.raises(InvalidInput, match=match):
        analytic_solutions(get_arm(arm_name), position, rotation)


def test_planar2_ik_and_the_reach_check_refuse_non_finite_input():
    # planar2_ik returned NaN angles for a NaN target; reach_of called a NaN point reachable.
    for x, y in ((np.nan, 0.0), (0.1, np.inf), ([0.1, np.nan], [0.2, 0.2])):
        with pytest.raises(InvalidInput, match="must be finite"):
            planar2_ik(L1, L2, x, y)
    for l1, l2 in ((0.0, L2), (L1, -0.1), (np.nan, L2), (L1, np.inf)):
        with pytest.raises(InvalidInput, match="must be a finite number > 0"):
            planar2_ik(l1, l2, 0.2, 0.1)
    for arm_name, bad in (("planar2", [np.nan, 0.0]), ("desk3", [0.1, -np.inf, 0.0]),
                          ("planar2", "ab")):
        with pytest.raises(InvalidInput, match="point must be"):
            reach_of(get_arm(arm_name), bad)
    with pytest.raises(InvalidInput, match="wrist center must be finite"):
        wrist_reach_of(get_arm("arm6"), [0.3, np.nan, 0.4])


def test_arm6_unreachable_wrist_center():
    arm = get_arm("arm6")
    with pytest.raises(UnreachableTarget, match="beyond the 652.0 mm reach"):
        analytic_solutions(arm, [2.0, 0.0, 0.3], np.eye(3))
    # The tool point is within its 652 mm shell, but with the tool pointing back at the base
    # the wrist center sits 0.622 m out, beyond the 2R's 580.0 mm (a2 + hypot(d4, a3)).
    R = np.diag([-1.0, -1.0, 1.0])
    with pytest.raises(UnreachableTarget, match="wrist center") as info:
        analytic_solutions(arm, [0.55, 0.0, 0.29], R)
    assert info.value.side == "beyond"
    assert info.value.miss_m == pytest.approx(0.622 - arm.wrist_reach.outer_m)


# --------------------------------------------------------------------------------------------
# properties: finite for any finite target, and never a silent unreachable
# --------------------------------------------------------------------------------------------

any_float = st.floats(allow_nan=False, allow_infinity=False)


def reachable(arm, p) -> bool:
    with np.errstate(over="ignore"):     # workspace's norm overflows beyond ~1e154 m
        return reach_of(arm, p).reachable
near = st.floats(min_value=-0.8, max_value=0.8, allow_nan=False)
coordinate = st.one_of(near, any_float)


@settings(max_examples=300, deadline=None)
@given(x=coordinate, y=coordinate)
def test_planar2_always_finite(x, y):
    arm = get_arm("planar2")
    q_down, q_up, ok = planar2_ik(L1, L2, x, y)
    assert np.all(np.isfinite(q_down)) and np.all(np.isfinite(q_up))
    assert in_half_open_pi(q_down) and in_half_open_pi(q_up)
    assert bool(ok) == reachable(arm, [x, y])
    try:
        sols = analytic_solutions(arm, [x, y])
    except UnreachableTarget as e:
        assert not ok and e.miss_m > 0 and e.side in ("beyond", "inside")
    else:
        assert ok and len(sols) == 2
        for s in sols:
            assert np.linalg.norm(fk_position(arm, s.q) - [x, y]) <= 2 * REACH_TOL_M
    _, tip = closest_reachable_planar2(L1, L2, x, y)
    assert np.all(np.isfinite(tip)) and np.linalg.norm(tip) <= L1 + L2 + 1e-12


@settings(max_examples=300, deadline=None)
@given(x=coordinate, y=coordinate, z=coordinate)
def test_desk3_always_finite(x, y, z):
    arm = get_arm("desk3")
    p = np.array([x, y, z])
    qs, valid = desk3_ik(arm, p)
    assert np.all(np.isfinite(qs)) and in_half_open_pi(qs)
    assert bool(valid.all()) == reachable(arm, p)
    try:
        sols = analytic_solutions(arm, p)
    except UnreachableTarget as e:
        assert not valid.any() and e.miss_m > 0
    else:
        assert valid.all() and len(sols) == 4
        for s in sols:
            assert np.linalg.norm(fk_position(arm, s.q) - p) <= 2 * REACH_TOL_M


@settings(max_examples=300, deadline=None)
@given(x=coordinate, y=coordinate, z=coordinate,
       quat=st.tuples(*[st.floats(-1, 1, allow_nan=False)] * 4).filter(
           lambda v: float(np.linalg.norm(v)) > 1e-3))
def test_arm6_always_finite(x, y, z, quat):
    arm = get_arm("arm6")
    R = wxyz_to_matrix(quat)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, (x, y, z)
    qs, valid = arm6_ik(arm, T)
    assert np.all(np.isfinite(qs)) and in_half_open_pi(qs)
    try:
        sols = analytic_solutions(arm, [x, y, z], R)
    except UnreachableTarget as e:
        assert not valid.any() and e.miss_m > 0
    else:
        assert valid.all() and len(sols) == 8
        for s in sols:
            Tq = fk_pose(arm, s.q)
            assert np.linalg.norm(Tq[:3, 3] - T[:3, 3]) <= 2 * REACH_TOL_M
            assert np.abs(Tq[:3, :3] - R).max() <= 1e-6   # (exact only on the shell's inside)
