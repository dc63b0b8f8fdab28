"""Imports point one way: each package imports only the layers below it (checked on every
import statement, those inside functions included), and no module imports itself back."""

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
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return {n for n in names if n.startswith("graff.")}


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
