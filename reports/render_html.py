"""The report as one self-contained HTML file: tables and inline SVG plots, no script, nothing
fetched from elsewhere, readable offline."""

from __future__ import annotations

import html
from collections.abc import Mapping
from typing import Any

import numpy as np

from reports import plots
from reports.campaign_results import CampaignResults
from reports.controller_comparison import comparison_intro, comparison_table
from reports.render_text import (
    EVIDENCE_NOTE,
    NO_FAULTS,
    _mm,
    _probability,
    _um,
    _value,
    applicable_rows,
    estimate_lines,
    evidence_cell,
    not_applicable_lines,
    robustness_cell,
    safety_table,
    search_intro,
    search_rows,
    settings_rows,
    verdict_text,
    with_first_of_requirement,
    worst_and_margin,
)
from reports.report_content import ACCEPTED, Report, insertion_traces
from reports.run_sketch import box_statistics, merge
from reports.units import format_length

MAX_INSERTION_RUNS = 10
"""Runs drawn per insertion panel (the paper shows three)."""
"""Box plots pool at most this many runs per scenario (the first, in run order)."""
STYLE = """
body { font-family: sans-serif; margin: 2em; color: #222; max-width: 1200px; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.85em; }
th, td { border: 1px solid #ccc; padding: 0.3em 0.6em; text-align: left; vertical-align: top; }
th { background: #f0f0f0; }
.pass { color: #1e7e34; font-weight: bold; } .fail { color: #c0392b; font-weight: bold; }
.na { color: #888; } .risk { color: #a0522d; font-weight: bold; }
.banner { padding: 0.8em; font-size: 1.2em; border-radius: 4px; }
.banner.pass { background: #e6f4ea; } .banner.fail { background: #fdecea; }
.banner.open { background: #fff4e0; } .banner p { font-size: 0.8em; margin: 0.4em 0 0; }
figure { margin: 1.5em 0; } figcaption { font-size: 0.85em; color: #555; }
code { font-size: 0.9em; } svg { max-width: 100%; height: auto; }
"""


def _escape(value: object) -> str:
    return html.escape(str(value))


