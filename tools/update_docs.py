"""Regenerate the generated parts of docs/state_machine.md from the code.

    python tools/update_docs.py          # rewrite the generated sections in place
    python tools/update_docs.py --check  # exit 1 if they are out of date

The generated sections sit between ``<!-- generated: NAME -->`` and ``<!-- end generated -->``
markers; everything else in the page is written by hand. tests/test_safety_machine.py fails
when the page is out of date.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

from safety_core.command_table import command_table_markdown
from safety_core.safety_machine import state_machine_mermaid

PAGE = Path(__file__).resolve().parent.parent / "docs" / "state_machine.md"


def generated_sections() -> dict[str, str]:
    mode, level = state_machine_mermaid()
    return {
        "command-table": command_table_markdown(),
        "diagrams": f"```mermaid\n{mode.rstrip()}\n```\n\n```mermaid\n{level.rstrip()}\n```",
    }


def render(text: str) -> str:
    for name, body in generated_sections().items():
        pattern = re.compile(
            rf"(<!-- generated: {name} -->\n).*?(\n<!-- end generated -->)", re.DOTALL
        )
        if not pattern.search(text):
            raise SystemExit(f"{PAGE}: no '<!-- generated: {name} -->' section")
        text = pattern.sub(lambda m, body=body: m.group(1) + body + m.group(2), text)
    return text


def main(argv: list[str]) -> int:
    current = PAGE.read_text(encoding="utf-8")
    updated = render(current)
    if "--check" in argv:
        return 0 if updated == current else 1
    PAGE.write_text(updated, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
