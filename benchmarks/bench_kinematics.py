"""Solver benchmark: success rate, median and p99 time per single solve, batched rate.

Runs the same measurement as ``ik-playground bench`` and prints the table plus each figure
against the project's target for it. Usage:

    python benchmarks/bench_kinematics.py [--n 10000] [--seed 1] [--arm all] [--json FILE]
    python benchmarks/bench_kinematics.py --linalg   # the kernel's SVD against LAPACK's
    python benchmarks/bench_kinematics.py --costs    # only the fixed-cost and metrics lines

``--linalg`` times, inside compiled code, the kernel's hand-written SVD (one-sided Jacobi)
and Cholesky solve against ``np.linalg.svd`` (numba binds it to scipy's LAPACK; scipy must
be installed for this comparison only).
"""

from __future__ import annotations

import argparse
import json
import os
import platform

from playground import bench

TARGETS = [
    # (description, predicate over rows)
    ("every solver's single-solve p99 ≤ 1000 µs",
     lambda rows: [(f"{r.arm}/{r.solver}/{r.start}", r.p99_us, r.p99_us <= 1000) for r in rows]),
    ("default solver (adaptive) cold success ≥ 99.5 % (planar2, planar3, desk3), ≥ 99 % (arm6)",
     lambda rows: [(f"{r.arm}", r.success, r.success >= (0.99 if r.arm == "arm6" else 0.995))
                   for r in rows if r.solver == "adaptive" and r.start == "cold"]),
    ("batched: planar2 analytic ≥ 5e6/s, arm6 analytic ≥ 1e5/s, planar3 adaptive ≥ 5e4/s",
     lambda rows: [(f"{r.arm}/{r.solver}", r.batched_per_s, r.batched_per_s >= need)
                   for r in rows for (a, s, need) in (("planar2", "analytic", 5e6),
                                                      ("arm6", "analytic", 1e5),
                                                      ("planar3", "adaptive", 5e4))
                   if r.arm == a and r.solver == s and r.start == "cold"]),
]


def linalg_comparison(runs: int = 7, reps: int = 20_000) -> None:
    """Median µs per call of the kernel's SVD and Cholesky solve and of LAPACK's SVD."""
    import time

    import numpy as np
    from numba import njit

    from playground.kinematics.kernel import compiled

    lin = compiled().linalg

    @njit
    def lapack(A, e, reps):
        acc = 0.0
        for _ in range(reps):
            acc += np.linalg.svd(A, full_matrices=False)[1][-1]
        return acc

    @njit
    def jacobi(A, e, reps):
        acc = 0.0
        for _ in range(reps):
            acc += lin.svd(A)[1][-1]
        return acc

    @njit
    def cholesky(A, e, reps):
        out = np.empty(A.shape[1])
        acc = 0.0
        for _ in range(reps):
            lin.gram_step(A, e, 0.0, False, 0.04, 0.5, out)
            acc += out[0]
        return acc

    rng = np.random.default_rng(1)
    for shape in ((2, 3), (3, 3), (3, 6), (6, 6)):
        A, e = rng.normal(0.0, 0.2, shape), rng.normal(0.0, 0.01, shape[0])
        for name, f in (("LAPACK SVD", lapack), ("Jacobi SVD", jacobi), ("Cholesky", cholesky)):
            f(A, e, 10)
            times = []
            for _ in range(runs):
                t = time.perf_counter()
                f(A, e, reps)
                times.append((time.perf_counter() - t) / reps * 1e6)
            print(f"{shape[0]}x{shape[1]} {name:<10}: median {np.median(times):5.2f} µs, "
                  f"p99 {np.percentile(times, 99):5.2f} µs per call ({runs} runs of {reps:,})")


def _median_p99(times) -> str:
    import numpy as np

    return (f"median {np.median(times) * 1e6:6.1f} µs, "
            f"p99 {np.percentile(times, 99) * 1e6:6.1f} µs")


def fixed_cost(n: int = 2000) -> None:
    """Median and p99 µs of a solve that takes no step: solve() from the exact answer of each
    of ``n`` random targets (validation, reach check, one error evaluation, the result), without
    and with ``history=True`` (the app asks for it on every numeric solve)."""
    import time

    import numpy as np

    from playground.kinematics.arm import get_arm
    from playground.kinematics.fk import fk_pose
    from playground.kinematics.solve import DEFAULT_SOLVER, solve

    print(f"per-call fixed cost ({DEFAULT_SOLVER}, 0 iterations, n = {n}):")
    for name in bench.ALL_ARMS:
        arm = get_arm(name)
        q = arm.random_q(np.random.default_rng(2), n)
        T = fk_pose(arm, q)
        times = np.empty((2, n))
        for i in range(n):
            R = T[i, :3, :3] if arm.task == "pose" else None
            p = T[i, : arm.position_dim, 3]
            for h in (0, 1):
                t = time.perf_counter()
                r = solve(arm, p, R, q0=q[i], history=bool(h))
                times[h, i] = time.perf_counter() - t
                assert r.iterations == 0, r.message
        print(f"  {name:<8} {_median_p99(times[0])}; history=True {_median_p99(times[1])}")


def metrics_cost(n: int = 2000) -> None:
    """Median and p99 µs of ``metrics(arm, q)`` for one pose (the server calls it on every
    drag), over ``n`` random poses within the limits."""
    import time

    import numpy as np

    from playground.kinematics.arm import get_arm
    from playground.kinematics.metrics import metrics

    print(f"metrics(arm, q), one pose (n = {n}):")
    for name in bench.ALL_ARMS:
        arm = get_arm(name)
        qs = arm.random_q(np.random.default_rng(3), n)
        metrics(arm, qs[0])
        times = np.empty(n)
        for i, q in enumerate(qs):
            t = time.perf_counter()
            metrics(arm, q)
            times[i] = time.perf_counter() - t
        print(f"  {name:<8} {_median_p99(times)}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10_000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--arm", default="all")
    ap.add_argument("--json", help="also write the rows to this file")
    ap.add_argument("--linalg", action="store_true",
                    help="only compare the kernel's SVD with LAPACK's (needs scipy)")
    ap.add_argument("--costs", action="store_true",
                    help="only the fixed-cost and metrics lines, not the table")
    args = ap.parse_args()
    if args.linalg:
        linalg_comparison()
        return
    arms = list(bench.ALL_ARMS) if args.arm == "all" else [args.arm]
    print(f"# {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"python {platform.python_version()}, n = {args.n}, seed = {args.seed}, "
          f"load average {os.getloadavg()[0]:.1f}")
    fixed_cost(min(args.n, 2000))
    metrics_cost(min(args.n, 2000))
    if args.costs:
        return
    rows = bench.run(arms, args.n, args.seed)
    print(bench.format_rows(rows))
    print()
    for title, check in TARGETS:
        print(f"target: {title}")
        for name, value, ok in check(rows):
            print(f"  {'ok  ' if ok else 'MISS'} {name}: {value:,.4g}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(bench.rows_as_dicts(rows), fh, indent=2)


if __name__ == "__main__":
    main()