def _table(header: list[str], rows: list[list[str]]) -> str:
    head = "".join(f"<th>{_escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _verdict(verdict: str) -> str:
    css = {"pass": "pass", "FAIL": "fail", ACCEPTED: "risk"}.get(verdict, "na")
    return f'<span class="{css}">{_escape(verdict)}</span>'


def _figure(svg: str | None, caption: str) -> str:
    if svg is None:
        return ""
    return f"<figure>{svg}<figcaption>{_escape(caption)}</figcaption></figure>"


def _box_data(results: CampaignResults) -> dict[str, dict[str, Any]]:
    """Each scenario's box of per-loop true deviation (mm), pooled over all its runs from
    their sketches (each quantile within 2 % of the exact one: :mod:`reports.run_sketch`)."""
    data: dict[str, dict[str, Any]] = {}
    for scenario in results.scenarios:
        box = box_statistics(results.pooled_sketch("deviation_sketch", scenario), scale=1e3)
        if box is not None:
            data[scenario] = box
    return data


def _worst_timeline(results: CampaignResults) -> tuple[str | None, str]:
    """The campaign's worst run over time, from its stored trace (every trace policy but
    ``none`` keeps it); without it, the caption names the command that replays and writes it."""
    table = results.table
    worst = np.where(np.isnan(table.worst_true_deviation_m), -np.inf, table.worst_true_deviation_m)
    if not len(worst) or not np.isfinite(worst.max()):
        return None, ""
    run_id = int(table.run_id[int(np.argmax(worst))])
    trace = results.trace(run_id)
    if trace is None or "true_deviation_m" not in trace:
        return None, (
            f"The campaign's worst run, {run_id}, kept no trace (rcm-bench run --traces): "
            f"{results.replay_command(run_id)} replays it bit-identically and writes it."
        )
    run = results.run(run_id)
    assert run is not None
    epsilon_mm = float(run.parameters.get("epsilon_m", 1.0e-3)) * 1e3
    kappa = float(run.parameters.get("kappa", 0.8))
    title = (
        f"worst run {run.run_id} ({run.scenario}), true deviation "
        f"{format_length(run.worst_true_deviation_m, limit_m=epsilon_mm * 1e-3)}"
    )
    caption = (
        f"The campaign's worst run over time: true and measured RCM deviation, mode "
        f"(unconstrained shaded) and safety level (speed-limited yellow, e-stop red) bands, "
        f"the κε and ε lines. Replay: {results.replay_command(run.run_id)}"
    )
    return plots.deviation_timeline(trace, epsilon_mm, kappa, title), caption


def _loop_times(results: CampaignResults) -> str | None:
    """Loop-time histograms per load, pooled over the runs' loop-time sketches."""
    loads = results.loads()
    series: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for column, label in (
        ("modelled_loop_sketch", "modelled"),
        ("measured_loop_sketch", "our safety core"),
    ):
        by_load: dict[str, list] = {}
        for run_id, sketch in results.sketches(column):
            by_load.setdefault(loads.get(run_id, ""), []).append(sketch)
        for load, sketches in by_load.items():
            pooled = merge(sketches)
            if pooled.total:
                series[f"{label}, {load}"] = (pooled.values() * 1e3, pooled.weights())
    return plots.loop_time_histograms(series) if series else None


def _insertion_figure(report: Report, results: CampaignResults) -> str | None:
    per_scenario = {
        i.scenario: insertion_traces(results, i.scenario, MAX_INSERTION_RUNS)
        for i in report.insertion
    }
    return plots.insertion_depth(per_scenario) if per_scenario else None


def _insertion_section(report: Report, results: CampaignResults) -> list[str]:
    if not report.insertion:
        return []
    rows = [
        [
            _escape(i.scenario),
            str(i.runs),
            str(i.punctured_runs),
            str(i.completed_runs),
            str(i.done_unpunctured_runs),
            f"{i.target_depth_um:.0f}",
            _um(i.final_depth_mean_um),
            _um(i.overshoot_mean_um),
            _um(i.overshoot_worst_um),
            _um(i.max_depth_um),
            f"{i.hard_limit_um:.0f}",
            _um(i.limit_margin_um),
            _um(i.puncture_lag_mean_um),
        ]
        for i in report.insertion
    ]
    return [
        "<h2>Insertion depth</h2>",
        _figure(
            _insertion_figure(report, results),
            "Tip-to-surface distance against the slider's advance (the paper's Figs. 13-14): "
            "OCT volumes as points, the true distance as lines; before puncture the surface "
            "deforms, so the advance is not depth.",
        ),
        _table(
            [
                "scenario",
                "runs",
                "punctured",
                "done",
                "done, never punctured",
                "target µm",
                "final depth µm (mean)",
                "overshoot µm (mean)",
                "overshoot µm (worst)",
                "deepest µm",
                "hard limit µm",
                "margin µm",
                "puncture after assumed, µm",
            ],
            rows,
        ),
    ]


def _estimate_section(report: Report) -> list[str]:
    """A rare-event estimate, as the Markdown report gives it."""
    if report.estimate is None:
        return []
    items = "".join(f"<li>{_escape(line)}</li>" for line in estimate_lines(report))
    return ["<h2>Rare-event estimate</h2>", f"<ul>{items}</ul>"]


def _search_section(report: Report) -> list[str]:
    search = report.search
    assert search is not None
    scores = [p.score for p in search.points]
    return [
        "<h2>Worst-case search</h2>",
        f"<p>{_escape(search_intro(search))}</p>",
        _figure(
            plots.search_trajectory(
                scores, [p.generation for p in search.points], search.objective, search.unit
            ),
            "Each run's objective in the order the search chose it, generation by generation, "
            "and the best so far.",
        ),
        _table(
            ["run", "generation", search.objective, "fault values", "replay"],
            [
                [_escape(c) if i < 4 else f"<code>{_escape(c)}</code>" for i, c in enumerate(r)]
                for r in search_rows(search, report.directory)
            ],
        ),
    ]


def _configuration_section(report: Report) -> list[str]:
    configuration = report.configuration
    if configuration is None:
        return ["<h2>Configuration</h2>", "<p>Not recorded (stored before it was kept).</p>"]
    overrides = ", ".join(f"{k}={v}" for k, v in configuration.overrides.items()) or "none"
    header, rows = safety_table(configuration)
    commands = "\n".join(configuration.reproduce)
    return [
        "<h2>Configuration</h2>",
        f"<p>Document id <code>{_escape(configuration.document_id)}</code>; robot "
        f"{_escape(configuration.robot)} (description fingerprint "
        f"<code>{_escape(configuration.robot_fingerprint)}</code>); overrides (--set): "
        f"<code>{_escape(overrides)}</code>.</p>",
        _table(header, [[_escape(cell) for cell in row] for row in rows]),
        "<p>Reproduce this campaign:</p>",
        f"<pre>{_escape(commands)}</pre>",
        f"<p>{_escape(configuration.reproducibility)}</p>",
        "<details><summary>Every setting</summary>",
        _table(
            ["setting", "value"],
            [[f"<code>{_escape(n)}</code>", _escape(v)] for n, v in settings_rows(configuration)],
        ),
        "</details>",
    ]


def render_html(report: Report, results: CampaignResults) -> str:
    # The worst run's timeline is drawn before the other plots, as it always was.
    timeline = _worst_timeline(results)
    sections = [
        f"<h1>Campaign report: {_escape(report.directory)}</h1>",
        _banner(report),
        _identity_table(report.identity),
        *_configuration_section(report),
        *_residual_risks_section(report),
        *_estimate_section(report),
        *(
            _search_section(report)
            if report.search is not None
            else []
            if report.estimate is not None
            else _deviation_section(report, results, timeline)
        ),
        *_insertion_section(report, results),
        *_traceability_section(report),
        *_coverage_section(report),
        *_controllers_section(report),
        _notes(report),
    ]
    body = "\n".join(s for s in sections if s)
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>rcm-bench report {_escape(report.directory)}</title><style>{STYLE}</style>"
        f"</head><body>\n{body}\n</body></html>\n"
    )


