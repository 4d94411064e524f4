"""The docs match the code: generated sections are current, the example scenario file runs."""

from __future__ import annotations

import importlib.util
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

TOOL = Path(__file__).resolve().parent.parent / "tools" / "update_docs.py"


def _tool():  # type: ignore[no-untyped-def]
    loaded = importlib.util.spec_from_file_location("update_docs", TOOL)
    assert loaded is not None and loaded.loader is not None
    module = importlib.util.module_from_spec(loaded)
    loaded.loader.exec_module(module)
    return module


@pytest.mark.parametrize("page", ["state_machine.md", "scenarios.md", "requirements_stl.md"])
def test_generated_doc_sections_are_current(page: str) -> None:
    tool = _tool()
    path = tool.DOCS / page
    text = path.read_text(encoding="utf-8")
    assert tool.render(path, text) == text, f"docs/{page} is stale: run python tools/update_docs.py"


def test_the_documented_example_scenario_file_holds_its_requirements(tmp_path: Path) -> None:
    """docs/scenarios.md's example file, copied as a reader would, is a valid scenario whose
    requirements hold in a small campaign (6 runs at a seed nobody tuned the example to); its
    target of 1e-3 for RCM-TRUE is read and, 6 runs being far from the 2,995 that show it, not
    shown: exit 4, not 0."""
    text = (TOOL.parent.parent / "docs" / "scenarios.md").read_text(encoding="utf-8")
    example = re.search(r"```toml\n(.*?)```", text, re.S)
    assert example is not None, "docs/scenarios.md has no example scenario file"
    path = tmp_path / "my-scenario.toml"
    path.write_text(example.group(1), encoding="utf-8")
    arguments = [str(path), "--runs", "6", "--seed", "4242", "--out", str(tmp_path / "c")]
    done = subprocess.run(
        [sys.executable, "-m", "fault_scenarios.cli", "run", *arguments, "--json"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 4, done.stderr
    summary = json.loads(done.stdout)
    requirements = summary["scenarios"]["my-encoder-fault-v1"]["requirements"]
    assert set(requirements) == {"RCM-TRUE", "FAULT-ESTOP", "ESTOP-STOPS"}
    assert all(r["runs_failed"] == 0 for r in requirements.values())
    evidence = requirements["RCM-TRUE"]["evidence"]
    assert evidence["target"] == 1e-3 and evidence["target_verdict"] == "not shown"
    assert evidence["more_runs"] == 2995 - 6
