"""An optuna study over a search space, asked and told in fixed batches: what the search's
optuna-based optimisers share (TPE, :mod:`fault_scenarios.campaigns.tpe_optimizer`; the
Gaussian process, :mod:`fault_scenarios.campaigns.gp_optimizer`), whichever sampler decides
the points.

Points are asked in batches of a fixed size (:attr:`StudyParams.batch`), each batch told in
run order once all its runs are in, so that the search takes the same path with any number of
workers: a point still running is a running trial to the sampler (TPE's constant liar counts it
as bad; the Gaussian process's batch acquisition conditions on it). The sampler is seeded from
the search's seed and nothing else; optuna keeps the study in memory.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from fault_scenarios.campaigns.search_space import Dimension
from safety_core.validation import ConfigError


@dataclass(frozen=True, kw_only=True, slots=True)
class StudyParams:
    batch: int = 2
    """Points asked before any of their scores is told: the search's parallelism (two, a
    two-core machine's). Fixed, not the number of workers, so that the path is the same with
    any number of workers; a smaller batch tells the sampler more often (on the falsification
    benchmark's tuning seeds, 2 beat 4 for TPE)."""
    startup: int = 8
    """Points drawn uniformly (in the search coordinates) before the sampler models the
    scores. (A scrambled Sobol design instead measured no better for TPE on the falsification
    benchmark's tuning seeds, so optuna's own draws are kept.)"""

    def __post_init__(self) -> None:
        if self.batch < 1:
            raise ConfigError("batch", f"must be at least 1, got {self.batch}")
        if self.startup < 1:
            raise ConfigError("startup", f"must be at least 1, got {self.startup}")


class StudyOptimizer:
    """An optuna study over a search space: :meth:`ask` points, :meth:`tell` their scores
    (larger is worse for the robot: the search maximises). ``unscored``: a score of at least
    this magnitude stands for a run with no value to compare (a requirement that held
    vacuously: robustness infinite); with ``infinite_unscored`` it is told as an infinite
    score of its sign, which a sampler that models values (the Gaussian process) clips to the
    least (most) harmful score it has, instead of as a value a million times a real one. (Not
    as a failed trial: a sampler leaves those out, and would ask the same point again.)"""

    def __init__(
        self,
        dimensions: Sequence[Dimension],
        sampler: Any,
        *,
        unscored: float = math.inf,
        infinite_unscored: bool = False,
    ) -> None:
        import optuna

        optuna.logging.set_verbosity(logging.WARNING)
        self.dimensions = list(dimensions)
        self.study = optuna.create_study(direction="maximize", sampler=sampler)
        self.unscored = unscored
        self.infinite_unscored = infinite_unscored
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
            if self.infinite_unscored and abs(value) >= self.unscored:
                value = math.copysign(math.inf, value)
            self.study.tell(trial, float(value))
        self._pending = []
