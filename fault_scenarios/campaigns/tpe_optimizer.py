"""The worst-case search's default optimiser: optuna's tree-structured Parzen estimator (TPE).

TPE suits what a falsification search of this bench is: small budgets (tens of runs), a few
dimensions, categorical choices (which motor) beside continuous values, and an objective with
no gradient (a run of the stochastic plant, on common random numbers). It models the density of
the best points and of the rest and asks where their ratio is highest; ``multivariate`` models
the dimensions jointly, so that a narrow window in one value (a drift slow enough to slip under
the monitors) is found together with the others.

Points are asked in batches of a fixed size (:attr:`TpeParams.batch`), each batch told in run
order once all its runs are in (a point still running counts as bad: optuna's constant liar),
so that the search takes the same path with any number of workers. optuna's sampler is seeded
from the search's seed and nothing else; optuna keeps the study in memory.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from fault_scenarios.campaigns.search_space import Dimension
from safety_core.validation import ConfigError


@dataclass(frozen=True, kw_only=True, slots=True)
class TpeParams:
    batch: int = 2
    """Points asked before any of their scores is told: the search's parallelism (two, a
    two-core machine's). Fixed, not the number of workers, so that the path is the same with
    any number of workers; a smaller batch tells TPE more often (on the falsification
    benchmark's tuning seeds, 2 beat 4)."""
    startup: int = 8
    """Points drawn uniformly (in the search coordinates) before TPE models the scores. (A
    scrambled Sobol design instead measured no better on the falsification benchmark's tuning
    seeds, so optuna's own draws are kept.)"""

    def __post_init__(self) -> None:
        if self.batch < 1:
            raise ConfigError("batch", f"must be at least 1, got {self.batch}")
        if self.startup < 1:
            raise ConfigError("startup", f"must be at least 1, got {self.startup}")


class TpeOptimizer:
    """An optuna study over a search space: :meth:`ask` points, :meth:`tell` their scores
    (larger is worse for the robot: the search maximises)."""

    def __init__(self, dimensions: Sequence[Dimension], params: TpeParams, seed: int) -> None:
        import optuna

        optuna.logging.set_verbosity(logging.WARNING)
        self.dimensions = list(dimensions)
        self.params = params
        sampler = optuna.samplers.TPESampler(
            seed=seed,
            n_startup_trials=params.startup,
            multivariate=True,
            constant_liar=True,
        )
        self.study = optuna.create_study(direction="maximize", sampler=sampler)
        self._pending: list[Any] = []

    def ask(self, count: int) -> list[dict[str, Any]]:
        import optuna

        for trial in self._pending:  # asked and never told (its run was lost): not a score
            self.study.tell(trial, state=optuna.trial.TrialState.FAIL)
        self._pending = []
        points = []
        for _ in range(count):
            trial = self.study.ask()
            point: dict[str, Any] = {}
            for dimension in self.dimensions:
                if dimension.categorical:
                    # By index: optuna's categories must be plain scalars.
                    index = trial.suggest_categorical(
                        dimension.key, list(range(len(dimension.choices)))
                    )
                    point[dimension.key] = dimension.choices[int(index)]
                else:
                    low, high = dimension.search_bounds
                    point[dimension.key] = dimension.from_search(
                        trial.suggest_float(dimension.key, low, high)
                    )
            self._pending.append(trial)
            points.append(point)
        return points

    def tell(self, points: Sequence[dict[str, Any]], scores: Sequence[float]) -> None:
        """The scores of the last asked ``points``, in the order they were asked."""
        if len(points) != len(self._pending) or len(scores) != len(points):
            raise ValueError("tell() takes the scores of exactly the points last asked")
        for trial, value in zip(self._pending, scores, strict=True):
            self.study.tell(trial, float(value))
        self._pending = []
