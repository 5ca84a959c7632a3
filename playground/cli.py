"""Command line: ``ik-playground [serve|arms|fk|solve|metrics|table|bench|track|mirror|...]``.

Degrees and meters at this edge; radians inside. Exit status 0 on success, 1 when a solve
fails (unreachable, not converged, no solution within the limits), 2 for bad input — always
with a one-line message on stderr.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys

import numpy as np

from .i18n import LANGS
from .kinematics.arm import PRESETS, get_arm
from .kinematics.errors import InvalidInput, PlaygroundError
from .kinematics.fk import check_finite, forward
from .kinematics.metrics import metrics
from .kinematics.numeric import MAX_DAMPING_M, MAX_TOL_M, SEED_TABLE_SIZE
from .kinematics.rotations import rpy_to_matrix
from .kinematics.solve import ALL_SOLVERS, BRANCH_CHOICES, DEFAULT_SOLVER, default_options, solve

EXIT_FAILED = 1
EXIT_BAD_INPUT = 2
BENCH_MAX_N = 100_000   # --n 1,000,000 grew to 2.3 GB before it printed a line


def _finite_or_none(x):
    """JSON has no infinity: an infinite figure (a singularity) is written as null."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def _round_list(a, digits: int = 9) -> list:
    return [round(float(v), digits) + 0.0 for v in np.ravel(a)]  # + 0.0 turns -0.0 into 0.0


def _deg_text(q_rad) -> str:
    return ", ".join(f"{v + 0.0:.4f}" for v in np.round(np.degrees(q_rad), 4))


def _emit(obj, as_json: bool, text: str) -> None:
    print(json.dumps(obj, indent=2, ensure_ascii=False) if as_json else text)


def _option_number(option: str, value: float, low: float, high: float, unit: str,
                   open_low: bool = False, why: str = "") -> float:
    """``value`` if it is finite and within ``[low, high]`` (``(low, high]`` if
    ``open_low``); else InvalidInput naming the option the user typed."""
    if not (math.isfinite(value) and (value > low if open_low else value >= low)
            and value <= high):
        rel = ">" if open_low else "≥"
        raise InvalidInput(f"{option} must be a finite number {rel} {low:g} and ≤ {high:g} "
                           f"[{unit}]{why}, got {value!r}")
    return float(value)


def _q_rad(arm, q_deg: list[float], option: str = "--q") -> np.ndarray:
    q = check_finite(option, q_deg, f"{arm.dof} angles in degrees")
    if q.shape != (arm.dof,):
        raise InvalidInput(f"{arm.name} has {arm.dof} joints "
                           f"({', '.join(arm.joint_names)}); got {q.size} angle(s): "
                           f"{' '.join(str(v) for v in q_deg)}")
    return np.radians(q)


# --- commands -------------------------------------------------------------------------------

def cmd_arms(args) -> int:
    items = []
    for arm in PRESETS.values():
        items.append({
            "name": arm.name, "description": arm.description, "dof": arm.dof, "task": arm.task,
            "link_lengths_m": list(arm.link_lengths_m),
            "joints": [{"name": j.name, "lower_deg": round(math.degrees(j.lower_rad), 6),
                        "upper_deg": round(math.degrees(j.upper_rad), 6)} for j in arm.joints],
            "reach_m": {"inner": arm.reach.inner_m, "outer": arm.reach.outer_m},
        })
    lines = []
    for it in items:
        limits = ", ".join(f"{j['name']} [{j['lower_deg']:g}°, {j['upper_deg']:g}°]"
                           for j in it["joints"])
        lengths = ", ".join(f"{v:g}" for v in it["link_lengths_m"])
        lines.append(f"{it['name']:<8} {it['dof']} DOF, task {it['task']:<4} links ({lengths}) m, "
                     f"reach {it['reach_m']['inner']:.3f}–{it['reach_m']['outer']:.3f} m — "
                     f"{it['description']}\n         limits: {limits}")
    _emit(items, args.json, "\n".join(lines))
    return 0


