"""What a campaign report says, computed once from the stored campaign; renderers format it.

* **Identity**: seed, config hash, package version, git revision, date, machine.
* **Traceability**: hazard -> requirement -> scenarios -> verdict, worst value, margin, witness
  run and the command that replays it.
* **Accepted residual risks**: each hazard a scenario declares the robot cannot sense, with its
  reason, the mitigation outside the robot and its measured figures (how often and how badly
  it was violated), whether violated or not.
* **Per scenario**: worst true and measured deviation, percentiles, e-stop statistics, and the
  probability of exceeding eps (runs failing RCM-TRUE) with its 95 % Clopper-Pearson upper
  bound.
* **Fault coverage**: each fault type x channel exercised, in how many runs, how many of them
  the safety core detected (e-stopped after onset), and how fast.
* **Insertion depth** (scenarios with an insertion task): final depth against the target
  (overshoot), the deepest point against the hard limit, and where puncture really happened
  against where the program assumed it, from the runs' stored depth traces.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from reports.campaign_results import (
    CampaignResults,
    StoredRun,
    describe_platform,
    scenario_configuration,
    scenario_epsilon_mm,
)
from reports.controller_comparison import ControllerComparison, compare_controllers
from reports.evidence import (
    EXCEEDED,
    NOT_SHOWN,
    SHOWN,
    Evidence,
    evidence_of,
    joint_confidence,
    percent,
)
from reports.statistics import clopper_pearson_upper

CONFIDENCE = 0.95
ACCEPTED = "accepted risk"
"""The verdict of a requirement that failed where its hazard is a declared residual risk."""
IDENTITY_KEYS = (
    "seed",
    "config_hash",
    "package_version",
    "git_revision",
    "created_utc",
    "machine",
    "runs",
    "runs_planned",
    "simulated_s",
    "wall_s",
    "configuration",
)


@dataclass(frozen=True, slots=True)
class TraceRow:
    hazard: str
    requirement: str
    text: str
    scenario: str
    verdict: str
    """pass, FAIL, accepted risk (failed where a declared residual risk), or n/a (never
    applicable)."""
    runs_applicable: int
    runs_failed: int
    worst: float | None
    margin: float | None
    unit: str
    witness_run: int | None
    replay: str | None
    evidence: Evidence | None = None
    """What the runs show about the failure probability (None: a search, or a summary
    written before evidence was kept)."""
    formula: str | None = None
    """The requirement's STL formula (None: a summary written before formulas were kept)."""
    worst_robustness: float | None = None
    """The formula's lowest robustness over the runs (None: vacuous in every run, or not
    recorded)."""
    robustness_unit: str = ""
    stl_disagreements: int = 0
    """Runs whose formula judged otherwise than the requirement's Python check."""
    robustness_unbounded: bool = False
    """A run's robustness was -inf: violated without bound."""


@dataclass(frozen=True, slots=True)
class NotApplicableRow:
    """A requirement that applied in no run of the listed scenarios: one line, not a row per
    scenario, since those runs show nothing about it."""

    hazard: str
    requirement: str
    text: str
    scenarios: tuple[str, ...]


@dataclass(frozen=True, slots=True)
class ResidualRiskRow:
    scenario: str
    requirement: str
    hazard: str
    reason: str
    mitigation: str
    runs_failed: int
    runs_applicable: int
    worst: float | None
    unit: str
    witness_run: int | None
    replay: str | None


@dataclass(frozen=True, slots=True)
class ScenarioStatistics:
    scenario: str
    runs: int
    worst_true_deviation_mm: float | None
    worst_run: int | None
    worst_measured_deviation_mm: float | None
    p50_true_deviation_mm: float | None
    p90_true_deviation_mm: float | None
    p99_true_deviation_mm: float | None
    estop_runs: int
    median_estop_time_s: float | None
    exceed_epsilon_runs: int
    exceed_epsilon_probability: float | None
    exceed_epsilon_upper_95: float | None
    passed: bool
    wall_s: float = 0.0
    """Wall time of the scenario's runs."""
    epsilon_mm: float | None = None
    """The scenario's eps, the limit its deviations are read against."""


