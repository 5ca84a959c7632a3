"""The single-target fast paths (plain floats, and the compiled kernel) against the batched numpy
code and the reference step they stand in for.

Each fast path repeats the batched formulas operation by operation, so the two agree to a few
ulps; where they could differ (a branch cut, a limit edge), the cases below go looking.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from playground.kinematics import select
from playground.kinematics.analytic import _two_link, _two_link_one
from playground.kinematics.arm import PRESETS, get_arm
from playground.kinematics.jacobian import full_jacobian
from playground.kinematics.kernel import full_jacobian_one
from playground.kinematics.metrics import (
    condition_number,
    deg_per_mm,
    manipulability,
    metrics,
)

L1, L2 = 0.20, 0.15


def compiled_step(J, e, opts, lam2=None):
    """The compiled kernel's damped step: ``(Δq, λ², σ_min)``, σ_min None where the direct
    solve of the normal equations took the step (it computes no SVD). ``lam2`` None applies
    the solver's damping law."""
    from playground.kinematics.kernel import compiled

    of, oi = opts.packed
    out = np.empty(J.shape[1])
    l2, s_min = compiled().step.damped(np.ascontiguousarray(J, dtype=float),
                                       np.ascontiguousarray(e, dtype=float),
                                       0.0 if lam2 is None else lam2, lam2 is None,
                                       int(oi[3]), of, out)
    return out, l2, (None if math.isnan(s_min) else s_min)


def planar2_cases():
    rng = np.random.default_rng(7)
    r = rng.uniform(0.0, 0.40, 300)
    t = rng.uniform(-np.pi, np.pi, 300)
    pts = list(zip(r * np.cos(t), r * np.sin(t)))
    # Full stretch, the inner radius, the negative x axis (atan2 = ±π), the origin.
    pts += [(0.35, 0.0), (-0.35, 0.0), (0.0, 0.35), (0.05, 0.0), (-0.05, 0.0), (-0.2, 0.0),
            (-0.2, -0.0), (0.0, 0.0), (1e200, -1e200), (-0.3, 1e-17)]
    return pts


@pytest.mark.parametrize("x, y", planar2_cases())
def test_two_link_one_equals_the_batched_closed_form(x, y):
    t1p, t2p, t1n, t2n, _ = _two_link(L1, L2, x, y)
    down, up = _two_link_one(L1, L2, x, y)
    # Same operations in the same order; numpy's and libm's atan2 may each be off by an ulp.
    ulps = 2 * np.spacing(np.pi)
    np.testing.assert_allclose(down, (t1p[0], t2p[0]), atol=ulps, rtol=0)
    np.testing.assert_allclose(up, (t1n[0], t2n[0]), atol=ulps, rtol=0)
    for a in (*down, *up):       # the (−π, π] convention holds on both paths
        assert -math.pi < a <= math.pi


@pytest.mark.parametrize("name", list(PRESETS))
def test_small_nearest_representative_equals_the_batched_one(name):
    arm = get_arm(name)
    rng = np.random.default_rng(11)
    for _ in range(200):
        S = int(rng.integers(1, 3))
        q = rng.uniform(-3 * np.pi, 3 * np.pi, (S, arm.dof))
        near = rng.uniform(arm.lower_rad, arm.upper_rad)
        if q.size > select._SMALL:
            q = q[:1]
        got = select._nearest_representative_small(arm, q, near)
        want = select._nearest_representative_batched(arm, q, near)
        np.testing.assert_allclose(got, want, atol=1e-12, rtol=0)
    one = rng.uniform(-3 * np.pi, 3 * np.pi, arm.dof)
    assert select.nearest_representative(arm, one, arm.home).shape == (arm.dof,)


