"""The search's default optimiser: TPE over the whole box, then CMA-ES from its best point.

A falsifier at a budget of tens of runs has two jobs: find the region where the requirement
fails (global: optuna's TPE over every dimension, choices included,
:mod:`fault_scenarios.campaigns.tpe_optimizer`), and then find the worst case in it (local).
TPE samples where good points are dense, which finds a region quickly but refines it slowly;
so the last part of the budget goes to CMA-ES (pycma, Hansen's reference implementation) started
at TPE's best point, over the continuous dimensions in the search coordinates with its choices
fixed (the motor that failed stays the motor). On common random numbers the objective is a
deterministic function of the point, which is what a local evolution strategy needs.

CMA-ES draws its samples from the search's own generator (``randn``, from
``default_rng([state, 2])``, ``state`` being the optimiser seed the search derives from its own
seed), never numpy's global one (its ``seed`` option, which would reseed it, is off), and
writes no files. Its population is the search's batch, so the path, like TPE's, is the same with
any number of workers.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fault_scenarios.campaigns.search_space import Dimension
from fault_scenarios.campaigns.tpe_optimizer import TpeOptimizer, TpeParams
from safety_core.validation import ConfigError


@dataclass(frozen=True, kw_only=True, slots=True)
class FalsifierParams:
    tpe: TpeParams = field(default_factory=TpeParams)
    global_share: float = 0.6
    """The share of the budget TPE spends before CMA-ES refines its best point (rounded up to
    whole batches, and never less than TPE's start-up design and one modelled batch)."""
    sigma_fraction: float = 0.05
    """CMA-ES's initial step, as a fraction of each continuous dimension's range."""

    def __post_init__(self) -> None:
        if not 0.0 < self.global_share <= 1.0:
            raise ConfigError("global_share", f"must be in (0, 1], got {self.global_share}")
        if not 0.0 < self.sigma_fraction <= 0.5:
            raise ConfigError("sigma_fraction", f"must be in (0, 0.5], got {self.sigma_fraction}")

    def global_runs(self, budget: int) -> int:
        batch = self.tpe.batch
        share = math.ceil(self.global_share * budget / batch) * batch
        return max(share, self.tpe.startup + batch)


class CmaRefinement:
    """CMA-ES over the continuous dimensions from ``incumbent``, its choices held."""

    def __init__(
        self,
        dimensions: Sequence[Dimension],
        incumbent: dict[str, Any],
        population: int,
        sigma_fraction: float,
        rng: np.random.Generator,
    ) -> None:
        import cma

        self.incumbent = dict(incumbent)
        self.moving = [
            d for d in dimensions if not d.categorical and d.search_bounds[1] > d.search_bounds[0]
        ]
        low = np.array([d.search_bounds[0] for d in self.moving])
        high = np.array([d.search_bounds[1] for d in self.moving])
        start = np.clip([d.to_search(incumbent[d.key]) for d in self.moving], low, high)
        options = {
            "bounds": [low.tolist(), high.tolist()],
            "CMA_stds": (high - low).tolist(),
            "popsize": population,
            "seed": math.nan,  # never reseed numpy's global generator
            "randn": lambda lam, n: rng.standard_normal((int(lam), int(n))),
            "verbose": -9,
            "verb_log": 0,
            "verb_disp": 0,
        }
        self.strategy = cma.CMAEvolutionStrategy(start.tolist(), sigma_fraction, options)
        self._asked: list[np.ndarray] = []

    def ask(self, count: int) -> list[dict[str, Any]]:
        self._asked = self.strategy.ask()
        points = []
        for x in self._asked[:count]:
            point = dict(self.incumbent)
            for dimension, u in zip(self.moving, x, strict=True):
                point[dimension.key] = dimension.from_search(float(u))
            points.append(point)
        return points

    def tell(self, points: Sequence[dict[str, Any]], scores: Sequence[float]) -> None:
        if len(scores) == len(self._asked):  # a partial last batch ends the search anyway
            self.strategy.tell(self._asked, [-float(s) for s in scores])  # CMA-ES minimises


class Falsifier:
    """TPE for :meth:`FalsifierParams.global_runs`, then CMA-ES from the best point so far."""

    def __init__(
        self, dimensions: Sequence[Dimension], params: FalsifierParams, budget: int, seed: int
    ) -> None:
        self.dimensions = list(dimensions)
        self.params = params
        self.global_runs = params.global_runs(budget)
        self.tpe = TpeOptimizer(self.dimensions, params.tpe, seed)
        self._rng = np.random.default_rng([seed, 2])
        self.refinement: CmaRefinement | None = None
        self._told = 0
        self._best: tuple[float, dict[str, Any]] | None = None
        self.local = any(not d.categorical for d in self.dimensions)

    def ask(self, count: int) -> list[dict[str, Any]]:
        if self._told < self.global_runs or not self.local or self._best is None:
            return self.tpe.ask(count)
        if self.refinement is None:
            self.refinement = CmaRefinement(
                self.dimensions,
                self._best[1],
                self.params.tpe.batch,
                self.params.sigma_fraction,
                self._rng,
            )
        return self.refinement.ask(count)

    def tell(self, points: Sequence[dict[str, Any]], scores: Sequence[float]) -> None:
        if self.refinement is None:
            self.tpe.tell(points, scores)
        else:
            self.refinement.tell(points, scores)
        for point, value in zip(points, scores, strict=True):
            if self._best is None or value > self._best[0]:
                self._best = (float(value), dict(point))
        self._told += len(points)
