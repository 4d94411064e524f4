"""The regression gate: its tests' p-values against hand-computed ones, its family-wise
false-alarm rate and power measured on synthetic campaigns whose truth is known, and the gate
through the command line on real campaigns."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from fault_scenarios.cli import main
from reports.errors import ReportError
from reports.regression_gate import SCHEMA, GateSettings, compare, render_comparison
from reports.statistics import (
    clopper_pearson_upper,
    failures_increased,
    holm,
    values_increased,
)

JUNIT_XSD = Path(__file__).resolve().parent / "data" / "junit-10.xsd"
"""Jenkins xunit-plugin junit-10.xsd (MIT), copied from ../shared/schemas."""


# -- the statistics, against values computed by hand --------------------------------------


def test_the_clopper_pearson_bound_leaves_five_percent_of_the_binomial_below_it() -> None:
    for failures, runs in ((0, 10), (1, 40), (3, 100), (12, 400)):
        upper = clopper_pearson_upper(failures, runs)
        assert stats.binom.cdf(failures, runs, upper) == pytest.approx(0.05, abs=1e-9)
    assert clopper_pearson_upper(0, 100) == pytest.approx(1.0 - 0.05 ** (1 / 100), rel=1e-9)
    assert clopper_pearson_upper(5, 5) == 1.0


def test_mcnemar_counts_only_the_runs_that_changed() -> None:
    # Five runs now fail that passed, none the other way: p = 0.5 ** 5.
    before = [False] * 5 + [True] * 3 + [False] * 4
    after = [True] * 5 + [True] * 3 + [False] * 4
    result = failures_increased(before, after, paired=True)
    assert result.p_value == pytest.approx(0.5**5)
    assert result.effect == pytest.approx(5 / 12)


def test_fisher_exact_is_the_hypergeometric_tail() -> None:
    # 0 of 10 failed, now 5 of 10: P = C(10,5) C(10,0) / C(20,5) = 252 / 15504.
    result = failures_increased([False] * 10, [True] * 5 + [False] * 5, paired=False)
    assert result.p_value == pytest.approx(252 / 15504)


def test_wilcoxon_with_every_difference_positive_is_one_over_two_to_the_n() -> None:
    before = np.arange(8, dtype=float)
    after = before + np.arange(1, 9) * 0.1
    result = values_increased(before, after, paired=True)
    assert result.p_value == pytest.approx(1 / 2**8)
    assert result.effect == pytest.approx(0.45)


def test_mann_whitney_with_complete_separation_is_one_over_the_arrangements() -> None:
    result = values_increased([1.0, 2, 3, 4, 5], [6.0, 7, 8, 9, 10], paired=False)
    assert result.p_value == pytest.approx(1 / math.comb(10, 5))
    assert result.effect == pytest.approx(5.0)  # Hodges-Lehmann: the median of 25 shifts


def test_an_undetected_fault_ranks_above_every_latency() -> None:
    result = values_increased([0.015] * 6, [math.inf] * 6, paired=True)
    assert result.p_value == pytest.approx(1 / 2**6) and math.isinf(result.effect)


def test_no_difference_at_all_is_no_evidence() -> None:
    assert values_increased([1.0, 2.0], [1.0, 2.0], paired=True).p_value == 1.0
    assert values_increased([3.0] * 4, [3.0] * 4, paired=False).p_value == 1.0
    assert failures_increased([False] * 4, [False] * 4, paired=False).p_value == 1.0


def test_holm_steps_down_until_a_p_value_misses_its_share_of_alpha() -> None:
    # Sorted: 0.01 <= 0.05/3 rejected; 0.03 > 0.05/2 stops.
    assert holm([0.01, 0.04, 0.03], 0.05) == [True, False, False]
    assert holm([0.01, 0.02, 0.04], 0.05) == [True, True, True]


# -- the gate on synthetic campaigns whose truth is known -----------------------------------


def _sample(
    rng: np.random.Generator,
    seed: int,
    runs: int,
    scenarios: int = 4,
    shift_m: float = 0.0,
    failure_rate: float = 0.05,
    extra_failure_rate: float = 0.0,
    risks: tuple[str, ...] = ("RCM-TRUE", "FAULT-ESTOP"),
) -> dict:
    """A campaign sample as :func:`campaign_sample` writes it: per run a deviation (RCM-TRUE,
    limit 1 mm) drawn lognormally, and a detection latency (FAULT-ESTOP) in whole loops. Both
    are declared residual risks unless ``risks`` says otherwise, so that their failures are
    tested statistically (unpaired) rather than decided by the finding rule."""
    names = [f"scenario-{i}" for i in range(scenarios)]
    entries = {}
    for name in names:
        rows = []
        for index in range(runs):
            deviation = float(rng.lognormal(math.log(0.4e-3), 0.3)) + shift_m
            failed = bool(rng.random() < failure_rate + extra_failure_rate)
            latency = 0.015 * int(rng.integers(1, 5))
            rows.append(
                {
                    "index": index,
                    "seed": seed * 100_000 + index,
                    "worst_true_deviation_m": deviation,
                    "verdicts": {
                        "RCM-TRUE": {
                            "applicable": True,
                            "passed": deviation < 1e-3,
                            "worst": deviation,
                        },
                        "FAULT-ESTOP": {
                            "applicable": True,
                            "passed": not failed,
                            "worst": None if failed else latency,
                        },
                    },
                }
            )
        entries[name] = {
            "runs": rows,
            "limits": {"RCM-TRUE": 1e-3, "FAULT-ESTOP": 0.06},
            "residual_risks": sorted(risks),
        }
    return {
        "schema": SCHEMA,
        "campaign": {"seed": seed},
        "configuration": {"scenarios": names, "overrides": {}, "robot": {"fingerprint": "x"}},
        "scenarios": entries,
    }


def test_unchanged_code_raises_false_alarms_at_most_at_the_stated_family_wise_rate() -> None:
    """300 independent pairs of campaigns of one configuration, 4 scenarios x 2 requirements x
    2 tests each: the gate may fail at most alpha of them (plus three binomial standard
    errors of the estimate)."""
    rng = np.random.default_rng(np.random.SeedSequence(20261216))
    repetitions, alpha = 300, 0.05
    alarms = 0
    for repetition in range(repetitions):
        before = _sample(rng, 2 * repetition, 20)
        after = _sample(rng, 2 * repetition + 1, 20)
        comparison = compare(before, after, GateSettings(alpha=alpha, min_effect=0.0))
        assert not comparison.paired
        alarms += bool(comparison.regressions)
    bound = alpha + 3 * math.sqrt(alpha * (1 - alpha) / repetitions)
    assert alarms / repetitions <= bound, f"{alarms} false alarms in {repetitions}"


def test_a_real_degradation_is_found_and_a_negligible_one_tolerated() -> None:
    rng = np.random.default_rng(np.random.SeedSequence(7))
    found = sum(
        bool(
            compare(
                _sample(rng, 2 * i, 40), _sample(rng, 2 * i + 1, 40, shift_m=0.2e-3)
            ).regressions
        )
        for i in range(20)
    )
    assert found >= 18, f"a 0.2 mm shift found in only {found} of 20"
    # The same shift, but the gate is told that less than 40 % of eps, and failure rates up by
    # less than 10 % of runs (the shift pushes about 1 % of runs past eps), do not matter.
    tolerant = GateSettings(min_effect=0.4, min_failure_increase=0.1)
    passed = sum(
        not compare(
            _sample(rng, 2 * i, 40), _sample(rng, 2 * i + 1, 40, shift_m=0.2e-3), tolerant
        ).regressions
        for i in range(20)
    )
    assert passed == 20


def test_a_residual_risk_that_grows_is_a_regression() -> None:
    rng = np.random.default_rng(np.random.SeedSequence(11))
    before = _sample(rng, 0, 60, scenarios=1, failure_rate=0.05)
    after = _sample(rng, 1, 60, scenarios=1, failure_rate=0.05, extra_failure_rate=0.5)
    regressions = compare(before, after).regressions
    # More undetected faults: more failures, and more runs whose latency is unbounded.
    assert {(c.requirement, c.measure) for c in regressions} == {
        ("FAULT-ESTOP", "failures"),
        ("FAULT-ESTOP", "values"),
    }


def test_identical_campaigns_of_twenty_runs_pass_and_of_ten_are_inconclusive() -> None:
    """Paired and unchanged: no test can fire. Twenty pairs detect a new failure in 10 % of
    runs with power 1 - 0.9 ** 20 = 0.88 and reach Holm's alpha / 8 (2 ** -20); ten pairs
    detect it with 1 - 0.9 ** 10 = 0.65 only, so the gate says inconclusive and names the 16
    pairs that reach 80 % (0.9 ** 15 = 0.206, 0.9 ** 16 = 0.185)."""
    for runs, verdict in ((20, "pass"), (10, "inconclusive")):
        sample = _sample(np.random.default_rng(np.random.SeedSequence(3)), 0, runs)
        comparison = compare(sample, json.loads(json.dumps(sample)))
        assert comparison.paired and not comparison.regressions
        assert all(c.result.p_value == 1.0 for c in comparison.checks)
        assert comparison.verdict == verdict
        assert comparison.runs_needed == (0 if runs == 20 else 16)
    assert "run at least 16 pairs (the same --seed) per scenario" in render_comparison(comparison)


def _pairs(runs: int, candidate_deviation_m: float, risks: tuple[str, ...] = ()) -> tuple:
    """Two one-scenario campaigns of the same seeds: the baseline's deviations 2.5 um, the
    candidate's ``candidate_deviation_m`` in every run (RCM-TRUE fails past 1 mm)."""

    def sample(deviation: float) -> dict:
        runs_ = [
            {
                "index": i,
                "seed": 100 + i,
                "worst_true_deviation_m": deviation,
                "verdicts": {
                    "RCM-TRUE": {"applicable": True, "passed": deviation < 1e-3, "worst": deviation}
                },
            }
            for i in range(runs)
        ]
        return {
            "schema": SCHEMA,
            "campaign": {"seed": 8},
            "configuration": {"scenarios": ["pivot"], "overrides": {}, "robot": {}},
            "scenarios": {
                "pivot": {
                    "runs": runs_,
                    "limits": {"RCM-TRUE": 1e-3},
                    "residual_risks": list(risks),
                }
            },
        }

    return sample(2.5e-6), sample(candidate_deviation_m)


