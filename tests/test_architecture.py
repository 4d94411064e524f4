"""The code follows docs/architecture.md: imports go the stated direction, no import cycles,
functions a reader can hold, fault_scenarios' top level only its public face.

The direction is read from the page's two tables (packages; fault_scenarios' subpackages in
dependency order), so the page and the code cannot drift apart. Imports are read with ``ast``:
module-level ones, those under ``if TYPE_CHECKING:`` and, for the direction, those inside
functions too. The cycle check follows the imports that run when a module is imported or
type-checked (module-level and TYPE_CHECKING), not the lazy ones inside functions.
"""

from __future__ import annotations

import ast
import re
from dataclasses import dataclass
from pathlib import Path

from tests import test_layout

ROOT = Path(__file__).resolve().parent.parent
ARCHITECTURE = ROOT / "docs" / "architecture.md"
PACKAGES = ("safety_core", "plant_models", "fault_scenarios", "reports")
TOP = "fault_scenarios"
MAX_FUNCTION_LINES = 120
MAX_TOP_LEVEL_MODULES = 10


@dataclass(frozen=True, slots=True, kw_only=True)
class Import:
    module: str
    """The importing module."""
    target: str
    """The imported module (or a name in it)."""
    line: int
    lazy: bool
    """Inside a function: imported when it runs."""


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _project_modules() -> dict[str, Path]:
    return {
        _module_name(path): path
        for package in PACKAGES
        for path in sorted((ROOT / package).rglob("*.py"))
    }


def _imports(module: str, path: Path) -> list[Import]:
    """Every import of the project's packages in the module, ``from x import y`` as ``x.y``
    (a submodule or a name; the cycle check keeps those that are modules)."""
    found: list[Import] = []

    def visit(node: ast.AST, lazy: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inner = lazy or isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef)
            if isinstance(child, ast.Import):
                found.extend(
                    Import(module=module, target=alias.name, line=child.lineno, lazy=lazy)
                    for alias in child.names
                )
            elif isinstance(child, ast.ImportFrom) and child.module:
                assert child.level == 0, f"{path}:{child.lineno}: relative import"
                found.append(
                    Import(module=module, target=child.module, line=child.lineno, lazy=lazy)
                )
                found.extend(
                    Import(
                        module=module,
                        target=f"{child.module}.{alias.name}",
                        line=child.lineno,
                        lazy=lazy,
                    )
                    for alias in child.names
                )
            visit(child, inner)

    visit(ast.parse(path.read_text(encoding="utf-8")), False)
    return [i for i in found if i.target.split(".")[0] in PACKAGES]


def _section(title: str) -> str:
    text = ARCHITECTURE.read_text(encoding="utf-8")
    match = re.search(rf"^## {re.escape(title)}\n(.*?)(?=^## |\Z)", text, re.S | re.M)
    assert match, f"docs/architecture.md has no section '## {title}'"
    return match.group(1)


def stated_package_imports() -> dict[str, set[str]]:
    """The packages table: each package and those it may import (itself included)."""
    allowed = {}
    for row in re.findall(r"^\| `(\w+)` \| (.*?) \|$", _section("Dependency direction"), re.M):
        package, imports = row
        allowed[package] = {package, *re.findall(r"`(\w+)`", imports)}
    return allowed


def stated_subpackage_order() -> list[str]:
    """fault_scenarios' subpackages in dependency order (the numbered list)."""
    return re.findall(r"^\d+\. `(\w+)`", _section("Dependency direction"), re.M)


def _subpackage(module: str) -> str | None:
    """The fault_scenarios subpackage a module (or a name in one) is in; None for the top
    level (the public face)."""
    parts = module.split(".")
    if parts[0] != TOP or len(parts) < 2 or not (ROOT / TOP / parts[1]).is_dir():
        return None
    return parts[1]


def test_the_page_states_every_package_and_subpackage() -> None:
    assert set(stated_package_imports()) == set(PACKAGES)
    on_disk = sorted(p.parent.name for p in (ROOT / TOP).glob("*/__init__.py"))
    assert sorted(stated_subpackage_order()) == on_disk


def test_the_stated_package_direction_is_the_layout_tests() -> None:
    assert stated_package_imports() == test_layout.ALLOWED


def test_imports_follow_the_stated_package_direction() -> None:
    allowed = stated_package_imports()
    wrong = [
        f"{i.module}:{i.line} imports {i.target}"
        for module, path in _project_modules().items()
        for i in _imports(module, path)
        if i.target.split(".")[0] not in allowed[module.split(".")[0]]
    ]
    assert not wrong, "\n".join(wrong)


def test_imports_follow_the_stated_subpackage_order() -> None:
    order = stated_subpackage_order()
    wrong = []
    for module, path in _project_modules().items():
        if not module.startswith(f"{TOP}."):
            continue
        source = _subpackage(module)
        for i in _imports(module, path):
            if not i.target.startswith(f"{TOP}."):
                continue
            target = _subpackage(i.target)
            if source is None:
                continue  # the public face may import any subpackage
            if target is None:
                wrong.append(f"{module}:{i.line} imports the top level ({i.target})")
            elif order.index(target) > order.index(source):
                wrong.append(f"{module}:{i.line} ({source}) imports {i.target} ({target})")
    assert not wrong, "\n".join(wrong)


def _import_graph() -> dict[str, set[str]]:
    modules = _project_modules()
    return {
        module: {i.target for i in _imports(module, path) if not i.lazy and i.target in modules}
        - {module}
        for module, path in modules.items()
    }


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []

    def connect(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for target in sorted(graph[node]):
            if target not in index:
                connect(target)
                low[node] = min(low[node], low[target])
            elif target in on_stack:
                low[node] = min(low[node], index[target])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1 or node in graph[node]:
                components.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            connect(node)
    return components


def test_the_cycle_check_finds_a_cycle() -> None:
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_cycles_among_the_project_modules() -> None:
    assert _cycles(_import_graph()) == []


def test_no_function_over_120_lines() -> None:
    long = []
    for module, path in _project_modules().items():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                lines = node.end_lineno - node.lineno + 1  # type: ignore[operator]
                if lines > MAX_FUNCTION_LINES:
                    long.append(f"{module}.{node.name}: {lines} lines")
    assert not long, "\n".join(long)


def test_fault_scenarios_top_level_is_its_public_face() -> None:
    modules = sorted(p.name for p in (ROOT / TOP).glob("*.py"))
    assert len(modules) <= MAX_TOP_LEVEL_MODULES, modules


def test_every_fault_scenarios_module_says_what_it_owns() -> None:
    missing = [
        module
        for module, path in _project_modules().items()
        if module.startswith(TOP) and not ast.get_docstring(ast.parse(path.read_text("utf-8")))
    ]
    assert not missing, missing


def test_the_concept_table_names_modules_that_exist() -> None:
    paths = re.findall(r"`([\w/]+\.py)`", _section("Where each concept lives"))
    assert paths
    assert [p for p in paths if not (ROOT / p).is_file()] == []
