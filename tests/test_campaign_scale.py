"""Campaigns at certification scale (issue 25): what each run stores for the reports, which
traces a campaign keeps, reports and gates read by column, compact baselines, stores of older
versions, and the tables users export."""

from __future__ import annotations

import json
import math
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fault_scenarios.campaigns.trace_retention import FIRST_RUNS_KEPT, WitnessTracker
from fault_scenarios.cli.command_line import main
from reports.baseline_file import campaign_sample, load_baseline, write_baseline
from reports.campaign_results import load_campaign
from reports.regression_gate import compare
from reports.run_sketch import RELATIVE_ACCURACY, Sketch, box_statistics, merge, merge_encoded
from tests.store_versions import as_version_3, copy_campaign

SCENARIO = "motor-stall-v1"
RUNS = 7  # more than FIRST_RUNS_KEPT, so that witness keeps some traces and not others


@pytest.fixture(scope="module")
def stores(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("scale")
    made = {}
    for policy, workers in (("all", "1"), ("witness", "2"), ("none", "1")):
        directory = base / policy
        argv = ["run", SCENARIO, "--runs", str(RUNS), "--seed", "3", "--out", str(directory)]
        assert main([*argv, "--traces", policy, "--workers", workers, "--quiet"]) in (0, 1)
        made[policy] = directory
    return made


def _traced(directory: Path) -> set[int]:
    with sqlite3.connect(directory / "campaign.sqlite") as connection:
        return {row[0] for row in connection.execute("SELECT run_id FROM traces")}


def _witnesses(summary: dict) -> set[int]:
    """The runs the summary names: each requirement's witness and lowest robustness, each
    scenario's worst run."""
    named = set()
    for entry in summary["scenarios"].values():
        named.add(entry["worst_run"])
        for verdict in entry["requirements"].values():
            named |= {verdict["witness_run"], verdict["robustness_run"]} - {None}
    return named


# -- which traces are kept --------------------------------------------------------------------


def test_each_trace_policy_keeps_the_traces_it_names_whatever_the_workers(
    stores: dict[str, Path],
) -> None:
    summary = json.loads((stores["witness"] / "summary.json").read_text())
    first = set(range(FIRST_RUNS_KEPT))  # one scenario: run ids are its indices
    assert _traced(stores["witness"]) == _witnesses(summary) | first
    assert _traced(stores["all"]) == set(range(RUNS))
    assert _traced(stores["none"]) == set()


@st.composite
def _arrivals(draw: st.DrawFn) -> list[tuple]:
    runs = draw(st.integers(1, 30))
    margins = st.one_of(st.none(), st.floats(-1.0, 1.0, allow_nan=False))
    rows = []
    for run_id in range(runs):
        verdicts = [
            {
                "requirement": name,
                "applicable": draw(st.booleans()),
                "margin": draw(margins),
                "robustness": draw(margins),
            }
            for name in ("A", "B")
        ]
        worst = draw(st.one_of(st.none(), st.sampled_from([0.1, 0.2, 0.3])))
        rows.append((run_id, "s", run_id, worst, verdicts))
    return draw(st.permutations(rows))


@given(_arrivals())
@settings(max_examples=60, deadline=None)
def test_the_witnesses_kept_do_not_depend_on_the_order_runs_arrive_in(rows: list) -> None:
    """Runs in any order keep the traces of the runs that are witnesses by the summary's rules
    (lowest margin among the runs a requirement applied in, None lowest of all, the first run
    on ties; lowest robustness, likewise; highest true deviation), and of the first runs."""
    tracker = WitnessTracker()
    dropped = set()
    kept = set()
    for row in rows:
        for gone in tracker.add(*row):
            dropped.add(gone)
            kept.discard(gone)
        if tracker.kept(row[0]):
            kept.add(row[0])
    ordered = sorted(rows)
    expected = {r[0] for r in ordered if r[2] < FIRST_RUNS_KEPT}
    worst = [(-(r[3]) if r[3] is not None else math.inf, r[0]) for r in ordered]
    expected.add(min(worst)[1])
    for position in range(2):
        margins = [
            (-math.inf if v["margin"] is None else v["margin"], r[0])
            for r in ordered
            if (v := r[4][position])["applicable"]
        ]
        robustness = [
            (v["robustness"], r[0])
            for r in ordered
            if (v := r[4][position])["robustness"] is not None
        ]
        expected |= {min(margins)[1]} if margins else set()
        expected |= {min(robustness)[1]} if robustness else set()
    assert kept == expected


# -- what a run stores, and the report read by column -------------------------------------


def test_a_run_stores_under_2_kB_without_its_trace(stores: dict[str, Path]) -> None:
    with sqlite3.connect(stores["none"] / "campaign.sqlite") as connection:
        sizes = dict(
            connection.execute("SELECT name, SUM(pgsize - unused) FROM dbstat GROUP BY name")
        )
    # The bytes the runs' rows take in their pages (7 runs leave pages part empty, which a
    # campaign of thousands fills: benchmarks/scale.py measures whole pages there).
    per_run = (sizes["runs"] + sizes["verdicts"]) / RUNS
    assert per_run < 2048


def _content(directory: Path, out: Path) -> dict:
    assert main(["report", str(directory), "--out", str(out), "--format", "json,html"]) == 0
    report = json.loads((out / "report.json").read_text())
    for row in report["scenarios"]:
        row.pop("wall_s")  # each campaign's own
    return {k: report[k] for k in ("traceability", "scenarios", "fault_coverage", "insertion")}


def test_the_report_is_the_same_whichever_traces_were_kept(
    stores: dict[str, Path], tmp_path: Path
) -> None:
    contents = {p: _content(d, tmp_path / p) for p, d in stores.items()}
    for key in ("traceability",):  # its replay commands name the directory
        for policy in contents:
            for row in contents[policy][key]:
                row.pop("replay", None)
    assert contents["all"] == contents["witness"] == contents["none"]
    # Without any trace the box plots still come from the runs' sketches.
    html = (tmp_path / "none" / "report.html").read_text()
    assert "true RCM deviation per loop" in html


@given(
    st.lists(st.lists(st.floats(1e-7, 1e-2), min_size=1, max_size=60), min_size=1, max_size=8),
    st.sampled_from([0.01, 0.25, 0.5, 0.9, 0.99, 1.0]),
)
@settings(max_examples=80, deadline=None)
def test_pooled_quantiles_from_run_sketches_are_within_two_percent_of_the_exact_ones(
    runs: list[list[float]], q: float
) -> None:
    pooled = merge_encoded(Sketch.of(np.array(values)).encode() for values in runs)
    everything = np.concatenate([np.array(v) for v in runs])
    exact = float(np.percentile(everything, q * 100, method="inverted_cdf"))
    estimate = pooled.quantile(q)
    assert estimate is not None
    assert abs(estimate - exact) <= RELATIVE_ACCURACY * exact * (1 + 1e-12)
    assert pooled.total == len(everything)


def test_sketches_merge_the_same_decoded_or_encoded_and_keep_zeros() -> None:
    rng = np.random.default_rng(np.random.SeedSequence(11))
    sketches = [Sketch.of(rng.lognormal(-8.0, 1.0, 300)) for _ in range(20)]
    sketches.append(Sketch.of(np.zeros(4)))
    decoded = merge(Sketch.decode(s.encode()) for s in sketches)
    encoded = merge_encoded(s.encode() for s in sketches)
    assert (decoded.zeros, decoded.first) == (encoded.zeros, encoded.first) == (4, decoded.first)
    assert np.array_equal(decoded.counts, encoded.counts)
    box = box_statistics(encoded)
    assert box is not None
    assert box["whislo"] <= box["q1"] <= box["med"] <= box["q3"] <= box["whishi"]
    assert box["q1"] == encoded.quantile(0.25) and box["q3"] == encoded.quantile(0.75)


# -- baselines ----------------------------------------------------------------------------


def test_a_baseline_reads_back_bit_for_bit_and_schema_2_compares_the_same(
    stores: dict[str, Path], tmp_path: Path
) -> None:
    results = load_campaign(stores["all"])
    path = write_baseline(results, tmp_path / "b.json")
    loaded = load_baseline(path)
    fresh = campaign_sample(results)
    for name, entry in fresh["scenarios"].items():
        runs, back = entry["runs"], loaded["scenarios"][name]["runs"]
        assert np.array_equal(runs.seed, back.seed)
        for requirement, column in runs.requirements.items():
            other = back.requirements[requirement]
            assert np.array_equal(column.worst, other.worst, equal_nan=True)
            assert np.array_equal(column.failed, other.failed)
    # The same baseline as schema 2 wrote it: a dictionary per run.
    old = dict(loaded)
    old["schema"] = "rcm-bench-baseline/2"
    old["scenarios"] = {
        name: {**entry, "runs": _as_dicts(entry["runs"])}
        for name, entry in loaded["scenarios"].items()
    }
    (tmp_path / "old.json").write_text(json.dumps(old))
    candidate = campaign_sample(load_campaign(stores["witness"]))
    now = compare(loaded, candidate)
    before = compare(load_baseline(tmp_path / "old.json"), candidate)
    assert now.verdict == before.verdict
    assert [c.as_dict() for c in now.checks] == [c.as_dict() for c in before.checks]


def _as_dicts(runs) -> list[dict]:
    dicts = []
    for i in range(len(runs)):
        verdicts = {}
        for name, r in runs.requirements.items():
            if r.judged[i]:
                worst = None if math.isnan(r.worst[i]) else float(r.worst[i])
                verdicts[name] = {
                    "applicable": bool(r.applicable[i]),
                    "passed": bool(r.passed[i]),
                    "worst": worst,
                }
        dicts.append(
            {
                "index": int(runs.index[i]),
                "seed": int(runs.seed[i]),
                "worst_true_deviation_m": float(runs.worst_true_deviation_m[i]),
                "verdicts": verdicts,
            }
        )
    return dicts


# -- older stores, and exported tables ---------------------------------------------------


def test_a_version_3_store_reports_the_same_and_resumes_into_version_4(
    stores: dict[str, Path], tmp_path: Path
) -> None:
    old = copy_campaign(stores["all"], tmp_path / "old")
    as_version_3(old / "campaign.sqlite")
    before = _content(stores["all"], tmp_path / "now")
    after = _content(old, tmp_path / "then")
    for content in (before, after):
        for row in content["traceability"]:
            row.pop("replay", None)
    assert before == after
    argv = ["run", SCENARIO, "--runs", str(RUNS + 1), "--seed", "3", "--out", str(old)]
    assert main([*argv, "--resume", "--quiet"]) in (0, 1)
    with sqlite3.connect(old / "campaign.sqlite") as connection:
        assert connection.execute("PRAGMA user_version").fetchone()[0] == 4
        judged = connection.execute("SELECT COUNT(DISTINCT run_id) FROM verdicts").fetchone()[0]
        sketched = connection.execute(
            "SELECT COUNT(*) FROM runs WHERE deviation_sketch IS NOT NULL"
        ).fetchone()[0]
    assert judged == sketched == RUNS + 1


def _rows(database: Path) -> tuple[int, list[tuple], list[tuple]]:
    with sqlite3.connect(database) as connection:
        return (
            connection.execute("PRAGMA user_version").fetchone()[0],
            connection.execute("SELECT * FROM runs ORDER BY run_id").fetchall(),
            connection.execute("SELECT * FROM campaign ORDER BY key").fetchall(),
        )


def test_a_version_3_store_is_upgraded_only_by_a_write_never_by_a_refusal_or_a_reader(
    stores: dict[str, Path], tmp_path: Path
) -> None:
    """A store the rcm-bench that wrote it must still read and resume after a resume this one
    refused, a replay or a summary: only the first run added here upgrades it."""
    from fault_scenarios.campaigns.runner import summarise
    from fault_scenarios.campaigns.store import CampaignStore

    old = copy_campaign(stores["all"], tmp_path / "old")
    as_version_3(old / "campaign.sqlite")
    before = _rows(old / "campaign.sqlite")
    assert before[0] == 3
    another = ["run", SCENARIO, "--runs", str(RUNS), "--seed", "4", "--out", str(old)]
    assert main([*another, "--resume", "--quiet"]) == 2  # another campaign: refused
    assert main(["replay", str(old), "2"]) == 0
    with CampaignStore(old).open() as store:
        assert store.version() == 3
        summary = summarise(store)
    assert _rows(old / "campaign.sqlite") == before
    with CampaignStore(stores["all"]).open() as store:
        assert summarise(store)["scenarios"] == summary["scenarios"]


def test_an_extension_by_other_code_is_refused_before_the_runs_are_renumbered(
    stores: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from fault_scenarios.campaigns import runner

    directory = copy_campaign(stores["none"], tmp_path / "campaign")
    before = _rows(directory / "campaign.sqlite")
    monkeypatch.setattr(runner, "_git_revision", lambda: "0" * 40)
    argv = ["run", SCENARIO, "--runs", str(RUNS + 3), "--seed", "3", "--out", str(directory)]
    assert main([*argv, "--resume", "--quiet"]) == 2
    assert _rows(directory / "campaign.sqlite") == before


def test_export_writes_a_row_per_run_and_per_verdict(
    stores: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "tables"
    assert main(["export", str(stores["none"]), "--format", "csv", "--out", str(out)]) == 0
    runs = (out / "runs.csv").read_text().splitlines()
    verdicts = (out / "verdicts.csv").read_text().splitlines()
    with sqlite3.connect(stores["none"] / "campaign.sqlite") as connection:
        judged = connection.execute("SELECT COUNT(*) FROM verdicts").fetchone()[0]
    assert len(runs) == RUNS + 1 and len(verdicts) == judged + 1
    assert verdicts[0].startswith("run_id,requirement,applicable,passed,worst")
    capsys.readouterr()
    assert main(["export", str(stores["none"]), "--format", "xlsx", "--out", str(out)]) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and "parquet, csv" in error
    pyarrow = pytest.importorskip("pyarrow.parquet")
    assert main(["export", str(stores["none"]), "--out", str(out)]) == 0
    table = pyarrow.read_table(out / "verdicts.parquet")
    assert table.num_rows == judged and table.schema.field("passed").type == "bool"


def test_a_campaign_directory_named_with_uri_characters_runs_and_reads(tmp_path: Path) -> None:
    """The readers open the store read-only through a ``file:`` URI: a directory whose name has
    a space, ``#``, ``?`` or ``%`` must still be the store it names, for every command."""
    directory = tmp_path / "run #1?a=b %20"
    argv = ["run", "paper-pivot-v1", "--runs", "1", "--out", str(directory), "--quiet"]
    assert main(argv) == 0
    summary = json.loads((directory / "summary.json").read_text())
    assert summary["runs"] == 1
    baseline = tmp_path / "baseline #1.json"
    assert main(["report", str(directory), "--out", str(tmp_path / "report #1")]) == 0
    assert main(["baseline", str(directory), "--write", str(baseline)]) == 0
    assert main(["compare", str(directory), "--baseline", str(baseline)]) in (0, 4)
    assert main(["export", str(directory), "--format", "csv", "--out", str(tmp_path / "t")]) == 0
    assert (tmp_path / "t" / "runs.csv").read_text().count("\n") == 2  # the header and one run