@pytest.mark.parametrize("name", list(PRESETS))
def test_compiled_choice_equals_the_batched_one(name):
    """choose_row's compiled copies and limit flags against the batched copies and
    Arm.within_limits_one, on random solutions and on copies a hair inside and outside the
    limits (the 1e-9 rad tolerance either way); the same branch is chosen either way."""
    from playground.kinematics.kernel import arm_data, compiled

    arm = get_arm(name)
    a = arm_data(arm)
    rng = np.random.default_rng(17)
    edges = np.stack([arm.lower_rad - 5e-10, arm.upper_rad + 5e-10, arm.lower_rad - 2e-9,
                      arm.upper_rad + 2e-9])
    for qs in [rng.uniform(-3 * np.pi, 3 * np.pi, (8, arm.dof)) for _ in range(100)] + [edges]:
        near = rng.uniform(arm.lower_rad, arm.upper_rad)
        reps, inside = np.empty(qs.shape), np.empty(len(qs), dtype=bool)
        compiled().closed.nearest_inside(qs, near, a.lo, a.hi, reps, inside)
        want = select._nearest_representative_batched(arm, qs, near)
        np.testing.assert_allclose(reps, want, atol=1e-12, rtol=0)
        assert inside.tolist() == [arm.within_limits_one(r) for r in reps.tolist()]
        names = [f"b{i}" for i in range(len(qs))]
        branch, q = select.choose_row(arm, qs, names, near)
        inside_want = [arm.within_limits_one(r) for r in want.tolist()]
        dists = [np.linalg.norm(r - near) if ok else np.inf for r, ok in zip(want, inside_want)]
        if not any(inside_want):
            assert branch is None and q is None
        elif sorted(dists)[:2][-1] - min(dists) > 1e-12:   # no near-tie to break
            assert branch == names[int(np.argmin(dists))]


@pytest.mark.parametrize("name", list(PRESETS))
def test_full_jacobian_one_equals_the_batched_one(name):
    arm = get_arm(name)
    for q in np.random.default_rng(12).uniform(arm.lower_rad, arm.upper_rad, (30, arm.dof)):
        np.testing.assert_allclose(full_jacobian_one(arm, q), full_jacobian(arm, q),
                                   atol=1e-14, rtol=0)


def reference_metrics(arm, q):
    """The batched-kernel formulas: one SVD per Jacobian, the one singular rule."""
    full = full_jacobian(arm, q)
    jp = full[: arm.position_dim]
    J = full if arm.task == "pose" else jp
    sigma = np.linalg.svd(J, compute_uv=False)
    psig = np.linalg.svd(jp, compute_uv=False)
    gear = deg_per_mm(psig, jp.shape)
    return dict(sigma=sigma, condition=float(condition_number(sigma, J.shape)),
                manipulability=float(manipulability(sigma, J.shape)),
                worst=float(gear[-1]), best=float(gear[0]))


def singular_poses(arm):
    if arm.name.startswith("planar"):
        return [np.zeros(arm.dof), np.radians([30.0] + [0.0] * (arm.dof - 1))]
    if arm.name == "desk3":
        return [np.zeros(3)]                   # elbow straight
    if arm.name == "arm6":
        return [np.zeros(6)]                  # wrist straight (q5 = 0)
    return []                                 # so101: its singular poses have no closed form


@pytest.mark.parametrize("name", list(PRESETS))
def test_metrics_single_path_equals_the_batched_formulas(name):
    arm = get_arm(name)
    qs = list(np.random.default_rng(13).uniform(arm.lower_rad, arm.upper_rad, (30, arm.dof)))
    for q in qs + singular_poses(arm):
        m, ref = metrics(arm, q), reference_metrics(arm, q)
        # The ellipse axes: U's columns up to sign, where σ1 and σ2 are apart enough to
        # define them (LAPACK's and the closed form's U agree to ~ε·σ1/(σ1 − σ2)).
        jp = full_jacobian(arm, q)[: arm.position_dim]
        u_ref, s_ref, _ = np.linalg.svd(jp)
        if s_ref[0] - s_ref[1] > 1e-3 * s_ref[0]:
            np.testing.assert_allclose(np.abs(np.sum(m.ellipsoid_axes * u_ref, axis=0)), 1.0,
                                       atol=1e-10)
        np.testing.assert_allclose(m.sigma, ref["sigma"], atol=1e-13, rtol=0)
        np.testing.assert_allclose(m.manipulability, ref["manipulability"], atol=1e-13, rtol=0)
        for got, want in ((m.condition, ref["condition"]), (m.deg_per_mm_worst, ref["worst"]),
                          (m.deg_per_mm_best, ref["best"])):
            if math.isinf(want):
                assert math.isinf(got)
            else:   # ratios of σ: relative agreement, looser as σ_min approaches round-off
                assert got == pytest.approx(want, rel=1e-9)


@pytest.mark.parametrize("name", list(PRESETS))
def test_small_shift_into_limits_equals_the_batched_one(name):
    from playground.kinematics.analytic import (
        _shift_into_limits_batched,
        _shift_into_limits_small,
    )

    arm = get_arm(name)
    rng = np.random.default_rng(14)
    edges = np.stack([arm.lower_rad, arm.upper_rad, arm.lower_rad - 2 * np.pi,
                      arm.upper_rad + 2 * np.pi, arm.lower_rad - 1e-10, arm.upper_rad + 3e-9])
    for q in [rng.uniform(-4 * np.pi, 4 * np.pi, (8, arm.dof)), edges,
              rng.uniform(-4 * np.pi, 4 * np.pi, arm.dof)]:
        got, got_ok = _shift_into_limits_small(arm, q, 1e-9)
        want, want_ok = _shift_into_limits_batched(arm, q, 1e-9)
        np.testing.assert_array_equal(got, want)      # the same float steps: bit for bit
        np.testing.assert_array_equal(got_ok, want_ok)
        assert np.shape(got_ok) == np.shape(want_ok)