def cmd_fk(args) -> int:
    arm = get_arm(args.arm)
    res = forward(arm, _q_rad(arm, args.q))
    frames = [{"name": name, "position_m": _round_list(T[:3, 3]),
               "rotation": [_round_list(row) for row in T[:3, :3]]}
              for name, T in zip(list(arm.joint_names) + ["tool"], res.frames)]
    obj = {"arm": arm.name, "q_deg": [float(v) for v in args.q],
           "tip": _round_list(res.tip_m), "frames": frames}
    text = f"tip = ({', '.join(f'{v:.6f}' for v in res.tip_m)}) m"
    _emit(obj, args.json, text)
    return 0


def _rotation(arm, rpy_deg):
    if rpy_deg is None:
        return None
    r = check_finite("--rpy", rpy_deg, "roll pitch yaw in degrees")
    return rpy_to_matrix(*np.radians(r))


def cmd_solve(args) -> int:
    arm = get_arm(args.arm)
    rotation = _rotation(arm, args.rpy)
    target = check_finite("--target", args.target, f"{arm.position_dim} coordinates in m")
    if target.shape != (arm.position_dim,):
        raise InvalidInput(f"{arm.name} takes --target with {arm.position_dim} coordinates (m); "
                           f"got {target.size}: {' '.join(str(v) for v in args.target)}")
    q0 = None if args.start is None else _q_rad(arm, args.start, "--from")
    changes = {}
    if args.tol is not None:
        changes["tol_m"] = _option_number("--tol", args.tol, 0.0, MAX_TOL_M, "m", open_low=True,
                                          why=" (a looser one calls a miss converged)")
    if args.max_iter is not None:
        if args.max_iter < 1:
            raise InvalidInput(f"--max-iter must be a whole number ≥ 1, got {args.max_iter}")
        changes["max_iter"] = args.max_iter
    if args.lam is not None:
        changes["lam"] = _option_number("--lambda", args.lam, 0.0, MAX_DAMPING_M, "m")
    if args.max_step is not None:
        if not (args.max_step == 0 or 0 < args.max_step < math.inf):
            raise InvalidInput(f"--max-step must be 0 (no cap) or a finite number of radians "
                               f"> 0, got {args.max_step}")
        changes["max_step_rad"] = None if args.max_step == 0 else args.max_step
    if args.restarts is not None:
        if not 0 <= args.restarts <= SEED_TABLE_SIZE:
            raise InvalidInput(f"--restarts must be a whole number from 0 to {SEED_TABLE_SIZE} "
                               f"(the seed poses there are), got {args.restarts}")
        changes["restarts"] = args.restarts
    solver = args.solver
    options = default_options(solver if solver != "analytic" else DEFAULT_SOLVER, **changes)
    result = solve(arm, target, rotation, solver=solver, q0=q0, branch=args.branch,
                   options=options)
    obj = {
        "arm": arm.name, "solver": solver, "status": result.status.value,
        "converged": result.converged, "q_deg": _round_list(np.degrees(result.q), 6),
        "iterations": result.iterations, "error_m": float(result.error_m),
        "message": result.message,
    }
    if arm.task == "pose" and rotation is not None:
        obj["error_rad"] = float(result.error_rad)
    if solver == "analytic":
        obj["branch"] = result.branch
        obj["solutions"] = [{"branch": s.branch, "q_deg": _round_list(np.degrees(s.q), 6),
                             "within_limits": bool(s.within_limits)}
                            for s in result.solutions]
    lines = [f"{result.status.value}: q = ({_deg_text(result.q)})° — {result.message}"]
    if solver == "analytic" and args.branch == "all":
        for s in result.solutions:
            mark = "" if s.within_limits else "  (outside the joint limits)"
            lines.append(f"  {s.branch:<22} ({_deg_text(s.q)})°{mark}")
    _emit(obj, args.json, "\n".join(lines))
    if not result.converged:
        print(f"ik-playground: {result.message}", file=sys.stderr)
        return EXIT_FAILED
    return 0