def test_a_requirement_broken_in_four_of_four_pairs_fails_the_gate_whatever_the_p_values() -> None:
    """The issue's case: 6.8 mm against 2.5 um in 4 pairs. No test can reach alpha = 0.05
    (exact McNemar's and Wilcoxon's smallest p are 1/16), but RCM-TRUE broken in the
    candidate is a finding."""
    baseline, candidate = _pairs(4, 6.8e-3)
    comparison = compare(baseline, candidate)
    assert comparison.verdict == "regression"
    failures = next(c for c in comparison.checks if c.measure == "failures")
    values = next(c for c in comparison.checks if c.measure == "values")
    assert failures.result.p_value == pytest.approx(1 / 16) and failures.regression
    assert "fails in 4 of 4 runs" in failures.finding and "no declared residual risk" in (
        failures.finding
    )
    assert values.result.p_value == pytest.approx(1 / 16) and not values.attainable
    assert not values.significant
    # Declared a residual risk on both sides, it still fails on seeds its baseline twin held.
    baseline, candidate = _pairs(4, 6.8e-3, risks=("RCM-TRUE",))
    risky = compare(baseline, candidate)
    assert risky.verdict == "regression"
    assert "whose twin of the same seed passed it" in risky.regressions[0].finding


def test_a_requirement_only_the_candidate_judges_is_a_finding_when_it_fails() -> None:
    baseline, candidate = _pairs(20, 2.5e-6)
    for run in candidate["scenarios"]["pivot"]["runs"][:2]:
        run["verdicts"]["DEPTH-LIMIT"] = {"applicable": True, "passed": False, "worst": 2e-3}
    comparison = compare(baseline, candidate)
    assert comparison.verdict == "regression"
    (finding,) = comparison.regressions
    assert finding.requirement == "DEPTH-LIMIT" and "the baseline did not judge it" in (
        finding.finding
    )
    assert "fails in 2 of 20 runs (runs 0, 1)" in finding.finding


