"""Reproducibility as it is stated (README, docs/reports.md): bit-identical on the platform that
computed a run; elsewhere the same seeds, run order, verdicts and counts, figures within the
stated relative tolerance; and the store records which platform computed each run.

``compare_figures`` is held to hand-made structures (what is discrete compares exactly, what is a
figure within the tolerance); ``replay`` to stored runs whose recorded platform or figures the
test changes in the store, as a run recorded on another CPU would be.
"""

from __future__ import annotations

import json
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest

from fault_scenarios.campaigns.reproducibility import (
    RELATIVE_TOLERANCE,
    compare_figures,
    platform_identity,
)
from reports.campaign_results import STORE_VERSION
from tests.store_versions import as_version_3, copy_campaign

CLI = [sys.executable, "-m", "fault_scenarios.cli"]


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=600)


def test_discrete_values_compare_exactly_and_figures_within_the_tolerance() -> None:
    stored = {"passed": True, "runs": 8, "seed": 7, "mode": "rcm", "worst_m": 1.0e-3}
    nudged = {**stored, "worst_m": 1.0e-3 * (1 + RELATIVE_TOLERANCE / 10)}
    close = compare_figures(stored, nudged)
    assert not close.identical and close.within_tolerance
    assert close.verdict().startswith("within tolerance")
    assert compare_figures(stored, dict(stored)).verdict() == "bit-identical"
    far = compare_figures(stored, {**stored, "worst_m": 1.0e-3 * (1 + 10 * RELATIVE_TOLERANCE)})
    assert not far.within_tolerance and [d.path for d in far.beyond_tolerance] == ["worst_m"]
    for key, other in (("passed", False), ("runs", 9), ("seed", 8), ("mode", "estop")):
        flipped = compare_figures(stored, {**stored, key: other})
        assert not flipped.within_tolerance, key
        assert [d.path for d in flipped.mismatches] == [key]
        assert flipped.verdict().startswith("DIFFERENT")


def test_structure_none_nan_and_text_compare_as_a_reviewer_reads_them() -> None:
    """A missing run or key, None against a number, or a list of another length differ; NaN
    equals NaN; a figure a femtometre from zero is no difference; a verdict's detail (text
    rendered from figures) is left out, its figures are not."""
    base = {"runs": [{"worst": None, "margin": float("nan"), "detail": "0.123 s"}]}
    assert compare_figures(base, json.loads(json.dumps(base))).within_tolerance
    assert compare_figures(base, {"runs": []}).mismatches
    assert compare_figures(base, {"runs": [{"worst": 0.0, "margin": float("nan")}]}).mismatches
    texts = {"runs": [{"worst": None, "margin": float("nan"), "detail": "0.124 s"}]}
    assert compare_figures(base, texts).within_tolerance
    assert compare_figures({"d": 0.0}, {"d": 1e-18}).within_tolerance
    assert not compare_figures({"d": 0.0}, {"d": 1e-12}).within_tolerance
    # The time of a worst value is an argmax: on a plateau another loop may win by its last
    # bits (cross_build.py measured it); it counts for bit-identity, not across platforms.
    moved = compare_figures({"worst": 1e-4, "when_s": 9.84}, {"worst": 1e-4, "when_s": 10.575})
    assert not moved.identical and moved.within_tolerance
    assert moved.verdict().startswith("within tolerance")


def test_the_platform_names_what_computes_the_figures() -> None:
    identity = platform_identity()
    for key in ("cpu", "machine", "python", "numpy", "numba", "llvmlite", "numba_cpu", "id"):
        assert identity.get(key), key
    assert len(identity["id"]) == 12


@pytest.fixture(scope="module")
def campaign(tmp_path_factory: pytest.TempPathFactory) -> Path:
    directory = tmp_path_factory.mktemp("repro") / "stall"
    done = _cli("run", "motor-stall-v1", "--runs", "2", "--seed", "31", "--out", str(directory))
    assert done.returncode == 0, done.stderr
    return directory


def _as_if_elsewhere(directory: Path, scale: float = 1.0, flip: bool = False) -> None:
    """Make run 0 look recorded on another platform, its worst deviation ``scale`` times what
    was computed (and, with ``flip``, its RCM-TRUE verdict the other way)."""
    with sqlite3.connect(directory / "campaign.sqlite") as connection:
        (platforms,) = connection.execute(
            "SELECT value FROM campaign WHERE key = 'platforms'"
        ).fetchone()
        described = json.loads(platforms)
        (here,) = described.values()
        elsewhere = {**here, "cpu": "Another CPU", "numba_cpu": "skylake-avx512", "id": "0ther"}
        connection.execute(
            "UPDATE campaign SET value = ? WHERE key = 'platforms'",
            (json.dumps({**described, "0ther": elsewhere}),),
        )
        (worst,) = connection.execute(
            "SELECT worst_true_deviation_m FROM runs WHERE run_id = 0"
        ).fetchone()
        if flip:  # in the verdicts table, the store's record of each verdict
            connection.execute(
                "UPDATE verdicts SET passed = 1 - passed "
                "WHERE run_id = 0 AND requirement = 'RCM-TRUE'"
            )
        connection.execute(
            "UPDATE runs SET platform = '0ther', worst_true_deviation_m = ? WHERE run_id = 0",
            (worst * scale,),
        )


