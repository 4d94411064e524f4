"""``--optimizer tpe-cma``: TPE over the whole box, then a local search from its best point (the
search's default before the Gaussian process, :mod:`fault_scenarios.campaigns.gp_optimizer`).

A falsifier at a budget of tens of runs has two jobs: find the region where the requirement
fails (global: optuna's TPE over every dimension, choices included,
:mod:`fault_scenarios.campaigns.tpe_optimizer`), and then find the worst case in it (local).
TPE samples where good points are dense, which finds a region quickly but refines it slowly;
so the last part of the budget goes to a local search started at TPE's best point, over the
continuous dimensions in the search coordinates with its choices fixed (the motor that failed
stays the motor): CMA-ES (pycma, Hansen's reference implementation) over two or more, bisection
of the bracket the told points make about the best one over a single one
(:class:`BracketRefinement`). On common random numbers the objective is a deterministic function
of the point, which is what a local search needs.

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
from fault_scenarios.campaigns.study_optimizer import StudyParams
from fault_scenarios.campaigns.tpe_optimizer import TpeOptimizer
from safety_core.validation import ConfigError


@dataclass(frozen=True, kw_only=True, slots=True)
class FalsifierParams:
    tpe: StudyParams = field(default_factory=StudyParams)
    global_share: float = 0.6
    """The share of the budget TPE spends before the local search refines its best point
    (rounded up to whole batches, and never less than TPE's start-up design and one modelled
    batch)."""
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


def moving_dimensions(dimensions: Sequence[Dimension]) -> list[Dimension]:
    """The continuous dimensions a local search can move along (not a choice, not a point)."""
    return [d for d in dimensions if not d.categorical and d.search_bounds[1] > d.search_bounds[0]]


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
        self.moving = moving_dimensions(dimensions)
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


class BracketRefinement:
    """Bisection about the best point of a line: a one-dimensional box's local search.

    CMA-ES adapts its step from a population's spread, which two points a generation on one
    line hardly give (on encoder-drift-window-v1 it moved off TPE's best point and seldom came
    back nearer than the peers' luck). On a line the points told so far bracket a local optimum:
    the best one and its nearest told neighbours (a bound of the box where it has none, the
    bound itself tried first). Each point asked halves one side of that bracket, the wider side
    first, so that a batch of two halves the bracket, and the best point stays inside it: on
    a function continuous within the bracket the search converges on a local optimum to the
    precision of 2^-batches of the bracket (eight batches: 0.4 % of it). Deterministic: no
    draws. Holds the incumbent's choices, as :class:`CmaRefinement` does.
    """

    def __init__(
        self,
        dimension: Dimension,
        incumbent: dict[str, Any],
        told: Sequence[tuple[dict[str, Any], float]],
    ) -> None:
        self.dimension = dimension
        self.incumbent = dict(incumbent)
        self.low, self.high = dimension.search_bounds
        held = {k: v for k, v in incumbent.items() if k != dimension.key}
        self.line: list[tuple[float, float]] = [
            (self._coordinate(point), float(score))
            for point, score in told
            if all(point.get(k) == v for k, v in held.items())
        ] or [(self._coordinate(incumbent), -math.inf)]
        self._asked: list[float] = []

    def _coordinate(self, point: dict[str, Any]) -> float:
        u = self.dimension.to_search(point[self.dimension.key])
        return float(np.clip(u, self.low, self.high))

    def _targets(self, count: int) -> list[float]:
        best_u = max(self.line, key=lambda item: item[1])[0]
        below = [u for u, _ in self.line if u < best_u]
        above = [u for u, _ in self.line if u > best_u]
        # A side with no told point ends at the box's bound, which is tried before it is halved.
        left = max(below) if below else self.low
        right = min(above) if above else self.high
        targets = [self.low] if not below and best_u > self.low else []
        if not above and best_u < self.high:
            targets.append(self.high)
        targets = targets[:count]
        while len(targets) < count:
            if best_u - left >= right - best_u:
                left = 0.5 * (left + best_u)
                targets.append(left)
            else:
                right = 0.5 * (best_u + right)
                targets.append(right)
        return targets

    def ask(self, count: int) -> list[dict[str, Any]]:
        points = []
        self._asked = self._targets(count)
        for u in self._asked:
            point = dict(self.incumbent)
            point[self.dimension.key] = self.dimension.from_search(u)
            points.append(point)
        return points

    def tell(self, points: Sequence[dict[str, Any]], scores: Sequence[float]) -> None:
        # The coordinates asked, not read back from the values: a bound of a log-scaled box
        # need not survive the round trip exactly, and would then be asked again and again.
        self.line.extend(
            (u, float(score)) for u, score in zip(self._asked[: len(scores)], scores, strict=True)
        )


class Falsifier:
    """TPE for :meth:`FalsifierParams.global_runs`, then a local search from the best point so
    far: CMA-ES over two or more continuous dimensions, bisection of the bracket about it over
    one (:class:`BracketRefinement`)."""

    def __init__(
        self, dimensions: Sequence[Dimension], params: FalsifierParams, budget: int, seed: int
    ) -> None:
        self.dimensions = list(dimensions)
        self.params = params
        self.global_runs = params.global_runs(budget)
        self.tpe = TpeOptimizer(self.dimensions, params.tpe, seed)
        self._rng = np.random.default_rng([seed, 2])
        self.refinement: CmaRefinement | BracketRefinement | None = None
        self._told: list[tuple[dict[str, Any], float]] = []
        self._moving = moving_dimensions(self.dimensions)
        self.local_search = {0: "none", 1: "bisection"}.get(len(self._moving), "cma-es")
        """What refines TPE's best point: ``cma-es``, ``bisection`` (one continuous value) or
        ``none`` (nothing continuous to move: TPE spends the whole budget)."""

    def ask(self, count: int) -> list[dict[str, Any]]:
        if len(self._told) < self.global_runs or self.local_search == "none" or not self._told:
            return self.tpe.ask(count)
        if self.refinement is None:
            incumbent = max(self._told, key=lambda item: item[1])[0]
            if self.local_search == "bisection":
                self.refinement = BracketRefinement(self._moving[0], incumbent, self._told)
            else:
                self.refinement = CmaRefinement(
                    self.dimensions,
                    incumbent,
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
        self._told.extend(
            (dict(point), float(score)) for point, score in zip(points, scores, strict=True)
        )