@pytest.mark.parametrize("name", list(PRESETS))
def test_metrics_det_equals_numpy_det(name):
    arm = get_arm(name)
    for q in np.random.default_rng(15).uniform(arm.lower_rad, arm.upper_rad, (30, arm.dof)):
        m = metrics(arm, q)
        J = full_jacobian(arm, q) if arm.task == "pose" else \
            full_jacobian(arm, q)[: arm.position_dim]
        if J.shape[0] != J.shape[1]:
            assert m.det is None
            continue
        # LU and the 2x2 formula each carry a rounding error of a few ε·‖J‖².
        assert m.det == pytest.approx(np.linalg.det(J), abs=8 * np.finfo(float).eps)


def damped_cases():
    """Jacobian-like matrices: random, nearly singular, rank-deficient, and a zero column."""
    rng = np.random.default_rng(16)
    cases = []
    for m, n in ((2, 1), (2, 2), (2, 3), (3, 3), (3, 4), (6, 6), (6, 5)):
        for _ in range(6):
            cases.append(rng.normal(0.0, 0.2, (m, n)))
        u, _, vt = np.linalg.svd(rng.normal(size=(m, n)), full_matrices=False)
        k = min(m, n)
        for s_min in (1e-4, 1e-9, 0.0):          # near, nearer and at a singularity
            s = np.geomspace(0.3, 0.05, k)
            s[-1] = s_min
            cases.append((u * s) @ vt)
        J = rng.normal(0.0, 0.2, (m, n))
        J[:, 0] = 0.0                              # a joint taken out (held at a limit)
        cases.append(J)
    return cases


@pytest.mark.parametrize("lam", [0.0, 1e-160, 1e-9, 0.01])
@pytest.mark.parametrize("case", range(len(damped_cases())))
def test_compiled_step_equals_the_reference_step(case, lam):
    from playground.kinematics.numeric import SolverOptions, damped_step

    J = damped_cases()[case]
    e = np.random.default_rng(case).normal(0.0, 0.01, J.shape[0])
    step, lam2, s_min = compiled_step(J, e, SolverOptions(), lam * lam)
    want = damped_step(J, e, lam)
    s = np.linalg.svd(J, compute_uv=False)
    assert lam2 == lam * lam
    assert np.all(np.isfinite(step)) and np.all(np.isfinite(want))
    if s_min is None:   # the direct solve, which computes no σ_min
        assert not (J.shape[0] == 2 and J.shape[1] >= 2)
        s_min = s[-1]
    # σ_min: the closed form (2 rows), Jacobi and LAPACK each err by a few ε·σ1 (Weyl's bound).
    assert abs(s_min - s[-1]) <= 8 * np.finfo(float).eps * s[0]
    cut = max(J.shape) * np.finfo(float).eps * s[0]
    if (s_min > cut) != (s[-1] > cut):
        # σ_min straddles the round-off cut: one path counts it as zero, the other does not,
        # so the steps are not comparable (this needs σ_min within a few ε·σ1 of the cut).
        assert abs(s_min - cut) <= 8 * np.finfo(float).eps * s[0]
        return
    # The step is Jᵀy with (JJᵀ + λ²I) y = e over the kept singular values (the 2-row form
    # works on JJᵀ). A backward-stable solve errs in y by a few ε·cond·‖A⁻¹‖·‖e‖, with
    # A = JJᵀ + λ²I restricted to them, so the step errs by σ1 times that.
    kept = s[s > cut]
    if kept.size == 0:
        np.testing.assert_array_equal(step, 0.0)
        return
    a_min = kept[-1] ** 2 + lam * lam
    cond = (kept[0] ** 2 + lam * lam) / a_min
    tol = 64 * np.finfo(float).eps * cond * s[0] * np.linalg.norm(e) / a_min
    np.testing.assert_allclose(step, want, atol=tol, rtol=0)


