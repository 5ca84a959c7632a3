"""Every number the reference article prints, reproduced by the library and by playground.tables.

Tolerances come from the article's printing: a figure printed with d decimals is within half a
unit of its last place (5·10^-(d+1)) of the true value.
"""

from __future__ import annotations

import numpy as np
import pytest

from playground import tables
from playground.kinematics.arm import get_arm
from playground.kinematics.errors import UnreachableTarget
from playground.kinematics.fk import fk_position
from playground.kinematics.jacobian import position_jacobian
from playground.kinematics.metrics import (
    SERVO_LIMIT_DEG_S,
    condition_number,
    metrics,
    singular_values,
    step_speed_deg_s,
)
from playground.kinematics.numeric import (
    SolverOptions,
    damped_step,
    null_space_projector,
    null_space_step,
    solve_numeric,
)
from playground.kinematics.solve import solve
from playground.kinematics.workspace import reach_of


def half_unit(decimals: int) -> float:
    """Half a unit in the last printed place: the rounding error of a printed figure."""
    return 0.5 * 10.0 ** -decimals


def printed(value: float, decimals: int, expected: float) -> bool:
    """``value`` rounds to the article's ``expected`` (allowing the float's own last-ulp
    ambiguity right at a rounding boundary)."""
    return abs(value - expected) <= half_unit(decimals) * (1 + 1e-9)


# --------------------------------------------------------------------------------------------
# the arm and its reach
# --------------------------------------------------------------------------------------------

def test_the_article_arm():
    arm = get_arm("planar2")
    assert arm.link_lengths_m == (0.20, 0.15)
    assert arm.reach.outer_m == pytest.approx(0.35, abs=1e-15)     # "maximum reach of 0.35 m"
    assert arm.reach.inner_m == pytest.approx(0.05, abs=1e-15)     # "closer than ... 0.05 m"
    assert not reach_of(arm, [0.049, 0.0]).reachable and reach_of(arm, [0.051, 0.0]).reachable
    assert reach_of(arm, [0.349, 0.0]).reachable and not reach_of(arm, [0.40, 0.0]).reachable
    assert get_arm("planar3").link_lengths_m == (0.20, 0.15, 0.10)


# --------------------------------------------------------------------------------------------
# the 2-link analytic solution
# --------------------------------------------------------------------------------------------

def test_law_of_cosines_hand_calculation():
    arm = get_arm("planar2")
    L1, L2 = arm.joints[1].origin[0, 3], arm.tool[0, 3]      # the geometry the chain is built of
    # The hand calculation squares the printed target (0.212028, 0.244889) ...
    xr, yr = 0.212028, 0.244889
    assert printed(xr * xr, 7, 0.0449559) and printed(yr * yr, 7, 0.0599706)
    # ... but its sum 0.1049264 and D = 0.7071068 are those of the exact tip of (30°, 45°):
    # the rounded target's sum is 0.10492650 (one unit more in the 7th decimal) and its D
    # 0.7071083. So the rest of the calculation uses the exact tip.
    assert not printed(xr * xr + yr * yr, 7, 0.1049264)
    x, y = fk_position(arm, np.radians([30.0, 45.0]))
    assert printed(x * x + y * y, 7, 0.1049264)
    assert printed(L1 * L1 + L2 * L2, 7, 0.0625) and printed(2 * L1 * L2, 7, 0.06)
    D = (x * x + y * y - L1 * L1 - L2 * L2) / (2 * L1 * L2)
    assert printed(x * x + y * y - L1 * L1 - L2 * L2, 7, 0.0424264)
    assert printed(D, 7, 0.7071068) and D == pytest.approx(np.cos(np.pi / 4), abs=1e-15)
    s = np.sqrt(1 - D * D)
    assert printed(s, 7, 0.7071068)
    assert printed(np.degrees(np.arctan2(s, D)), 4, 45.0)
    assert printed(np.degrees(np.arctan2(-s, D)), 4, -45.0)
    look = np.degrees(np.arctan2(y, x))
    splay = np.arctan2(L2 * s, L1 + L2 * D)
    assert printed(look, 4, 49.1136)
    assert printed(L2 * s, 7, 0.1060660) and printed(L1 + L2 * D, 7, 0.3060660)
    assert printed(np.degrees(splay), 4, 19.1136)
    assert printed(look - np.degrees(splay), 4, 30.0)
    assert printed(look + np.degrees(splay), 4, 68.2271)