@dataclass(frozen=True, slots=True)
class FaultCoverage:
    fault_type: str
    """channel.type, e.g. encoder.stuck."""
    runs: int
    runs_seen: int
    """Runs in which it became visible to the monitors (reached a control loop; a stall, its
    motor commanded visibly; a dropout, drawn): the others tested nothing for FAULT-ESTOP."""
    detectable_runs: int
    detected_runs: int
    """Runs whose e-stop came at or after the fault's onset."""
    median_detection_s: float | None
    worst_detection_s: float | None


@dataclass(frozen=True, slots=True)
class InsertionStatistics:
    scenario: str
    runs: int
    target_depth_um: float
    hard_limit_um: float
    completed_runs: int
    """Runs the program ended as done (the others were aborted or e-stopped)."""
    done_unpunctured_runs: int
    """Runs ended as done with the tip never in the tissue (a false "target reached")."""
    final_depth_mean_um: float | None
    overshoot_mean_um: float | None
    """Final true depth minus the target (negative: short of it), over the completed runs."""
    overshoot_worst_um: float | None
    """The largest overshoot of any run."""
    max_depth_um: float
    """The deepest the tip ever was, in any run."""
    limit_margin_um: float
    """Hard limit minus the deepest point (negative: the limit was passed)."""
    punctured_runs: int
    puncture_lag_mean_um: float | None
    """How much further the slider went between the assumed and the true puncture."""


@dataclass(frozen=True, slots=True)
class SafetySettings:
    """The settings a reviewer looks for first, per scenario."""

    scenario: str
    method: str | None
    epsilon_m: float | None
    kappa: float | None
    vmax_rotation_rad_s: float | None
    vmax_translation_m_s: float | None
    deviation_estop: bool | None
    vmax_reset: bool | None
    overridden: tuple[str, ...]


@dataclass(frozen=True, slots=True)
class SettingRow:
    """One setting: its value where every scenario agrees, else the value per scenario."""

    name: str
    values: tuple[tuple[str, str], ...]
    """(scenario, value) pairs; one pair with scenario "all" when every scenario agrees."""
    overridden: bool


@dataclass(frozen=True, slots=True)
class Configuration:
    document_id: str
    robot: str
    robot_fingerprint: str | None
    overrides: Mapping[str, Any]
    safety: tuple[SafetySettings, ...]
    settings: tuple[SettingRow, ...]
    reproduce: tuple[str, ...]
    """The commands that run this campaign again."""
    reproducibility: str
    """What running it again gives, and on which platforms the stored figures were computed."""


@dataclass(frozen=True, slots=True)
class SearchPoint:
    run_id: int
    generation: int
    score: float | None
    """The objective's value in this run (None: the run had no such value)."""
    point: Mapping[str, Any]
    """The fault values the search chose for this run."""


@dataclass(frozen=True, slots=True)
class SearchTrajectory:
    """A worst-case search: runs chosen one generation after another from what the last one
    showed, all on one plant seed. They are not a sample of any population, so a search report
    gives no rates, percentiles or confidence bounds: only the trajectory and the best points."""

    objective: str
    unit: str
    method: str
    population: int
    dimensions: tuple[str, ...]
    points: tuple[SearchPoint, ...]
    best: tuple[SearchPoint, ...]
    """The highest-scoring runs, best first."""
    best_per_generation: tuple[float | None, ...]


@dataclass(frozen=True, slots=True)
class RareEventEstimate:
    """A rare-event estimate (``rcm-bench estimate``): the probability that a run violates
    a requirement, by importance sampling, with its cross-check. Its runs are chosen (drawn
    from a proposal, grown along chains), not a sample of the scenario, so the report gives no
    population statistics of them: only the estimate, as stored."""

    requirement: str
    probability: float | None
    ci_low: float | None
    ci_high: float | None
    runs: int
    method: str
    ess_failures: float
    max_weight_share: float
    degenerate: bool
    stages: int
    cross_check: Mapping[str, Any]
    agree: bool
    trustworthy: bool
    assumptions: tuple[str, ...]
    failing_runs: tuple[int, ...]


