"""How well-conditioned a pose is: singular values, condition number, Yoshikawa's index.

With the SVD ``J = U Σ Vᵀ`` (``σ1 ≥ σ2 ≥ …``):

* condition number ``κ = σ1 / σ_min`` — infinite at a singularity, which is decided by one rule
  everywhere (the readout, the plots, the maps): ``σ_min ≤`` :func:`singular_tolerance`;
* Yoshikawa's manipulability ``w = √det(J Jᵀ) = σ1·σ2·…`` (``= |det J|`` for a square ``J``);
* the "gear ratio" of the position Jacobian: moving the tool 1 mm along the weakest direction
  takes ``1 / σ_min`` rad per meter, i.e. ``degrees(1e-3 / σ_min)`` degrees per millimeter;
* the joint speed a one-step command implies: that many degrees in one control period.

>>> from playground.kinematics.arm import get_arm
>>> m = metrics(get_arm("planar2"), np.radians([30.0, 2.0]))
>>> round(float(m.sigma[1]), 6), round(m.deg_per_mm_worst, 1), round(m.deg_per_mm_best, 2)
(0.00275, 20.8, 0.15)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .arm import TASKS, Arm
from .errors import InvalidInput
from .fk import check_finite, check_positive, check_q
from .jacobian import full_jacobian, position_jacobian
from .kernel import arm_data, compiled
from .records import quick_init

_EPS = float(np.finfo(float).eps)

SERVO_LIMIT_DEG_S = 400.0
"""A typical hobby servo's no-load speed [°/s]."""


def rank_tolerance(sigma_max, shape: tuple[int, int]) -> np.ndarray:
    """Singular values at or below this are round-off *of J*: ``max(m, n) · ε · σ1`` (numpy's
    rule). The pseudo-inverse drops them; whether a pose is singular is :func:`is_singular`."""
    return max(shape) * _EPS * np.asarray(sigma_max)


SINGULAR_RTOL = math.sqrt(float(np.finfo(float).eps))
"""√ε ≈ 1.5e-8: how well a solved pose's angles are known at a fold.

At full stretch the tool's distance is ``r ≈ L1 + L2 − c·θ2²``: the angle is quadratic in the
data, so a cosine known to ε (the closed form's ``acos``) or a residual at round-off (Newton's)
leaves ``θ2`` uncertain by ``√ε``, and ``σ_min ∝ sin θ2`` with it. A σ_min below ``√ε · σ1``
is therefore the same pose as σ_min = 0, and must read the same."""


def singular_tolerance(sigma_max, shape: tuple[int, int]) -> np.ndarray:
    """The one rule for "singular": ``σ_min ≤ max(m, n) · √ε · σ1`` (κ ≥ 1/(max(m, n)·√ε),
    about 3e7 for a 2-row Jacobian). Used by the readout, the plots and the maps alike."""
    return max(shape) * SINGULAR_RTOL * np.asarray(sigma_max)