def test_analytic_solutions_as_printed():
    arm = get_arm("planar2")
    target = (0.212028, 0.244889)                           # the printed, rounded tip
    expected = {"down": (30.0001, 44.9999), "up": (68.2271, -44.9999)}
    for branch, (t1, t2) in expected.items():
        r = solve(arm, target, solver="analytic", branch=branch)
        assert r.converged and r.branch == branch
        q_deg = np.degrees(r.q)
        assert printed(q_deg[0], 4, t1) and printed(q_deg[1], 4, t2)
        # "FK check = [0.212028 0.244889]"
        assert np.round(fk_position(arm, r.q), 6).tolist() == list(target)


def test_unreachable_point_on_the_equations_and_the_message():
    arm = get_arm("planar2")
    L1, L2 = arm.joints[1].origin[0, 3], arm.tool[0, 3]
    x, y = 0.40, 0.0
    D = (x * x + y * y - L1 * L1 - L2 * L2) / (2 * L1 * L2)
    assert f"{D:.6f}" == "1.625000" and f"{1 - D * D:.6f}" == "-1.640625"
    assert printed(D, 6, 1.625) and printed(1 - D * D, 6, -1.640625)
    # D > 1 is exactly "farther than L1 + L2", and the library says so (no NaN anywhere).
    assert D > 1 and np.hypot(x, y) > arm.reach.outer_m
    for solver in ("analytic", "pinv", "dls", "adaptive"):
        r = solve(arm, (x, y), solver=solver)
        assert r.status.value == "unreachable" and not r.converged
        assert "50.0 mm beyond the 350.0 mm reach" in r.message
        assert np.all(np.isfinite(r.q))
        # No pose gets closer than the 50 mm miss. The closed form lands on the closest pose
        # (full stretch) to round-off; the iterative solvers approach that singular pose only
        # linearly, so they stop a few µm short of it (10 µm allowed).
        assert r.error_m >= 0.05 - 1e-12
        assert r.error_m <= 0.05 + (1e-12 if solver == "analytic" else 1e-5)
    with pytest.raises(UnreachableTarget, match="50.0 mm beyond the 350.0 mm reach"):
        solve(arm, (x, y), solver="analytic").raise_for_status()


# --------------------------------------------------------------------------------------------
# the singularity table
# --------------------------------------------------------------------------------------------

# θ2, det J, L1·L2·sin θ2, σ1, σ2, condition — as printed (7, 7, 6, 6 and 1 decimals).
SINGULARITY_TABLE = [
    (90, 0.0300000, 0.0300000, 0.269451, 0.111337, 2.4),
    (45, 0.0212132, 0.0212132, 0.351840, 0.060292, 5.8),
    (10, 0.0052094, 0.0052094, 0.379341, 0.013733, 27.6),
    (2, 0.0010470, 0.0010470, 0.380731, 0.002750, 138.5),
    (0, -0.0000000, 0.0000000, 0.380789, 0.000000, np.inf),
]


@pytest.mark.parametrize("row", SINGULARITY_TABLE, ids=[f"{r[0]}deg" for r in SINGULARITY_TABLE])
def test_singularity_table_from_the_library(row):
    t2, det, l1l2s, s1, s2, kappa = row
    arm = get_arm("planar2")
    L1, L2 = arm.link_lengths_m
    q = np.radians([30.0, t2])
    J = position_jacobian(arm, q)
    sigma = singular_values(J)
    assert printed(np.linalg.det(J), 7, det)              # −0.0000000: a signed zero
    assert printed(L1 * L2 * np.sin(np.radians(t2)), 7, l1l2s)
    assert printed(sigma[0], 6, s1) and printed(sigma[1], 6, s2)
    cond = float(condition_number(sigma, J.shape))
    m = metrics(arm, q)
    if np.isinf(kappa):
        assert cond == np.inf and m.condition == np.inf and m.singular
    else:
        assert printed(cond, 1, kappa) and printed(m.condition, 1, kappa) and not m.singular
    # metrics() takes σ from a closed form: a backward-stable SVD is exact to a few ε·σ1
    # in every singular value (Weyl), so the two agree to that.
    np.testing.assert_allclose(m.sigma, sigma, rtol=0, atol=4 * np.finfo(float).eps * sigma[0])


