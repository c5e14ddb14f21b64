"""The package's layers: no import cycle among modules or among subpackages, and lower layers never
import higher ones."""

from __future__ import annotations

import ast
from pathlib import Path

import formation_mpc

ROOT = Path(formation_mpc.__file__).parent
# what each layer must never import: numerics know no outputs, experiments or front ends
FORBIDDEN = {
    **{
        layer: {"outputs", "experiments", "api", "cli"}
        for layer in ("settings", "world", "qp", "core", "control", "sim")
    },
    "outputs": {"experiments", "cli"},
    "experiments": {"cli"},
}


def _module(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports() -> dict[str, set[str]]:
    """Every formation_mpc module's imports of other formation_mpc modules, lazy ones included.

    Imports under ``if TYPE_CHECKING:`` do not count: they never run.
    """
    modules = {_module(p): p for p in ROOT.rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        found = set()
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):  # imports for type checking only are not imports at run time
            if isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING":
                node.body = []
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("formation_mpc"):
                candidates = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                candidates = [a.name for a in node.names if a.name.startswith("formation_mpc")]
            else:
                continue
            found |= {c for c in candidates if c in modules and c != name}
        graph[name] = found
    return graph


def _layer(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "api"


def test_no_import_cycle() -> None:
    graph = _imports()
    state: dict[str, int] = {}

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(graph[node]):
            if nxt == "formation_mpc" or nxt.endswith("__init__"):
                continue
            assert state.get(nxt) != 1, "import cycle: " + " -> ".join(stack + [nxt])
            if nxt not in state:
                visit(nxt, stack + [nxt])
        state[node] = 2

    for module in sorted(graph):
        if module not in state and module != "formation_mpc":
            visit(module, [module])


def test_lower_layers_do_not_import_higher_ones() -> None:
    bad = []
    for module, imported in _imports().items():
        forbidden = FORBIDDEN.get(_layer(module), set())
        bad += [f"{module} imports {other}" for other in imported if _layer(other) in forbidden]
    assert not bad, bad


def _package(module: str) -> str | None:
    """``world`` for ``formation_mpc.world.path``, ``api`` for ``formation_mpc.api``; None for the root."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else None


def _package_edges() -> dict[tuple[str, str], set[tuple[str, str]]]:
    """Every import of one subpackage by another, with the module pairs behind it (the root's lazy
    ``formation_mpc.__version__`` and attribute imports are no subpackage's)."""
    edges: dict[tuple[str, str], set[tuple[str, str]]] = {}
    for module, imported in _imports().items():
        for other in imported:
            a, b = _package(module), _package(other)
            if a and b and a != b:
                edges.setdefault((a, b), set()).add((module, other))
    return edges


def _cycle(edges: set[tuple[str, str]]) -> list[str] | None:
    """One cycle of the graph ``edges`` as a list of nodes, or None."""
    graph: dict[str, set[str]] = {}
    for a, b in edges:
        graph.setdefault(a, set()).add(b)
    state: dict[str, int] = {}

    def visit(node: str, stack: list[str]) -> list[str] | None:
        state[node] = 1
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state and (found := visit(nxt, stack + [nxt])):
                return found
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node, [node])):
            return found
    return None


def test_cycle_finder_finds_a_package_cycle() -> None:
    assert _cycle({("a", "b"), ("b", "c"), ("c", "a"), ("c", "d")}) == ["a", "b", "c", "a"]
    assert _cycle({("a", "b"), ("b", "c"), ("a", "c")}) is None


def test_no_import_cycle_among_subpackages() -> None:
    found = _cycle(set(_package_edges()))
    assert found is None, "import cycle among subpackages: " + " -> ".join(found or [])


LAYER_ORDER = (
    "errors", "settings", "world", "core", "qp", "control", "sim", "outputs", "api", "experiments", "envs",
    "cli", "__main__",
)
"""The subpackages from the bottom up, as the README's layout lists them: each imports only earlier ones."""


def test_each_subpackage_imports_only_the_layers_below_it() -> None:
    rank = {name: i for i, name in enumerate(LAYER_ORDER)}
    edges = _package_edges()
    unknown = sorted({name for edge in edges for name in edge} - set(rank))
    assert not unknown, f"subpackages missing from LAYER_ORDER: {unknown}"
    upward = sorted(f"{a} -> {b} ({sorted(pairs)[0][0]} imports {sorted(pairs)[0][1]})"
                    for (a, b), pairs in edges.items() if rank[b] > rank[a])
    assert not upward, upward
