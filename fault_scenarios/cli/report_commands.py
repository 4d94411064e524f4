"""The report commands of ``rcm-bench``: ``report``, ``baseline``, ``compare`` and ``export``.

Parsing and file output only; the content is :mod:`reports`, which reads a stored campaign
and never simulates. Exit codes: ``report`` and ``baseline`` 0, bad input 2; ``compare`` 0 pass
(no regression, and every check could detect its minimum effect), 1 a regression, 2 bad input,
4 inconclusive (too few runs: the verdict names how many are needed).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path

from fault_scenarios.cli.command_line import EXIT_FAILED, EXIT_INCONCLUSIVE, EXIT_OK
from fault_scenarios.cli.parsers import REPORT_FORMATS
from reports.campaign_results import load_campaign
from reports.errors import ReportError

# matplotlib (the HTML report's plots) and scipy.stats (the report's bounds, the gate's tests)
# are imported by the commands that need them, here inside the functions: two and three
# seconds of start-up on the development VM, which a baseline would otherwise spend before
# reading a row.
FORMATS = {
    "html": "report.html",
    "md": "report.md",
    "json": "report.json",
    "junit": "report.junit.xml",
}
assert tuple(FORMATS) == REPORT_FORMATS, "the parser offers the formats this module writes"


def _renderer(name: str) -> Callable[..., str]:
    """The function that renders a report in format ``name`` (HTML also reads the runs)."""
    if name == "html":
        from reports.render_html import render_html

        return render_html
    from reports import render_text

    return {
        "md": lambda report, results: render_text.render_markdown(report),
        "json": lambda report, results: json.dumps(report.as_dict(), indent=2) + "\n",
        "junit": lambda report, results: render_text.render_junit(report),
    }[name]


def _report(args: argparse.Namespace) -> int:
    formats = [f.strip() for f in args.format.split(",") if f.strip()]
    unknown = [f for f in formats if f not in FORMATS]
    if unknown or not formats:
        raise ReportError("--format", f"must be among {', '.join(FORMATS)}, got {args.format!r}")
    from reports.report_content import build_report

    results = load_campaign(args.directory)
    report = build_report(results)
    out = Path(args.out or args.directory)
    out.mkdir(parents=True, exist_ok=True)
    written = {}
    for name in formats:
        path = out / FORMATS[name]
        text = _renderer(name)(report, results)
        temporary = path.with_name(path.name + ".tmp")
        temporary.write_text(text, encoding="utf-8")
        temporary.replace(path)
        written[name] = str(path)
        if not args.json:
            print(f"{name}: {path}")
    if args.json:
        print(json.dumps({"directory": str(args.directory), "written": written}, indent=2))
    return EXIT_OK


def _baseline(args: argparse.Namespace) -> int:
    from reports.baseline_file import write_baseline

    path = write_baseline(load_campaign(args.directory), args.write)
    if args.json:
        print(json.dumps({"directory": str(args.directory), "baseline": str(path)}, indent=2))
    else:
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
    from reports.baseline_file import campaign_sample, load_baseline
    from reports.regression_gate import (
        INCONCLUSIVE,
        PASS,
        REGRESSION,
        GateSettings,
        compare,
        parse_fraction,
        render_comparison,
    )

    try:
        alpha = float(args.alpha)
    except ValueError:
        raise ReportError("--alpha", f"must be a number in (0, 1), got {args.alpha!r}") from None
    settings = GateSettings(
        alpha=alpha,
        min_effect=parse_fraction(args.min_effect, "--min-effect"),
        min_failure_increase=parse_fraction(args.min_failure_increase, "--min-failure-increase"),
        non_inferiority=None
        if args.non_inferiority is None
        else parse_fraction(args.non_inferiority, "--non-inferiority"),
        allow_different=args.allow_different,
    )
    baseline = load_baseline(args.baseline)
    results = load_campaign(args.directory)
    units = {k: v.get("unit", "") for k, v in results.summary.get("requirements", {}).items()}
    comparison = compare(baseline, campaign_sample(results), settings, units)
    if args.junit:
        from reports.render_text import render_comparison_junit

        _write(args.junit, render_comparison_junit(comparison), "--junit")
    if args.json:
        print(json.dumps(comparison.as_dict(), indent=2))
    else:
        print(render_comparison(comparison))
    exits = {PASS: EXIT_OK, REGRESSION: EXIT_FAILED, INCONCLUSIVE: EXIT_INCONCLUSIVE}
    return exits[comparison.verdict]


def _export(args: argparse.Namespace) -> int:
    from reports.table_export import export_tables

    results = load_campaign(args.directory)
    out = Path(args.out) if args.out else Path(args.directory) / "tables"
    written = export_tables(results, out, args.format)
    if args.json:
        print(json.dumps({k: str(v) for k, v in written.items()}, indent=2))
    else:
        for name, path in written.items():
            print(f"{name}: {path}")
    return EXIT_OK


COMMANDS: dict[str, Callable[[argparse.Namespace], int]] = {
    "report": _report,
    "baseline": _baseline,
    "compare": _compare,
    "export": _export,
}