def test_singularity_table_from_tables():
    rows = tables.singularity_rows()
    assert [r.theta2_deg for r in rows] == [r[0] for r in SINGULARITY_TABLE]
    for r, (_, det, l1l2s, s1, s2, kappa) in zip(rows, SINGULARITY_TABLE, strict=True):
        assert printed(r.det, 7, det) and printed(r.l1l2_sin, 7, l1l2s)
        assert printed(r.sigma1, 6, s1) and printed(r.sigma2, 6, s2)
        assert (r.condition == np.inf) if np.isinf(kappa) else printed(r.condition, 1, kappa)
    text = tables.format_singularity()
    for figure in ("0.0300000", "0.269451", "0.111337", "2.4", "0.0212132", "0.351840",
                   "0.060292", "5.8", "0.0052094", "0.379341", "0.013733", "27.6", "0.0010470",
                   "0.380731", "0.002750", "138.5", "0.380789", "0.000000", "inf"):
        assert figure in text, figure
    # The σ1 column stays between 0.27 and 0.38 while σ2 falls from 0.111 to 0.
    assert all(0.26 < r.sigma1 < 0.39 for r in rows)
    assert [r.sigma2 for r in rows] == sorted((r.sigma2 for r in rows), reverse=True)


def test_gear_ratios():
    arm = get_arm("planar2")
    m = metrics(arm, np.radians([30.0, 2.0]))
    s1, s2 = m.position_sigma
    assert printed(s2, 5, 0.00275) and printed(s1, 4, 0.3807)
    assert printed(1 / s2, 0, 364)                         # rad per meter
    assert printed(1e-3 / s2, 3, 0.364)                    # rad per millimeter
    assert printed(m.deg_per_mm_worst, 1, 20.8)
    assert printed(1e-3 / s1, 4, 0.0026)
    assert printed(m.deg_per_mm_best, 2, 0.15)
    # "The same 1 millimeter differs by 139x": the exact ratio σ1/σ2 lies within what the
    # article's rounded 20.8 and 0.15 allow, and those rounded figures give 139.
    ratio = m.deg_per_mm_worst / m.deg_per_mm_best
    assert ratio == pytest.approx(s1 / s2, rel=1e-12)
    assert (20.8 - 0.05) / (0.15 + 0.005) < ratio < (20.8 + 0.05) / (0.15 - 0.005)
    assert round(20.8 / 0.15) == 139


# --------------------------------------------------------------------------------------------
# the damping table
# --------------------------------------------------------------------------------------------

# λ (0: pseudoinverse), |Δq| rad (6), ° (4), °/s at 100 Hz (1), motion mm (4 decimals)
DAMPING_TABLE = [
    (0.0, 0.626520, 35.8970, 3589.7, 1.0000),
    (0.001, 0.409784, 23.4789, 2347.9, 0.7585),
    (0.005, 0.044071, 2.5251, 252.5, 0.5113),
    (0.01, 0.011702, 0.6705, 67.0, 0.5077),
    (0.05, 0.001394, 0.0799, 8.0, 0.4992),
]


def check_damping_row(dq_rad, dq_deg, speed, motion_mm, row):
    _, rad, deg, deg_s, mm = row
    assert printed(dq_rad, 6, rad) and printed(dq_deg, 4, deg)
    assert printed(speed, 1, deg_s) and printed(motion_mm, 4, mm)


