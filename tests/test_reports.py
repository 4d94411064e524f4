"""Reports and the regression gate, from stored campaigns (never re-simulated)."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ElementTree
from pathlib import Path

import pytest

from fault_scenarios.cli import main

SCENARIOS = ["paper-pivot-v1", "motor-stall-v1"]


@pytest.fixture(scope="module")
def campaigns(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("campaigns")
    proposed, reference = root / "proposed", root / "reference"
    assert main(["run", *SCENARIOS, "--runs", "3", "--out", str(proposed), "--quiet"]) in (0, 1)
    assert main(
        [
            "run",
            *SCENARIOS,
            "--runs",
            "3",
            "--out",
            str(reference),
            "--quiet",
            "--set",
            "method=reference",
        ]
    ) in (0, 1)
    return {"proposed": proposed, "reference": reference}


def test_report_writes_markdown_json_and_junit_from_the_stored_runs(
    campaigns: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from fault_scenarios.simulation import closed_loop

    def no_simulation(*args, **kwargs):  # type: ignore[no-untyped-def]
        raise AssertionError("a report must not simulate")

    monkeypatch.setattr(closed_loop, "simulate", no_simulation)
    out = tmp_path / "report"
    assert main(["report", str(campaigns["reference"]), "--out", str(out)]) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["identity"]["seed"] == 0 and report["identity"]["config_hash"]
    rows = report["traceability"]
    assert {r["scenario"] for r in rows} == set(SCENARIOS)
    failed = [r for r in rows if r["verdict"] == "FAIL"]
    assert failed, "the reference method fails RCM-TRUE on the paper's pivot"
    for row in failed:
        assert row["replay"].startswith(f"rcm-bench replay {campaigns['reference']}")
        assert row["margin"] is None or row["margin"] < 0  # None: no finite margin (never)
    pivot = next(s for s in report["scenarios"] if s["scenario"] == "paper-pivot-v1")
    assert pivot["exceed_epsilon_runs"] == 3 and pivot["exceed_epsilon_upper_95"] == 1.0
    coverage = {c["fault_type"]: c for c in report["fault_coverage"]}
    assert coverage["motor.stall"]["detected_runs"] == 3
    markdown = (out / "report.md").read_text()
    assert "## Requirements traceability" in markdown and "**FAIL**" in markdown
    suites = ElementTree.parse(out / "report.junit.xml").getroot()
    cases = suites.findall(".//testcase")
    assert len(cases) == len(rows)
    failures = suites.findall(".//failure")
    assert len(failures) == len(failed)
    assert all("replay: rcm-bench replay" in f.get("message", "") for f in failures)


@pytest.mark.parametrize(
    "argv",
    [
        ["report", "/nonexistent/campaign"],
        ["compare", "/nonexistent/campaign", "--baseline", "/nonexistent.json"],
        ["report", "{proposed}", "--format", "pdf"],
        ["compare", "{proposed}", "--baseline", "{proposed}/summary.json"],
        ["compare", "{proposed}", "--baseline", "{baseline}", "--alpha", "lots"],
        ["compare", "{proposed}", "--baseline", "{baseline}", "--min-effect=-5%"],
        ["compare", "{reference}", "--baseline", "{baseline}"],
        ["compare", "{proposed}", "--baseline", "{baseline}", "--junit", "/nonexistent/x.xml"],
        ["baseline", "{proposed}", "--write", "/nonexistent/b.json"],
    ],
)
def test_bad_report_input_is_one_line_and_exit_two(
    argv: list[str],
    campaigns: dict[str, Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    baseline = tmp_path / "b.json"
    main(["baseline", str(campaigns["proposed"]), "--write", str(baseline)])
    capsys.readouterr()
    filled = [
        a.format(
            proposed=campaigns["proposed"], reference=campaigns["reference"], baseline=baseline
        )
        for a in argv
    ]
    assert main(filled) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and "Traceback" not in error


def test_an_insertion_campaign_reports_depth_against_advance_and_its_requirements(
    tmp_path: Path,
) -> None:
    """Figs. 13-14 in the report: the depth statistics, the insertion requirements in the
    traceability matrix and the depth-against-advance figure."""
    campaign, out = tmp_path / "insertion", tmp_path / "report"
    assert (
        main(["run", "paper-insertion-sweep-v1", "--runs", "1", "--out", str(campaign), "--quiet"])
        == 0
    )
    assert main(["report", str(campaign), "--out", str(out)]) == 0
    report = json.loads((out / "report.json").read_text())
    depth = {i["scenario"]: i for i in report["insertion"]}
    assert set(depth) == {
        "paper-insertion-v1[tissue=phantom]",
        "paper-insertion-v1[tissue=pig-eye]",
    }
    for statistics in depth.values():
        assert statistics["punctured_runs"] == 1
        assert abs(statistics["overshoot_mean_um"]) <= 25.0
        assert 0.0 < statistics["limit_margin_um"] < statistics["hard_limit_um"]
        assert statistics["puncture_lag_mean_um"] > 0.0, "the surface deforms first"
    required = {r["requirement"] for r in report["traceability"]}
    assert {"DEPTH-LIMIT", "INSERTION-LATERAL", "OCT-STALE-ESTOP"} <= required
    html = (out / "report.html").read_text()
    section = html[html.index("<h2>Insertion depth</h2>") :]
    assert "motor advance" in section[: section.index("</figure>")]
    assert "## Insertion depth" in (out / "report.md").read_text()


def test_insertion_statistics_count_completed_and_falsely_completed_runs() -> None:
    """A run the program called done without ever puncturing is counted as such, and only
    completed runs enter the final-depth statistics."""
    import numpy as np

    from reports import report_content

    def trace(depths_um: list[float], done: bool) -> dict:
        depth = np.array(depths_um) * 1e-6
        return {
            "tip_depth_m": depth,
            "target_depth_m": np.array([150e-6]),
            "hard_limit_m": np.array([200e-6]),
            "done": np.array([1.0 if done else 0.0]),
            "punctured_advance_m": np.array([np.nan]),
            "assumed_puncture_advance_m": np.array([np.nan]),
        }

    from reports.run_sketch import insertion_summary

    runs = [trace([0, 50, 148], True), trace([0, 0, 0], True), trace([0, 90, 90], False)]

    class Stored:
        """The runs' stored insertion summaries, as a campaign store gives them."""

        def insertions(self, scenario: str) -> list:
            return [
                (i, insertion_summary({f"insertion.{k}": v for k, v in t.items()}))
                for i, t in enumerate(runs)
            ]

    statistics = report_content._insertion(Stored(), "s")  # type: ignore[arg-type]
    assert statistics is not None
    assert (statistics.runs, statistics.punctured_runs, statistics.completed_runs) == (3, 2, 2)
    assert statistics.done_unpunctured_runs == 1
    assert statistics.final_depth_mean_um == pytest.approx((148 + 0) / 2)
    assert statistics.max_depth_um == pytest.approx(148)