def cmd_metrics(args) -> int:
    arm = get_arm(args.arm)
    m = metrics(arm, _q_rad(arm, args.q))
    obj = {
        "arm": arm.name, "q_deg": [float(v) for v in args.q],
        "sigma": _round_list(m.sigma, 12), "condition": _finite_or_none(m.condition),
        "manipulability": float(m.manipulability), "det": m.det,
        "deg_per_mm_worst": _finite_or_none(m.deg_per_mm_worst),
        "deg_per_mm_best": _finite_or_none(m.deg_per_mm_best),
        "step_speed_deg_s": _finite_or_none(m.step_speed_deg_s),
        "servo_limit_deg_s": m.servo_limit_deg_s, "over_servo_limit": m.over_servo_limit,
    }
    kappa = f"{m.condition:.1f}" if math.isfinite(m.condition) else "inf (singular)"
    worst = f"{m.deg_per_mm_worst:.3f}" if math.isfinite(m.deg_per_mm_worst) else "inf"
    speed = f"{m.step_speed_deg_s:.0f}" if math.isfinite(m.step_speed_deg_s) else "inf"
    text = "\n".join([
        "σ = (" + ", ".join(f"{s:.6f}" for s in m.sigma) + ")",
        f"κ = {kappa}",
        f"w = {m.manipulability:.7f}" + (f"   det J = {m.det:.7f}" if m.det is not None else ""),
        f"°/mm: weakest {worst}, strongest {m.deg_per_mm_best:.3f}",
        f"a {m.step_mm:g} mm step along the weakest direction at {m.rate_hz:g} Hz: "
        f"{speed} °/s (servo limit {m.servo_limit_deg_s:g} °/s"
        f"{', OVER' if m.over_servo_limit else ''})",
    ])
    _emit(obj, args.json, text)
    return 0


def cmd_table(args) -> int:
    from .tables import TABLES

    print(TABLES[args.name]())
    return 0


def cmd_bench(args) -> int:
    from . import bench

    arms = list(bench.ALL_ARMS) if args.arm == "all" else [get_arm(args.arm).name]
    if args.n < 10:
        raise InvalidInput(f"--n must be at least 10 (a p99 needs samples), got {args.n}")
    if args.n > BENCH_MAX_N:
        raise InvalidInput(f"--n must be at most {BENCH_MAX_N:,} targets per arm (the batched "
                           f"solves hold them all in memory), got {args.n:,}")
    if args.seed < 0:
        raise InvalidInput(f"--seed must be a whole number ≥ 0, got {args.seed}")
    rows = bench.run(arms, args.n, args.seed)
    _emit(bench.rows_as_dicts(rows), args.json, bench.format_rows(rows))
    return 0


def cmd_serve(args) -> int:
    from .app.server import serve

    check_serve_options(args)
    return serve(host=args.host, port=args.port, arm_name=args.arm, urdf=args.urdf,
                 tip_link=args.tip, mirror=args.mirror, calibration=args.calibration,
                 mirror_device=args.device or "firmware",
                 allow_origins=tuple(args.allow_origin or ()),
                 require_token=True if args.require_token else None,
                 package_roots=package_roots(args.package_root or ()), lang=args.lang,
                 processes=args.processes)


def check_serve_options(args) -> None:
    """The ``serve`` options the parser cannot check alone, before anything is bound or
    opened: one line naming the option, what came and what it takes. An option that only
    means something beside another (``--tip`` beside ``--urdf``) is refused alone rather
    than ignored."""
    from .app.guard import Origin
    from .app.processes import check_processes

    if not 0 <= args.port <= 65535:
        raise InvalidInput(f"--port must be 1 to 65535 (or 0 for any free port), "
                           f"got {args.port}")
    if not args.host.strip() or any(c.isspace() for c in args.host):
        raise InvalidInput(f"--host must be an address of this machine, such as 127.0.0.1, "
                           f"::1 or 0.0.0.0, got {args.host!r}")
    if args.urdf is not None and not os.path.isfile(args.urdf):
        what = "a folder" if os.path.isdir(args.urdf) else "no such file"
        raise InvalidInput(f"--urdf {args.urdf!r}: {what}; expected a URDF file")
    for option, value, needs in (("--tip", args.tip, "--urdf"),
                                 ("--package-root", args.package_root, "--urdf"),
                                 ("--calibration", args.calibration, "--mirror"),
                                 ("--device", args.device, "--mirror")):
        if value is not None and getattr(args, needs[2:]) is None:
            raise InvalidInput(f"{option} applies to {needs}, which was not given; add "
                               f"{needs} {'FILE' if needs == '--urdf' else 'URL'} or drop "
                               f"{option}")
    check_processes(args.processes, args.mirror)
    if args.mirror is not None and not args.mirror.strip():
        raise InvalidInput("--mirror must be a pyserial URL (/dev/ttyUSB0, COM3, "
                           "socket://host:port) or emulator, got ''")
    for origin in args.allow_origin or ():
        try:
            Origin.parse(origin)
        except InvalidInput as exc:
            raise InvalidInput(f"--allow-origin: {exc}") from None


