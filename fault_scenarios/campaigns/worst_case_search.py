"""Worst-case search: a seeded cross-entropy method over a scenario's fault distributions.

Monte Carlo samples a scenario's distributions as written; the search treats their supports as
a box to explore and maximises the run's worst true RCM deviation. Each generation samples a
population from the current sampling distribution (independent Gaussians for continuous
parameters, clipped to their support, magnitudes on a log-like scale (:class:`Dimension`);
categorical probabilities for choices), keeps the elite
fraction with the largest deviations, and moves the sampling distribution towards them
(smoothed, with a floor on the spread so that it never collapses to a point). The first
generation samples the supports uniformly, as Monte Carlo would.

Everything is seeded: the generations' draws come from ``SeedSequence([seed, 0])``, and every
run simulates with the one seed ``run_seed(seed, scenario, 0)`` (common random numbers: the
search compares fault values on the same plant and noise, not luck); a population is judged only
once all its runs are in, in run order, so the search takes the same path with any number of
workers.
Runs are stored like a campaign's (one row each, the chosen values in ``search_point``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fault_scenarios.campaigns.campaign import (
    RunRecord,
    RunSpec,
    ScenarioRef,
    config_hash,
    run_seed,
)
from fault_scenarios.campaigns.runner import (
    CampaignConfig,
    Progress,
    _execute,
    _identity,
    summarise,
    write_summary,
)
from fault_scenarios.campaigns.store import CampaignStore
from fault_scenarios.faults.distributions import Choice, Fixed, Normal, Uniform
from fault_scenarios.faults.taxonomy import FAULT_TYPES
from fault_scenarios.scenarios.fault_scenario import FaultScenario
from safety_core.validation import ConfigError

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


@dataclass(frozen=True, slots=True)
class CrossEntropyParams:
    population: int = 10
    elite_fraction: float = 0.3
    smoothing: float = 0.7
    """Weight of the elites' statistics against the previous distribution's."""
    min_spread: float = 0.002
    """Floor on a continuous dimension's standard deviation, as a fraction of its range."""

    def __post_init__(self) -> None:
        if self.population < 2:
            raise ConfigError("population", f"must be at least 2, got {self.population}")
        if not 0.0 < self.elite_fraction <= 1.0:
            raise ConfigError("elite_fraction", f"must be in (0, 1], got {self.elite_fraction}")


class CrossEntropyMethod:
    """The sampling distribution and its update; pure given its generator."""

    def __init__(
        self, dimensions: Sequence[Dimension], params: CrossEntropyParams, rng: np.random.Generator
    ) -> None:
        self.dimensions = list(dimensions)
        self.params = params
        self.rng = rng
        self.generation = 0
        bounds = [d.search_bounds for d in self.dimensions]
        self.mean = np.array([(low + high) / 2.0 for low, high in bounds])
        self.std = np.array([(high - low) / 2.0 for low, high in bounds])
        self.probabilities = [
            np.full(len(d.choices), 1.0 / len(d.choices)) if d.categorical else None
            for d in self.dimensions
        ]

    def ask(self, count: int) -> list[dict[str, Any]]:
        points = []
        for _ in range(count):
            point: dict[str, Any] = {}
            for i, dimension in enumerate(self.dimensions):
                if dimension.categorical:
                    choice = self.rng.choice(len(dimension.choices), p=self.probabilities[i])
                    point[dimension.key] = dimension.choices[int(choice)]
                elif self.generation == 0:
                    low, high = dimension.search_bounds
                    point[dimension.key] = dimension.from_search(self.rng.uniform(low, high))
                else:
                    u = float(self.rng.normal(self.mean[i], self.std[i]))
                    point[dimension.key] = dimension.from_search(u)
            points.append(point)
        return points

    def tell(
        self,
        points: Sequence[dict[str, Any]],
        scores: Sequence[float],
        weights: Sequence[float] | None = None,
        elite_count: int | None = None,
    ) -> None:
        """Move the sampling distribution towards the ``elite_count`` best-scoring points
        (default: the elite fraction). ``weights`` (the rare-event estimator's likelihood
        ratios) weight the elites' statistics; without them every elite counts once."""
        params = self.params
        if elite_count is None:
            elite_count = max(1, math.ceil(params.elite_fraction * len(points)))
        order = np.argsort(-np.asarray(scores, dtype=float), kind="stable")[:elite_count]
        elites = [points[k] for k in order]
        elite_weights = None if weights is None else np.asarray(weights, dtype=float)[order]
        alpha = params.smoothing
        for i, dimension in enumerate(self.dimensions):
            if dimension.categorical:
                counts = np.array(
                    [
                        sum(
                            1.0 if elite_weights is None else float(elite_weights[k])
                            for k, e in enumerate(elites)
                            if e[dimension.key] == c
                        )
                        for c in dimension.choices
                    ],
                    dtype=float,
                )
                target = counts / counts.sum()
                mixed = alpha * target + (1.0 - alpha) * self.probabilities[i]
                self.probabilities[i] = mixed / mixed.sum()
                continue
            values = np.array([dimension.to_search(e[dimension.key]) for e in elites])
            low, high = dimension.search_bounds
            floor = params.min_spread * (high - low)
            if elite_weights is None:
                centre = values.mean()
                spread = values.std() if len(values) > 1 else self.std[i] / 2.0
            else:
                centre = float(np.average(values, weights=elite_weights))
                deviation = np.average((values - centre) ** 2, weights=elite_weights)
                spread = math.sqrt(deviation) if len(values) > 1 else self.std[i] / 2.0
            self.mean[i] = alpha * centre + (1.0 - alpha) * self.mean[i]
            self.std[i] = max(floor, alpha * spread + (1.0 - alpha) * self.std[i])
        self.generation += 1


