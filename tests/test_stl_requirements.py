"""Requirements in STL: the built-ins' formulas agree with their Python checks, a scenario
file's own formulas are validated, checked, reported and searched."""

from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path

import numpy as np
import pytest

from fault_scenarios.campaigns.campaign import RunSpec, execute_run, resolve_scenario, run_seed
from fault_scenarios.cli import main
from fault_scenarios.scenarios.registry import scenario_ids
from fault_scenarios.scenarios.requirements import REQUIREMENTS
from fault_scenarios.scenarios.run_signals import SIGNALS, run_signals
from fault_scenarios.scenarios.stl_requirements import (
    BUILTIN_FORMULAS,
    check_formula,
    passes,
    robustness,
)
from safety_core.safety_states import Mode
from safety_core.validation import ConfigError

EPS_M = 1.0e-3
"""SPEC: the RCM tolerance eps, 1 mm."""
MARGIN_IS_ROBUSTNESS = tuple(r for r in REQUIREMENTS if r != "VMAX-RESET")
"""Requirements whose formula's robustness is, where it applied, the Python check's margin
(limit minus worst) whenever that margin is below the indicators' 0.5: all but VMAX-RESET, whose
check counts loops of delay and whose formula measures the Vmax drop."""


def test_every_builtin_requirement_has_a_formula_over_known_signals() -> None:
    assert set(BUILTIN_FORMULAS) == set(REQUIREMENTS)
    for requirement in BUILTIN_FORMULAS.values():
        assert check_formula(requirement.formula, "formula") == requirement.formula


@pytest.fixture(scope="module")
def catalogue_runs() -> list[tuple[str, object]]:
    """One run of every scenario of the catalogue, at a seed no test or default uses."""
    logging.disable(logging.WARNING)
    try:
        records = []
        for key in scenario_ids():
            ref = resolve_scenario(key, {})
            records.append((key, execute_run(RunSpec(0, ref, 0, run_seed(8086, key, 0), None))))
        return records
    finally:
        logging.disable(logging.NOTSET)


def test_the_formulas_and_the_python_checks_agree_on_the_whole_catalogue(
    catalogue_runs: list[tuple[str, object]],
) -> None:
    judged = 0
    for key, record in catalogue_runs:
        for verdict in record.verdicts:  # type: ignore[attr-defined]
            assert verdict["stl_passed"] == verdict["passed"], (key, verdict)
            judged += 1
            margin, value = verdict["margin"], verdict["robustness"]
            if (
                verdict["requirement"] in MARGIN_IS_ROBUSTNESS
                and verdict["applicable"]
                and margin is not None
                and abs(margin) < 0.5
            ):
                assert value == pytest.approx(margin, abs=1e-12), (key, verdict)
    assert judged >= 5 * 30, "every closed-loop scenario judged"
    failed = [v for _, r in catalogue_runs for v in r.verdicts if not v["passed"]]  # type: ignore[attr-defined]
    assert failed, "the catalogue's residual risks give failing verdicts to agree on too"


def test_rcm_true_robustness_is_eps_minus_the_worst_true_deviation_in_rcm_mode() -> None:
    ref = resolve_scenario("eye-jerk-v1", {})
    record, result = execute_run(RunSpec(0, ref, 0, 12, {"0.magnitude_m": 1.8e-3}), True)
    trace = result.trace
    in_rcm = np.array([m == Mode.RCM.value for m in trace.mode])
    expected = EPS_M - float(trace.true_deviation_m[in_rcm].max())
    signals = run_signals(result, result.spec.supervisor)
    assert set(signals) == set(SIGNALS)
    value = robustness(BUILTIN_FORMULAS["RCM-TRUE"].formula, signals)
    assert value == pytest.approx(expected, abs=1e-12)
    assert value < 0.0, "a 1.8 mm jerk takes the needle beyond eps"
    verdict = next(v for v in record.verdicts if v["requirement"] == "RCM-TRUE")
    assert verdict["robustness"] == pytest.approx(expected, abs=1e-12)
    assert verdict["passed"] is False and verdict["stl_passed"] is False


def test_zero_robustness_passes_only_a_non_strict_limit() -> None:
    assert passes(1e-9, False) and not passes(-1e-9, True)
    assert passes(0.0, True) and not passes(0.0, False)


SCENARIO = """
schema_version = 1
id = "stuck-with-own-requirements-v1"
[[faults]]
channel = "encoder"
type = "stuck"
motor = {{ choice = [0, 1] }}
trigger = {{ progress = {{ uniform = [0.2, 0.6] }} }}
duration_s = 1.0
{extra}
"""
HALF_EPS = """
[[requirements.stl]]
id = "RCM-HALF-EPS"
formula = "always((rcm > 0.5) implies (true_dev < 0.5 * eps))"
hazard = "H1 with a margin of half the tolerance"
unit = "m"
"""


