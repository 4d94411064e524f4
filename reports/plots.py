"""The report's plots, as inline SVG strings (matplotlib's SVG backend: no script, no fonts or
images from elsewhere, so the HTML report reads offline).

* Deviation box plots per lambda x speed x method, as the paper's Figs. 9-10: the per-loop true
  deviation over the operator's phase of every run of each pivot variant.
* The worst run's deviation over time, with mode and safety-level bands and the kappa*eps and
  eps lines.
* Loop-time histograms as Fig. 8: the modelled idle and busy loop times and our safety core's
  measured compute time.
"""

from __future__ import annotations

import io
import re
from collections.abc import Mapping, Sequence
from typing import Any

import matplotlib

matplotlib.use("svg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Patch

plt.rcParams.update({"svg.fonttype": "none", "font.size": 9, "axes.grid": True, "grid.alpha": 0.3})
LEVEL_COLOURS = {"speed_limited": "#f6d55c", "estop": "#ed553b"}
MODE_COLOURS = {
    "unconstrained": "#dfe7fd",
    "rcm": "#ffffff",
    "insertion": "#d5f5e3",
    "idle": "#eeeeee",
}


def _svg(figure: plt.Figure) -> str:
    buffer = io.StringIO()
    figure.savefig(buffer, format="svg", bbox_inches="tight")
    plt.close(figure)
    text = buffer.getvalue()
    # Inline: drop the XML prolog and DOCTYPE, keep the <svg> element.
    return text[text.index("<svg") :]


def _variant(label: str) -> dict[str, str]:
    """``paper-pivot-v1[lambda=0.6,method=reference,speed_deg_s=12.0]`` -> its settings."""
    match = re.search(r"\[(.*)\]$", label)
    if not match:
        return {}
    return dict(item.split("=", 1) for item in match.group(1).split(","))


def deviation_boxplots(per_scenario_deviation_mm: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """Box plots of per-loop true deviation, each box given by its statistics (matplotlib's
    ``bxp``: quartiles, whiskers and fliers, in mm; :func:`reports.run_sketch.box_statistics`):
    the lambda x speed x method sweeps laid out as the paper's Figs. 9-10 (one panel per method
    and lambda, one box per pivot rate), every other scenario one box each."""
    variants = {label: _variant(label) for label in per_scenario_deviation_mm}
    swept = {
        label: v for label, v in variants.items() if {"lambda", "speed_deg_s", "method"} <= set(v)
    }
    others = [label for label in per_scenario_deviation_mm if label not in swept]
    figures = []
    if swept:
        figures.append(_sweep_boxplots(per_scenario_deviation_mm, swept))
    if others:
        figure, axis = plt.subplots(figsize=(min(12.0, max(5.0, 0.7 * len(others))), 3.6))
        axis.bxp([per_scenario_deviation_mm[k] for k in others], showfliers=True)
        axis.set_xticks(range(1, len(others) + 1), others, rotation=35, ha="right")
        axis.set_ylabel("true RCM deviation per loop (mm)")
        figures.append(_svg(figure))
    return figures


def _sweep_boxplots(
    data: Mapping[str, Mapping[str, Any]], variants: Mapping[str, Mapping[str, str]]
) -> str:
    methods = sorted({v["method"] for v in variants.values()})
    lambdas = sorted({float(v["lambda"]) for v in variants.values()}, reverse=True)
    speeds = sorted({float(v["speed_deg_s"]) for v in variants.values()})
    figure, axes = plt.subplots(
        len(methods),
        len(lambdas),
        figsize=(3.2 * len(lambdas), 2.8 * len(methods)),
        squeeze=False,
        sharey="row",
    )
    for row, method in enumerate(methods):
        for column, lam in enumerate(lambdas):
            axis = axes[row][column]
            boxes, ticks = [], []
            for speed in speeds:
                for label, v in variants.items():
                    key = (v["method"], float(v["lambda"]), float(v["speed_deg_s"]))
                    if key == (method, lam, speed):
                        boxes.append(data[label])
                        ticks.append(f"{speed:g}")
            if boxes:
                axis.bxp(boxes, showfliers=True)
                axis.set_xticks(range(1, len(ticks) + 1), ticks)
            axis.set_title(f"{method}, λ = {lam:g}")
            axis.set_xlabel("pivot rate (°/s)")
            if column == 0:
                axis.set_ylabel("true deviation (mm)")
    figure.tight_layout()
    return _svg(figure)


def deviation_timeline(
    trace: Mapping[str, np.ndarray], epsilon_mm: float, kappa: float, title: str
) -> str:
    """One run's true and measured deviation over time, with mode and level bands."""
    time = np.asarray(trace["time_s"], dtype=float)
    figure, axis = plt.subplots(figsize=(9.0, 3.4))
    _bands(axis, time, list(trace["mode"]), MODE_COLOURS)
    _bands(axis, time, list(trace["level"]), LEVEL_COLOURS)
    axis.plot(time, np.asarray(trace["true_deviation_m"]) * 1e3, label="true", color="#173f5f")
    measured = np.asarray(trace["measured_deviation_m"], dtype=float) * 1e3
    axis.plot(time, measured, label="measured (d_rcm)", color="#3caea3", linewidth=0.9)
    axis.axhline(kappa * epsilon_mm, color="#f6a01a", linestyle="--", label="κε (Vmax lowered)")
    axis.axhline(epsilon_mm, color="#c0392b", linestyle="--", label="ε (e-stop)")
    axis.set_xlabel("time (s)")
    axis.set_ylabel("RCM deviation (mm)")
    axis.set_title(title)
    handles, _ = axis.get_legend_handles_labels()
    handles += [Patch(color=c, label=f"level {k}") for k, c in LEVEL_COLOURS.items()]
    handles += [Patch(color=MODE_COLOURS["unconstrained"], label="mode unconstrained")]
    # Below the axes, never over the curve it explains.
    axis.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.2), fontsize=7, ncol=4)
    figure.tight_layout()
    return _svg(figure)


