"""Running a campaign's plan: in this process, on a local process pool or on a Dask cluster,
storing each run as it finishes, then summarising the directory.

Whatever executes the runs, results go to the store in the order they finish and the summary is
computed from the stored rows in run-id order, so it is the same for any number of workers,
local or Dask. An interrupted campaign keeps what finished; resuming runs only the rest.
"""

from __future__ import annotations

import json
import logging
import os
import platform
import signal
import subprocess
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from fault_scenarios.campaigns.campaign import (
    RunRecord,
    RunSpec,
    ScenarioRef,
    config_hash,
    execute_run,
    plan,
    user_requirements_of,
)
from fault_scenarios.campaigns.claims import CampaignClaims
from fault_scenarios.campaigns.configuration import campaign_configuration, configuration_of
from fault_scenarios.campaigns.reproducibility import tolerance_record
from fault_scenarios.campaigns.store import CampaignStore
from fault_scenarios.campaigns.trace_retention import DEFAULT_TRACES
from fault_scenarios.scenarios.requirements import REQUIREMENTS
from fault_scenarios.scenarios.residual_risk import ResidualRisk, residual_risks_of
from fault_scenarios.scenarios.scenario_file import declared_claims
from fault_scenarios.scenarios.stl_requirements import BUILTIN_FORMULAS, StlRequirement
from reports.campaign_results import CampaignResults, VerdictColumn
from reports.evidence import EXCEEDED, NOT_SHOWN, SHOWN, evidence_of
from safety_core.validation import ConfigError

LOGGER = logging.getLogger(__name__)
SUMMARY = "summary.json"
PASS, FAIL, ACCEPTED, INCONCLUSIVE = "pass", "fail", "accepted", "inconclusive"
"""A requirement's outcome in a scenario, and a scenario's or campaign's (pass, fail or
inconclusive): inconclusive when a target is set that the runs neither show nor refute."""
TARGET_OUTCOMES = {SHOWN: PASS, NOT_SHOWN: INCONCLUSIVE, EXCEEDED: FAIL}


@dataclass(frozen=True, slots=True)
class CampaignConfig:
    scenarios: tuple[ScenarioRef, ...]
    runs: int
    seed: int
    workers: int = 1
    scheduler: str | None = None
    """A Dask scheduler address (``tcp://host:port``); None runs locally."""
    requested: tuple[str, ...] = ()
    """The scenario ids, files or suites as the command line named them (for "reproduce
    this"; not part of the configuration hash)."""
    claims: CampaignClaims = field(default_factory=CampaignClaims)
    """Targets to show (:mod:`fault_scenarios.campaigns.claims`); given, they replace the
    stored ones, which they never change the runs of (not part of the configuration hash)."""

    def __post_init__(self) -> None:
        if self.runs < 1:
            raise ConfigError("--runs", f"must be at least 1, got {self.runs}")
        if self.seed < 0:
            raise ConfigError("--seed", f"must be a non-negative integer, got {self.seed}")
        if self.workers < 1:
            raise ConfigError("--workers", f"must be at least 1, got {self.workers}")
        if not self.scenarios:
            raise ConfigError("scenario", "name at least one scenario")
        labels = [s.label for s in self.scenarios]
        repeated = sorted({label for label in labels if labels.count(label) > 1})
        if repeated:
            raise ConfigError("scenario", f"named twice: {', '.join(repeated)}")

    @property
    def config_hash(self) -> str:
        return config_hash(self.scenarios, self.runs, self.seed)


@dataclass(frozen=True, slots=True)
class CampaignOutcome:
    summary: dict[str, Any]
    ran: int
    """Runs executed by this call (the rest were already stored)."""

    @property
    def passed(self) -> bool:
        return bool(self.summary["passed"])


Progress = Callable[[RunRecord, int, int], None]


