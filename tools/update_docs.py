"""Regenerate the generated parts of docs/state_machine.md, docs/scenarios.md and
docs/requirements_stl.md from the code.

    python tools/update_docs.py          # rewrite the generated sections in place
    python tools/update_docs.py --check  # exit 1 if they are out of date

The generated sections sit between ``<!-- generated: NAME -->`` and ``<!-- end generated -->``
markers; everything else in a page is written by hand. tests/test_docs.py fails when a page is
out of date.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

from fault_scenarios.faults.taxonomy import fault_taxonomy_markdown
from fault_scenarios.scenarios.builtin_scenarios import builtin_scenarios_markdown
from fault_scenarios.scenarios.requirements import requirements_markdown
from fault_scenarios.scenarios.stl_requirements import formulas_markdown, signals_markdown
from safety_core.cause_clearing import clearing_conditions_markdown
from safety_core.command_table import command_table_markdown
from safety_core.safety_machine import state_machine_mermaid

DOCS = Path(__file__).resolve().parent.parent / "docs"


def generated_sections() -> dict[Path, dict[str, str]]:
    mode, level = state_machine_mermaid()
    return {
        DOCS / "state_machine.md": {
            "command-table": command_table_markdown(),
            "clearing-conditions": clearing_conditions_markdown(),
            "diagrams": f"```mermaid\n{mode.rstrip()}\n```\n\n```mermaid\n{level.rstrip()}\n```",
        },
        DOCS / "scenarios.md": {
            "fault-taxonomy": fault_taxonomy_markdown(),
            "requirements": requirements_markdown(),
            "scenarios": builtin_scenarios_markdown(),
        },
        DOCS / "requirements_stl.md": {
            "stl-signals": signals_markdown(),
            "stl-formulas": formulas_markdown(),
        },
    }


def render(page: Path, text: str) -> str:
    for name, body in generated_sections()[page].items():
        pattern = re.compile(
            rf"(<!-- generated: {name} -->\n).*?(\n<!-- end generated -->)", re.DOTALL
        )
        if not pattern.search(text):
            raise SystemExit(f"{page}: no '<!-- generated: {name} -->' section")
        text = pattern.sub(lambda m, body=body: m.group(1) + body + m.group(2), text)
    return text


def main(argv: list[str]) -> int:
    stale = []
    for page in generated_sections():
        current = page.read_text(encoding="utf-8")
        updated = render(page, current)
        if updated != current:
            stale.append(page)
            if "--check" not in argv:
                page.write_text(updated, encoding="utf-8")
    return 1 if stale and "--check" in argv else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