@dataclass(frozen=True, slots=True)
class Report:
    identity: Mapping[str, Any]
    traceability: tuple[TraceRow, ...]
    scenarios: tuple[ScenarioStatistics, ...]
    coverage: tuple[FaultCoverage, ...]
    passed: bool
    directory: str = ""
    notes: tuple[str, ...] = field(default_factory=tuple)
    insertion: tuple[InsertionStatistics, ...] = ()
    residual_risks: tuple[ResidualRiskRow, ...] = ()
    configuration: Configuration | None = None
    search: SearchTrajectory | None = None
    outcome: str = "pass"
    """pass | fail | inconclusive (a target neither shown nor exceeded)."""
    headline: str = ""
    """What the runs show, at which confidence: the report's first sentence."""
    not_applicable: tuple[NotApplicableRow, ...] = ()
    estimate: RareEventEstimate | None = None
    controllers: ControllerComparison | None = None
    """The scenarios that ran with several controllers, side by side."""

    @property
    def risks_violated(self) -> int:
        """Declared residual risks violated in at least one run."""
        return sum(1 for r in self.residual_risks if r.runs_failed)

    def as_dict(self) -> dict[str, Any]:
        return {
            "directory": self.directory,
            "passed": self.passed,
            "outcome": self.outcome,
            "headline": self.headline,
            "identity": dict(self.identity),
            "residual_risks": [asdict(r) for r in self.residual_risks],
            "traceability": [_trace_dict(r) for r in self.traceability],
            "not_applicable": [asdict(r) for r in self.not_applicable],
            "scenarios": [asdict(s) for s in self.scenarios],
            "fault_coverage": [asdict(c) for c in self.coverage],
            "insertion": [asdict(i) for i in self.insertion],
            "configuration": None if self.configuration is None else asdict(self.configuration),
            "search": None if self.search is None else asdict(self.search),
            "notes": list(self.notes),
            # Only an estimate's report has one (a campaign's report keeps its keys).
            **({"estimate": asdict(self.estimate)} if self.estimate is not None else {}),
            **({"controllers": asdict(self.controllers)} if self.controllers is not None else {}),
        }


def _trace_dict(row: TraceRow) -> dict[str, Any]:
    data = {name: getattr(row, name) for name in row.__dataclass_fields__ if name != "evidence"}
    data["evidence"] = None if row.evidence is None else row.evidence.as_dict()
    return data


def build_report(results: CampaignResults) -> Report:
    summary = results.summary
    catalogue = dict(summary.get("requirements", {}))
    for entry in results.scenarios.values():  # a summary written before the catalogue was kept
        for requirement in entry["requirements"]:
            catalogue.setdefault(
                requirement, {"hazard": "(not recorded)", "text": requirement, "unit": ""}
            )
    identity = {key: summary.get(key) for key in IDENTITY_KEYS}
    identity["document_id"] = document_id(summary)
    search = _search(results, catalogue)
    estimate = _estimate(results)
    chosen = search is not None or estimate is not None
    rows = _traceability(results, catalogue)
    outcome = str(summary.get("outcome") or ("pass" if summary.get("passed") else "fail"))
    return Report(
        identity=identity,
        traceability=rows,
        not_applicable=_not_applicable(rows),
        outcome=outcome,
        headline=evidence_headline(rows, outcome, search is not None, estimate is not None),
        # A search's or an estimate's runs are chosen, not sampled: no population statistics.
        scenarios=() if chosen else tuple(_scenario(results, name) for name in results.scenarios),
        coverage=() if chosen else _coverage(results),
        passed=bool(summary.get("passed")),
        directory=str(results.directory),
        notes=_notes(results),
        insertion=tuple(
            statistics
            for name in results.scenarios
            if (statistics := _insertion(results, name)) is not None
        ),
        residual_risks=_residual_risks(results, catalogue),
        configuration=_configuration(results),
        search=search,
        estimate=estimate,
        controllers=None if chosen else compare_controllers(results),
    )


def _estimate(results: CampaignResults) -> RareEventEstimate | None:
    """The stored result of an estimate (None: not an estimate, or one not finished)."""
    summary = results.summary
    about = summary.get("estimate")
    if summary.get("kind") != "estimate" or not isinstance(about, Mapping):
        return None
    result = about.get("result")
    if not isinstance(result, Mapping):
        return None
    diagnostics = result.get("diagnostics", {})
    return RareEventEstimate(
        requirement=str(result["requirement"]),
        probability=result.get("probability"),
        ci_low=result.get("ci_low"),
        ci_high=result.get("ci_high"),
        runs=int(result.get("runs", 0)),
        method=str(result.get("method", "")),
        ess_failures=float(diagnostics.get("ess_failures", 0.0)),
        max_weight_share=float(diagnostics.get("max_weight_share", 1.0)),
        degenerate=bool(result.get("degenerate", True)),
        stages=int(diagnostics.get("stages", 0)),
        cross_check=dict(result.get("cross_check", {})),
        agree=bool(result.get("agree")),
        trustworthy=bool(result.get("trustworthy")),
        assumptions=tuple(result.get("assumptions", ())),
        failing_runs=tuple(result.get("failing_runs", ())),
    )