def _file(tmp_path: Path, extra: str) -> Path:
    path = tmp_path / "own.toml"
    path.write_text(SCENARIO.format(extra=extra), encoding="utf-8")
    return path


@pytest.mark.parametrize(
    ("entry", "field", "message"),
    [
        ('id = "X-1"\nformula = "always(true_dev < wobble)"', "formula", "unknown signal 'wobble'"),
        ('id = "X-1"\nformula = "always(true_dev <"', "formula", "is not STL rtamt can judge"),
        ('id = "x one"\nformula = "always(true_dev < eps)"', "id", "upper-case words"),
        ('id = "RCM-TRUE"\nformula = "always(true_dev < eps)"', "id", "already a requirement"),
        ('id = "X-1"', "formula", "is required"),
        ('id = "X-1"\nformula = "always(true_dev < eps)"\ncolour = 1', "colour", "not a field"),
        ('id = "X-1"\nformula = "always(true_dev < eps)"\nzero_passes = 1', "zero_passes", "true"),
        ('id = "X-1"\nformula = "eventually[0:100ms](estop > 0.5)"', "formula", "count control"),
        ('id = "X-1"\nformula = "always(prev(vmax) >= vmax)"', "formula", "rtamt reads prev"),
    ],
)
def test_a_bad_stl_requirement_is_one_line_naming_file_and_field(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], entry: str, field: str, message: str
) -> None:
    path = _file(tmp_path, f"[[requirements.stl]]\n{entry}\n")
    out = tmp_path / "out"
    assert main(["run", str(path), "--runs", "1", "--out", str(out), "-q"]) == 2
    error = capsys.readouterr().err.strip()
    assert len(error.splitlines()) == 1, error
    assert f"{path}: requirements.stl[0].{field}: " in error and message in error, error
    assert not out.exists(), "nothing half-written"


def test_check_formula_names_the_field() -> None:
    with pytest.raises(ConfigError, match=r"^f\.toml: here: unknown signal 'nope'"):
        check_formula("always(nope > 1)", "here", "f.toml")


