"""The regression gate: a baseline of a campaign's verdicts, and a comparison against it.

A baseline keeps, per scenario, the worst true deviation and, per requirement, whether it held,
its worst value and margin. :func:`compare` lists per scenario x requirement what changed:

* **new failure**: a requirement that held in the baseline fails now;
* **deviation increase**: the worst true deviation grew beyond the tolerance (relative, with a
  1 um floor so that microns of noise on a near-zero deviation are not a regression);
* **slower detection**: a fault's worst e-stop latency (FAULT-ESTOP) grew beyond the tolerance
  (with a one-loop floor);
* **missing**: a scenario of the baseline was not run.

Improvements are listed too, but only regressions fail the gate. Compare like with like: the
same scenarios, runs and seed (the baseline records the config hash; a different one is
reported, not refused, because a controller change is exactly what the gate is for).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from reports.campaign_results import CampaignResults
from reports.errors import ReportError

SCHEMA = "rcm-bench-baseline/1"
DEVIATION_FLOOR_MM = 1.0e-3
DETECTION_FLOOR_S = 0.015


def make_baseline(results: CampaignResults) -> dict[str, Any]:
    summary = results.summary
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
            )
        },
        "scenarios": {
            name: {
                "worst_true_deviation_mm": entry.get("worst_true_deviation_mm"),
                "requirements": {
                    requirement: {
                        "passed": verdict["passed"],
                        "runs_applicable": verdict["runs_applicable"],
                        "worst": verdict["worst"],
                        "worst_margin": verdict["worst_margin"],
                    }
                    for requirement, verdict in entry["requirements"].items()
                },
            }
            for name, entry in results.scenarios.items()
        },
    }


def write_baseline(results: CampaignResults, path: str | Path) -> Path:
    path = Path(path)
    temporary = path.with_name(path.name + ".tmp")
    temporary.write_text(json.dumps(make_baseline(results), indent=2) + "\n", encoding="utf-8")
    temporary.replace(path)
    return path


def load_baseline(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    try:
        baseline = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ReportError("--baseline", "no such file", str(path)) from None
    except (OSError, json.JSONDecodeError) as error:
        raise ReportError("--baseline", f"cannot be read ({error})", str(path)) from None
    if not isinstance(baseline, Mapping) or baseline.get("schema") != SCHEMA:
        raise ReportError("schema", f"not an rcm-bench baseline (expected {SCHEMA})", str(path))
    return dict(baseline)


def parse_tolerance(text: str) -> float:
    """``5%`` or ``0.05``: a relative tolerance in [0, 10]."""
    try:
        value = float(text[:-1]) / 100.0 if text.endswith("%") else float(text)
    except ValueError:
        raise ReportError("--tolerance", f"must be like 5% or 0.05, got {text!r}") from None
    if not 0.0 <= value <= 10.0:
        raise ReportError("--tolerance", f"must be between 0% and 1000%, got {text!r}")
    return value


@dataclass(frozen=True, slots=True)
class Change:
    scenario: str
    requirement: str
    kind: str
    """new failure | deviation increase | slower detection | missing | fixed | improvement"""
    baseline: float | str | None
    current: float | str | None
    regression: bool

    def as_dict(self) -> dict[str, Any]:
        return {
            "scenario": self.scenario,
            "requirement": self.requirement,
            "kind": self.kind,
            "baseline": self.baseline,
            "current": self.current,
            "regression": self.regression,
        }


@dataclass(frozen=True, slots=True)
class Comparison:
    changes: tuple[Change, ...]
    same_campaign: bool
    """Whether the baseline's config hash is this campaign's."""

    @property
    def regressions(self) -> tuple[Change, ...]:
        return tuple(c for c in self.changes if c.regression)


def compare(results: CampaignResults, baseline: Mapping[str, Any], tolerance: float) -> Comparison:
    changes: list[Change] = []
    current = results.scenarios
    for name, before in baseline["scenarios"].items():
        now = current.get(name)
        if now is None:
            changes.append(Change(name, "-", "missing", "run", "not run", True))
            continue
        old_worst, new_worst = (
            before.get("worst_true_deviation_mm"),
            now.get("worst_true_deviation_mm"),
        )
        if old_worst is not None and new_worst is not None:
            allowed = max(old_worst * tolerance, DEVIATION_FLOOR_MM)
            if new_worst > old_worst + allowed:
                changes.append(
                    Change(name, "RCM-TRUE", "deviation increase", old_worst, new_worst, True)
                )
            elif new_worst < old_worst - allowed:
                changes.append(Change(name, "RCM-TRUE", "improvement", old_worst, new_worst, False))
        for requirement, old in before["requirements"].items():
            new = now["requirements"].get(requirement)
            if new is None:
                continue
            if old["passed"] and not new["passed"]:
                changes.append(Change(name, requirement, "new failure", "pass", "FAIL", True))
            elif not old["passed"] and new["passed"]:
                changes.append(Change(name, requirement, "fixed", "FAIL", "pass", False))
            if requirement == "FAULT-ESTOP" and old["worst"] is not None:
                if new["worst"] is None:
                    if new["runs_applicable"]:
                        changes.append(
                            Change(
                                name, requirement, "slower detection", old["worst"], "never", True
                            )
                        )
                    continue
                allowed = max(old["worst"] * tolerance, DETECTION_FLOOR_S)
                if new["worst"] > old["worst"] + allowed:
                    changes.append(
                        Change(
                            name, requirement, "slower detection", old["worst"], new["worst"], True
                        )
                    )
    same = baseline.get("campaign", {}).get("config_hash") == results.summary.get("config_hash")
    return Comparison(tuple(changes), same)


def render_comparison(comparison: Comparison, tolerance: float) -> str:
    def cell(value: float | str | None, kind: str) -> str:
        if isinstance(value, float):
            return (
                f"{value:.3f} mm"
                if kind in ("deviation increase", "improvement")
                else (f"{value:.3f} s")
            )
        return "-" if value is None else str(value)

    lines = []
    if not comparison.same_campaign:
        lines.append(
            "note: the baseline is of another campaign configuration (scenarios, runs, seed or "
            "settings differ): compare like with like"
        )
    if not comparison.changes:
        lines.append(f"no change beyond the tolerance ({tolerance:.0%}): the gate passes")
        return "\n".join(lines)
    width = max(len(c.scenario) for c in comparison.changes)
    lines.append(
        f"{'scenario':<{width}}  {'requirement':<12} {'change':<19} {'baseline':>10} {'now':>10}"
    )
    for c in comparison.changes:
        lines.append(
            f"{c.scenario:<{width}}  {c.requirement:<12} {c.kind:<19} "
            f"{cell(c.baseline, c.kind):>10} {cell(c.current, c.kind):>10}"
            + ("  REGRESSION" if c.regression else "")
        )
    count = len(comparison.regressions)
    lines.append(
        f"{count} regression(s): the gate fails" if count else "no regression: the gate passes"
    )
    return "\n".join(lines)