def test_four_unchanged_pairs_are_inconclusive_never_a_pass() -> None:
    baseline, candidate = _pairs(4, 2.5e-6)
    comparison = compare(baseline, candidate)
    assert comparison.verdict == "inconclusive" and not comparison.regressions
    values = next(c for c in comparison.checks if c.measure == "values")
    # 2 ** -4 > 0.05: unattainable; 2 ** -5 = 0.031 is the first that reaches alpha / 1.
    assert not values.attainable and values.runs_needed == 5
    assert comparison.runs_needed == 16
    assert "inconclusive" in render_comparison(comparison).splitlines()[-1]


def test_the_runs_a_values_test_needs_count_the_runs_its_requirement_applies_in() -> None:
    """RCM-TRUE applicable in 4 of 20 pairs (as ESTOP-STOPS is in runs that e-stop): the
    values test has 4 pairs, which cannot reach alpha (2 ** -4); 5 would (2 ** -5 = 0.031).
    At 4 in 20, 5 applicable pairs take 5 x 20 / 4 = 25 runs, and the verdict says 25, not
    the 5 that the same 20 runs already exceed."""
    baseline, candidate = _pairs(20, 2.5e-6)
    for sample in (baseline, candidate):
        for run in sample["scenarios"]["pivot"]["runs"][4:]:
            run["verdicts"]["RCM-TRUE"] = {"applicable": False, "passed": True, "worst": None}
    comparison = compare(baseline, candidate)
    values = next(c for c in comparison.checks if c.measure == "values")
    assert values.result.samples == "4 pairs" and not values.attainable
    assert values.runs_needed == 25
    assert comparison.verdict == "inconclusive"
    assert "run at least 25 pairs" in render_comparison(comparison).splitlines()[-1]


