"""The HAL boundary (issue #9 item 3): the control core imports nothing of the HIL link.

Two proofs: a fresh interpreter imports every module of the core and finds no MAVLink code
loaded (transitive imports included), and a static pass over the core's source finds no import
of it either (so a lazy import inside a function cannot slip by)."""
from __future__ import annotations

import ast
import os
import pkgutil
import subprocess
import sys

import autopilot
import autopilot.control
import autopilot.estimator
import autopilot.flight

FORBIDDEN = ("pymavlink", "quadsitl.mavlink_udp", "quadsitl.mavlink_fast",
             "autopilot.hal.mavlink_hil", "autopilot.node")
CORE_MODULES = ("autopilot.hal",)   # the packages below are checked whole, module by module
CORE_PACKAGES = (autopilot.control, autopilot.estimator, autopilot.flight)


def _core_module_names() -> list[str]:
    names = list(CORE_MODULES)
    for pkg in CORE_PACKAGES:
        names.append(pkg.__name__)
        names += [f"{pkg.__name__}.{m.name}" for m in pkgutil.iter_modules(pkg.__path__)]
    return sorted(names)


def _core_files() -> list[str]:
    root = os.path.dirname(autopilot.__file__)
    files = []
    for name in _core_module_names():
        rel = name.split(".")[1:]
        path = os.path.join(root, *rel)
        files.append(os.path.join(path, "__init__.py") if os.path.isdir(path) else path + ".py")
    return files


def _forbidden(module: str) -> bool:
    return any(module == f or module.startswith(f + ".") for f in FORBIDDEN)


def test_importing_the_control_core_loads_no_mavlink_code():
    names = _core_module_names()
    assert len(names) > 25   # the control and estimator packages were found
    code = ("import importlib, sys\n"
            f"for name in {names!r}:\n"
            "    importlib.import_module(name)\n"
            f"bad = sorted(m for m in sys.modules if any(m == f or m.startswith(f + '.') "
            f"for f in {FORBIDDEN!r}))\n"
            "print('LOADED', bad)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, cwd=os.path.dirname(os.path.dirname(autopilot.__file__)))
    assert out.returncode == 0, out.stderr
    assert "LOADED []" in out.stdout, out.stdout


def _imported_modules(source: str, package: str) -> list[str]:
    """Every module an import statement in ``source`` (a module of ``package``) names."""
    mods = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            mods += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:   # relative: resolve against the file's package
                parts = package.split(".")
                parts = parts[:len(parts) - node.level + 1]
                base = ".".join(parts + ([base] if base else []))
            mods += [base] + [f"{base}.{a.name}" for a in node.names]
    return mods


def test_no_core_source_file_imports_the_hil_link():
    root = os.path.dirname(os.path.dirname(autopilot.__file__))
    files = _core_files()
    assert all(os.path.isfile(f) for f in files), [f for f in files if not os.path.isfile(f)]
    offenders = []
    for path in files:
        package = os.path.relpath(os.path.dirname(path), root).replace(os.sep, ".")
        with open(path, encoding="utf-8") as f:
            mods = _imported_modules(f.read(), package)
        offenders += [(os.path.relpath(path, root), m) for m in mods if _forbidden(m)]
    assert offenders == []


def test_the_static_check_catches_forbidden_imports_in_every_form():
    src = ("import pymavlink.mavutil\n"
           "def later():\n"
           "    from ..hal import mavlink_hil\n"
           "    from quadsitl.mavlink_fast import HIL_SENSOR\n"
           "from . import mixer\n")
    mods = _imported_modules(src, "autopilot.control")
    assert [m for m in mods if _forbidden(m)] == [
        "pymavlink.mavutil", "autopilot.hal.mavlink_hil", "quadsitl.mavlink_fast",
        "quadsitl.mavlink_fast.HIL_SENSOR"]
    assert "autopilot.control.mixer" in mods
    assert not _forbidden("autopilot.hal") and not _forbidden("quadsitl.mavlink_udpx")


FLIGHT_STACK_FORBIDDEN = ("time", "socket", "select", "selectors", "datetime", "threading")


def test_the_flight_stack_reads_no_clock_and_opens_no_socket():
    """autopilot.flight takes time from the sensor samples and wall time as a value passed in
    (``FlightStack.wall_s``): its own sources import no clock, socket or thread module."""
    pkg_dir = os.path.dirname(autopilot.flight.__file__)
    offenders = []
    for m in pkgutil.iter_modules([pkg_dir]):
        with open(os.path.join(pkg_dir, m.name + ".py"), encoding="utf-8") as f:
            mods = _imported_modules(f.read(), "autopilot.flight")
        offenders += [(m.name, x) for x in mods
                      if x.split(".")[0] in FLIGHT_STACK_FORBIDDEN or _forbidden(x)]
    assert len(list(pkgutil.iter_modules([pkg_dir]))) >= 3   # stack, events, param table
    assert offenders == []
    assert [x for x in _imported_modules("import time\nfrom time import monotonic\n",
                                         "autopilot.flight")
            if x.split(".")[0] in FLIGHT_STACK_FORBIDDEN] == ["time", "time", "time.monotonic"]
