"""Recordings of a playground session: what was asked, what the solver did, how it was conditioned.

A :class:`Recording` is a time series of :class:`Sample` records — time [s], target [m], joint
angles [rad], solver status, the task Jacobian's singular values and Yoshikawa's manipulability.
Inside, units are SI; the CSV file is for people and spreadsheets, so angles are written in
degrees (the ``q{i}_deg`` columns) and targets in meters. Columns, in order::

    time_s, target_x_m, target_y_m[, target_z_m], q1_deg … qN_deg, status, sigma1 … sigmaK,
    manipulability

One header row, then one row per sample. Printed precision: time 6 decimals (1 µs), targets 9
decimals (1 nm), angles 6 decimals (1e-6°), singular values and manipulability 9 significant
digits. Reading a file back gives the values as printed, so writing it again reproduces the
file byte for byte. Malformed files raise :class:`~playground.kinematics.errors.InvalidInput`
naming the row (the header is row 1, so rows are line numbers) and the field.

:meth:`Recording.targets_csv` writes only the targets, as the ``x,y`` / ``x,y,z`` file that
``ik-playground mirror --targets FILE.csv`` plays back; :func:`read_targets_csv` reads one.

>>> rec = Recording()
>>> rec.record(0.0, (0.25, 0.15), (0.5, 0.6), "converged", (0.3, 0.1), 0.03)
>>> print(rec.to_csv_text().splitlines()[1])
0.000000,0.250000000,0.150000000,28.647890,34.377468,converged,0.3,0.1,0.03
>>> print(rec.targets_csv_text(), end="")
x,y
0.250000000,0.150000000
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .kinematics.arm import Arm
from .kinematics.errors import InvalidInput
from .kinematics.metrics import metrics
from .kinematics.numeric import IKResult, Status

STATUSES = tuple(s.value for s in Status)
TIME_COLUMN = "time_s"
TARGET_COLUMNS = ("target_x_m", "target_y_m", "target_z_m")
STATUS_COLUMN = "status"
MANIPULABILITY_COLUMN = "manipulability"
TARGET_FILE_COLUMNS = ("x", "y", "z")

TIME_DECIMALS = 6
TARGET_DECIMALS = 9
Q_DEG_DECIMALS = 6
SIGNIFICANT_DIGITS = 9


def q_column(i: int) -> str:
    """The CSV column of joint ``i`` (0-based): ``q1_deg`` for the first joint."""
    return f"q{i + 1}_deg"


def sigma_column(i: int) -> str:
    """The CSV column of singular value ``i`` (0-based): ``sigma1`` is the largest."""
    return f"sigma{i + 1}"


def _fixed(v: float, decimals: int) -> str:
    s = f"{v:.{decimals}f}"
    return s[1:] if s.startswith("-") and float(s) == 0.0 else s


def _sig(v: float) -> str:
    return f"{v:.{SIGNIFICANT_DIGITS}g}"


def _finite_tuple(name: str, values, length: int | None = None) -> tuple[float, ...]:
    try:
        arr = np.asarray(values, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise InvalidInput(f"{name} must be numbers, got {values!r}") from None
    if arr.size == 0 or not np.all(np.isfinite(arr)):
        raise InvalidInput(f"{name} must be one or more finite numbers, got {arr.tolist()}")
    if length is not None and arr.size != length:
        raise InvalidInput(f"{name} must have {length} values, got {arr.size}: {arr.tolist()}")
    return tuple(float(v) for v in arr)


def _status(value) -> str:
    text = value.value if isinstance(value, Status) else value
    if text not in STATUSES:
        raise InvalidInput(f"status must be one of {', '.join(STATUSES)}, got {value!r}")
    return text


@dataclass(frozen=True)
class Sample:
    """One moment of a session.

    Attributes:
        time_s: time since the recording started [s].
        target_m: the target position, 2 (planar arms) or 3 coordinates [m].
        q_rad: the joint angles the solver returned [rad].
        status: the solver's status (``converged``, ``unreachable``, ``not_converged``,
            ``joint_limits``).
        sigma: singular values of the task Jacobian at ``q_rad``, descending.
        manipulability: Yoshikawa's ``w = √det(J Jᵀ)`` at ``q_rad``.
    """

    time_s: float
    target_m: tuple[float, ...]
    q_rad: tuple[float, ...]
    status: str
    sigma: tuple[float, ...]
    manipulability: float

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        time_s = _finite_tuple("time_s", self.time_s, 1)[0]
        target = _finite_tuple("target_m", self.target_m)
        if len(target) not in (2, 3):
            raise InvalidInput(f"target_m must have 2 or 3 coordinates [m], got {list(target)}")
        sigma = _finite_tuple("sigma", self.sigma)
        if min(sigma) < 0:
            raise InvalidInput(f"sigma (singular values) must be ≥ 0, got {list(sigma)}")
        w = _finite_tuple("manipulability", self.manipulability, 1)[0]
        if w < 0:
            raise InvalidInput(f"manipulability must be ≥ 0, got {w}")
        set_(self, "time_s", time_s)
        set_(self, "target_m", target)
        set_(self, "q_rad", _finite_tuple("q_rad", self.q_rad))
        set_(self, "status", _status(self.status))
        set_(self, "sigma", sigma)
        set_(self, "manipulability", w)

    @classmethod
    def from_result(cls, time_s: float, arm: Arm, result: IKResult, target_m=None) -> Sample:
        """A sample of a solve: the result's pose and status, its conditioning from ``metrics``.

        ``target_m`` defaults to the target the result was solved for.
        """
        target = result.target_m if target_m is None else target_m
        if target is None:
            raise InvalidInput("the IKResult carries no target; pass target_m")
        m = metrics(arm, result.q)
        return cls(time_s, tuple(np.ravel(target)), tuple(np.ravel(result.q)), result.status,
                   tuple(m.sigma), m.manipulability)


class Recording:
    """A time series of samples of one arm, in non-decreasing time.

    Every sample has the same number of target coordinates, joints and singular values as the
    first one (or as ``target_dim``, ``dof`` and ``sigma_count`` if given).
    """

    def __init__(self, samples: Iterable[Sample] = (), *, target_dim: int | None = None,
                 dof: int | None = None, sigma_count: int | None = None) -> None:
        self._samples: list[Sample] = []
        self._dims = None
        if target_dim is not None or dof is not None or sigma_count is not None:
            if target_dim not in (2, 3) or not dof or not sigma_count:
                raise InvalidInput(f"give all of target_dim (2 or 3), dof and sigma_count, got "
                                   f"{target_dim!r}, {dof!r}, {sigma_count!r}")
            self._dims = (int(target_dim), int(dof), int(sigma_count))
        for s in samples:
            self.append(s)

    # -- building ----------------------------------------------------------------------------

    def append(self, sample: Sample) -> None:
        """Add ``sample`` at the end; InvalidInput if its sizes or time do not fit."""
        if not isinstance(sample, Sample):
            raise InvalidInput(f"expected a Sample, got {type(sample).__name__}")
        dims = (len(sample.target_m), len(sample.q_rad), len(sample.sigma))
        if self._dims is None:
            self._dims = dims
        elif dims != self._dims:
            raise InvalidInput(f"sample at {sample.time_s} s has {dims[0]} target coordinates, "
                               f"{dims[1]} joints and {dims[2]} singular values; the recording "
                               f"has {self._dims[0]}, {self._dims[1]} and {self._dims[2]}")
        if self._samples and sample.time_s < self._samples[-1].time_s:
            raise InvalidInput(f"sample time {sample.time_s} s is earlier than the last one, "
                               f"{self._samples[-1].time_s} s")
        self._samples.append(sample)

    def record(self, time_s: float, target_m, q_rad, status, sigma, manipulability) -> None:
        """Append a sample built from its fields."""
        self.append(Sample(time_s, target_m, q_rad, status, sigma, manipulability))

    def record_result(self, time_s: float, arm: Arm, result: IKResult, target_m=None) -> None:
        """Append :meth:`Sample.from_result`."""
        self.append(Sample.from_result(time_s, arm, result, target_m))

    # -- reading -----------------------------------------------------------------------------

    @property
    def samples(self) -> tuple[Sample, ...]:
        return tuple(self._samples)

    def __len__(self) -> int:
        return len(self._samples)

    def __iter__(self) -> Iterator[Sample]:
        return iter(tuple(self._samples))

    def __getitem__(self, i: int) -> Sample:
        return self._samples[i]

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Recording):
            return NotImplemented
        return self._samples == other._samples and self._dims == other._dims

    def __repr__(self) -> str:
        return f"Recording({len(self)} samples)"

    @property
    def target_dim(self) -> int | None:
        return None if self._dims is None else self._dims[0]

    @property
    def dof(self) -> int | None:
        return None if self._dims is None else self._dims[1]

    @property
    def sigma_count(self) -> int | None:
        return None if self._dims is None else self._dims[2]

    def times_s(self) -> np.ndarray:
        """``(B,)`` sample times [s]."""
        return np.array([s.time_s for s in self._samples], dtype=float)

    def targets_m(self) -> np.ndarray:
        """``(B, 2|3)`` targets [m]."""
        return np.array([s.target_m for s in self._samples], dtype=float).reshape(
            len(self), self.target_dim or 0)

    def q_rad(self) -> np.ndarray:
        """``(B, n)`` joint angles [rad]."""
        return np.array([s.q_rad for s in self._samples], dtype=float).reshape(
            len(self), self.dof or 0)

    # -- CSV ---------------------------------------------------------------------------------

    def columns(self) -> list[str]:
        """The CSV header for this recording's sizes."""
        if self._dims is None:
            raise InvalidInput("an empty recording has no columns yet: record a sample first, "
                               "or give target_dim, dof and sigma_count")
        return _columns(*self._dims)

    def to_csv_text(self) -> str:
        """The CSV file's text (see the module docstring for the format)."""
        out = io.StringIO()
        writer = csv.writer(out, lineterminator="\n")
        writer.writerow(self.columns())
        for s in self._samples:
            writer.writerow([
                _fixed(s.time_s, TIME_DECIMALS),
                *(_fixed(v, TARGET_DECIMALS) for v in s.target_m),
                *(_fixed(math.degrees(v), Q_DEG_DECIMALS) for v in s.q_rad),
                s.status,
                *(_sig(v) for v in s.sigma),
                _sig(s.manipulability),
            ])
        return out.getvalue()

    def to_csv(self, path: str | os.PathLike) -> None:
        """Write the recording to ``path`` as CSV (UTF-8)."""
        Path(path).write_text(self.to_csv_text(), encoding="utf-8", newline="")

    @classmethod
    def from_csv_text(cls, text: str, source: str = "recording") -> Recording:
        """Parse :meth:`to_csv_text`'s format; ``source`` names the input in error messages."""
        reader = csv.reader(io.StringIO(text))
        header = next(reader, None)
        while header is not None and not any(f.strip() for f in header):
            header = next(reader, None)
        if header is None:
            raise InvalidInput(f"{source}: empty file; expected a header row starting with "
                               f"{TIME_COLUMN!r}")
        header = [f.strip() for f in header]
        target_dim, dof, sigma_count = _parse_header(header, source)
        rec = cls(target_dim=target_dim, dof=dof, sigma_count=sigma_count)
        t_end = 1 + target_dim
        q_end = t_end + dof
        prev_time = None
        for row in reader:
            r = reader.line_num
            if not any(f.strip() for f in row):
                continue
            if len(row) != len(header):
                raise InvalidInput(f"{source}: row {r} has {len(row)} fields; the header has "
                                   f"{len(header)} ({', '.join(header)})")
            fields = [f.strip() for f in row]

            def num(k: int, nonneg: bool = False, fields=fields, r=r) -> float:
                return _parse_number(fields[k], header[k], r, source, nonneg)

            time_s = num(0)
            if prev_time is not None and time_s < prev_time:
                raise InvalidInput(f"{source}: row {r}, field {TIME_COLUMN!r}: {fields[0]!r} is "
                                   f"earlier than the previous row's {prev_time!r}")
            prev_time = time_s
            target = tuple(num(k) for k in range(1, t_end))
            q = tuple(math.radians(num(k)) for k in range(t_end, q_end))
            status = fields[q_end]
            if status not in STATUSES:
                raise InvalidInput(f"{source}: row {r}, field {STATUS_COLUMN!r}: {status!r} is "
                                   f"not a status; expected one of {', '.join(STATUSES)}")
            sigma = tuple(num(k, True) for k in range(q_end + 1, q_end + 1 + sigma_count))
            w = num(len(header) - 1, True)
            rec.append(Sample(time_s, target, q, status, sigma, w))
        return rec

    @classmethod
    def from_csv(cls, path: str | os.PathLike) -> Recording:
        """Read a recording written by :meth:`to_csv`."""
        return cls.from_csv_text(_read_text(path), source=str(path))

    # -- the mirror's target file ------------------------------------------------------------

    def targets_csv_text(self) -> str:
        """The targets alone: header ``x,y`` or ``x,y,z``, one row per sample [m]."""
        if self.target_dim is None:
            raise InvalidInput("an empty recording has no targets to write")
        out = io.StringIO()
        writer = csv.writer(out, lineterminator="\n")
        writer.writerow(TARGET_FILE_COLUMNS[: self.target_dim])
        for s in self._samples:
            writer.writerow([_fixed(v, TARGET_DECIMALS) for v in s.target_m])
        return out.getvalue()

    def targets_csv(self, path: str | os.PathLike) -> None:
        """Write :meth:`targets_csv_text` to ``path`` (for ``ik-playground mirror --targets``)."""
        Path(path).write_text(self.targets_csv_text(), encoding="utf-8", newline="")


