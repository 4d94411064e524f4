"""A report as Markdown (the summary a reviewer reads first) and as JUnit XML (what a CI job
reads: one test case per scenario x requirement)."""

from __future__ import annotations

import xml.etree.ElementTree as ElementTree

from reports.report_content import ACCEPTED, Report, TraceRow


def _value(value: float | None, unit: str) -> str:
    """Worst values in the units the paper uses: mm and um for lengths."""
    if value is None:
        return "-"
    if unit == "m":
        return f"{value * 1e3:.3f} mm" if abs(value) >= 1e-4 else f"{value * 1e6:.1f} um"
    if unit == "s":
        return f"{value:.3f} s"
    return f"{value:g} {unit}"


def _mm(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f}"


def _um(value: float | None) -> str:
    return "-" if value is None else f"{value:.1f}"


def _probability(value: float | None) -> str:
    return "-" if value is None else f"{value:.3g}"


def verdict_text(report: Report) -> str:
    """The campaign's verdict in one line, residual risks named."""
    if not report.passed:
        return "a requirement FAILS"
    if report.risks_violated:
        return (
            f"every requirement holds but {report.risks_violated} accepted residual risk(s), "
            "listed below with their figures"
        )
    return "every requirement holds"


def render_markdown(report: Report) -> str:
    identity = report.identity
    lines = [
        f"# Campaign report: {report.directory}",
        "",
        f"**Verdict: {verdict_text(report)}**",
        "",
        "| seed | config hash | rcm-bench | git revision | date | machine | runs | simulated |",
        "|---|---|---|---|---|---|---|---|",
        f"| {identity['seed']} | `{identity['config_hash']}` | {identity['package_version']} "
        f"| `{identity['git_revision']}` | {identity['created_utc']} | {identity['machine']} "
        f"| {identity['runs']} of {identity['runs_planned']} | {identity['simulated_s']:.0f} s |",
        "",
    ]
    if report.residual_risks:
        lines += [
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
    lines += [
        "## Requirements traceability",
        "",
        "| hazard | requirement | scenario | verdict | failed / applicable runs | worst "
        "| margin | witness (replay) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in report.traceability:
        lines.append(
            f"| {row.hazard} | `{row.requirement}` {row.text} | {row.scenario} | **{row.verdict}** "
            f"| {row.runs_failed} / {row.runs_applicable} | {_value(row.worst, row.unit)} "
            f"| {_value(row.margin, row.unit)} | "
            + ("-" if row.replay is None else f"run {row.witness_run}: `{row.replay}`")
            + " |"
        )
    lines += [
        "",
        "## Deviation per scenario",
        "",
        "True deviation: the physical trocar point to the true needle axis. P(> eps): runs that "
        "failed RCM-TRUE; its bound is the one-sided 95 % Clopper-Pearson upper bound.",
        "",
        "| scenario | runs | worst true mm | worst measured mm | p50 | p90 | p99 | e-stops "
        "| P(> eps) | 95 % upper |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in report.scenarios:
        lines.append(
            f"| {s.scenario} | {s.runs} | {_mm(s.worst_true_deviation_mm)} "
            f"| {_mm(s.worst_measured_deviation_mm)} | {_mm(s.p50_true_deviation_mm)} "
            f"| {_mm(s.p90_true_deviation_mm)} | {_mm(s.p99_true_deviation_mm)} | {s.estop_runs} "
            f"| {_probability(s.exceed_epsilon_probability)} "
            f"| {_probability(s.exceed_epsilon_upper_95)} |"
        )
    if report.insertion:
        lines += [
            "",
            "## Insertion depth",
            "",
            "True tip depth below the (deformed) surface; done: runs the program completed (done "
            "without puncture: a false 'target reached'); final depth and overshoot (final depth "
            "minus the target, negative: short of it) over the completed runs; the margin is the "
            "hard limit minus the deepest point.",
            "",
            "| scenario | runs | punctured | done | done, never punctured | target um "
            "| final depth um | overshoot um (mean) "
            "| overshoot um (worst) | deepest um | hard limit um | margin um "
            "| puncture after assumed, um |",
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
    lines += [
        "",
        "## Fault coverage",
        "",
        "| fault | runs | reached a loop | meant to be detected | detected | median detection "
        "| slowest |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in report.coverage:
        lines.append(
            f"| {c.fault_type} | {c.runs} | {c.runs_seen} | {c.detectable_runs} "
            f"| {c.detected_runs} | {_value(c.median_detection_s, 's')} "
            f"| {_value(c.worst_detection_s, 's')} |"
        )
    if report.notes:
        lines += ["", "## Notes", ""] + [f"- {note}" for note in report.notes]
    return "\n".join(lines) + "\n"


def _failure_message(row: TraceRow) -> str:
    return (
        f"{row.requirement} failed in {row.runs_failed} of {row.runs_applicable} runs: worst "
        f"{_value(row.worst, row.unit)}, margin {_value(row.margin, row.unit)}; replay: "
        f"{row.replay}"
    )


def render_junit(report: Report) -> str:
    suites = ElementTree.Element("testsuites", name="rcm-bench")
    by_scenario: dict[str, list[TraceRow]] = {}
    for row in report.traceability:
        by_scenario.setdefault(row.scenario, []).append(row)
    for scenario, rows in by_scenario.items():
        suite = ElementTree.SubElement(
            suites,
            "testsuite",
            name=scenario,
            tests=str(len(rows)),
            failures=str(sum(1 for r in rows if r.verdict == "FAIL")),
            skipped=str(sum(1 for r in rows if r.verdict == "n/a")),
        )
        for row in rows:
            case = ElementTree.SubElement(
                suite, "testcase", classname=scenario, name=f"{row.requirement}: {row.text}"
            )
            if row.verdict == "FAIL":
                failure = ElementTree.SubElement(
                    case, "failure", message=_failure_message(row), type="RequirementViolated"
                )
                failure.text = f"hazard: {row.hazard}\n{_failure_message(row)}"
            elif row.verdict == "n/a":
                ElementTree.SubElement(case, "skipped", message="not applicable in any run")
            elif row.verdict == ACCEPTED:
                out = ElementTree.SubElement(case, "system-out")
                out.text = f"accepted residual risk: {_failure_message(row)}"
    ElementTree.indent(suites)
    return ElementTree.tostring(suites, encoding="unicode", xml_declaration=True) + "\n"
