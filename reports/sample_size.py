"""How many runs a claim needs: the campaign size that shows a failure probability at a
confidence, and what a given number of runs shows.

Both answers assume what a campaign's runs of one scenario are: independent, with one failure
probability (each run its own seed). They are the one-sided exact (Clopper-Pearson) bound of
:mod:`reports.statistics`, the bound every verdict states (:mod:`reports.evidence`), so a plan
and the campaign run from it never disagree.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from reports.evidence import DEFAULT_CONFIDENCE, check_confidence, check_target, percent
from reports.statistics import clopper_pearson_upper, runs_to_show


@dataclass(frozen=True, kw_only=True, slots=True)
class RunsPlan:
    """The runs that show ``P <= target`` at ``confidence`` with up to ``failures`` of them
    failing."""

    target: float
    confidence: float = DEFAULT_CONFIDENCE
    failures: int = 0

    def __post_init__(self) -> None:
        check_target(self.target, "--target")
        check_confidence(self.confidence, "--confidence")
        if isinstance(self.failures, bool) or not isinstance(self.failures, int):
            raise ValueError(f"--failures: must be a whole number, got {self.failures!r}")
        if self.failures < 0:
            raise ValueError(f"--failures: must be at least 0, got {self.failures}")

    @property
    def runs(self) -> int:
        return runs_to_show(self.target, self.confidence, self.failures)

    @property
    def statement(self) -> str:
        seen = "no failure" if self.failures == 0 else f"at most {self.failures} failure(s)"
        return (
            f"{self.runs:,} runs with {seen} among them show P ≤ {percent(self.target)} at "
            f"{percent(self.confidence)} (one-sided exact Clopper-Pearson bound; independent "
            "runs of one scenario)"
        )

    def as_dict(self) -> dict[str, Any]:
        return {
            "target": self.target,
            "confidence": self.confidence,
            "failures": self.failures,
            "runs": self.runs,
            "statement": self.statement,
        }


def what_runs_show(runs: int, confidence: float = DEFAULT_CONFIDENCE, failures: int = 0) -> float:
    """The one-sided upper bound ``runs`` runs with ``failures`` failures show at
    ``confidence``."""
    if runs < 1:
        raise ValueError(f"--runs: must be at least 1, got {runs}")
    if not 0 <= failures <= runs:
        raise ValueError(f"--failures: must be in [0, --runs = {runs}], got {failures}")
    return clopper_pearson_upper(failures, runs, check_confidence(confidence, "--confidence"))