def _columns(target_dim: int, dof: int, sigma_count: int) -> list[str]:
    return [TIME_COLUMN, *TARGET_COLUMNS[:target_dim], *(q_column(i) for i in range(dof)),
            STATUS_COLUMN, *(sigma_column(i) for i in range(sigma_count)),
            MANIPULABILITY_COLUMN]


def _parse_header(header: Sequence[str], source: str) -> tuple[int, int, int]:
    """(target_dim, dof, sigma_count) from a header row, or InvalidInput naming the column."""
    target_dim = 3 if len(header) > 3 and header[3] == TARGET_COLUMNS[2] else 2
    dof = 0
    while 1 + target_dim + dof < len(header) and header[1 + target_dim + dof] == q_column(dof):
        dof += 1
    k = 1 + target_dim + dof + 1
    sigma_count = 0
    while k + sigma_count < len(header) and header[k + sigma_count] == sigma_column(sigma_count):
        sigma_count += 1
    expected = _columns(target_dim, max(dof, 1), max(sigma_count, 1))
    if list(header) != expected:
        for i, (got, want) in enumerate(zip(list(header) + [""] * len(expected), expected)):
            if got != want:
                found = repr(got) if i < len(header) else "nothing"
                raise InvalidInput(f"{source}: row 1 (header), column {i + 1}: expected "
                                   f"{want!r}, found {found}; the header must be "
                                   f"{','.join(_columns(2, 2, 2))} (with target_z_m, more "
                                   f"q*_deg or sigma* columns as needed)")
        raise InvalidInput(f"{source}: row 1 (header) has {len(header)} columns, expected "
                           f"{len(expected)}: {','.join(expected)}")
    return target_dim, dof, sigma_count