DEVIATION = "deviation"
"""The default objective: the run's worst true RCM deviation."""


@dataclass(frozen=True, slots=True)
class SearchOutcome:
    summary: dict[str, Any]
    best: RunRecord
    ran: int
    objective: str = "deviation"


def run_search(
    scenario: ScenarioRef,
    budget: int,
    seed: int,
    directory: str | Path,
    workers: int = 1,
    params: CrossEntropyParams | None = None,
    progress: Progress | None = None,
    objective: str = DEVIATION,
) -> SearchOutcome:
    """Spend ``budget`` runs maximising ``objective`` of ``scenario``: the worst true RCM
    deviation (``deviation``), or the worst value of a requirement the scenario checks
    (``DEPTH-LIMIT``: the deepest the tip went)."""
    if budget < 1:
        raise ConfigError("--budget", f"must be at least 1, got {budget}")
    built = scenario.build()
    if not isinstance(built, FaultScenario):
        raise ConfigError("SCENARIO", f"{scenario.key} has no fault distributions to search")
    if objective != DEVIATION and objective not in built.requirements:
        allowed = ", ".join((DEVIATION, *built.requirements))
        raise ConfigError("--objective", f"must be one of {allowed}, got {objective!r}")
    dimensions = search_space(built)
    if not dimensions:
        raise ConfigError("SCENARIO", f"{scenario.key} leaves no fault value to chance")
    params = params or CrossEntropyParams(population=max(4, min(20, budget // 4)))
    store = CampaignStore(directory)
    store.check_free()
    if store.exists():
        raise ConfigError("--out", f"{directory} already holds results: use another directory")
    config = CampaignConfig((scenario,), budget, seed, workers=workers)
    method = CrossEntropyMethod(dimensions, params, np.random.default_rng([seed, 0]))
    # Common random numbers: every point is judged on the same plant and noise, so that the
    # search compares fault values, not luck.
    plant_seed = run_seed(seed, scenario.key, 0)
    started = time.perf_counter()
    records: list[RunRecord] = []
    with store.open():
        identity = _identity(config)
        identity.update(
            {
                "kind": "search",
                "budget": budget,
                "runs_per_scenario": budget,
                "config_hash": config_hash((scenario,), budget, seed) + "-search",
                "search": {
                    "objective": objective,
                    "method": "cross-entropy",
                    "population": params.population,
                    "elite_fraction": params.elite_fraction,
                    "dimensions": [d.key for d in dimensions],
                },
            }
        )
        store.write_identity(identity)
        while len(records) < budget:
            count = min(params.population, budget - len(records))
            points = method.ask(count)
            runs = [
                RunSpec(k, scenario, k, plant_seed, point)
                for k, point in enumerate(points, start=len(records))
            ]
            generation = sorted(_execute(runs, config), key=lambda r: r.run_id)
            for record in generation:
                store.add(record)
                records.append(record)
                if progress is not None:
                    progress(record, len(records), budget)
            scores = [score(r, objective) for r in generation]
            if len(generation) == len(points):
                method.tell(points, scores)
        store.write_identity({"wall_s": time.perf_counter() - started})
        summary = summarise(store)
    write_summary(directory, summary)
    best = max(records, key=lambda r: score(r, objective))
    return SearchOutcome(summary, best, len(records), objective)


def score(record: RunRecord, objective: str) -> float:
    """What the search maximises for one run (-1 when the run has no such value)."""
    if objective == DEVIATION:
        value: float | None = record.worst_true_deviation_m
    else:
        verdict = next((v for v in record.verdicts if v["requirement"] == objective), None)
        value = None if verdict is None else verdict["worst"]
    return value if value is not None and math.isfinite(value) else -1.0
