"""The cross-entropy method: a parametric sampling distribution over a search space, moved
towards the best-scoring points of each generation.

Per continuous dimension an independent Gaussian in the search coordinate (clipped to the
support), per choice categorical probabilities; each update moves them towards the elite
fraction (smoothed, with a floor on the spread so that it never collapses to a point). The first
generation samples the supports uniformly, as Monte Carlo would. The rare-event estimator
(:mod:`fault_scenarios.campaigns.rare_event_math`) fits its importance-sampling proposal with
it (the proposal needs a density, which a model-free optimiser has not); the worst-case search
offers it as ``--optimizer cross-entropy`` beside optuna's TPE.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from fault_scenarios.campaigns.search_space import Dimension
from safety_core.validation import ConfigError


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
