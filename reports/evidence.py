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
  *not shown* otherwise, with the further runs that would show it (:func:`runs_to_show`,
  assuming the further runs have no failure): runs in which the requirement applies, and, when
  it applied in only some of the scenario's runs, about how many more runs of the scenario
  that takes at the rate it applied so far.

P is the probability that a run in which the requirement applies fails it: runs in which it
did not apply (no fault became visible, no insertion) show nothing about it and are not
counted as successes. Each claim holds at its confidence on its own; m of them hold together
with probability at least 1 - m (1 - confidence) (Bonferroni), which :func:`joint_confidence`
gives.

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


def percent(probability: float, rounding: str = "nearest") -> str:
    """A probability as a percentage with three significant digits (5.21 %, 0.0999 %), or below
    0.001 % as a plain probability (2.5e-06). ``rounding`` "up" for an upper bound and "down"
    for a lower one, so that a printed bound never claims more than the bound."""
    if probability == 0.0:
        return "0 %"
    if probability >= 1.0:
        return "100 %"
    value = probability * 100.0
    exponent = math.floor(math.log10(value)) - 2  # the third significant digit's place
    scale = 10.0**exponent
    # A relative nudge keeps an exact decimal (2.5e-6) from rounding up by its binary error.
    digits = value / scale
    if rounding == "up":
        digits = math.ceil(digits * (1.0 - 1e-12))
    elif rounding == "down":
        digits = math.floor(digits * (1.0 + 1e-12))
    else:
        digits = round(digits)
    rounded = digits * scale
    if rounded >= 100.0:  # just below 1: 100 % bounds it from above, 99.99 % from below
        return "100 %" if rounding == "up" else f"{math.floor(value * 100) / 100:.2f} %"
    if rounded < 1e-3:
        return f"{rounded / 100.0:.3g}"
    return f"{rounded:.3g} %"


def joint_confidence(confidences: list[float]) -> float:
    """The confidence at which several claims hold together (Bonferroni: at least 1 minus the
    sum of their error probabilities, whatever their dependence)."""
    return max(0.0, 1.0 - sum(1.0 - c for c in confidences))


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
    """Failure-free runs in which the requirement applies, beyond these, that would show the
    target (None when shown or exceeded, or without a target)."""
    drawn: int | None = None
    """The scenario's runs, of which ``runs`` applied (None: the same)."""
    explicit: bool = True
    """Whether the target was set for this requirement by name (``--target RCM-TRUE=P``, a
    file's ``target``), not by a bare ``--target P`` for every requirement."""

    @property
    def more_scenario_runs(self) -> int | None:
        """About how many more runs of the scenario give ``more_runs`` applicable ones, at the
        rate the requirement applied so far (None when it never applied, or always)."""
        if self.more_runs is None or not self.runs or self.drawn in (None, self.runs):
            return None
        assert self.drawn is not None
        return math.ceil((self.runs + self.more_runs) * self.drawn / self.runs) - self.drawn

    def __post_init__(self) -> None:
        if self.runs < 0 or not 0 <= self.failures <= max(self.runs, 0):
            raise ValueError(f"failures {self.failures} of {self.runs} runs is not a count")
        check_confidence(self.confidence, "confidence")

    @property
    def claim(self) -> str:
        """The one-sided claim the runs support, e.g. ``P <= 5.21 % at 95 %``."""
        if self.runs == 0:
            return "no run applied: nothing shown"
        return f"P ≤ {percent(self.upper, 'up')} at {percent(self.confidence)}"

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
        """The two-sided exact interval, e.g. ``[0.622 %, 8.52 %]``."""
        if self.runs == 0:
            return "-"
        return f"[{percent(self.ci_low, 'down')}, {percent(self.ci_high, 'up')}]"

    @property
    def target_text(self) -> str | None:
        """The target's verdict in words, or None without a target."""
        if self.target is None:
            return None
        goal = f"target {percent(self.target)}"
        if self.target_verdict == SHOWN:
            return f"{goal} shown"
        if self.target_verdict == EXCEEDED:
            return (
                f"{goal} exceeded: P ≥ {percent(self.lower, 'down')} at "
                f"{percent(self.confidence)} (one-sided)"
            )
        if self.runs == 0 or self.more_runs is None:
            return f"{goal} not shown: the requirement applied in no run"
        applying = "" if self.drawn in (None, self.runs) else " in which it applies"
        text = (
            f"{goal} not shown: {self.more_runs:,} more failure-free run"
            f"{'s' if self.more_runs != 1 else ''}{applying} would show it"
        )
        if self.more_scenario_runs is not None:
            text += (
                f" (about {self.more_scenario_runs:,} more runs of the scenario, at the rate it "
                f"applied so far: {self.runs} of {self.drawn})"
            )
        return text

    @property
    def statement(self) -> str:
        """The verdict in words: what was seen, the claim it supports, and the target's fate."""
        if self.runs == 0:
            target = self.target_text
            return "never applicable: nothing shown" + ("" if target is None else f"; {target}")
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
            "more_scenario_runs": self.more_scenario_runs,
            "drawn": self.drawn,
            "explicit": self.explicit,
            "statement": self.statement,
        }


def evidence_of(
    failures: int,
    runs: int,
    confidence: float = DEFAULT_CONFIDENCE,
    target: float | None = None,
    drawn: int | None = None,
    explicit: bool = True,
) -> Evidence:
    """What ``failures`` failures in ``runs`` independent runs (of ``drawn`` runs of the
    scenario) show at ``confidence``, and whether they show ``target``. A target given for
    every requirement (``explicit=False``) is not judged where the requirement never applied:
    those runs say nothing of it, and the report lists it as never applicable."""
    confidence = check_confidence(confidence, "confidence")
    low, high = clopper_pearson_interval(failures, runs, confidence)
    upper = clopper_pearson_upper(failures, runs, confidence)
    lower = clopper_pearson_lower(failures, runs, confidence)
    verdict = more = None
    if target is not None and runs == 0 and not explicit:
        target = None
    if target is not None:
        target = check_target(target, "target")
        if runs > 0 and upper <= target:
            verdict = SHOWN
        elif runs > 0 and lower > target:
            verdict = EXCEEDED
        else:
            verdict = NOT_SHOWN
            more = None if runs == 0 else runs_to_show(target, confidence, failures) - runs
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
        drawn=drawn,
        explicit=explicit,
    )
