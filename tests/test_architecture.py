"""Flight code stays free of simulator and hardware-link imports.

star_twin/vision and star_twin/control run on the vehicle (or its stand-in): they may
import neither ``mujoco`` (the twin) nor ``serial`` (the HIL links). Checked two ways:
statically, by parsing every module with ``ast`` (imports anywhere, including inside
functions, and ``importlib.import_module`` / ``__import__`` with a literal name), and
dynamically, by importing the estimator in a fresh interpreter.
"""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

import star_twin

PKG = Path(star_twin.__file__).resolve().parent
FLIGHT_PACKAGES = ("vision", "control")
FORBIDDEN = frozenset({"mujoco", "serial"})


def forbidden_imports(source: str, filename: str = "<src>") -> list[tuple[int, str]]:
    """(line, module) of every import of a forbidden top-level package in ``source``."""
    found = []
    for node in ast.walk(ast.parse(source, filename)):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0 and node.module:
                names = [node.module]
        elif isinstance(node, ast.Call):
            f = node.func
            fname = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", None)
            if fname in ("import_module", "__import__") and node.args \
                    and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str):
                names = [node.args[0].value]
        for n in names:
            if n.split(".")[0] in FORBIDDEN:
                found.append((node.lineno, n))
    return found


def _flight_files() -> list[Path]:
    files = []
    for sub in FLIGHT_PACKAGES:
        d = PKG / sub
        if d.is_dir():
            files += sorted(d.rglob("*.py"))
    return files


@pytest.mark.parametrize("src,expect", [
    ("import mujoco", ["mujoco"]),
    ("import numpy, serial.tools.list_ports as lp", ["serial.tools.list_ports"]),
    ("from mujoco import viewer", ["mujoco"]),
    ("from serial import Serial", ["serial"]),
    ("def f():\n    import mujoco\n    return mujoco", ["mujoco"]),
    ("class A:\n    def m(self):\n        from serial.tools import list_ports", ["serial.tools"]),
    ("if False:\n    import serial", ["serial"]),
    ("import importlib\nm = importlib.import_module('mujoco')", ["mujoco"]),
    ("m = __import__('serial')", ["serial"]),
    ("import serializer, mujoco_menagerie\nfrom . import serial\nfrom .mujoco import x", []),
    ("import numpy as np\nfrom star_twin.config import load_config", []),
])
def test_checker_detects_forbidden_imports(src, expect):
    """The static check itself can fail (and does not flag look-alike names)."""
    assert [n for _, n in forbidden_imports(src)] == expect


def test_flight_packages_found():
    assert (PKG / "vision").is_dir()
    names = {p.name for p in _flight_files()}
    assert {"camera.py", "edges.py", "estimator.py", "scans.py", "sensitivity.py",
            "target.py"} <= names


@pytest.mark.parametrize("path", _flight_files(), ids=lambda p: str(p.relative_to(PKG)))
def test_flight_module_imports_no_mujoco_or_serial(path):
    bad = forbidden_imports(path.read_text(), str(path))
    assert not bad, f"{path.relative_to(PKG)} imports {bad}"


def test_control_package_checked_when_present():
    d = PKG / "control"
    if not d.is_dir() or not any(d.rglob("*.py")):
        pytest.skip("star_twin/control has no modules yet")
    assert any(p.is_relative_to(d) for p in _flight_files())


@pytest.mark.parametrize("module", ["star_twin.vision.estimator", "star_twin.control.flight",
                                    "star_twin.control.loop", "star_twin.control.mixer",
                                    "star_twin.control.gains", "star_twin.control.reference"])
def test_fresh_interpreter_import_pulls_in_neither(module):
    code = ("import sys, importlib\n"
            f"importlib.import_module({module!r})\n"
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('mujoco', 'serial'))\n"
            "print(','.join(bad))\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "", f"{module} pulled in {p.stdout.strip()}"


def _imported_modules(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add(node.module)
    return out


@pytest.mark.parametrize("sub", ["vision", "control", "twin", "hil"])
def test_campaigns_sit_on_top(sub):
    """Nothing below the session level imports the campaign package or Dask."""
    bad = [(p.name, m) for p in sorted((PKG / sub).rglob("*.py")) for m in _imported_modules(p)
           if m.startswith("star_twin.campaign") or m.split(".")[0] in ("dask", "distributed")]
    assert bad == [], bad
