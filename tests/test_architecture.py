"""The package layout (docs/architecture.md): no import cycle and no import against the layering.

Every ``import`` and ``from ... import`` in src/uavjrc counts, at module level, inside functions
and under ``if TYPE_CHECKING:`` alike (a type-only import still ties the two modules' designs).
A package ``__init__`` that imports all its modules through ``pkgutil.iter_modules`` (formats/)
imports each of them. A submodule's import of a *name* from its own package's ``__init__`` counts too (``from . import
helper`` where ``helper`` is defined in ``__init__.py``): that is a real circle when the
``__init__`` imports the submodule. Importing a submodule (``from . import kml``) is an edge to
that submodule only.
"""

from __future__ import annotations

import ast
import functools
import shutil
import subprocess
import sys
from collections.abc import Mapping
from collections.abc import Set as AbstractSet
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parent.parent / "src" / "uavjrc"

#: Layering: which packages of uavjrc each package may import (its own always). Bottom to top:
#: core -> scenario -> solvers -> flight -> operations; formats, experiments, runtime, env and
#: cli above them. The root package (uavjrc/__init__.py, __main__.py) may import anything.
LOWER = ("core", "scenario", "solvers", "flight", "operations")
MAY_IMPORT: dict[str, frozenset[str]] = {
    "core": frozenset(),
    "scenario": frozenset({"core"}),
    "solvers": frozenset({"core", "scenario"}),
    "flight": frozenset({"core", "scenario", "solvers"}),
    "operations": frozenset({"core", "scenario", "solvers", "flight"}),
    "formats": frozenset(LOWER),
    "experiments": frozenset({*LOWER, "formats"}),
    "runtime": frozenset(LOWER),
    "env": frozenset({*LOWER, "runtime"}),
    "cli": frozenset({*LOWER, "formats", "experiments", "runtime", "env"}),
}
#: Cycles that another branch of this redesign removes (none left: runtime/ has none since its transports.py).
#: Delete an entry when its branch is merged: the test fails on an entry that is no longer a cycle.
PENDING_CYCLES: set[frozenset[str]] = set()
#: The one definition of the array alias; modules import it (tests/test_architecture.py keeps it so).
ARRAY_HOME = "uavjrc.core.numeric"
ARRAY_DEFINITION = "Array = NDArray[np.float64]"
#: Modules of the other branches of this redesign that still define their own alias: once merged,
#: each imports it (``from ..core.numeric import Array``) and leaves this set (the test says which).
PENDING_ARRAY: set[str] = set()