def run_campaign(
    config: CampaignConfig,
    directory: str | Path,
    resume: bool = False,
    progress: Progress | None = None,
    traces: str = DEFAULT_TRACES,
) -> CampaignOutcome:
    """Run every stored-missing run of ``config`` into ``directory``, keeping the traces
    ``traces`` says (:mod:`~fault_scenarios.campaigns.trace_retention`); summarise it."""
    store = CampaignStore(directory, traces)
    store.check_free()
    if store.exists() and not resume:
        raise ConfigError(
            "--out", f"{directory} already holds a campaign: pass --resume or another directory"
        )
    # Reach the cluster before anything is written: a wrong address leaves no directory behind.
    client = _connect(config.scheduler) if config.scheduler is not None else None
    started = time.perf_counter()
    try:
        with store.open():
            store.check_same_code(package_version(), _git_revision())
            if resume_extends(store, config):
                _extend(store, config)
            store.check_same_campaign(config.config_hash, package_version(), _git_revision())
            if not store.identity():
                store.write_identity(_identity(config))
            stored_claims = CampaignClaims.from_dict(store.identity().get("claims"))
            claims = config.claims.over(stored_claims)
            if claims != stored_claims:
                store.write_identity({"claims": claims.as_dict()})
            runs = plan(config.scenarios, config.runs, config.seed)
            done = store.stored_run_ids()
            pending = [r for r in runs if r.run_id not in done]
            count = len(done)
            for record in _execute(pending, config, client):
                store.add(record)
                count += 1
                if progress is not None:
                    progress(record, count, len(runs))
            wall = time.perf_counter() - started
            previous_wall = float(store.identity().get("wall_s", 0.0))
            store.write_identity({"wall_s": previous_wall + wall})
            summary = summarise(store)
    finally:
        if client is not None:
            client.close()
    write_summary(directory, summary)
    return CampaignOutcome(summary, len(pending))


def resume_extends(store: CampaignStore, config: CampaignConfig) -> bool:
    """Whether resuming ``config`` into the open ``store`` extends the campaign stored there
    (the same scenarios, seed and settings with more runs per scenario). Fewer runs than
    stored is refused: a campaign is never cut down (its report would silently lose runs)."""
    identity = store.identity()
    stored_runs = identity.get("runs_per_scenario")
    if not identity or not isinstance(stored_runs, int) or identity.get("kind") == "search":
        return False
    if config_hash(config.scenarios, stored_runs, config.seed) != identity.get("config_hash"):
        return False  # another campaign altogether: check_same_campaign says so
    if config.runs < stored_runs:
        raise ConfigError(
            "--runs",
            f"{store.directory} holds {stored_runs} runs per scenario; --runs {config.runs} "
            f"would drop some: resume with --runs {stored_runs} or more",
        )
    return config.runs > stored_runs


def _extend(store: CampaignStore, config: CampaignConfig) -> None:
    """Renumber the stored runs into the larger plan. A run's seed depends on the campaign
    seed, its scenario and its index only (:func:`run_seed`), so the stored runs are exactly
    the runs the larger campaign would have run; only their scenario-major ids move."""
    identity = store.identity()
    stored_runs = int(identity["runs_per_scenario"])
    new_ids = {(r.scenario.key, r.index): r.run_id for r in plan(config.scenarios, config.runs, 0)}
    old = plan(config.scenarios, stored_runs, 0)
    LOGGER.info(
        "extending %s from %d to %d runs per scenario", store.directory, stored_runs, config.runs
    )
    store.renumber_runs(
        {r.run_id: new_ids[(r.scenario.key, r.index)] for r in old},
        {
            "runs_per_scenario": config.runs,
            "config_hash": config.config_hash,
            "extended_from": [*identity.get("extended_from", []), stored_runs],
        },
    )


def _execute(
    runs: Sequence[RunSpec], config: CampaignConfig, client: Any = None
) -> Iterable[RunRecord]:
    if not runs:
        return
    if client is not None:
        yield from _execute_dask(runs, client)
    elif config.workers == 1:
        for run in runs:
            yield execute_run(run)  # type: ignore[misc]
    else:
        yield from _execute_pool(runs, config.workers)


