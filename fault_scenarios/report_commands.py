"""The report commands of ``rcm-bench``: ``report``, ``baseline`` and ``compare``.

Parsing and file output only; the content is :mod:`reports`, which reads a stored campaign
and never simulates. Exit codes: ``report`` and ``baseline`` 0, bad input 2; ``compare`` 0 no
regression, 1 a regression, 2 bad input.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path

from fault_scenarios.cli_options import subcommand
from reports.campaign_results import load_campaign
from reports.errors import ReportError
from reports.regression_gate import (
    GateSettings,
    campaign_sample,
    compare,
    load_baseline,
    parse_fraction,
    render_comparison,
    write_baseline,
)
from reports.render_html import render_html
from reports.render_text import render_comparison_junit, render_junit, render_markdown
from reports.report_content import build_report

FORMATS: dict[str, tuple[str, Callable]] = {
    "html": ("report.html", None),  # needs the stored traces too: rendered in _report
    "md": ("report.md", render_markdown),
    "json": ("report.json", lambda report: json.dumps(report.as_dict(), indent=2) + "\n"),
    "junit": ("report.junit.xml", render_junit),
}
EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


def add_commands(commands: argparse._SubParsersAction) -> None:
    report = subcommand(
        commands,
        "report",
        "rcm-bench report stall --format html,md",
        help="write a campaign's report (HTML, Markdown, JSON, JUnit)",
        description="Write the report of the campaign in DIR from its stored runs (no "
        "re-simulation): identity, requirements traceability, deviation statistics with "
        "Clopper-Pearson bounds, fault coverage.",
    )
    report.add_argument("directory", metavar="DIR")
    report.add_argument(
        "--format", default="html,md,json,junit", help=f"comma-separated: {', '.join(FORMATS)}"
    )
    report.add_argument("--out", metavar="OUTDIR", help="where to write (default DIR)")

    baseline = subcommand(
        commands,
        "baseline",
        "rcm-bench baseline stall --write baseline.json",
        help="store a campaign's verdicts as a regression baseline",
        description="Store the campaign in DIR as the regression gate's baseline (schema "
        "rcm-bench-baseline/2: every run's seed, verdicts and worst values, the limits, the "
        "residual risks and the configuration).",
    )
    baseline.add_argument("directory", metavar="DIR")
    baseline.add_argument("--write", required=True, metavar="FILE", help="baseline JSON to write")

    gate = subcommand(
        commands,
        "compare",
        "rcm-bench compare changed --baseline baseline.json --junit gate.xml",
        help="the regression gate: compare a campaign with a baseline",
        description="Test per scenario x requirement whether the campaign in DIR fails more "
        "often or has larger worst values than the baseline: paired tests when both share run "
        "seeds (common random numbers), unpaired ones otherwise, the family-wise false-alarm "
        "rate held at --alpha by Holm's procedure. Exit 1 on a regression, 0 otherwise, 2 on "
        "bad input or campaigns of different configurations.",
    )
    gate.add_argument("directory", metavar="DIR")
    gate.add_argument("--baseline", required=True, metavar="FILE")
    gate.add_argument(
        "--alpha", default="0.05", help="family-wise false-alarm rate (default: 0.05)"
    )
    gate.add_argument(
        "--min-effect",
        default="1%",
        help="smallest worst-value increase that counts, as a fraction of the requirement's "
        "limit (default: 1%%, 10 um of eps = 1 mm)",
    )
    gate.add_argument(
        "--min-failure-increase",
        default="0",
        help="smallest failure-rate increase that counts, a fraction of runs (default: 0)",
    )
    gate.add_argument(
        "--allow-different",
        action="store_true",
        help="compare campaigns of different scenarios, overrides or robots all the same",
    )
    gate.add_argument("--junit", metavar="FILE", help="also write the verdict as JUnit XML")
    gate.add_argument(
        "--json", action="store_true", help="print the verdict as JSON instead of the table"
    )


def _report(args: argparse.Namespace) -> int:
    formats = [f.strip() for f in args.format.split(",") if f.strip()]
    unknown = [f for f in formats if f not in FORMATS]
    if unknown or not formats:
        raise ReportError("--format", f"must be among {', '.join(FORMATS)}, got {args.format!r}")
    results = load_campaign(args.directory)
    report = build_report(results)
    out = Path(args.out or args.directory)
    out.mkdir(parents=True, exist_ok=True)
    for name in formats:
        filename, render = FORMATS[name]
        path = out / filename
        text = render_html(report, results) if name == "html" else render(report)
        temporary = path.with_name(path.name + ".tmp")
        temporary.write_text(text, encoding="utf-8")
        temporary.replace(path)
        print(f"{name}: {path}")
    return EXIT_OK


def _baseline(args: argparse.Namespace) -> int:
    path = write_baseline(load_campaign(args.directory), args.write)
    print(f"baseline: {path}")
    return EXIT_OK


def _write(path: str, text: str, option: str) -> None:
    target = Path(path)
    temporary = target.with_name(target.name + ".tmp")
    try:
        temporary.write_text(text, encoding="utf-8")
        temporary.replace(target)
    except OSError as error:
        raise ReportError(option, f"cannot be written ({error.strerror})", path) from None


def _compare(args: argparse.Namespace) -> int:
    try:
        alpha = float(args.alpha)
    except ValueError:
        raise ReportError("--alpha", f"must be a number in (0, 1), got {args.alpha!r}") from None
    settings = GateSettings(
        alpha=alpha,
        min_effect=parse_fraction(args.min_effect, "--min-effect"),
        min_failure_increase=parse_fraction(args.min_failure_increase, "--min-failure-increase"),
        allow_different=args.allow_different,
    )
    baseline = load_baseline(args.baseline)
    results = load_campaign(args.directory)
    units = {k: v.get("unit", "") for k, v in results.summary.get("requirements", {}).items()}
    comparison = compare(baseline, campaign_sample(results), settings, units)
    if args.junit:
        _write(args.junit, render_comparison_junit(comparison), "--junit")
    if args.json:
        print(json.dumps(comparison.as_dict(), indent=2))
    else:
        print(render_comparison(comparison))
    return EXIT_FAILED if comparison.regressions else EXIT_OK


COMMANDS: dict[str, Callable[[argparse.Namespace], int]] = {
    "report": _report,
    "baseline": _baseline,
    "compare": _compare,
}
