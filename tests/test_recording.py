"""Recordings: CSV round trip to the printed precision, row-numbered errors for malformed
files, and the x,y[,z] targets file the mirror plays back."""

from __future__ import annotations

import math

import numpy as np
import pytest

from playground.kinematics.arm import get_arm
from playground.kinematics.errors import InvalidInput
from playground.kinematics.solve import solve
from playground.recording import (
    Q_DEG_DECIMALS,
    STATUSES,
    Recording,
    Sample,
    read_targets_csv,
    read_targets_csv_text,
)

HEADER2 = "time_s,target_x_m,target_y_m,q1_deg,q2_deg,status,sigma1,sigma2,manipulability"
ROW2 = "0.010000,0.250000000,0.150000000,2.477300,67.975700,converged,0.3,0.1,0.03"


def _random_recording(rng, target_dim: int, dof: int, sigmas: int, n: int = 40) -> Recording:
    rec = Recording()
    t = 0.0
    for _ in range(n):
        t += float(rng.uniform(0, 0.05))
        sigma = np.sort(rng.uniform(0, 0.5, sigmas))[::-1]
        rec.record(t, rng.uniform(-0.5, 0.5, target_dim), rng.uniform(-np.pi, np.pi, dof),
                   str(rng.choice(STATUSES)), sigma, float(np.prod(sigma)))
    return rec


@pytest.mark.parametrize("target_dim, dof, sigmas", [(2, 2, 2), (2, 3, 2), (3, 3, 3), (3, 6, 6)])
def test_round_trip_to_printed_precision(tmp_path, target_dim, dof, sigmas):
    rec = _random_recording(np.random.default_rng(dof * 10 + target_dim), target_dim, dof, sigmas)
    path = tmp_path / "session.csv"
    rec.to_csv(path)
    back = Recording.from_csv(path)
    assert len(back) == len(rec)
    assert (back.target_dim, back.dof, back.sigma_count) == (target_dim, dof, sigmas)
    for a, b in zip(rec, back):
        assert abs(a.time_s - b.time_s) <= 0.5e-6
        assert np.all(np.abs(np.subtract(a.target_m, b.target_m)) <= 0.5e-9 + 1e-15)
        dq_deg = np.degrees(np.subtract(a.q_rad, b.q_rad))
        assert np.all(np.abs(dq_deg) <= 0.5 * 10.0 ** -Q_DEG_DECIMALS + 1e-12)
        assert a.status == b.status
        assert np.allclose(a.sigma, b.sigma, rtol=5e-9, atol=0)
        assert b.manipulability == pytest.approx(a.manipulability, rel=5e-9)
    # What was read back is exactly what was printed: writing it again reproduces the file.
    again = tmp_path / "again.csv"
    back.to_csv(again)
    assert again.read_bytes() == path.read_bytes()
    assert Recording.from_csv(again) == back


def test_csv_layout_is_degrees_and_meters():
    rec = Recording()
    rec.record(0.01, (0.25, 0.15), np.radians([2.4773, 67.9757]), "converged", (0.3, 0.1), 0.03)
    lines = rec.to_csv_text().splitlines()
    assert lines == [HEADER2, ROW2]
    rec3 = Recording()
    rec3.record(0, (0.1, 0.0, 0.2), (0.0, math.pi / 2, -math.pi), "unreachable",
                (0.2, 0.1, 0.0), 0.0)
    header, row = rec3.to_csv_text().splitlines()
    assert header == ("time_s,target_x_m,target_y_m,target_z_m,q1_deg,q2_deg,q3_deg,status,"
                      "sigma1,sigma2,sigma3,manipulability")
    assert row == ("0.000000,0.100000000,0.000000000,0.200000000,0.000000,90.000000,"
                   "-180.000000,unreachable,0.2,0.1,0,0")


def test_negative_zero_prints_as_zero():
    rec = Recording()
    rec.record(0.0, (-1e-12, 0.1), (-1e-12, 0.0), "converged", (0.1, 0.1), 0.01)
    row = rec.to_csv_text().splitlines()[1]
    assert row.startswith("0.000000,0.000000000,0.100000000,0.000000,0.000000,")


