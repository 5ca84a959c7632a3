"""The compiled kernel (numba): FK, the Jacobian, the damped step and the solve loop, written
once and called by the single and the batched solve alike.

Importing this package is cheap: numba and the compiled modules (:mod:`.chain`,
:mod:`.linalg`, :mod:`.step`, :mod:`.loop`, :mod:`.tick`, :mod:`.closed`,
:mod:`.conditioning`) load on the first call
that needs them
(:func:`compiled`), so ``ik-playground --help``, ``arms`` and argument errors never pay for
them. Each compiled function is cached on disk (``@njit(cache=True)``, in ``__pycache__``
beside the source), so only the first call after an install compiles; ``python -m
playground.kinematics.kernel`` compiles everything once (``make`` runs it at install).

Arms travel to compiled code as plain arrays (:func:`arm_data`, built once per arm).
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..arm import Arm


@dataclass(frozen=True, eq=False)
class ArmData:
    """An arm as the arrays the compiled kernel takes (all C-contiguous float64/bool)."""

    origins: np.ndarray   # (n, 4, 4)
    axes: np.ndarray      # (n, 3) unit axes
    tool: np.ndarray      # (4, 4)
    lo: np.ndarray        # (n,) [rad]
    hi: np.ndarray        # (n,) [rad]
    wrap: np.ndarray      # (n,) bool: full-turn joints wrap instead of clamping
    rows: int             # position rows: 2 planar, 3 otherwise
    no_history: dict      # task rows m -> empty history buffers, for solves that record none


_ARMS: dict[int, tuple[Arm, ArmData]] = {}
_SEEDS: dict[int, tuple[Arm, tuple]] = {}


def arm_data(arm: Arm) -> ArmData:
    """``arm``'s arrays, built once per arm object."""
    hit = _ARMS.get(id(arm))
    if hit is None or hit[0] is not arm:
        c = np.ascontiguousarray
        hit = (arm, ArmData(c(arm.origins, dtype=float), c(arm.axes, dtype=float),
                            c(arm.tool, dtype=float), c(arm.lower_rad, dtype=float),
                            c(arm.upper_rad, dtype=float), np.array(arm.full_turn, dtype=bool),
                            arm.position_dim,
                            {m: (np.empty((1, 1, arm.dof)), np.empty((1, 1, 4)),
                                 np.empty((1, 1, m, arm.dof)))
                             for m in (arm.position_dim, arm.position_dim + 3)}))
        _ARMS[id(arm)] = hit
    return hit[1]


def seed_data(arm: Arm) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The restart table as ``(q (S, n), tool position (S, rows), tool rotation (S, 3, 3))``."""
    hit = _SEEDS.get(id(arm))
    if hit is None or hit[0] is not arm:
        from ..seeds import _seed_table

        qs, poses = _seed_table(arm)
        c = np.ascontiguousarray
        hit = (arm, (c(qs), c(poses[:, : arm.position_dim, 3]), c(poses[:, :3, :3])))
        _SEEDS[id(arm)] = hit
    return hit[1]


_PACKS: dict[int, tuple] = {}


def arm_pack(arm: Arm) -> tuple[np.ndarray, np.ndarray]:
    """``(the arm, the seed table)`` each as one read-only float array, built once per arm
    object, as :func:`.loop.solve_one` and :func:`.loop.tool_offsets` take them (numba's
    dispatch costs per argument). The arm: ``n``, ``rows``, the reach shells of position
    and of pose targets (center, inner, outer), origins, axes, tool, limits, wrap flags."""
    hit = _PACKS.get(id(arm))
    if hit is None or hit[0] is not arm:
        a = arm_data(arm)
        shells = []
        for shell in (arm.reach, arm.wrist_reach or arm.reach):
            center = [float(c) for c in shell.center_m] + [0.0] * (3 - len(shell.center_m))
            shells += center + [float(shell.inner_m), float(shell.outer_m)]
        pack = np.concatenate([[arm.dof, a.rows], shells, a.origins.ravel(), a.axes.ravel(),
                               a.tool.ravel(), a.lo, a.hi, a.wrap.astype(float)])
        sq, sp, sR = seed_data(arm)
        seeds = np.concatenate([sq.ravel(), sp.ravel(), sR.ravel()])
        for x in (pack, seeds):
            x.setflags(write=False)
        hit = (arm, (pack, seeds))
        _PACKS[id(arm)] = hit
    return hit[1]


_SOURCES = ("linalg.py", "chain.py", "step.py", "loop.py", "tick.py", "closed.py",
            "conditioning.py")


def _drop_stale_cache() -> None:
    """Delete numba's disk cache of this package when any of its sources changed.

    numba keys each cached function on its own file's timestamp only, so an edit of
    ``step.py`` would leave ``loop.py``'s cached machine code calling the old step. A hash of
    every source, kept beside the cache, catches that (once per process, ~0.1 ms).
    """
    here = Path(__file__).parent
    digest = hashlib.sha256(b"".join((here / f).read_bytes() for f in _SOURCES)).hexdigest()
    cache = here / "__pycache__"
    stamp = cache / "kernel-sources.sha256"
    try:
        if stamp.read_text() == digest:
            return
    except OSError:
        pass
    for f in list(cache.glob("*.nbi")) + list(cache.glob("*.nbc")):
        f.unlink(missing_ok=True)
    try:
        cache.mkdir(exist_ok=True)
        stamp.write_text(digest)
    except OSError:   # a read-only install: numba then caches elsewhere or not at all
        pass


class _Compiled:
    """The compiled modules, imported on first use."""

    def __init__(self):
        _drop_stale_cache()
        from . import chain, closed, conditioning, linalg, loop, step, tick

        self.chain, self.linalg, self.loop, self.step = chain, linalg, loop, step
        self.tick, self.closed, self.conditioning = tick, closed, conditioning


_COMPILED: list[_Compiled] = []


def compiled() -> _Compiled:
    """The compiled modules (imports numba on the first call)."""
    if not _COMPILED:
        _COMPILED.append(_Compiled())
    return _COMPILED[0]


def chain_one(arm: Arm, q) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(points (n+1, 3): every joint then the tool, world axes (n, 3), tool pose (4, 4))``
    of one configuration ``q`` [rad]."""
    a = arm_data(arm)
    n = arm.dof
    pts, zs, T = np.empty((n + 1, 3)), np.empty((n, 3)), np.empty((4, 4))
    compiled().chain.chain(a.origins, a.axes, a.tool, np.asarray(q, dtype=float), pts, zs, T)
    return pts, zs, T


