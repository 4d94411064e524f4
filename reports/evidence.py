"""What a campaign's runs show about a requirement's failure probability, in numbers and words.

A campaign runs a scenario n times, each run with its own seed, so its runs are independent
draws of one configuration: the number of runs k in which a requirement fails is binomial with
the requirement's failure probability P. That is the only assumption here, and it is the
campaign's design; a worst-case search's runs are chosen, not drawn, and get no evidence.

For each scenario x requirement, :func:`evidence_of` gives

* the failures k of the n runs in which the requirement applied;
* the exact (Clopper-Pearson) two-sided interval for P at the claim's confidence;
* the one-sided upper bound at that confidence, the claim a reviewer can sign ("no failure in
  56 runs: P <= 5.2 % at 95 %");
* against a **target** probability, when one is set: *shown* when the upper bound is at or
  below it, *exceeded* when the one-sided lower bound is above it (the runs show P is larger),
  *not shown* otherwise, with the failure-free runs that would show it (:func:`runs_to_show`,
  assuming the further runs fail no more than these did).

Renderers take the words from :attr:`Evidence.statement`, so the table, the summary and every
report say the same thing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from reports.statistics import (
    clopper_pearson_interval,
    clopper_pearson_lower,
    clopper_pearson_upper,
    runs_to_show,
)

DEFAULT_CONFIDENCE = 0.95
"""The confidence of every claim unless a scenario file or ``--confidence`` sets another."""
CONFIDENCE_RANGE = (0.5, 0.999999)
"""Allowed confidences: below 0.5 a bound says less than the point estimate."""
SHOWN, NOT_SHOWN, EXCEEDED = "shown", "not shown", "exceeded"


def check_confidence(confidence: float, field: str) -> float:
    """``confidence`` as a float in :data:`CONFIDENCE_RANGE`, else a ValueError naming
    ``field``."""
    low, high = CONFIDENCE_RANGE
    if isinstance(confidence, bool) or not isinstance(confidence, int | float):
        raise ValueError(f"{field}: must be a number in [{low}, {high}], got {confidence!r}")
    if not low <= float(confidence) <= high:
        raise ValueError(f"{field}: must be in [{low}, {high}], got {confidence!r}")
    return float(confidence)


def check_target(target: float, field: str) -> float:
    """``target`` as a probability in (0, 1), else a ValueError naming ``field``."""
    if isinstance(target, bool) or not isinstance(target, int | float):
        raise ValueError(f"{field}: must be a probability in (0, 1), got {target!r}")
    if not 0.0 < float(target) < 1.0 or not math.isfinite(float(target)):
        raise ValueError(f"{field}: must be a probability in (0, 1), got {target!r}")
    return float(target)


def percent(probability: float) -> str:
    """A probability as a percentage with three significant digits (5.21 %, 0.0999 %)."""
    value = probability * 100.0
    if value == 0.0:
        return "0 %"
    if value >= 99.95:
        return "100 %" if probability >= 1.0 else f"{value:.2f} %"
    return f"{value:.3g} %"


@dataclass(frozen=True, kw_only=True, slots=True)
class Evidence:
    """What n independent runs with k failures show about a failure probability."""

    failures: int
    runs: int
    """Runs in which the requirement applied."""
    confidence: float
    ci_low: float
    ci_high: float
    """The exact two-sided interval at ``confidence``."""
    upper: float
    """The one-sided upper bound at ``confidence``: P <= upper."""
    lower: float
    """The one-sided lower bound at ``confidence``: P >= lower."""
    target: float | None = None
    target_verdict: str | None = None
    """shown | not shown | exceeded; None without a target."""
    more_runs: int | None = None
    """Failure-free runs beyond these that would show the target (None when shown or
    exceeded, or without a target)."""

    def __post_init__(self) -> None:
        if self.runs < 0 or not 0 <= self.failures <= max(self.runs, 0):
            raise ValueError(f"failures {self.failures} of {self.runs} runs is not a count")
        check_confidence(self.confidence, "confidence")

    @property
    def claim(self) -> str:
        """The one-sided claim the runs support, e.g. ``P <= 5.21 % at 95 %``."""
        if self.runs == 0:
            return "no run applied: nothing shown"
        return f"P ≤ {percent(self.upper)} at {percent(self.confidence)}"

    @property
    def observed(self) -> str:
        if self.runs == 0:
            return "never applicable"
        runs = f"{self.runs} run{'s' if self.runs > 1 else ''}"
        if self.failures == 0:
            return f"no failure in {runs}"
        return f"{self.failures} failure{'s' if self.failures > 1 else ''} in {runs}"

    @property
    def interval(self) -> str:
        """The two-sided exact interval, e.g. ``0.62-8.52 %``."""
        if self.runs == 0:
            return "-"
        return f"[{percent(self.ci_low)}, {percent(self.ci_high)}]"

    @property
    def target_text(self) -> str | None:
        """The target's verdict in words, or None without a target."""
        if self.target is None:
            return None
        goal = f"target {self.target:g}"
        if self.target_verdict == SHOWN:
            return f"{goal} shown"
        if self.target_verdict == EXCEEDED:
            return f"{goal} exceeded: P ≥ {percent(self.lower)} at {percent(self.confidence)}"
        if self.more_runs is None:
            return f"{goal} not shown"
        return f"{goal} not shown: {self.more_runs:,} more failure-free runs would show it"

    @property
    def statement(self) -> str:
        """The verdict in words: what was seen, the claim it supports, and the target's fate."""
        if self.runs == 0:
            return "never applicable: nothing shown"
        words = f"{self.observed}: {self.claim}"
        target = self.target_text
        return words if target is None else f"{words}; {target}"

    def as_dict(self) -> dict[str, Any]:
        return {
            "failures": self.failures,
            "runs": self.runs,
            "confidence": self.confidence,
            "ci_low": self.ci_low,
            "ci_high": self.ci_high,
            "upper": self.upper,
            "lower": self.lower,
            "target": self.target,
            "target_verdict": self.target_verdict,
            "more_runs": self.more_runs,
            "statement": self.statement,
        }


def evidence_of(
    failures: int,
    runs: int,
    confidence: float = DEFAULT_CONFIDENCE,
    target: float | None = None,
) -> Evidence:
    """What ``failures`` failures in ``runs`` independent runs show at ``confidence``, and
    whether they show ``target``."""
    confidence = check_confidence(confidence, "confidence")
    low, high = clopper_pearson_interval(failures, runs, confidence)
    upper = clopper_pearson_upper(failures, runs, confidence)
    lower = clopper_pearson_lower(failures, runs, confidence)
    verdict = more = None
    if target is not None:
        target = check_target(target, "target")
        if runs > 0 and upper <= target:
            verdict = SHOWN
        elif runs > 0 and lower > target:
            verdict = EXCEEDED
        else:
            verdict = NOT_SHOWN
            more = runs_to_show(target, confidence, failures) - runs
    return Evidence(
        failures=failures,
        runs=runs,
        confidence=confidence,
        ci_low=low,
        ci_high=high,
        upper=upper,
        lower=lower,
        target=target,
        target_verdict=verdict,
        more_runs=more,
    )
