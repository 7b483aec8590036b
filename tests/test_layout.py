"""The packages depend on each other one way only (README, Layout)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("handmodel", "identify", "fitting", "viewer", "synth", "dotglove")
# What each package may import from the project.
ALLOWED = {
    "handmodel": set(),
    "identify": set(),  # stands alone: it knows model graphs, not hands
    "fitting": {"handmodel"},
    "viewer": {"handmodel"},
    "synth": {"handmodel"},  # the truth must not know the method
    "dotglove": set(PACKAGES),
}


def project_imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names & set(PACKAGES)


@pytest.mark.parametrize("package", PACKAGES)
def test_dependencies_run_one_way(package):
    for path in sorted((ROOT / package).rglob("*.py")):
        used = project_imports(path) - {package}
        assert used <= ALLOWED[package], f"{path.relative_to(ROOT)} imports {used}"
