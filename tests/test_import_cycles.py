"""No import cycle between the package's modules.

The graph is read from the source with :mod:`ast` (nothing is imported): an edge ``a -> b``
for every ``import`` of package module ``b`` that module ``a`` runs when it is imported,
that is at module level, including inside ``if``/``try`` blocks there. A second test also
counts the imports inside function bodies, which run only when called: a lazy import may
keep a heavy dependency (or a backend) off the import path, never hide two modules that
need each other. ``if TYPE_CHECKING:`` blocks are left out (they never run).

``from package import name`` is an edge to ``package.name`` when that is a module, else to
``package`` itself (its ``__init__``). A module's package ``__init__`` is not counted as
an edge of the module (Python runs it first, but a package importing its own submodules
is the normal way to re-export them).
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

import trajslam_bench

ROOT = Path(trajslam_bench.__file__).resolve().parent
PACKAGE = "trajslam_bench"


def _modules() -> dict[str, Path]:
    out = {}
    for path in ROOT.rglob("*.py"):
        parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _module_level_imports(tree: ast.Module, functions: bool = False):
    stack: list[ast.stmt] = list(tree.body)
    while stack:
        node = stack.pop()
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        elif functions and isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            stack += node.body
        elif isinstance(node, ast.If):
            if not _is_type_checking(node):
                stack += node.body + node.orelse
        elif isinstance(node, ast.Try):
            stack += node.body + node.orelse + node.finalbody + [s for h in node.handlers for s in h.body]
        elif isinstance(node, (ast.With, ast.For, ast.While)):
            stack += node.body
        # function and class bodies: a class body runs at import time, a function's does not
        elif isinstance(node, ast.ClassDef):
            stack += node.body


def _graph(functions: bool = False) -> dict[str, set[str]]:
    modules = _modules()
    graph: dict[str, set[str]] = {name: set() for name in modules}
    for name, path in modules.items():
        is_package = path.name == "__init__.py"
        package = name if is_package else name.rpartition(".")[0]
        for node in _module_level_imports(ast.parse(path.read_text(), str(path)), functions):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                base = node.module or ""
                if node.level:
                    anchor = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                    base = ".".join(anchor + ([base] if base else []))
                for alias in node.names:
                    full = f"{base}.{alias.name}"
                    targets.append(full if full in modules else base)
            for target in targets:
                if target in modules and target != name and not name.startswith(target + "."):
                    graph[name].add(target)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_graph_sees_the_package():
    graph = _graph()
    # the reader finds real edges (else an empty graph would pass the test below)
    assert "trajslam_bench.bench.worker" in graph["trajslam_bench.bench.harness"]
    assert "trajslam_bench.bench.worker" in graph["trajslam_bench.bench.ray_backend"]
    assert "trajslam_bench.envs.episode" in graph["trajslam_bench.bench.runner"]


def test_a_cycle_is_found_when_there_is_one():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert _cycles(graph) == [["a", "b", "c"]]


def test_no_import_cycle_between_package_modules():
    cycles = _cycles(_graph())
    assert cycles == [], "import cycles: " + "; ".join(" <-> ".join(c) for c in cycles)


def test_no_loop_of_lazy_imports_either():
    """Function-level imports counted as edges too: lazy imports keep heavy dependencies
    off the import path, never two modules that need each other."""
    graph = _graph(functions=True)
    assert "trajslam_bench.estimation.textbook" in graph["trajslam_bench.estimation.corrections"]  # a lazy one
    cycles = _cycles(graph)
    assert cycles == [], "loops of imports: " + "; ".join(" <-> ".join(c) for c in cycles)


@pytest.mark.slow  # a fresh interpreter
def test_the_episode_worker_imports_neither_filterpy_nor_scipy_stats():
    """Every worker, agent process and CLI run starts with these imports: filterpy (the
    reference filter) and ``scipy.stats`` are imported where they are used, not up front."""
    code = ("import sys, trajslam_bench.bench.worker, trajslam_bench.envs, trajslam_bench.agents.frontier; "
            "print(sorted(m for m in ('filterpy', 'scipy.stats', 'scipy.optimize', 'torch') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.split() == ["[]"], out.stdout + out.stderr
