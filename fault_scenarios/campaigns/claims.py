"""What a campaign sets out to show: a target failure probability per requirement, at a
confidence.

A target comes from the scenario file (``[requirements] target = { RCM-TRUE = 1.0e-3 }``) or
from the command line (``--target 1e-3`` for every requirement, ``--target RCM-TRUE=1e-3`` for
one), the command line winning; the confidence likewise (``--confidence``, else the file's, else
95 %). Claims do not change what runs: they are kept in the store's identity, not in the
configuration hash, so a campaign can be resumed with more runs, or judged against another
target, without running again what it holds. :mod:`reports.evidence` judges them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from fault_scenarios.scenarios.requirements import REQUIREMENTS
from reports.evidence import DEFAULT_CONFIDENCE, check_confidence, check_target
from safety_core.validation import ConfigError

EVERY_REQUIREMENT = "*"
"""The key of a target given for every requirement (``--target 1e-3``)."""


@dataclass(frozen=True, kw_only=True, slots=True)
class CampaignClaims:
    targets: Mapping[str, float] = field(default_factory=dict)
    """Requirement id (or ``*``, every requirement) -> the failure probability to show."""
    confidence: float | None = None
    """The confidence of the claims (None: the scenario file's, else 95 %)."""

    def __post_init__(self) -> None:
        for requirement, target in self.targets.items():
            if requirement != EVERY_REQUIREMENT and requirement not in REQUIREMENTS:
                raise ConfigError(
                    "--target",
                    f"unknown requirement {requirement!r} (known: {', '.join(REQUIREMENTS)})",
                )
            try:
                check_target(target, "--target")
            except ValueError as error:
                raise ConfigError("--target", str(error).split(": ", 1)[1]) from None
        if self.confidence is not None:
            try:
                check_confidence(self.confidence, "--confidence")
            except ValueError as error:
                raise ConfigError("--confidence", str(error).split(": ", 1)[1]) from None

    @property
    def empty(self) -> bool:
        return not self.targets and self.confidence is None

    def target_for(self, requirement: str, declared: Mapping[str, float]) -> float | None:
        """The target ``requirement`` must show: the command line's, else the file's."""
        if requirement in self.targets:
            return float(self.targets[requirement])
        if EVERY_REQUIREMENT in self.targets:
            return float(self.targets[EVERY_REQUIREMENT])
        value = declared.get(requirement)
        return None if value is None else float(value)

    def confidence_for(self, declared: float | None) -> float:
        if self.confidence is not None:
            return self.confidence
        return DEFAULT_CONFIDENCE if declared is None else float(declared)

    def as_dict(self) -> dict[str, Any]:
        return {"targets": dict(self.targets), "confidence": self.confidence}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any] | None) -> CampaignClaims:
        if not data:
            return cls()
        return cls(targets=dict(data.get("targets") or {}), confidence=data.get("confidence"))


def parse_probability(text: str, option: str) -> float:
    """``1e-3``, ``0.001`` or ``0.1%``."""
    try:
        value = float(text[:-1]) / 100.0 if text.endswith("%") else float(text)
    except ValueError:
        raise ConfigError(
            option, f"must be a probability like 1e-3 or 0.1%, got {text!r}"
        ) from None
    return value


def parse_claims(targets: Sequence[str], confidence: str | None) -> CampaignClaims:
    """``--target [REQUIREMENT=]P`` (repeatable) and ``--confidence C`` as claims."""
    parsed: dict[str, float] = {}
    for text in targets:
        requirement, _, value = text.rpartition("=")
        key = requirement.strip() or EVERY_REQUIREMENT
        if key in parsed:
            raise ConfigError("--target", f"given twice for {key}")
        parsed[key] = parse_probability(value.strip(), "--target")
    level = None if confidence is None else parse_probability(confidence, "--confidence")
    return CampaignClaims(targets=parsed, confidence=level)