BEST_POINTS = 5


def _search_score(run: StoredRun, objective: str) -> float | None:
    if objective == "deviation":
        value = run.worst_true_deviation_m
    else:
        verdict = run.verdict(objective)
        value = None if verdict is None else verdict["worst"]
    return value if value is not None and np.isfinite(value) else None


def _search(
    results: CampaignResults, catalogue: Mapping[str, Mapping[str, str]]
) -> SearchTrajectory | None:
    summary = results.summary
    about = summary.get("search")
    if summary.get("kind") != "search" or not isinstance(about, Mapping):
        return None
    objective = str(about.get("objective", "deviation"))
    population = max(1, int(about.get("population") or 1))
    points = tuple(
        SearchPoint(
            run_id=run.run_id,
            generation=run.index // population,
            score=_search_score(run, objective),
            point=dict(run.parameters.get("search_point", {})),
        )
        for run in results.runs
    )
    generations = max((p.generation for p in points), default=-1) + 1
    best_per_generation = tuple(
        max(
            (p.score for p in points if p.generation == g and p.score is not None),
            default=None,
        )
        for g in range(generations)
    )
    ranked = sorted((p for p in points if p.score is not None), key=lambda p: (-p.score, p.run_id))
    unit = "m" if objective == "deviation" else catalogue.get(objective, {}).get("unit", "")
    return SearchTrajectory(
        objective=objective,
        unit=unit,
        method=str(about.get("method", "")),
        population=population,
        dimensions=tuple(about.get("dimensions", ())),
        points=points,
        best=tuple(ranked[:BEST_POINTS]),
        best_per_generation=best_per_generation,
    )


def document_id(summary: Mapping[str, Any]) -> str:
    """The report's document id: its configuration hash and the code's git revision."""
    revision = str(summary.get("git_revision") or "no-git")
    dirty = revision.endswith("-dirty")
    short = revision.removesuffix("-dirty")[:12] + ("-dirty" if dirty else "")
    return f"RCMB-{summary.get('config_hash')}-{short}"


