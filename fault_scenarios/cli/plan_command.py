"""``rcm-bench plan``: how many runs a claim needs, before any run is made.

``--target P`` answers with the runs that show a failure probability at or below P at
``--confidence`` (with ``--failures K`` allowed among them); ``--runs N`` says what N runs show.
Arithmetic only: nothing is simulated or read. Exit 0, or 2 on bad input.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from typing import Any

from fault_scenarios.campaigns.claims import parse_probability
from reports.errors import ReportError
from reports.evidence import DEFAULT_CONFIDENCE, percent
from reports.sample_size import RunsPlan, what_runs_show
from safety_core.validation import ConfigError

EXIT_OK = 0


def _plan(args: argparse.Namespace) -> int:
    if args.target is None and args.runs is None:
        raise ReportError("--target", "give --target P (runs needed) or --runs N (what they show)")
    confidence = (
        DEFAULT_CONFIDENCE
        if args.confidence is None
        else parse_probability(args.confidence, "--confidence")
    )
    payload: dict[str, Any] = {"confidence": confidence, "failures": args.failures}
    lines = []
    try:
        if args.target is not None:
            plan = RunsPlan(
                target=parse_probability(args.target, "--target"),
                confidence=confidence,
                failures=args.failures,
            )
            payload.update(plan.as_dict())
            lines.append(plan.statement)
        if args.runs is not None:
            upper = what_runs_show(args.runs, confidence, args.failures)
            payload["shown_by_runs"] = {"runs": args.runs, "upper": upper}
            seen = "no failure" if args.failures == 0 else f"{args.failures} failure(s)"
            lines.append(
                f"{args.runs:,} runs with {seen} show P ≤ {percent(upper, 'up')} at "
                f"{percent(confidence)} (one-sided exact Clopper-Pearson bound; independent "
                "runs of one scenario)"
            )
    except ValueError as error:
        option, _, message = str(error).partition(": ")
        raise ConfigError(option, message) from None
    if args.json:
        print(json.dumps(payload, indent=2))
    else:
        print("\n".join(lines))
    return EXIT_OK


COMMANDS: dict[str, Callable[[argparse.Namespace], int]] = {"plan": _plan}
