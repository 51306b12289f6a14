"""Imports go downward: read from the source with ast, no package of stow imports one that imports
it back (directly or through others), and tracking knows nothing of the baselines."""

from __future__ import annotations

import ast
from pathlib import Path

SOURCE = Path(__file__).parents[1] / "src" / "stow"


def unit(module: str) -> str:
    """The package (or top-level module) a module belongs to: stow.track.run -> stow.track."""
    return ".".join(module.split(".")[:2])


def package_imports() -> dict[str, set[str]]:
    """Each package's (or top-level module's) imports of other stow packages, wherever they are in a file."""
    graph: dict[str, set[str]] = {}
    for path in SOURCE.rglob("*.py"):
        module = ".".join(path.relative_to(SOURCE.parent).with_suffix("").parts).removesuffix(".__init__")
        imported = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                imported |= {alias.name for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                imported.add(node.module)
        graph.setdefault(unit(module), set()).update(
            unit(name) for name in imported if name.startswith("stow.") and unit(name) != unit(module))
    return graph


def cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of the graph, as the packages along it, or None."""
    state: dict[str, str] = {}  # "open" while on the current path, "done" once all below it are seen

    def visit(node: str, path: list[str]) -> list[str] | None:
        state[node] = "open"
        for child in sorted(graph.get(node, ())):
            if state.get(child) == "open":
                return path[path.index(child):] + [child]
            if child not in state and (found := visit(child, path + [child])):
                return found
        state[node] = "done"
        return None

    return next((found for node in sorted(graph) if node not in state and (found := visit(node, [node]))), None)


def test_no_package_imports_one_that_imports_it_back():
    graph = package_imports()
    assert {"stow.track", "stow.baselines", "stow.methods", "stow.model"} <= set(graph)  # the walk found them
    assert cycle(graph) is None, " -> ".join(cycle(graph))


def test_the_cycle_finder_finds_a_cycle_through_three_packages():
    assert cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == ["a", "b", "c", "a"]
    assert cycle({"a": {"b", "c"}, "b": {"c"}}) is None


def test_tracking_does_not_import_the_baselines_nor_the_registry():
    assert not package_imports()["stow.track"] & {"stow.baselines", "stow.methods", "stow.benchmark"}
