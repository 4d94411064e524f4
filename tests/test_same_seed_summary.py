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
import os
import subprocess
import sys
from pathlib import Path

import pytest

from fault_scenarios.campaigns.reproducibility import compare_figures
from fault_scenarios.cli import main
from safety_core.compiled import FP_CONTRACT_VARIABLE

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


@pytest.mark.slow
def test_another_build_gives_the_pinned_summary_within_tolerance(tmp_path: Path) -> None:
    """As on another CPU: the kernels compiled with floating-point contraction (fused
    multiply-adds, ``RCM_BENCH_KERNEL_FP_CONTRACT=1``) give other last bits, so the summary is
    not bit-identical to the pinned one, but every verdict and count is the same and every
    figure within the stated tolerance (benchmarks/cross_build.py measures the same over the
    fault catalogue). Slow: the contraction build compiles every kernel a second time, about
    a minute on a fresh clone (``python -m pytest -m slow tests/test_same_seed_summary.py``)."""
    out = tmp_path / "contracted"
    environment = {**os.environ, FP_CONTRACT_VARIABLE: "1"}
    done = subprocess.run(
        [sys.executable, "-m", "fault_scenarios.cli", *COMMAND, "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=900,
        env=environment,
    )
    assert done.returncode == 0, done.stderr
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    (platform,) = summary["reproducibility"]["platforms"].values()
    assert platform["kernel_build"] == "fp-contract"
    for key in VOLATILE:
        summary.pop(key)
    comparison = compare_figures(json.loads(EXPECTED.read_text(encoding="utf-8")), summary)
    assert comparison.within_tolerance, comparison.verdict()
    assert not comparison.identical, "contraction changed no bit: the build switch did nothing"