def test_direct_solve_is_used_only_where_the_adaptive_law_gives_no_damping():
    """The direct solve knows no singular vectors, so for ``adaptive`` it may only take
    steps where the law's λ is 0. Large and small errors on every case: where it answers,
    the exact law (from the SVD) must give λ = 0 and the step must be J⁺e."""
    from playground.kinematics.numeric import SolverOptions, _lam2_one, damped_step

    opts = SolverOptions(solver="adaptive")
    answered = declined = 0
    for case, J in enumerate(damped_cases()):
        m, n = J.shape
        u, s, _ = np.linalg.svd(J, full_matrices=False)
        for scale in (1e-6, 1e-3, 0.05, 1.0):
            e = np.random.default_rng(case).normal(0.0, scale, m)
            step, lam2, s_min = compiled_step(J, e, opts)
            if s_min is not None:   # the SVD (or the two-row closed form) took the step
                declined += 1
                continue
            got = (step, lam2)
            answered += 1
            assert min(m, n) <= 3   # larger ones keep the SVD for adaptive (see damped)
            assert got[1] == 0.0
            assert _lam2_one(opts, float(s[-1]), abs(float(u[:, -1] @ e))) == 0.0
            want = damped_step(J, e, 0.0)
            # cond(JJᵀ) ≤ 10⁸ where it answers: the step errs by a few ε·cond of itself.
            tol = 64 * np.finfo(float).eps * (s[0] / s[-1]) ** 2 * np.linalg.norm(want)
            np.testing.assert_allclose(got[0], want, atol=tol, rtol=0)
    assert answered and declined   # both outcomes were exercised


@pytest.mark.parametrize("shape", [(3, 3), (3, 5), (5, 3)])
def test_direct_solve_declines_systems_with_two_small_singular_values(shape):
    """Two small σ in a generic orientation: an inverse by cofactors errs by ~ε·cond² there,
    and the condition bound computed from it let cond(JJᵀ) ~ 10¹⁷ through with a step off by
    orders of magnitude. Wherever the direct solve answers, cond(JJᵀ) (or JᵀJ) must be within
    its bound and the step must be J⁺e; and where it answers for adaptive, the law's λ is 0."""
    from playground.kinematics.kernel import compiled
    from playground.kinematics.numeric import SolverOptions, _lam2_one, damped_step

    _GRAM_COND_MAX = compiled().linalg.GRAM_COND_MAX

    rng = np.random.default_rng(23)
    m, n = shape
    k = min(m, n)
    answered = 0
    for _ in range(3000):
        U = np.linalg.qr(rng.normal(size=(m, m)))[0][:, :k]
        V = np.linalg.qr(rng.normal(size=(n, n)))[0][:, :k]
        s = np.array([0.3, *10.0 ** rng.uniform(-12, -1, k - 1)])
        J = (U * s) @ V.T
        e = rng.normal(0.0, 0.01, m)
        sv = np.linalg.svd(J, compute_uv=False)
        u_min = np.linalg.svd(J)[0][:, k - 1]
        for solver in ("pinv", "adaptive"):
            opts = SolverOptions(solver=solver)
            step, lam2, s_min = compiled_step(J, e, opts)
            if s_min is not None:   # the SVD took the step
                continue
            got = (step, lam2)
            answered += 1
            assert (sv[0] / sv[-1]) ** 2 <= _GRAM_COND_MAX
            if solver == "adaptive":
                assert _lam2_one(opts, float(sv[-1]), abs(float(u_min @ e))) == 0.0
            want = damped_step(J, e, 0.0)
            # a backward-stable solve of JJᵀ: a few ε·cond(JJᵀ) of the step
            tol = 64 * np.finfo(float).eps * (sv[0] / sv[-1]) ** 2 * np.linalg.norm(want)
            np.testing.assert_allclose(got[0], want, atol=tol, rtol=0)
    assert answered > 100   # the test exercised the direct solve, not only the SVD


@pytest.mark.parametrize("solver", ["pinv", "dls"])
def test_direct_solve_leaves_near_singular_steps_to_the_svd(solver):
    """Undamped, a Jacobian with cond > 10⁴ takes the SVD, whose rank rule decides what is
    round-off; damped (λ = 0.01), (JJᵀ + λ²I) stays well conditioned and the direct solve
    answers."""
    from playground.kinematics.numeric import SolverOptions

    rng = np.random.default_rng(3)
    u, _, vt = np.linalg.svd(rng.normal(size=(3, 3)))
    for s_min, undamped_answers in ((1e-2, True), (1e-6, False), (0.0, False)):
        J = (u * [0.3, 0.1, s_min]) @ vt
        _, _, sigma = compiled_step(J, np.array([0.01, 0.0, -0.01]), SolverOptions(solver=solver))
        assert (sigma is None) == (undamped_answers or solver == "dls")