def _banner(report: Report) -> str:
    """The verdict, then what the runs show at which confidence (the report's headline)."""
    css = {"pass": "pass", "inconclusive": "open"}.get(report.outcome, "fail")
    if not report.passed and report.outcome == "pass":  # a summary without outcomes
        css = "fail"
    verdict = _escape(verdict_text(report)[:1].upper() + verdict_text(report)[1:])
    headline = f"<p>{_escape(report.headline)}</p>" if report.headline else ""
    return f'<div class="banner {css}"><strong>{verdict}.</strong>{headline}</div>'


IDENTITY_HEADER = (
    "seed", "config hash", "rcm-bench", "git revision", "date", "machine", "runs", "simulated"
)  # fmt: skip


def _identity_table(identity: Mapping) -> str:
    """Seed, configuration hash, version, revision, date, machine, runs, simulated time."""
    return _table(
        [*IDENTITY_HEADER],
        [
            [
                _escape(identity["seed"]),
                f"<code>{_escape(identity['config_hash'])}</code>",
                _escape(identity["package_version"]),
                f"<code>{_escape(identity['git_revision'])}</code>",
                _escape(identity["created_utc"]),
                _escape(identity["machine"]),
                f"{identity['runs']} of {identity['runs_planned']}",
                f"{identity['simulated_s']:.0f} s",
            ]
        ],
    )


def _residual_risks_section(report: Report) -> list[str]:
    """The accepted residual risks, if any."""
    if not report.residual_risks:
        return []
    rows = [
        [
            _escape(r.scenario),
            f"<code>{_escape(r.requirement)}</code>",
            _escape(r.hazard),
            f"{r.runs_failed} / {r.runs_applicable}",
            _escape(_value(r.worst, r.unit)),
            _escape(r.reason),
            _escape(r.mitigation),
            "-" if r.replay is None else f"run {r.witness_run}: <code>{_escape(r.replay)}</code>",
        ]
        for r in report.residual_risks
    ]
    header = ["scenario", "requirement", "hazard", "violated / applicable runs", "worst", "why"]
    return [
        "<h2>Accepted residual risks</h2>",
        "<p>Hazards the robot cannot sense, declared in the scenario files with their "
        "physical reason and the mitigation outside the robot; judged in every run like "
        "any requirement, and accepted.</p>",
        _table([*header, "mitigation", "witness run (replay)"], rows),
    ]