def _parse_number(text: str, column: str, row: int, source: str, nonneg: bool = False) -> float:
    try:
        v = float(text)
    except ValueError:
        raise InvalidInput(f"{source}: row {row}, field {column!r}: {text!r} is not a "
                           f"number") from None
    if not math.isfinite(v):
        raise InvalidInput(f"{source}: row {row}, field {column!r}: {text!r} is not a finite "
                           f"number")
    if nonneg and v < 0:
        raise InvalidInput(f"{source}: row {row}, field {column!r}: {text!r} is negative; "
                           f"it must be ≥ 0")
    return v


def _read_text(path: str | os.PathLike) -> str:
    p = Path(path)
    if not p.is_file():
        raise InvalidInput(f"no such file: {str(p)!r}")
    try:
        return p.read_text(encoding="utf-8")
    except UnicodeDecodeError as err:
        raise InvalidInput(f"{p}: not UTF-8 text ({err})") from None


def read_targets_csv_text(text: str, source: str = "targets") -> np.ndarray:
    """Targets ``(B, 2|3)`` [m] from the ``x,y`` / ``x,y,z`` format, checked row by row."""
    reader = csv.reader(io.StringIO(text))
    header = next(reader, None)
    header = None if header is None else [f.strip() for f in header]
    if header not in (["x", "y"], ["x", "y", "z"]):
        raise InvalidInput(f"{source}: row 1 (header) must be 'x,y' or 'x,y,z', got "
                           f"{','.join(header) if header else 'an empty file'!r}")
    rows = []
    for row in reader:
        r = reader.line_num
        if not any(f.strip() for f in row):
            continue
        if len(row) != len(header):
            raise InvalidInput(f"{source}: row {r} has {len(row)} fields; the header "
                               f"{','.join(header)} has {len(header)}")
        rows.append([_parse_number(f.strip(), c, r, source) for f, c in zip(row, header)])
    return np.array(rows, dtype=float).reshape(len(rows), len(header))


def read_targets_csv(path: str | os.PathLike) -> np.ndarray:
    """Read a targets file written by :meth:`Recording.targets_csv` (or by hand)."""
    return read_targets_csv_text(_read_text(path), source=str(path))
