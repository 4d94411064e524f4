"""The regression gate: did safety get worse, told apart from noise at a stated error rate.

A baseline (:func:`campaign_sample`, schema ``rcm-bench-baseline/2``) keeps what the tests need:
per scenario, every run's seed, its worst true deviation and, per requirement, whether it
applied, whether it held and its worst value; the requirements' limits; the declared residual
risks; and the configuration (scenarios, ``--set`` overrides, the robot's fingerprint, seed,
runs, git revision).

:func:`compare` judges a candidate campaign against it, scenario by requirement, with two
one-sided tests each (:mod:`reports.statistics`):

* **failures**: does the requirement fail in more runs?
* **values**: are the per-run worst values (deviation, detection latency, depth, ...) larger?

When both campaigns ran the same run seeds the comparison is **paired** (common random numbers:
run i of both met the same plant, faults and noise, so a difference is the change's, not
luck's): exact McNemar and Wilcoxon signed-rank. Otherwise it is **unpaired**: Fisher's exact
test and Mann-Whitney U, which assume independent runs of one configuration on each side (runs
of one campaign are: each has its own seed from ``np.random.SeedSequence``). The family-wise
false-alarm rate is held at ``alpha`` across all scenario x requirement x test by Holm's
procedure. A significant change still passes when its effect is below the minimum effect
configured: ``min_effect`` of the requirement's limit for values, ``min_failure_increase`` (a
fraction of runs) for failures. A declared residual risk is compared like any requirement: one
that grows is a regression.

Campaigns of different scenarios, overrides or robots are not compared unless asked for
(``allow_different``): the difference would be the configuration's, and the verdict says so.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from reports.campaign_results import CampaignResults
from reports.errors import ReportError
from reports.statistics import TestResult, failures_increased, holm, values_increased
from reports.units import format_value

SCHEMA = "rcm-bench-baseline/2"
OLDER_SCHEMAS = ("rcm-bench-baseline/1",)


@dataclass(frozen=True, kw_only=True, slots=True)
class GateSettings:
    alpha: float = 0.05
    """The family-wise false-alarm rate: the probability that unchanged code fails the gate."""
    min_effect: float = 0.01
    """The smallest value shift that counts, as a fraction of the requirement's limit (1 %: 10
    um of the 1 mm RCM tolerance)."""
    min_failure_increase: float = 0.0
    """The smallest increase of the failure rate that counts (a fraction of runs)."""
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


def parse_fraction(text: str, option: str) -> float:
    """``5%`` or ``0.05``."""
    try:
        return float(text[:-1]) / 100.0 if text.endswith("%") else float(text)
    except ValueError:
        raise ReportError(option, f"must be like 5% or 0.05, got {text!r}") from None


# -- the baseline -----------------------------------------------------------------------------


def _limit(verdicts: Sequence[Mapping[str, Any]]) -> float | None:
    """A requirement's limit, read back from a verdict as worst + margin."""
    for verdict in verdicts:
        worst, margin = verdict.get("worst"), verdict.get("margin")
        if worst is not None and margin is not None:
            return float(worst) + float(margin)
    return None


def campaign_sample(results: CampaignResults) -> dict[str, Any]:
    """A campaign as the gate needs it: its configuration and every run's figures."""
    summary = results.summary
    configuration = summary.get("configuration") or {}
    scenarios: dict[str, Any] = {}
    for name, entry in results.scenarios.items():
        runs = results.runs_of(name)
        requirements = entry["requirements"]
        scenarios[name] = {
            "residual_risks": sorted(
                r for r, v in requirements.items() if v.get("residual_risk") is not None
            ),
            "limits": {
                requirement: _limit(
                    [v for run in runs for v in run.verdicts if v["requirement"] == requirement]
                )
                for requirement in requirements
            },
            "runs": [
                {
                    "index": run.index,
                    "seed": run.seed,
                    "worst_true_deviation_m": run.worst_true_deviation_m,
                    "verdicts": {
                        v["requirement"]: {
                            "applicable": bool(v["applicable"]),
                            "passed": bool(v["passed"]),
                            "worst": v["worst"],
                        }
                        for v in run.verdicts
                    },
                }
                for run in runs
            ],
        }
    return {
        "schema": SCHEMA,
        "campaign": {
            key: summary.get(key)
            for key in (
                "seed",
                "config_hash",
                "package_version",
                "git_revision",
                "created_utc",
                "runs",
                "runs_per_scenario",
            )
        },
        "configuration": {
            "scenarios": sorted(results.scenarios),
            "overrides": configuration.get("overrides"),
            "robot": configuration.get("robot"),
        },
        "scenarios": scenarios,
    }