def _deviation_section(
    report: Report, results: CampaignResults, timeline: tuple[str | None, str]
) -> list[str]:
    """The deviation's plots (per scenario, the worst run, loop times) and table."""
    rows = [
        [
            _escape(s.scenario),
            str(s.runs),
            _mm(s.worst_true_deviation_mm, s.epsilon_mm),
            _mm(s.worst_measured_deviation_mm, s.epsilon_mm),
            _mm(s.p50_true_deviation_mm, s.epsilon_mm),
            _mm(s.p99_true_deviation_mm, s.epsilon_mm),
            str(s.estop_runs),
            _probability(s.exceed_epsilon_probability),
            _probability(s.exceed_epsilon_upper_95),
        ]
        for s in report.scenarios
    ]
    header = ["scenario", "runs", "worst true mm", "worst measured mm", "p50 mm", "p99 mm"]
    return [
        "<h2>Deviation</h2>",
        *(
            _figure(
                svg,
                "Per-loop true RCM deviation over the operator's phase, pooled over "
                "each scenario's runs (the pivot sweeps laid out as the paper's Figs. "
                "9-10; boxes: quartiles, whiskers 1.5 IQR).",
            )
            for svg in plots.deviation_boxplots(_box_data(results))
        ),
        _figure(*timeline) if timeline[0] or not timeline[1] else f"<p>{_escape(timeline[1])}</p>",
        _figure(_loop_times(results), "Loop times as the paper's Fig. 8 (log scale)."),
        _table([*header, "e-stops", "P(> ε)", "95 % upper (Clopper-Pearson)"], rows),
    ]


def _traceability_section(report: Report) -> list[str]:
    """Every requirement of every scenario it applied in: verdict, evidence, worst, margin,
    witness; one line per requirement that never applied."""
    rows = [
        [
            _escape(r.hazard) if first else "",
            f"<code>{_escape(r.requirement)}</code> {_escape(r.text)}"
            + (
                f"<br><code>{_escape(r.formula)}</code>"
                if r.formula and r.formula != r.text
                else ""
            )
            if first
            else "",
            _escape(r.scenario),
            _verdict(r.verdict),
            f"{r.runs_failed} / {r.runs_applicable}",
            _escape("-" if r.evidence is None else r.evidence.interval),
            _escape(evidence_cell(r)),
            *(_escape(cell) for cell in worst_and_margin(r.worst, r.margin, r.unit)),
            _escape(robustness_cell(r)),
            "-" if r.replay is None else f"run {r.witness_run}: <code>{_escape(r.replay)}</code>",
        ]
        for r, first in with_first_of_requirement(applicable_rows(report))
    ]
    header = [
        "hazard",
        "requirement (STL formula)",
        "scenario",
        "verdict",
        "runs failed / applicable",
    ]
    never = "".join(f"<li>{_escape(line)}</li>" for line in not_applicable_lines(report))
    return [
        "<h2>Requirements traceability</h2>",
        f"<p>{_escape(EVIDENCE_NOTE)}</p>" if any(r.evidence for r in report.traceability) else "",
        _table(
            [
                *header,
                "interval",
                "evidence",
                "worst",
                "margin",
                "lowest robustness",
                "witness run (replay)",
            ],
            rows,
        ),
        f"<ul>{never}</ul>" if never else "",
    ]


def _coverage_section(report: Report) -> list[str]:
    """Which faults became visible and were detected, and how fast; a search's runs are
    chosen, not sampled, so it has none (an estimate's likewise)."""
    if report.search is not None or report.estimate is not None:
        return []
    if not report.coverage:
        return ["<h2>Fault coverage</h2>", f"<p>{_escape(NO_FAULTS)}</p>"]
    rows = [
        [
            _escape(c.fault_type),
            str(c.runs),
            str(c.runs_seen),
            str(c.detectable_runs),
            str(c.detected_runs),
            _escape(_value(c.median_detection_s, "s")),
            _escape(_value(c.worst_detection_s, "s")),
        ]
        for c in report.coverage
    ]
    header = ["fault", "runs", "became visible", "meant to be detected", "detected"]
    return ["<h2>Fault coverage</h2>", _table([*header, "median detection", "slowest"], rows)]


def _controllers_section(report: Report) -> list[str]:
    """The scenarios that ran with several controllers, side by side."""
    if report.controllers is None:
        return []
    header, rows = comparison_table(report.controllers)
    return [
        "<h2>Controllers side by side</h2>",
        f"<p>{_escape(comparison_intro(report.controllers))}</p>",
        _table(header, [[_escape(c) for c in row] for row in rows]),
    ]


def _notes(report: Report) -> str:
    notes = "".join(f"<li>{_escape(n)}</li>" for n in report.notes)
    return f"<h2>Notes</h2><ul>{notes}</ul>" if notes else ""
