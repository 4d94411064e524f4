"""Accepted residual risks: hazards the robot cannot sense, declared where they are tested.

A scenario file may declare that one of its requirements guards a hazard the safety core cannot
sense or prevent (SPEC §5: patient motion without force sensing, a slip faster than any stop, a
registration made off the trocar). The declaration names the requirement, the physical reason
and the mitigation outside the robot::

    [[residual_risks]]
    requirement = "RCM-TRUE"
    reason = "the eye moves with the patient; the robot has no force sensor to see it"
    mitigation = "general anaesthesia or a retrobulbar block; the surgeon watches the trocar"

Such a requirement is still judged in every run and its figures are reported; a campaign whose
only failures are declared residual risks passes (exit 0), and summary.json, the terminal table
and every report list each residual risk with its measured figures, whether or not it was
violated in that campaign: accepted, never hidden.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from safety_core.validation import ConfigError

KEYS = ("requirement", "reason", "mitigation")


@dataclass(frozen=True, kw_only=True, slots=True)
class ResidualRisk:
    requirement: str
    reason: str
    """Why the robot cannot sense or prevent the hazard (the physics)."""
    mitigation: str
    """What keeps the hazard acceptable outside the robot."""

    def __post_init__(self) -> None:
        for name in KEYS:
            value = getattr(self, name)
            if not isinstance(value, str) or not value.strip():
                raise ConfigError(name, f"must be a non-empty string, got {value!r}")

    def as_dict(self) -> dict[str, str]:
        return {
            "requirement": self.requirement,
            "reason": self.reason,
            "mitigation": self.mitigation,
        }


def parse_residual_risks(
    tables: object, requirements: Sequence[str], source: str | None = None
) -> tuple[ResidualRisk, ...]:
    """The ``[[residual_risks]]`` tables of a scenario file, each for a requirement it checks."""
    if not isinstance(tables, list):
        raise ConfigError(
            "residual_risks", "must be an array of tables ([[residual_risks]])", source
        )
    risks: list[ResidualRisk] = []
    for index, table in enumerate(tables):
        field = f"residual_risks[{index}]"
        if not isinstance(table, Mapping):
            raise ConfigError(field, f"must be a table, got {table!r}", source)
        for key in table:
            if key not in KEYS:
                raise ConfigError(
                    f"{field}.{key}", f"unknown key (allowed: {', '.join(KEYS)})", source
                )
        for key in KEYS:
            value = table.get(key)
            if not isinstance(value, str) or not value.strip():
                raise ConfigError(
                    f"{field}.{key}", f"must be a non-empty string, got {value!r}", source
                )
        requirement = table["requirement"]
        if requirement not in requirements:
            checked = ", ".join(requirements)
            raise ConfigError(
                f"{field}.requirement",
                f"{requirement!r} is not a requirement this scenario checks ({checked})",
                source,
            )
        if any(r.requirement == requirement for r in risks):
            raise ConfigError(f"{field}.requirement", f"{requirement} is declared twice", source)
        risks.append(
            ResidualRisk(
                requirement=requirement, reason=table["reason"], mitigation=table["mitigation"]
            )
        )
    return tuple(risks)


def residual_risks_of(scenario: object) -> tuple[ResidualRisk, ...]:
    """The residual risks a built scenario declares (none for the paper's scenarios)."""
    file = getattr(scenario, "file", None)
    return tuple(getattr(file, "residual_risks", ()))
