"""The regression gate's baseline: a campaign's per-run values and configuration, in a file.

:func:`campaign_sample` reads what the gate compares from a stored campaign, by column;
:func:`write_baseline` writes it as ``rcm-bench-baseline/3`` (JSON, its per-run columns
compressed: :mod:`reports.run_sample`; a few MB for 100,000 runs) and :func:`load_baseline`
reads it back, or a baseline of schema 2 (a JSON dictionary per run). Apart from the gate's
tests (:mod:`reports.regression_gate`), so that writing a baseline loads no statistics.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from reports.campaign_results import CampaignResults, VerdictColumn
from reports.errors import ReportError
from reports.run_sample import RequirementRuns, ScenarioRuns, decode_runs, encode_runs

SCHEMA = "rcm-bench-baseline/3"
READABLE_SCHEMAS = ("rcm-bench-baseline/2",)
"""Older baselines read as they are (schema 2: a JSON dictionary per run)."""
OLDER_SCHEMAS = ("rcm-bench-baseline/1",)


def _limit(column: VerdictColumn, rows: np.ndarray) -> float | None:
    """A requirement's limit, read back from the first verdict with both: worst + margin."""
    known = column.judged[rows] & ~np.isnan(column.worst[rows]) & ~np.isnan(column.margin[rows])
    if not known.any():
        return None
    first = rows[int(np.argmax(known))]
    return float(column.worst[first]) + float(column.margin[first])


def campaign_sample(results: CampaignResults) -> dict[str, Any]:
    """A campaign as the gate needs it: its configuration and every run's figures, per
    scenario a :class:`~reports.run_sample.ScenarioRuns` (read by column)."""
    summary = results.summary
    configuration = summary.get("configuration") or {}
    table = results.table
    scenarios: dict[str, Any] = {}
    for name, entry in results.scenarios.items():
        rows = table.of(name)
        requirements = entry["requirements"]
        columns = {requirement: results.verdicts(requirement) for requirement in requirements}
        scenarios[name] = {
            "residual_risks": sorted(
                r for r, v in requirements.items() if v.get("residual_risk") is not None
            ),
            "limits": {r: _limit(column, rows) for r, column in columns.items()},
            "runs": ScenarioRuns(
                index=table.index[rows],
                seed=table.seed[rows],
                worst_true_deviation_m=table.worst_true_deviation_m[rows],
                requirements={
                    r: RequirementRuns(
                        c.judged[rows], c.applicable[rows], c.passed[rows], c.worst[rows]
                    )
                    for r, c in columns.items()
                },
            ),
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
    sample = campaign_sample(results)
    encoded = {
        **sample,
        "scenarios": {
            name: {**entry, "runs": encode_runs(entry["runs"])}
            for name, entry in sample["scenarios"].items()
        },
    }
    temporary = path.with_name(path.name + ".tmp")
    try:
        temporary.write_text(json.dumps(encoded, indent=1) + "\n", "utf-8")
        temporary.replace(path)
    except OSError as error:
        raise ReportError("--write", f"cannot be written ({error.strerror})", str(path)) from None
    return path


def load_baseline(path: str | Path) -> dict[str, Any]:
    """A baseline file (schema 3, or 2: its runs a dictionary each), its runs as
    :class:`~reports.run_sample.ScenarioRuns`."""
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
    if schema not in (SCHEMA, *READABLE_SCHEMAS):
        raise ReportError("schema", f"not an rcm-bench baseline (expected {SCHEMA})", str(path))
    for key in ("campaign", "configuration", "scenarios"):
        if not isinstance(baseline.get(key), Mapping):
            raise ReportError(key, "missing or not a table in the baseline", str(path))
    scenarios = {}
    for name, entry in baseline["scenarios"].items():
        where = f"scenarios.{name}.runs"
        if schema == SCHEMA:
            if not isinstance(entry, Mapping):
                raise ReportError(f"scenarios.{name}", "not a table", str(path))
            try:
                runs = decode_runs(entry.get("runs"), where)
            except ReportError as error:
                raise ReportError(error.field, error.problem, str(path)) from None
        else:
            if not isinstance(entry, Mapping) or not isinstance(entry.get("runs"), list):
                raise ReportError(where, "missing or not a list", str(path))
            runs = ScenarioRuns.of_dicts(entry["runs"])
        scenarios[name] = {**entry, "runs": runs}
    return {**baseline, "scenarios": scenarios}