def test_a_files_own_requirement_is_checked_reported_and_searched(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """An encoder stuck for a second takes the needle 0.4-0.6 mm off (within eps, so RCM-TRUE
    holds), beyond the file's own half-eps requirement."""
    path = _file(tmp_path, HALF_EPS)
    out = tmp_path / "campaign"
    assert main(["run", str(path), "--runs", "3", "--seed", "21", "--out", str(out), "-q"]) == 1
    capsys.readouterr()
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    judged = summary["scenarios"]["stuck-with-own-requirements-v1"]["requirements"]
    assert judged["RCM-TRUE"]["passed"] and not judged["RCM-HALF-EPS"]["passed"]
    own = judged["RCM-HALF-EPS"]
    worst_mm = summary["scenarios"]["stuck-with-own-requirements-v1"]["worst_true_deviation_mm"]
    assert own["worst_robustness"] == pytest.approx(0.5 * EPS_M - worst_mm * 1e-3, abs=1e-9)
    catalogue = summary["requirements"]["RCM-HALF-EPS"]
    assert catalogue["stated_by"] == ["stuck-with-own-requirements-v1"]
    assert main(["report", str(out)]) in (0, 1)
    capsys.readouterr()
    report = (out / "report.md").read_text(encoding="utf-8")
    assert "always((rcm > 0.5) implies (true_dev < 0.5 * eps))" in report
    assert "H1 with a margin of half the tolerance" in report
    search = tmp_path / "search"
    args = ["search", str(path), "--objective", "RCM-HALF-EPS", "--budget", "4", "--json"]
    assert main([*args, "--out", str(search), "-q"]) == 1
    worst_case = json.loads(capsys.readouterr().out)["worst_case"]
    assert worst_case["robustness"] < 0.0 and worst_case["first_falsified_run"] is not None


def test_a_fault_that_begins_as_the_run_ends_is_judged_on_the_time_it_had() -> None:
    """A loop overrun triggered 2 ms before the end of the run: no e-stop, but its 125 ms bound
    never passed. The run shows nothing about FAULT-ESTOP (the Python check used to fail it as
    never stopped); the formula, on the finite run, leaves it the bound less the time from the
    first overrun loop to the run's end from violation."""
    ref = resolve_scenario("loop-overrun-v1", {})
    record = execute_run(RunSpec(0, ref, 0, 5, {"0.trigger": 0.999, "0.factor": 5.0}))
    verdict = next(v for v in record.verdicts if v["requirement"] == "FAULT-ESTOP")
    assert verdict["passed"] and verdict["stl_passed"] and not verdict["applicable"], verdict
    assert "the run ended before the bound" in verdict["detail"]
    (fault,) = record.faults
    had = record.simulated_s - fault["effective_start_s"]
    assert 0.0 <= had < 0.015  # the run ends within a loop of the overrun's first loop
    assert verdict["robustness"] == pytest.approx(0.125 - had, abs=1e-9)


def test_a_loop_overrun_is_timed_from_the_first_loop_it_lengthens() -> None:
    """An overrun triggered between two loop starts begins with the next loop (a loop overruns
    as a whole), and its e-stop latency counts from there: onsets anywhere within one loop give
    the same latency, the overrun loop (factor x 15 ms) plus the watchdog's look at it, well
    inside the bound of that loop plus 50 ms (taxonomy: timing.overrun)."""
    ref = resolve_scenario("loop-overrun-v1", {})
    latencies = set()
    for trigger in (0.45005, 0.4502, 0.4504, 0.4506):  # within one 15 ms loop of the profile
        record = execute_run(RunSpec(0, ref, 0, 5, {"0.trigger": trigger, "0.factor": 4.0}))
        (fault,) = record.faults
        assert 0.0 < fault["effective_start_s"] - fault["start_s"] < 0.015
        verdict = next(v for v in record.verdicts if v["requirement"] == "FAULT-ESTOP")
        assert verdict["applicable"] and verdict["passed"]
        latencies.add(verdict["worst"])
    (latency,) = latencies
    assert 4.0 * 0.015 - 0.002 < latency < 4.0 * 0.015 + 0.015


def test_a_latency_is_judged_to_the_nanosecond() -> None:
    """Twenty 15 ms loops add up to 0.30000000000000004 s in floats: an e-stop after exactly
    that long is within a 0.3 s bound (SPEC's encoder-stuck bound), by the check and the
    formula alike."""
    from fault_scenarios.scenarios.requirements import to_nanosecond

    assert sum([0.015] * 20) > 0.3
    assert to_nanosecond(sum([0.015] * 20)) == 0.3


def test_a_violation_without_bound_is_the_worst_robustness_not_a_vacuous_one() -> None:
    """A user's formula whose robustness is -inf (a fault bound of inf where no fault acts):
    stored as None beside a failed STL verdict, read back by the search as the worst score."""
    from fault_scenarios.campaigns.worst_case_search import VACUOUS_ROBUSTNESS, robustness_of
    from fault_scenarios.scenarios.stl_requirements import StlRequirement, judge

    ref = resolve_scenario("eye-jerk-v1", {})
    record, result = execute_run(RunSpec(0, ref, 0, 12, None), True)
    own = StlRequirement(
        id="BOUND-FINITE", formula="always(fault_bound < 1)", hazard="", text="", unit="s"
    )
    (verdict,) = judge(["BOUND-FINITE"], result, result.spec.supervisor, {own.id: own})
    stored = verdict.as_dict()
    assert verdict.robustness == -np.inf and stored["robustness"] is None
    assert stored["stl_passed"] is False and stored["passed"] is False
    record = dataclasses.replace(record, verdicts=[stored])
    assert robustness_of(record, "BOUND-FINITE") == -VACUOUS_ROBUSTNESS


def test_a_target_may_name_a_files_own_requirement_and_one_id_has_one_formula(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _file(tmp_path, HALF_EPS)
    out = tmp_path / "target"
    args = ["run", str(path), "--runs", "1", "--out", str(out), "-q"]
    assert main([*args, "--target", "RCM-HALF-EPS=1e-3"]) == 1
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    own = summary["scenarios"]["stuck-with-own-requirements-v1"]["requirements"]["RCM-HALF-EPS"]
    assert own["evidence"]["target"] == 1e-3
    capsys.readouterr()
    other = tmp_path / "other.toml"
    other.write_text(
        SCENARIO.format(extra=HALF_EPS.replace("0.5 * eps", "0.4 * eps")).replace(
            "stuck-with-own-requirements-v1", "stuck-other-v1"
        ),
        encoding="utf-8",
    )
    both = ["run", str(path), str(other), "--runs", "1", "--out", str(tmp_path / "both"), "-q"]
    assert main(both) == 2
    error = capsys.readouterr().err.strip()
    assert len(error.splitlines()) == 1 and "requirements.stl: RCM-HALF-EPS is stated as" in error
    assert not (tmp_path / "both").exists()
