"""The package graph is layered and has no import cycle — read from the sources (ast), nothing
is imported.

Layers, top to bottom (a package imports only the ones below it, and third-party code)::

    quadsitl_app, bench, fuzz   the ``quadsitl`` command, the benchmarks, the fuzzer (consumers)
    gcs_scripts                 ground-station tools; only its SITL studies (STUDIES) also
                                import autopilot or simulator
    autopilot | simulator       the two vehicle processes, each on the base library alone
    quadsitl                    the base library

``tests`` may import anything; nothing else imports ``tests`` or a consumer.

What counts as an import: every ``import`` / ``from … import`` statement of a module — at
module level, in a class body, in a function or method, under ``try`` — but none under
``if TYPE_CHECKING:`` (never executed). Function-local imports count for the layers *and* for
cycles: a local import still runs, and a cycle that only works because the import is deferred
to a call is still a cycle. Importing ``a.b.c`` also runs the ``__init__`` of ``a`` and
``a.b``, so those are edges too (but not the packages holding the importer itself, already
being initialised). ``from a import b`` names module ``a.b`` when the repository has it, else
``a``. Not seen: ``importlib`` calls and ``python -m …`` / ``-c …`` in subprocesses.
"""
from __future__ import annotations

import ast
import os
from collections import deque
from dataclasses import dataclass
from functools import lru_cache

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

BASE = "quadsitl"
CONSUMERS = ("quadsitl_app", "bench", "fuzz")
TESTS = "tests"
# The packages each package may import, besides itself (tests: all).
MAY_IMPORT = {
    "quadsitl": set(),
    "simulator": {BASE},
    "autopilot": {BASE},
    "gcs_scripts": {BASE},     # + autopilot, simulator from the STUDIES below
    "quadsitl_app": {BASE, "simulator", "autopilot", "gcs_scripts"},
    "bench": {BASE, "simulator", "autopilot", "gcs_scripts"},
    "fuzz": {BASE, "simulator", "autopilot", "gcs_scripts"},
}
# The SITL-only studies of gcs_scripts (a package entry covers its modules): they may import
# autopilot and simulator. Every other gcs_scripts module is a generic ground-station tool (it
# flies real hardware too) and reaches neither, not even through another module.
STUDIES = (
    "gcs_scripts.sitl",              # the SITL launcher (SitlVehicle)
    "gcs_scripts.flights",           # the experiments' scripted flights over SitlVehicle
    "gcs_scripts.experiments",
    "gcs_scripts.tune",
    "gcs_scripts.tuning",
    "gcs_scripts.campaign",
    "gcs_scripts.campaign_config",
    "gcs_scripts.campaign_report",
    "gcs_scripts.campaign_run",
)
MAX_LINES = 700
NOT_SOURCE = {"build", "dist", "campaigns", "mission_files"}


# ---- the analysis ------------------------------------------------------------------------------
@dataclass(frozen=True)
class Edge:
    source: str
    target: str
    line: int
    local: bool        # inside a function

    def __str__(self) -> str:
        where = " (in a function)" if self.local else ""
        return f"{self.source}:{self.line}{where} → {self.target}"


@dataclass
class Graph:
    modules: dict[str, tuple[str, bool, int]]    # name → (path from root, is package, lines)
    edges: list[Edge]

    def out(self) -> dict[str, list[Edge]]:
        out: dict[str, list[Edge]] = {m: [] for m in self.modules}
        for e in self.edges:
            out[e.source].append(e)
        return out


def _module_files(root: str) -> dict[str, tuple[str, bool]]:
    found = {}
    for top in sorted(os.listdir(root)):
        if top.startswith(".") or top in NOT_SOURCE or top.endswith(".egg-info") \
                or not os.path.isdir(os.path.join(root, top)):
            continue
        for dirpath, dirnames, filenames in os.walk(os.path.join(root, top)):
            dirnames[:] = sorted(d for d in dirnames if not d.startswith(".")
                                 and d != "__pycache__")
            for name in sorted(filenames):
                if name.endswith(".py"):
                    rel = os.path.relpath(os.path.join(dirpath, name), root)
                    parts = rel[:-3].split(os.sep)
                    package = parts[-1] == "__init__"
                    found[".".join(parts[:-1] if package else parts)] = (rel, package)
    return found


