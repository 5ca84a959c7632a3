"""Calibration: the mapping worked by hand, the TOML template (tomllib and the 3.10 fallback
parser agree), and every kind of bad file with a message that says what to fix."""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest

from playground.hardware.calibration import (
    JointCalibration,
    calibration_from_dict,
    default_calibration,
    load_calibration,
    parse_toml,
    parse_toml_subset,
    template_toml,
)
from playground.hardware.errors import CalibrationError
from playground.kinematics.arm import PRESETS, get_arm
from playground.kinematics.errors import InvalidInput


def test_mapping_by_hand():
    j = JointCalibration("shoulder", 1, zero_offset_deg=-90.0, direction=1, min_us=600,
                         max_us=2400, travel_deg=180.0)
    # centre 1500 µs, 1800/180 = 10 µs/°; q = 60° → servo −30° → 1500 − 300 = 1200 µs
    assert j.pulse_us(math.radians(60)) == pytest.approx(1200.0)
    assert math.degrees(j.q_rad(1200.0)) == pytest.approx(60.0)
    lo, hi = j.range_rad()       # 600 µs ↔ servo −90° ↔ q 0°; 2400 µs ↔ q 180°
    assert (math.degrees(lo), math.degrees(hi)) == pytest.approx((0.0, 180.0))
    flipped = JointCalibration("x", 0, zero_offset_deg=10.0, direction=-1)
    # direction −1: q = 20° → servo 10 − 20 = −10° → 1500 − 10 × 2000/180 = 1388.9 µs
    assert flipped.pulse_us(math.radians(20)) == pytest.approx(1500 - 10 * 2000 / 180)


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_default_calibration_is_valid_and_home_maps_inside(name):
    arm = get_arm(name)
    cal = default_calibration(arm)
    assert cal.channels == tuple(range(arm.dof)) and cal.contiguous_channels()
    assert np.all(cal.lower_rad >= arm.lower_rad) and np.all(cal.upper_rad <= arm.upper_rad)
    p = cal.pulses_us(cal.home_rad)
    assert all(500 <= v <= 2500 for v in p)
    np.testing.assert_allclose(cal.q_of_pulses(p), cal.home_rad, atol=math.radians(0.1))


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_template_parses_the_same_everywhere_and_equals_the_default(name):
    arm = get_arm(name)
    text = template_toml(arm)
    data = parse_toml(text)
    assert parse_toml_subset(text) == data          # the 3.10 fallback reads it identically
    if sys.version_info >= (3, 11):
        import tomllib

        assert tomllib.loads(text) == data
    cal = calibration_from_dict(arm, data)
    assert cal.joints == default_calibration(arm).joints
    assert data["safety"] == {"speed_deg_s": 400.0, "accel_deg_s2": 4000.0, "ramp_s": 2.0}


def test_load_from_file(tmp_path):
    arm = get_arm("desk3")
    path = tmp_path / "desk3.toml"
    path.write_text(template_toml(arm).replace("min_us = 500", "min_us = 700", 1)
                    .replace("speed_deg_s = 400.0", "speed_deg_s = 250"))
    cal, safety = load_calibration(path, arm)
    assert cal.joints[0].min_us == 700 and cal.source == str(path)
    assert safety["speed_deg_s"] == 250.0


def _data(arm, **joint_changes):
    data = parse_toml(template_toml(arm))
    for key, value in joint_changes.items():
        joint, field = key.split("__")
        data["joints"][joint][field] = value
    return data


@pytest.mark.parametrize("changes, match", [
    ({"theta1__channel": 1}, "joint 'theta2': channel 1 is already used by joint 'theta1'"),
    ({"theta1__channel": 24}, "channel must be an integer 0…23"),
    ({"theta1__direction": 0}, "direction must be 1 or -1"),
    ({"theta1__min_us": 400}, r"min_us must be an integer in \[500, 2500\] µs, got 400"),
    ({"theta1__min_us": 1600, "theta1__max_us": 1500}, "must be below max_us"),
    ({"theta1__home_deg": 120.0}, "home_deg 120 is outside"),
    ({"theta1__travel_deg": 0.0}, "travel_deg must be in"),
    ({"theta1__min_us": 1500.5}, "must be an integer"),
    ({"theta1__channel": True}, "must be an integer"),
    ({"theta1__zero_offset_deg": "ten"}, "must be a number"),
    ({"theta1__gain": 2}, "unknown key 'gain'"),
    ({"theta1__zero_offset_deg": 400.0, "theta1__home_deg": 0.0}, "does not overlap"),
])
def test_bad_values_are_refused_with_a_useful_message(changes, match):
    arm = get_arm("planar2")
    with pytest.raises(CalibrationError, match=match):
        calibration_from_dict(arm, _data(arm, **changes), "cal.toml")


def test_bad_structure_is_refused():
    arm = get_arm("planar2")
    data = parse_toml(template_toml(arm))
    with pytest.raises(CalibrationError, match="is for arm 'planar2', not 'desk3'"):
        calibration_from_dict(get_arm("desk3"), data, "cal.toml")
    del data["joints"]["theta2"]
    with pytest.raises(CalibrationError, match=r"missing \[joints.theta2\]"):
        calibration_from_dict(arm, data, "cal.toml")
    data["joints"]["elbow"] = {}
    with pytest.raises(CalibrationError, match="unknown joints"):
        calibration_from_dict(arm, data, "cal.toml")
    with pytest.raises(CalibrationError, match="unknown top-level"):
        calibration_from_dict(arm, {"joints": {}, "servo": 1}, "cal.toml")


def test_calibration_error_is_bad_input():
    assert issubclass(CalibrationError, InvalidInput)   # the CLI exits 2 for it


def test_toml_errors_name_the_line(tmp_path):
    with pytest.raises(CalibrationError, match="not valid TOML"):
        parse_toml("arm = \n")
    with pytest.raises(CalibrationError, match=r"x.toml:2: unsupported value"):
        parse_toml_subset("a = 1\nb = [1, 2]\n", "x.toml")
    with pytest.raises(CalibrationError, match="duplicate key"):
        parse_toml_subset("a = 1\na = 2\n")
    assert parse_toml_subset('s = "a # not a comment" # comment\n[x.y]\nk = -1_000\n'
                             'f = 2.5e3\nt = true\n') == {
        "s": "a # not a comment", "x": {"y": {"k": -1000, "f": 2500.0, "t": True}}}
    with pytest.raises(CalibrationError, match="cannot read"):
        load_calibration(tmp_path / "missing.toml", get_arm("planar2"))
