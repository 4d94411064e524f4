"""The regression gate: did safety get worse, told apart from noise at a stated error rate.

A baseline (:mod:`reports.baseline_file`, schema ``rcm-bench-baseline/3``) keeps what the tests
need: per scenario, every run's seed, its worst true deviation and, per requirement, whether it
applied, whether it held and its worst value (as columns: :mod:`reports.run_sample`); the
requirements' limits; the declared residual risks; and the configuration (scenarios, ``--set``
overrides, the robot's fingerprint, seed, runs, git revision).

:func:`compare` judges a candidate campaign against it, scenario by requirement, on two
measures: does the requirement **fail** in more runs, and are its per-run worst **values**
(deviation, detection latency, depth, ...) larger? Its verdict is pass, regression or
inconclusive, in this order of rules:

1. **Findings** (no alpha spent): a requirement that is no declared residual risk (of both
   campaigns) failed in any candidate run, or, when the campaigns share seeds, any
   requirement failed on a seed whose baseline twin held it, fails the gate whatever the
   p-values. A safety requirement broken in the candidate is a finding, not noise.
2. **What the comparison can detect** (:mod:`reports.gate_sizing`): before testing, each
   check's power at its minimum effect (``min_failure_increase`` of runs, ``min_effect`` of
   the requirement's limit) at this size, alpha and family; a check that cannot reach alpha
   at all, or has less than ``power`` (80 %), makes the verdict inconclusive, naming the runs
   needed, never a pass.
3. **The tests**, one-sided (:mod:`reports.statistics`). When both campaigns ran the same run
   seeds the comparison is **paired** (common random numbers: run i of both met the same
   plant, faults and noise, so a difference is the change's, not luck's): failures by the
   finding rule alone (exact McNemar shown), values by the Wilcoxon signed-rank test.
   Otherwise **unpaired**: failures of a declared residual risk by Fisher's exact test (the
   baseline fails it too, on other seeds), values by Mann-Whitney U; both assume independent
   runs of one configuration on each side (runs of one campaign are: each has its own seed
   from ``np.random.SeedSequence``). The family-wise false-alarm rate is held at ``alpha``
   across the tests that decide by Holm's procedure. A significant change still passes when
   its effect is below the minimum effect.

With ``non_inferiority`` set, a pass needs more: every check shown, one-sided at ``alpha``,
not worse than the baseline by the margin (``non_inferiority`` of the limit for values,
``min_failure_increase`` of runs for failures); a claim not shown is inconclusive.

Campaigns of different scenarios, overrides or robots are not compared unless asked for
(``allow_different``): the difference would be the configuration's, and the verdict says so.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from reports import gate_sizing
from reports.baseline_file import (  # noqa: F401 - the gate's public names, as before
    OLDER_SCHEMAS,
    READABLE_SCHEMAS,
    SCHEMA,
    campaign_sample,
    load_baseline,
    write_baseline,
)
from reports.errors import ReportError
from reports.run_sample import ScenarioRuns
from reports.statistics import (
    TestResult,
    failure_rate_difference_upper,
    failures_increased,
    holm,
    no_new_failures_p,
    values_increased,
    values_within,
)
from reports.units import format_value


@dataclass(frozen=True, kw_only=True, slots=True)
class GateSettings:
    alpha: float = 0.05
    """The family-wise false-alarm rate: the probability that unchanged code fails the gate."""
    min_effect: float = 0.01
    """The smallest value shift that counts, as a fraction of the requirement's limit (1 %: 10
    um of the 1 mm RCM tolerance)."""
    min_failure_increase: float = 0.1
    """The smallest increase of the failure rate the comparison must be able to detect (a
    fraction of runs; 10 %: 16 runs detect it with 80 % power by the finding rule, and the
    margin of ``non_inferiority`` for failures). A residual risk compared unpaired, the one
    failure measure decided by a test, tolerates a significant increase below it."""
    power: float = 0.8
    """The probability with which each check must be able to detect its minimum effect for the
    gate to pass; a check that cannot makes the verdict inconclusive."""
    non_inferiority: float | None = None
    """When set, the margin of a non-inferiority claim as a fraction of the requirement's
    limit: the gate passes only where the candidate is shown not worse than the baseline by
    that much (failures: by ``min_failure_increase`` of runs) at ``alpha``."""
    allow_different: bool = False
    """Compare campaigns of different scenarios, overrides or robots all the same."""

    def __post_init__(self) -> None:
        if not 0.0 < self.alpha < 1.0:
            raise ReportError("--alpha", f"must be in (0, 1), got {self.alpha!r}")
        if not 0.0 <= self.min_effect <= 10.0:
            raise ReportError("--min-effect", f"must be in [0, 10], got {self.min_effect!r}")
        if not 0.0 <= self.min_failure_increase <= 1.0:
            raise ReportError(
                "--min-failure-increase", f"must be in [0, 1], got {self.min_failure_increase!r}"
            )
        if not 0.0 < self.power < 1.0:
            raise ReportError("--power", f"must be in (0, 1), got {self.power!r}")
        if self.non_inferiority is not None and not 0.0 < self.non_inferiority <= 10.0:
            raise ReportError(
                "--non-inferiority", f"must be in (0, 10], got {self.non_inferiority!r}"
            )


def parse_fraction(text: str, option: str) -> float:
    """``5%`` or ``0.05``."""
    try:
        return float(text[:-1]) / 100.0 if text.endswith("%") else float(text)
    except ValueError:
        raise ReportError(option, f"must be like 5% or 0.05, got {text!r}") from None


# -- the comparison ---------------------------------------------------------------------------

PASS, REGRESSION, INCONCLUSIVE = "pass", "regression", "inconclusive"


@dataclass(frozen=True, kw_only=True, slots=True)
class Check:
    """One measure of one scenario x requirement: its test, its finding, what it can detect."""

    scenario: str
    requirement: str
    measure: str
    """failures | values"""
    result: TestResult
    """The one-sided test that the candidate is worse (shown even where the finding rule, not
    the test, decides)."""
    baseline: str
    """What the baseline showed (failures of runs, or the median value), as printed."""
    candidate: str
    threshold: float
    """The minimum effect that counts, in the measure's unit."""
    unit: str
    in_family: bool
    """Whether the test's p-value decides (and so is one of Holm's family)."""
    finding: str = ""
    """Why the finding rule fails the gate here, or empty."""
    power: float = 0.0
    """The probability of detecting the minimum effect at this size, by the gate's rules."""
    attainable: bool = True
    """Whether the test can reach Holm's strictest threshold alpha / m at all."""
    runs_needed: int = 0
    """Pairs (paired) or runs a side (unpaired) for the gate's power at the minimum effect: a
    values test's, campaign runs, scaled from the runs its requirement applies in by their share
    of this campaign's."""
    spread: float | None = None
    """The standard deviation the power of a values test assumes (see the module docstring)."""
    non_inferiority: TestResult | None = None
    """The non-inferiority test (``--non-inferiority``), when asked for."""
    shown_within: bool = False
    """Whether non-inferiority within the margin was shown at alpha."""
    runs_needed_within: int = 0
    """The runs with which an unchanged candidate shows non-inferiority with the gate's power."""
    significant: bool = False
    regression: bool = False

    def __post_init__(self) -> None:
        if self.measure not in ("failures", "values"):
            raise ValueError(f"measure must be failures or values, got {self.measure!r}")
        if not 0.0 <= self.power <= 1.0:
            raise ValueError(f"power must be in [0, 1], got {self.power!r}")

    def underpowered(self, settings: GateSettings) -> bool:
        return not self.attainable or self.power < settings.power

    def as_dict(self) -> dict[str, Any]:
        within = self.non_inferiority
        return {
            "scenario": self.scenario,
            "requirement": self.requirement,
            "measure": self.measure,
            "test": self.result.test,
            "statistic": _finite(self.result.statistic),
            "p_value": _finite(self.result.p_value),
            "effect": _finite(self.result.effect),
            "samples": self.result.samples,
            "baseline": self.baseline,
            "candidate": self.candidate,
            "min_effect": self.threshold,
            "unit": self.unit,
            "decided_by": "test" if self.in_family else "finding rule",
            "finding": self.finding or None,
            "power": round(self.power, 4),
            "attainable": self.attainable,
            "runs_needed": self.runs_needed,
            "spread": self.spread,
            "non_inferiority": None
            if within is None
            else {
                "test": within.test,
                "statistic": _finite(within.statistic),
                "p_value": _finite(within.p_value),
                "shown": self.shown_within,
                "runs_needed": self.runs_needed_within,
            },
            "significant": self.significant,
            "regression": self.regression,
        }