@pytest.mark.parametrize("row", DAMPING_TABLE, ids=[f"lam={r[0]}" for r in DAMPING_TABLE])
def test_damping_table_from_the_library(row):
    lam = row[0]
    arm = get_arm("planar2")
    J = position_jacobian(arm, np.radians([30.0, 1.0]))
    e = np.array([0.001, 0.0])
    dq = damped_step(J, e, lam)
    # The article's own formulas: J⁺e, and Jᵀ(JJᵀ + λ²I)⁻¹e.
    ref = (np.linalg.pinv(J) @ e if lam == 0
           else J.T @ np.linalg.solve(J @ J.T + lam * lam * np.eye(2), e))
    np.testing.assert_allclose(dq, ref, rtol=1e-12, atol=0)
    n = np.linalg.norm(dq)
    speed = float(step_speed_deg_s(dq, 100.0))
    assert speed == pytest.approx(np.degrees(n) / 0.01, rel=1e-15)
    check_damping_row(n, np.degrees(n), speed, np.linalg.norm(J @ dq) * 1000, row)


def test_damping_table_from_tables():
    rows = tables.damping_rows()
    assert [r.lam for r in rows] == [r[0] for r in DAMPING_TABLE]
    for r, row in zip(rows, DAMPING_TABLE, strict=True):
        check_damping_row(r.dq_rad, r.dq_deg, r.speed_deg_s, r.motion_mm, row)
    text = tables.format_damping()
    for row in DAMPING_TABLE:
        for figure in (f"{row[1]:.6f}", f"{row[2]:.4f}", f"{row[3]:.1f}", f"{row[4]:.4f}"):
            assert figure in text, figure
    # The prose around the table: 35.9° in one step is 3590 °/s at 100 Hz, nine times a hobby
    # servo's 400 °/s; λ = 0.01 cuts the joint motion 54-fold and still moves about half.
    pinv, dls01 = rows[0], rows[3]
    assert round(pinv.dq_deg, 1) == 35.9 and round(pinv.speed_deg_s, -1) == 3590
    assert SERVO_LIMIT_DEG_S == 400.0 and round(pinv.speed_deg_s / SERVO_LIMIT_DEG_S) == 9
    assert round(pinv.dq_deg / dls01.dq_deg) == 54 and round(dls01.dq_deg, 2) == 0.67
    assert round(dls01.motion_mm, 2) == 0.51


def test_damped_gain_sigma_over_sigma_squared_plus_lambda_squared():
    # On a diagonal J the step along each singular direction is σ/(σ² + λ²) times the error.
    lam = 0.01
    for sigma in (1.0, 0.3, 0.05, 0.01, 1e-3, 1e-6, 0.0):
        J = np.diag([0.5, sigma])
        gain = damped_step(J, np.array([0.0, 1.0]), lam)[1]
        assert gain == pytest.approx(sigma / (sigma**2 + lam**2), rel=1e-14, abs=0)
    # σ ≫ λ: nearly 1/σ (relative gap λ²/σ² exactly, before rounding).
    gain = damped_step(np.diag([1.0, 1.0]), np.array([1.0, 0.0]), lam)[0]
    assert abs(gain - 1.0) == pytest.approx(lam**2 / (1 + lam**2), rel=1e-9)
    # σ → 0: the gain goes to 0 (≤ σ/λ²) instead of diverging like 1/σ.
    assert damped_step(np.diag([1.0, 1e-9]), np.array([0.0, 1.0]), lam)[1] <= 1e-9 / lam**2
    # It never exceeds 1/(2λ), reached at σ = λ: the damped step is bounded for any J.
    rng = np.random.default_rng(201)
    for _ in range(200):
        J = rng.normal(size=(2, 3)) * rng.choice([1.0, 1e-3, 1e-8])
        e = rng.normal(size=2)
        step = damped_step(J, e, lam)
        assert np.linalg.norm(step) <= np.linalg.norm(e) / (2 * lam) * (1 + 1e-12)
    at_lambda = damped_step(np.diag([lam, 1.0]), np.array([1.0, 0.0]), lam)[0]
    assert at_lambda == pytest.approx(1 / (2 * lam), rel=1e-14)
    # λ = 0 is the pseudoinverse: exact singular values pass, round-off ones are dropped.
    assert damped_step(np.diag([1.0, 0.0]), np.array([0.0, 1.0]), 0.0)[1] == 0.0


