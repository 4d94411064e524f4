"""A small campaign's summary, pinned: the same scenarios and seed give the same summary.

``tests/data/same_seed_summary.json`` was written by the command below at the commit before the
fault_scenarios split (issue 15); a refactor that moves any figure fails here. Only what depends
on the moment and the machine (time stamps, wall time, revision, host) is left out. A change
meant to move results regenerates the file with the same command and says so.
"""

from __future__ import annotations

import json
from pathlib import Path

from fault_scenarios.cli import main

EXPECTED = Path(__file__).parent / "data" / "same_seed_summary.json"
COMMAND = [
    "run",
    "--runs",
    "2",
    "--seed",
    "1515",
    "-q",
    "--workers",
    "1",
    "encoder-stuck-v1",
    "motor-stall-v1",
    "paper-pivot-v1",
]
VOLATILE = ("created_utc", "git_revision", "machine", "wall_s")


def test_same_campaign_and_seed_give_the_pinned_summary(tmp_path: Path) -> None:
    assert main([*COMMAND, "--out", str(tmp_path / "campaign")]) == 0
    summary = json.loads((tmp_path / "campaign" / "summary.json").read_text(encoding="utf-8"))
    for key in VOLATILE:
        summary.pop(key)
    assert summary == json.loads(EXPECTED.read_text(encoding="utf-8"))