def package_roots(given) -> dict[str, str]:
    """``--package-root NAME=DIR`` options as {NAME: DIR}; each DIR must be a folder."""
    roots: dict[str, str] = {}
    for item in given:
        name, sep, folder = item.partition("=")
        if not sep or not name or not folder:
            raise InvalidInput(f"--package-root {item!r}: expected NAME=DIR, e.g. "
                               f"so101_description=./so101")
        if not os.path.isdir(folder):
            raise InvalidInput(f"--package-root {item!r}: {folder!r} is not a folder")
        roots[name] = folder
    return roots


def cmd_export_urdf(args) -> int:
    from .robots import arm_to_urdf

    text = arm_to_urdf(get_arm(args.arm))
    if args.output in (None, "-"):
        sys.stdout.write(text)
    else:
        try:
            with open(args.output, "w", encoding="utf-8") as fh:
                fh.write(text)
        except OSError as exc:
            raise InvalidInput(f"cannot write {args.output!r}: {exc.strerror}") from None
        print(f"wrote {args.output}", file=sys.stderr)
    return 0


# --- parser ---------------------------------------------------------------------------------

# What argparse should read as a negative number rather than an option: the decimal and
# exponent forms float() takes (-5, -.5, -5., -1e-3, -3E+1), and -inf/-nan, which then get the
# usual "must be finite". Python 3.10-3.13 count only -5 and -.5 (3.14 also the exponents), so
# `--target 0 -1e-3` failed there as an unknown option.
NEGATIVE_NUMBER = re.compile(r"-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?\Z|-(inf|infinity|nan)\Z",
                             re.IGNORECASE)


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        # A private attribute of argparse (3.10-3.14 all have it, used with .match); a version
        # without it keeps argparse's own rule, and test_cli's negative-number test says so.
        if hasattr(self, "_negative_number_matcher"):
            self._negative_number_matcher = NEGATIVE_NUMBER

    def error(self, message: str):  # one line, exit 2, like every other bad input
        self.exit(EXIT_BAD_INPUT, f"ik-playground: {message} (see --help)\n")


