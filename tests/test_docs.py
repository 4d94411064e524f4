"""The generated parts of the docs match the code they are generated from."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

TOOL = Path(__file__).resolve().parent.parent / "tools" / "update_docs.py"


def _tool():  # type: ignore[no-untyped-def]
    loaded = importlib.util.spec_from_file_location("update_docs", TOOL)
    assert loaded is not None and loaded.loader is not None
    module = importlib.util.module_from_spec(loaded)
    loaded.loader.exec_module(module)
    return module


@pytest.mark.parametrize("page", ["state_machine.md", "scenarios.md"])
def test_generated_doc_sections_are_current(page: str) -> None:
    tool = _tool()
    path = tool.DOCS / page
    text = path.read_text(encoding="utf-8")
    assert tool.render(path, text) == text, f"docs/{page} is stale: run python tools/update_docs.py"