def test_the_store_records_the_platform_of_every_run(campaign: Path) -> None:
    with sqlite3.connect(f"file:{campaign / 'campaign.sqlite'}?mode=ro", uri=True) as connection:
        ids = {row[0] for row in connection.execute("SELECT platform FROM runs")}
        (platforms,) = connection.execute(
            "SELECT value FROM campaign WHERE key = 'platforms'"
        ).fetchone()
    assert ids == {platform_identity()["id"]}
    assert json.loads(platforms)[platform_identity()["id"]]["numpy"] == platform_identity()["numpy"]
    summary = json.loads((campaign / "summary.json").read_text())
    assert set(summary["reproducibility"]["platforms"]) == ids
    assert summary["reproducibility"]["tolerance"]["relative"] == RELATIVE_TOLERANCE


def test_a_replay_on_the_recording_platform_is_bit_identical(campaign: Path) -> None:
    done = _cli("replay", str(campaign), "0", "--json")
    assert done.returncode == 0, done.stderr
    answer = json.loads(done.stdout)
    assert answer["identical"] and answer["same_platform"] and answer["verdict"] == "bit-identical"


def test_a_run_recorded_elsewhere_replays_within_tolerance_or_says_how_it_differs(
    campaign: Path, tmp_path: Path
) -> None:
    """Recorded on another CPU: the last bits may differ. A figure a tenth of the tolerance off
    is "within tolerance" (exit 0), and the line names both platforms; ten times the tolerance,
    or a verdict the other way, is DIFFERENT with the figure named (exit 1); the very same
    figures are "bit-identical", wherever they were recorded."""
    same = copy_campaign(campaign, tmp_path / "same")
    _as_if_elsewhere(same)
    done = _cli("replay", str(same), "0")
    assert done.returncode == 0 and "bit-identical" in done.stdout, done.stdout
    near = copy_campaign(campaign, tmp_path / "near")
    _as_if_elsewhere(near, scale=1 + RELATIVE_TOLERANCE / 10)
    done = _cli("replay", str(near), "0")
    assert done.returncode == 0, done.stdout + done.stderr
    assert "within tolerance" in done.stdout and "bit-identical" not in done.stdout
    assert "Another CPU" in done.stdout and "skylake-avx512" in done.stdout
    far = copy_campaign(campaign, tmp_path / "far")
    _as_if_elsewhere(far, scale=1 + 10 * RELATIVE_TOLERANCE)
    done = _cli("replay", str(far), "0")
    assert done.returncode == 1 and "DIFFERENT" in done.stdout
    assert "worst_true_deviation_m" in done.stdout
    flipped = copy_campaign(campaign, tmp_path / "flipped")
    _as_if_elsewhere(flipped, flip=True)
    done = _cli("replay", str(flipped), "0", "--json")
    assert done.returncode == 1
    answer = json.loads(done.stdout)
    assert not answer["within_tolerance"]
    assert any(d["figure"].endswith(".passed") for d in answer["differences"])


def test_on_the_recording_platform_a_last_bit_difference_is_a_defect(
    campaign: Path, tmp_path: Path
) -> None:
    """The same platform must give the same bits: a figure off by a tenth of the tolerance is
    DIFFERENT there (exit 1), though it would be within tolerance from elsewhere."""
    directory = copy_campaign(campaign, tmp_path / "nudged")
    with sqlite3.connect(directory / "campaign.sqlite") as connection:
        connection.execute(
            "UPDATE runs SET worst_true_deviation_m = worst_true_deviation_m * ? WHERE run_id = 0",
            (1 + RELATIVE_TOLERANCE / 10,),
        )
    done = _cli("replay", str(directory), "0")
    assert done.returncode == 1
    assert "DIFFERENT on the platform that recorded it" in done.stdout


def test_a_store_from_before_platforms_were_kept_resumes_and_reports(
    campaign: Path, tmp_path: Path
) -> None:
    """A version-1 store (no platform column, nor version 3's controller_fault): its runs
    replay against the tolerance (their platform unknown), resuming it adds the columns, and
    every reader reads it."""
    directory = copy_campaign(campaign, tmp_path / "old")
    as_version_3(directory / "campaign.sqlite")
    with sqlite3.connect(directory / "campaign.sqlite") as connection:
        connection.execute("ALTER TABLE runs DROP COLUMN platform")
        connection.execute("ALTER TABLE runs DROP COLUMN controller_fault")
        connection.execute("DELETE FROM campaign WHERE key = 'platforms'")
        connection.execute("DELETE FROM runs WHERE run_id = 1")
        connection.execute("PRAGMA user_version = 1")
    assert _cli("report", str(directory), "--out", str(tmp_path / "r")).returncode == 0
    done = _cli("replay", str(directory), "0", "--json")
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["recorded_on"] is None
    resumed = _cli("run", "motor-stall-v1", "--runs", "2", "--seed", "31", "--out", str(directory),
                   "--resume")  # fmt: skip
    assert resumed.returncode == 0, resumed.stderr
    with sqlite3.connect(directory / "campaign.sqlite") as connection:
        rows = dict(connection.execute("SELECT run_id, platform FROM runs"))
        assert connection.execute("PRAGMA user_version").fetchone()[0] == STORE_VERSION
        faults = dict(connection.execute("SELECT run_id, controller_fault FROM runs"))
    assert rows == {0: None, 1: platform_identity()["id"]}
    assert faults == {0: None, 1: None}