def _arm_arg(p):
    p.add_argument("--arm", required=True, help=f"one of: {', '.join(PRESETS)}")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="ik-playground", description="Interactive inverse-kinematics "
                     "playground. With no command, serves the browser playground.")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)

    p = sub.add_parser("serve", help="serve the browser playground (the default)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to bind (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=int, default=8080)
    p.add_argument("--arm", default="planar2", help=f"initial arm: {', '.join(PRESETS)}")
    p.add_argument("--urdf", metavar="FILE", help="also offer (and start with) this URDF's arm")
    p.add_argument("--tip", metavar="LINK", help="the URDF link the tool sits on")
    p.add_argument("--package-root", metavar="NAME=DIR", action="append",
                   help="where the URDF's package://NAME/… meshes live (repeatable); other "
                        "meshes are read only from the URDF's own folder")
    p.add_argument("--mirror", metavar="URL",
                   help="drive servos with the solved poses: a pyserial URL (/dev/ttyUSB0, "
                        "COM3, socket://host:port) or 'emulator'")
    p.add_argument("--calibration", metavar="FILE",
                   help="mirror calibration (TOML; --device feetech: LeRobot's calibration "
                        "JSON)")
    p.add_argument("--device", choices=("firmware", "maestro", "feetech"), default=None,
                   help="what is on the mirror port (default: the project firmware; feetech: "
                        "STS bus servos, SO-100/SO-101)")
    p.add_argument("--allow-origin", action="append", metavar="ORIGIN",
                   help="also accept pages from this origin, e.g. https://arm.example.org "
                        "(repeatable; default: only the page's own origin)")
    p.add_argument("--require-token", action="store_true",
                   help="ask for the printed join token even on loopback, e.g. behind a "
                        "reverse proxy (off loopback it is always asked for)")
    p.add_argument("--lang", choices=LANGS, default="en",
                   help="the language a new tab starts in (each tab can switch in its panel; "
                        "opening a Korean lesson switches to Korean)")
    p.add_argument("--processes", type=int, default=1, metavar="N",
                   help="serve the port from N processes, each tab in one of them: a "
                        "classroom of tabs then uses N cores (default 1; not with --mirror)")
    p.set_defaults(func=cmd_serve)

    p = sub.add_parser("export-urdf", help="write an arm preset as a URDF")
    _arm_arg(p)
    p.add_argument("-o", "--output", metavar="FILE", help="file to write (default: stdout)")
    p.set_defaults(func=cmd_export_urdf)

    p = sub.add_parser("arms", help="list the arm presets")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_arms)

    p = sub.add_parser("fk", help="forward kinematics of joint angles in degrees")
    _arm_arg(p)
    p.add_argument("--q", nargs="+", type=float, required=True, metavar="DEG")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_fk)

    p = sub.add_parser("solve", help="inverse kinematics of a target in meters")
    _arm_arg(p)
    p.add_argument("--target", nargs="+", type=float, required=True, metavar="X")
    p.add_argument("--rpy", nargs=3, type=float, metavar=("R", "P", "Y"),
                   help="tool orientation, roll pitch yaw in degrees (arm6)")
    p.add_argument("--solver", choices=ALL_SOLVERS, default=DEFAULT_SOLVER,
                   help=f"default: {DEFAULT_SOLVER}")
    p.add_argument("--lambda", dest="lam", type=float, help="damping λ for dls [m]")
    p.add_argument("--branch", choices=BRANCH_CHOICES + ("front", "back"), default="nearest",
                   help="analytic: which solution (nearest to --from by default)")
    p.add_argument("--from", dest="start", nargs="+", type=float, metavar="DEG",
                   help="starting / current pose in degrees (default: home)")
    p.add_argument("--tol", type=float, help="position tolerance [m] (default 1e-6)")
    p.add_argument("--max-iter", type=int, help="iteration cap (default 100)")
    p.add_argument("--max-step", type=float, metavar="RAD",
                   help="cap on each joint's step per iteration [rad] (default 0.5; 0: none)")
    p.add_argument("--restarts", type=int, help="restarts from nearest seed poses (default 8)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_solve)

    p = sub.add_parser("metrics", help="σ, κ, w, det J and gear ratios at joint angles")
    _arm_arg(p)
    p.add_argument("--q", nargs="+", type=float, required=True, metavar="DEG")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_metrics)

    p = sub.add_parser("table", help="print one of the article's tables, computed live")
    p.add_argument("name", choices=("singularity", "damping", "nullspace"))
    p.set_defaults(func=cmd_table)

    p = sub.add_parser("bench", help="benchmark every solver on random reachable targets")
    p.add_argument("--arm", default="all", help=f"all, or one of: {', '.join(PRESETS)}")
    p.add_argument("--n", type=int, default=10_000,
                   help=f"targets per arm, 10 to {BENCH_MAX_N:,} (default 10,000)")
    p.add_argument("--seed", type=int, default=1, help="random seed, ≥ 0 (default 1)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_bench)

    from .track import add_track_parser  # the fixed-rate controller

    add_track_parser(sub)

    from .hardware.commands import add_commands  # mirror, ports, calibrate (no pyserial import)

    add_commands(sub)
    return parser


def one_line(exc: BaseException) -> str:
    """An error as the one line the CLI prints: every run of whitespace (the line breaks and
    padding numpy puts into an array it prints at 75 columns, a path's newline) is one space.

    >>> import numpy as np
    >>> one_line(ValueError(f"got {np.array([np.nan, 1e300, -1e300, 1.23456789, 2.3456789])}"))
    'got [ nan 1.00000000e+300 -1.00000000e+300 1.23456789e+000 2.34567890e+000]'
    """
    return " ".join(str(exc).split())


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    raw = list(argv if argv is not None else sys.argv[1:])
    if not raw or (raw[0].startswith("-") and raw[0] not in ("-h", "--help")):
        raw = ["serve"] + raw            # `ik-playground [--port P] …` is `serve [--port P] …`
    args = parser.parse_args(raw)
    try:
        return args.func(args)
    except PlaygroundError as exc:
        print(f"ik-playground: {one_line(exc)}", file=sys.stderr)
        return EXIT_BAD_INPUT if isinstance(exc, InvalidInput) else EXIT_FAILED
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:              # `ik-playground table damping | head -3`
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())   # so the exit's flush can't fail again
        return EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())
