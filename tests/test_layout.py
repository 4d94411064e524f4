"""The dependency direction of the layout: safety_core <- plant_models <- fault_scenarios;
reports reads results and never simulates."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("safety_core", "plant_models", "fault_scenarios", "reports")
ALLOWED = {
    "safety_core": {"safety_core"},
    "plant_models": {"plant_models", "safety_core"},
    "fault_scenarios": {"fault_scenarios", "plant_models", "safety_core", "reports"},
    "reports": {"reports"},
}


def _imported_packages(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module.split(".")[0])
    return found & set(PACKAGES)


@pytest.mark.parametrize("package", PACKAGES)
def test_packages_import_only_what_the_layout_allows(package: str) -> None:
    for path in sorted((ROOT / package).rglob("*.py")):
        illegal = _imported_packages(path) - ALLOWED[package]
        assert not illegal, f"{path.relative_to(ROOT)} imports {sorted(illegal)}"
