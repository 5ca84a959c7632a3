"""Calibration: how each joint's angle becomes a servo pulse width, read from a TOML file.

Per joint (all angles in degrees at this edge, radians inside)::

    servo_deg = zero_offset_deg + direction · q_deg              (servo angle from its centre)
    pulse_us  = center_us + us_per_deg · servo_deg
    center_us = (min_us + max_us) / 2,   us_per_deg = (max_us − min_us) / travel_deg

so the servo's whole travel spans [min_us, max_us]. The joint range the mirror will command
is the joint limits ∩ the angles that map into [min_us, max_us]; ``home_deg`` must lie inside.

>>> from playground.kinematics.arm import get_arm
>>> cal = default_calibration(get_arm("planar2"))
>>> cal.pulses_us(cal.home_rad)
(1833, 2000)
"""

from __future__ import annotations

import math
import re
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..kinematics.arm import Arm
from .errors import CalibrationError
from .protocol import PULSE_MAX_US, PULSE_MIN_US

MAX_CHANNEL = 23


@dataclass(frozen=True)
class JointCalibration:
    """One joint's servo: output channel, angle mapping and pulse range.

    Attributes:
        name: the arm's joint name.
        channel: output channel on the controller (0-based).
        zero_offset_deg: servo angle from its centre when the joint reads 0 [deg].
        direction: +1 or −1 (servo turns with or against the joint).
        min_us, max_us: pulse widths at the two ends of the servo's travel [µs].
        travel_deg: the angle the servo turns from min_us to max_us [deg].
        home_deg: where the mirror starts when it knows nothing better [deg].
    """

    name: str
    channel: int
    zero_offset_deg: float = 0.0
    direction: int = 1
    min_us: int = 500
    max_us: int = 2500
    travel_deg: float = 180.0
    home_deg: float = 0.0

    @property
    def center_us(self) -> float:
        return 0.5 * (self.min_us + self.max_us)

    @property
    def us_per_deg(self) -> float:
        return (self.max_us - self.min_us) / self.travel_deg

    def pulse_us(self, q_rad: float) -> float:
        """Unrounded pulse width for joint angle ``q_rad``: center + k·(offset + dir·q_deg)."""
        return self.center_us + self.us_per_deg * (
            self.zero_offset_deg + self.direction * math.degrees(q_rad))

    def q_rad(self, pulse_us: float) -> float:
        """Inverse of :meth:`pulse_us`."""
        servo_deg = (pulse_us - self.center_us) / self.us_per_deg
        return math.radians((servo_deg - self.zero_offset_deg) * self.direction)

    def range_rad(self) -> tuple[float, float]:
        """Joint angles [rad] that map into [min_us, max_us]."""
        a, b = self.q_rad(self.min_us), self.q_rad(self.max_us)
        return (min(a, b), max(a, b))