@pytest.mark.parametrize("name", list(PRESETS))
def test_keep_in_limits_one_equals_the_batched_one(name):
    from playground.kinematics.kernel import arm_data, compiled
    from playground.kinematics.numeric import _keep_in_limits, _keep_in_limits_one

    arm = get_arm(name)
    a = arm_data(arm)
    rng = np.random.default_rng(17)
    edges = [arm.lower_rad, arm.upper_rad, arm.lower_rad - 2 * np.pi, arm.upper_rad + 2 * np.pi,
             arm.lower_rad - 1e-10, arm.upper_rad + 3e-9, arm.lower_rad - 1e-8]
    for q in list(rng.uniform(-4 * np.pi, 4 * np.pi, (50, arm.dof))) + edges:
        got = _keep_in_limits_one(arm, q.tolist())
        np.testing.assert_array_equal(got, _keep_in_limits(arm, q))   # the same float steps
        kept = q.copy()                                             # and the compiled kernel's
        compiled().loop.keep_in_limits(kept, a.lo, a.hi, a.wrap)
        np.testing.assert_array_equal(kept, _keep_in_limits(arm, q))
        assert arm.within_limits_one(q.tolist()) == bool(arm.within_limits(q))
        assert arm.within_limits_one(got)


def _angle_gap(a, b):
    """Elementwise distance of two angle arrays on the circle [rad]."""
    return np.abs(np.remainder(np.asarray(a) - np.asarray(b) + np.pi, 2 * np.pi) - np.pi)


def closed_form_cases(name, count=300):
    """``(position, rotation or None, hint or None)``: poses of random configurations (half
    with a hint), the yaw axis and, for arm6, the straight wrist (both take the hint), the
    negative x axis (atan2 = ±π), and a target 1e200 m away (scaled down first)."""
    from playground.kinematics.analytic import _geometry
    from playground.kinematics.fk import fk_pose

    arm = get_arm(name)
    rng = np.random.default_rng(21)
    qs = arm.random_q(rng, count)
    if name == "arm6":
        qs[: count // 10, 4] = 0.0                       # straight wrist: q4 ± q6 only
    T = fk_pose(arm, qs)
    cases = []
    for i in range(count):
        R = T[i, :3, :3] if name == "arm6" else None
        hint = arm.random_q(rng) if i % 2 else None
        cases.append((T[i, :3, 3], R, hint))
    if name == "desk3":
        for p in ([0.0, 0.0, 0.2], [0.0, 0.0, 0.05], [-0.2, 0.0, 0.1], [-0.2, -0.0, 0.1],
                  [1e200, -1e200, 1e200]):
            cases += [(np.array(p), None, None), (np.array(p), None, arm.random_q(rng))]
    else:
        d1, a2, a3, d4, d6 = _geometry(arm, "arm6").lengths
        for i in range(4):          # the wrist center on the yaw axis (shoulder singularity)
            R = T[i, :3, :3]
            p = np.array([0.0, 0.0, d1 + 0.8 * (a2 + np.hypot(a3, d4))]) + d6 * R[:, 0]
            cases += [(p, R, None), (p, R, arm.random_q(rng))]
    return cases


@pytest.mark.parametrize("name", ["desk3", "arm6"])
def test_compiled_closed_forms_equal_the_batched_ones(name):
    from playground.kinematics.analytic import _geometry, arm6_ik, desk3_ik
    from playground.kinematics.kernel import compiled

    arm = get_arm(name)
    closed = compiled().closed
    lengths = _geometry(arm, name).lengths
    worst = 0.0
    for p, R, hint in closed_form_cases(name):
        p = np.ascontiguousarray(p, dtype=float)
        has, h = hint is not None, np.zeros(arm.dof) if hint is None else hint
        if name == "desk3":
            want, _ = desk3_ik(arm, p, yaw_hint=None if hint is None else hint[0])
            got = np.empty((4, 3))
            closed.desk3(*lengths, p, has, float(h[0]), got)
        else:
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = R, p
            want, _ = arm6_ik(arm, T, q_hint=hint)
            got = np.empty((8, 6))
            closed.arm6(*lengths, np.ascontiguousarray(R), p, has, float(h[0]), float(h[3]),
                        got)
        assert np.all((-np.pi < got) & (got <= np.pi))   # the (−π, π] convention holds
        worst = max(worst, float(_angle_gap(got, want).max()))
    # The same operations in the same order, in floats; libm's and numpy's atan2, sin and cos
    # may each differ by an ulp, and the wrist's few dependent steps carry that along.
    assert worst <= 8 * np.spacing(np.pi), worst
