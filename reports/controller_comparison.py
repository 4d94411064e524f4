"""Controllers side by side: one row per scenario, one column per controller that ran it.

A campaign that ran the same scenario with several controllers (``default-suite-by-controller-
v1``, or a suite with ``method`` swept) holds, for each, its runs on the same seeds (common
random numbers: run i of every variant has the same plant and faults). This section sets their
outcomes next to each other: the verdict, the worst true RCM deviation, how many runs
e-stopped and the median time from a fault's onset (its effective onset where it has one) to
the e-stop. It is a description of these runs, not a test: whether one controller is better
than another at a stated confidence is what ``rcm-bench compare`` (paired on the seeds) says.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from reports.campaign_results import CampaignResults, scenario_configuration


@dataclass(frozen=True, slots=True)
class ControllerCell:
    """One scenario's runs with one controller."""

    runs: int
    outcome: str
    """pass | fail | inconclusive, as the scenario's own verdict."""
    failed_requirements: tuple[str, ...]
    worst_true_deviation_mm: float | None
    estop_runs: int
    median_estop_latency_s: float | None
    """From the first visible fault's onset to the e-stop, over the runs that e-stopped after
    it (None: no such run)."""


@dataclass(frozen=True, slots=True)
class ControllerRow:
    scenario: str
    """The scenario without its ``method`` variant (``encoder-stuck-v1``)."""
    cells: Mapping[str, ControllerCell]
    """By controller, in :attr:`ControllerComparison.controllers` order (a controller that did
    not run the scenario has no cell)."""


@dataclass(frozen=True, slots=True)
class ControllerComparison:
    controllers: tuple[str, ...]
    """The controllers (``method`` values) in the order the campaign first ran them."""
    rows: tuple[ControllerRow, ...]
    paired: bool
    """Every row's controllers ran the same seeds (common random numbers)."""


def compare_controllers(results: CampaignResults) -> ControllerComparison | None:
    """The side-by-side section, or None when no scenario ran with two controllers."""
    grouped: dict[str, dict[str, str]] = {}
    order: list[str] = []
    for label in results.scenarios:
        method = _method_of(results.summary, label)
        if method is None:
            continue
        base = _without_method(label)
        grouped.setdefault(base, {})[method] = label
        if method not in order:
            order.append(method)
    compared = {base: labels for base, labels in grouped.items() if len(labels) > 1}
    if not compared:
        return None
    rows, paired = [], True
    for base, labels in compared.items():
        seeds = {
            method: tuple(results.table.seed[results.table.of(label)].tolist())
            for method, label in labels.items()
        }
        paired = paired and len(set(seeds.values())) == 1
        rows.append(
            ControllerRow(
                scenario=base,
                cells={m: _cell(results, labels[m]) for m in order if m in labels},
            )
        )
    return ControllerComparison(tuple(order), tuple(rows), paired)


def _method_of(summary: Mapping[str, Any], label: str) -> str | None:
    settings = scenario_configuration(summary, label).get("settings") or {}
    method = settings.get("method")
    if isinstance(method, str):
        return method
    match = re.search(r"method=([^,\]]+)", label)
    return match.group(1) if match else None


def _without_method(label: str) -> str:
    """The label without its ``method`` setting (``paper-pivot-v1[lambda=0.6,method=paper]``
    is ``paper-pivot-v1[lambda=0.6]``; the settings are joined by commas)."""
    if "[" not in label:
        return label
    name, _, variant = label.partition("[")
    rest = [item for item in variant.rstrip("]").split(",") if not item.startswith("method=")]
    return f"{name}[{','.join(rest)}]" if rest else name


def _cell(results: CampaignResults, label: str) -> ControllerCell:
    entry = results.scenarios[label]
    rows = results.table.of(label)
    failed = sorted(
        name
        for name, judged in (entry.get("requirements") or {}).items()
        if judged.get("outcome") == "fail" and judged.get("residual_risk") is None
    )
    estops = results.table.estop_time_s[rows]
    latencies = estop_latencies(results)[rows]
    latencies = latencies[~np.isnan(latencies)]
    outcome = str(entry.get("outcome") or ("pass" if entry.get("passed") else "fail"))
    return ControllerCell(
        runs=len(rows),
        outcome=outcome,
        failed_requirements=tuple(failed),
        worst_true_deviation_mm=entry.get("worst_true_deviation_mm"),
        estop_runs=int(np.count_nonzero(~np.isnan(estops))),
        median_estop_latency_s=float(np.median(latencies)) if len(latencies) else None,
    )


def estop_latencies(results: CampaignResults) -> np.ndarray:
    """Each run's e-stop latency after its first visible fault's (effective) onset, NaN where
    it did not e-stop, had no visible fault, or e-stopped more than a loop before the onset."""
    faults, table = results.faults, results.table
    visible = faults.seen & ~np.isnan(faults.start_s)
    onset = np.full(len(table), np.inf)
    np.minimum.at(onset, faults.row[visible], faults.detection_start_s[visible])
    estop = table.estop_time_s
    with np.errstate(invalid="ignore"):
        counted = np.isfinite(onset) & ~np.isnan(estop) & (estop >= onset - 0.015)
    return np.where(counted, np.maximum(0.0, estop - onset), np.nan)


def comparison_table(comparison: ControllerComparison) -> tuple[list[str], list[list[str]]]:
    """Header and rows of the section's table, as text (Markdown and HTML escape it)."""
    header = ["scenario", *comparison.controllers]
    rows = []
    for row in comparison.rows:
        cells = [row.scenario]
        for controller in comparison.controllers:
            cell = row.cells.get(controller)
            cells.append("—" if cell is None else _cell_text(cell))
        rows.append(cells)
    return header, rows


def _cell_text(cell: ControllerCell) -> str:
    verdict = cell.outcome.upper() if cell.outcome != "pass" else "pass"
    if cell.failed_requirements:
        verdict += f" ({', '.join(cell.failed_requirements)})"
    worst = (
        "—" if cell.worst_true_deviation_mm is None else f"{cell.worst_true_deviation_mm:.3f} mm"
    )
    latency = (
        ""
        if cell.median_estop_latency_s is None
        else f", median {cell.median_estop_latency_s * 1e3:.0f} ms to stop"
    )
    return f"{verdict}; worst {worst}; {cell.estop_runs}/{cell.runs} e-stopped{latency}"


def comparison_intro(comparison: ControllerComparison) -> str:
    pairing = (
        "on the same seeds (common random numbers: run i of each controller met the same plant "
        "and faults)"
        if comparison.paired
        else "not on the same seeds (the runs are not paired)"
    )
    return (
        f"The same scenarios with {len(comparison.controllers)} controllers, {pairing}. Each "
        "cell: the scenario's verdict, its worst true RCM deviation, the runs that e-stopped and "
        "the median time from the fault's onset to the stop. These describe the runs; `rcm-bench "
        "compare` tests a difference between two controllers, paired on the seeds."
    )