@dataclass(frozen=True, eq=False)
class Calibration:
    """Every joint's calibration for one arm, plus the mirror's derived joint range.

    Attributes:
        arm_name: the arm it is for.
        joints: one JointCalibration per joint, in the arm's joint order.
        lower_rad, upper_rad: joint limits ∩ calibrated pulse range [rad] (derived).
        source: where it came from (a path, or "default").
    """

    arm_name: str
    joints: tuple[JointCalibration, ...]
    lower_rad: np.ndarray = field(repr=False)
    upper_rad: np.ndarray = field(repr=False)
    source: str = "default"

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    @property
    def channels(self) -> tuple[int, ...]:
        return tuple(j.channel for j in self.joints)

    @property
    def home_rad(self) -> np.ndarray:
        return np.radians([j.home_deg for j in self.joints])

    @property
    def min_us(self) -> np.ndarray:
        return np.array([j.min_us for j in self.joints])

    @property
    def max_us(self) -> np.ndarray:
        return np.array([j.max_us for j in self.joints])

    @property
    def us_per_rad(self) -> np.ndarray:
        """|d pulse / d q| per joint [µs/rad]."""
        return np.array([math.degrees(j.us_per_deg) for j in self.joints])

    def pulses_us(self, q_rad) -> tuple[int, ...]:
        """Integer pulse widths (joint order), each rounded and kept within [min_us, max_us]."""
        q = np.asarray(q_rad, dtype=float)
        if q.shape != (len(self.joints),) or not np.all(np.isfinite(q)):
            raise CalibrationError(f"pulses need {len(self.joints)} finite angles, got {q!r}")
        out = []
        for j, qj in zip(self.joints, q):
            p = j.pulse_us(float(qj))
            out.append(int(min(j.max_us, max(j.min_us, round(p)))))
        return tuple(out)

    def q_of_pulses(self, pulse_us) -> np.ndarray:
        """Joint angles [rad] for pulse widths in joint order."""
        return np.array([j.q_rad(float(p)) for j, p in zip(self.joints, pulse_us)])

    def by_channel(self, pulse_us) -> list[int]:
        """Pulse widths reordered by channel 0…n−1 (for a ``$P`` frame)."""
        out = [0] * len(self.joints)
        for j, p in zip(self.joints, pulse_us):
            out[j.channel] = p
        return out

    def contiguous_channels(self) -> bool:
        """True when the channels are exactly 0…n−1 (what a ``$P`` frame carries)."""
        return sorted(self.channels) == list(range(len(self.joints)))


