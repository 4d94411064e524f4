"""Rare-event estimation: the probability that a run of a scenario violates a requirement, below
what Monte Carlo resolves in the same number of runs.

The probability is Monte Carlo's: over the scenario's fault-value distributions (every value
its file leaves to chance, as the search sees them: :func:`estimation_inputs`) and the plant's
noise, the profile and whatever else a run draws from its own seed (a jerk's direction, a
dropout's times). The estimators (:mod:`.rare_event_math`) choose the fault values; every run
simulates with its own fresh seed ``run_seed(seed, scenario, run_id)``, so the rest is drawn as
the scenario draws it and is not reweighted. Two independent estimates, on disjoint runs and
generator streams of one ``SeedSequence``: cross-entropy importance sampling (runs ``0 ..
budget - 1``) and subset simulation on the requirement's margin (from ``budget`` on), its
cross-check.

Runs are stored like a campaign's (kind ``estimate``; each run's fault values in
``search_point``, so ``replay`` re-simulates it) as they finish. Both estimators are
deterministic given the margins they are sent, batch by batch in run order, so the estimate is
the same with any number of workers, local or on Dask, and a resume replays the algorithm from
the start, taking every stored run's margin instead of simulating it again (a stored run whose
seed or values differ from what the algorithm asks is another estimate: refused).
"""

from __future__ import annotations

import logging
import math
import time
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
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
from fault_scenarios.campaigns.rare_event_math import (
    Batch,
    Estimate,
    ImportanceSamplingParams,
    Input,
    SubsetParams,
    drive,
    importance_sampling,
    subset_simulation,
)
from fault_scenarios.campaigns.runner import (
    CampaignConfig,
    Progress,
    _connect,
    _execute,
    _git_revision,
    _identity,
    package_version,
    summarise,
    write_summary,
)
from fault_scenarios.campaigns.search_space import search_space
from fault_scenarios.campaigns.store import CampaignStore
from fault_scenarios.faults.distributions import Choice, Normal, Uniform
from fault_scenarios.faults.taxonomy import FAULT_TYPES, MAX_PROGRESS, MAX_TIME_S
from fault_scenarios.scenarios.fault_scenario import FaultScenario
from safety_core.validation import ConfigError

LOGGER = logging.getLogger(__name__)
KIND = "estimate"
ALGORITHM_VERSION = 5
"""Part of an estimate's identity: a resume must run the same algorithm."""


def estimation_inputs(scenario: FaultScenario) -> list[Input]:
    """The fault values ``scenario`` leaves to chance, with their nominal distributions: the
    search's dimensions (:func:`search_space`), a normal one widened to its mean +- 10
    standard deviations (the search looks within 3) and clipped to its parameter's range as
    the scenario's sampler clips it."""
    dimensions = {d.key: d for d in search_space(scenario)}
    inputs: list[Input] = []
    for index, fault in enumerate(scenario.file.faults):
        docs = FAULT_TYPES[f"{fault.channel}.{fault.type}"].parameters
        entries: list[tuple[str, Any, tuple[float, float]]] = [
            (
                name,
                distribution,
                (docs[name].low, docs[name].high) if name in docs else (-math.inf, math.inf),
            )
            for name, distribution in fault.parameters.items()
        ]
        entries.append(("duration_s", fault.duration_s, (0.0, math.inf)))
        if fault.trigger.kind != "mode":
            high = MAX_PROGRESS if fault.trigger.kind == "progress" else MAX_TIME_S
            entries.append(("trigger", fault.trigger.value, (0.0, high)))
        for name, distribution, clip in entries:
            key = f"{index}.{name}"
            dimension = dimensions.get(key)
            if dimension is None or not isinstance(distribution, Uniform | Normal | Choice):
                continue
            if isinstance(distribution, Normal):
                inputs.append(Input.of(key, distribution, clip, magnitude=dimension.magnitude))
            else:
                inputs.append(Input(dimension=dimension, nominal=distribution, clip=clip))
    return inputs


@dataclass(frozen=True, kw_only=True, slots=True)
class EstimateConfig:
    scenario: ScenarioRef
    requirement: str
    budget: int
    """Runs for each method (importance sampling uses them all; subset simulation at most)."""
    seed: int = 0
    workers: int = 1
    scheduler: str | None = None
    requested: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.budget < 40:
            raise ConfigError("--budget", f"must be at least 40, got {self.budget}")
        if self.seed < 0:
            raise ConfigError("--seed", f"must be a non-negative integer, got {self.seed}")
        if self.workers < 1:
            raise ConfigError("--workers", f"must be at least 1, got {self.workers}")

    @property
    def importance_params(self) -> ImportanceSamplingParams:
        return ImportanceSamplingParams.for_budget(self.budget)

    @property
    def subset_params(self) -> SubsetParams:
        return SubsetParams.for_budget(self.budget)

    @property
    def config_hash(self) -> str:
        base = config_hash((self.scenario,), self.budget, self.seed)
        return f"{base}-estimate-{self.requirement}-v{ALGORITHM_VERSION}"

    def campaign(self) -> CampaignConfig:
        return CampaignConfig(
            (self.scenario,),
            2 * self.budget,
            self.seed,
            workers=self.workers,
            scheduler=self.scheduler,
            requested=self.requested,
        )