def _bands(axis: plt.Axes, time: np.ndarray, states: Sequence[str], colours: Mapping) -> None:
    start = 0
    for i in range(1, len(states) + 1):
        if i == len(states) or states[i] != states[start]:
            colour = colours.get(states[start])
            if colour is not None and colour != "#ffffff":
                end = time[i] if i < len(time) else time[-1]
                axis.axvspan(time[start], end, color=colour, alpha=0.5, linewidth=0)
            start = i


def loop_time_histograms(
    series_ms: Mapping[str, tuple[np.ndarray, np.ndarray]], limit_ms: float = 14.0
) -> str:
    """Histograms of loop times (ms), one per series of (values, counts), with the paper's
    14 ms line (Fig. 8)."""
    figure, axis = plt.subplots(figsize=(7.0, 3.2))
    top = max(limit_ms * 1.1, max(float(np.max(v)) for v, _ in series_ms.values()) * 1.05)
    bins = np.linspace(0.0, top, 80)
    for label, (values, counts) in series_ms.items():
        loops = int(np.sum(counts))
        axis.hist(values, bins=bins, weights=counts, alpha=0.6, label=f"{label} ({loops} loops)")
    axis.axvline(limit_ms, color="#c0392b", linestyle="--", label=f"{limit_ms:g} ms (paper)")
    axis.set_yscale("log")
    axis.set_xlabel("loop time (ms)")
    axis.set_ylabel("loops")
    axis.legend(fontsize=7)
    return _svg(figure)


INSERTION_COLUMNS = 3
"""Panels per row of the insertion figure."""


def insertion_depth(per_scenario: Mapping[str, Sequence[Mapping[str, np.ndarray]]]) -> str:
    """Tip-to-surface distance against the slider's advance, a panel per scenario and a line
    per run, as the paper's Figs. 13-14: the OCT volumes as points, the true distance as a
    line, the target depth and the hard limit dashed."""
    count = len(per_scenario)
    columns = min(count, INSERTION_COLUMNS)
    rows = -(-count // columns)
    figure, axes = plt.subplots(
        rows, columns, figsize=(4.6 * columns, 3.4 * rows), sharey=True, squeeze=False
    )
    for axis in axes.flat[count:]:
        axis.set_visible(False)
    for axis, (scenario, traces) in zip(axes.flat, per_scenario.items(), strict=False):
        for index, trace in enumerate(traces):
            colour = f"C{index % 10}"
            run_id = int(trace["run_id"][0]) if "run_id" in trace else index
            advance = np.asarray(trace["slider_advance_m"], dtype=float) * 1e6
            inside = np.isfinite(advance)
            true = np.asarray(trace["tip_distance_m"], dtype=float) * 1e6
            axis.plot(advance[inside], true[inside], color=colour, linewidth=0.8, alpha=0.8)
            readings = np.asarray(trace["oct_distance_m"], dtype=float) * 1e6
            new = inside & np.isfinite(readings)
            new[1:] &= readings[1:] != readings[:-1]
            axis.plot(
                advance[new], readings[new], "o", color=colour, markersize=3, label=f"run {run_id}"
            )
        first = traces[0]
        target = float(first["target_depth_m"][0]) * 1e6
        limit = float(first["hard_limit_m"][0]) * 1e6
        axis.axhline(0.0, color="#7f7f7f", linewidth=0.6)
        axis.axhline(-target, color="#f6a01a", linestyle="--", label=f"target -{target:.0f} µm")
        axis.axhline(-limit, color="#c0392b", linestyle="--", label=f"hard limit -{limit:.0f} µm")
        axis.set_title(scenario, fontsize=9)
        axis.set_xlabel("motor advance (µm)")
        axis.legend(fontsize=7)
    for row in axes:
        row[0].set_ylabel("tip-to-surface distance (µm)")
    figure.tight_layout()
    return _svg(figure)


def search_trajectory(
    scores: Sequence[float | None], generations: Sequence[int], objective: str, unit: str
) -> str | None:
    """A search's runs in the order it chose them: each run's objective (mm or µm for lengths)
    coloured by generation, and the best so far as a step line."""
    if not scores:
        return None
    values = np.array([np.nan if v is None else v for v in scores], dtype=float)
    scale, label = 1.0, objective
    if unit == "m":
        small = np.nanmax(values) < 1e-4 if np.isfinite(values).any() else False
        scale, label = (1e6, f"{objective} (µm)") if small else (1e3, f"{objective} (mm)")
    elif unit:
        label = f"{objective} ({unit})"
    values = values * scale
    figure, axis = plt.subplots(figsize=(7.0, 3.0))
    runs = np.arange(len(values))
    axis.scatter(runs, values, c=np.asarray(generations), cmap="viridis", s=14, label="run")
    best = np.fmax.accumulate(np.where(np.isfinite(values), values, -np.inf))
    axis.step(
        runs,
        np.where(np.isfinite(best), best, np.nan),
        where="post",
        color="#c0392b",
        label="best so far",
    )
    axis.set_xlabel("run, in the order the search chose it")
    axis.set_ylabel(label)
    axis.legend(fontsize=7, loc="lower right")
    return _svg(figure)
