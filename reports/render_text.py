"""A report as Markdown (the summary a reviewer reads first) and as JUnit XML (what a CI job
reads: one test case per scenario x requirement)."""

from __future__ import annotations

import math
import socket
import xml.etree.ElementTree as ElementTree
from collections.abc import Mapping, Sequence
from typing import Any

from reports.controller_comparison import comparison_intro, comparison_table
from reports.regression_gate import Check, Comparison
from reports.report_content import (
    ACCEPTED,
    Configuration,
    Report,
    SearchTrajectory,
    TraceRow,
)
from reports.units import format_length, format_mm, format_number, format_value


def _value(
    value: float | None, unit: str, limit: float | None = None, reference: float | None = None
) -> str:
    """A requirement's value in the units the paper uses (mm and µm, ms), never rounded onto
    its limit; ``reference`` picks the unit, so that a worst value and its margin share one."""
    return format_value(value, unit, limit, reference)


def with_first_of_requirement(rows: Sequence[TraceRow]) -> list[tuple[TraceRow, bool]]:
    """Each traceability row, and whether it is the first of its requirement (the hazard and
    the requirement's text are printed once per requirement, not on every scenario's row)."""
    return [
        (row, i == 0 or rows[i - 1].requirement != row.requirement) for i, row in enumerate(rows)
    ]


def _limit(worst: float | None, margin: float | None) -> float | None:
    return None if worst is None or margin is None else worst + margin


def worst_and_margin(worst: float | None, margin: float | None, unit: str) -> tuple[str, str]:
    """A verdict's worst value and its margin, in the unit of the limit they are measured by."""
    limit = _limit(worst, margin)
    return _value(worst, unit, limit), _value(margin, unit, None, limit)


def _mm(value: float | None, limit: float | None = None) -> str:
    return format_mm(value, limit)


def _um(value: float | None, limit: float | None = None) -> str:
    return "-" if value is None else format_number(value, 1, limit)


def _probability(value: float | None) -> str:
    return "-" if value is None else f"{value:.3g}"


NO_FAULTS = "No fault was injected in this campaign: nothing to cover."


def _flag(value: bool | None) -> str:
    return "-" if value is None else ("on" if value else "OFF")


def safety_table(configuration: Configuration) -> tuple[list[str], list[list[str]]]:
    """eps, kappa, Vmax and the stops per scenario, overridden settings named."""
    header = [
        "scenario",
        "method",
        "ε",
        "κ",
        "Vmax rotation",
        "Vmax translation",
        "d_rcm e-stop",
        "Vmax reset",
        "overridden (--set)",
    ]
    rows = [
        [
            s.scenario,
            s.method or "-",
            "-" if s.epsilon_m is None else f"{s.epsilon_m * 1e3:g} mm",
            "-" if s.kappa is None else f"{s.kappa:g}",
            "-"
            if s.vmax_rotation_rad_s is None
            else f"{math.degrees(s.vmax_rotation_rad_s):g} °/s",
            "-" if s.vmax_translation_m_s is None else f"{s.vmax_translation_m_s * 1e3:g} mm/s",
            _flag(s.deviation_estop),
            _flag(s.vmax_reset),
            ", ".join(s.overridden) or "none",
        ]
        for s in configuration.safety
    ]
    return header, rows


def settings_rows(configuration: Configuration) -> list[list[str]]:
    """Every setting with its value (per scenario where they differ); overrides marked."""
    return [
        [
            row.name + (" (--set)" if row.overridden else ""),
            "; ".join(
                value if scenario == "all" else f"{scenario}: {value}"
                for scenario, value in row.values
            ),
        ]
        for row in configuration.settings
    ]


def configuration_markdown(configuration: Configuration | None) -> list[str]:
    if configuration is None:
        return ["## Configuration", "", "Not recorded (a campaign stored before it was kept).", ""]
    overrides = ", ".join(f"`{k}={v}`" for k, v in configuration.overrides.items()) or "none"
    header, rows = safety_table(configuration)
    lines = [
        "## Configuration",
        "",
        f"Document id `{configuration.document_id}`; robot {configuration.robot} (description "
        f"fingerprint `{configuration.robot_fingerprint}`); overrides (--set): {overrides}.",
        "",
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
        *("| " + " | ".join(row) + " |" for row in rows),
        "",
        "Reproduce this campaign:",
        "",
        *(f"    {command}" for command in configuration.reproduce),
        "",
        configuration.reproducibility,
        "",
        "<details><summary>Every setting</summary>",
        "",
        "| setting | value |",
        "|---|---|",
        *(f"| `{name}` | {value} |" for name, value in settings_rows(configuration)),
        "",
        "</details>",
        "",
    ]
    return lines


