"""Workspace maps: the batched map agrees with metrics() cell by cell, holds no NaN, and its
minima lie on the singular circles where det J = L1·L2·sin θ2 = 0."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from playground.kinematics.arm import get_arm, planar_arm
from playground.kinematics.errors import InvalidInput
from playground.kinematics.fk import fk_position
from playground.kinematics.jacobian import position_jacobian
from playground.kinematics.maps import (
    FILL,
    MAP_METRICS,
    planar_metric_map,
    planar_poses,
    singular_radii,
)
from playground.kinematics.metrics import metric_map, metrics

PLANAR2 = get_arm("planar2")
PLANAR3 = get_arm("planar3")
L1, L2 = 0.20, 0.15


def _metric_of(m, which):
    return {"manipulability": m.manipulability, "condition": m.condition,
            "sigma_min": float(m.sigma[-1])}[which]


@pytest.mark.parametrize("arm", [PLANAR2, PLANAR3], ids=["planar2", "planar3"])
@pytest.mark.parametrize("which", MAP_METRICS)
@pytest.mark.parametrize("branch", ["down", "up"])
def test_cells_match_metrics(arm, which, branch):
    m = planar_metric_map(arm, which, branch, n=96)
    assert m.values.shape == m.mask.shape == (96, 96)
    assert not np.any(np.isnan(m.values))
    assert np.all(m.values[~m.mask] == FILL[which])
    rng = np.random.default_rng(4)
    cells = np.argwhere(m.mask)
    for i, j in cells[rng.choice(len(cells), 40, replace=False)]:
        expected = _metric_of(metrics(arm, m.q_rad[i, j]), which)
        assert m.values[i, j] == pytest.approx(expected, rel=1e-9, abs=1e-15)
        # The cell's pose puts the tool on the cell's point.
        tip = fk_position(arm, m.q_rad[i, j])
        assert np.allclose(tip, (m.xs_m[j], m.ys_m[i]), atol=1e-9)
        assert arm.within_limits(m.q_rad[i, j])


def test_branches_and_grid_layout():
    down = planar_metric_map(PLANAR2, "manipulability", "down", n=64)
    up = planar_metric_map(PLANAR2, "manipulability", "up", n=64)
    assert np.all(down.q_rad[down.mask][:, 1] >= 0) and np.all(up.q_rad[up.mask][:, 1] <= 0)
    # det J depends on θ2 only through |sin θ2|: both branches give the same w map.
    assert np.allclose(down.values, up.values, atol=1e-12)
    assert down.xs_m[0] == -down.extent_m and np.all(np.diff(down.ys_m) > 0)
    assert down.extent_m == pytest.approx(1.05 * 0.35)
    # values[i, j] belongs to (xs[j], ys[i]): the map is symmetric about the x axis but the
    # row index is y.
    r = np.hypot(*np.meshgrid(down.xs_m, down.ys_m))
    expected_mask = (r >= L1 - L2 - 1e-9) & (r <= L1 + L2 + 1e-9)
    assert np.array_equal(down.mask, expected_mask)
    wide = planar_metric_map(PLANAR2, "manipulability", n=8, extent_m=1.0)
    assert wide.extent_m == 1.0 and wide.n == 8


def test_w_is_L1_L2_sin_theta2_everywhere():
    m = planar_metric_map(PLANAR2, "manipulability", n=128)
    q = m.q_rad[m.mask]
    assert np.allclose(m.values[m.mask], L1 * L2 * np.abs(np.sin(q[:, 1])), atol=1e-15)
    dets = np.linalg.det(position_jacobian(PLANAR2, q))
    assert np.allclose(m.values[m.mask], np.abs(dets), atol=1e-15)
    lo, hi = m.finite_range()
    assert hi == pytest.approx(L1 * L2, rel=1e-3)         # θ2 = 90° at r = √(L1² + L2²)
    assert 0 <= lo < 0.05 * hi                            # cells next to the circles


def test_singular_radii():
    assert singular_radii(PLANAR2) == (0.05, 0.35)
    assert singular_radii(PLANAR3) == (0.05, 0.15, 0.25, 0.45)
    # Every collinear pose of planar3 is singular and its tip lies on one of those circles.
    for t2 in (0.0, np.pi):
        for t3 in (0.0, np.pi):
            q = np.array([0.3, t2, t3])
            sigma = metrics(PLANAR3, q).sigma
            assert sigma[-1] < 1e-12
            r = float(np.linalg.norm(fk_position(PLANAR3, q)))
            assert min(abs(r - c) for c in singular_radii(PLANAR3)) < 1e-12
    with pytest.raises(InvalidInput, match="not a planar chain"):
        singular_radii(get_arm("desk3"))


def test_w_vanishes_and_kappa_explodes_on_the_singular_circles():
    phi = np.linspace(-np.pi, np.pi, 721)
    for r in singular_radii(PLANAR2):
        for branch in ("down", "up"):
            q, ok = planar_poses(PLANAR2, r * np.cos(phi), r * np.sin(phi), branch)
            assert np.all(ok)
            w = metric_map(PLANAR2, q, "manipulability")
            kappa = metric_map(PLANAR2, q, "condition")
            # On the circle D = ±1 up to round-off in r², and sin θ2 = √(1 − D²) turns an
            # ε-sized error into a √ε-sized one: w = L1·L2·|sin θ2| is zero to within
            # L1·L2·√ε-ish round-off (about 1e-9 on the outer circle), not exactly.
            assert np.all(w < L1 * L2 * 1e-7)
            assert np.all(kappa > 1e6)


def test_map_minima_sit_on_the_singular_circles():
    n = 256
    m = planar_metric_map(PLANAR2, "manipulability", n=n)
    spacing = m.xs_m[1] - m.xs_m[0]
    r = np.hypot(*np.meshgrid(m.xs_m, m.ys_m))
    to_circle = np.min(np.abs(r[..., None] - np.array(m.singular_radii_m)), axis=-1)
    w = np.where(m.mask, m.values, np.inf)
    lowest = np.argsort(w, axis=None)[:200]
    # The 200 smallest reachable values all lie within one grid diagonal of a singular circle.
    assert np.all(to_circle.ravel()[lowest] < np.sqrt(2) * spacing)
    # The condition number's largest finite values sit there too.
    k = planar_metric_map(PLANAR2, "condition", n=n)
    finite = k.mask & np.isfinite(k.values)
    worst = np.argsort(np.where(finite, k.values, -np.inf), axis=None)[-200:]
    assert np.all(to_circle.ravel()[worst] < np.sqrt(2) * spacing)
    # And away from the circles κ is modest: the best cell is near θ2 = 90°.
    assert k.finite_range()[0] < 1.2


def test_planar3_holds_theta3():
    m = planar_metric_map(PLANAR3, "sigma_min", n=80)
    assert m.theta3_rad == pytest.approx(np.radians(30.0))
    assert np.allclose(m.q_rad[..., 2], np.radians(30.0))
    l23 = np.hypot(0.15 + 0.10 * np.cos(np.radians(30)), 0.10 * np.sin(np.radians(30)))
    r = np.hypot(*np.meshgrid(m.xs_m, m.ys_m))
    assert np.array_equal(m.mask, (r >= abs(0.2 - l23) - 1e-9) & (r <= 0.2 + l23 + 1e-9))
    # With θ3 = 30° the 2×3 Jacobian keeps full rank on the whole slice.
    assert np.all(m.values[m.mask] > 0)
    other = planar_metric_map(PLANAR3, "manipulability", n=40, theta3_rad=0.0)
    assert np.allclose(other.q_rad[..., 2], 0.0) and other.theta3_rad == 0.0
    equal = planar_arm("equal", (0.2, 0.1, 0.1), "links 2 and 3 equal", home_deg=(0, 0, 0))
    with pytest.raises(InvalidInput, match="fold onto a point"):
        planar_metric_map(equal, "manipulability", theta3_rad=np.pi)


@pytest.mark.parametrize("kwargs, message", [
    ({"which": "det"}, "unknown metric 'det'; expected one of manipulability, condition"),
    ({"branch": "left"}, "unknown branch 'left'; expected one of down, up"),
    ({"n": 1}, "n must be a whole number"),
    ({"n": 2.5}, "n must be a whole number"),
    ({"extent_m": -1.0}, "extent_m must be a finite half-width > 0"),
    ({"extent_m": float("nan")}, "extent_m must be a finite half-width > 0"),
    ({"extent_m": "wide"}, "extent_m must be a number of meters"),
])
def test_bad_arguments(kwargs, message):
    args = {"which": "manipulability", **kwargs}
    with pytest.raises(InvalidInput, match=message):
        planar_metric_map(PLANAR2, **args)


@pytest.mark.parametrize("name", ["desk3", "arm6"])
def test_other_arms_are_refused(name):
    with pytest.raises(InvalidInput, match="workspace maps exist for planar2, planar3"):
        planar_metric_map(get_arm(name), "manipulability")


def test_maps_module_is_pure():
    code = ("import sys, playground.kinematics.maps; "
            "bad = [m for m in ('viser', 'serial') if m in sys.modules]; "
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True)