def _type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or \
        (isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _import_statements(tree: ast.AST):
    """(statement, inside a function) for every import outside ``if TYPE_CHECKING:``."""
    todo = [(tree, False)]
    while todo:
        node, local = todo.pop()
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node, local
            continue
        if isinstance(node, ast.If) and _type_checking(node.test):
            children = node.orelse
        else:
            children = list(ast.iter_child_nodes(node))
        inner = local or isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
        todo += [(c, inner) for c in children]


def scan(root: str) -> Graph:
    files = _module_files(root)
    known = set(files)

    def resolve(name: str) -> str | None:    # the longest prefix that is a repository module
        parts = name.split(".")
        while parts and ".".join(parts) not in known:
            parts.pop()
        return ".".join(parts) or None

    modules, edges = {}, []
    for name, (rel, package) in files.items():
        with open(os.path.join(root, rel), encoding="utf-8") as f:
            source = f.read()
        modules[name] = (rel, package, len(source.splitlines()))
        here = name if package else name.rpartition(".")[0]
        for node, local in _import_statements(ast.parse(source, rel)):
            if isinstance(node, ast.Import):
                named = [a.name for a in node.names]
            else:
                base = node.module or ""
                if node.level:
                    parts = here.split(".")[:len(here.split(".")) - node.level + 1]
                    base = ".".join(parts + ([base] if base else []))
                named = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base
                         for a in node.names]
            for target in {t for t in map(resolve, named) if t}:
                parts = target.split(".")
                if target != name:
                    edges.append(Edge(name, target, node.lineno, local))
                for k in range(1, len(parts)):   # the packages whose __init__ it runs first
                    t = ".".join(parts[:k])
                    if t in known and files[t][1] and t != name and not name.startswith(t + "."):
                        edges.append(Edge(name, t, node.lineno, local))
    # Per statement the module named first, then the packages on the way to it.
    return Graph(modules, sorted(set(edges), key=lambda e: (e.source, e.line,
                                                            -e.target.count("."), e.target)))


def cycles(graph: Graph) -> list[list[Edge]]:
    """One shortest cycle through each strongly connected group of modules (Tarjan)."""
    out = graph.out()
    index, low, stack, on_stack, groups = {}, {}, [], set(), []
    for start in sorted(graph.modules):
        if start in index:
            continue
        work = [(start, iter(out[start]))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            v, it = work[-1]
            for e in it:
                w = e.target
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(out[w])))
                    break
                if w in on_stack:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    group = set()
                    while True:
                        w = stack.pop()
                        on_stack.discard(w)
                        group.add(w)
                        if w == v:
                            break
                    if len(group) > 1:
                        groups.append(group)
    found = []
    for group in groups:
        first = min(group)
        came: dict[str, Edge] = {}
        todo = deque([first])
        while todo:   # breadth first inside the group, back to the first module
            v = todo.popleft()
            for e in out[v]:
                if e.target not in group or e.target in came:
                    continue
                came[e.target] = e
                if e.target == first:
                    todo.clear()
                    break
                todo.append(e.target)
        path, v = [], first
        while True:
            path.append(came[v])
            v = came[v].source
            if v == first:
                break
        found.append(path[::-1])
    return found


def _package(module: str) -> str:
    return module.split(".")[0]


def _is_study(module: str) -> bool:
    return any(module == s or module.startswith(s + ".") for s in STUDIES)


def layer_violations(graph: Graph) -> list[str]:
    """Every import from one package into another that the layers do not allow (once per
    statement and package imported)."""
    bad, seen = [], set()
    for e in graph.edges:
        src, dst = _package(e.source), _package(e.target)
        if src == dst or src == TESTS or (e.source, e.line, dst) in seen:
            continue
        seen.add((e.source, e.line, dst))
        allowed = MAY_IMPORT.get(src)
        if allowed is None:
            bad.append(f"{e}: package {src!r} has no place in the layers (MAY_IMPORT)")
        elif dst not in allowed and not (src == "gcs_scripts" and _is_study(e.source)
                                         and dst in ("autopilot", "simulator")):
            also = " (a study in STUDIES: autopilot, simulator too)" if src == "gcs_scripts" else ""
            bad.append(f"{e}: {src} may import only {sorted(allowed) or 'no other package'}{also}")
    return bad


