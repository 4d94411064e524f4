"""The ``rcm-bench`` argument parser: every command, option, default and example, and nothing
of the simulator, so that ``rcm-bench --help`` and a mistyped option answer at once. The
commands' work is imported only once the arguments are read (:mod:`fault_scenarios.cli`).
"""

from __future__ import annotations

import argparse
from typing import NoReturn

from fault_scenarios.campaigns.trace_retention import DEFAULT_TRACES, TRACE_POLICIES
from fault_scenarios.cli.options import DefaultsFormatter, add_common_options, subcommand
from fault_scenarios.scenarios.suites import DEFAULT_SUITE, PIVOT_AXES
from safety_core.controller_methods import METHODS

EXIT_BAD_INPUT = 2
REPORT_FORMATS = ("html", "md", "json", "junit")
"""What ``rcm-bench report --format`` writes (:mod:`fault_scenarios.cli.report_commands`)."""


class _OneLineParser(argparse.ArgumentParser):
    """An argparse parser whose errors are one line and exit code 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _version() -> str:
    from importlib import metadata

    try:
        return metadata.version("rcm-bench")
    except metadata.PackageNotFoundError:  # pragma: no cover - running from a source tree
        return "unknown"


def build_parser() -> argparse.ArgumentParser:
    parser = _OneLineParser(
        prog="rcm-bench",
        formatter_class=DefaultsFormatter,
        description="Safety-verified RCM controller and fault-injection bench for a soft "
        "remote-center-of-motion eye-surgery robot.",
    )
    parser.add_argument("--version", action="version", version=f"rcm-bench {_version()}")
    add_common_options(parser, top_level=True)
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_OneLineParser)
    pivot = subcommand(
        commands,
        "pivot",
        "rcm-bench pivot --speed-deg-s 9 --lambda 0.8",
        help="the paper's 30-degree pivot on an ideal plant; prints the worst RCM deviation",
        description="Pivot the needle about the registered RCM on an ideal plant (motors reach "
        "their targets exactly) and print the worst RCM error of each controller for each lambda. "
        "Exit 0 when every pivot completes and the worst e_rcm of the proposed method, "
        "closed-loop-dk and qp-rcm is within eps2, else 1.",
    )
    pivot.add_argument(
        "--lambda",
        dest="lambdas",
        type=float,
        action="append",
        metavar="L",
        help="RCM ratio lambda in [0.05, 1] (repeatable; default 1.0 0.8 0.6)",
    )
    pivot.add_argument("--speed-deg-s", type=float, default=12.0, help="pivot rate (default 12)")
    pivot.add_argument(
        "--amplitude-deg",
        type=float,
        default=30.0,
        help="pivot amplitude, swept from -A/2 to +A/2 (default 30)",
    )
    pivot.add_argument("--axis", choices=PIVOT_AXES, default="y", help="pivot axis (default y)")
    pivot.add_argument(
        "--method",
        choices=(*METHODS, "all", "both"),
        default="all",
        help="proposed (this bench's Algorithm 1), paper (Algorithm 1 as printed), reference "
        "(no step-size decrease), closed-loop-dk (closed-loop differential kinematics), qp-rcm "
        "(a QP with the RCM as a constraint) or all (default; 'both' is an older name for all)",
    )
    pivot.add_argument("--robot", metavar="FILE", help="robot description TOML (default nominal)")
    pivot.add_argument("--json", action="store_true", help="print one JSON object instead")
    _add_campaign_commands(commands)
    _add_report_commands(commands)
    _add_plan_command(commands)
    return parser


def _add_plan_command(commands: argparse._SubParsersAction) -> None:
    plan = subcommand(
        commands,
        "plan",
        "rcm-bench plan --target 1e-3 --confidence 0.95",
        help="how many runs show a failure probability at a confidence",
        description="Size a campaign before running it: --target P gives the runs of one "
        "scenario that show P(failure) <= P at --confidence with --failures K allowed among "
        "them (the one-sided exact Clopper-Pearson bound every verdict states: 2,995 for 1e-3 "
        "at 95 %% with no failure); --runs N says what N runs show; --effect D the pairs the "
        "regression gate needs to detect D with 80 %% power, by its own rules. Runs of a "
        "scenario are independent draws (each its own seed). Exit 0, 2 on bad input.",
    )
    plan.add_argument("--target", metavar="P", help="failure probability to show (1e-3, 0.1%%)")
    plan.add_argument(
        "--confidence", metavar="C", help="confidence in [0.5, 0.999999] (default 0.95)"
    )
    plan.add_argument(
        "--failures", type=int, default=0, metavar="K", help="failures allowed (default 0)"
    )
    plan.add_argument("--runs", type=int, metavar="N", help="what N runs show")
    plan.add_argument(
        "--effect",
        metavar="D",
        help="the pairs the regression gate needs to detect an effect D with 80 %% power: a "
        "failure-rate increase (10%%) or, with --measure values, a shift in --spread's unit",
    )
    plan.add_argument(
        "--non-inferiority",
        metavar="D",
        help="the pairs that show an unchanged candidate within D (as --effect)",
    )
    plan.add_argument(
        "--measure", choices=("failures", "values"), default="failures", help="what --effect is"
    )
    plan.add_argument(
        "--spread",
        type=float,
        metavar="S",
        help="values: the standard deviation of the paired differences",
    )
    plan.add_argument("--alpha", default="0.05", help="the gate's false-alarm rate")
    plan.add_argument(
        "--family-size",
        type=int,
        default=1,
        metavar="M",
        help="the gate's tests that share alpha (Holm; the values measure)",
    )
    plan.add_argument("--json", action="store_true", help="print one JSON object (key: runs)")


def _add_overrides(parser: argparse.ArgumentParser, example: str) -> None:
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help=f"override a scenario parameter (repeatable), e.g. --set {example}",
    )


def _add_run_command(commands: argparse._SubParsersAction) -> None:
    run = subcommand(
        commands,
        "run",
        "rcm-bench run motor-stall-v1 --runs 100 --workers 2 --out runs/stall --set speed_deg_s=9",
        help="run a fault-injection campaign",
        description="Run scenarios (registered ids, suites or .toml files) --runs times each "
        "into --out, storing every run as it finishes. With no scenario, the built-in "
        f"{DEFAULT_SUITE}. Each scenario x requirement states its evidence: failures k of "
        "n runs, the exact interval, and the one-sided bound the runs show. Exit 0 when every "
        "requirement holds and every --target is shown, 1 if a requirement fails or a target "
        "is exceeded, 4 if a target is not shown yet (the summary says how many more "
        "failure-free runs would show it), 2 on bad input, 128 + the signal when interrupted "
        "(130 Ctrl-C, 143 SIGTERM): the finished runs are kept and --resume runs the rest.",
    )
    run.add_argument("scenarios", nargs="*", metavar="SCENARIO_OR_FILE")
    run.add_argument("--runs", type=int, default=8, help="runs per scenario (default 8)")
    run.add_argument("--seed", type=int, default=0, help="campaign seed (default 0)")
    run.add_argument("--out", default="rcm-campaign", help="campaign directory")
    run.add_argument("--workers", type=int, default=1, help="local worker processes")
    run.add_argument("--scheduler", metavar="ADDRESS", help="Dask scheduler, tcp://host:port")
    _add_overrides(run, "lambda=0.6")
    run.add_argument(
        "--resume",
        action="store_true",
        help="finish an interrupted campaign, or extend one with a larger --runs (its runs "
        "keep their seeds)",
    )
    run.add_argument(
        "--target",
        dest="targets",
        action="append",
        default=[],
        metavar="[REQUIREMENT=]P",
        help="a failure probability to show, for every requirement (--target 1e-3) or one "
        "(--target RCM-TRUE=1e-3); repeatable; replaces a scenario file's target",
    )
    run.add_argument(
        "--confidence",
        metavar="C",
        help="the confidence of the claims, in [0.5, 0.999999] (default: the scenario "
        "file's, else 0.95)",
    )
    run.add_argument(
        "--traces",
        choices=TRACE_POLICIES,
        default=DEFAULT_TRACES,
        help="which runs keep their per-loop trace: witness (default: the runs the report "
        "plots one by one, each requirement's witness, each scenario's worst and first 5 runs; "
        "any other replays bit-identically), all, or none; every run keeps its verdicts and "
        "its report summary",
    )
    run.add_argument("--json", action="store_true", help="print the summary as JSON, no table")


def _add_campaign_commands(commands: argparse._SubParsersAction) -> None:
    scenarios = subcommand(
        commands,
        "scenarios",
        "rcm-bench scenarios --json",
        help="list the built-in scenarios",
        description="List the built-in scenarios: id, what it is, its parameters.",
    )
    scenarios.add_argument("--json", action="store_true", help="one JSON object")

    _add_run_command(commands)

    search = subcommand(
        commands,
        "search",
        "rcm-bench search encoder-drift-window-v1 --budget 40 --out runs/worst",
        help="search a scenario's fault distributions for its worst case",
        description="Explore the supports of SCENARIO's fault distributions with a seeded "
        "optimiser (Bayesian optimisation with a Gaussian process by default), maximising the "
        "worst true RCM deviation or minimising a requirement's STL robustness, for --budget "
        "runs stored in --out like a campaign's (same seed: the same runs with any --workers). "
        "Exit 0 when every requirement held in every run, 1 when the search found a violation, "
        "2 on bad input.",
    )
    search.add_argument("scenario", metavar="SCENARIO_OR_FILE")
    search.add_argument("--budget", type=int, default=40, help="runs to spend (default 40)")
    search.add_argument("--seed", type=int, default=0, help="the search's seed")
    search.add_argument("--out", default="rcm-search", help="result directory")
    search.add_argument("--workers", type=int, default=1, help="local worker processes")
    _add_overrides(search, "speed_deg_s=9")
    search.add_argument(
        "--objective",
        default="deviation",
        help="deviation (maximise the worst true RCM deviation, the default) or a requirement "
        "the scenario checks, built-in or its file's own (minimise its STL robustness: below "
        "zero falsifies it)",
    )
    search.add_argument(
        "--optimizer",
        default="gp",
        choices=("gp", "tpe-cma", "tpe", "cross-entropy"),
        help="gp (Bayesian optimisation with a Gaussian process over the box; the default), "
        "tpe-cma (optuna's tree-structured Parzen estimator over the box, then CMA-ES from "
        "its best point), tpe (TPE alone) or cross-entropy (the bench's own cross-entropy "
        "method)",
    )
    search.add_argument(
        "--json", action="store_true", help="print the summary and the worst case as JSON"
    )

    estimate = subcommand(
        commands,
        "estimate",
        "rcm-bench estimate motor-slip-rare-v1 --requirement RCM-TRUE --budget 400 --out runs/rare",
        help="estimate the probability that a run violates a requirement (rare events)",
        description="Estimate the probability that a run of SCENARIO violates --requirement, "
        "over its fault distributions and the plant noise, below what Monte Carlo reaches in "
        "--budget runs: cross-entropy importance sampling (--budget runs), cross-checked by "
        "subset simulation on the requirement's margin (at most --budget runs more). Runs are "
        "stored in --out like a campaign's and replay the same way. Exit 0 when the estimate "
        "is trustworthy (its weights did not degenerate and the cross-check agrees), 1 when it "
        "is not, 2 on bad input, 128 + the signal when interrupted (--resume finishes it).",
    )
    estimate.add_argument("scenario", metavar="SCENARIO_OR_FILE")
    estimate.add_argument(
        "--requirement", required=True, metavar="R", help="a requirement the scenario checks"
    )
    estimate.add_argument(
        "--budget", type=int, default=400, help="runs for each method (default 400)"
    )
    estimate.add_argument("--seed", type=int, default=0, help="the estimate's seed")
    estimate.add_argument("--out", default="rcm-estimate", help="result directory")
    estimate.add_argument("--workers", type=int, default=1, help="local worker processes")
    estimate.add_argument("--scheduler", metavar="ADDRESS", help="Dask scheduler, tcp://host:port")
    _add_overrides(estimate, "speed_deg_s=9")
    estimate.add_argument(
        "--resume", action="store_true", help="finish an interrupted estimate in --out"
    )
    estimate.add_argument(
        "--json", action="store_true", help="print the estimate and its diagnostics as JSON"
    )

    replay = subcommand(
        commands,
        "replay",
        "rcm-bench replay runs/stall 7 --trace runs/run7.csv",
        help="re-simulate one stored run and check it reproduces",
        description="Re-simulate run RUN_ID of the campaign in DIR and compare it with the "
        "stored run: bit-identical where the platform (CPU, numpy, numba) that recorded it "
        "replays it; from another platform the same verdicts and counts and every figure "
        "within the stated relative tolerance, else the figures that differ. Optionally write "
        "its per-loop trace as CSV. Exit 0 reproduced, 1 not, 2 bad input.",
    )
    replay.add_argument("directory", metavar="DIR")
    replay.add_argument("run_id", metavar="RUN_ID", type=int)
    replay.add_argument("--trace", metavar="FILE.csv", help="write the per-loop trace")
    replay.add_argument(
        "--json", action="store_true", help="print the replayed and stored runs as JSON"
    )


def _add_report_commands(commands: argparse._SubParsersAction) -> None:
    report = subcommand(
        commands,
        "report",
        "rcm-bench report runs/stall --format html,md",
        help="write a campaign's report (HTML, Markdown, JSON, JUnit)",
        description="Write the report of the campaign in DIR from its stored runs (no "
        "re-simulation): identity, requirements traceability, deviation statistics with "
        "Clopper-Pearson bounds, fault coverage.",
    )
    report.add_argument("directory", metavar="DIR")
    report.add_argument(
        "--format",
        default="html,md,json,junit",
        help=f"comma-separated: {', '.join(REPORT_FORMATS)}",
    )
    report.add_argument("--out", metavar="OUTDIR", help="where to write (default DIR)")
    report.add_argument("--json", action="store_true", help="print the files written as JSON")

    baseline = subcommand(
        commands,
        "baseline",
        "rcm-bench baseline runs/stall --write runs/baseline.json",
        help="store a campaign's verdicts as a regression baseline",
        description="Store the campaign in DIR as the regression gate's baseline (schema "
        "rcm-bench-baseline/3: every run's seed, verdicts and worst values as compressed "
        "columns, the limits, the residual risks and the configuration; a few MB for 100,000 "
        "runs). compare reads baselines of schema 2 too.",
    )
    baseline.add_argument("directory", metavar="DIR")
    baseline.add_argument("--write", required=True, metavar="FILE", help="baseline JSON to write")
    baseline.add_argument("--json", action="store_true", help="print the file written as JSON")

    export = subcommand(
        commands,
        "export",
        "rcm-bench export runs/stall --format parquet --out runs/stall-tables",
        help="write a campaign's runs and verdicts as tables for your own analysis",
        description="Write the runs of the campaign in DIR as two tables, runs (one row per "
        "run: its figures, its faults and parameters as JSON) and verdicts (one row per run "
        "and requirement), into OUTDIR: Parquet (needs pyarrow: pip install "
        "'rcm-bench[export]'; pandas, polars and DuckDB read it) or CSV. Streamed in batches: "
        "memory stays bounded whatever the campaign's size.",
    )
    export.add_argument("directory", metavar="DIR")
    export.add_argument("--format", default="parquet", help="parquet or csv (default: parquet)")
    export.add_argument("--out", metavar="OUTDIR", help="where to write (default DIR/tables)")
    export.add_argument("--json", action="store_true", help="print the files written as JSON")

    gate = subcommand(
        commands,
        "compare",
        "rcm-bench compare runs/changed --baseline runs/baseline.json --junit runs/gate.xml",
        help="the regression gate: compare a campaign with a baseline",
        description="Test per scenario x requirement whether the campaign in DIR fails more "
        "often or has larger worst values than the baseline: paired tests when both share run "
        "seeds (common random numbers), unpaired ones otherwise, the family-wise false-alarm "
        "rate held at --alpha by Holm's procedure. A requirement the campaign breaks (in any "
        "run, unless it is a declared residual risk; paired, on a seed where the baseline held "
        "it) fails the gate whatever the p-values. Before testing, the gate computes what each "
        "test can detect at this size: one that cannot reach --alpha or detect its minimum "
        "effect with 80% power makes the verdict inconclusive, naming the runs needed. Exit 0 "
        "pass, 1 regression, 2 bad input or campaigns of different configurations, 4 "
        "inconclusive.",
    )
    gate.add_argument("directory", metavar="DIR")
    gate.add_argument("--baseline", required=True, metavar="FILE")
    gate.add_argument(
        "--alpha", default="0.05", help="family-wise false-alarm rate (default: 0.05)"
    )
    gate.add_argument(
        "--min-effect",
        default="1%",
        help="smallest worst-value increase that counts, and that the comparison must detect "
        "with 80%% power, as a fraction of the requirement's limit (default: 1%%, 10 µm of "
        "eps = 1 mm)",
    )
    gate.add_argument(
        "--min-failure-increase",
        default="10%",
        help="smallest failure-rate increase the comparison must detect with 80%% power, a "
        "fraction of runs (default: 10%%; 16 runs detect it)",
    )
    gate.add_argument(
        "--non-inferiority",
        metavar="DELTA",
        help="pass only when shown not worse than the baseline by more than DELTA of each "
        "requirement's limit (and --min-failure-increase of runs for failures) at --alpha, "
        "one-sided, paired where seeds are shared; not shown: exit 4",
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