def test_a_zero_minimum_failure_increase_is_inconclusive_at_any_size() -> None:
    baseline, candidate = _pairs(200, 2.5e-6)
    comparison = compare(baseline, candidate, GateSettings(min_failure_increase=0.0))
    assert comparison.verdict == "inconclusive"
    assert "no finite campaign" in render_comparison(comparison)


@pytest.mark.parametrize(
    ("shift_m", "margin", "min_effect", "verdict"),
    [
        (0.0, 0.01, 0.01, "pass"),  # unchanged: every difference 10 um under the margin
        (5e-6, 0.01, 0.01, "pass"),  # worse by 5 um, shown within 10 um
        (25e-6, 0.02, 0.05, "inconclusive"),  # worse by 25 um: not within 20 um, not > 50 um
        (25e-6, 0.02, 0.01, "regression"),  # ... and beyond a 10 um minimum effect
    ],
)
def test_non_inferiority_passes_only_what_is_shown_within_the_margin(
    shift_m: float, margin: float, min_effect: float, verdict: str
) -> None:
    """30 pairs: a new failure in 10 % of runs would show with probability 1 - 0.9 ** 30, so
    none is evidence at p = 0.9 ** 30 = 0.042 <= 0.05; each values difference is the shift."""
    baseline, candidate = _pairs(30, 2.5e-6 + shift_m)
    settings = GateSettings(non_inferiority=margin, min_effect=min_effect)
    comparison = compare(baseline, candidate, settings)
    assert comparison.verdict == verdict
    failures = next(c for c in comparison.checks if c.measure == "failures")
    assert failures.non_inferiority is not None
    assert failures.non_inferiority.p_value == pytest.approx(0.9**30)
    values = next(c for c in comparison.checks if c.measure == "values")
    assert values.shown_within == (shift_m < margin * 1e-3)


def test_non_inferiority_of_failures_needs_twenty_nine_clean_pairs() -> None:
    """0.9 ** 28 = 0.052 > 0.05 >= 0.9 ** 29 = 0.047."""
    for runs, verdict in ((28, "inconclusive"), (29, "pass")):
        baseline, candidate = _pairs(runs, 2.5e-6)
        comparison = compare(baseline, candidate, GateSettings(non_inferiority=0.01))
        assert comparison.verdict == verdict, runs
    baseline, candidate = _pairs(28, 2.5e-6)
    assert compare(baseline, candidate, GateSettings(non_inferiority=0.01)).runs_needed == 29