def _finite(value: float) -> float | str:
    return value if math.isfinite(value) else repr(value)


@dataclass(frozen=True, kw_only=True, slots=True)
class Comparison:
    paired: bool
    why: str
    """Why this comparison was made (paired or not), in a sentence."""
    settings: GateSettings
    checks: tuple[Check, ...]
    notes: tuple[str, ...] = field(default_factory=tuple)
    differences: tuple[str, ...] = field(default_factory=tuple)
    """How the configurations differ (compared only when allowed)."""
    baseline_campaign: Mapping[str, Any] = field(default_factory=dict)
    candidate_campaign: Mapping[str, Any] = field(default_factory=dict)

    @property
    def regressions(self) -> tuple[Check, ...]:
        return tuple(c for c in self.checks if c.regression)

    @property
    def family_size(self) -> int:
        return sum(c.in_family for c in self.checks)

    @property
    def undecided(self) -> tuple[Check, ...]:
        """The checks that keep the gate from passing: without non-inferiority, those that
        cannot detect their minimum effect with the gate's power; with it, those whose
        non-inferiority was not shown."""
        if self.settings.non_inferiority is not None:
            return tuple(c for c in self.checks if not c.shown_within)
        return tuple(c for c in self.checks if c.underpowered(self.settings))

    @property
    def verdict(self) -> str:
        if self.regressions:
            return REGRESSION
        if self.undecided or not self.checks:
            return INCONCLUSIVE
        return PASS

    @property
    def runs_needed(self) -> int:
        """Pairs (paired) or runs a side (unpaired) per scenario that the undecided checks need;
        0 when none is undecided."""
        within = self.settings.non_inferiority is not None
        return max(
            (c.runs_needed_within if within else c.runs_needed for c in self.undecided),
            default=0,
        )

    @property
    def method(self) -> str:
        if self.paired:
            return (
                "paired: failures by the finding rule (exact McNemar shown), values by Wilcoxon "
                "signed-rank"
            )
        return (
            "unpaired: failures by the finding rule (Fisher exact for declared residual risks), "
            "values by Mann-Whitney U"
        )

    def as_dict(self) -> dict[str, Any]:
        return {
            "verdict": self.verdict,
            "passed": self.verdict == PASS,
            "runs_needed": self.runs_needed or None,
            "paired": self.paired,
            "why": self.why,
            "method": self.method,
            "alpha": self.settings.alpha,
            "power": self.settings.power,
            "family_size": self.family_size,
            "min_effect": self.settings.min_effect,
            "min_failure_increase": self.settings.min_failure_increase,
            "non_inferiority": self.settings.non_inferiority,
            "differences": list(self.differences),
            "notes": list(self.notes),
            "baseline": dict(self.baseline_campaign),
            "candidate": dict(self.candidate_campaign),
            "checks": [c.as_dict() for c in self.checks],
        }


