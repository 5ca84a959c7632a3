"""Every option of ``mirror``, ``calibrate``, ``ports``, ``track`` and ``serve`` refuses a bad
value before any work: exit 2 and one line on stderr that names the option, quotes what it got
and says what it takes. Nothing is opened, bound or written first (the mirror cases point at
``loop://``, which would otherwise be opened and waited on for the whole --connect-timeout).

``mirror --arrive-timeout -1``, ``--baud -9600`` and ``--connect-timeout nan`` were accepted
(the last one waited forever: a NaN deadline is never reached).
"""

from __future__ import annotations

import subprocess
import sys

import pytest

from playground.cli import main


def one_line(err: str) -> str:
    line = err.strip("\n")
    assert line and "\n" not in line, err
    assert line.startswith("ik-playground: ") and "Traceback" not in line, err
    return line


def run_inline(capsys, argv: list[str]) -> tuple[int, str]:
    try:
        code = main(list(argv))
    except SystemExit as exc:      # argparse's own refusals
        code = exc.code
    out, err = capsys.readouterr()
    assert out == "", out
    return code, err


@pytest.fixture
def targets(tmp_path):
    path = tmp_path / "targets.csv"
    path.write_text("x,y\n0.25,0.15\n")
    return str(path)


# (extra argv, the option named, what was received as printed, what it takes)
MIRROR = {
    "arrive-negative": (["--arrive-timeout", "-1"], "--arrive-timeout", "got -1.0", "≥ 0"),
    "arrive-nan": (["--arrive-timeout", "nan"], "--arrive-timeout", "got nan", "finite"),
    "arrive-inf": (["--arrive-timeout", "inf"], "--arrive-timeout", "got inf", "≤ 3600"),
    "baud-negative": (["--baud", "-9600"], "--baud", "got -9600", "from 300 to 4,000,000"),
    "baud-zero": (["--baud", "0"], "--baud", "got 0", "bits per second"),
    "baud-huge": (["--baud", "99999999999"], "--baud", "got 99999999999", "4,000,000"),
    "baud-text": (["--baud", "fast"], "--baud", "'fast'", "int"),
    "connect-nan": (["--connect-timeout", "nan"], "--connect-timeout", "got nan", "finite"),
    "connect-zero": (["--connect-timeout", "0"], "--connect-timeout", "got 0.0", "> 0"),
    "connect-negative": (["--connect-timeout", "-5"], "--connect-timeout", "got -5.0", "> 0"),
    "connect-huge": (["--connect-timeout", "1e9"], "--connect-timeout", "got 1000000000.0",
                     "≤ 3600"),
    "rate-nan": (["--rate", "nan"], "--rate", "got nan", "1…100 Hz"),
    "rate-zero": (["--rate", "0"], "--rate", "got 0", "1…100 Hz"),
    "speed-negative": (["--speed", "-1"], "--speed", "got -1.0", "> 0"),
    "speed-inf": (["--speed", "inf"], "--speed", "got inf", "finite"),
    "speed-huge": (["--speed", "1e300"], "--speed", "got 1e+300", "≤ 10000 [°/s]"),
    "accel-nan": (["--accel", "nan"], "--accel", "got nan", "≥ 0"),
    "accel-negative": (["--accel", "-1"], "--accel", "got -1.0", "≥ 0"),
    "ramp-negative": (["--ramp", "-1"], "--ramp", "got -1.0", "≥ 0"),
    "ramp-huge": (["--ramp", "1e9"], "--ramp", "got 1000000000.0", "≤ 60 [s]"),
    "port-empty": (["--port", ""], "--port", "got ''", "socket://HOST:PORT"),
    "trace-empty": (["--trace", ""], "--trace", "got ''", "a file to write"),
    "device-unknown": (["--device", "ur5"], "--device", "'ur5'", "firmware"),
    "solver-unknown": (["--solver", "magic"], "--solver", "'magic'", "choose from"),
    "stop-action": (["--stop-action", "drop"], "--stop-action", "'drop'", "hold"),
}


@pytest.mark.parametrize("extra, option, got, expected", MIRROR.values(), ids=MIRROR.keys())
def test_mirror_refuses_bad_options_before_opening_the_port(capsys, targets, extra, option,
                                                             got, expected):
    argv = ["mirror", "--arm", "planar2", "--port", "loop://", "--targets", targets]
    code, err = run_inline(capsys, argv + extra)
    line = one_line(err)
    assert code == 2, line
    assert option in line and got in line and expected in line, line
    assert "mirror:" not in err        # the mirror never started: no "mirror: connected"


CALIBRATE = {
    "arm-unknown": (["--arm", "ur5"], "unknown arm 'ur5'", "planar2, planar3"),
    "output-empty": (["--arm", "planar2", "-o", ""], "--output", "got ''"),
    "output-folder": (["--arm", "planar2", "-o", "FOLDER", "--force"], "--output", "is a folder"),
    "output-exists": (["--arm", "planar2", "-o", "EXISTING"], "--output", "pass --force"),
    "output-unwritable": (["--arm", "planar2", "-o", "FOLDER/none/c.toml"], "--output",
                          "cannot write"),
}


@pytest.mark.parametrize("argv, says, also", CALIBRATE.values(), ids=CALIBRATE.keys())
def test_calibrate_refuses_bad_options(capsys, tmp_path, argv, says, also):
    existing = tmp_path / "existing.toml"
    existing.write_text("keep me\n")
    argv = [a.replace("FOLDER", str(tmp_path)).replace("EXISTING", str(existing))
            for a in argv]
    code, err = run_inline(capsys, ["calibrate", *argv])
    line = one_line(err)
    assert code == 2 and says in line and also in line, line
    assert existing.read_text() == "keep me\n"