def test_paired_runs_find_a_small_change_that_unpaired_noise_hides() -> None:
    """A 30 um increase in every run: invisible beside the run-to-run spread of 120 um when
    the campaigns are independent, certain when they share seeds."""
    rng = np.random.default_rng(np.random.SeedSequence(5))
    before = _sample(rng, 0, 40, scenarios=1)
    after = json.loads(json.dumps(before))
    for run in after["scenarios"]["scenario-0"]["runs"]:
        run["verdicts"]["RCM-TRUE"]["worst"] += 30e-6
    paired = compare(before, after)
    assert paired.paired and [c.requirement for c in paired.regressions] == ["RCM-TRUE"]
    independent = _sample(np.random.default_rng(np.random.SeedSequence(6)), 1, 40, scenarios=1)
    for run in independent["scenarios"]["scenario-0"]["runs"]:
        run["verdicts"]["RCM-TRUE"]["worst"] += 30e-6
    assert not compare(before, independent).paired


def test_campaigns_of_other_overrides_are_refused_unless_asked() -> None:
    rng = np.random.default_rng(np.random.SeedSequence(1))
    before, after = _sample(rng, 0, 5), _sample(rng, 1, 5)
    after["configuration"]["overrides"] = {"method": "reference"}
    with pytest.raises(ReportError, match=r"overrides differ.*--allow-different"):
        compare(before, after)
    allowed = compare(before, after, GateSettings(allow_different=True))
    assert allowed.differences and "overrides differ" in allowed.differences[0]
    after["configuration"]["robot"] = {"fingerprint": "other"}
    with pytest.raises(ReportError, match="robots differ"):
        compare(before, after)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("alpha", 0.0),
        ("alpha", 1.0),
        ("min_effect", -0.1),
        ("min_failure_increase", 2.0),
        ("power", 1.0),
        ("non_inferiority", 0.0),
    ],
)
def test_gate_settings_name_the_field_out_of_range(field: str, value: float) -> None:
    with pytest.raises(ReportError, match=field.replace("_", "-")):
        GateSettings(**{field: value})


# -- through the command line ---------------------------------------------------------------