def _worker_setup(log_level: int) -> None:
    """A pool worker leaves Ctrl-C to the parent (which stores, cancels and stops it) and logs
    like the parent."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    logging.getLogger().setLevel(log_level)


def _execute_pool(runs: Sequence[RunSpec], workers: int) -> Iterable[RunRecord]:
    executor = ProcessPoolExecutor(
        max_workers=workers,
        initializer=_worker_setup,
        initargs=(logging.getLogger().getEffectiveLevel(),),
    )
    interrupted = False
    try:
        queue = iter(runs)
        running: set[Future[Any]] = set()
        # A bounded queue: an interrupt loses at most the runs in flight.
        for run in queue:
            running.add(executor.submit(execute_run, run))
            if len(running) >= 2 * workers:
                break
        while running:
            finished, running = wait(running, return_when=FIRST_COMPLETED)
            for future in finished:
                yield future.result()
                next_run = next(queue, None)
                if next_run is not None:
                    running.add(executor.submit(execute_run, next_run))
    except BaseException:
        interrupted = True
        raise
    finally:
        if interrupted:
            # Runs in flight are lost (they are not stored, so a resume runs them again); do
            # not wait for them.
            for process in list(getattr(executor, "_processes", {}).values()):
                process.terminate()
        # Wait even when interrupted: the workers are gone, so this only joins the pool's own
        # threads, which otherwise write into closed pipes and print tracebacks at exit.
        executor.shutdown(wait=True, cancel_futures=True)


SCHEDULER_TIMEOUT_S = 10.0
"""How long a campaign tries to reach its Dask scheduler before calling the address bad input
(Dask retries a refused connection until then)."""


def _connect(address: str) -> Any:
    """A Dask client for the scheduler at ``address`` (bad input if it cannot be reached)."""
    try:
        from distributed import Client
    except ImportError:  # pragma: no cover - distributed is a dependency
        raise ConfigError("--scheduler", "needs the 'distributed' package") from None
    try:
        return Client(address, timeout=SCHEDULER_TIMEOUT_S)
    except (OSError, TimeoutError, ValueError) as error:
        raise ConfigError("--scheduler", f"cannot reach {address} ({error})") from None


def _execute_dask(runs: Sequence[RunSpec], client: Any) -> Iterable[RunRecord]:
    from distributed import as_completed

    futures = client.map(execute_run, list(runs), pure=False)
    try:
        for future in as_completed(futures):
            yield future.result()
    finally:
        client.cancel(futures)


# -- identity and summary ---------------------------------------------------------------------


def _git_revision() -> str | None:
    here = Path(__file__).resolve().parent
    try:
        revision = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5
        )
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=here,
            capture_output=True,
            text=True,
            timeout=5,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    if revision.returncode != 0:
        return None
    return revision.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")


def package_version() -> str:
    try:
        return metadata.version("rcm-bench")
    except metadata.PackageNotFoundError:  # pragma: no cover - running from a source tree
        return "unknown"


def _identity(config: CampaignConfig) -> dict[str, Any]:
    return {
        "seed": config.seed,
        "runs_per_scenario": config.runs,
        "scenarios": [s.as_dict() for s in config.scenarios],
        "config_hash": config.config_hash,
        "package_version": package_version(),
        "git_revision": _git_revision(),
        "created_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": f"{platform.node()} {platform.machine()} {platform.python_version()} "
        f"({os.cpu_count()} cores)",
        "configuration": campaign_configuration(config.scenarios),
        "requested": list(config.requested),
    }


def summarise(store: CampaignStore) -> dict[str, Any]:
    """The campaign's summary from its stored runs (run-id order: worker-independent)."""
    identity = store.identity()
    # Read by column (one query per figure), as the reports read them: the summary of 100,000
    # runs takes seconds and megabytes, not a Python object per run and verdict.
    results = CampaignResults(store.directory, {}, version=store.version())
    table = results.table
    controller_faults = results.controller_faults()
    by_scenario = {
        label: _ScenarioTally.of_columns(results, label, controller_faults) for label in table.names
    }
    stored = len(table)
    simulated = 0.0
    for value in table.simulated_s.tolist():  # in run-id order, as the runs were added
        simulated += value
    declared, declared_claims, stated = _declarations(identity)
    searched = identity.get("kind", "campaign") != "campaign"
    claims = CampaignClaims.from_dict(identity.get("claims"))
    scenarios = {
        key: tally.summary(
            declared.get(key, ()),
            # A search's runs are chosen, not drawn: they estimate no probability.
            None if searched else (claims, *declared_claims.get(key, ({}, None))),
        )
        for key, tally in by_scenario.items()
    }
    catalogue = requirement_catalogue(stated)
    outcomes = {s["outcome"] for s in scenarios.values()}
    outcome = FAIL if FAIL in outcomes else INCONCLUSIVE if INCONCLUSIVE in outcomes else PASS
    expected = identity.get("runs_per_scenario", 0) * len(identity.get("scenarios", []))
    return {
        "seed": identity.get("seed"),
        "config_hash": identity.get("config_hash"),
        "package_version": identity.get("package_version"),
        "git_revision": identity.get("git_revision"),
        "created_utc": identity.get("created_utc"),
        "machine": identity.get("machine"),
        "reproducibility": {
            "platforms": identity.get("platforms") or {},
            "tolerance": tolerance_record(),
        },
        "configuration": configuration_of(identity),
        "runs_per_scenario": identity.get("runs_per_scenario"),
        "extended_from": identity.get("extended_from", []),
        "requested": identity.get("requested"),
        "kind": identity.get("kind", "campaign"),
        "search": identity.get("search"),
        # Only an estimate's (a campaign's summary keeps its keys).
        **({"estimate": identity["estimate"]} if identity.get("estimate") else {}),
        "runs": stored,
        "runs_planned": expected,
        "complete": stored == expected,
        "passed": outcome == PASS,
        "outcome": outcome,
        "claims": None if searched else claims.as_dict(),
        "simulated_s": float(simulated),
        "wall_s": float(identity.get("wall_s", 0.0)),
        "scenarios": scenarios,
        "residual_risks": [
            {
                "scenario": key,
                "requirement": name,
                "hazard": catalogue[name]["hazard"],
                **entry["residual_risk"],
                **_figures(entry),
            }
            for key, summary in scenarios.items()
            for name, entry in summary["requirements"].items()
            if entry.get("residual_risk") is not None
        ],
        "requirements": catalogue,
    }