def write_baseline(results: CampaignResults, path: str | Path) -> Path:
    path = Path(path)
    temporary = path.with_name(path.name + ".tmp")
    try:
        temporary.write_text(json.dumps(campaign_sample(results), indent=1) + "\n", "utf-8")
        temporary.replace(path)
    except OSError as error:
        raise ReportError("--write", f"cannot be written ({error.strerror})", str(path)) from None
    return path


def load_baseline(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    try:
        baseline = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ReportError("--baseline", "no such file", str(path)) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ReportError("--baseline", f"cannot be read ({error})", str(path)) from None
    schema = baseline.get("schema") if isinstance(baseline, Mapping) else None
    if schema in OLDER_SCHEMAS:
        raise ReportError(
            "schema",
            f"{schema} keeps no per-run values for the gate's tests: write the baseline again "
            "with rcm-bench baseline DIR --write FILE",
            str(path),
        )
    if schema != SCHEMA:
        raise ReportError("schema", f"not an rcm-bench baseline (expected {SCHEMA})", str(path))
    for key in ("campaign", "configuration", "scenarios"):
        if not isinstance(baseline.get(key), Mapping):
            raise ReportError(key, "missing or not a table in the baseline", str(path))
    for name, entry in baseline["scenarios"].items():
        if not isinstance(entry, Mapping) or not isinstance(entry.get("runs"), list):
            raise ReportError(f"scenarios.{name}.runs", "missing or not a list", str(path))
    return dict(baseline)


# -- the comparison ---------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Check:
    """One test of one scenario x requirement."""

    scenario: str
    requirement: str
    measure: str
    """failures | values"""
    result: TestResult
    baseline: str
    """What the baseline showed (failures of runs, or the median value), as printed."""
    candidate: str
    threshold: float
    """The minimum effect that counts, in the measure's unit."""
    unit: str
    significant: bool = False
    regression: bool = False

    def as_dict(self) -> dict[str, Any]:
        return {
            "scenario": self.scenario,
            "requirement": self.requirement,
            "measure": self.measure,
            "test": self.result.test,
            "statistic": _finite(self.result.statistic),
            "p_value": self.result.p_value,
            "effect": _finite(self.result.effect),
            "samples": self.result.samples,
            "baseline": self.baseline,
            "candidate": self.candidate,
            "min_effect": self.threshold,
            "unit": self.unit,
            "significant": self.significant,
            "regression": self.regression,
        }


def _finite(value: float) -> float | str:
    return value if math.isfinite(value) else repr(value)


@dataclass(frozen=True, slots=True)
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
    def method(self) -> str:
        if self.paired:
            return "paired: exact McNemar (failures), Wilcoxon signed-rank (values)"
        return "unpaired: Fisher exact (failures), Mann-Whitney U (values)"

    def as_dict(self) -> dict[str, Any]:
        return {
            "passed": not self.regressions,
            "paired": self.paired,
            "why": self.why,
            "method": self.method,
            "alpha": self.settings.alpha,
            "family_size": len(self.checks),
            "min_effect": self.settings.min_effect,
            "min_failure_increase": self.settings.min_failure_increase,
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


def _pairing(before: Sequence[Mapping], after: Sequence[Mapping]) -> tuple[list, list, int]:
    """The runs of both sides that share a seed, in order, and how many runs had no twin."""
    by_seed = {run["seed"]: run for run in before}
    pairs_before, pairs_after = [], []
    for run in after:
        twin = by_seed.get(run["seed"])
        if twin is not None:
            pairs_before.append(twin)
            pairs_after.append(run)
    return pairs_before, pairs_after, len(before) + len(after) - 2 * len(pairs_after)


def _failed(run: Mapping[str, Any], requirement: str) -> bool:
    verdict = run["verdicts"].get(requirement)
    return verdict is not None and verdict["applicable"] and not verdict["passed"]


def _value(run: Mapping[str, Any], requirement: str) -> float | None:
    """The run's worst value of the requirement; a failure without a bound (a fault never
    detected) is +inf; None when it did not apply."""
    verdict = run["verdicts"].get(requirement)
    if verdict is None or not verdict["applicable"]:
        return None
    if verdict["worst"] is None:
        return math.inf if not verdict["passed"] else None
    return float(verdict["worst"])


def compare(
    baseline: Mapping[str, Any],
    candidate: Mapping[str, Any],
    settings: GateSettings | None = None,
    units: Mapping[str, str] | None = None,
) -> Comparison:
    """Judge ``candidate`` against ``baseline`` (both :func:`campaign_sample` dictionaries)."""
    settings = settings or GateSettings()
    units = units or {}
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
            notes.append(f"{unmatched} run(s) without a twin of the same seed are left out")
    else:
        why = (
            f"the campaigns share no run seed (seeds {baseline['campaign'].get('seed')} and "
            f"{candidate['campaign'].get('seed')}): independent samples, compared unpaired"
        )
    checks: list[Check] = []
    for name in common:
        before_entry, after_entry = baseline["scenarios"][name], candidate["scenarios"][name]
        if paired:
            before_runs, after_runs, _ = pairings[name]
        else:
            before_runs, after_runs = before_entry["runs"], after_entry["runs"]
        requirements = sorted(
            {r for run in before_runs for r in run["verdicts"]}
            & {r for run in after_runs for r in run["verdicts"]}
        )
        if not requirements:
            notes.append(f"{name}: no requirement judged on both sides, not gated")
        for requirement in requirements:
            limit = (before_entry.get("limits") or {}).get(requirement)
            checks.extend(
                _checks(
                    name,
                    requirement,
                    before_runs,
                    after_runs,
                    paired,
                    settings,
                    limit,
                    units.get(requirement, ""),
                )
            )
    for name in baseline["scenarios"]:
        if name not in candidate["scenarios"]:
            notes.append(f"{name}: in the baseline only, not compared")
    rejected = holm([c.result.p_value for c in checks], settings.alpha)
    judged = [
        dataclasses.replace(
            check,
            significant=significant,
            regression=significant and check.result.effect > check.threshold,
        )
        for check, significant in zip(checks, rejected, strict=True)
    ]
    return Comparison(
        paired=paired,
        why=why,
        settings=settings,
        checks=tuple(judged),
        notes=tuple(notes),
        differences=tuple(differences),
        baseline_campaign=baseline["campaign"],
        candidate_campaign=candidate["campaign"],
    )


def _checks(
    scenario: str,
    requirement: str,
    before_runs: Sequence[Mapping[str, Any]],
    after_runs: Sequence[Mapping[str, Any]],
    paired: bool,
    settings: GateSettings,
    limit: float | None,
    unit: str,
) -> list[Check]:
    checks = []
    applied = [
        run
        for run in (*before_runs, *after_runs)
        if (run["verdicts"].get(requirement) or {}).get("applicable")
    ]
    if not applied:
        return checks
    failed_before = [_failed(r, requirement) for r in before_runs]
    failed_after = [_failed(r, requirement) for r in after_runs]
    checks.append(
        Check(
            scenario,
            requirement,
            "failures",
            failures_increased(failed_before, failed_after, paired),
            f"{sum(failed_before)}/{len(failed_before)}",
            f"{sum(failed_after)}/{len(failed_after)}",
            settings.min_failure_increase,
            "fraction of runs",
        )
    )
    if paired:
        values = [
            (a, b)
            for a, b in (
                (_value(x, requirement), _value(y, requirement))
                for x, y in zip(before_runs, after_runs, strict=True)
            )
            if a is not None and b is not None
        ]
        before_values = [a for a, _ in values]
        after_values = [b for _, b in values]
    else:
        before_values = [v for r in before_runs if (v := _value(r, requirement)) is not None]
        after_values = [v for r in after_runs if (v := _value(r, requirement)) is not None]
    if before_values and after_values:
        threshold = settings.min_effect * abs(limit) if limit else 0.0
        checks.append(
            Check(
                scenario,
                requirement,
                "values",
                values_increased(before_values, after_values, paired),
                format_value(_median(before_values), unit),
                format_value(_median(after_values), unit),
                threshold,
                unit,
            )
        )
    return checks


def _median(values: Sequence[float]) -> float:
    ordered = sorted(values)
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


def render_comparison(comparison: Comparison) -> str:
    settings = comparison.settings
    lines = [
        f"comparison: {comparison.method}",
        f"why: {comparison.why}",
        f"family-wise false-alarm rate {settings.alpha:g} (Holm) over {len(comparison.checks)} "
        f"tests; minimum effect {settings.min_effect:.0%} of a requirement's limit, "
        f"{settings.min_failure_increase:.0%} of runs for failures",
    ]
    lines += [f"configuration differs (compared as asked): {d}" for d in comparison.differences]
    lines += [f"note: {note}" for note in comparison.notes]
    shown = [c for c in comparison.checks if c.significant]
    if shown:
        width = max(len(c.scenario) for c in shown)
        lines.append(
            f"{'scenario':<{width}}  {'requirement':<17} {'measure':<8} {'baseline':>12} "
            f"{'now':>12} {'effect':>16} {'test':<20} {'p':>9}"
        )
        for c in shown:
            lines.append(
                f"{c.scenario:<{width}}  {c.requirement:<17} {c.measure:<8} {c.baseline:>12} "
                f"{c.candidate:>12} {_effect(c):>16} {c.result.test:<20} "
                f"{c.result.p_value:>9.2e}"
                + ("  REGRESSION" if c.regression else "  (below the minimum effect)")
            )
    count = len(comparison.regressions)
    if count:
        lines.append(f"{count} regression(s): the gate fails")
    else:
        lines.append(
            "no significant change that reaches the minimum effect: the gate passes"
            if not shown
            else "no regression beyond the minimum effect: the gate passes"
        )
    return "\n".join(lines)
