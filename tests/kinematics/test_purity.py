"""The kinematics core is pure numpy plus its compiled kernel: it loads neither viser nor serial
nor the rest of the app, and numba only once a solve needs the kernel."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

import playground.kinematics

CORE_DIR = Path(playground.kinematics.__file__).parent
SUBMODULES = sorted(
    ".".join(p.relative_to(CORE_DIR).with_suffix("").parts).removesuffix(".__init__")
    for p in CORE_DIR.rglob("*.py")
    if p.name != "__main__.py" and p.relative_to(CORE_DIR) != Path("__init__.py"))
COMPILED = ("kernel.chain", "kernel.linalg", "kernel.step", "kernel.loop", "kernel.tick",
            "kernel.closed", "kernel.conditioning")
FORBIDDEN = ("viser", "serial", "playground.app", "playground.hardware")


def test_the_core_has_the_expected_modules():
    # Guards the glob below against silently testing nothing.
    for name in ("arm", "fk", "jacobian", "kernel", "numeric", "metrics", "select", "solve",
                 "workspace", "rotations", "analytic", "errors", *COMPILED):
        assert name in SUBMODULES


def loaded_after_import(modules: list[str]) -> list[str]:
    """Import ``modules`` in a fresh interpreter; return every module name loaded."""
    code = ("import importlib, json, sys\n"
            f"for m in {modules!r}:\n"
            "    importlib.import_module(m)\n"
            "print(json.dumps(sorted(sys.modules)))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=120)
    return json.loads(out.stdout)


def forbidden_in(names: list[str]) -> list[str]:
    return [n for n in names if any(n == f or n.startswith(f + ".") for f in FORBIDDEN)]


@pytest.mark.parametrize("module", ["playground.kinematics"]
                         + [f"playground.kinematics.{m}" for m in SUBMODULES])
def test_importing_the_core_loads_no_ui_or_hardware(module):
    loaded = loaded_after_import([module])
    assert module in loaded
    assert forbidden_in(loaded) == []


def test_importing_every_core_module_together_loads_no_ui_or_hardware():
    loaded = loaded_after_import([f"playground.kinematics.{m}" for m in SUBMODULES])
    assert forbidden_in(loaded) == []
    assert "numpy" in loaded        # sanity: the probe does see real imports


@pytest.mark.parametrize("module", ["playground.kinematics"]
                         + [f"playground.kinematics.{m}" for m in SUBMODULES if m not in COMPILED])
def test_importing_the_core_does_not_load_numba(module):
    # The kernel loads on the first solve, so --help, arms and argument errors stay instant.
    loaded = loaded_after_import([module])
    assert module in loaded
    assert [n for n in loaded if n == "numba" or n.startswith("numba.")] == []


def imported_names(path: Path) -> list[str]:
    """Absolute names of every module ``path`` imports (relative imports resolved)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = ["playground", "kinematics"]
    if path.is_relative_to(CORE_DIR):   # a module of the kernel subpackage sits one deeper
        package += list(path.parent.relative_to(CORE_DIR).parts)
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            names.append(mod)
            names += [f"{mod}.{a.name}" for a in node.names]
    return names


def test_no_core_source_imports_the_app_or_the_hardware():
    offenders = {}
    for path in sorted(CORE_DIR.rglob("*.py")):
        bad = forbidden_in(imported_names(path))
        if bad:
            offenders[path.name] = bad
    assert offenders == {}


def test_the_source_scan_resolves_relative_imports(tmp_path):
    # The scanner itself must see `from ..app import x` as playground.app.
    probe = tmp_path / "probe.py"
    probe.write_text("from ..app import session\nfrom . import fk\nimport serial.tools\n")
    names = imported_names(probe)
    assert "playground.app.session" in names and "playground.kinematics.fk" in names
    assert forbidden_in(names) == ["playground.app", "playground.app.session", "serial.tools"]
