"""Worst-case search: falsification of a scenario's requirements over its fault distributions.

Monte Carlo samples a scenario's distributions as written; the search treats their supports as
a box to explore (:mod:`fault_scenarios.campaigns.search_space`) and looks for the run worst
for the robot: by default the largest worst true RCM deviation (``deviation``), or, with a
requirement's id, the lowest robustness of its STL formula
(:mod:`fault_scenarios.scenarios.stl_requirements`): a negative robustness is a falsifying
run. The optimiser (:data:`OPTIMIZERS`) is Bayesian optimisation with a Gaussian process over
the box (:mod:`fault_scenarios.campaigns.gp_optimizer`, the default), optuna's TPE followed by
a local search from its best point (CMA-ES, or bisection over a single continuous value:
:mod:`fault_scenarios.campaigns.falsifier`), TPE alone, or the cross-entropy method
(:mod:`fault_scenarios.campaigns.cross_entropy`); benchmarks/falsification.py measures them
against PSY-TaLiRo's.

Everything is seeded: the optimiser's draws come from ``SeedSequence([seed, 0])``, and every
run simulates with the one seed ``run_seed(seed, scenario, 0)`` (common random numbers: the
search compares fault values on the same plant and noise, not luck); a batch is judged only
once all its runs are in, in run order, so the search takes the same path with any number of
workers. Runs are stored like a campaign's (one row each, the chosen values in
``search_point``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from fault_scenarios.campaigns.campaign import (
    RunRecord,
    RunSpec,
    ScenarioRef,
    config_hash,
    run_seed,
)
from fault_scenarios.campaigns.cross_entropy import CrossEntropyMethod, CrossEntropyParams
from fault_scenarios.campaigns.falsifier import Falsifier, FalsifierParams
from fault_scenarios.campaigns.gp_optimizer import GpOptimizer
from fault_scenarios.campaigns.runner import (
    CampaignConfig,
    Progress,
    _execute,
    _identity,
    summarise,
    write_summary,
)
from fault_scenarios.campaigns.search_space import Dimension, search_space
from fault_scenarios.campaigns.store import CampaignStore
from fault_scenarios.campaigns.study_optimizer import StudyParams
from fault_scenarios.campaigns.tpe_optimizer import TpeOptimizer
from fault_scenarios.scenarios.fault_scenario import FaultScenario
from safety_core.validation import ConfigError

OPTIMIZERS = ("gp", "tpe-cma", "tpe", "cross-entropy")
"""``gp``: Bayesian optimisation with a Gaussian process (optuna's GPSampler) over the box (the
default, :mod:`fault_scenarios.campaigns.gp_optimizer`); ``tpe-cma``: optuna's TPE over the
box, then CMA-ES (bisection over a single continuous value) from its best point
(:mod:`fault_scenarios.campaigns.falsifier`; the default before the Gaussian process);
``tpe``: TPE alone; ``cross-entropy``: the bench's own cross-entropy method (before issue 24
the only one; kept for comparison, and for the rare-event estimator)."""
VACUOUS_ROBUSTNESS = 1.0e3
"""What a run in which the objective's formula held vacuously (robustness inf: stored as None)
scores as: above any real robustness; and the size of the score of a run with nothing to
compare (:func:`score`). TPE, CMA-ES and the cross-entropy method rank scores, so its size does
not matter to them; the Gaussian process, which models the values, reads such a score as the
least harmful of the runs it has (and its opposite as the most harmful)."""


class Optimizer(Protocol):
    def ask(self, count: int) -> list[dict[str, Any]]: ...

    def tell(self, points: list[dict[str, Any]], scores: list[float]) -> None: ...


def make_optimizer(
    name: str, dimensions: list[Dimension], budget: int, seed: int
) -> tuple[Optimizer, int, dict[str, Any]]:
    """The optimiser ``name`` over ``dimensions``, the batch it asks at a time, and its
    settings (for the search's record)."""
    state = int(np.random.SeedSequence([seed, 0]).generate_state(1)[0])
    study = StudyParams(startup=max(1, min(8, budget // 5)))
    if name == "gp":
        gp = GpOptimizer(dimensions, study, state, unscored=VACUOUS_ROBUSTNESS)
        severest = [
            {d.key: d.from_search(p[d.key]) for d in dimensions if d.key in p} for p in gp.severest
        ]
        settings = {"batch": study.batch, "startup": study.startup, "severest_first": severest}
        return gp, study.batch, settings
    if name == "tpe-cma":
        params = FalsifierParams(tpe=study)
        falsifier = Falsifier(dimensions, params, budget, state)
        settings = {
            "batch": study.batch,
            "startup": study.startup,
            "tpe_runs": min(budget, params.global_runs(budget)),
            "cma_sigma_fraction": params.sigma_fraction,
            "local_search": falsifier.local_search,
        }
        return falsifier, study.batch, settings
    if name == "tpe":
        settings = {"batch": study.batch, "startup": study.startup}
        return TpeOptimizer(dimensions, study, state), study.batch, settings
    if name == "cross-entropy":
        ce = CrossEntropyParams(population=max(4, min(20, budget // 4)))
        method = CrossEntropyMethod(dimensions, ce, np.random.default_rng([seed, 0]))
        settings = {"population": ce.population, "elite_fraction": ce.elite_fraction}
        return method, ce.population, settings
    raise ConfigError("--optimizer", f"must be one of {', '.join(OPTIMIZERS)}, got {name!r}")


DEVIATION = "deviation"
"""The default objective: the run's worst true RCM deviation."""


@dataclass(frozen=True, slots=True)
class SearchOutcome:
    summary: dict[str, Any]
    best: RunRecord
    ran: int
    objective: str = "deviation"
    first_falsified: int | None = None
    """The run index (0-based, in run order) of the first run that violated the objective's
    requirement (RCM-TRUE for ``deviation``); None: none did."""


def run_search(
    scenario: ScenarioRef,
    budget: int,
    seed: int,
    directory: str | Path,
    workers: int = 1,
    progress: Progress | None = None,
    objective: str = DEVIATION,
    optimizer: str = "gp",
) -> SearchOutcome:
    """Spend ``budget`` runs on the worst case of ``scenario``: the largest worst true RCM
    deviation (``deviation``), or the lowest STL robustness of a requirement the scenario
    checks (built-in or its file's own)."""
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
    method, batch, settings = make_optimizer(optimizer, dimensions, budget, seed)
    store = CampaignStore(directory)
    store.check_free()
    if store.exists():
        raise ConfigError("--out", f"{directory} already holds results: use another directory")
    config = CampaignConfig((scenario,), budget, seed, workers=workers)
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
                    "measure": "worst true deviation" if objective == DEVIATION else "robustness",
                    "method": optimizer,
                    **settings,
                    "dimensions": [d.key for d in dimensions],
                    "libraries": _optimizer_versions(),
                },
            }
        )
        store.write_identity(identity)
        while len(records) < budget:
            count = min(batch, budget - len(records))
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
    falsified = [k for k, r in enumerate(records) if falsifies(r, objective)]
    return SearchOutcome(
        summary, best, len(records), objective, falsified[0] if falsified else None
    )


def _optimizer_versions() -> dict[str, str]:
    """The versions the search's path depends on (a run's own figures do not)."""
    from importlib import metadata

    versions = {}
    # greenlet changes how optuna's Gaussian process optimises its acquisition (its starts
    # batched instead of in turn), and so the last bits of its path: recorded, present or not.
    for name in ("optuna", "cma", "torch", "scipy", "greenlet"):
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "absent"
    return versions


def score(record: RunRecord, objective: str) -> float:
    """What the search maximises for one run: the worst true deviation (-VACUOUS_ROBUSTNESS
    when the run has none), or minus the objective's robustness. A requirement that held
    without applying keeps its robustness: that of ``always (A implies B)`` whose A never came
    is how far A stayed from coming (VMAX-RESET's: how near d_rcm came to kappa eps), which is
    what a search for the run that brings A on needs."""
    if objective == DEVIATION:
        value = record.worst_true_deviation_m
        return value if value is not None and math.isfinite(value) else -VACUOUS_ROBUSTNESS
    return -robustness_of(record, objective)


def robustness_of(record: RunRecord, objective: str) -> float:
    """The robustness of requirement ``objective`` in the run (vacuous: a large number)."""
    verdict = next((v for v in record.verdicts if v["requirement"] == objective), None)
    value = None if verdict is None else verdict.get("robustness")
    if value is None:  # not finite: inf when it held vacuously, -inf when violated unboundedly
        failed = verdict is not None and verdict.get("stl_passed") is False
        return -VACUOUS_ROBUSTNESS if failed else VACUOUS_ROBUSTNESS
    return float(value)


def falsifies(record: RunRecord, objective: str) -> bool:
    """Whether the run violated the objective's requirement (by its STL verdict; RCM-TRUE's
    for ``deviation``)."""
    requirement = "RCM-TRUE" if objective == DEVIATION else objective
    verdict = next((v for v in record.verdicts if v["requirement"] == requirement), None)
    if verdict is None:
        return False
    stl = verdict.get("stl_passed")
    return not (verdict["passed"] if stl is None else stl)
