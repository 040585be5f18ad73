"""The package layers: no import cycle anywhere (imports inside functions included), and no layer imports upward.

The import graph is read from the sources with ``ast``: every ``import`` and ``from … import`` of a project
module, at module level or inside a function, is an edge (``from a.b import c`` is an edge to ``a.b.c`` when
that is a module, else to ``a.b``).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("hrc_env", "experts", "training")


def _modules() -> dict[str, Path]:
    out = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


MODULES = _modules()


def _target(name: str) -> str | None:
    """The project module ``name`` refers to (itself, or its longest module prefix), or ``None``."""
    while name:
        if name in MODULES:
            return name
        name = name.rpartition(".")[0]
    return None


def _imports(module: str) -> set[str]:
    tree = ast.parse(MODULES[module].read_text())
    package = module if MODULES[module].name == "__init__.py" else module.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative import
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            names = [f"{base}.{alias.name}" for alias in node.names] or [base]
        for name in names:
            target = _target(name)
            if target is not None and target != module:
                found.add(target)
    return found


GRAPH = {module: _imports(module) for module in MODULES}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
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
                components.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return components


def test_the_graph_is_read_from_the_sources():
    assert len(MODULES) > 50
    assert "experts.game.structure" in GRAPH["experts.game.solve"]  # a module-level import
    assert "training.policy" in GRAPH["training.deploy"]  # an import inside a function counts too


def test_the_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_cycle():
    assert _cycles(GRAPH) == []


LAYERS = [
    ("hrc_env", ("experts", "training")),  # the task knows nothing of its controllers or the pipeline
    ("experts", ("training",)),
    ("experts.mcp", ("hrc_env", "experts.game", "experts.expert", "experts.safety", "experts.reproduction")),
    ("experts.experiment", ("hrc_env.envs", "experts.game", "experts.mcp", "experts.expert", "experts.reproduction")),
]
"""(package, packages it must not import): the general MCP solver and the experiment tooling are generic (the
tooling uses only the validation helpers of :mod:`hrc_env.config`)."""


@pytest.mark.parametrize(("package", "forbidden"), LAYERS)
def test_no_layer_imports_upward(package, forbidden):
    offending = {
        (module, target)
        for module, targets in GRAPH.items()
        if module == package or module.startswith(package + ".")
        for target in targets
        if any(target == f or target.startswith(f + ".") for f in forbidden)
    }
    assert offending == set()


def test_the_numpy_runtime_needs_no_torch():
    """``training.deploy.numpy`` (and what it imports) never imports torch, not even lazily."""
    seen, todo = set(), ["training.deploy.numpy"]
    while todo:
        module = todo.pop()
        if module in seen:
            continue
        seen.add(module)
        todo += GRAPH[module]
        tree = ast.parse(MODULES[module].read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                assert all(a.name.split(".")[0] != "torch" for a in node.names), module
            elif isinstance(node, ast.ImportFrom):
                assert (node.module or "").split(".")[0] != "torch", module