def test_record_result_takes_the_solver_and_the_metrics():
    arm = get_arm("planar2")
    result = solve(arm, [0.25, 0.15], solver="analytic", branch="down")
    rec = Recording()
    rec.record_result(0.0, arm, result)
    s = rec[0]
    assert s.status == "converged" and s.target_m == (0.25, 0.15)
    assert np.allclose(s.q_rad, result.q)
    assert s.manipulability == pytest.approx(0.2 * 0.15 * abs(math.sin(result.q[1])))
    assert s.sigma[0] >= s.sigma[1] > 0
    far = solve(arm, [0.40, 0.0], solver="analytic")
    rec.record_result(0.1, arm, far)
    assert rec[1].status == "unreachable" and rec[1].target_m == (0.40, 0.0)


def test_samples_are_checked():
    with pytest.raises(InvalidInput, match="q_rad must be one or more finite numbers"):
        Sample(0.0, (0.1, 0.2), (float("nan"), 0.0), "converged", (0.1, 0.1), 0.01)
    with pytest.raises(InvalidInput, match="target_m must have 2 or 3 coordinates"):
        Sample(0.0, (0.1,), (0.0, 0.0), "converged", (0.1, 0.1), 0.01)
    with pytest.raises(InvalidInput, match="status must be one of converged, unreachable"):
        Sample(0.0, (0.1, 0.2), (0.0, 0.0), "fine", (0.1, 0.1), 0.01)
    with pytest.raises(InvalidInput, match="sigma .* must be ≥ 0"):
        Sample(0.0, (0.1, 0.2), (0.0, 0.0), "converged", (0.1, -0.1), 0.01)
    rec = Recording()
    rec.record(1.0, (0.1, 0.2), (0.0, 0.0), "converged", (0.1, 0.1), 0.01)
    with pytest.raises(InvalidInput, match="earlier than the last one"):
        rec.record(0.5, (0.1, 0.2), (0.0, 0.0), "converged", (0.1, 0.1), 0.01)
    with pytest.raises(InvalidInput, match="has 3 target coordinates, 2 joints"):
        rec.record(2.0, (0.1, 0.2, 0.3), (0.0, 0.0), "converged", (0.1, 0.1), 0.01)


def test_empty_recording():
    with pytest.raises(InvalidInput, match="an empty recording has no columns yet"):
        Recording().to_csv_text()
    empty = Recording(target_dim=2, dof=2, sigma_count=2)
    assert empty.to_csv_text() == HEADER2 + "\n"
    assert Recording.from_csv_text(empty.to_csv_text()) == empty
    assert empty.targets_csv_text() == "x,y\n"
    assert empty.targets_m().shape == (0, 2) and empty.q_rad().shape == (0, 2)


# --------------------------------------------------------------------------------------------
# malformed files
# --------------------------------------------------------------------------------------------

ROW_BAD = [
    ("0.02,0.25,0.15,2.0,3.0,converged,0.3,0.1", "row 3 has 8 fields; the header has 9"),
    ("0.02,0.25,0.15,2.0,abc,converged,0.3,0.1,0.03",
     "row 3, field 'q2_deg': 'abc' is not a number"),
    ("0.02,nan,0.15,2.0,3.0,converged,0.3,0.1,0.03",
     "row 3, field 'target_x_m': 'nan' is not a finite number"),
    ("0.02,0.25,0.15,2.0,3.0,converged,inf,0.1,0.03",
     "row 3, field 'sigma1': 'inf' is not a finite number"),
    ("0.02,0.25,0.15,2.0,3.0,done,0.3,0.1,0.03",
     "row 3, field 'status': 'done' is not a status; expected one of converged"),
    ("0.02,0.25,0.15,2.0,3.0,converged,0.3,-0.1,0.03",
     "row 3, field 'sigma2': '-0.1' is negative"),
    ("0.001,0.25,0.15,2.0,3.0,converged,0.3,0.1,0.03",
     "row 3, field 'time_s': '0.001' is earlier than the previous row's 0.01"),
    ("0.02,0.25,0.15,2.0,3.0,converged,0.3,0.1,",
     "row 3, field 'manipulability': '' is not a number"),
]


@pytest.mark.parametrize("row, message", ROW_BAD)
def test_malformed_rows_name_the_row_and_field(tmp_path, row, message):
    path = tmp_path / "bad.csv"
    path.write_text(f"{HEADER2}\n{ROW2}\n{row}\n", encoding="utf-8")
    with pytest.raises(InvalidInput, match=message) as err:
        Recording.from_csv(path)
    assert str(path) in str(err.value)