def generic_tools_reaching_the_vehicle(graph: Graph) -> list[str]:
    """Each generic gcs_scripts module from which an import chain reaches autopilot or
    simulator code, with the chain."""
    out = graph.out()
    bad = []
    for start in sorted(m for m in graph.modules
                        if _package(m) == "gcs_scripts" and not _is_study(m)):
        came: dict[str, Edge | None] = {start: None}
        todo = deque([start])
        while todo:
            v = todo.popleft()
            if _package(v) in ("autopilot", "simulator"):
                chain = []
                while came[v] is not None:
                    chain.append(str(came[v]))
                    v = came[v].source
                bad.append(f"{start}: " + "; ".join(chain[::-1]))
                break
            for e in out[v]:
                if e.target not in came:
                    came[e.target] = e
                    todo.append(e.target)
    return bad


def long_modules(graph: Graph, limit: int = MAX_LINES) -> list[str]:
    return [f"{rel}: {lines} lines" for name, (rel, _, lines) in sorted(graph.modules.items())
            if _package(name) != TESTS and lines > limit]


@lru_cache(maxsize=None)
def _repo() -> Graph:
    return scan(ROOT)


# ---- the repository ------------------------------------------------------------------------------
def test_no_module_import_cycle():
    found = cycles(_repo())
    assert not found, "import cycles:\n" + "\n".join(
        "  " + " ; ".join(map(str, c)) for c in found)


def test_every_package_has_a_place_in_the_layers():
    packages = {_package(m) for m in _repo().modules}
    assert {BASE, "simulator", "autopilot", "gcs_scripts", *CONSUMERS, TESTS} <= packages
    assert packages - set(MAY_IMPORT) - {TESTS} == set()


def _violations_of(*packages: str) -> list[str]:
    return [v for v in layer_violations(_repo()) if _package(v.split(":")[0]) in packages]


def test_base_library_imports_no_other_package():
    assert _violations_of(BASE) == []


def test_simulator_and_autopilot_import_only_the_base_library_not_each_other():
    assert _violations_of("simulator", "autopilot") == []


def test_ground_station_tools_import_only_base_and_studies_only_add_the_vehicle_packages():
    assert _violations_of("gcs_scripts") == []


def test_generic_ground_station_tools_reach_no_vehicle_code_even_indirectly():
    assert generic_tools_reaching_the_vehicle(_repo()) == []


def test_every_listed_study_is_a_module_of_gcs_scripts():
    assert [s for s in STUDIES if s not in _repo().modules] == []


def test_consumers_import_the_packages_below_them_not_each_other():
    assert _violations_of(*CONSUMERS) == []


def test_no_module_outside_the_tests_is_longer_than_700_lines():
    assert long_modules(_repo()) == []


# ---- the analysis catches what it should --------------------------------------------------------
def _tree(tmp_path, files: dict[str, str]) -> Graph:
    for rel, text in files.items():
        path = tmp_path / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    return scan(str(tmp_path))


LAYERED = {
    "quadsitl/__init__.py": "",
    "quadsitl/geodesy.py": "import math\nimport numpy\n",
    "autopilot/__init__.py": "",
    "autopilot/node.py": "from quadsitl.geodesy import x\n",
    "simulator/__init__.py": "",
    "simulator/node.py": "from quadsitl import geodesy\n",
    "gcs_scripts/__init__.py": "",
    "gcs_scripts/link.py": "from . import mission\n",
    "gcs_scripts/mission.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                              "    from autopilot.node import Node\n",
    "gcs_scripts/tuning/__init__.py": "from autopilot.node import Node\n",
    "quadsitl_app/__init__.py": "",
    "quadsitl_app/cli.py": "import gcs_scripts.link\n\ndef main():\n"
                           "    from simulator import node\n",
    "tests/test_x.py": "import quadsitl_app.cli\nimport bench.suite\n",
    "bench/suite.py": "import autopilot.node\n",
}


