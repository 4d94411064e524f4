"""``rcm-bench plan``: how many runs a claim needs, before any run is made.

``--target P`` answers with the runs that show a failure probability at or below P at
``--confidence`` (with ``--failures K`` allowed among them); ``--runs N`` says what N runs show;
``--effect D`` how many pairs (runs at the same seed on both sides) the regression gate needs to
detect an effect D with 80 % power, by the gate's own rules (:mod:`reports.gate_sizing`), and
``--non-inferiority D`` how many show an unchanged candidate within D. Arithmetic only: nothing
is simulated or read. Exit 0, or 2 on bad input.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Callable
from typing import Any

from fault_scenarios.campaigns.claims import parse_probability
from reports.errors import ReportError
from reports.evidence import DEFAULT_CONFIDENCE, percent
from reports.gate_sizing import pairs_to_detect, runs_to_show_non_inferiority
from reports.sample_size import RunsPlan, what_runs_show
from safety_core.validation import ConfigError

EXIT_OK = 0


def _plan(args: argparse.Namespace) -> int:
    if all(v is None for v in (args.target, args.runs, args.effect, args.non_inferiority)):
        raise ReportError(
            "--target",
            "give --target P (runs needed), --runs N (what they show), --effect D (pairs the "
            "gate needs) or --non-inferiority D",
        )
    confidence = (
        DEFAULT_CONFIDENCE
        if args.confidence is None
        else parse_probability(args.confidence, "--confidence")
    )
    payload: dict[str, Any] = {}
    if args.target is not None or args.runs is not None:
        payload.update(confidence=confidence, failures=args.failures)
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
        if args.effect is not None or args.non_inferiority is not None:
            lines += _gate_sizing(args, payload)
    except ValueError as error:
        option, _, message = str(error).partition(": ")
        raise ConfigError(option, message) from None
    if args.json:
        print(json.dumps(payload, indent=2))
    else:
        print("\n".join(lines))
    return EXIT_OK


def _gate_sizing(args: argparse.Namespace, payload: dict[str, Any]) -> list[str]:
    """The pairs the gate needs to detect ``--effect``, or to show ``--non-inferiority``."""
    measure = args.measure
    if measure == "values" and args.spread is None:
        raise ValueError(
            "--spread: the values measure needs the standard deviation of the paired "
            "differences, in the unit of --effect (1: --effect in standard deviations)"
        )
    alpha = parse_probability(args.alpha, "--alpha")
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"--alpha: must be in (0, 1), got {alpha}")
    if args.family_size < 1:
        raise ValueError(f"--family-size: must be at least 1, got {args.family_size}")
    spread = None if args.spread is None else float(args.spread)
    if spread is not None and not spread >= 0.0:
        raise ValueError(f"--spread: must be a standard deviation >= 0, got {spread}")
    unit = "of runs" if measure == "failures" else f"(spread {spread:g})"
    lines = []
    if args.effect is not None:
        effect = _fraction(args.effect, "--effect", measure)
        pairs = pairs_to_detect(
            effect, measure=measure, alpha=alpha, family_size=args.family_size, spread=spread
        )
        payload["pairs"] = pairs
        rule = (
            "the finding rule: a run failing where its twin of the same seed held fails the "
            "gate, so 1 - (1 - D)^n"
            if measure == "failures"
            else f"exact Wilcoxon signed-rank at Holm's alpha/m = {alpha / args.family_size:.3g}, "
            "shift model at the rank tests' least efficiency 0.864"
        )
        lines.append(
            f"{pairs:,} pairs (both campaigns at the same --seed) detect an increase of "
            f"{args.effect} {unit} with 80 % power ({rule})"
        )
    if args.non_inferiority is not None:
        margin = _fraction(args.non_inferiority, "--non-inferiority", measure)
        runs = runs_to_show_non_inferiority(margin, measure=measure, alpha=alpha, spread=spread)
        payload["non_inferiority_pairs"] = runs
        lines.append(
            f"{runs:,} pairs show an unchanged candidate not worse by {args.non_inferiority} "
            f"{unit} at alpha {alpha:g}, one-sided, with 80 % power"
        )
    return lines


def _fraction(text: str, option: str, measure: str) -> float:
    """A failure-rate effect as 10% or 0.1; a values effect as a number."""
    if measure == "failures":
        value = parse_probability(text, option)
        if not 0.0 < value < 1.0:
            raise ValueError(
                f"{option}: must be a fraction of runs in (0, 1) (no finite campaign detects "
                f"an effect of zero), got {text}"
            )
        return value
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not value > 0.0:
        raise ValueError(
            f"{option}: must be a number above 0 in the unit of --spread (no finite campaign "
            f"detects an effect of zero), got {text!r}"
        )
    return value


COMMANDS: dict[str, Callable[[argparse.Namespace], int]] = {"plan": _plan}
