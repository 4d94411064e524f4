"""optuna's tree-structured Parzen estimator (TPE) as a search optimiser, and the global phase
of ``--optimizer tpe-cma`` (:mod:`fault_scenarios.campaigns.falsifier`).

TPE suits small budgets, a few dimensions and categorical choices (which motor) beside
continuous values, with no gradient. It models the density of the best points and of the rest
and asks where their ratio is highest; ``multivariate`` models the dimensions jointly, so that
a narrow window in one value (a drift slow enough to slip under the monitors) is found together
with the others. A point still running counts as bad (optuna's constant liar). It ranks scores,
so the size of an unscored run's stand-in does not matter to it.
"""

from __future__ import annotations

from collections.abc import Sequence

from fault_scenarios.campaigns.search_space import Dimension
from fault_scenarios.campaigns.study_optimizer import StudyOptimizer, StudyParams


class TpeOptimizer(StudyOptimizer):
    """A study sampled by TPE, seeded by ``seed``."""

    def __init__(self, dimensions: Sequence[Dimension], params: StudyParams, seed: int) -> None:
        import optuna

        self.params = params
        sampler = optuna.samplers.TPESampler(
            seed=seed,
            n_startup_trials=params.startup,
            multivariate=True,
            constant_liar=True,
        )
        super().__init__(dimensions, sampler)
