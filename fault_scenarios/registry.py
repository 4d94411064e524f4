"""The scenario registry: built-in scenarios by versioned id, as Gymnasium registers its envs.

A scenario id names a versioned experiment (``paper-pivot-v1``); its entry point builds a
runnable scenario from documented parameters. ``make(id, **overrides)`` checks every override
against the scenario's parameter names and allowed values, so an unknown key or a bad value is a
:class:`ConfigError` naming the scenario and the field. A new behaviour gets a new version; an
id's meaning never changes.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

from safety_core.validation import ConfigError

SCENARIO_ID = re.compile(r"^[a-z0-9]+(?:-[a-z0-9]+)*-v\d+$")


class ScenarioResult(Protocol):
    """What every scenario run returns: worst values and whether the run is comparable."""

    @property
    def worst_true_deviation_m(self) -> float: ...


class Scenario(Protocol):
    def run(self, seed: int) -> Any: ...


@dataclass(frozen=True, slots=True)
class Parameter:
    """A scenario parameter: default, allowed values (a tuple of choices or a (low, high)
    range) and what it means."""

    default: Any
    allowed: tuple[Any, ...] | tuple[float, float]
    doc: str
    is_range: bool = False

    def check(self, scenario_id: str, name: str, value: Any) -> Any:
        if self.is_range:
            low, high = self.allowed
            if (
                isinstance(value, bool)
                or not isinstance(value, int | float)
                or not (low <= value <= high)
            ):
                raise ConfigError(
                    name, f"must be a number in [{low}, {high}], got {value!r}", scenario_id
                )
            return float(value)
        # 1 == True in Python: a yes/no parameter takes only true or false.
        if value not in self.allowed or isinstance(value, bool) != isinstance(self.default, bool):
            choices = ", ".join(repr(a) for a in self.allowed)
            raise ConfigError(name, f"must be one of {choices}, got {value!r}", scenario_id)
        return value


@dataclass(frozen=True, slots=True)
class ScenarioSpec:
    id: str
    entry_point: Callable[..., Scenario]
    parameters: Mapping[str, Parameter]
    doc: str
    tags: tuple[str, ...] = field(default_factory=tuple)

    def resolve(self, overrides: Mapping[str, Any]) -> dict[str, Any]:
        for name in overrides:
            if name not in self.parameters:
                known = ", ".join(self.parameters)
                raise ConfigError(name, f"unknown parameter (allowed: {known})", self.id)
        return {
            name: parameter.check(self.id, name, overrides.get(name, parameter.default))
            for name, parameter in self.parameters.items()
        }


REGISTRY: dict[str, ScenarioSpec] = {}


def register(spec: ScenarioSpec) -> ScenarioSpec:
    if not SCENARIO_ID.match(spec.id):
        raise ValueError(f"scenario id {spec.id!r} must look like 'name-of-it-v1'")
    if spec.id in REGISTRY:
        raise ValueError(f"scenario id {spec.id!r} is already registered")
    REGISTRY[spec.id] = spec
    return spec


def spec(scenario_id: str) -> ScenarioSpec:
    _load_builtins()
    if scenario_id not in REGISTRY:
        known = ", ".join(sorted(REGISTRY))
        raise ConfigError("scenario", f"unknown scenario {scenario_id!r} (known: {known})")
    return REGISTRY[scenario_id]


def make(scenario_id: str, **overrides: Any) -> Scenario:
    """Build the scenario ``scenario_id`` with its parameters, ``overrides`` checked."""
    entry = spec(scenario_id)
    return entry.entry_point(**entry.resolve(overrides))


def scenario_ids() -> list[str]:
    _load_builtins()
    return sorted(REGISTRY)


def _load_builtins() -> None:
    # Registration happens on import of the modules that define them.
    from fault_scenarios import builtin_scenarios, paper_scenarios  # noqa: F401
