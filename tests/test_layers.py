"""Imports point one way: each package imports only the layers below it (checked on every
import statement, those inside functions included, ``from graff import X`` too), no two
packages import each other, and no module imports itself back through others."""

from __future__ import annotations

import ast
from pathlib import Path

import graff

ROOT = Path(graff.__file__).parent
LAYERS = (
    ("io",),
    ("objects",),
    ("sim",),
    ("affordance",),
    ("policy",),
    ("evaluation",),
    ("baselines",),
    ("envs", "experiment", "quickstart", "bench"),
    ("cli",),
)
"""Bottom to top; modules of one layer may import each other."""
RANK = {name: rank for rank, names in enumerate(LAYERS) for name in names}


def _imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module == "graff" and node.level == 0:
            names.update(f"graff.{alias.name}" for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return {n for n in names if n.startswith("graff.")}


def _module_name(path: Path) -> str:
    parts = ("graff", *path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` (a list of nodes, first repeated last), or None."""
    state: dict[str, int] = {}  # 1: on the current path, 2: finished
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return [*path[path.index(nxt) :], nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        path.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def _package(module_path: Path) -> str:
    return module_path.relative_to(ROOT).parts[0].removesuffix(".py")


def test_every_package_has_a_layer():
    packages = {
        _package(p) for p in ROOT.rglob("*.py") if p.name != "__init__.py" or p.parent != ROOT
    }
    assert packages <= set(RANK), f"packages without a layer: {sorted(packages - set(RANK))}"


def test_imports_point_down():
    upward = []
    for path in ROOT.rglob("*.py"):
        if path.parent == ROOT and path.name == "__init__.py":
            continue
        source = _package(path)
        for module in _imports(path):
            target = module.split(".")[1]
            if target == source or target not in RANK:
                continue
            if RANK[target] > RANK[source]:
                upward.append(f"{path.relative_to(ROOT)} imports {module}")
    assert not upward, "imports pointing up:\n" + "\n".join(sorted(upward))


def test_the_package_root_imports_no_layer():
    assert not _imports(ROOT / "__init__.py")


def _module_graph() -> dict[str, set[str]]:
    modules = {_module_name(p): p for p in ROOT.rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        targets = set()
        for module in _imports(path):
            # ``from graff.pkg import mod`` names a module or a symbol: the longest known name
            while module not in modules and "." in module:
                module = module.rsplit(".", 1)[0]
            if module != name and module in modules and module != "graff":
                targets.add(module)
        graph[name] = targets
    return graph


def test_no_two_packages_import_each_other():
    graph: dict[str, set[str]] = {}
    for module, targets in _module_graph().items():
        source = module.split(".")[1] if "." in module else module
        for target in targets:
            package = target.split(".")[1]
            if package != source:
                graph.setdefault(source, set()).add(package)
    cycle = _cycle(graph)
    assert cycle is None, "packages import each other: " + " -> ".join(cycle or [])


def test_no_module_imports_itself_back():
    graph = {m: {t for t in ts if not m.startswith(t + ".")} for m, ts in _module_graph().items()}
    cycle = _cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle or [])


def test_the_cycle_finder_finds_cycles():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None
