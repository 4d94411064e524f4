"""Every benchmark script still runs (on small settings) and prints its figures: they are how
anyone measures the bars, so an interface change must not break them silently. The figures
themselves are not judged here (performance is never asserted in tests)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parent.parent / "benchmarks"


@pytest.mark.parametrize(
    ("script", "arguments", "keys"),
    [
        ("realtime_factor.py", ["--json"], {"default", "reference", "warmup_s"}),
        ("controller_step.py", ["--json", "--loops", "200"], set()),
        ("campaign_scaling.py", ["--json", "--runs", "1"], {"speedup", "same_summary"}),
        (
            "search_vs_montecarlo.py",
            ["--json", "--mc-runs", "20", "--seeds", "0", "--workers", "1"],
            {"comparisons", "bar_met"},
        ),
        ("paper_reproduction.py", ["--quick"], set()),
    ],
)
def test_benchmark_script_runs_and_prints_its_figures(
    script: str, arguments: list[str], keys: set[str]
) -> None:
    done = subprocess.run(
        [sys.executable, str(BENCHMARKS / script), *arguments],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode in (0, 1), done.stderr[-3000:]  # 1: a bar not met, still figures
    assert "Traceback" not in done.stderr, done.stderr[-3000:]
    if "--json" in arguments:
        figures = json.loads(done.stdout.strip().splitlines()[-1])
        assert keys <= set(figures), figures
    else:
        assert "paper" in done.stdout


def test_same_results_tells_equal_campaigns_from_different_ones(tmp_path: Path) -> None:
    """benchmarks/same_results.py: two campaigns of the same arguments are the same results;
    a run whose stored worst deviation moved by a micrometre is reported, and it exits 1."""
    import sqlite3

    cli = [sys.executable, "-m", "fault_scenarios.cli"]
    arguments = ["run", "paper-pivot-v1", "--runs", "2", "--seed", "3", "-q"]
    for name in ("a", "b"):
        done = subprocess.run(
            [*cli, *arguments, "--out", str(tmp_path / name)],
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert done.returncode == 0, done.stderr

    def compare() -> subprocess.CompletedProcess[str]:
        script = [sys.executable, str(BENCHMARKS / "same_results.py")]
        return subprocess.run(
            [*script, str(tmp_path / "a"), str(tmp_path / "b")], capture_output=True, text=True
        )

    same = compare()
    assert same.returncode == 0 and "same results" in same.stdout
    with sqlite3.connect(tmp_path / "b" / "campaign.sqlite") as connection:
        connection.execute(
            "UPDATE runs SET worst_true_deviation_m = worst_true_deviation_m + 1e-6 "
            "WHERE run_index = 1"
        )
    moved = compare()
    assert moved.returncode == 1
    assert "DIFFERS paper-pivot-v1 #1: worst_true_deviation_m" in moved.stdout