@pytest.fixture(scope="module")
def pivots(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The paper's pivot, 10 runs each: proposed at seeds 0 and 1, reference at seed 0."""
    root = tmp_path_factory.mktemp("pivots")
    out = {}
    for name, extra in (
        ("proposed", ["--seed", "0"]),
        ("proposed-seed1", ["--seed", "1"]),
        ("reference", ["--seed", "0", "--set", "method=reference"]),
    ):
        out[name] = root / name
        code = main(
            ["run", "paper-pivot-v1", "--runs", "10", "--out", str(out[name]), "--quiet", *extra]
        )
        assert code in (0, 1)
    return out


def _validate_junit(path: Path) -> None:
    junitparser = pytest.importorskip("junitparser")
    xmlschema = pytest.importorskip("xmlschema")
    xmlschema.XMLSchema(str(JUNIT_XSD)).validate(str(path))
    parsed = junitparser.JUnitXml.fromfile(str(path))
    suites = list(parsed)
    assert suites
    for suite in suites:
        names = {p.name for p in suite.properties()}
        assert {"seed", "config_hash", "git_revision"} <= names
        assert suite.time is not None
        assert all(case.time is not None for case in suite)


def test_the_gate_flags_the_reference_method_paired_and_passes_unchanged_code(
    pivots: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    baseline = tmp_path / "baseline.json"
    assert main(["baseline", str(pivots["proposed"]), "--write", str(baseline)]) == 0
    stored = json.loads(baseline.read_text())
    assert stored["schema"] == SCHEMA
    assert stored["scenarios"]["paper-pivot-v1"]["runs"]["count"] == 10
    capsys.readouterr()
    # Unchanged code, another seed: unpaired, no regression, but 10 runs detect a new failure
    # in 10 % of runs with power 1 - 0.9 ** 10 = 0.65 only: inconclusive, exit 4, naming 16.
    undecided = tmp_path / "undecided.xml"
    unpaired = ["compare", str(pivots["proposed-seed1"]), "--baseline", str(baseline)]
    assert main([*unpaired, "--junit", str(undecided)]) == 4
    table = capsys.readouterr().out
    assert "unpaired" in table and "run at least 16 runs in each campaign per scenario" in table
    # In JUnit an inconclusive check is an error, never a pass (nor a regression's failure).
    _validate_junit(undecided)
    junitparser = pytest.importorskip("junitparser")
    results = [
        result
        for suite in junitparser.JUnitXml.fromfile(str(undecided))
        for case in suite
        for result in case.result
    ]
    assert results and all(isinstance(r, junitparser.Error) for r in results)
    assert all(r.type == "Inconclusive" and "needs 16 runs" in r.message for r in results)
    # Another method is another configuration: refused, one line, exit 2 ...
    assert main(["compare", str(pivots["reference"]), "--baseline", str(baseline)]) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and "--allow-different" in error
    # ... and flagged when asked for, paired (same seed), with its statistics.
    junit = tmp_path / "gate.xml"
    argv = [
        "compare",
        str(pivots["reference"]),
        "--baseline",
        str(baseline),
        "--allow-different",
        "--junit",
        str(junit),
    ]
    assert main(argv) == 1
    table = capsys.readouterr().out
    assert "paired: failures by the finding rule" in table and "REGRESSION" in table
    assert main([*argv, "--json"]) == 1
    result = json.loads(capsys.readouterr().out)
    assert result["verdict"] == "regression"
    flagged = {(c["requirement"], c["measure"]) for c in result["checks"] if c["regression"]}
    assert ("RCM-TRUE", "failures") in flagged
    rcm = next(
        c for c in result["checks"] if (c["requirement"], c["measure"]) == ("RCM-TRUE", "failures")
    )
    assert rcm["decided_by"] == "finding rule" and "no declared residual risk" in rcm["finding"]
    _validate_junit(junit)


@pytest.mark.parametrize(
    ("option", "value", "named"),
    [
        ("--non-inferiority", "abc", "--non-inferiority: must be like 5% or 0.05"),
        ("--non-inferiority", "0", "--non-inferiority: must be in (0, 10]"),
        ("--min-failure-increase", "150%", "--min-failure-increase: must be in [0, 1]"),
    ],
)
def test_a_bad_gate_option_is_one_line_naming_it(
    pivots: dict[str, Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    option: str,
    value: str,
    named: str,
) -> None:
    baseline = tmp_path / "baseline.json"
    assert main(["baseline", str(pivots["proposed"]), "--write", str(baseline)]) == 0
    capsys.readouterr()
    argv = ["compare", str(pivots["proposed"]), "--baseline", str(baseline), option, value]
    assert main(argv) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and named in error and "Traceback" not in error


def test_an_older_baseline_is_refused_with_how_to_write_it_again(
    pivots: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    old = tmp_path / "old.json"
    old.write_text(json.dumps({"schema": "rcm-bench-baseline/1", "scenarios": {}}))
    assert main(["compare", str(pivots["proposed"]), "--baseline", str(old)]) == 2
    assert "rcm-bench baseline DIR --write FILE" in capsys.readouterr().err


def test_the_report_junit_validates_and_carries_the_campaign_identity(
    pivots: dict[str, Path], tmp_path: Path
) -> None:
    assert (
        main(["report", str(pivots["reference"]), "--format", "junit", "--out", str(tmp_path)]) == 0
    )
    _validate_junit(tmp_path / "report.junit.xml")


def test_the_overrides_appear_in_the_summary_the_table_and_every_report(
    pivots: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    directory = pivots["reference"]
    summary = json.loads((directory / "summary.json").read_text())
    assert summary["configuration"]["overrides"] == {"method": "reference"}
    assert summary["configuration"]["scenarios"]["paper-pivot-v1"]["overridden"] == ["method"]
    out = tmp_path / "again"
    main(
        [
            "run",
            "paper-pivot-v1",
            "--runs",
            "1",
            "--out",
            str(out),
            "--quiet",
            "--set",
            "method=reference",
        ]
    )
    assert "overrides (--set): method=reference" in capsys.readouterr().out
    assert main(["report", str(directory), "--out", str(tmp_path)]) == 0
    for name in ("report.md", "report.html", "report.json", "report.junit.xml"):
        assert "method=reference" in (tmp_path / name).read_text(), name
    markdown = (tmp_path / "report.md").read_text()
    assert (
        "| paper-pivot-v1 | reference | 1 mm | 0.8 | 12 °/s | 1 mm/s | OFF | OFF | method |"
        in markdown
    )
    assert "rcm-bench run paper-pivot-v1 --runs 10 --seed 0 --set method=reference" in markdown
    assert "`safety_core.deviation.kappa` | 0.8" in markdown
