"""The readout panel: the numbers of the current solve, as a small HTML table.

Labels use the article's symbols (σ1, σ2, κ, w, det J, λ). Every value cell carries an ``id``
(``ro-<name>``) so a browser test can find it; a figure that is infinite at a singularity is
shown as ∞, never as NaN. κ is highlighted from :data:`KAPPA_SINGULAR` up.
"""

from __future__ import annotations

import functools
import html
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..i18n import N_
from ..kinematics.metrics import Metrics
from ..kinematics.numeric import IKResult, Status
from .messages import translate_message

LABELS = (N_("target"), N_("κ = σ1/σmin"), N_("manipulability w"), N_("°/mm (weakest)"),
          N_("1 mm step at {rate} Hz"), N_("{speed} °/s (servo {limit})"), N_("status"),
          N_("iterations"), N_("residual"), N_("λ (last step)"), N_("tip drift (self-motion)"),
          N_("solve time"))

KAPPA_SINGULAR = 1e3
"""From this condition number up a pose counts as singular for teaching: the readout highlights
κ and the workspace map's κ colour scale tops out here."""

STATUS_TEXT = {
    Status.CONVERGED: N_("converged"),
    Status.UNREACHABLE: N_("out of reach"),
    Status.NOT_CONVERGED: N_("not converged"),
    Status.JOINT_LIMITS: N_("stuck at a joint limit"),
    Status.CRAWLING: N_("crawling (fixed λ)"),
}


def fmt(v: float | None, spec: str) -> str:
    """``v`` formatted with ``spec``; ∞ for infinities, — for missing values. A value that
    prints as zero prints without a minus sign: −0.0001 at 3 decimals is 0.000, not -0.000."""
    if v is None:
        return "—"
    if math.isinf(v):
        return "∞"
    if math.isnan(v):  # never expected: the core reports singularities as inf
        return "—"
    text = format(v, spec)
    if text.lstrip().startswith("-") and not any(
            d in "123456789" for d in text.lower().partition("e")[0]):
        return format(0.0, spec)
    return text


@dataclass(frozen=True)
class Readout:
    """Everything the panel shows for one solve."""

    arm_name: str
    joint_names: tuple[str, ...]
    target_m: tuple[float, ...]
    result: IKResult
    metrics: Metrics
    solve_ms: float
    lam_used: float | None
    drift_mm: float | None = None


# Highlighted cells: red for a singular pose or a target out of reach, amber for a reachable
# target not (yet) reached.
_HIGHLIGHT = {True: "background:#fee2e2;color:#991b1b;font-weight:600;",
              "miss": "background:#fef3c7;color:#92400e;font-weight:600;"}


def readout_html(r: Readout, tr: Callable[[str], str] = str) -> str:
    """The readout table of ``r``, its labels, status and message in the words of ``tr``."""
    m, res = r.metrics, r.result
    status = tr(STATUS_TEXT[res.status])
    bad = res.status is not Status.CONVERGED
    reachable_miss = bad and res.status is not Status.UNREACHABLE
    rows: list[tuple[str, str, str, bool | str]] = []  # (id, label, value, highlight)
    rows.append(("target", tr("target"), "(" + ", ".join(fmt(v, ".4f") for v in r.target_m) + ") m",
                 False))
    for name, q in zip(r.joint_names, np.degrees(res.q).tolist()):
        rows.append((f"q-{name}", name, f"{fmt(q, '8.3f')}°", False))
    for i, s in enumerate(m.sigma.tolist()):
        rows.append((f"sigma{i + 1}", f"σ{i + 1}", fmt(s, ".6f"), False))
    rows.append(("kappa", tr("κ = σ1/σmin"), fmt(m.condition, ".1f"),
                 m.singular or m.condition >= KAPPA_SINGULAR))
    rows.append(("w", tr("manipulability w"), fmt(m.manipulability, ".7f"), False))
    if m.det is not None:
        rows.append(("det", "det J", fmt(m.det, ".7f"), False))
    rows.append(("degmm", tr("°/mm (weakest)"), fmt(m.deg_per_mm_worst, ".3f"), False))
    rows.append(("speed", tr("1 mm step at {rate} Hz").format(rate=format(m.rate_hz, "g")),
                 tr("{speed} °/s (servo {limit})").format(
                     speed=fmt(m.step_speed_deg_s, ',.0f'), limit=format(m.servo_limit_deg_s, "g")),
                 m.over_servo_limit))
    rows.append(("status", tr("status"), status, "miss" if reachable_miss else bad))
    rows.append(("iterations", tr("iterations"), str(res.iterations), False))
    rows.append(("error", tr("residual"), f"{fmt(res.error_m * 1000, '.4g')} mm", False))
    if r.lam_used is not None:
        rows.append(("lambda", tr("λ (last step)"), fmt(r.lam_used, ".4f"), False))
    if r.drift_mm is not None:
        rows.append(("drift", tr("tip drift (self-motion)"), f"{fmt(r.drift_mm, '.6f')} mm", False))
    rows.append(("time", tr("solve time"), f"{fmt(r.solve_ms, '.2f')} ms", False))
    cells = "".join(_row_start(rid, label, hi) + html.escape(value) + "</td></tr>"
                    for rid, label, value, hi in rows)
    color = "#92400e" if reachable_miss else "#991b1b" if bad else "#166534"
    message = (f'<div id="ro-message" style="margin-top:4px;color:{color}">'
               f"{html.escape(translate_message(res.message, tr))}</div>")
    return (f'<div id="readouts" style="font-size:0.85em"><table style="width:100%">{cells}'
            f"</table>{message}</div>")


@functools.lru_cache(maxsize=1024)
def _row_start(rid: str, label: str, highlight: bool | str) -> str:
    """A row's label cell and the opening of its value cell: the same for every solve of an
    arm, so built once (the readout is redrawn on every drag of every tab)."""
    return (f'<tr><td style="padding:1px 8px 1px 0;color:#555">{html.escape(label)}</td>'
            f'<td id="ro-{rid}" style="font-family:monospace;text-align:right;'
            f'{_HIGHLIGHT.get(highlight, "")}">')
