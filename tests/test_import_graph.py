"""The package's imports go one way: no module imports, directly or through others, a module that imports it.

The graph is read from the source (``ast``), not by importing, so that imports inside functions (the
lazy imports that hide a cycle) count as well. Its edges follow what Python runs:

- ``import a.b.c`` and ``from a.b import c`` run ``a.b.c`` (a module or a package's ``__init__``);
- they also run the ``__init__`` of every package above it (``a``, ``a.b``) that is not a package
  above the importing module: those are already being imported when the importing module runs;
- ``from a.b import name``, where ``name`` is re-exported by ``a/b/__init__.py``, also points to the
  module that defines ``name`` (so a cycle names the module, not only the package);
- imports under ``if TYPE_CHECKING:`` never run and are left out.

Imports of other packages (torch, optional simulators) are not part of the graph.
"""

from __future__ import annotations

import ast
from collections.abc import Mapping
from pathlib import Path

PACKAGE = "torchrl_vg"
PACKAGE_DIR = Path(__file__).resolve().parents[1] / PACKAGE

#: Known edges (importer, imported) that still close a cycle and are being fixed elsewhere. They are
#: reported but do not fail the test; remove an edge here once its cycle is gone.
PENDING: set[tuple[str, str]] = set()


def module_files(root: Path, package: str) -> dict[str, Path]:
    """Module name -> file for every ``.py`` under ``root`` (a package's name is its folder's)."""
    modules = {}
    for path in sorted(root.rglob("*.py")):
        parts = list(path.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        modules[".".join([package, *parts])] = path
    return modules


def _is_package(name: str, modules: Mapping[str, Path]) -> bool:
    return modules[name].name == "__init__.py"


def _ancestors(name: str) -> list[str]:
    parts = name.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts))]


def _runtime_nodes(tree: ast.AST):
    """The nodes of ``tree`` outside ``if TYPE_CHECKING:`` blocks."""
    stack = [tree]
    while stack:
        node = stack.pop()
        yield node
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            stack.extend(node.orelse)
            continue
        stack.extend(ast.iter_child_nodes(node))


