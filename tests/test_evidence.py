"""Every verdict states its evidence: the exact interval, the one-sided bound in words, targets
shown, not shown or exceeded, and ``rcm-bench plan``'s campaign sizes.

Expected values come from the binomial model and the issue's figures (2,995 failure-free runs
show 1e-3 at 95 %; no failure in 56 runs: P <= 5.2 %; 0 of 8: 0.312), never from the code.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy import stats

from fault_scenarios.cli import main
from fault_scenarios.scenarios.scenario_file import parse_scenario
from reports.evidence import EXCEEDED, NOT_SHOWN, SHOWN, evidence_of, percent
from reports.statistics import clopper_pearson_interval, clopper_pearson_upper, runs_to_show
from safety_core.validation import ConfigError

DATA = Path(__file__).parent / "data"


def test_the_issue_figures() -> None:
    assert runs_to_show(1e-3, 0.95) == 2995
    assert evidence_of(0, 56).statement == "no failure in 56 runs: P ≤ 5.21 % at 95 %"
    assert math.isclose(evidence_of(0, 8).upper, 1 - 0.05 ** (1 / 8), rel_tol=1e-9)  # 0.312


@given(
    target=st.floats(1e-7, 0.5),
    confidence=st.floats(0.5, 0.9999),
    failures=st.integers(0, 20),
)
def test_runs_to_show_is_the_fewest_runs_whose_bound_reaches_the_target(
    target: float, confidence: float, failures: int
) -> None:
    runs = runs_to_show(target, confidence, failures)
    assert clopper_pearson_upper(failures, runs, confidence) <= target
    assert clopper_pearson_upper(failures, runs - 1, confidence) > target
    if failures == 0:  # the closed form: (1 - P)^n <= 1 - C
        closed = math.log(1 - confidence) / math.log(1 - target)
        assert abs(runs - math.ceil(closed)) <= 1


@pytest.mark.parametrize("runs", [1, 7, 20, 60])
@pytest.mark.parametrize("probability", [0.001, 0.02, 0.1, 0.35, 0.5, 0.8])
def test_the_exact_interval_covers_the_probability_at_least_its_confidence(
    runs: int, probability: float
) -> None:
    """The Clopper-Pearson guarantee, summed exactly over every outcome k of n runs."""
    covered = 0.0
    for failures in range(runs + 1):
        low, high = clopper_pearson_interval(failures, runs, 0.95)
        if low <= probability <= high:
            covered += float(stats.binom.pmf(failures, runs, probability))
    assert covered >= 0.95 - 1e-12


def test_a_target_is_shown_not_shown_or_exceeded_as_the_bounds_say() -> None:
    assert evidence_of(0, 2995, 0.95, 1e-3).target_verdict == SHOWN
    short = evidence_of(0, 2994, 0.95, 1e-3)
    assert short.target_verdict == NOT_SHOWN and short.more_runs == 1
    assert "1 more failure-free run would show it" in short.statement
    # 10 failures in 100 runs: P >= 5.4 % at 95 %, far above 1e-3.
    exceeded = evidence_of(10, 100, 0.95, 1e-3)
    assert exceeded.target_verdict == EXCEEDED
    assert exceeded.lower > 0.05
    # One failure in 100 runs cannot refute 1e-2 (P >= 0.05 %) nor show it (P <= 4.7 %).
    open_question = evidence_of(1, 100, 0.95, 1e-2)
    assert open_question.target_verdict == NOT_SHOWN
    assert open_question.more_runs == runs_to_show(1e-2, 0.95, 1) - 100


def _scenario(requirements: dict) -> dict:
    return {"id": "targets-v1", "requirements": requirements}


def test_a_scenario_file_declares_targets_for_requirements_it_checks() -> None:
    scenario = parse_scenario(
        _scenario({"target": {"RCM-TRUE": 1e-3}, "confidence": 0.99}), "targets.toml"
    )
    assert scenario.targets == {"RCM-TRUE": 1e-3} and scenario.confidence == 0.99


@pytest.mark.parametrize(
    ("requirements", "field"),
    [
        ({"target": {"DEPTH-LIMIT": 1e-3}}, "requirements.target.DEPTH-LIMIT"),
        ({"target": {"RCM-TRUE": 1.5}}, "requirements.target.RCM-TRUE"),
        ({"target": {"RCM-TRUE": "often"}}, "requirements.target.RCM-TRUE"),
        ({"target": 1e-3}, "requirements.target"),
        ({"confidence": 0.2}, "requirements.confidence"),
        ({"confident": 0.9}, "requirements.confident"),
    ],
)
def test_a_bad_target_is_one_error_naming_its_field(requirements: dict, field: str) -> None:
    with pytest.raises(ConfigError) as error:
        parse_scenario(_scenario(requirements), "targets.toml")
    assert field in str(error.value) and "targets.toml" in str(error.value)


def _summary(directory: Path) -> dict:
    return json.loads((directory / "summary.json").read_text(encoding="utf-8"))


def test_a_campaign_exits_4_until_its_target_is_shown_then_0(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """0 of 2 runs show P <= 77.7 % only: a 50 % target needs 5 failure-free runs, so the
    campaign is inconclusive (exit 4) and says 3 more; resumed to 5 runs it is shown."""
    out = tmp_path / "pivot"
    argv = ["run", "paper-pivot-v1", "--runs", "2", "--out", str(out), "-q"]
    assert main([*argv, "--target", "RCM-TRUE=0.5"]) == 4
    printed = capsys.readouterr().out
    assert "target 50 % not shown: 3 more failure-free runs would show it" in printed
    evidence = _summary(out)["scenarios"]["paper-pivot-v1"]["requirements"]["RCM-TRUE"]["evidence"]
    assert evidence["target_verdict"] == NOT_SHOWN and evidence["more_runs"] == 3
    assert _summary(out)["outcome"] == "inconclusive"
    argv[3] = "5"
    assert main([*argv, "--resume", "--target", "RCM-TRUE=0.5"]) == 0
    assert _summary(out)["outcome"] == "pass"
    # The stored claim stays when a later resume names none; a report reads it.
    assert main(["report", str(out), "--format", "json", "--out", str(tmp_path / "r")]) == 0
    report = json.loads((tmp_path / "r" / "report.json").read_text(encoding="utf-8"))
    assert "1 of 1 target(s) shown" in report["headline"]
    assert "P ≤ 45.1 % at 95 %" in report["headline"]  # 1 - 0.05 ** (1 / 5)


def test_a_target_the_runs_refute_fails_the_campaign(tmp_path: Path) -> None:
    """The reference method fails RCM-TRUE in every run at 12 deg/s (the issue): 2 of 2 show
    P >= 22 % at 95 %, so a 1 % target is exceeded: exit 1."""
    out = tmp_path / "reference"
    argv = ["run", "paper-pivot-v1", "--runs", "2", "--out", str(out), "-q", "--set"]
    argv += ["method=reference", "--set", "speed_deg_s=12", "--target", "RCM-TRUE=1e-2"]
    assert main(argv) == 1
    evidence = _summary(out)["scenarios"]["paper-pivot-v1"]["requirements"]["RCM-TRUE"]["evidence"]
    assert evidence["failures"] == 2 and evidence["target_verdict"] == EXCEEDED
    assert math.isclose(evidence["lower"], 0.05**0.5, rel_tol=1e-9)


@pytest.mark.parametrize(
    "argv",
    [
        ["--target", "RCM-TRUE=2"],
        ["--target", "NO-SUCH=1e-3"],
        ["--target", "often"],
        ["--confidence", "0.1"],
        ["--target", "1e-3", "--target", "1e-4"],
    ],
)
def test_a_bad_target_option_is_exit_2_and_writes_nothing(
    argv: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "never"
    assert main(["run", "paper-pivot-v1", "--runs", "1", "--out", str(out), *argv]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and ("--target" in error[0] or "--confidence" in error[0])
    assert not out.exists()


def test_plan_gives_the_runs_a_target_needs(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plan", "--target", "1e-3", "--confidence", "0.95", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["runs"] == 2995
    # With one failure allowed: the Poisson approximation chi2(0.95, 4) / 2 / P = 4,744.
    assert main(["plan", "--target", "0.1%", "--failures", "1", "--json"]) == 0
    runs = json.loads(capsys.readouterr().out)["runs"]
    assert abs(runs - stats.chi2.ppf(0.95, 4) / 2 / 1e-3) < 5
    assert main(["plan", "--runs", "56"]) == 0
    assert "P ≤ 5.21 % at 95 %" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv",
    [[], ["--target", "0"], ["--target", "1e-3", "--confidence", "1.5"], ["--runs", "0"]],
)
def test_plan_refuses_what_is_no_claim(argv: list[str], capsys: pytest.CaptureFixture) -> None:
    assert main(["plan", *argv]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def _printed(text: str) -> float:
    return float(text[:-2]) / 100.0 if text.endswith(" %") else float(text)


@given(st.floats(1e-12, 1.0, exclude_max=True))
def test_a_printed_bound_never_says_more_than_the_bound(probability: float) -> None:
    """Rounded outwards, up to the 1e-12 relative nudge that keeps a decimal such as 2.5e-6,
    stored a few ulps off, from printing as 2.51e-6."""
    assert _printed(percent(probability, "up")) >= probability * (1 - 1e-12)
    assert _printed(percent(probability, "down")) <= probability * (1 + 1e-12)


def test_a_failure_fails_the_campaign_whatever_its_target(tmp_path: Path) -> None:
    """RCM-TRUE fails in 2 of 2 runs of the reference method: a 50 % target is neither shown
    nor exceeded by 2 runs, but a broken safety requirement is a finding, so exit 1, not 4."""
    out = tmp_path / "reference"
    argv = ["run", "paper-pivot-v1", "--runs", "2", "--out", str(out), "-q", "--set"]
    assert main([*argv, "method=reference", "--set", "speed_deg_s=12", "--target", "0.5"]) == 1
    entry = _summary(out)["scenarios"]["paper-pivot-v1"]["requirements"]["RCM-TRUE"]
    assert entry["evidence"]["target_verdict"] == NOT_SHOWN and entry["outcome"] == "fail"


def test_targets_never_applicable_are_judged_only_when_named(tmp_path: Path) -> None:
    """FAULT-ESTOP cannot apply in the paper's fault-free pivot: a bare --target leaves it
    unjudged (the report lists it as never applicable), a target named for it cannot be shown
    by these runs (exit 4), and the report keeps its row and says why."""
    out = tmp_path / "pivot"
    argv = ["run", "paper-pivot-v1", "--runs", "2", "--out", str(out), "-q"]
    assert main([*argv, "--target", "0.9"]) == 0  # RCM-TRUE: P <= 77.7 % shows 90 %
    entry = _summary(out)["scenarios"]["paper-pivot-v1"]["requirements"]["FAULT-ESTOP"]
    assert entry["runs_applicable"] == 0 and entry["evidence"]["target"] is None
    assert main([*argv, "--resume", "--target", "FAULT-ESTOP=0.9"]) == 4
    assert main(["report", str(out), "--format", "json,md", "--out", str(tmp_path / "r")]) == 0
    report = json.loads((tmp_path / "r" / "report.json").read_text(encoding="utf-8"))
    assert "FAULT-ESTOP cannot be shown: it applied in no run" in report["headline"]
    markdown = (tmp_path / "r" / "report.md").read_text(encoding="utf-8")
    assert "**target not shown** | 0 / 0" in markdown


def test_a_resume_keeps_what_it_does_not_name(tmp_path: Path) -> None:
    """A resume naming only a confidence keeps the stored targets, and one naming only a
    target keeps the stored confidence."""
    out = tmp_path / "pivot"
    argv = ["run", "paper-pivot-v1", "--runs", "2", "--out", str(out), "-q"]
    assert main([*argv, "--target", "RCM-TRUE=0.5", "--confidence", "0.9"]) == 4
    assert main([*argv, "--resume", "--confidence", "0.6"]) == 0  # 0 of 2: P <= 36.8 % at 60 %
    assert _summary(out)["claims"] == {"targets": {"RCM-TRUE": 0.5}, "confidence": 0.6}
    assert main([*argv, "--resume", "--target", "RCM-TRUE=0.2"]) == 4
    assert _summary(out)["claims"] == {"targets": {"RCM-TRUE": 0.2}, "confidence": 0.6}


def test_a_target_no_scenario_checks_is_bad_input(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "never"
    argv = ["run", "paper-pivot-v1", "--runs", "1", "--out", str(out), "--target"]
    assert main([*argv, "DEPTH-LIMIT=1e-3"]) == 2
    assert "DEPTH-LIMIT is checked by no scenario" in capsys.readouterr().err
    assert not out.exists()


def test_claims_at_different_confidences_each_say_their_own(tmp_path: Path) -> None:
    """A scenario file claiming 99 % beside a scenario at the default 95 %: each bound states
    its confidence, and the headline names both levels."""
    path = tmp_path / "confident.toml"
    path.write_text(
        'id = "confident-pivot-v1"\n[requirements]\ncheck = ["RCM-TRUE"]\nconfidence = 0.99\n',
        encoding="utf-8",
    )
    out = tmp_path / "mixed"
    argv = ["run", str(path), "paper-pivot-v1", "--runs", "2", "--out", str(out), "-q"]
    assert main(argv) == 0
    scenarios = _summary(out)["scenarios"]
    levels = {
        key: entry["requirements"]["RCM-TRUE"]["evidence"]["confidence"]
        for key, entry in scenarios.items()
    }
    assert levels == {"confident-pivot-v1": 0.99, "paper-pivot-v1": 0.95}
    assert (
        "P ≤ 90 % at 99 %"
        in scenarios["confident-pivot-v1"]["requirements"]["RCM-TRUE"]["evidence"]["statement"]
    )  # 1 - 0.01 ** (1 / 2)
    assert main(["report", str(out), "--format", "json", "--out", str(tmp_path / "r")]) == 0
    report = json.loads((tmp_path / "r" / "report.json").read_text(encoding="utf-8"))
    assert "Shown at 95 % and 99 %" in report["headline"]


def test_plan_gives_the_pairs_the_gate_needs(capsys: pytest.CaptureFixture[str]) -> None:
    """By the gate's finding rule a 10 % new-failure rate is seen in n pairs with probability
    1 - 0.9^n: 80 % first at n = 16 (0.9^15 = 0.206, 0.9^16 = 0.185); showing non-inferiority
    within 10 % takes 0.9^n <= 0.05: 29 pairs."""
    assert main(["plan", "--effect", "10%", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["pairs"] == 16
    assert main(["plan", "--non-inferiority", "10%", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["non_inferiority_pairs"] == 29
    # Values without scatter: the exact signed-rank test first reaches 0.05 / 18 at 2^-9.
    argv = ["plan", "--effect", "1", "--measure", "values", "--spread", "0", "--json"]
    assert main([*argv, "--family-size", "18"]) == 0
    assert json.loads(capsys.readouterr().out)["pairs"] == 9
    assert main(["plan", "--effect", "0"]) == 2
    assert main(["plan", "--effect", "1", "--measure", "values"]) == 2  # needs --spread