@dataclass(frozen=True, kw_only=True, slots=True)
class RareEventResult:
    scenario: str
    requirement: str
    budget: int
    seed: int
    importance: Estimate
    """The estimate (runs ``0 .. budget - 1``)."""
    subset: Estimate
    """Its independent cross-check (runs from ``budget`` on)."""
    run_offset: Mapping[str, int] = field(default_factory=dict)

    @property
    def agree(self) -> bool:
        """Whether the two 95 % intervals overlap (False when the cross-check has none)."""
        a, b = self.importance, self.subset
        if None in (a.ci_low, a.ci_high, b.ci_low, b.ci_high):
            return False
        return a.ci_low <= b.ci_high and b.ci_low <= a.ci_high  # type: ignore[operator]

    @property
    def degenerate(self) -> bool:
        return bool(self.importance.diagnostics.get("degenerate", True))

    @property
    def trustworthy(self) -> bool:
        """The weights did not degenerate and the cross-check agrees."""
        return not self.degenerate and self.agree

    def as_dict(self) -> dict[str, Any]:
        importance = self.importance.as_dict()
        subset = self.subset.as_dict()
        offset = self.run_offset.get("subset", self.budget)
        subset["failing_runs"] = [offset + k for k in subset["failing_runs"]]
        return {
            "scenario": self.scenario,
            "requirement": self.requirement,
            "budget": self.budget,
            "seed": self.seed,
            "probability": importance["probability"],
            "ci_low": importance["ci_low"],
            "ci_high": importance["ci_high"],
            "confidence": 0.95,
            "runs": importance["runs"],
            "runs_total": importance["runs"] + subset["runs"],
            "method": importance["method"],
            "failing_runs": importance["failing_runs"],
            "diagnostics": importance["diagnostics"],
            "assumptions": importance["assumptions"],
            "cross_check": subset,
            "agree": self.agree,
            "degenerate": self.degenerate,
            "trustworthy": self.trustworthy,
            "randomised": (
                "the proposal chooses the fault values of the scenario's distributions; the "
                "plant noise, the profile and every other draw of a run come from its own "
                "fresh seed, as Monte Carlo's do, and are not reweighted"
            ),
        }


class _Evaluator:
    """Turns an estimator's batches into runs: stored ones read back, the rest executed,
    stored as they finish, margins returned in batch order."""

    def __init__(
        self,
        config: EstimateConfig,
        store: CampaignStore,
        first_run_id: int,
        client: Any,
        progress: Progress | None,
        total: int,
    ) -> None:
        self.config = config
        self.store = store
        self.next_run_id = first_run_id
        self.client = client
        self.progress = progress
        self.total = total
        self.stored = {r.run_id: r for r in store.records()}
        self.campaign = config.campaign()

    def __call__(self, batch: Batch) -> np.ndarray:
        config = self.config
        specs = []
        for point in batch.points:
            run_id = self.next_run_id
            self.next_run_id += 1
            seed = run_seed(config.seed, config.scenario.key, run_id)
            specs.append(RunSpec(run_id, config.scenario, run_id, seed, dict(point)))
        records: dict[int, RunRecord] = {}
        pending = []
        for spec in specs:
            stored = self.stored.get(spec.run_id)
            if stored is None:
                pending.append(spec)
                continue
            if stored.seed != spec.seed or stored.parameters.get("search_point") != dict(
                spec.point or {}
            ):
                raise ConfigError(
                    "--resume",
                    f"{self.store.directory} run {spec.run_id} was stored with other fault "
                    "values or another seed than this estimate asks: another estimate, or "
                    "other code; use another --out",
                )
            records[spec.run_id] = stored
        for record in _execute(pending, self.campaign, self.client):
            self.store.add(record)
            records[record.run_id] = record
            if self.progress is not None:
                self.progress(record, len(self.store.stored_run_ids()), self.total)
        return np.array([margin_of(records[s.run_id], config.requirement) for s in specs])


def margin_of(record: RunRecord, requirement: str) -> float:
    """A run's margin to ``requirement`` (its limit minus its worst value), as the estimators
    take it: ``<= 0`` exactly when the run violates it; +inf where it does not apply."""
    verdict = next((v for v in record.verdicts if v["requirement"] == requirement), None)
    if verdict is None or not verdict["applicable"]:
        return math.inf
    margin = verdict["margin"]
    if not verdict["passed"]:
        return -math.inf if margin is None else min(float(margin), -0.0)
    if margin is None:
        return math.inf
    # A pass at a margin of exactly zero stays a pass.
    return float(margin) if margin > 0.0 else math.ulp(0.0)