def _declarations(
    identity: dict[str, Any],
) -> tuple[
    dict[str, tuple[ResidualRisk, ...]],
    dict[str, tuple[Mapping[str, float], float | None]],
    dict[str, dict[str, StlRequirement]],
]:
    """Each stored scenario's declared residual risks, its declared targets and confidence,
    and its file's own STL requirements, by the label its runs are stored under."""
    risks, claims, stated = {}, {}, {}
    for data in identity.get("scenarios", []):
        ref = ScenarioRef.from_dict(data)
        scenario = ref.build()
        if declared := residual_risks_of(scenario):
            risks[ref.label] = declared
        claims[ref.label] = declared_claims(scenario)
        if own := user_requirements_of(scenario):
            stated[ref.label] = dict(own)
    return risks, claims, stated


def requirement_catalogue(
    stated: Mapping[str, Mapping[str, StlRequirement]],
) -> dict[str, dict[str, Any]]:
    """Every requirement a report may name: the built-ins, each with its STL formula, and the
    STL requirements the campaign's scenario files state (with the scenarios stating them)."""
    catalogue: dict[str, dict[str, Any]] = {
        r.id: {
            "hazard": r.hazard,
            "text": r.text,
            "unit": r.unit,
            "formula": BUILTIN_FORMULAS[r.id].formula,
            "robustness_unit": BUILTIN_FORMULAS[r.id].unit,
        }
        for r in REQUIREMENTS.values()
    }
    for label, own in stated.items():
        for requirement in own.values():
            entry = catalogue.setdefault(
                requirement.id,
                {
                    "hazard": requirement.hazard,
                    "text": requirement.text,
                    "unit": requirement.unit,
                    "formula": requirement.formula,
                    "robustness_unit": requirement.unit,
                    "stated_by": [],
                },
            )
            if "stated_by" in entry:
                entry["stated_by"].append(label)
    return catalogue


def _figures(entry: dict[str, Any]) -> dict[str, Any]:
    """A requirement's measured figures, as a residual risk lists them."""
    keys = ("runs_failed", "runs_applicable", "worst", "worst_margin", "witness_run")
    return {key: entry[key] for key in keys}