def modules(root: Path) -> dict[str, Path]:
    """Module name -> file, for every .py under ``root`` (a package folder named like the package)."""
    out = {}
    for path in sorted(root.rglob("*.py")):
        parts = list(path.relative_to(root.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


def _targets(name: str, path: Path, node: ast.Import | ast.ImportFrom, mods: dict[str, Path]) -> set[str]:
    """The modules of uavjrc that ``node`` (in module ``name`` at ``path``) imports."""
    if isinstance(node, ast.Import):
        wanted = [a.name for a in node.names]
    else:
        base = node.module or ""
        if node.level:
            package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
            parts = package.split(".")
            parts = parts[: len(parts) - node.level + 1]
            base = ".".join([*parts, base] if base else parts)
        wanted = [f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base for a in node.names]
    found = set()
    for target in wanted:
        while target and target not in mods:  # uavjrc.core.system.System -> uavjrc.core.system
            target = target.rpartition(".")[0]
        if target and target != name:
            found.add(target)
    return found


def import_graph(root: Path) -> dict[str, set[str]]:
    """Module -> the modules of the package it imports (anywhere in its file)."""
    mods = modules(root)
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for name, path in mods.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import | ast.ImportFrom):
                graph[name] |= _targets(name, path, node, mods)
        if path.name == "__init__.py" and "pkgutil.iter_modules" in ast.unparse(tree):
            # a package that imports every module of its own (formats/: each writer registers itself)
            graph[name] |= {m for m in mods if m.rpartition(".")[0] == name}
    return graph


def cycles(graph: Mapping[str, AbstractSet[str]]) -> list[frozenset[str]]:
    """The strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[frozenset[str]] = []
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            v, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                elif child in on_stack:
                    low[v] = min(low[v], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                component = set()
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    component.add(w)
                    if w == v:
                        break
                if len(component) > 1:
                    found.append(frozenset(component))
    return found


def package_of(module: str) -> str | None:
    """The layer of ``module`` (``uavjrc.core.system`` -> ``core``); None for the root package."""
    parts = module.split(".")
    return parts[1] if len(parts) > 2 or (len(parts) == 2 and parts[1] in MAY_IMPORT) else None


def layering_violations(graph: Mapping[str, AbstractSet[str]]) -> list[str]:
    """``a -> b`` for every import of a package that ``a``'s package may not import."""
    bad = []
    for module, targets in sorted(graph.items()):
        mine = package_of(module)
        if mine is None:
            continue
        for target in sorted(targets):
            theirs = package_of(target)
            if theirs is None:
                bad.append(f"{module} -> {target} (the root package)")
            elif theirs != mine and theirs not in MAY_IMPORT[mine]:
                bad.append(f"{module} -> {target} ({mine} may import {sorted(MAY_IMPORT[mine]) or 'nothing'})")
    return bad


@functools.cache
def source_graph() -> dict[str, frozenset[str]]:
    """:func:`import_graph` of src/uavjrc (parsed once per test session)."""
    return {m: frozenset(t) for m, t in import_graph(SRC).items()}


def test_every_package_has_a_layer() -> None:
    packages = {p.name for p in SRC.iterdir() if p.is_dir() and (p / "__init__.py").is_file()}
    assert packages == set(MAY_IMPORT)


def test_no_import_cycle() -> None:
    found = set(cycles(source_graph()))
    assert found - PENDING_CYCLES == set(), "import cycles: " + "; ".join(sorted(map(str, found - PENDING_CYCLES)))
    stale = PENDING_CYCLES - found
    assert not stale, f"no longer a cycle, delete it from PENDING_CYCLES: {stale}"


def test_no_import_against_the_layering() -> None:
    assert layering_violations(source_graph()) == []


def test_one_array_alias() -> None:
    defining = []
    for name, path in modules(SRC).items():
        for node in ast.parse(path.read_text(encoding="utf-8")).body:
            if isinstance(node, ast.Assign) and ast.unparse(node) == ARRAY_DEFINITION:
                defining.append(name)
    assert ARRAY_HOME in defining
    assert set(defining) - PENDING_ARRAY == {ARRAY_HOME}, "define Array once, in uavjrc.core.numeric, and import it"
    stale = PENDING_ARRAY - set(defining)
    assert not stale, f"these import the alias now, delete them from PENDING_ARRAY: {sorted(stale)}"


#: Size limits of the layout (docs/architecture.md): a module is split by responsibility before it
#: passes MODULE_MAX_LINES, and the solvers stay within SOLVERS_MAX_LINES (one copy of each idea).
MODULE_MAX_LINES = 600
SOLVERS_MAX_LINES = 5_200


def _lines(path: Path) -> int:
    return len(path.read_text(encoding="utf-8").splitlines())


def test_no_module_over_the_size_limit() -> None:
    sizes = {name: _lines(path) for name, path in modules(SRC).items()}
    assert {n: k for n, k in sizes.items() if k > MODULE_MAX_LINES} == {}
    solvers = sum(k for n, k in sizes.items() if n == "uavjrc.solvers" or n.startswith("uavjrc.solvers."))
    assert 0 < solvers <= SOLVERS_MAX_LINES, f"solvers/ holds {solvers} lines"


def test_the_checks_fail_on_a_planted_cycle_and_an_upward_import(tmp_path: Path) -> None:
    copy = tmp_path / "uavjrc"
    shutil.copytree(SRC, copy, ignore=shutil.ignore_patterns("__pycache__"))
    graph = import_graph(copy)
    assert set(cycles(graph)) <= PENDING_CYCLES and layering_violations(graph) == []
    # an import inside a function: core/errors.py -> scenario/scenario.py (-> core/errors.py)
    errors = copy / "core" / "errors.py"
    errors.write_text(errors.read_text() + "\n\ndef _planted():\n    from ..scenario.scenario import Scenario\n")
    # a submodule importing a name from its package's __init__, which imports the submodule back
    formats_init = copy / "formats" / "__init__.py"
    formats_init.write_text(formats_init.read_text() + "\nPLANTED = 1\n")
    kml = copy / "formats" / "kml.py"
    kml.write_text(kml.read_text() + "\nfrom . import PLANTED  # noqa\n")
    graph = import_graph(copy)
    found = set(cycles(graph)) - PENDING_CYCLES
    assert any({"uavjrc.core.errors", "uavjrc.scenario.scenario"} <= c for c in found)
    assert any({"uavjrc.formats", "uavjrc.formats.kml"} <= c for c in found)
    assert "uavjrc.core.errors -> uavjrc.scenario.scenario (core may import nothing)" in layering_violations(graph)


def _mini_package(root: Path, warm_source: str) -> Path:
    """A package ``uavjrc`` with the few modules the import forms below name."""
    files = {
        "__init__.py": "",
        "core/__init__.py": "",
        "core/system.py": "",
        "core/model.py": "",
        "formats/__init__.py": "",
        "scenario/__init__.py": "",
        "scenario/result.py": "",
        "solvers/__init__.py": "",
        "solvers/warm.py": warm_source,
    }
    for name, text in files.items():
        (root / "uavjrc" / name).parent.mkdir(parents=True, exist_ok=True)
        (root / "uavjrc" / name).write_text(text)
    return root / "uavjrc"


@pytest.mark.parametrize(
    ("source", "expected"),
    [
        ("import uavjrc.core.system as s\n", {"uavjrc.core.system"}),
        ("from ..core.system import System\n", {"uavjrc.core.system"}),
        ("from ..core import system, model\n", {"uavjrc.core.system", "uavjrc.core.model"}),
        ("from .. import formats\n", {"uavjrc.formats"}),
        ("from . import PLANTED\n", {"uavjrc.solvers"}),
        ("def f():\n    from ..scenario.result import SolveResult\n", {"uavjrc.scenario.result"}),
        ("if TYPE_CHECKING:\n    from ..scenario.result import SolveResult\n", {"uavjrc.scenario.result"}),
        ("import numpy as np\nfrom typing import Any\n", set()),
    ],
)
def test_import_forms_resolve_to_modules(tmp_path: Path, source: str, expected: set[str]) -> None:
    assert import_graph(_mini_package(tmp_path, source))["uavjrc.solvers.warm"] == expected


def test_the_examples_of_docs_architecture_run() -> None:
    """Each ``python`` block of docs/architecture.md, in one fresh interpreter (its registrations stay there)."""
    doc = (SRC.parent.parent / "docs" / "architecture.md").read_text(encoding="utf-8")
    blocks = [b.split("```", 1)[0] for b in doc.split("```python\n")[1:]]
    assert len(blocks) == 4  # a method, an FBS objective, a runtime adapter, an export format
    program = "\n".join(f"exec(compile({b!r}, 'docs/architecture.md#{k}', 'exec'), {{}})" for k, b in enumerate(blocks))
    done = subprocess.run([sys.executable, "-c", program], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