def full_jacobian_one(arm: Arm, q) -> np.ndarray:
    """``[J_v; J_ω]`` (6, n) of one configuration."""
    pts, zs, _ = chain_one(arm, q)
    J = np.empty((6, arm.dof))
    compiled().chain.jacobian(pts, zs, 3, True, J)
    return J


def kernel_for(arm: Arm):
    """A callable ``kernel(q) -> (J_v columns, J_ω columns, tip, tool rotation columns)`` for
    one configuration, each as tuples of floats (the interface of the former float kernel)."""

    def kernel(q):
        pts, zs, T = chain_one(arm, q)
        n = arm.dof
        jv = []
        for i in range(n):
            r = pts[n] - pts[i]
            z = zs[i]
            jv.append((float(z[1] * r[2] - z[2] * r[1]), float(z[2] * r[0] - z[0] * r[2]),
                       float(z[0] * r[1] - z[1] * r[0])))
        return (jv, [tuple(v) for v in zs.tolist()], tuple(T[:3, 3].tolist()),
                tuple(tuple(T[:3, k].tolist()) for k in range(3)))

    return kernel


def rotation_error_one(R_target: np.ndarray, T: np.ndarray) -> float:
    """The angle [rad] of ``log(R_target · Rᵀ)``, R the rotation of the pose ``T``."""
    out = np.empty(3)
    compiled().chain.rotation_vector(np.ascontiguousarray(R_target, dtype=float), T, out)
    return math.sqrt(float(out @ out))


def warm() -> None:
    """Compile (or load from the disk cache) every compiled function, by one solve of each
    kind: position and pose targets, every solver, an objective, a batch, the metrics, a
    controller tick, the closed forms."""
    from ..arm import get_arm
    from ..control import Controller
    from ..loop import solve_numeric, solve_numeric_batch
    from ..metrics import metrics
    from ..nullspace import NullSpaceObjective
    from ..options import SolverOptions

    for name in ("planar3", "arm6"):
        arm = get_arm(name)
        T = chain_one(arm, arm.home)[2]
        R = T[:3, :3] if arm.task == "pose" else None
        p = T[: arm.position_dim, 3]
        for solver in ("pinv", "dls", "adaptive"):
            opts = SolverOptions(solver=solver, restarts=1)
            solve_numeric(arm, p, R, q0=arm.home, options=opts, history=True)
        solve_numeric_batch(arm, p[None], None if R is None else R[None], q0=arm.home)
        metrics(arm, arm.home)
        Controller(arm, arm.home).tick(p)
    arm = get_arm("planar3")
    solve_numeric(arm, [0.3, 0.2], objective=NullSpaceObjective("limits"))
    from ..solve import solve_analytic

    for name in ("planar2", "desk3", "arm6"):
        arm = get_arm(name)
        T = chain_one(arm, arm.home)[2]
        solve_analytic(arm, T[: arm.position_dim, 3], T[:3, :3] if name == "arm6" else None)