def configuration_differences(baseline: Mapping[str, Any], candidate: Mapping[str, Any]) -> list:
    """How two campaigns' configurations differ: scenarios, overrides, robot."""
    before, after = baseline["configuration"], candidate["configuration"]
    found = []
    missing = sorted(set(before.get("scenarios") or []) - set(after.get("scenarios") or []))
    extra = sorted(set(after.get("scenarios") or []) - set(before.get("scenarios") or []))
    if missing:
        found.append(f"scenarios only in the baseline: {', '.join(missing)}")
    if extra:
        found.append(f"scenarios only in the candidate: {', '.join(extra)}")
    old, new = before.get("overrides") or {}, after.get("overrides") or {}
    if old != new:
        found.append(f"overrides differ: baseline {_settings(old)}, candidate {_settings(new)}")
    old_robot, new_robot = before.get("robot") or {}, after.get("robot") or {}
    if old_robot.get("fingerprint") != new_robot.get("fingerprint"):
        found.append(
            f"robots differ: baseline {old_robot.get('name')} ({old_robot.get('fingerprint')}), "
            f"candidate {new_robot.get('name')} ({new_robot.get('fingerprint')})"
        )
    return found


def _settings(overrides: Mapping[str, Any]) -> str:
    return ", ".join(f"{k}={v}" for k, v in overrides.items()) or "none"


