"""A small campaign's summary, pinned: the same scenarios and seed give the same summary.

``tests/data/same_seed_summary.json`` was written by the command below at the commit before the
fault_scenarios split (issue 15); a refactor that moves any figure fails here. Only what depends
on the moment and the machine (time stamps, wall time, revision, host, the platforms that
computed the runs) is left out. The file was computed on one CPU with one numpy and numba, and
this test runs on whichever the next user has: verdicts, counts, seeds and names compare
exactly, every figure within the bench's stated relative tolerance
(:data:`fault_scenarios.campaigns.reproducibility.RELATIVE_TOLERANCE`; a numpy upgrade moved
one percentile here by its last bit). A change meant to move results regenerates the file with
the same command and says so.
"""

from __future__ import annotations

import json
from pathlib import Path

from fault_scenarios.campaigns.reproducibility import compare_figures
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
VOLATILE = ("created_utc", "git_revision", "machine", "reproducibility", "wall_s")


def test_same_campaign_and_seed_give_the_pinned_summary(tmp_path: Path) -> None:
    assert main([*COMMAND, "--out", str(tmp_path / "campaign")]) == 0
    summary = json.loads((tmp_path / "campaign" / "summary.json").read_text(encoding="utf-8"))
    for key in VOLATILE:
        summary.pop(key)
    comparison = compare_figures(json.loads(EXPECTED.read_text(encoding="utf-8")), summary)
    assert comparison.within_tolerance, comparison.verdict()