def search_point_text(point: Mapping[str, Any]) -> str:
    return ", ".join(
        f"{k} = {v:.6g}" if isinstance(v, float) else f"{k} = {v}" for k, v in point.items()
    )


def _search_reference(search: SearchTrajectory) -> float | None:
    """Deviations in mm (eps = 1 mm); other lengths in the unit of their own size."""
    return 1e-3 if search.objective == "deviation" else None


def search_rows(search: SearchTrajectory, directory: str) -> list[list[str]]:
    """The best points of a search: run, generation, the objective's value, the point, and
    the command that replays the run."""
    return [
        [
            str(p.run_id),
            str(p.generation),
            _value(
                p.score, search.unit, reference=1e-3 if search.objective == "deviation" else None
            ),
            search_point_text(p.point),
            f"rcm-bench replay {directory} {p.run_id}",
        ]
        for p in search.best
    ]


def search_intro(search: SearchTrajectory) -> str:
    return (
        f"A {search.method} search maximising {search.objective} over "
        f"{', '.join(search.dimensions)} (generations of {search.population} runs, each chosen "
        "from what the last showed, all on one plant seed). Its runs are chosen, not sampled: "
        "no rate, percentile or confidence bound is given of them."
    )


def search_markdown(search: SearchTrajectory, directory: str) -> list[str]:
    reference = _search_reference(search)
    trajectory = ", ".join(
        _value(v, search.unit, reference=reference) for v in search.best_per_generation
    )
    lines = [
        "",
        "## Worst-case search",
        "",
        search_intro(search),
        "",
        f"Best {search.objective} per generation: {trajectory}.",
        "",
        "| run | generation | " + search.objective + " | fault values | replay |",
        "|---|---|---|---|---|",
    ]
    lines += ["| " + " | ".join(row) + " |" for row in search_rows(search, directory)]
    return lines


def verdict_text(report: Report) -> str:
    """The campaign's verdict in one line, residual risks named; what the runs show is the
    headline's (:attr:`Report.headline`)."""
    if report.outcome == "fail" or (not report.passed and report.outcome == "pass"):
        return "a requirement FAILS"
    if report.outcome == "inconclusive":
        return "no requirement fails, but a target is not shown yet"
    if report.risks_violated:
        return (
            f"no requirement fails but {report.risks_violated} accepted residual risk(s), "
            "listed below with their figures"
        )
    return "no requirement failed in any run"


def evidence_cell(row: TraceRow) -> str:
    """A traceability row's evidence: the claim and, with a target, its verdict."""
    if row.evidence is None:
        return "-"
    return row.evidence.statement


def estimate_lines(report: Report) -> list[str]:
    """A rare-event estimate in sentences: both methods, the diagnostics, the verdict."""
    e = report.estimate
    assert e is not None
    check = e.cross_check
    lines = [
        f"P(a run violates {e.requirement}) = {_probability(e.probability)}, 95 % interval "
        f"[{_probability(e.ci_low)}, {_probability(e.ci_high)}], by {e.method} in {e.runs} "
        f"runs ({e.stages} stages fitted the proposal); effective failing runs "
        f"{e.ess_failures:.1f}, largest weight {100 * e.max_weight_share:.1f} % of the estimate"
        + (
            "; the weights DEGENERATED: the interval is not to be trusted." if e.degenerate else "."
        ),
        f"Cross-check, {check.get('method', 'subset simulation')}: "
        f"{_probability(check.get('probability'))}, 95 % interval "
        f"[{_probability(check.get('ci_low'))}, {_probability(check.get('ci_high'))}] in "
        f"{check.get('runs', 0)} runs; the intervals "
        + ("overlap." if e.agree else "do NOT overlap."),
        "No check objected (which does not rule out a failure region the proposal missed)."
        if e.trustworthy
        else "NOT trustworthy: a check objected.",
    ]
    lines += [f"Assumes: {text}" for text in e.assumptions]
    if e.failing_runs:
        lines.append(f"A failing run: `rcm-bench replay {report.directory} {e.failing_runs[0]}`.")
    return lines


def estimate_markdown(report: Report) -> list[str]:
    return ["", "## Rare-event estimate", ""] + [f"- {line}" for line in estimate_lines(report)]