class _ScenarioTally:
    """A scenario's figures and, per requirement, its entry, read from the campaign's columns
    (:class:`~reports.campaign_results.CampaignResults`)."""

    def __init__(self) -> None:
        self.run_ids: list[int] = []
        self.worst_mm: list[float] = []
        # None: no run with a deviation (the loop-time test), stored as NULL.
        self.worst_measured_m: float | None = None
        self.estops = 0
        self.controller_faults = 0
        self.first_controller_fault: str | None = None
        self.unseen_runs = 0
        self.unseen_by_type: dict[str, int] = {}
        self.requirements: dict[str, dict[str, Any]] = {}

    @classmethod
    def of_columns(
        cls, results: CampaignResults, scenario: str, controller_faults: Mapping[int, str]
    ) -> _ScenarioTally:
        table = results.table
        rows = table.of(scenario)
        tally = cls()
        run_ids = table.run_id[rows]
        tally.run_ids = run_ids.tolist()
        tally.worst_mm = (table.worst_true_deviation_m[rows] * 1e3).tolist()
        measured = table.worst_measured_deviation_m[rows]
        measured = measured[~np.isnan(measured) & (measured != 0)]  # none, and 0, never worst
        if len(measured):
            tally.worst_measured_m = float(measured.max())
        tally.estops = int(np.count_nonzero(~np.isnan(table.estop_time_s[rows])))
        faulted = [run_id for run_id in tally.run_ids if run_id in controller_faults]
        tally.controller_faults = len(faulted)
        if faulted:
            tally.first_controller_fault = f"run {faulted[0]}, {controller_faults[faulted[0]]}"
        # A fault that never became visible to the monitors (it reached no control loop, its
        # dropout was never drawn, its motor was never commanded visibly) tested nothing for
        # FAULT-ESTOP in that run; the other requirements judged the run as usual.
        faults = results.faults
        in_scenario = np.isin(faults.row, rows)
        unseen = {
            (int(row), faults.type[i])
            for i, row in enumerate(faults.row)
            if in_scenario[i] and not faults.seen[i]
        }
        tally.unseen_runs = len({row for row, _ in unseen})
        for _, kind in unseen:
            tally.unseen_by_type[kind] = tally.unseen_by_type.get(kind, 0) + 1
        for name in results.requirement_order(scenario):
            tally.requirements[name] = _requirement_entry(results.verdicts(name), rows, run_ids)
        return tally

    def summary(
        self,
        risks: Sequence[ResidualRisk] = (),
        claims: tuple[CampaignClaims, Mapping[str, float], float | None] | None = None,
    ) -> dict[str, Any]:
        """The scenario's figures and, per requirement, its verdict; with ``claims`` (the
        campaign's, the file's targets and confidence) also its evidence
        (:mod:`reports.evidence`)."""
        requirements = self.requirements
        for risk in risks:
            entry = requirements.get(risk.requirement)
            if entry is not None:
                entry["residual_risk"] = {"reason": risk.reason, "mitigation": risk.mitigation}
        runs = len(self.run_ids)
        for name, entry in requirements.items():
            entry["outcome"] = _requirement_outcome(entry)
            if claims is not None:
                campaign_claims, targets, confidence = claims
                target, explicit = campaign_claims.target_for(name, targets)
                evidence = evidence_of(
                    entry["runs_failed"],
                    entry["runs_applicable"],
                    campaign_claims.confidence_for(confidence),
                    target,
                    drawn=runs,
                    explicit=explicit,
                )
                entry["evidence"] = evidence.as_dict()
                entry["outcome"] = _with_target(entry["outcome"], evidence.target_verdict)
        outcomes = {entry["outcome"] for entry in requirements.values()}
        worst_mm = np.array(self.worst_mm, dtype=float)
        finite = np.where(np.isfinite(worst_mm), worst_mm, -np.inf)
        worst_index = int(np.argmax(finite))
        valid = worst_mm[np.isfinite(worst_mm)]
        measured = self.worst_measured_m
        faults = (
            {
                "controller_fault_runs": self.controller_faults,
                "controller_fault_first": self.first_controller_fault,
            }
            if self.controller_faults
            else {}  # nothing where none faulted, so that older summaries read the same
        )
        return {
            "runs": runs,
            "worst_true_deviation_mm": float(worst_mm[worst_index]) if len(valid) else None,
            "worst_run": self.run_ids[worst_index],
            "p50_true_deviation_mm": float(np.percentile(valid, 50)) if len(valid) else None,
            "p99_true_deviation_mm": float(np.percentile(valid, 99)) if len(valid) else None,
            "worst_measured_deviation_mm": None if measured is None else float(measured * 1e3),
            "estop_count": self.estops,
            **faults,
            "runs_with_unseen_faults": self.unseen_runs,
            "unseen_faults": dict(sorted(self.unseen_by_type.items())),
            # A requirement that fails only where its hazard is a declared residual risk does
            # not fail the scenario; its figures stay in the summary and every report.
            "passed": outcomes <= {PASS, ACCEPTED},
            "outcome": FAIL
            if FAIL in outcomes
            else INCONCLUSIVE
            if INCONCLUSIVE in outcomes
            else PASS,
            "requirements": requirements,
        }


