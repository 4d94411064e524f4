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
CASE = "eye-jerk-v1/RCM-TRUE"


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
        (
            "falsification.py",
            ["--json", "--budget", "4", "--seeds", "0", "--workers", "1", "--cases", CASE],
            {"cases", "as_bad_share", "mean_first_falsified_search", "passed"},
        ),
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


def _cross_build_directory(tmp_path: Path, store: Path) -> Path:
    """A directory as ``cross_build.py --keep`` leaves it, both builds' campaigns a copy of
    ``store`` (each build's figures then edited by the test)."""
    import shutil

    directory = tmp_path / "cross"
    for build in ("default", "fp-contract"):
        shutil.copytree(store, directory / build / "campaign")
    meta = {
        "scenarios": ["paper-pivot-v1", "encoder-stuck-v1"],
        "runs": 2,
        "seed": 3,
        "workers": 1,
        "builds": {
            name: {"record": {"build": name, "fastmath": fastmath}, "wall_s": 1.0}
            for name, fastmath in (("default", []), ("fp-contract", ["contract"]))
        },
    }
    (directory / "cross_build.json").write_text(json.dumps(meta), encoding="utf-8")
    return directory


def test_cross_build_compares_two_stores_run_by_run(tmp_path: Path) -> None:
    """benchmarks/cross_build.py --compare-only: two equal stores are bit-identical with no
    tolerance needed; a worst deviation moved by 3e-12 relative is that figure's difference and
    asks for a 1e-10 tolerance; an e-stop time present in one build only is a diverged run, and
    a verdict's worst found 20 loops away a moved worst, both apart from the tolerance (the
    diverged run fails replay's rule: exit 1); a verdict that passes in one build only is a
    flip and exit 1."""
    import sqlite3

    cli = [sys.executable, "-m", "fault_scenarios.cli"]
    store = tmp_path / "store"
    arguments = ["run", "paper-pivot-v1", "encoder-stuck-v1", "--runs", "2", "--seed", "3", "-q"]
    done = subprocess.run(
        [*cli, *arguments, "--out", str(store)], capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stderr
    directory = _cross_build_directory(tmp_path, store)
    script = [sys.executable, str(BENCHMARKS / "cross_build.py"), "--compare-only", str(directory)]

    def compare() -> tuple[int, dict]:
        done = subprocess.run([*script, "--json"], capture_output=True, text=True, timeout=600)
        assert "Traceback" not in done.stderr, done.stderr[-3000:]
        return done.returncode, json.loads(done.stdout.strip().splitlines()[-1])

    code, same = compare()
    assert code == 0 and same["run_order_same"]
    assert same["bit_identical_runs"] == same["runs"] == 4
    assert same["recommended_relative_tolerance"] is None and same["verdict_flips"] == []

    def edit(sql: str) -> None:
        with sqlite3.connect(directory / "fp-contract" / "campaign" / "campaign.sqlite") as db:
            db.execute(sql)

    edit(
        "UPDATE runs SET worst_true_deviation_m = worst_true_deviation_m * (1 + 3e-12) "
        "WHERE run_id = 0"
    )
    edit("UPDATE runs SET estop_time_s = NULL WHERE run_id = 2")
    # 20 loops away: a near-tie (the verdicts table is the store's record of each verdict).
    edit(
        "UPDATE verdicts SET when_s = when_s + CASE WHEN when_s < 5.0 THEN 0.3 ELSE -0.3 END "
        "WHERE run_id = 3 AND requirement = 'RCM-TRUE'"
    )
    code, moved = compare()
    # The e-stop present in one build only is beyond any tolerance: replay's rule calls that run
    # different, the bar fails; a moved worst's time and a 3e-12 figure are within it.
    assert code == 1 and moved["bit_identical_runs"] == 1
    rule = moved["replay_rule"]
    assert (rule["bit-identical"], rule["within tolerance"], rule["different"]) == (1, 2, 1)
    assert rule["different_runs"][0].startswith("run 2 (encoder-stuck-v1): DIFFERENT")
    figure = moved["figures"]["worst_true_deviation_m"]["agreeing"]
    assert figure["differ"] == 1 and abs(figure["max"] - 3e-12) < 1e-13
    assert moved["recommended_relative_tolerance"] == 1e-10  # the moved worst's time left out
    assert [c["run"] for c in moved["discrete_changes"]] == ["run 2 encoder-stuck-v1 #0"]
    assert moved["discrete_changes"][0]["changes"][0].startswith("estop_time_s ")
    assert [m["run"] for m in moved["worst_moved"]] == ["run 3 encoder-stuck-v1 #1"]
    assert moved["figures"]["RCM-TRUE.when_s"]["all"]["differ"] == 1

    edit("UPDATE verdicts SET passed = 0 WHERE run_id = 1")
    code, flipped = compare()
    assert code == 1
    assert flipped["verdict_flips"][0]["run"] == "run 1 paper-pivot-v1 #1"
    text = subprocess.run(script, capture_output=True, text=True, timeout=600).stdout
    assert (
        "FLIP run 1 paper-pivot-v1 #1: " in text and "recommended relative tolerance: 1e-10" in text
    )


def test_scale_builds_its_campaigns_and_times_every_command_and_analysis_path(
    tmp_path: Path,
) -> None:
    """benchmarks/scale.py at its smallest size, then benchmarks/analysis_paths.py on the
    campaign it built (its figures are not judged: performance is not asserted in tests)."""
    done = subprocess.run(
        [sys.executable, str(BENCHMARKS / "scale.py"), "--sizes", "14", "--work", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode in (0, 1), done.stderr[-3000:]
    figures = json.loads((tmp_path / "scale.json").read_text())["14"]
    assert figures["runs"] == 14
    assert {"summary", "report", "baseline", "compare", "bytes_per_run"} <= set(figures)
    paths = subprocess.run(
        [sys.executable, str(BENCHMARKS / "analysis_paths.py"), str(tmp_path / "runs-14")],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert paths.returncode == 0, paths.stderr[-3000:]
    assert paths.stdout.startswith("14 runs in"), paths.stdout
    assert "export --format parquet" in paths.stdout
    missing = subprocess.run(
        [sys.executable, str(BENCHMARKS / "analysis_paths.py"), str(tmp_path / "nothing")],
        capture_output=True,
        text=True,
    )
    assert missing.returncode == 2 and "not a campaign directory" in missing.stderr


def test_rare_event_reads_its_monte_carlo_reference_from_a_store_of_today(tmp_path: Path) -> None:
    """benchmarks/rare_event.py on small settings: its reference campaign is a version-4 store
    (verdicts in their own table), read back when the script runs again."""
    argv = [sys.executable, str(BENCHMARKS / "rare_event.py"), "--out", str(tmp_path)]
    argv += ["--mc-runs", "6", "--budget", "60", "--json"]
    for _ in range(2):  # made, then reused
        done = subprocess.run(argv, capture_output=True, text=True, timeout=600)
        assert done.returncode in (0, 1), done.stderr[-3000:]
        figures = json.loads(done.stdout[done.stdout.index("{") :])
        assert figures["monte_carlo"]["runs"] == 6