# --------------------------------------------------------------------------------------------
# the null-space demo
# --------------------------------------------------------------------------------------------

def article_dls_solve():
    arm = get_arm("planar3")
    opts = SolverOptions(solver="dls", lam=0.05, tol_m=1e-6, max_iter=200)
    return arm, solve_numeric(arm, (0.30, 0.20), q0=(0.1, 0.5, 0.0), options=opts)


def test_null_space_demo_from_the_library():
    arm, r = article_dls_solve()
    assert r.converged and r.iterations == 6
    q_deg = np.degrees(r.q)
    for got, want in zip(q_deg, (-7.5005, 67.2642, 15.0619), strict=True):
        assert printed(got, 4, want)
    tip = fk_position(arm, r.q)
    assert printed(tip[0], 8, 0.29999971) and printed(tip[1], 8, 0.19999971)
    J = position_jacobian(arm, r.q)
    assert J.shape == (2, 3) and np.linalg.matrix_rank(J) == 2
    direction = null_space_projector(J) @ np.ones(3)
    for got, want in zip(direction, (0.038069, -0.231649, 0.463807), strict=True):
        assert printed(got, 6, want)
    # "J·Δq = [0. 0.]" printed to 12 decimals.
    assert np.all(np.abs(J @ direction) < half_unit(12))
    d, step = null_space_step(arm, r.q, np.ones(3), 0.05)
    np.testing.assert_allclose(d, direction, atol=1e-15)
    assert np.linalg.norm(step) == pytest.approx(0.05, rel=1e-15)
    for got, want in zip(np.degrees(step), (0.2098, -1.2766, 2.556), strict=True):
        assert printed(got, 4, want)
    drift_mm = np.linalg.norm(fk_position(arm, r.q + step) - tip) * 1000
    assert printed(drift_mm, 6, 0.059555)
    # Second order: halving the step quarters the drift, up to the O(h) third-order term.
    half_mm = np.linalg.norm(fk_position(arm, r.q + step / 2) - tip) * 1000
    ratio = drift_mm / half_mm
    assert ratio == pytest.approx(4.0, abs=0.1)
    # ... and that term shrinks with the step: the ratio tends to 4.
    small = [np.linalg.norm(fk_position(arm, r.q + step * f) - tip) for f in (0.01, 0.005)]
    assert abs(small[0] / small[1] - 4) < abs(ratio - 4) + 1e-9
    assert abs(small[0] / small[1] - 4) < 0.01


def test_null_space_demo_from_tables():
    d = tables.nullspace_demo()
    assert d.iterations == 6 and d.rank == 2
    for got, want in zip(d.q_deg, (-7.5005, 67.2642, 15.0619), strict=True):
        assert printed(got, 4, want)
    assert printed(d.tip_m[0], 8, 0.29999971) and printed(d.tip_m[1], 8, 0.19999971)
    for got, want in zip(d.direction, (0.038069, -0.231649, 0.463807), strict=True):
        assert printed(got, 6, want)
    assert np.all(np.abs(d.task_velocity) < half_unit(12))
    for got, want in zip(d.step_deg, (0.2098, -1.2766, 2.556), strict=True):
        assert printed(got, 4, want)
    assert printed(d.drift_mm, 6, 0.059555) and round(d.drift_mm, 2) == 0.06
    assert d.drift_mm / d.half_drift_mm == pytest.approx(4.0, abs=0.1)
    text = tables.format_nullspace()
    for figure in ("6 iterations", "-7.5005", "67.2642", "15.0619", "0.29999971", "0.19999971",
                   "rank 2", "0.038069", "-0.231649", "0.463807", "0.2098", "-1.2766", "2.556",
                   "0.059555"):
        assert figure in text, figure