def test_row_numbers_count_blank_lines_and_the_header():
    text = f"{HEADER2}\n{ROW2}\n\n0.02,0.25,0.15,2.0,x,converged,0.3,0.1,0.03\n"
    with pytest.raises(InvalidInput, match="row 4, field 'q2_deg'"):
        Recording.from_csv_text(text)
    assert len(Recording.from_csv_text(f"{HEADER2}\n\n{ROW2}\n\n")) == 1


@pytest.mark.parametrize("header, message", [
    ("time,target_x_m,target_y_m,q1_deg,status,sigma1,manipulability",
     "row 1 \\(header\\), column 1: expected 'time_s', found 'time'"),
    ("time_s,target_x_m,target_y_m,status,sigma1,manipulability",
     "column 4: expected 'q1_deg', found 'status'"),
    ("time_s,target_x_m,target_y_m,q1_deg,q3_deg,status,sigma1,manipulability",
     "column 5: expected 'status', found 'q3_deg'"),
    ("time_s,target_x_m,target_y_m,q1_deg,status,sigma1",
     "column 7: expected 'manipulability', found nothing"),
    ("time_s,target_x_m,target_y_m,q1_deg,status,sigma1,manipulability,extra",
     "row 1 \\(header\\) has 8 columns, expected 7"),
    ("", "empty file"),
])
def test_malformed_headers(header, message):
    with pytest.raises(InvalidInput, match=message):
        Recording.from_csv_text(header + "\n")


def test_missing_file(tmp_path):
    with pytest.raises(InvalidInput, match="no such file"):
        Recording.from_csv(tmp_path / "nope.csv")
    with pytest.raises(InvalidInput, match="no such file"):
        read_targets_csv(tmp_path / "nope.csv")


# --------------------------------------------------------------------------------------------
# the mirror's targets file
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("dim, header", [(2, "x,y"), (3, "x,y,z")])
def test_targets_file_format(tmp_path, dim, header):
    rec = _random_recording(np.random.default_rng(dim), dim, 3, dim, n=25)
    path = tmp_path / "targets.csv"
    rec.targets_csv(path)
    lines = path.read_text(encoding="utf-8").splitlines()
    assert lines[0] == header
    assert len(lines) == 1 + len(rec)               # one row per sample
    for line, s in zip(lines[1:], rec):
        fields = line.split(",")
        assert len(fields) == dim
        assert [float(f) for f in fields] == pytest.approx(s.target_m, abs=0.5e-9)
        assert all(len(f.split(".")[1]) == 9 for f in fields)
    back = read_targets_csv(path)
    assert back.shape == (len(rec), dim)
    assert np.allclose(back, rec.targets_m(), atol=0.5e-9)


@pytest.mark.parametrize("text, message", [
    ("x;y\n0.1;0.2\n", "row 1 \\(header\\) must be 'x,y' or 'x,y,z'"),
    ("", "must be 'x,y' or 'x,y,z', got 'an empty file'"),
    ("x,y\n0.1,0.2\n0.3\n", "row 3 has 1 fields; the header x,y has 2"),
    ("x,y,z\n0.1,0.2,zz\n", "row 2, field 'z': 'zz' is not a number"),
    ("x,y\n0.1,inf\n", "row 2, field 'y': 'inf' is not a finite number"),
])
def test_malformed_targets_files(text, message):
    with pytest.raises(InvalidInput, match=message):
        read_targets_csv_text(text)


def test_the_mirror_reads_the_targets_file(tmp_path):
    """The hardware side's reader (if present in this tree) takes the file as written."""
    commands = pytest.importorskip("playground.hardware.commands")
    if not hasattr(commands, "read_targets"):
        pytest.skip("playground.hardware.commands has no read_targets yet")
    for name, dim in (("planar2", 2), ("desk3", 3)):
        rec = _random_recording(np.random.default_rng(dim), dim, 3, 3, n=10)
        path = tmp_path / f"{name}.csv"
        rec.targets_csv(path)
        rows = commands.read_targets(path, get_arm(name))
        assert [r.error for r in rows] == [None] * len(rec)
        assert np.allclose([r.position_m for r in rows], rec.targets_m(), atol=0.5e-9)