def check_estimable(config: EstimateConfig) -> tuple[FaultScenario, list[Input]]:
    """The scenario and its inputs, or bad input naming what is wrong."""
    built = config.scenario.build()
    if not isinstance(built, FaultScenario):
        raise ConfigError("SCENARIO", f"{config.scenario.key} has no fault distributions")
    if config.requirement not in built.requirements:
        allowed = ", ".join(built.requirements)
        raise ConfigError(
            "--requirement",
            f"{config.scenario.key} checks {allowed}; got {config.requirement!r}",
        )
    inputs = estimation_inputs(built)
    if not inputs:
        raise ConfigError("SCENARIO", f"{config.scenario.key} leaves no fault value to chance")
    return built, inputs


def run_estimate(
    config: EstimateConfig,
    directory: str | Path,
    resume: bool = False,
    progress: Progress | None = None,
) -> RareEventResult:
    """Estimate P(a run of the scenario violates the requirement) into ``directory``."""
    _, inputs = check_estimable(config)
    store = CampaignStore(directory)
    store.check_free()
    if store.exists() and not resume:
        raise ConfigError(
            "--out", f"{directory} already holds results: pass --resume or another directory"
        )
    client = _connect(config.scheduler) if config.scheduler is not None else None
    started = time.perf_counter()
    importance_stream, subset_stream = np.random.SeedSequence(
        [config.seed, zlib.crc32(config.scenario.key.encode()), ALGORITHM_VERSION]
    ).spawn(2)
    try:
        with store.open():
            store.check_same_campaign(config.config_hash, package_version(), _git_revision())
            if not store.identity():
                identity = _identity(config.campaign())
                identity.update(
                    {
                        "kind": KIND,
                        "budget": config.budget,
                        "config_hash": config.config_hash,
                        "estimate": {
                            "requirement": config.requirement,
                            "budget": config.budget,
                            "inputs": [i.key for i in inputs],
                            "methods": ["cross-entropy importance sampling", "subset simulation"],
                            "result": None,
                        },
                    }
                )
                store.write_identity(identity)
            total = 2 * config.budget
            importance = drive(
                importance_sampling(
                    inputs,
                    config.budget,
                    np.random.default_rng(importance_stream),
                    config.importance_params,
                ),
                _Evaluator(config, store, 0, client, progress, total),
            )
            subset = drive(
                subset_simulation(
                    inputs,
                    config.budget,
                    np.random.default_rng(subset_stream),
                    config.subset_params,
                ),
                _Evaluator(config, store, config.budget, client, progress, total),
            )
            result = RareEventResult(
                scenario=config.scenario.label,
                requirement=config.requirement,
                budget=config.budget,
                seed=config.seed,
                importance=importance,
                subset=subset,
                run_offset={"importance": 0, "subset": config.budget},
            )
            about = dict(store.identity()["estimate"])
            about["result"] = result.as_dict()
            previous_wall = float(store.identity().get("wall_s", 0.0))
            store.write_identity(
                {
                    "estimate": about,
                    # What was run is the plan: the summary counts the campaign complete.
                    "runs_per_scenario": len(store.stored_run_ids()),
                    "wall_s": previous_wall + time.perf_counter() - started,
                }
            )
            summary = summarise(store)
    finally:
        if client is not None:
            client.close()
    write_summary(directory, summary)
    LOGGER.info("estimate of %s %s: %s", config.scenario.key, config.requirement, result.as_dict())
    return result


def runs_for_relative_error(estimate: Mapping[str, Any], relative_error: float) -> float | None:
    """Runs a method would need for ``relative_error`` (the 95 % half-width over the
    estimate), scaled from the runs it used and the relative error it reached (the variance
    of each estimator falls as 1 / runs)."""
    probability = estimate.get("probability")
    low, high = estimate.get("ci_low"), estimate.get("ci_high")
    if not probability or low is None or high is None:
        return None
    reached = (high - low) / (2.0 * probability)
    return float(estimate["runs"] * (reached / relative_error) ** 2)


def monte_carlo_runs_for_relative_error(probability: float, relative_error: float) -> float:
    """Monte Carlo's runs for ``relative_error`` (95 % half-width over P, normal
    approximation to the binomial): ``z^2 (1 - P) / (P r^2)``."""
    from fault_scenarios.campaigns.rare_event_math import Z_95

    return Z_95**2 * (1.0 - probability) / (probability * relative_error**2)


def describe_inputs(inputs: Sequence[Input]) -> list[str]:
    return [f"{i.key} ~ {i.nominal.describe()}" for i in inputs]