def test_a_layered_tree_passes_every_check(tmp_path):
    graph = _tree(tmp_path, LAYERED)
    assert cycles(graph) == [] and layer_violations(graph) == []
    assert generic_tools_reaching_the_vehicle(graph) == []
    assert Edge("quadsitl_app.cli", "simulator.node", 4, True) in graph.edges
    assert Edge("gcs_scripts.link", "gcs_scripts.mission", 1, False) in graph.edges
    assert not [e for e in graph.edges if e.source == "gcs_scripts.mission"]   # TYPE_CHECKING


def test_a_cycle_through_a_function_local_import_is_found(tmp_path):
    graph = _tree(tmp_path, {**LAYERED,
                             "quadsitl/geodesy.py": "def f():\n    from .earth import g\n",
                             "quadsitl/earth.py": "from quadsitl import geodesy\n"})
    (cycle,) = cycles(graph)
    assert [(e.source, e.target, e.local) for e in cycle] == [
        ("quadsitl.earth", "quadsitl.geodesy", False), ("quadsitl.geodesy", "quadsitl.earth", True)]


def test_a_cycle_through_a_package_init_is_found(tmp_path):
    graph = _tree(tmp_path, {**LAYERED, "autopilot/control/__init__.py": "from .mixer import M\n",
                             "autopilot/control/mixer.py": "import autopilot.control.util\n",
                             "autopilot/control/util.py": "from autopilot.control import M\n"})
    assert [len(c) for c in cycles(graph)] == [3]


@pytest.mark.parametrize("rel, text, why", [
    ("quadsitl/geodesy.py", "def f():\n    import gcs_scripts.link\n", "quadsitl.geodesy:2"),
    ("autopilot/node.py", "from simulator.node import Sim\n", "autopilot.node:1"),
    ("simulator/node.py", "from autopilot import node\n", "simulator.node:1"),
    ("gcs_scripts/mission.py", "import autopilot\n", "gcs_scripts.mission:1"),
    ("gcs_scripts/tuning/__init__.py", "from quadsitl_app.cli import main\n",
     "gcs_scripts.tuning:1"),
    ("bench/suite.py", "from fuzz import x\n", "bench.suite:1"),
    ("autopilot/node.py", "import tests.test_x\n", "autopilot.node:1"),
    ("tools/x.py", "import quadsitl\n", "no place in the layers"),
])
def test_an_import_against_the_layers_is_reported(tmp_path, rel, text, why):
    graph = _tree(tmp_path, {**LAYERED, rel: text, "fuzz/x.py": ""})
    bad = layer_violations(graph)
    assert len(bad) == 1 and why in bad[0], bad


def test_a_generic_tool_reaching_the_vehicle_through_a_study_is_reported(tmp_path):
    graph = _tree(tmp_path, {**LAYERED, "gcs_scripts/mission.py": "import gcs_scripts.tuning\n"})
    assert layer_violations(graph) == []      # each import alone is allowed …
    assert generic_tools_reaching_the_vehicle(graph) == [   # … the chain is not
        "gcs_scripts.link: gcs_scripts.link:1 → gcs_scripts.mission; "
        "gcs_scripts.mission:1 → gcs_scripts.tuning; gcs_scripts.tuning:1 → autopilot.node",
        "gcs_scripts.mission: gcs_scripts.mission:1 → gcs_scripts.tuning; "
        "gcs_scripts.tuning:1 → autopilot.node"]


def test_a_long_module_is_reported_but_not_a_long_test(tmp_path):
    graph = _tree(tmp_path, {**LAYERED, "autopilot/node.py": "x = 1\n" * 701,
                             "tests/test_x.py": "x = 1\n" * 900,
                             "simulator/node.py": "x = 1\n" * 700})
    assert long_modules(graph) == [f"{os.path.join('autopilot', 'node.py')}: 701 lines"]
