"""`ik-playground serve --urdf`: a URDF's arm is offered, solved and drawn with its meshes."""

from __future__ import annotations

import numpy as np
import pytest

from playground.kinematics.arm import PRESETS, get_arm
from playground.kinematics.errors import InvalidInput
from playground.kinematics.fk import fk_pose
from playground.robots import arm_from_urdf, arm_to_urdf

from .wsclient import FakeBrowser, numbers


def test_a_urdf_arm_is_served_solved_and_drawn(make_playground, tmp_path):
    text = arm_to_urdf(get_arm("desk3")).replace('robot name="desk3"', 'robot name="urdfdesk"')
    path = tmp_path / "urdfdesk.urdf"
    path.write_text(text)
    app = make_playground(urdf=str(path))
    try:
        assert app.arm_name == "urdfdesk" and "urdfdesk" in PRESETS
        with FakeBrowser(app.port) as b:
            r = b.wait_readout(lambda r: r["ro-status"] == "converged")
            arm = get_arm("urdfdesk")
            home = fk_pose(arm, arm.home)[:3, 3]
            # The readout prints the target to 4 decimals: half a unit of that.
            assert np.allclose(numbers(r["ro-target"]), home, atol=5e-5)
            # viser's URDF helper drew the file's own link geometry under /urdf.
            assert any(name.startswith("/urdf/") for name in b.nodes), sorted(b.nodes)[:20]
            target = (0.15, 0.05, 0.12)
            b.drag(target)
            r = b.wait_readout(lambda r: np.allclose(numbers(r["ro-target"]), target,
                                                     atol=5e-5))
            assert r["ro-status"] == "converged"
    finally:
        PRESETS.pop("urdfdesk", None)


def test_a_urdf_viser_cannot_read_fails_before_serving(make_playground, tmp_path):
    # Our loader ignores <limit effort>; yourdfpy (viser's URDF helper) parses it as a float.
    # Served as it was, every tab's connect raised and nothing was ever drawn.
    text = arm_to_urdf(get_arm("desk3")).replace('robot name="desk3"', 'robot name="badeffort"')
    text = text.replace('effort="1"', 'effort="abc"', 1)
    path = tmp_path / "badeffort.urdf"
    path.write_text(text)
    assert arm_from_urdf(path).name == "badeffort"      # the kinematics side takes it
    try:
        with pytest.raises(InvalidInput) as info:
            make_playground(urdf=str(path))
        message = str(info.value)
        assert "\n" not in message and str(path) in message and "'abc'" in message
        assert "badeffort" not in PRESETS                # refused before it was registered
    finally:
        PRESETS.pop("badeffort", None)


def test_an_exported_preset_is_served_back_under_its_own_name(make_playground, tmp_path, capsys):
    # export-urdf --arm desk3 writes <robot name="desk3">; loading that back must not clash
    # with the built-in desk3 (nor replace it).
    path = tmp_path / "d.urdf"
    path.write_text(arm_to_urdf(get_arm("desk3")))
    built_in = get_arm("desk3")
    try:
        app = make_playground(urdf=str(path))
        assert app.arm_name == "desk3-urdf" and get_arm("desk3") is built_in
        assert "serving it as 'desk3-urdf'" in capsys.readouterr().err
        arm = get_arm("desk3-urdf")
        assert arm.joint_names == built_in.joint_names
        with FakeBrowser(app.port) as b:
            r = b.wait_readout(lambda r: r["ro-status"] == "converged")
            assert np.allclose(numbers(r["ro-target"]), fk_pose(arm, arm.home)[:3, 3], atol=5e-5)
            assert any(name.startswith("/urdf/") for name in b.nodes)
    finally:
        PRESETS.pop("desk3-urdf", None)