def test_ports_refuses_what_it_does_not_take(capsys):
    code, err = run_inline(capsys, ["ports", "--baud", "9600"])
    assert code == 2 and "unrecognized arguments: --baud 9600" in one_line(err)


TO = ["--arm", "planar2", "--to", "0.2", "0.1"]
TRACK = {
    "rate-huge": (TO + ["--rate", "1e9"], "--rate", "got 1000000000.0", "≤ 200 [Hz]"),
    "rate-nan": (TO + ["--rate", "nan"], "--rate", "got nan", "finite"),
    "lambda-negative": (TO + ["--lambda", "-1"], "--lambda", "got -1.0", "≥ 0"),
    "speed-zero": (TO + ["--speed", "0"], "--speed", "got 0.0", "> 0"),
    "servo-inf": (TO + ["--servo-limit", "inf"], "--servo-limit", "got inf", "finite"),
    "duration-negative": (TO + ["--duration", "-1"], "--duration", "got -1.0", "≤ 600 [s]"),
    "duration-nan": (TO + ["--duration", "nan"], "--duration", "got nan", "finite"),
    "tol-nan": (TO + ["--tol", "nan"], "--tol", "got nan", "≤ 1 [m]"),
    "to-nan": (["--arm", "planar2", "--to", "0.2", "nan"], "--to", "0.2 nan", "finite"),
    "to-short": (["--arm", "planar2", "--to", "0.2"], "--to", "got 1: 0.2", "2 numbers"),
    "line-short": (["--arm", "planar2", "--line", "0.2", "0.1", "0.2"], "--line",
                   "got 3: 0.2 0.1 0.2", "4 numbers"),
    "path-missing": (["--arm", "planar2", "--path", "NONE.csv"], "--path", "NONE.csv",
                     "expected a CSV"),
    "from-q-short": (TO + ["--from-q", "1"], "--from-q", "got 1.0", "2 finite angles"),
    "from-q-nan": (TO + ["--from-q", "nan", "1"], "--from-q", "got nan 1.0", "finite"),
    "csv-empty": (TO + ["--csv", ""], "--csv", "got ''", "a file to write"),
    "csv-unwritable": (TO + ["--csv", "NONE/x.csv"], "--csv", "NONE/x.csv", "cannot write"),
    "arm-unknown": (["--arm", "ur5", "--to", "0.2", "0.1"], "--arm", "'ur5'", "planar2"),
    "solver-unknown": (TO + ["--solver", "newton"], "--solver", "'newton'", "choose from"),
}


@pytest.mark.parametrize("argv, option, got, expected", TRACK.values(), ids=TRACK.keys())
def test_track_refuses_bad_options(capsys, tmp_path, argv, option, got, expected):
    argv = [a.replace("NONE", str(tmp_path / "none")) for a in argv]
    got = got.replace("NONE", str(tmp_path / "none"))
    code, err = run_inline(capsys, ["track", *argv])
    line = one_line(err)
    assert code == 2, line
    assert option in line and got in line and expected in line, line


SERVE = {
    "port-negative": (["--port", "-1"], "--port", "got -1", "1 to 65535"),
    "port-huge": (["--port", "70000"], "--port", "got 70000", "0 for any free port"),
    "host-empty": (["--host", ""], "--host", "got ''", "127.0.0.1"),
    "urdf-missing": (["--urdf", "NONE.urdf"], "--urdf", "NONE.urdf", "no such file"),
    "urdf-empty": (["--urdf", ""], "--urdf", "''", "expected a URDF file"),
    "tip-alone": (["--tip", "gripper"], "--tip", "--urdf", "was not given"),
    "package-root-alone": (["--package-root", "x=."], "--package-root", "--urdf",
                           "was not given"),
    "calibration-alone": (["--calibration", "cal.toml"], "--calibration", "--mirror",
                          "was not given"),
    "device-alone": (["--device", "feetech"], "--device", "--mirror", "was not given"),
    "mirror-empty": (["--mirror", ""], "--mirror", "got ''", "emulator"),
    "origin-bad": (["--allow-origin", "evil"], "--allow-origin", "'evil'", "http://host:port"),
    "arm-unknown": (["--arm", "ur5"], "unknown arm", "'ur5'", "planar2"),
    "processes-zero": (["--processes", "0"], "--processes", "got 0", "from 1 to 16"),
    "processes-many": (["--processes", "99"], "--processes", "got 99", "from 1 to 16"),
    "processes-with-mirror": (["--processes", "2", "--mirror", "emulator"], "--processes 2",
                              "--mirror", "only one process can own the serial port"),
}


@pytest.mark.parametrize("argv, option, got, expected", SERVE.values(), ids=SERVE.keys())
def test_serve_refuses_bad_options_before_serving(tmp_path, argv, option, got, expected):
    # A separate process with a timeout: were an option to slip through, it would serve.
    argv = [a.replace("NONE", str(tmp_path / "none")) for a in argv]
    got = got.replace("NONE", str(tmp_path / "none"))
    proc = subprocess.run([sys.executable, "-m", "playground.cli", "serve", "--port", "0",
                           *argv], capture_output=True, text=True, timeout=120)
    line = one_line(proc.stderr)
    assert proc.returncode == 2, line
    assert option in line and got in line and expected in line, line
    assert proc.stdout == ""