def _pairing(before: ScenarioRuns, after: ScenarioRuns) -> tuple[ScenarioRuns, ScenarioRuns, int]:
    """The runs of both sides that share a seed, in the candidate's order, and how many runs
    had no twin."""
    by_seed: dict[int, int] = {}
    for position, seed in enumerate(before.seed.tolist()):
        by_seed[seed] = position  # the last of a seed, as a dictionary by seed kept it
    twins = [(by_seed.get(seed), position) for position, seed in enumerate(after.seed.tolist())]
    pairs = np.array([(b, a) for b, a in twins if b is not None], dtype=np.int64).reshape(-1, 2)
    return (
        before.take(pairs[:, 0]),
        after.take(pairs[:, 1]),
        len(before) + len(after) - 2 * len(pairs),
    )


@dataclass(frozen=True, kw_only=True, slots=True)
class _Side:
    """One scenario x requirement as both campaigns ran it."""

    scenario: str
    requirement: str
    before_runs: ScenarioRuns
    after_runs: ScenarioRuns
    all_after_runs: ScenarioRuns
    """Every candidate run of the scenario, twinned or not (the finding rule reads them all)."""
    residual_risk: bool
    limit: float | None
    unit: str


def compare(
    baseline: Mapping[str, Any],
    candidate: Mapping[str, Any],
    settings: GateSettings | None = None,
    units: Mapping[str, str] | None = None,
) -> Comparison:
    """Judge ``candidate`` against ``baseline`` (both :func:`campaign_sample` dictionaries):
    the finding rule first, then what each test can detect at this size, then the tests."""
    settings = settings or GateSettings()
    units = units or {}
    baseline, candidate = _by_column(baseline), _by_column(candidate)
    differences = configuration_differences(baseline, candidate)
    if differences and not settings.allow_different:
        raise ReportError(
            "--baseline",
            "the campaigns differ in configuration (" + "; ".join(differences) + "): a "
            "difference would be the configuration's; pass --allow-different to compare anyway",
        )
    common = [s for s in baseline["scenarios"] if s in candidate["scenarios"]]
    pairings = {
        s: _pairing(baseline["scenarios"][s]["runs"], candidate["scenarios"][s]["runs"])
        for s in common
    }
    paired_runs = sum(len(p[1]) for p in pairings.values())
    paired = paired_runs > 0
    notes = []
    if paired:
        unmatched = sum(p[2] for p in pairings.values())
        why = (
            f"the campaigns share run seeds ({paired_runs} runs in pairs): common random numbers, "
            "so each run's difference is the change's, not the noise's"
        )
        if unmatched:
            notes.append(
                f"{unmatched} run(s) without a twin of the same seed are left out of the tests "
                "(the finding rule reads every candidate run)"
            )
    else:
        why = (
            f"the campaigns share no run seed (seeds {baseline['campaign'].get('seed')} and "
            f"{candidate['campaign'].get('seed')}): independent samples, compared unpaired"
        )
    sides: list[_Side] = []
    for name in common:
        before_entry, after_entry = baseline["scenarios"][name], candidate["scenarios"][name]
        if paired:
            before_runs, after_runs, _ = pairings[name]
        else:
            before_runs, after_runs = before_entry["runs"], after_entry["runs"]
        requirements = sorted(before_runs.judged_by() & after_runs.judged_by())
        if not requirements:
            notes.append(f"{name}: no requirement judged on both sides, not gated")
        risks_before = set(before_entry.get("residual_risks") or [])
        risks_after = set(after_entry.get("residual_risks") or [])
        if risks_before != risks_after:
            notes.append(
                f"{name}: the declared residual risks differ (baseline "
                f"{', '.join(sorted(risks_before)) or 'none'}, candidate "
                f"{', '.join(sorted(risks_after)) or 'none'}): only those both declare are "
                "treated as residual risks"
            )
        for requirement in requirements:
            applied = bool(
                before_runs.applicable(requirement).any()
                or after_runs.applicable(requirement).any()
            )
            if applied:
                sides.append(
                    _Side(
                        scenario=name,
                        requirement=requirement,
                        before_runs=before_runs,
                        after_runs=after_runs,
                        all_after_runs=after_entry["runs"],
                        residual_risk=requirement in risks_before & risks_after,
                        limit=(before_entry.get("limits") or {}).get(requirement),
                        unit=units.get(requirement, ""),
                    )
                )
    for name in baseline["scenarios"]:
        if name not in candidate["scenarios"]:
            notes.append(f"{name}: in the baseline only, not compared")
    uncompared = _uncompared_findings(baseline, candidate, sides)
    drafts = [(check, side) for side in sides for check in _checks(side, paired, settings)]
    family = sum(c.in_family for c, _ in drafts)
    sized = [_sized(c, side, paired, settings, family) for c, side in drafts]
    rejected = iter(holm([c.result.p_value for c in sized if c.in_family], settings.alpha))
    judged = []
    for check in sized:
        significant = next(rejected) if check.in_family else False
        judged.append(
            dataclasses.replace(
                check,
                significant=significant,
                regression=bool(check.finding)
                or (significant and check.result.effect > check.threshold),
            )
        )
    return Comparison(
        paired=paired,
        why=why,
        settings=settings,
        checks=(*judged, *uncompared),
        notes=tuple(notes),
        differences=tuple(differences),
        baseline_campaign=baseline["campaign"],
        candidate_campaign=candidate["campaign"],
    )


