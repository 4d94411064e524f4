"""The search's default optimiser: Bayesian optimisation with a Gaussian process (optuna's
``GPSampler``).

A falsification search at a budget of tens of runs must both find the region where a
requirement fails and the worst case in it. A Gaussian process models the score itself, not
only which points rank best: its posterior mean says where the robustness is falling and its
variance where the box is still unexplored, and the (log) expected improvement weighs the two
for every point it asks. TPE (:mod:`fault_scenarios.campaigns.tpe_optimizer`) ranks the points
into good and bad and samples where the good ones are dense: once its first good region is
found it samples there, and a narrow harmful band elsewhere in the box (a slow drift on one of
four motors) is found only by chance. On the falsification benchmark's tuning seeds
(100-104) the Gaussian process alone was as bad as the best of PSY-TaLiRo's two optimizers in
34 of 35 cases, TPE then a local search in 29; docs/requirements_stl.md has the measured
figures of the default (the Gaussian process, severest faults first) on other seeds.

optuna's sampler: a Matérn-5/2 kernel with a length scale per dimension (fitted by maximum
likelihood under priors), a choice as a categorical dimension, log expected improvement,
optimised by L-BFGS-B from many starts, and a batch's later points conditioned on the earlier
ones still running (q-batch log expected improvement). ``deterministic_objective``: on common
random numbers a point's score is a deterministic function of it, so the model fits no
observation noise. Seeded from the search's seed and nothing else (its start-up points and the
acquisition's starts come from optuna's own seeded generators, torch's in double precision on
the CPU): the same seed takes the same path with any number of workers, on one machine; another
CPU may differ in the last bits of the fit, and so in a later point.

The start-up design's first batch is the box's severest faults (:func:`~fault_scenarios.
campaigns.search_space.severest_points`: every fault magnitude at its largest, either sign
where its range spans zero; the times, durations and choices drawn): what an engineer tries
first, and where a requirement that a large enough fault breaks is broken at once. The rest of
the start-up design is drawn uniformly. A model-free peer knows nothing of which values are
magnitudes; the bench does, as it does when it searches them on a log-like scale.

A run with no value to compare (a requirement that held vacuously, its robustness infinite:
its score is a stand-in of size ``unscored``) is told as an infinite score, which optuna clips to
the least harmful score the model has: a stand-in a million times the size of a real
robustness would flatten everything else the model knows, and a failed trial, left out of the
model, would be asked again.

"Largest is severest" is a first guess, not a law: a drift too slow for the monitors to see is
worse than a fast one, and a stiffness factor may be as severe at its small end. That is why it
is one batch of the start-up design and the model decides the rest.
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Sequence
from typing import Any

from fault_scenarios.campaigns.search_space import Dimension, severest_points
from fault_scenarios.campaigns.study_optimizer import StudyOptimizer, StudyParams
from safety_core.validation import ConfigError


def _hide_the_sequential_lbfgsb_notice() -> None:
    """optuna warns once per process that without the ``greenlet`` package its acquisition
    optimiser runs its starts one after another. That sequential path is the one this bench
    measured (with greenlet the fit differs in the last bits and was no more than 15 % faster),
    so the notice would only alarm a user; the search records whether greenlet is present."""
    logger = logging.getLogger("optuna._gp.batched_lbfgsb")
    if _not_the_greenlet_notice not in logger.filters:
        logger.addFilter(_not_the_greenlet_notice)


def _not_the_greenlet_notice(record: logging.LogRecord) -> bool:
    return "greenlet" not in record.getMessage()


class GpOptimizer(StudyOptimizer):
    """A study sampled by optuna's Gaussian-process sampler, seeded by ``seed``."""

    def __init__(
        self,
        dimensions: Sequence[Dimension],
        params: StudyParams,
        seed: int,
        *,
        unscored: float,
    ) -> None:
        import optuna

        try:
            import torch  # noqa: F401  (optuna imports it only at the first modelled point)
        except ImportError as error:
            raise ConfigError(
                "--optimizer",
                "gp needs torch (python -m pip install 'torch<2.14'); or choose tpe-cma",
            ) from error
        _hide_the_sequential_lbfgsb_notice()
        self.params = params
        with warnings.catch_warnings():
            # deterministic_objective is marked experimental in optuna 4-5; the search records
            # optuna's version beside its path.
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            sampler = optuna.samplers.GPSampler(
                seed=seed,
                n_startup_trials=params.startup,
                deterministic_objective=True,
            )
        super().__init__(dimensions, sampler, unscored=unscored, infinite_unscored=True)
        self.severest = severest_points(list(dimensions), params.batch)
        """The start-up design's first points (partial, in the search coordinates)."""
        for point in self.severest:
            self.study.enqueue_trial(point)

    def ask(self, count: int) -> list[dict[str, Any]]:
        with warnings.catch_warnings():
            # optuna notes each time it clips an unscored run's infinite score: meant, see above.
            warnings.filterwarnings("ignore", message="Clip non-finite values")
            return super().ask(count)