def render_markdown(report: Report) -> str:
    lines = [
        *_identity_markdown(report),
        *_residual_risks_markdown(report),
        *_traceability_markdown(report),
        *(search_markdown(report.search, report.directory) if report.search is not None else []),
        *(estimate_markdown(report) if report.estimate is not None else []),
        *_deviation_markdown(report),
        *_insertion_markdown(report),
        *_coverage_markdown(report),
        *_controllers_markdown(report),
    ]
    if report.notes:
        lines += ["", "## Notes", ""] + [f"- {note}" for note in report.notes]
    return "\n".join(lines) + "\n"


def _identity_markdown(report: Report) -> list[str]:
    """The title, the verdict, the campaign's identity and its configuration."""
    identity = report.identity
    return [
        f"# Campaign report: {report.directory}",
        "",
        f"**Verdict: {verdict_text(report)}**",
        "",
        *([report.headline, ""] if report.headline else []),
        "| seed | config hash | rcm-bench | git revision | date | machine | runs | simulated |",
        "|---|---|---|---|---|---|---|---|",
        f"| {identity['seed']} | `{identity['config_hash']}` | {identity['package_version']} "
        f"| `{identity['git_revision']}` | {identity['created_utc']} | {identity['machine']} "
        f"| {identity['runs']} of {identity['runs_planned']} | {identity['simulated_s']:.0f} s |",
        "",
        *configuration_markdown(report.configuration),
    ]