def _with_target(outcome: str, target_verdict: str | None) -> str:
    """A requirement's outcome with its target judged. A failure stays a failure whatever the
    target (a safety requirement broken in a run is a finding, not a rate); a declared residual
    risk, whose failures are accepted, and a requirement that never failed take the target's
    verdict: exceeded fails, not shown is inconclusive, shown keeps the outcome."""
    if target_verdict is None or outcome == FAIL:
        return outcome
    if target_verdict == SHOWN:
        return outcome
    return TARGET_OUTCOMES[target_verdict]


def _requirement_entry(column: VerdictColumn, rows: np.ndarray, run_ids: np.ndarray) -> dict:
    """A requirement's entry over the scenario's runs (table ``rows``, their ``run_ids``):
    its failures among the runs it applied to, its witness (the first run of the lowest margin;
    a margin stored as None was not finite, a failure without bound, the lowest there is), its
    lowest STL robustness over every run it judged (a vacuous one, inf, is stored as None and
    never lowest) and how many runs its formula judged otherwise than its Python check."""
    judged = column.judged[rows]
    at, ids = rows[judged], run_ids[judged]
    applicable = column.applicable[at]
    passed = column.passed[at]
    entry: dict[str, Any] = {
        "passed": bool(np.all(passed | ~applicable)),
        "runs_failed": int(np.count_nonzero(applicable & ~passed)),
        "runs_applicable": int(np.count_nonzero(applicable)),
        "worst": None,
        "worst_margin": None,
        "witness_run": None,
        "residual_risk": None,
        "worst_robustness": None,
        "robustness_run": None,
        "stl_disagreements": int(
            np.count_nonzero(column.stl_judged[at] & (column.stl_passed[at] != passed))
        ),
    }
    if entry["runs_applicable"]:
        margins = column.margin[at][applicable]
        witness = int(np.argmin(np.where(np.isnan(margins), -np.inf, margins)))
        entry["worst_margin"] = _real_or_none(margins[witness])
        entry["worst"] = _real_or_none(column.worst[at][applicable][witness])
        entry["witness_run"] = int(ids[applicable][witness])
    robustness = column.robustness[at]
    bounded = ~np.isnan(robustness)
    if bounded.any():
        lowest = int(np.argmin(np.where(bounded, robustness, np.inf)))
        if not bounded[lowest]:  # every bounded one is inf: the first of them
            lowest = int(np.flatnonzero(bounded)[0])
        entry["worst_robustness"] = float(robustness[lowest])
        entry["robustness_run"] = int(ids[lowest])
    if np.any(~bounded & column.stl_judged[at] & ~column.stl_passed[at]):
        entry["robustness_unbounded"] = True  # violated without bound (-inf): the worst there is
    return entry


def _real_or_none(value: float) -> float | None:
    return None if np.isnan(value) else float(value)


def _requirement_outcome(entry: Mapping[str, Any]) -> str:
    """pass (no failure), accepted (failed where a declared residual risk) or fail."""
    if entry["passed"]:
        return PASS
    return ACCEPTED if entry.get("residual_risk") is not None else FAIL


def write_summary(directory: str | Path, summary: dict[str, Any]) -> Path:
    """Write ``summary.json`` atomically (a reader never sees half a file)."""
    path = Path(directory) / SUMMARY
    temporary = path.with_suffix(".json.tmp")
    temporary.write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    os.replace(temporary, path)
    return path