# -- presentation -------------------------------------------------------------------------


def test_a_value_near_its_limit_is_never_printed_as_the_limit() -> None:
    from reports.units import format_length, format_mm

    assert format_length(0.99963e-3, limit_m=1e-3) == "0.9996 mm"
    assert format_mm(0.99963, 1.0) == "0.9996"
    assert format_length(0.9999999e-3, limit_m=1e-3) != format_length(1e-3, limit_m=1e-3)
    assert format_length(0.4e-3, limit_m=1e-3) == "0.400 mm"  # far from it: three decimals


def test_a_worst_value_and_its_margin_share_the_unit_of_their_limit() -> None:
    from reports.render_text import worst_and_margin

    # INSERTION-LATERAL, limit 25 µm; RCM-TRUE, limit 1 mm with 40 µm to spare.
    assert worst_and_margin(20e-6, 5e-6, "m") == ("20.0 µm", "5.0 µm")
    assert worst_and_margin(0.96e-3, 0.04e-3, "m") == ("0.960 mm", "0.040 mm")


def test_scenarios_are_listed_in_the_order_the_campaign_planned_them(tmp_path: Path) -> None:
    from reports.campaign_results import CampaignResults, StoredRun

    labels = [f"paper-pivot-v1[speed_deg_s={speed}]" for speed in (3.0, 6.0, 9.0, 12.0)]
    runs = tuple(
        StoredRun(i, label, 0, i, {}, [], [], 1e-4, None, None, None, None, 1.0, 1.0)
        for i, label in enumerate(labels)
    )
    summary = {"scenarios": {label: {} for label in sorted(labels)}}  # as json sorts them
    assert sorted(labels)[0].endswith("12.0]")  # the order a reader must not see
    assert list(CampaignResults(tmp_path, summary, runs).scenarios) == labels


