"""What a numeric or analytic solve returns: the status, the answer, and its history."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from .errors import NotConverged, UnreachableTarget
from .options import Status
from .records import quick_init


@quick_init
@dataclass(frozen=True)
class Iterate:
    """One iteration of a numeric solve, as recorded in ``IKResult.history``."""

    q: np.ndarray        # the iterate [rad], before its step
    error_m: float       # position error ‖e_p‖ [m]
    error_rad: float     # orientation error [rad] (0 for position targets)
    lam: float           # damping used for the step from this iterate [m]
    step_rad: float      # ‖Δq‖ of that step [rad] (0 for the last iterate)
    jacobian: list = field(repr=False, compare=False)   # J here, as rows

    @cached_property
    def sigma_min(self) -> float:
        """The smallest singular value of J here, computed when first asked for (a solve
        records every iterate, and the direct solve of the step needs no SVD)."""
        return float(np.linalg.svd(np.array(self.jacobian, dtype=float), compute_uv=False)[-1])


@quick_init
@dataclass(frozen=True)
class IKResult:
    """The outcome of a solve. ``status`` says whether ``q`` is an answer; nothing is silent."""

    status: Status
    q: np.ndarray
    iterations: int
    error_m: float
    error_rad: float = 0.0
    message: str = ""
    solver: str = "adaptive"
    history: tuple[Iterate, ...] | None = None
    solutions: tuple = ()            # analytic: every Solution, preferred first
    branch: str | None = None        # analytic: the branch chosen
    target_m: np.ndarray | None = None

    @property
    def converged(self) -> bool:
        return self.status is Status.CONVERGED

    def raise_for_status(self) -> IKResult:
        """Return self if converged; raise UnreachableTarget or NotConverged (with self) if not."""
        if self.status is Status.UNREACHABLE:
            raise UnreachableTarget(self.message, miss_m=np.nan, reach_m=np.nan,
                                    side="unknown", result=self)
        if self.status is not Status.CONVERGED:
            raise NotConverged(self.message, result=self)
        return self


@quick_init
@dataclass(frozen=True)
class BatchResult:
    """Batched numeric solve: one row per target."""

    q: np.ndarray            # (B, n)
    converged: np.ndarray    # (B,) bool, converged and within limits
    iterations: np.ndarray   # (B,)
    error_m: np.ndarray      # (B,)
    error_rad: np.ndarray    # (B,)