def _text(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def _configuration(results: CampaignResults) -> Configuration | None:
    summary = results.summary
    stored = summary.get("configuration")
    if not isinstance(stored, Mapping):
        return None  # a campaign stored before its configuration was kept
    scenarios: Mapping[str, Any] = stored.get("scenarios", {})
    safety = []
    values: dict[str, dict[str, str]] = {}
    overridden_names: set[str] = set()
    for name, entry in scenarios.items():
        key = entry.get("safety") or {}
        settings = entry.get("settings") or {}
        overridden = tuple(entry.get("overridden") or ())
        overridden_names.update(overridden)
        safety.append(
            SafetySettings(
                scenario=name,
                method=settings.get("method"),
                epsilon_m=key.get("epsilon_m"),
                kappa=key.get("kappa"),
                vmax_rotation_rad_s=key.get("vmax_rotation_rad_s"),
                vmax_translation_m_s=key.get("vmax_translation_m_s"),
                deviation_estop=key.get("deviation_estop"),
                vmax_reset=key.get("vmax_reset"),
                overridden=overridden,
            )
        )
        for setting, value in settings.items():
            values.setdefault(setting, {})[name] = _text(value)
        for setting, value in (entry.get("safety_core") or {}).items():
            values.setdefault(f"safety_core.{setting}", {})[name] = _text(value)
    rows = []
    for setting in sorted(values):
        per_scenario = values[setting]
        distinct = set(per_scenario.values())
        pairs = (
            (("all", next(iter(distinct))),)
            if len(distinct) == 1 and len(per_scenario) == len(scenarios)
            else tuple(sorted(per_scenario.items()))
        )
        rows.append(SettingRow(setting, pairs, setting in overridden_names))
    robot = stored.get("robot") or {}
    overrides = stored.get("overrides") or {}
    requested = summary.get("requested") or sorted({n.split("[")[0] for n in scenarios})
    sets = "".join(f" --set {k}={v}" for k, v in overrides.items())
    revision = str(summary.get("git_revision") or "")
    reproduce = (
        *((f"git checkout {revision.removesuffix('-dirty')}",) if revision else ()),
        f"rcm-bench run {' '.join(requested)} --runs {summary.get('runs_per_scenario')} "
        f"--seed {summary.get('seed')}{sets} --out replayed",
    )
    return Configuration(
        reproducibility=reproducibility_text(summary),
        document_id=document_id(summary),
        robot=str(robot.get("name", "unknown")),
        robot_fingerprint=robot.get("fingerprint"),
        overrides=dict(overrides),
        safety=tuple(safety),
        settings=tuple(rows),
        reproduce=reproduce,
    )


def reproducibility_text(summary: Mapping[str, Any]) -> str:
    """What the commands that reproduce a campaign give, and where its figures were computed."""
    stored = summary.get("reproducibility") or {}
    tolerance = (stored.get("tolerance") or {}).get("relative")
    platforms = stored.get("platforms") or {}
    where = (
        "; ".join(describe_platform(p) for _, p in sorted(platforms.items()))
        if platforms
        else describe_platform(None)
    )
    elsewhere = (
        f"every figure within {tolerance:g} relative"
        if tolerance is not None
        else "every figure within the stated tolerance"
    )
    return (
        f"Figures computed on {where}. On that platform every run replays bit-identically; on "
        f"another (another CPU, numpy or numba) with the same seeds, run order, verdicts and "
        f"counts, and {elsewhere} (rcm-bench replay DIR RUN says which)."
    )


def _residual_risks(
    results: CampaignResults, catalogue: Mapping[str, Mapping[str, str]]
) -> tuple[ResidualRiskRow, ...]:
    rows = []
    for risk in results.summary.get("residual_risks", []):
        witness = risk.get("witness_run")
        requirement = risk["requirement"]
        rows.append(
            ResidualRiskRow(
                scenario=risk["scenario"],
                requirement=requirement,
                hazard=risk.get("hazard") or catalogue.get(requirement, {}).get("hazard", ""),
                reason=risk["reason"],
                mitigation=risk["mitigation"],
                runs_failed=risk["runs_failed"],
                runs_applicable=risk["runs_applicable"],
                worst=risk.get("worst"),
                unit=catalogue.get(requirement, {}).get("unit", ""),
                witness_run=witness,
                replay=None if witness is None else results.replay_command(witness),
            )
        )
    return tuple(rows)


MAX_INSERTION_TRACES = 5
"""Runs of a scenario whose depth traces the insertion figure draws."""


def insertion_traces(
    results: CampaignResults, scenario: str, limit: int = MAX_INSERTION_TRACES
) -> list[dict[str, np.ndarray]]:
    """The depth channels (``insertion.<name>`` without the prefix) of the first ``limit`` of
    a scenario's insertion runs whose traces are stored: only those are decoded."""
    stored = results.trace_ids()
    traces = []
    for run_id, _ in results.insertions(scenario):
        if len(traces) == limit:
            break
        trace = results.trace(run_id) if run_id in stored else None
        if trace is None or "insertion.tip_depth_m" not in trace:
            continue
        channels = {
            key.removeprefix("insertion."): np.asarray(value, dtype=float)
            for key, value in trace.items()
            if key.startswith("insertion.")
        }
        channels["run_id"] = np.array([run_id])  # the campaign's id, for the legend
        traces.append(channels)
    return traces


def _mean_or_none(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None


def _insertion(results: CampaignResults, scenario: str) -> InsertionStatistics | None:
    """A scenario's insertion figures, from every run's stored insertion summary."""
    runs = [figures for _, figures in results.insertions(scenario)]
    if not runs:
        return None
    target = float(runs[0]["target_depth_m"]) * 1e6
    limit = float(runs[0]["hard_limit_m"]) * 1e6
    finals, overshoots, lags, deepest = [], [], [], 0.0
    completed = punctured = done_unpunctured = 0
    for figures in runs:
        deepest = max(deepest, float(figures["max_depth_m"]) * 1e6)
        done, entered = bool(figures["done"]), bool(figures["entered"])
        punctured += int(entered)
        completed += int(done)
        done_unpunctured += int(done and not entered)
        if done:
            final = float(figures["final_depth_m"]) * 1e6
            finals.append(final)
            overshoots.append(final - target)
        lag = _puncture_lag_um(figures)
        if lag is not None:
            lags.append(lag)
    return InsertionStatistics(
        scenario=scenario,
        runs=len(runs),
        target_depth_um=target,
        hard_limit_um=limit,
        completed_runs=completed,
        done_unpunctured_runs=done_unpunctured,
        final_depth_mean_um=_mean_or_none(finals),
        overshoot_mean_um=_mean_or_none(overshoots),
        overshoot_worst_um=max(overshoots) if overshoots else None,
        max_depth_um=deepest,
        limit_margin_um=limit - deepest,
        punctured_runs=punctured,
        puncture_lag_mean_um=_mean_or_none(lags),
    )


def _puncture_lag_um(figures: Mapping[str, Any]) -> float | None:
    """Slider advance from where the program assumed puncture (its predicted distance below
    20 um) to where the tissue really was punctured: the surface deforms first, so the real
    puncture comes later."""
    real, assumed = figures["punctured_advance_m"], figures["assumed_puncture_advance_m"]
    if real is None or assumed is None:
        return None
    return (float(real) - float(assumed)) * 1e6


def _traceability(
    results: CampaignResults, catalogue: Mapping[str, Mapping[str, str]]
) -> tuple[TraceRow, ...]:
    rows = []
    searched = results.summary.get("kind", "campaign") != "campaign"
    for requirement, about in sorted(catalogue.items(), key=lambda item: item[1]["hazard"]):
        for scenario, entry in results.scenarios.items():
            verdict = entry["requirements"].get(requirement)
            if verdict is None:
                continue
            applicable = verdict["runs_applicable"]
            outcome = "n/a" if not applicable else ("pass" if verdict["passed"] else "FAIL")
            if outcome == "FAIL" and verdict.get("residual_risk"):
                outcome = ACCEPTED
            witness = verdict["witness_run"]
            evidence = _evidence(verdict, searched, entry["runs"])
            if evidence is not None and evidence.target_verdict is not None and applicable:
                outcome = _target_verdict(outcome, evidence.target_verdict)
            elif evidence is not None and evidence.target_verdict == NOT_SHOWN:
                outcome = TARGET_VERDICTS[NOT_SHOWN]  # named for a requirement that never applied
            rows.append(
                TraceRow(
                    evidence=evidence,
                    hazard=about["hazard"],
                    requirement=requirement,
                    text=about["text"],
                    scenario=scenario,
                    verdict=outcome,
                    runs_applicable=applicable,
                    runs_failed=verdict["runs_failed"],
                    worst=verdict["worst"],
                    margin=verdict["worst_margin"],
                    unit=about["unit"],
                    witness_run=witness,
                    replay=None if witness is None else results.replay_command(witness),
                    formula=about.get("formula"),
                    worst_robustness=verdict.get("worst_robustness"),
                    robustness_unit=about.get("robustness_unit", about["unit"]),
                    stl_disagreements=int(verdict.get("stl_disagreements", 0)),
                    robustness_unbounded=bool(verdict.get("robustness_unbounded", False)),
                )
            )
    return tuple(rows)


TARGET_VERDICTS = {SHOWN: "target shown", NOT_SHOWN: "target not shown", EXCEEDED: "FAIL"}
"""A traceability row's verdict where a target is set and no failure decides it."""


def _target_verdict(outcome: str, target_verdict: str) -> str:
    """A row's verdict with its target: a failure stays FAIL whatever the target (a safety
    requirement broken in a run is a finding); an accepted residual risk stays accepted while
    its target is shown; otherwise the target's verdict (as the summary's outcome rules)."""
    if outcome == "FAIL" or (outcome == ACCEPTED and target_verdict == SHOWN):
        return outcome
    return TARGET_VERDICTS[target_verdict]


def _evidence(verdict: Mapping[str, Any], searched: bool, drawn: int) -> Evidence | None:
    """A row's evidence as the summary stored it; for a summary written before evidence was
    kept, what its counts show at 95 % (no target); none for a search, whose runs are chosen."""
    if searched:
        return None
    stored = verdict.get("evidence")
    if not stored:
        return evidence_of(verdict["runs_failed"], verdict["runs_applicable"], drawn=drawn)
    return evidence_of(
        stored["failures"],
        stored["runs"],
        stored["confidence"],
        stored["target"],
        drawn=stored.get("drawn"),
        explicit=stored.get("explicit", True),
    )


def _not_applicable(rows: tuple[TraceRow, ...]) -> tuple[NotApplicableRow, ...]:
    """Per requirement, the scenarios in which it applied in no run (and no target named for
    it waits there: such a row stays in the table, since it keeps the campaign open)."""
    by_requirement: dict[str, list[TraceRow]] = {}
    for row in rows:
        if row.verdict == "n/a":
            by_requirement.setdefault(row.requirement, []).append(row)
    return tuple(
        NotApplicableRow(
            hazard=group[0].hazard,
            requirement=requirement,
            text=group[0].text,
            scenarios=tuple(r.scenario for r in group),
        )
        for requirement, group in by_requirement.items()
    )


def evidence_headline(
    rows: tuple[TraceRow, ...], outcome: str, searched: bool, estimated: bool = False
) -> str:
    """The report's first sentence: the verdict and what the runs show, at which confidence."""
    if searched:
        return (
            "A worst-case search: its runs are chosen, not drawn, so they show the worst case "
            "found, not how often a requirement fails."
        )
    if estimated:
        return (
            "A rare-event estimate: its runs are drawn from fitted proposals, not from the "
            "scenario's own distributions, so their failure counts bound nothing by themselves; "
            "the estimate below, with its interval and diagnostics, is what they show."
        )
    judged = [(r, r.evidence) for r in rows if r.evidence is not None and r.runs_applicable]
    failing = sorted({r.requirement for r in rows if r.verdict == "FAIL"})
    never = sorted(
        {
            r.requirement
            for r in rows
            if r.verdict == TARGET_VERDICTS[NOT_SHOWN] and not r.runs_applicable
        }
    )
    lead = {
        "fail": f"A requirement FAILS ({', '.join(failing) or 'a target is exceeded'}).",
        "inconclusive": "No requirement fails, but a target is not shown yet.",
    }.get(outcome, "No requirement fails.")
    if not judged:
        return lead
    weakest, weak = max(judged, key=lambda pair: pair[1].upper)
    strongest, strong = min(judged, key=lambda pair: pair[1].upper)
    levels = sorted({e.confidence for _, e in judged})
    targets = [r.evidence for r in rows if r.evidence is not None and r.evidence.target]
    text = (
        f"{lead} Shown at {' and '.join(percent(c) for c in levels)} (one-sided exact bounds, "
        "each at its own confidence; each scenario's runs independent): the weakest claim is "
        f"{weakest.requirement} in {weakest.scenario}, {weak.statement}; the strongest "
        f"{strongest.requirement} in {strongest.scenario}, {strong.claim}."
    )
    if never:
        text += f" A target set for {', '.join(never)} cannot be shown: it applied in no run."
    if targets:
        shown = sum(1 for e in targets if e.target_verdict == SHOWN)
        together = joint_confidence([e.confidence for e in targets])
        jointly = (
            f", all together at {percent(together)} or more (Bonferroni)"
            if len(targets) > 1 and together > 0
            else ""
        )
        return text + f" {shown} of {len(targets)} target(s) shown{jointly}."
    return text + " No target was set: these bounds are all the runs claim."


def _percentile(values: np.ndarray, q: float) -> float | None:
    return float(np.percentile(values, q)) if len(values) else None


def _scenario(results: CampaignResults, name: str) -> ScenarioStatistics:
    entry = results.scenarios[name]
    table = results.table
    rows = table.of(name)
    true_m = table.worst_true_deviation_m[rows]
    true_mm = true_m[~np.isnan(true_m)] * 1e3
    estops = table.estop_time_s[rows]
    estops = estops[~np.isnan(estops)]
    judged = results.verdicts("RCM-TRUE")
    applicable = int(np.count_nonzero(judged.judged[rows] & judged.applicable[rows]))
    exceeded = int(np.count_nonzero(judged.failed[rows]))
    return ScenarioStatistics(
        scenario=name,
        runs=len(rows),
        worst_true_deviation_mm=entry.get("worst_true_deviation_mm"),
        worst_run=entry.get("worst_run") if len(true_mm) else None,
        worst_measured_deviation_mm=entry.get("worst_measured_deviation_mm"),
        p50_true_deviation_mm=_percentile(true_mm, 50),
        p90_true_deviation_mm=_percentile(true_mm, 90),
        p99_true_deviation_mm=_percentile(true_mm, 99),
        estop_runs=len(estops),
        median_estop_time_s=_percentile(estops, 50),
        exceed_epsilon_runs=exceeded,
        exceed_epsilon_probability=exceeded / applicable if applicable else None,
        exceed_epsilon_upper_95=(
            clopper_pearson_upper(exceeded, applicable, CONFIDENCE) if applicable else None
        ),
        passed=bool(entry.get("passed")),
        wall_s=float(table.wall_s[rows].sum()),
        epsilon_mm=scenario_epsilon_mm(results.summary, name),
    )


DETECTION_SLACK_S = 0.015
"""An e-stop this long before a fault's onset still counts as its detection (one loop)."""


def _coverage(results: CampaignResults) -> tuple[FaultCoverage, ...]:
    faults = results.faults
    estop = results.table.estop_time_s[faults.row]
    start = faults.detection_start_s
    seen = faults.seen & ~np.isnan(faults.start_s)
    detected = seen & ~np.isnan(estop) & (estop >= start - DETECTION_SLACK_S)
    latency = np.maximum(0.0, estop - start)
    types = np.array(faults.type, dtype=object)
    rows = []
    for fault_type in sorted(set(faults.type)):
        of_type = types == fault_type
        latencies = latency[of_type & detected]
        rows.append(
            FaultCoverage(
                fault_type=fault_type,
                runs=int(np.count_nonzero(of_type)),
                runs_seen=int(np.count_nonzero(of_type & seen)),
                detectable_runs=int(np.count_nonzero(of_type & seen & faults.detectable)),
                detected_runs=len(latencies),
                median_detection_s=float(np.median(latencies)) if len(latencies) else None,
                worst_detection_s=float(np.max(latencies)) if len(latencies) else None,
            )
        )
    return tuple(rows)


METHOD_NOTES = {
    "reference": "the paper's reference configuration (no step-size decrease, no Vmax reset, "
    "no d_rcm e-stop), reported, not a candidate controller",
    "paper": "Algorithm 1 as the paper prints it (step-size decrease, Vmax reset, every stop; "
    "without this bench's bounded correction, motor-speed planning and tilt bound): the "
    "ablation, reported, not a candidate controller",
}


def _method(summary: Mapping[str, Any], scenario: str) -> str | None:
    """The controller method a scenario ran: from its stored settings, else from its label."""
    stored = scenario_configuration(summary, scenario)
    if stored:
        return (stored.get("settings") or {}).get("method")
    for method in METHOD_NOTES:
        if f"method={method}" in scenario:
            return method
    return None


def _unseen_note(name: str, entry: Mapping[str, Any], unseen: int) -> str:
    """A scenario's runs whose faults never became visible: FAULT-ESTOP tested nothing there
    (a stall whose motor was never commanded visibly, a dropout never drawn, a fault between
    two loops), while the other requirements judged them as any other run."""
    by_type = entry.get("unseen_faults") or {}
    which = ", ".join(f"{key} in {count}" for key, count in by_type.items())
    return (
        f"{name}: in {unseen} of {entry.get('runs')} run(s) a fault never became visible to the "
        f"monitors{f' ({which})' if which else ''}, so FAULT-ESTOP tested nothing there; "
        "RCM-TRUE and the other requirements judged those runs as usual"
    )


def _notes(results: CampaignResults) -> tuple[str, ...]:
    notes = []
    summary = results.summary
    if not summary.get("complete", True):
        notes.append(
            f"incomplete campaign: {summary.get('runs')} of {summary.get('runs_planned')} runs "
            "stored (rcm-bench run ... --resume finishes it)"
        )
    for name, entry in results.scenarios.items():
        unseen = entry.get("runs_with_unseen_faults")
        if unseen:
            notes.append(_unseen_note(name, entry, unseen))
        method = _method(summary, name)
        if method in METHOD_NOTES:
            notes.append(f"{name}: {METHOD_NOTES[method]}")
        faulted = entry.get("controller_fault_runs")
        if faulted:
            notes.append(
                f"{name}: the RCM controller ({method}) faulted in {faulted} of "
                f"{entry.get('runs')} run(s) and was held and e-stopped (controller_fault; "
                f"first: {entry.get('controller_fault_first')}); those runs show what the "
                "safety core did about a broken controller, not how the controller performs"
            )
    return tuple(notes)
