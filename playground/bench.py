"""Solver benchmark: success rate and time per solve on random reachable targets.

Targets come from configurations drawn uniformly within the joint limits (fixed seed), so every
target has at least one answer within the limits. *Cold* solves start from the arm's home
pose; *warm* ones from the true configuration perturbed by N(0, 3°) per joint — the
interactive case, where the last answer seeds the next. A solve counts as a success when it
reports ``converged`` with an answer within the limits whose tool pose matches the target
(checked again here by forward kinematics). Times are wall-clock per call, on whatever machine
runs this; batched figures solve all targets in one vectorised call (the median of three).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import numpy as np

from .kinematics.arm import PRESETS, Arm, get_arm
from .kinematics.fk import fk_pose
from .kinematics.numeric import solve_numeric_batch
from .kinematics.rotations import rotation_error
from .kinematics.solve import ANALYTIC_ARMS, default_options, solve

WARM_SIGMA_RAD = float(np.radians(3.0))


@dataclass(frozen=True)
class BenchRow:
    arm: str
    solver: str
    start: str               # "cold" or "warm"
    n: int
    success: float           # fraction
    median_us: float
    p99_us: float
    iterations_median: float
    batched_per_s: float | None


def make_targets(arm: Arm, n: int, seed: int):
    """(q_true, positions, rotations or None) for ``n`` random configurations within limits."""
    rng = np.random.default_rng(seed)
    q = arm.random_q(rng, n)
    T = fk_pose(arm, q)
    R = T[:, :3, :3] if arm.task == "pose" else None
    return q, T[:, : arm.position_dim, 3], R, rng


def _matches(arm: Arm, q: np.ndarray, p: np.ndarray, R) -> np.ndarray:
    T = fk_pose(arm, q)
    ok = np.linalg.norm(T[..., : arm.position_dim, 3] - p, axis=-1) < 1e-5
    if R is not None:
        ok &= np.linalg.norm(rotation_error(R, T[..., :3, :3]), axis=-1) < 1e-4
    return ok & arm.within_limits(q)


BATCH_RUNS = 3   # timed batched calls per row; the figure is their median


def _batched_call(arm: Arm, solver: str, p, R, q0) -> None:
    if solver == "analytic":
        from .kinematics import analytic

        if arm.name == "planar2":
            l1, l2 = arm.link_lengths_m
            analytic.planar2_ik(l1, l2, p[:, 0], p[:, 1])
        elif arm.name == "desk3":
            analytic.desk3_ik(arm, p)
        else:
            T = np.broadcast_to(np.eye(4), (len(p), 4, 4)).copy()
            T[:, :3, :3], T[:, :3, 3] = R, p
            analytic.arm6_ik(arm, T)
        return
    solve_numeric_batch(arm, p, R, q0=q0, options=default_options(solver))


def _batched_rate(arm: Arm, solver: str, p, R, q0) -> float:
    """Targets per second of one batched call over all targets: the median of BATCH_RUNS
    calls, after a warm-up call on a slice (the first call pays for page faults and caches,
    which made single-call figures vary by 2x between runs)."""
    k = min(len(p), 100)
    _batched_call(arm, solver, p[:k], None if R is None else R[:k], q0[:k])
    rates = []
    for _ in range(BATCH_RUNS):
        t = time.perf_counter()
        _batched_call(arm, solver, p, R, q0)
        rates.append(len(p) / (time.perf_counter() - t))
    return float(np.median(rates))


def bench_arm(arm: Arm, solver: str, n: int, seed: int, start: str) -> BenchRow:
    q_true, p, R, rng = make_targets(arm, n, seed)
    if start == "warm":
        q0s = arm.clip(q_true + rng.normal(0.0, WARM_SIGMA_RAD, q_true.shape))
    else:
        q0s = np.broadcast_to(arm.home, q_true.shape)
    times = np.empty(n)
    iters = np.empty(n)
    answers = np.empty_like(q_true)
    converged = np.zeros(n, bool)
    for i in range(n):
        rot = None if R is None else R[i]
        t = time.perf_counter()
        r = solve(arm, p[i], rot, solver=solver, q0=q0s[i])
        times[i] = time.perf_counter() - t
        iters[i] = r.iterations
        answers[i] = r.q
        converged[i] = r.converged
    ok = converged & _matches(arm, answers, p, R)
    rate = _batched_rate(arm, solver, p, R, q0s)
    return BenchRow(arm.name, solver, start, n, float(ok.mean()),
                    float(np.median(times) * 1e6), float(np.percentile(times, 99) * 1e6),
                    float(np.median(iters)), rate)


def run(arms: list[str], n: int, seed: int, solvers=("analytic", "pinv", "dls", "adaptive"),
        starts=("cold", "warm")) -> list[BenchRow]:
    rows = []
    for name in arms:
        arm = get_arm(name)
        for solver in solvers:
            if solver == "analytic" and name not in ANALYTIC_ARMS:
                continue
            for start in starts:
                if solver == "analytic" and start == "warm":
                    continue  # a closed form does not depend on where it starts
                rows.append(bench_arm(arm, solver, n, seed, start))
    return rows


def format_rows(rows: list[BenchRow]) -> str:
    head = (f"{'arm':<8} {'solver':<9} {'start':<5} {'n':>6} {'success':>8} {'median µs':>10} "
            f"{'p99 µs':>9} {'iters':>6} {'batched /s':>12}")
    lines = [head]
    for r in rows:
        rate = f"{r.batched_per_s:12,.0f}" if r.batched_per_s else f"{'—':>12}"
        lines.append(f"{r.arm:<8} {r.solver:<9} {r.start:<5} {r.n:>6} {r.success:8.2%} "
                     f"{r.median_us:10.0f} {r.p99_us:9.0f} {r.iterations_median:6.0f} {rate}")
    return "\n".join(lines)


def rows_as_dicts(rows: list[BenchRow]) -> list[dict]:
    return [asdict(r) for r in rows]


ALL_ARMS = tuple(PRESETS)