def test_the_traceability_matrix_names_each_hazard_once(
    campaigns: dict[str, Path], tmp_path: Path
) -> None:
    assert (
        main(["report", str(campaigns["proposed"]), "--format", "md", "--out", str(tmp_path)]) == 0
    )
    markdown = (tmp_path / "report.md").read_text()
    matrix = markdown.split("## Requirements traceability")[1].split("\n## ")[0]
    assert matrix.count("H1 tissue tear at the incision") == 1
    assert matrix.count("| paper-pivot-v1 |") >= 1  # ... though every scenario has its rows


def test_requirements_never_applicable_collapse_into_one_line_each(
    campaigns: dict[str, Path], tmp_path: Path
) -> None:
    """A requirement that applied in no run of a scenario gets no row there (its runs show
    nothing about it), but one line per requirement naming those scenarios."""
    assert (
        main(["report", str(campaigns["proposed"]), "--format", "md,json", "--out", str(tmp_path)])
        == 0
    )
    markdown = (tmp_path / "report.md").read_text()
    matrix = markdown.split("## Requirements traceability")[1].split("\n## ")[0]
    report = json.loads((tmp_path / "report.json").read_text())
    never = {
        (row["requirement"], row["scenario"])
        for row in report["traceability"]
        if row["runs_applicable"] == 0
    }
    assert never, "the paper's pivot never e-stops, so FAULT-ESTOP cannot apply in it"
    for requirement in {r for r, _ in never}:
        lines = [line for line in matrix.splitlines() if line.startswith(f"- `{requirement}`")]
        assert len(lines) == 1
        for r, scenario in never:
            if r == requirement:
                assert scenario in lines[0]
    table_rows = [line for line in matrix.splitlines() if line.startswith("| ")]
    for requirement, scenario in never:
        assert not any(
            f"| {scenario} |" in line and f"`{requirement}`" in line for line in table_rows
        )


def test_a_search_report_shows_its_trajectory_and_no_population_statistics(
    tmp_path: Path,
) -> None:
    out = tmp_path / "search"
    argv = ["search", "encoder-drift-window-v1", "--budget", "8", "--out", str(out), "--quiet"]
    assert main(argv) in (0, 1)
    assert main(["report", str(out), "--out", str(tmp_path / "r")]) == 0
    markdown = (tmp_path / "r" / "report.md").read_text()
    html = (tmp_path / "r" / "report.html").read_text()
    assert "## Worst-case search" in markdown and "Best deviation per generation" in markdown
    for text in (markdown, html):
        assert "Clopper" not in text and "p99" not in text and "Fault coverage" not in text
    report = json.loads((tmp_path / "r" / "report.json").read_text())
    best = report["search"]["best"]
    assert best and best[0]["score"] == max(p["score"] for p in report["search"]["points"])
    assert "<svg" in html.split("Worst-case search")[1]
