"""The space a search explores: every fault value a scenario leaves to chance, as a box.

A scenario's distributions are read as their supports (a normal's as three standard deviations
about its mean, within the parameter's documented range); a choice stays a set of categories.
Magnitudes spanning zero or many decades are searched on a log-like scale (:class:`Dimension`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from fault_scenarios.faults.distributions import Choice, Fixed, Normal, Uniform
from fault_scenarios.faults.taxonomy import FAULT_TYPES
from fault_scenarios.scenarios.fault_scenario import FaultScenario

MAGNITUDE_DECADES = 3.0
"""A support spanning zero, or more than this many decades, is searched on a log-like scale."""


@dataclass(frozen=True, slots=True)
class Dimension:
    """One searched value: ``key`` as :func:`campaign.apply_point` reads it.

    A continuous dimension whose support spans zero or many decades (a fault magnitude such as
    an encoder drift of +-5 mm/s) is searched in ``u = asinh(x / scale)``: evenly across orders
    of magnitude, where Monte Carlo, sampling it as written, almost never visits the small
    magnitudes at which faults slip under the monitors' thresholds."""

    key: str
    low: float = 0.0
    high: float = 0.0
    choices: tuple[Any, ...] = ()
    magnitude: bool = True
    """A fault's size (not a time, a duration or an index): may be searched on a log scale."""

    @property
    def categorical(self) -> bool:
        return bool(self.choices)

    @property
    def scale(self) -> float | None:
        largest = max(abs(self.low), abs(self.high))
        smallest = min(abs(self.low), abs(self.high))
        spans_zero = self.low < 0.0 < self.high
        many_decades = smallest > 0.0 and largest / smallest >= 10**MAGNITUDE_DECADES
        if not self.magnitude or largest == 0.0 or not (spans_zero or many_decades):
            return None
        return largest * 10**-MAGNITUDE_DECADES

    def to_search(self, value: float) -> float:
        scale = self.scale
        return value if scale is None else math.asinh(value / scale)

    def from_search(self, u: float) -> float:
        scale = self.scale
        value = u if scale is None else scale * math.sinh(u)
        return float(min(max(value, self.low), self.high))

    @property
    def search_bounds(self) -> tuple[float, float]:
        return self.to_search(self.low), self.to_search(self.high)


def search_space(scenario: FaultScenario) -> list[Dimension]:
    """Every fault value the scenario leaves to chance: its distributions' supports."""
    dimensions = []
    for index, fault in enumerate(scenario.file.faults):
        docs = FAULT_TYPES[f"{fault.channel}.{fault.type}"].parameters
        candidates: list[tuple[str, Any, tuple[float, float]]] = [
            (name, distribution, (docs[name].low, docs[name].high) if name in docs else (0, 4))
            for name, distribution in fault.parameters.items()
        ]
        candidates.append(("duration_s", fault.duration_s, (0.0, 1e6)))
        if fault.trigger.kind != "mode":
            high = 1.0 if fault.trigger.kind == "progress" else 1e6
            candidates.append(("trigger", fault.trigger.value, (0.0, high)))
        for name, distribution, (low, high) in candidates:
            key = f"{index}.{name}"
            if isinstance(distribution, Fixed):
                continue
            magnitude = name in docs
            if isinstance(distribution, Choice):
                dimensions.append(Dimension(key, choices=distribution.values))
            elif isinstance(distribution, Uniform):
                dimensions.append(
                    Dimension(key, distribution.low, distribution.high, magnitude=magnitude)
                )
            elif isinstance(distribution, Normal):
                spread = 3.0 * distribution.std
                dimensions.append(
                    Dimension(
                        key,
                        max(low, distribution.mean - spread),
                        min(high, distribution.mean + spread),
                        magnitude=magnitude,
                    )
                )
    return dimensions


def severest_points(dimensions: list[Dimension], count: int) -> list[dict[str, float]]:
    """Up to ``count`` partial points, in the search coordinates, with every fault magnitude at
    its largest size: the first guess at a fault's worst case, what an engineer tries first.

    The first point takes each magnitude's bound of the larger absolute value (the upper one on
    a tie). The second takes the opposite sign's bound of each magnitude whose range spans zero
    (a drift backwards as fast as forwards); where none does, it repeats the first, so that the
    values left out are drawn twice, unless nothing is left out (it would be the same point).
    Times, durations and choices are left out, for the optimiser to draw. None when the box has
    no continuous magnitude."""
    magnitudes = [d for d in dimensions if d.magnitude and not d.categorical and d.high > d.low]
    if not magnitudes or count < 1:
        return []
    drawn = any(d not in magnitudes and (len(d.choices) > 1 or d.high > d.low) for d in dimensions)

    def largest(d: Dimension) -> float:
        return d.high if abs(d.high) >= abs(d.low) else d.low

    first = {d.key: d.to_search(largest(d)) for d in magnitudes}
    points = [first]
    if any(d.low < 0.0 < d.high for d in magnitudes):
        opposite = {
            d.key: d.to_search(d.low if largest(d) == d.high else d.high)
            if d.low < 0.0 < d.high
            else first[d.key]
            for d in magnitudes
        }
        points.append(opposite)
    elif drawn:
        points.append(dict(first))
    return points[:count]