def _by_column(sample: Mapping[str, Any]) -> Mapping[str, Any]:
    """The sample with each scenario's runs as :class:`~reports.run_sample.ScenarioRuns`
    (a sample whose runs are dictionaries, as schema 2 kept them, is read into columns)."""
    scenarios = sample["scenarios"]
    if all(isinstance(entry["runs"], ScenarioRuns) for entry in scenarios.values()):
        return sample
    return {
        **sample,
        "scenarios": {
            name: {
                **entry,
                "runs": entry["runs"]
                if isinstance(entry["runs"], ScenarioRuns)
                else ScenarioRuns.of_dicts(entry["runs"]),
            }
            for name, entry in scenarios.items()
        },
    }


def _uncompared_findings(
    baseline: Mapping[str, Any], candidate: Mapping[str, Any], sides: Sequence[_Side]
) -> list[Check]:
    """The finding rule where there is nothing to compare with: a requirement the candidate
    judged and the baseline did not (a new requirement, or a scenario only the candidate ran,
    compared with ``allow_different``), failed in a candidate run while no declared residual
    risk (of both campaigns, or of the candidate's scenario the baseline never ran)."""
    covered = {(s.scenario, s.requirement) for s in sides}
    found = []
    for name, entry in candidate["scenarios"].items():
        risks = set(entry.get("residual_risks") or [])
        if name in baseline["scenarios"]:
            risks &= set(baseline["scenarios"][name].get("residual_risks") or [])
        runs = entry["runs"]
        for requirement in sorted(runs.judged_by()):
            if (name, requirement) in covered or requirement in risks:
                continue
            failed = runs.failed(requirement)
            if not failed.any():
                continue
            found.append(
                Check(
                    scenario=name,
                    requirement=requirement,
                    measure="failures",
                    result=TestResult(
                        "finding rule", float(failed.sum()), math.nan, 1.0, f"{len(runs)} runs"
                    ),
                    baseline="not judged",
                    candidate=f"{failed.sum()}/{len(runs)}",
                    threshold=0.0,
                    unit="fraction of runs",
                    in_family=False,
                    finding=f"fails in {failed.sum()} of {len(runs)} runs "
                    f"({_runs(runs.index[failed])}), is no declared residual risk, and the "
                    "baseline did not judge it",
                    power=1.0,
                    regression=True,
                )
            )
    return found


def _failures_finding(side: _Side, paired: bool) -> str:
    """The finding rule: a requirement that is no declared residual risk failed in any
    candidate run; in a paired comparison, any requirement failed on a seed its baseline twin
    passed."""
    requirement = side.requirement
    if not side.residual_risk:
        failed = side.all_after_runs.failed(requirement)
        if failed.any():
            return (
                f"fails in {failed.sum()} of {len(side.all_after_runs)} runs "
                f"({_runs(side.all_after_runs.index[failed])}) and is no declared residual risk"
            )
    if paired:
        anew = side.after_runs.failed(requirement) & ~side.before_runs.failed(requirement)
        if anew.any():
            return (
                f"fails in {anew.sum()} of {len(side.after_runs)} runs whose twin of the same "
                f"seed passed it ({_runs(side.after_runs.index[anew])})"
            )
    return ""