def _residual_risks_markdown(report: Report) -> list[str]:
    """The accepted residual risks, if any."""
    if not report.residual_risks:
        return []
    lines = [
        "## Accepted residual risks",
        "",
        "Hazards the robot cannot sense, declared in the scenario files with their physical "
        "reason and the mitigation outside the robot; judged in every run like any "
        "requirement, and accepted.",
        "",
        "| scenario | requirement | hazard | violated / applicable runs | worst | why "
        "| mitigation | witness (replay) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for risk in report.residual_risks:
        lines.append(
            f"| {risk.scenario} | `{risk.requirement}` | {risk.hazard} "
            f"| {risk.runs_failed} / {risk.runs_applicable} | {_value(risk.worst, risk.unit)} "
            f"| {risk.reason} | {risk.mitigation} | "
            + ("-" if risk.replay is None else f"run {risk.witness_run}: `{risk.replay}`")
            + " |"
        )
    lines.append("")
    return lines


def _traceability_markdown(report: Report) -> list[str]:
    """Every requirement of every scenario: verdict, worst, margin, witness."""
    lines = [
        "## Requirements traceability",
        "",
        *([EVIDENCE_NOTE, ""] if any(r.evidence for r in report.traceability) else []),
        "| hazard | requirement (STL formula) | scenario | verdict | failed / applicable runs "
        "| interval | evidence | worst | margin | lowest robustness | witness (replay) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row, first in with_first_of_requirement(applicable_rows(report)):
        formula = f"<br>`{row.formula}`" if row.formula and row.formula != row.text else ""
        hazard, requirement = (
            (row.hazard, f"`{row.requirement}` {row.text}{formula}") if first else ("", "")
        )
        lines.append(
            f"| {hazard} | {requirement} | {row.scenario} | **{row.verdict}** "
            f"| {row.runs_failed} / {row.runs_applicable} "
            f"| {'-' if row.evidence is None else row.evidence.interval} | {evidence_cell(row)} | "
            f"{' | '.join(worst_and_margin(row.worst, row.margin, row.unit))} | "
            f"{robustness_cell(row)} | "
            + ("-" if row.replay is None else f"run {row.witness_run}: `{row.replay}`")
            + " |"
        )
    lines += ["", *(f"- {line}" for line in not_applicable_lines(report))]
    return lines


def robustness_cell(row: TraceRow) -> str:
    """The formula's lowest robustness, in its unit, and any run its verdict differed in."""
    if row.formula is None:
        return "-"
    if row.robustness_unbounded:
        text = "-inf (violated without bound)"
    elif row.worst_robustness is None:
        text = "vacuous"
    elif row.robustness_unit == "m":
        text = format_length(row.worst_robustness)
    else:
        text = f"{row.worst_robustness:.4g} {row.robustness_unit}".strip()
    if row.stl_disagreements:
        text += f" (judged otherwise than its check in {row.stl_disagreements} runs)"
    return text


EVIDENCE_NOTE = (
    "Evidence: the failures k of the n runs in which the requirement applied, the exact "
    "(Clopper-Pearson) two-sided interval and the one-sided bound the runs show; each "
    "scenario's runs are independent (each its own seed)."
)


def applicable_rows(report: Report) -> list[TraceRow]:
    """The traceability rows of requirements that applied in at least one run, or that have a
    target the runs cannot show (never applicable, but named)."""
    return [row for row in report.traceability if row.verdict != "n/a"]


def not_applicable_lines(report: Report) -> list[str]:
    """One line per requirement that applied in no run of some scenarios."""
    return [
        f"`{row.requirement}` ({row.hazard}) was never applicable in "
        f"{', '.join(row.scenarios)}: those runs show nothing about it"
        for row in report.not_applicable
    ]


def _deviation_markdown(report: Report) -> list[str]:
    """The deviation per scenario (a search or an estimate reports its own instead)."""
    if report.search is not None or report.estimate is not None:
        return []
    lines = [
        "",
        "## Deviation per scenario",
        "",
        "True deviation: the physical trocar point to the true needle axis. P(> eps): runs "
        "that failed RCM-TRUE; its bound is the one-sided 95 % Clopper-Pearson upper bound.",
        "",
        "| scenario | runs | worst true mm | worst measured mm | p50 | p90 | p99 | e-stops "
        "| P(> eps) | 95 % upper |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in report.scenarios:
        lines.append(
            f"| {s.scenario} | {s.runs} | {_mm(s.worst_true_deviation_mm, s.epsilon_mm)} "
            f"| {_mm(s.worst_measured_deviation_mm, s.epsilon_mm)} "
            f"| {_mm(s.p50_true_deviation_mm, s.epsilon_mm)} "
            f"| {_mm(s.p90_true_deviation_mm, s.epsilon_mm)} "
            f"| {_mm(s.p99_true_deviation_mm, s.epsilon_mm)} | {s.estop_runs} "
            f"| {_probability(s.exceed_epsilon_probability)} "
            f"| {_probability(s.exceed_epsilon_upper_95)} |"
        )
    return lines


def _insertion_markdown(report: Report) -> list[str]:
    """The insertion depth per insertion scenario, if any."""
    if not report.insertion:
        return []
    lines = [
        "",
        "## Insertion depth",
        "",
        "True tip depth below the (deformed) surface; done: runs the program completed (done "
        "without puncture: a false 'target reached'); final depth and overshoot (final depth "
        "minus the target, negative: short of it) over the completed runs; the margin is the "
        "hard limit minus the deepest point.",
        "",
        "| scenario | runs | punctured | done | done, never punctured | target µm "
        "| final depth µm | overshoot µm (mean) "
        "| overshoot µm (worst) | deepest µm | hard limit µm | margin µm "
        "| puncture after assumed, µm |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for i in report.insertion:
        lines.append(
            f"| {i.scenario} | {i.runs} | {i.punctured_runs} | {i.completed_runs} "
            f"| {i.done_unpunctured_runs} | {i.target_depth_um:.0f} "
            f"| {_um(i.final_depth_mean_um)} | {_um(i.overshoot_mean_um)} "
            f"| {_um(i.overshoot_worst_um)} | {_um(i.max_depth_um)} "
            f"| {i.hard_limit_um:.0f} | {_um(i.limit_margin_um)} "
            f"| {_um(i.puncture_lag_mean_um)} |"
        )
    return lines


def _coverage_markdown(report: Report) -> list[str]:
    """Which faults became visible and were detected, and how fast."""
    lines: list[str] = []
    # A search's or an estimate's runs are chosen, not sampled: no coverage counts of them
    # (report.coverage is empty and the section is left out).
    if report.search is None and report.estimate is None:
        lines += ["", "## Fault coverage", ""]
        if not report.coverage:
            lines.append(NO_FAULTS)
    if report.coverage:
        lines += [
            "| fault | runs | became visible | meant to be detected | detected "
            "| median detection | slowest |",
            "|---|---|---|---|---|---|---|",
        ]
    for c in report.coverage:
        lines.append(
            f"| {c.fault_type} | {c.runs} | {c.runs_seen} | {c.detectable_runs} "
            f"| {c.detected_runs} | {_value(c.median_detection_s, 's')} "
            f"| {_value(c.worst_detection_s, 's')} |"
        )
    return lines


def _controllers_markdown(report: Report) -> list[str]:
    """The scenarios that ran with several controllers, side by side."""
    if report.controllers is None:
        return []
    header, rows = comparison_table(report.controllers)
    lines = ["", "## Controllers side by side", "", comparison_intro(report.controllers), ""]
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return lines


def _failure_message(row: TraceRow) -> str:
    worst, margin = worst_and_margin(row.worst, row.margin, row.unit)
    return (
        f"{row.requirement} failed in {row.runs_failed} of {row.runs_applicable} runs: worst "
        f"{worst}, margin {margin}; replay: "
        f"{row.replay}"
    )


def _properties(parent: ElementTree.Element, values: dict[str, object]) -> None:
    properties = ElementTree.SubElement(parent, "properties")
    for name, value in values.items():
        ElementTree.SubElement(
            properties, "property", name=name, value="" if value is None else str(value)
        )


def _hostname(machine: object) -> str:
    return str(machine).split(" ", 1)[0] if machine else "unknown"


def _seconds(value: float) -> str:
    return f"{max(0.0, value):.3f}"


def render_junit(report: Report) -> str:
    """One test suite per scenario, one test case per scenario x requirement (Jenkins xunit
    junit-10 schema): failed (FAIL), skipped (never applicable) or passed, an accepted
    residual risk passing with its figures in ``system-out``. A suite's properties carry the
    seed, configuration hash, git revision and the scenario's overrides; its time is the wall
    time of the scenario's runs, shared evenly by its test cases."""
    identity = report.identity
    suites = ElementTree.Element("testsuites", name="rcm-bench")
    by_scenario: dict[str, list[TraceRow]] = {}
    for row in report.traceability:
        by_scenario.setdefault(row.scenario, []).append(row)
    walls = {s.scenario: s.wall_s for s in report.scenarios}
    overrides = (identity.get("configuration") or {}).get("overrides") or {}
    total_tests = total_failures = 0
    total_time = 0.0
    for scenario, rows in by_scenario.items():
        failures = sum(1 for r in rows if r.verdict == "FAIL")
        wall = walls.get(scenario, 0.0)
        suite = ElementTree.SubElement(
            suites,
            "testsuite",
            name=scenario,
            tests=str(len(rows)),
            failures=str(failures),
            errors="0",
            skipped=str(sum(1 for r in rows if r.verdict in ("n/a", "target not shown"))),
            time=_seconds(wall),
            timestamp=str(identity.get("created_utc") or ""),
            hostname=_hostname(identity.get("machine")),
        )
        total_tests, total_failures, total_time = (
            total_tests + len(rows),
            total_failures + failures,
            total_time + wall,
        )
        _properties(
            suite,
            {
                "seed": identity.get("seed"),
                "config_hash": identity.get("config_hash"),
                "git_revision": identity.get("git_revision"),
                "package_version": identity.get("package_version"),
                "document_id": identity.get("document_id"),
                "overrides": ", ".join(f"{k}={v}" for k, v in overrides.items()) or "none",
            },
        )
        for row in rows:
            case = ElementTree.SubElement(
                suite,
                "testcase",
                classname=scenario,
                name=f"{row.requirement}: {row.text}",
                time=_seconds(wall / len(rows)),
            )
            if row.verdict == "FAIL":
                failure = ElementTree.SubElement(
                    case, "failure", message=_failure_message(row), type="RequirementViolated"
                )
                failure.text = f"hazard: {row.hazard}\n{_failure_message(row)}"
            elif row.verdict == "n/a":
                ElementTree.SubElement(case, "skipped", message="not applicable in any run")
            elif row.verdict == "target not shown":
                # Not a pass and not a failure: the runs neither show the target nor refute it.
                ElementTree.SubElement(case, "skipped", message=evidence_cell(row))
            elif row.verdict == ACCEPTED:
                out = ElementTree.SubElement(case, "system-out")
                out.text = f"accepted residual risk: {_failure_message(row)}; {evidence_cell(row)}"
            elif row.evidence is not None:
                out = ElementTree.SubElement(case, "system-out")
                out.text = f"evidence: {evidence_cell(row)}"
    suites.set("tests", str(total_tests))
    suites.set("failures", str(total_failures))
    suites.set("errors", "0")
    suites.set("time", _seconds(total_time))
    ElementTree.indent(suites)
    return ElementTree.tostring(suites, encoding="unicode", xml_declaration=True) + "\n"


def render_comparison_junit(comparison: Comparison) -> str:
    """The gate's verdict as JUnit: one test case per scenario x requirement, failed when one of
    its checks found a regression, in error (type ``Inconclusive``, never a pass) when one
    cannot decide at this size (or, with non-inferiority, did not show it), naming the runs
    needed; each test's statistic, p-value, effect and power in the case's output."""
    suites = ElementTree.Element("testsuites", name="rcm-bench compare")
    candidate = comparison.candidate_campaign
    undecided = {id(c) for c in comparison.undecided}
    within = comparison.settings.non_inferiority is not None
    by_scenario: dict[str, dict[str, list[Check]]] = {}
    for check in comparison.checks:
        by_scenario.setdefault(check.scenario, {}).setdefault(check.requirement, []).append(check)
    total_tests = total_failures = total_errors = 0
    for scenario, requirements in by_scenario.items():
        failures = sum(1 for checks in requirements.values() if any(c.regression for c in checks))
        errors = sum(
            1
            for checks in requirements.values()
            if not any(c.regression for c in checks) and any(id(c) in undecided for c in checks)
        )
        suite = ElementTree.SubElement(
            suites,
            "testsuite",
            name=f"regression gate: {scenario}",
            tests=str(len(requirements)),
            failures=str(failures),
            errors=str(errors),
            skipped="0",
            time="0.000",
            timestamp=str(candidate.get("created_utc") or ""),
            hostname=socket.gethostname(),
        )
        total_tests += len(requirements)
        total_failures += failures
        total_errors += errors
        _properties(
            suite,
            {
                "verdict": comparison.verdict,
                "runs_needed": comparison.runs_needed or None,
                "comparison": comparison.method,
                "why": comparison.why,
                "alpha": comparison.settings.alpha,
                "power": comparison.settings.power,
                "family_size": comparison.family_size,
                "min_effect": comparison.settings.min_effect,
                "min_failure_increase": comparison.settings.min_failure_increase,
                "non_inferiority": comparison.settings.non_inferiority,
                "baseline_seed": comparison.baseline_campaign.get("seed"),
                "baseline_config_hash": comparison.baseline_campaign.get("config_hash"),
                "baseline_git_revision": comparison.baseline_campaign.get("git_revision"),
                "seed": candidate.get("seed"),
                "config_hash": candidate.get("config_hash"),
                "git_revision": candidate.get("git_revision"),
            },
        )
        for requirement, checks in requirements.items():
            case = ElementTree.SubElement(
                suite, "testcase", classname=scenario, name=requirement, time="0.000"
            )
            lines = [_check_line(c, within) for c in checks]
            regressions = [c for c in checks if c.regression]
            open_checks = [c for c in checks if id(c) in undecided]
            if regressions:
                failure = ElementTree.SubElement(
                    case,
                    "failure",
                    type="Regression",
                    message="; ".join(
                        f"{c.measure}: {c.finding}"
                        if c.finding
                        else f"{c.measure} worse: {c.baseline} -> {c.candidate} "
                        f"(p = {c.result.p_value:.3g})"
                        for c in regressions
                    ),
                )
                failure.text = "\n".join(lines)
            elif open_checks:
                error = ElementTree.SubElement(
                    case,
                    "error",
                    type="Inconclusive",
                    message="; ".join(
                        f"{c.measure}: "
                        + (
                            "non-inferiority not shown"
                            if within
                            else "cannot detect the minimum effect"
                            + ("" if c.attainable else " (alpha / m unattainable)")
                            + f" (power {c.power:.0%})"
                        )
                        + f", needs {c.runs_needed_within if within else c.runs_needed} runs"
                        for c in open_checks
                    ),
                )
                error.text = "\n".join(lines)
            else:
                ElementTree.SubElement(case, "system-out").text = "\n".join(lines)
    suites.set("tests", str(total_tests))
    suites.set("failures", str(total_failures))
    suites.set("errors", str(total_errors))
    ElementTree.indent(suites)
    return ElementTree.tostring(suites, encoding="unicode", xml_declaration=True) + "\n"


def _check_line(check: Check, within: bool) -> str:
    line = (
        f"{check.measure}: baseline {check.baseline}, now {check.candidate}, "
        f"{check.result.test} ({check.result.samples}) statistic {check.result.statistic:.4g}, "
        f"p = {check.result.p_value:.3g}, effect {check.result.effect:.4g}, power at the minimum "
        f"effect {check.power:.0%}"
    )
    if check.finding:
        line += f", finding: {check.finding}"
    if within and check.non_inferiority is not None:
        line += (
            f", non-inferiority {check.non_inferiority.test} p = "
            f"{check.non_inferiority.p_value:.3g} "
            + ("shown" if check.shown_within else "NOT shown")
        )
    return line + (" REGRESSION" if check.regression else "")