def make_calibration(arm: Arm, joints: tuple[JointCalibration, ...] | list,
                     source: str = "default") -> Calibration:
    """Check ``joints`` against ``arm`` and derive the commanded range; raises CalibrationError."""
    joints = tuple(joints)
    where = f" ({source})" if source != "default" else ""
    if tuple(j.name for j in joints) != arm.joint_names:
        raise CalibrationError(f"calibration{where} lists joints {[j.name for j in joints]}, "
                               f"{arm.name} has {list(arm.joint_names)}")
    seen: dict[int, str] = {}
    lower, upper = [], []
    for j, lo_lim, hi_lim in zip(joints, arm.lower_rad, arm.upper_rad):
        tag = f"calibration{where}, joint {j.name!r}"
        if isinstance(j.channel, bool) or not isinstance(j.channel, int) or \
                not 0 <= j.channel <= MAX_CHANNEL:
            raise CalibrationError(f"{tag}: channel must be an integer 0…{MAX_CHANNEL}, "
                                   f"got {j.channel!r}")
        if j.channel in seen:
            raise CalibrationError(f"{tag}: channel {j.channel} is already used by joint "
                                   f"{seen[j.channel]!r}")
        seen[j.channel] = j.name
        if j.direction not in (1, -1) or isinstance(j.direction, bool):
            raise CalibrationError(f"{tag}: direction must be 1 or -1, got {j.direction!r}")
        for key in ("min_us", "max_us"):
            v = getattr(j, key)
            if isinstance(v, bool) or not isinstance(v, int) or \
                    not PULSE_MIN_US <= v <= PULSE_MAX_US:
                raise CalibrationError(f"{tag}: {key} must be an integer in "
                                       f"[{PULSE_MIN_US}, {PULSE_MAX_US}] µs, got {v!r}")
        if not j.min_us < j.max_us:
            raise CalibrationError(f"{tag}: min_us {j.min_us} must be below max_us {j.max_us}")
        for key in ("zero_offset_deg", "travel_deg", "home_deg"):
            v = getattr(j, key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise CalibrationError(f"{tag}: {key} must be a finite number, got {v!r}")
        if not 0 < j.travel_deg <= 360:
            raise CalibrationError(f"{tag}: travel_deg must be in (0, 360], got {j.travel_deg}")
        c_lo, c_hi = j.range_rad()
        lo, hi = max(float(lo_lim), c_lo), min(float(hi_lim), c_hi)
        if not lo < hi:
            raise CalibrationError(
                f"{tag}: the pulse range {j.min_us}–{j.max_us} µs covers "
                f"[{math.degrees(c_lo):.1f}°, {math.degrees(c_hi):.1f}°], which does not overlap "
                f"the joint limits [{math.degrees(lo_lim):.1f}°, {math.degrees(hi_lim):.1f}°]")
        home = math.radians(j.home_deg)
        if not lo - 1e-9 <= home <= hi + 1e-9:
            raise CalibrationError(f"{tag}: home_deg {j.home_deg:g} is outside "
                                   f"[{math.degrees(lo):.2f}, {math.degrees(hi):.2f}]° (joint "
                                   f"limits ∩ pulse range)")
        lower.append(lo)
        upper.append(hi)
    lower_a, upper_a = np.array(lower), np.array(upper)
    for a in (lower_a, upper_a):
        a.setflags(write=False)
    return Calibration(arm.name, joints, lower_a, upper_a, source)


def default_calibration(arm: Arm) -> Calibration:
    """Joint i on channel i, 500–2500 µs over 180°, servo centre at the middle of the joint's
    limits (``zero_offset_deg = −mid_deg``), home = the arm's home pose."""
    joints = []
    for i, (j, home) in enumerate(zip(arm.joints, arm.home_rad)):
        mid_deg = math.degrees(0.5 * (j.lower_rad + j.upper_rad))
        joints.append(JointCalibration(name=j.name, channel=i,
                                       zero_offset_deg=round(-mid_deg, 9) + 0.0,
                                       home_deg=round(math.degrees(home), 9)))
    return make_calibration(arm, joints)


_JOINT_KEYS = {"channel": int, "zero_offset_deg": float, "direction": int, "min_us": int,
               "max_us": int, "travel_deg": float, "home_deg": float}
SAFETY_KEYS = ("speed_deg_s", "accel_deg_s2", "ramp_s")


def calibration_from_dict(arm: Arm, data: dict, source: str = "<dict>") -> Calibration:
    """Build a Calibration from parsed TOML: ``arm = "…"`` and ``[joints.<name>]`` tables."""
    if "arm" in data and data["arm"] != arm.name:
        raise CalibrationError(f"{source} is for arm {data['arm']!r}, not {arm.name!r}")
    known_top = {"arm", "joints", "safety"}
    extra = sorted(set(data) - known_top)
    if extra:
        raise CalibrationError(f"{source}: unknown top-level keys {extra}; expected "
                               f"{sorted(known_top)}")
    tables = data.get("joints")
    if not isinstance(tables, dict):
        raise CalibrationError(f"{source}: expected [joints.<name>] tables for "
                               f"{', '.join(arm.joint_names)}")
    unknown = [n for n in tables if n not in arm.joint_names]
    if unknown:
        raise CalibrationError(f"{source}: unknown joints {unknown}; {arm.name} has "
                               f"{', '.join(arm.joint_names)}")
    defaults = {j.name: j for j in default_calibration(arm).joints}
    joints = []
    for name in arm.joint_names:
        if name not in tables:
            raise CalibrationError(f"{source}: missing [joints.{name}]")
        table = tables[name]
        if not isinstance(table, dict):
            raise CalibrationError(f"{source}: joints.{name} must be a table "
                                   f"([joints.{name}] with keys {', '.join(_JOINT_KEYS)}), "
                                   f"got {table!r}")
        changes = {}
        for key, value in table.items():
            if key not in _JOINT_KEYS:
                raise CalibrationError(f"{source}, joint {name!r}: unknown key {key!r}; "
                                       f"expected {', '.join(_JOINT_KEYS)}")
            kind = _JOINT_KEYS[key]
            ok = (isinstance(value, int) if kind is int else isinstance(value, (int, float)))
            if not ok or isinstance(value, bool):
                raise CalibrationError(f"{source}, joint {name!r}: {key} must be "
                                       f"{'an integer' if kind is int else 'a number'}, "
                                       f"got {value!r}")
            changes[key] = float(value) if kind is float else value
        joints.append(replace(defaults[name], **changes))
    return make_calibration(arm, joints, source)


def safety_settings(data: dict, source: str = "<dict>") -> dict[str, float]:
    """The optional ``[safety]`` table: speed_deg_s, accel_deg_s2, ramp_s."""
    table = data.get("safety", {})
    if not isinstance(table, dict):
        raise CalibrationError(f"{source}: safety must be a table ([safety] with keys "
                               f"{', '.join(SAFETY_KEYS)}), got {table!r}")
    out = {}
    for key, value in table.items():
        if key not in SAFETY_KEYS:
            raise CalibrationError(f"{source}, [safety]: unknown key {key!r}; expected "
                                   f"{', '.join(SAFETY_KEYS)}")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or \
                not math.isfinite(value) or value < 0:
            raise CalibrationError(f"{source}, [safety]: {key} must be a number ≥ 0, "
                                   f"got {value!r}")
        out[key] = float(value)
    return out


def load_calibration(path: str | Path, arm: Arm) -> tuple[Calibration, dict[str, float]]:
    """Read a calibration TOML file: (Calibration, the ``[safety]`` settings)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise CalibrationError(f"cannot read calibration {str(path)!r}: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise CalibrationError(f"calibration {str(path)!r} is not UTF-8 text (byte "
                               f"{exc.start}); expected a TOML file") from None
    data = parse_toml(text, str(path))
    return calibration_from_dict(arm, data, str(path)), safety_settings(data, str(path))


# --- TOML -------------------------------------------------------------------------------------

def parse_toml(text: str, source: str = "<string>") -> dict:
    """tomllib (Python ≥ 3.11), else tomli if installed, else :func:`parse_toml_subset`."""
    if sys.version_info >= (3, 11):
        import tomllib as toml
    else:  # pragma: no cover - exercised on 3.10
        try:
            import tomli as toml
        except ImportError:
            return parse_toml_subset(text, source)
    try:
        return toml.loads(text)
    except toml.TOMLDecodeError as exc:
        raise CalibrationError(f"{source}: not valid TOML: {exc}") from None


_KEY = r"[A-Za-z0-9_-]+"
_TABLE_RE = re.compile(rf"^\[\s*({_KEY}(?:\s*\.\s*{_KEY})*)\s*\]$")
_PAIR_RE = re.compile(rf"^({_KEY})\s*=\s*(.+)$")
_INT_RE = re.compile(r"^[+-]?(0|[1-9](_?[0-9])*)$")
_FLOAT_RE = re.compile(r"^[+-]?(0|[1-9](_?[0-9])*)(\.[0-9](_?[0-9])*)?([eE][+-]?[0-9]+)?$")


def _strip_comment(line: str) -> str:
    out, in_str, escaped = [], False, False
    for ch in line:
        if in_str:
            out.append(ch)
            if escaped:
                escaped = False
            elif ch == "\\":
                escaped = True
            elif ch == '"':
                in_str = False
        elif ch == "#":
            break
        else:
            if ch == '"':
                in_str = True
            out.append(ch)
    return "".join(out).strip()


def _toml_value(raw: str, where: str):
    if raw.startswith('"'):
        if len(raw) < 2 or not raw.endswith('"'):
            raise CalibrationError(f"{where}: unterminated string {raw!r}")
        body = raw[1:-1]
        if re.search(r'(?<!\\)"', body):
            raise CalibrationError(f"{where}: unexpected '\"' in {raw!r}")
        return body.replace('\\"', '"').replace("\\\\", "\\")
    if raw in ("true", "false"):
        return raw == "true"
    if _INT_RE.match(raw):
        return int(raw.replace("_", ""))
    if _FLOAT_RE.match(raw):
        return float(raw.replace("_", ""))
    if raw.lstrip("+-") in ("inf", "nan"):
        return float(raw)
    raise CalibrationError(f"{where}: unsupported value {raw!r} (expected a number, "
                           f"a \"string\" or true/false)")


def parse_toml_subset(text: str, source: str = "<string>") -> dict:
    """The TOML a calibration needs, for Python 3.10 without tomli: ``[dotted.tables]``,
    ``key = value`` with integers, floats, basic strings and booleans, and ``#`` comments."""
    root: dict = {}
    table = root
    for lineno, line in enumerate(text.splitlines(), 1):
        where = f"{source}:{lineno}"
        line = _strip_comment(line)
        if not line:
            continue
        m = _TABLE_RE.match(line)
        if m:
            table = root
            for part in (p.strip() for p in m.group(1).split(".")):
                table = table.setdefault(part, {})
                if not isinstance(table, dict):
                    raise CalibrationError(f"{where}: [{m.group(1)}] redefines a value")
            continue
        m = _PAIR_RE.match(line)
        if not m:
            raise CalibrationError(f"{where}: expected [table] or key = value, got {line!r}")
        key, raw = m.group(1), m.group(2).strip()
        if key in table:
            raise CalibrationError(f"{where}: duplicate key {key!r}")
        table[key] = _toml_value(raw, where)
    return root


def template_toml(arm: Arm) -> str:
    """A commented calibration template for ``arm``, filled with the defaults."""
    cal = default_calibration(arm)

    def num(v: float) -> str:
        return repr(float(round(v, 9)) + 0.0)

    lines = [
        f"# Mirror calibration for {arm.name} ({arm.description}).",
        f"# Written by `ik-playground calibrate --arm {arm.name}`; use it with",
        f"#   ik-playground mirror --arm {arm.name} --calibration THIS_FILE --port ... "
        f"--targets ...",
        "#",
        "# Per joint, angles in degrees:",
        "#   servo_deg = zero_offset_deg + direction * q_deg      (servo angle from its centre)",
        "#   pulse_us  = (min_us + max_us)/2 + (max_us - min_us)/travel_deg * servo_deg",
        "# The mirror commands only angles inside the joint limits AND inside min_us..max_us.",
        f"# Pulse widths must lie in {PULSE_MIN_US}..{PULSE_MAX_US} µs. To calibrate a joint: "
        "send",
        "# its centre pulse, read the joint angle, set zero_offset_deg = -that angle (times",
        "# direction); flip direction if the joint turns the wrong way; narrow min_us/max_us",
        "# until the servo never hits its end stops.",
        "",
        f'arm = "{arm.name}"',
        "",
        "[safety]            # optional; command-line flags override these",
        "speed_deg_s = 400.0     # per-joint speed limit [deg/s] (a hobby servo: ~400)",
        "accel_deg_s2 = 4000.0   # per-joint acceleration limit [deg/s^2]; 0 = none",
        "ramp_s = 2.0            # after every (re)connect, ramp to the target over this time [s]",
    ]
    for j, jl in zip(cal.joints, arm.joints):
        lo, hi = math.degrees(jl.lower_rad), math.degrees(jl.upper_rad)
        lines += [
            "",
            f"[joints.{j.name}]    # joint limits [{lo:g}, {hi:g}] deg",
            f"channel = {j.channel}             # controller output, 0-based",
            f"zero_offset_deg = {num(j.zero_offset_deg)}     # servo angle from centre at q = 0",
            f"direction = {j.direction}           # +1 or -1",
            f"min_us = {j.min_us}            # pulse at one end of the servo's travel [µs]",
            f"max_us = {j.max_us}           # pulse at the other end [µs]",
            f"travel_deg = {num(j.travel_deg)}     # servo travel from min_us to max_us [deg]",
            f"home_deg = {num(j.home_deg)}        # start pose when nothing better is known",
        ]
    return "\n".join(lines) + "\n"