def _runs(indices: np.ndarray) -> str:
    shown = ", ".join(str(i) for i in indices[:5].tolist())
    return f"run{'s' if len(indices) > 1 else ''} {shown}" + (", ..." if len(indices) > 5 else "")


def _checks(side: _Side, paired: bool, settings: GateSettings) -> list[Check]:
    """The draft checks of one scenario x requirement: tests run, not yet sized or judged."""
    requirement = side.requirement
    failed_before = side.before_runs.failed(requirement)
    failed_after = side.after_runs.failed(requirement)
    checks = [
        Check(
            scenario=side.scenario,
            requirement=requirement,
            measure="failures",
            result=failures_increased(failed_before, failed_after, paired),
            baseline=f"{failed_before.sum()}/{len(failed_before)}",
            candidate=f"{failed_after.sum()}/{len(failed_after)}",
            threshold=settings.min_failure_increase,
            unit="fraction of runs",
            in_family=side.residual_risk and not paired,
            finding=_failures_finding(side, paired),
        )
    ]
    before_values, after_values = _values(side, paired)
    if len(before_values) and len(after_values):
        threshold = settings.min_effect * abs(side.limit) if side.limit else 0.0
        checks.append(
            Check(
                scenario=side.scenario,
                requirement=requirement,
                measure="values",
                result=values_increased(before_values, after_values, paired),
                baseline=format_value(_median(before_values), side.unit),
                candidate=format_value(_median(after_values), side.unit),
                threshold=threshold,
                unit=side.unit,
                in_family=True,
            )
        )
    return checks


def _values(side: _Side, paired: bool) -> tuple[np.ndarray, np.ndarray]:
    """The worst values the values test compares: paired, of the pairs where both have one."""
    before = side.before_runs.values(side.requirement)
    after = side.after_runs.values(side.requirement)
    if paired:
        both = ~np.isnan(before) & ~np.isnan(after)
        return before[both], after[both]
    return before[~np.isnan(before)], after[~np.isnan(after)]


def _spread(before: Sequence[float], after: Sequence[float], paired: bool) -> float:
    """The scatter a values test sees: paired, the standard deviation of the finite per-pair
    differences (both unbounded counts as no difference); unpaired, that of the baseline's
    finite values. Unbounded values are failures, which the failures measure judges."""
    before, after = np.asarray(before, dtype=float), np.asarray(after, dtype=float)
    if paired:
        with np.errstate(invalid="ignore"):
            samples = np.where(np.isinf(before) & (before == after), 0.0, after - before)
    else:
        samples = before
    finite = samples[np.isfinite(samples)]
    return float(finite.std(ddof=1)) if len(finite) > 1 else 0.0


def _sized(check: Check, side: _Side, paired: bool, settings: GateSettings, family: int) -> Check:
    """The check with what it can detect at this size (:mod:`reports.gate_sizing`) and, when
    asked for, its non-inferiority test."""
    level = settings.alpha / max(family, 1)
    n_before, n_after = len(side.before_runs), len(side.after_runs)
    if check.measure == "failures":
        failures_before = int(side.before_runs.failed(side.requirement).sum())
        if check.in_family:  # a residual risk, unpaired: Fisher's exact test
            rate = failures_before / n_before if n_before else 0.0
            power = gate_sizing.fisher_power(
                rate, settings.min_failure_increase, n_before, n_after, level
            )
            attainable = gate_sizing.smallest_rank_sum_p(n_before, n_after) <= level
            needed = gate_sizing.runs_per_side_to_detect(
                settings.min_failure_increase,
                alpha=settings.alpha,
                power=settings.power,
                family_size=max(family, 1),
                residual_risk=True,
                baseline_rate=rate,
            )
        else:
            power = gate_sizing.finding_power(settings.min_failure_increase, n_after)
            attainable = True
            needed = gate_sizing.runs_for_finding(settings.min_failure_increase, settings.power)
        check = dataclasses.replace(check, power=power, attainable=attainable, runs_needed=needed)
        return _failures_within(check, side, paired, settings) if _within(settings) else check
    before, after = _values(side, paired)
    spread = _spread(before, after, paired)
    if paired:
        attainable = gate_sizing.smallest_signed_rank_p(len(after)) <= level
        power = gate_sizing.signed_rank_power(check.threshold, spread, len(after), level)
    else:
        attainable = gate_sizing.smallest_rank_sum_p(len(before), len(after)) <= level
        power = gate_sizing.rank_sum_power(check.threshold, spread, len(before), len(after), level)
    size = gate_sizing.pairs_to_detect if paired else gate_sizing.runs_per_side_to_detect
    needed = size(
        check.threshold,
        measure="values",
        alpha=settings.alpha,
        power=settings.power,
        family_size=max(family, 1),
        spread=spread,
    )
    check = dataclasses.replace(
        check,
        power=power,
        attainable=attainable,
        runs_needed=_campaign_runs(needed, len(after), n_after),
        spread=spread,
    )
    if not _within(settings):
        return check
    margin = (settings.non_inferiority or 0.0) * abs(side.limit) if side.limit else 0.0
    within = values_within(before, after, paired, margin)
    return dataclasses.replace(
        check,
        non_inferiority=within,
        shown_within=within.p_value <= settings.alpha and not check.finding,
        runs_needed_within=_campaign_runs(
            gate_sizing.runs_to_show_non_inferiority(
                margin,
                measure="values",
                paired=paired,
                alpha=settings.alpha,
                power=settings.power,
                spread=spread,
            ),
            len(after),
            n_after,
        ),
    )


