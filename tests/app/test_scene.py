"""Scene helpers that run on every update: the plain-float joint rotations and ``put``."""

from __future__ import annotations

import numpy as np
import pytest

from playground.app.scene import _origin_quats, local_rotations_one, local_rotations_wxyz, put
from playground.kinematics.arm import PRESETS, get_arm


@pytest.mark.parametrize("name", list(PRESETS))
def test_plain_float_rotations_equal_the_numpy_ones(name):
    arm = get_arm(name)
    origins = [tuple(w) for w in _origin_quats(arm).tolist()]
    axes = [tuple(a) for a in arm.axes.tolist()]
    for q in np.random.default_rng(5).uniform(-2 * np.pi, 2 * np.pi, (50, arm.dof)):
        got = np.array(local_rotations_one(origins, axes, q))
        np.testing.assert_allclose(got, local_rotations_wxyz(arm, q), atol=1e-15, rtol=0)
        np.testing.assert_allclose(np.linalg.norm(got, axis=1), 1.0, atol=1e-15)


class Recorder:
    def __init__(self):
        self.sets = []
        self._v = "a"

    @property
    def content(self):
        return self._v

    @content.setter
    def content(self, v):
        self.sets.append(v)
        self._v = v


def test_put_assigns_only_a_changed_value():
    h = Recorder()
    put(h, "content", "a")
    put(h, "content", "b")
    put(h, "content", "b")
    put(h, "content", "a")
    assert h.sets == ["b", "a"]