def is_singular(sigma: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Whether σ (descending, batched over leading axes) is of a singular pose; a Jacobian with
    more rows than columns always is (some direction has no singular value at all)."""
    sigma = np.asarray(sigma)
    if shape[0] > shape[1]:
        return np.ones(sigma.shape[:-1], dtype=bool)
    return sigma[..., -1] <= singular_tolerance(sigma[..., 0], shape)


def singular_values(J: np.ndarray) -> np.ndarray:
    """σ1 ≥ σ2 ≥ … of ``J`` (batched over leading axes)."""
    return np.linalg.svd(J, compute_uv=False)


def condition_number(sigma: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """``σ1 / σ_min``, and ``inf`` at a singularity (:func:`is_singular`)."""
    smax, smin = sigma[..., 0], sigma[..., -1]
    singular = is_singular(sigma, shape)
    with np.errstate(divide="ignore", invalid="ignore"):
        kappa = np.where(singular, np.inf, smax / np.where(singular, 1.0, smin))
    return kappa


def manipulability(sigma: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Yoshikawa's ``w = √det(J Jᵀ)``: the product of the singular values (0 if rows > cols)."""
    m, n = shape
    if m > n:
        return np.zeros(sigma.shape[:-1])
    return np.prod(sigma, axis=-1)


def deg_per_mm(sigma: np.ndarray, shape: tuple[int, int] | None = None) -> np.ndarray:
    """Joint motion per millimeter of tool motion along each singular direction [°/mm].

    ``inf`` where σ is zero, and, given the Jacobian's ``shape``, wherever σ is at or below
    :func:`singular_tolerance` (the same rule as κ): no joint motion moves the tool that way.
    """
    sigma = np.asarray(sigma, dtype=float)
    if shape is not None:
        sigma = np.where(sigma <= singular_tolerance(sigma[..., :1], shape), 0.0, sigma)
    with np.errstate(divide="ignore"):
        return np.degrees(1e-3 / sigma)


def step_speed_deg_s(dq_rad: np.ndarray, rate_hz: float) -> np.ndarray:
    """The joint speed ``|Δq| · rate`` [°/s] of executing the step ``Δq`` in one control period."""
    return np.degrees(np.linalg.norm(dq_rad, axis=-1)) * rate_hz


@quick_init
@dataclass(frozen=True)
class Metrics:
    """Conditioning of one pose.

    ``sigma``, ``condition``, ``manipulability`` and ``det`` are of the task Jacobian (2 rows for
    planar arms, 3 for desk3, 6 for arm6). The gear ratios and the ellipsoid are of the position
    rows, because degrees per millimeter only make sense for positions.
    """

    sigma: np.ndarray             # task Jacobian singular values, descending
    condition: float              # κ = σ1/σ_min, inf at a singularity
    manipulability: float         # w = √det(J Jᵀ)
    det: float | None             # det J when J is square
    position_sigma: np.ndarray    # singular values of the position rows
    ellipsoid_axes: np.ndarray    # columns: principal directions of the position ellipsoid
    deg_per_mm_worst: float       # along the weakest position direction [°/mm] (inf: singular)
    deg_per_mm_best: float        # along the strongest position direction [°/mm]
    step_speed_deg_s: float       # joint speed for a `step_mm` step along the weakest direction
    step_mm: float
    rate_hz: float
    servo_limit_deg_s: float

    @property
    def singular(self) -> bool:
        return not np.isfinite(self.condition)

    @property
    def over_servo_limit(self) -> bool:
        return not self.step_speed_deg_s <= self.servo_limit_deg_s


def metrics(arm: Arm, q, *, step_mm: float = 1.0, rate_hz: float = 100.0,
            servo_limit_deg_s: float = SERVO_LIMIT_DEG_S, task: str | None = None) -> Metrics:
    """Conditioning of configuration ``q`` [rad] of ``arm``.

    Args:
        step_mm: the tool step used for the one-step joint-speed figure [mm].
        rate_hz: control rate the step must be done within [Hz].
        servo_limit_deg_s: the servo speed to compare against [°/s].
        task: ``"xy"``, ``"xyz"`` or ``"pose"``; the arm's own task by default.
    """
    q = check_q(arm, q)
    step_mm = check_positive("step_mm", step_mm, "mm")
    rate_hz = check_positive("rate_hz", rate_hz, "Hz")
    servo_limit_deg_s = check_positive("servo_limit_deg_s", servo_limit_deg_s, "°/s")
    if q.ndim != 1:
        raise InvalidInput(f"metrics() takes one configuration of {arm.dof} angles, got shape "
                           f"{q.shape} (use metric_map for many)")
    task = task or arm.task
    if task not in TASKS:
        raise InvalidInput(f"unknown task {task!r}; expected one of {', '.join(TASKS)}")
    pose = task == "pose"
    if arm.position_dim <= arm.dof:
        sigma, psig, u, det = conditioning_one(arm, q, pose)
    else:   # fewer joints than position rows: U is completed by LAPACK's full SVD
        sigma, psig, u, det = conditioning_numpy(arm, q, pose)
    m, n = (6 if pose else arm.position_dim), arm.dof
    s_max, s_min = float(sigma[0]), float(sigma[-1])
    condition = math.inf if s_min <= max(m, n) * SINGULAR_RTOL * s_max else s_max / s_min
    p_max, p_min = float(psig[0]), float(psig[-1])
    p_tol = max(arm.position_dim, n) * SINGULAR_RTOL * p_max   # singular_tolerance, in floats
    # A position direction with no singular value at all (rows > cols) is unreachable too.
    worst = math.inf if (p_min <= p_tol or arm.position_dim > n) else math.degrees(1e-3 / p_min)
    best = math.inf if p_max <= p_tol else math.degrees(1e-3 / p_max)
    return Metrics(
        sigma=sigma,
        condition=condition,
        manipulability=0.0 if m > n else math.prod(sigma.tolist()),
        det=det,
        position_sigma=psig,
        ellipsoid_axes=u,
        deg_per_mm_worst=worst,
        deg_per_mm_best=best,
        step_speed_deg_s=worst * step_mm * rate_hz,
        step_mm=step_mm,
        rate_hz=rate_hz,
        servo_limit_deg_s=servo_limit_deg_s,
    )


def conditioning_one(arm: Arm, q: np.ndarray, pose: bool) -> tuple:
    """``(σ of the task Jacobian, σ of its position rows, their U, det J or None)`` of one
    configuration, by one compiled call (:mod:`.kernel.conditioning`; needs as many joints
    as position rows). :func:`conditioning_numpy` is the same in numpy; tests hold the two
    together."""
    a = arm_data(arm)
    n, rows = arm.dof, a.rows
    sigma, psig, u = np.empty(min(6 if pose else rows, n)), np.empty(rows), np.empty((rows, rows))
    det = compiled().conditioning.conditioning(a.origins, a.axes, a.tool, q, rows, pose,
                                                sigma, psig, u)
    return sigma, psig, u, (None if math.isnan(det) else det)


def conditioning_numpy(arm: Arm, q: np.ndarray, pose: bool) -> tuple:
    """:func:`conditioning_one` by numpy's Jacobian and LAPACK (any shape of J)."""
    full = full_jacobian(arm, q)
    jp = full[: arm.position_dim]
    J = full if pose else jp
    u, psig, _ = np.linalg.svd(jp)
    sigma = psig if J is jp else singular_values(J)
    m, n = J.shape
    return sigma, psig, u, (float(np.linalg.det(J)) if m == n else None)


def metric_map(arm: Arm, q: np.ndarray, which: str = "manipulability") -> np.ndarray:
    """A batched metric over configurations ``q`` of shape ``(..., n)`` (for workspace maps).

    ``which``: ``"manipulability"`` (w), ``"condition"`` (κ, inf at singularities) or
    ``"sigma_min"``. Uses the position Jacobian. Where :func:`is_singular` holds, w and σ_min
    are 0 and κ is inf, as the readout shows them.
    """
    if which not in METRIC_NAMES:
        raise InvalidInput(f"unknown metric {which!r}; expected one of {', '.join(METRIC_NAMES)}")
    q = _check_q_grid(arm, q)
    J = position_jacobian(arm, q)
    sigma = singular_values(J)
    shape = J.shape[-2:]
    if which == "condition":
        return condition_number(sigma, shape)
    value = manipulability(sigma, shape) if which == "manipulability" else sigma[..., -1]
    return np.where(is_singular(sigma, shape), 0.0, value)


METRIC_NAMES = ("manipulability", "condition", "sigma_min")


def _check_q_grid(arm: Arm, q) -> np.ndarray:
    """:func:`check_q` for configurations of shape ``(..., n)`` with any leading axes."""
    arr = check_finite("joint angles", q, f"shape (..., {arm.dof}) in rad for {arm.name}")
    if arr.ndim == 0 or arr.shape[-1] != arm.dof:
        raise InvalidInput(f"{arm.name} has {arm.dof} joints; got joint angles of shape "
                           f"{arr.shape}, expected (..., {arm.dof})")
    return arr