def _campaign_runs(needed: int, applicable: int, runs: int) -> int:
    """A values test's runs needed, counted over the runs its requirement applies in, as
    campaign runs at the share of them those are here (ESTOP-STOPS applies only in runs that
    e-stop)."""
    if 0 < applicable < runs and needed < gate_sizing.NEVER:
        return math.ceil(needed * runs / applicable)
    return needed


def _within(settings: GateSettings) -> bool:
    return settings.non_inferiority is not None


def _failures_within(check: Check, side: _Side, paired: bool, settings: GateSettings) -> Check:
    """Non-inferiority of failures within ``min_failure_increase``: by the finding rule no
    failure may be new, and no new failure in n runs shows the new-failure rate below the
    margin at alpha when ``(1 - margin) ** n <= alpha``; a residual risk compared unpaired by
    a Bonferroni pair of Clopper-Pearson bounds on the rate difference."""
    margin = settings.min_failure_increase
    requirement = side.requirement
    if check.in_family:
        failed_before = int(side.before_runs.failed(requirement).sum())
        failed_after = int(side.after_runs.failed(requirement).sum())
        upper = failure_rate_difference_upper(
            failed_before,
            len(side.before_runs),
            failed_after,
            len(side.after_runs),
            settings.alpha,
        )
        within = TestResult(
            "Clopper-Pearson difference bound",
            upper,
            math.nan,
            check.result.effect,
            check.result.samples,
        )
        shown = upper < margin
    else:
        runs = side.after_runs if paired else side.all_after_runs
        within = TestResult(
            "no new failure in n runs",
            float(len(runs)),
            no_new_failures_p(len(runs), margin),
            check.result.effect,
            check.result.samples,
        )
        shown = not check.finding and within.p_value <= settings.alpha
    return dataclasses.replace(
        check,
        non_inferiority=within,
        shown_within=shown,
        runs_needed_within=gate_sizing.runs_to_show_non_inferiority(
            margin, measure="failures", alpha=settings.alpha, power=settings.power
        ),
    )


def _median(values: Sequence[float] | np.ndarray) -> float:
    ordered = sorted(np.asarray(values, dtype=float).tolist())
    middle = len(ordered) // 2
    if len(ordered) % 2:
        return ordered[middle]
    low, high = ordered[middle - 1], ordered[middle]
    return high if math.isinf(high) else 0.5 * (low + high)


def _effect(check: Check) -> str:
    if check.measure == "failures":
        return f"{check.result.effect * 100:+.1f} % of runs"
    effect = check.result.effect
    text = format_value(abs(effect), check.unit)
    return ("+" if effect >= 0 else "-") + text


def _threshold(check: Check) -> str:
    if check.measure == "failures":
        return f"{check.threshold:.0%} of runs"
    if check.unit == "s" and 0.0 < check.threshold < 1.0:
        return f"{check.threshold * 1e3:.3g} ms"  # format_value rounds to whole ms
    return format_value(check.threshold, check.unit)


