"""What a campaign sets out to show: a target failure probability per requirement, at a
confidence.

A target comes from the scenario file (``[requirements] target = { RCM-TRUE = 1.0e-3 }``) or
from the command line (``--target 1e-3`` for every requirement, ``--target RCM-TRUE=1e-3`` for
one), the command line winning; the confidence likewise (``--confidence``, else the file's, else
95 %). Claims do not change what runs: they are kept in the store's identity, not in the
configuration hash, so a campaign can be resumed with more runs, or judged against another
target, without running again what it holds. (A scenario file's own target is part of the
file, and the file is part of the configuration: editing it makes another campaign.) On a
resume, targets given replace the stored targets and a confidence given the stored
confidence; what is not given stays. A target named for a requirement must be one the
campaign's scenarios check; a bare ``--target P`` applies to every requirement a scenario
checks, residual risks included (a declared residual risk is accepted only while its runs
show it as rare as its target), and is not judged where a requirement never applied (those
runs show nothing about it; the report lists it). :mod:`reports.evidence` judges them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from fault_scenarios.scenarios.requirements import REQUIREMENTS
from fault_scenarios.scenarios.stl_requirements import USER_ID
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
            # A scenario file's own STL requirement is any id of that form: whether a scenario
            # of the campaign checks it is decided by check_targets_checked.
            if requirement != EVERY_REQUIREMENT and not (
                requirement in REQUIREMENTS or USER_ID.match(requirement)
            ):
                raise ConfigError(
                    "--target",
                    f"unknown requirement {requirement!r} (known: {', '.join(REQUIREMENTS)}, "
                    "or a scenario file's own)",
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

    def target_for(
        self, requirement: str, declared: Mapping[str, float]
    ) -> tuple[float | None, bool]:
        """The target ``requirement`` must show (the command line's by name, else the file's,
        else the command line's for every requirement), and whether it was named."""
        if requirement in self.targets:
            return float(self.targets[requirement]), True
        if requirement in declared:
            return float(declared[requirement]), True
        if EVERY_REQUIREMENT in self.targets:
            return float(self.targets[EVERY_REQUIREMENT]), False
        return None, False

    def over(self, stored: CampaignClaims) -> CampaignClaims:
        """These claims given on a resume over the ``stored`` ones: targets given replace the
        stored targets, a confidence given the stored confidence; what is not given stays."""
        return CampaignClaims(
            targets=dict(self.targets) if self.targets else dict(stored.targets),
            confidence=stored.confidence if self.confidence is None else self.confidence,
        )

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


def check_targets_checked(claims: CampaignClaims, requirements: Sequence[tuple[str, ...]]) -> None:
    """A target named for a requirement must name one some scenario of the campaign checks
    (else it would never be judged): bad input otherwise."""
    checked = {r for scenario in requirements for r in scenario}
    for requirement in claims.targets:
        if requirement != EVERY_REQUIREMENT and requirement not in checked:
            raise ConfigError(
                "--target",
                f"{requirement} is checked by no scenario of this campaign (checked: "
                f"{', '.join(sorted(checked))})",
            )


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