def _absolute(module: str, node: ast.ImportFrom, is_package: bool) -> str:
    """The absolute module name of a (possibly relative) ``from ... import``."""
    if not node.level:
        return node.module or ""
    base = module.split(".") if is_package else module.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _imported(module: str, tree: ast.AST, modules: Mapping[str, Path]) -> list[tuple[str, str | None]]:
    """``(module, name)`` pairs that ``module`` imports (``name`` for ``from module import name``)."""
    out = []
    for node in _runtime_nodes(tree):
        if isinstance(node, ast.Import):
            out.extend((alias.name, None) for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = _absolute(module, node, _is_package(module, modules))
            out.extend((base, alias.name) for alias in node.names)
    return out


def _reexports(package: str, modules: Mapping[str, Path]) -> dict[str, str]:
    """Name -> defining module for the names a package's ``__init__`` imports from its modules."""
    tree = ast.parse(modules[package].read_text())
    names = {}
    for base, name in _imported(package, tree, modules):
        if name is not None and base in modules:
            names[name] = base
    return names


def import_graph(root: Path, package: str = PACKAGE) -> dict[str, set[str]]:
    """Module -> the package modules that importing it runs (see the module docstring)."""
    modules = module_files(root, package)
    graph: dict[str, set[str]] = {name: set() for name in modules}
    for module, path in modules.items():
        tree = ast.parse(path.read_text(), filename=str(path))
        already_running = {*_ancestors(module), module}
        for base, name in _imported(module, tree, modules):
            targets = []
            if name is not None and f"{base}.{name}" in modules:
                targets.append(f"{base}.{name}")
            elif base in modules:
                targets.append(base)
                if name is not None and _is_package(base, modules):
                    defined_in = _reexports(base, modules).get(name)
                    targets += [defined_in] if defined_in else []
            for target in targets:
                for runs in [*_ancestors(target), target]:
                    if runs in modules and runs not in already_running:
                        graph[module].add(runs)
    return graph


def find_cycles(graph: Mapping[str, set[str]]) -> list[list[str]]:
    """One cycle ``[a, b, ..., a]`` per strongly connected group of modules (Tarjan), sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    groups: list[set[str]] = []

    def visit(node: str) -> None:  # recursion depth = the longest import chain, a few dozen at most
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for nxt in sorted(graph.get(node, ())):
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            group = set()
            while True:
                member = stack.pop()
                on_stack.discard(member)
                group.add(member)
                if member == node:
                    break
            if len(group) > 1 or node in graph.get(node, ()):
                groups.append(group)

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return sorted(_one_cycle(graph, group) for group in groups)


def _one_cycle(graph: Mapping[str, set[str]], group: set[str]) -> list[str]:
    """The shortest cycle through the first module of ``group`` (breadth-first inside the group)."""
    start = min(group)
    previous: dict[str, str] = {}
    frontier = [start]
    while frontier:
        nxt_frontier = []
        for node in frontier:
            for nxt in sorted(graph[node] & group):
                if nxt == start:
                    path = [node]
                    while path[-1] != start:
                        path.append(previous[path[-1]])
                    return [*reversed(path), start]
                if nxt not in previous:
                    previous[nxt] = node
                    nxt_frontier.append(nxt)
        frontier = nxt_frontier
    raise AssertionError(f"{sorted(group)} is not a cycle")


def _without(graph: Mapping[str, set[str]], edges: set[tuple[str, str]]) -> dict[str, set[str]]:
    return {node: {t for t in targets if (node, t) not in edges} for node, targets in graph.items()}


# -- the checker itself ----------------------------------------------------------------------------


def test_find_cycles_reports_a_cycle_and_passes_a_tree():
    assert find_cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c", "a"]]
    assert find_cycles({"a": {"a"}}) == [["a", "a"]]
    assert find_cycles({"a": {"b", "c"}, "b": {"c"}, "c": set()}) == []
    two = find_cycles({"a": {"b"}, "b": {"a"}, "x": {"y"}, "y": {"x", "a"}})
    assert two == [["a", "b", "a"], ["x", "y", "x"]]


def _write(root: Path, files: dict[str, str]) -> Path:
    for name, text in files.items():
        path = root / "pkg" / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return root / "pkg"


def test_graph_sees_lazy_relative_and_package_imports(tmp_path):
    root = _write(
        tmp_path,
        {
            "__init__.py": "",
            "low/__init__.py": "from pkg.low.base import thing\n",
            "low/base.py": "def thing():\n    from ..high import user  # a lazy import that hides a cycle\n",
            "low/other.py": "from . import base\n",
            "high/__init__.py": "",
            "high/user.py": (
                "from typing import TYPE_CHECKING\nfrom pkg.low import thing\n"
                "if TYPE_CHECKING:\n    from pkg.high import typing_only\n"
            ),
        },
    )
    graph = import_graph(root, "pkg")
    assert graph["pkg.low.other"] == {"pkg.low.base"}  # its own package is already being imported
    assert graph["pkg.high.user"] == {"pkg.low", "pkg.low.base"}  # the package runs; the name is defined in base
    assert graph["pkg.low.base"] == {"pkg.high", "pkg.high.user"}
    assert find_cycles(graph) == [["pkg.high.user", "pkg.low.base", "pkg.high.user"]]
    assert _without(graph, {("pkg.low.base", "pkg.high.user"), ("pkg.low.base", "pkg.high")})["pkg.low.base"] == set()


# -- the package -----------------------------------------------------------------------------------


def test_package_has_no_import_cycles():
    graph = import_graph(PACKAGE_DIR)
    assert len(graph) > 40, sorted(graph)  # the walk found the package
    pending = [cycle for cycle in find_cycles(graph) if any(edge in PENDING for edge in zip(cycle, cycle[1:]))]
    for cycle in pending:
        print("pending cycle (allowed in PENDING):", " -> ".join(cycle))
    cycles = find_cycles(_without(graph, PENDING))
    assert not cycles, "import cycles:\n" + "\n".join(" -> ".join(cycle) for cycle in cycles)


#: the bottom layer: utilities and interfaces that every other part may import (they import only each other)
BOTTOM = {f"{PACKAGE}.{name}" for name in ("keys", "image_size", "headless", "expert_episode", "expert_oracle", "video_model", "progress", "media", "acceleration")}


def test_bottom_layer_imports_only_itself():
    graph = import_graph(PACKAGE_DIR)
    above = {module: sorted(graph[module] - BOTTOM - {PACKAGE}) for module in sorted(BOTTOM)}
    assert all(not targets for targets in above.values()), {m: t for m, t in above.items() if t}


def test_pending_edges_still_exist():
    graph = import_graph(PACKAGE_DIR)
    gone = sorted(edge for edge in PENDING if edge[1] not in graph.get(edge[0], ()))
    assert not gone, f"{gone} no longer exist: remove them from PENDING"


if __name__ == "__main__":  # prints the package's cycles
    for found in find_cycles(import_graph(PACKAGE_DIR)):
        print(" -> ".join(found))