def _status(check: Check, settings: GateSettings) -> str:
    if check.finding:
        return f"REGRESSION (finding: {check.finding})"
    if check.regression:
        return "REGRESSION"
    if settings.non_inferiority is not None:
        if check.shown_within:
            return ""  # the verdict line says every check was shown within
        within = check.non_inferiority
        p_value = "" if within is None else f" ({within.test}, p = {within.p_value:.3g})"
        return f"NOT SHOWN within the margin{p_value}: needs {_count(check.runs_needed_within)}"
    if check.underpowered(settings):
        why = "alpha / m unattainable" if not check.attainable else f"power {check.power:.0%}"
        return (
            f"INCONCLUSIVE ({why} at the minimum effect {_threshold(check)}): "
            f"needs {_count(check.runs_needed)}"
        )
    if check.significant:
        return "(below the minimum effect)"
    return ""


def _count(runs: int) -> str:
    return "no finite campaign" if runs >= gate_sizing.NEVER else f"{runs} runs"


def render_comparison(comparison: Comparison) -> str:
    settings = comparison.settings
    lines = [
        f"comparison: {comparison.method}",
        f"why: {comparison.why}",
        f"family-wise false-alarm rate {settings.alpha:g} (Holm) over "
        f"{comparison.family_size} tests; minimum effect {settings.min_effect:.0%} of a "
        f"requirement's limit, {settings.min_failure_increase:.0%} of runs for failures, each "
        f"to be detectable with {settings.power:.0%} power",
    ]
    if settings.non_inferiority is not None:
        lines.append(
            f"non-inferiority: pass only where shown not worse by {settings.non_inferiority:.0%} "
            f"of a requirement's limit ({settings.min_failure_increase:.0%} of runs for "
            f"failures) at alpha {settings.alpha:g}, one-sided, each test at alpha (every one "
            "must pass: an intersection-union test)"
        )
    lines += [f"configuration differs (compared as asked): {d}" for d in comparison.differences]
    lines += [f"note: {note}" for note in comparison.notes]
    shown = [(c, _status(c, settings)) for c in comparison.checks]
    shown = [(c, status) for c, status in shown if status]
    if shown:
        width = max(len(c.scenario) for c, _ in shown)
        lines.append(
            f"{'scenario':<{width}}  {'requirement':<17} {'measure':<8} {'baseline':>12} "
            f"{'now':>12} {'effect':>16} {'test':<20} {'p':>9}  verdict"
        )
        for c, status in shown:
            lines.append(
                f"{c.scenario:<{width}}  {c.requirement:<17} {c.measure:<8} {c.baseline:>12} "
                f"{c.candidate:>12} {_effect(c):>16} {c.result.test:<20} "
                f"{c.result.p_value:>9.2e}  {status}"
            )
    lines.append(verdict_line(comparison))
    return "\n".join(lines)


def verdict_line(comparison: Comparison) -> str:
    """The gate's verdict in a sentence, with why."""
    verdict = comparison.verdict
    if verdict == REGRESSION:
        findings = sum(bool(c.finding) for c in comparison.regressions)
        return (
            f"{len(comparison.regressions)} regression(s), {findings} of them finding(s) of a "
            "requirement broken in the candidate (whatever the p-values): the gate fails"
        )
    if verdict == INCONCLUSIVE:
        if not comparison.checks:
            return "inconclusive: nothing was compared, so nothing is shown"
        side = "pairs (the same --seed)" if comparison.paired else "runs in each campaign"
        needed = comparison.runs_needed
        runs = (
            "no finite campaign can show it (a minimum effect of zero)"
            if needed >= gate_sizing.NEVER
            else f"run at least {needed} {side} per scenario"
        )
        what = (
            "non-inferiority is not shown"
            if comparison.settings.non_inferiority is not None
            else "the comparison cannot detect the minimum effect with "
            f"{comparison.settings.power:.0%} power at this size"
        )
        return (
            f"inconclusive: {what} in {len(comparison.undecided)} check(s); {runs}: the gate "
            "neither passes nor fails"
        )
    if comparison.settings.non_inferiority is not None:
        return (
            "shown not worse than the baseline by more than the margin in every check: the gate "
            "passes"
        )
    return (
        "no regression, and every check could detect its minimum effect with "
        f"{comparison.settings.power:.0%} power: the gate passes"
    )
