"""How far a campaign's results move between two builds of the kernels that differ only in
floating-point contraction, and whether any verdict sits close enough to its threshold to flip.

Runs one campaign twice, as ``python -m fault_scenarios.cli run`` subprocesses of this checkout:
in the default build and with ``RCM_BENCH_KERNEL_FP_CONTRACT=1`` (every kernel compiled with
``fastmath={"contract"}``: fused multiply-add where the CPU has it; safety_core/compiled.py),
each with a fresh ``NUMBA_CACHE_DIR`` of its own, same scenarios, runs, seed and workers. Then
compares the two stores run by run:

* run order: the same run ids, scenarios, indices and seeds;
* verdicts: every requirement's ``passed`` and ``applicable`` (a change is a verdict flip);
* discrete outcomes: e-stop or not and at which loop, the per-loop mode and safety level, the
  final mode and level, the loop count, the faults applied and whether each was seen (the store
  keeps no e-stop cause: the loop it happened in and the FAULT-ESTOP detail stand for it);
* every float figure stored per run (worst true and measured deviation, e-stop time, simulated
  time, each verdict's worst value, margin and time, each fault's onset, end, effective start,
  detection bound and drawn values): the relative difference |a - b| / max(|a|, |b|), 0 when
  equal (None with None, NaN with NaN); a value present in one build only is a discrete change.
  A verdict's time is the time of the loop its worst came from, an argmax: when that is another
  loop in the other build (two loops' values within the builds' difference), the run's worst
  "moved"; that time is reported apart, and its value stays a continuous figure.

Prints the runs that are bit-identical (every stored field but the wall time, and the stored
trace), the verdict flips, the runs whose discrete outcomes changed, the moved worsts, each
figure's relative differences (max, p99, p50 over the runs where it differs; numpy's linear
percentile) and largest absolute difference, each requirement's verdict with the least headroom
(|margin| / limit, limit = worst + margin, in the default build) against the largest change of
that requirement's margin between the builds, and a recommended relative tolerance: the
smallest power of ten at least 10x the largest continuous relative difference (runs whose
discrete outcomes agree, moved worsts' times left out). A run whose trajectory diverged (a
discrete decision flipped) is reported apart: its figures after the flip follow another
trajectory and no small tolerance covers them (a comparison has to report the difference).

    python benchmarks/cross_build.py [--runs 10] [--seed 21] [--workers 2]
        [--scenarios ID ...] [--keep DIR] [--json]
    python benchmarks/cross_build.py --compare-only DIR [--json]   # what --keep DIR left

Default: the whole fault catalogue (every scenario tagged ``fault``: 32, then 33 with
motor-stall-any-v1), 10 runs each, seed 21, 2 workers: 330 runs per build. Measured on the
2-core development machine: 5.4 min wall for 320 runs (the two campaigns 135 s and 180 s, each
compiling the kernels in both workers first) with the VM's load at 1.3-2, 15.5 min (436 s and
487 s) while its other jobs kept the load at 3.5-5, 6.4 min for 330; the figures were the same
each time (330 runs: replay's rule called all 330 within tolerance).
Last, every run pair is held to the rule ``rcm-bench replay`` applies to a run recorded on
another platform (the bench's stated RELATIVE_TOLERANCE; verdicts, counts, seeds exactly): the
bar is that it calls every run bit-identical or within tolerance.
Exit 1 when any verdict flips, the stores' runs differ, or a run is beyond the stated tolerance,
2 on bad input (an unknown
scenario), 3 when a build's campaign fails otherwise, 0 otherwise.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from same_results import read_runs

from reports.campaign_results import read_only

ROOT = Path(__file__).resolve().parent.parent
SWITCH = "RCM_BENCH_KERNEL_FP_CONTRACT"
BUILDS = {"default": "0", "fp-contract": "1"}
RUN_FIGURES = (
    "worst_true_deviation_m",
    "worst_measured_deviation_m",
    "estop_time_s",
    "simulated_s",
)
VERDICT_FIGURES = ("worst", "margin", "when_s")
FAULT_FIGURES = ("start_s", "end_s", "effective_start_s", "detection_bound_s")
FAULT_IDENTITY = ("fault", "type", "detectable", "seen")
ESTOP = "estop"


class BenchError(Exception):
    """A build that could not run its campaign (exit code 2 for bad input)."""

    def __init__(self, message: str, code: int = 2) -> None:
        super().__init__(message)
        self.code = code


# --- the two builds -----------------------------------------------------------------------


def _environment(build: str, cache: Path | None = None) -> dict[str, str]:
    """This checkout's code (PYTHONPATH first), the build's switch, the build's own cache."""
    environment = {**os.environ, SWITCH: BUILDS[build]}
    if cache is not None:
        environment["NUMBA_CACHE_DIR"] = str(cache)
    path = environment.get("PYTHONPATH")
    environment["PYTHONPATH"] = str(ROOT) if not path else f"{ROOT}{os.pathsep}{path}"
    return environment


def _python(arguments: Sequence[str], environment: Mapping[str, str]) -> str:
    done = subprocess.run(
        [sys.executable, *arguments],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=dict(environment),
    )
    if done.returncode not in (0, 1):  # 1: a campaign with a failed requirement, still stored
        last = (done.stderr.strip().splitlines() or ["(no output)"])[-1]
        code = 2 if done.returncode == 2 else 3
        raise BenchError(f"{' '.join(arguments[:4])}: exit {done.returncode}: {last}", code)
    return done.stdout


BUILD_PROBE = (
    "import json, safety_core; from safety_core.compiled import KERNEL_BUILD; "
    "print(json.dumps({'record': KERNEL_BUILD.as_dict(), 'file': safety_core.__file__}))"
)


def fault_catalogue() -> list[str]:
    """Every registered scenario tagged ``fault``, as ``rcm-bench scenarios --json`` lists."""
    listing = json.loads(
        _python(["-m", "fault_scenarios.cli", "scenarios", "--json"], _environment("default"))
    )
    return [s["id"] for s in listing["scenarios"] if "fault" in s["tags"]]


def run_build(
    build: str, scenarios: Sequence[str], runs: int, seed: int, workers: int, directory: Path
) -> dict[str, Any]:
    """Run the campaign in ``build`` into ``directory/build/campaign``; the build's record and
    the campaign's wall time."""
    environment = _environment(build, directory / build / "numba-cache")
    probe = json.loads(_python(["-c", BUILD_PROBE], environment))
    if probe["record"]["build"] != build or not Path(probe["file"]).is_relative_to(ROOT):
        raise BenchError(f"{build}: the subprocess ran {probe} instead of {build} from {ROOT}", 3)
    out = directory / build / "campaign"
    arguments = ["-m", "fault_scenarios.cli", "run", *scenarios, "--runs", str(runs)]
    arguments += ["--seed", str(seed), "--workers", str(workers), "--out", str(out), "-q"]
    start = time.perf_counter()
    _python(arguments, environment)
    return {"record": probe["record"], "wall_s": time.perf_counter() - start}


# --- reading and comparing the stores -----------------------------------------------------


def read_traces(directory: Path) -> dict[int, dict[str, np.ndarray]]:
    with read_only(directory / "campaign.sqlite") as db:
        rows = db.execute("SELECT run_id, data FROM traces").fetchall()
    traces = {}
    for run_id, blob in rows:
        with np.load(io.BytesIO(blob), allow_pickle=False) as arrays:
            traces[run_id] = {name: arrays[name] for name in arrays.files}
    return traces


def relative_difference(a: float | None, b: float | None) -> float | None:
    """|a - b| / max(|a|, |b|); 0 when equal (None and None, NaN and NaN); None when the value
    is there (or finite) in one build only, which is a discrete difference."""
    if a is None or b is None:
        return 0.0 if a is None and b is None else None
    if math.isnan(a) or math.isnan(b):
        return 0.0 if math.isnan(a) and math.isnan(b) else None
    if a == b:
        return 0.0
    if math.isinf(a) or math.isinf(b):
        return None
    return abs(a - b) / max(abs(a), abs(b))


def _float_figures(row: Mapping[str, Any]) -> Iterator[tuple[str, str, float | None]]:
    """(figure, element, value) of every float stored for the run."""
    for name in RUN_FIGURES:
        yield name, "", row[name]
    for verdict in json.loads(row["verdicts"]):
        for name in VERDICT_FIGURES:
            yield f"{verdict['requirement']}.{name}", "", verdict.get(name)
    for i, fault in enumerate(json.loads(row["faults"])):
        for name in FAULT_FIGURES:
            yield f"fault.{name}", f"[{i}] {fault['fault']}", fault.get(name)
        for name, value in sorted(fault.get("values", {}).items()):
            if isinstance(value, float):
                yield f"fault.values.{name}", f"[{i}] {fault['fault']}", value


def _estop_loop(trace: Mapping[str, np.ndarray] | None) -> int | None:
    if trace is None or "level" not in trace:
        return None
    hits = np.flatnonzero(trace["level"] == ESTOP)
    return int(hits[0]) if hits.size else None


@dataclass
class RunComparison:
    run_id: int
    scenario: str
    index: int
    relative: dict[str, float] = field(default_factory=dict)
    """Per figure, the largest relative difference of its elements in this run."""
    absolute: dict[str, float] = field(default_factory=dict)
    discrete: list[str] = field(default_factory=list)
    flips: list[str] = field(default_factory=list)
    details: list[str] = field(default_factory=list)
    moved: list[str] = field(default_factory=list)
    """Verdicts whose worst value lies in another loop in the other build (a near-tie)."""
    moved_figures: set[str] = field(default_factory=set)
    traces_equal: bool = True

    @property
    def label(self) -> str:
        return f"run {self.run_id} {self.scenario} #{self.index}"

    @property
    def identical(self) -> bool:
        return (
            not (self.discrete or self.flips or self.details)
            and self.traces_equal
            and not any(self.relative.values())
        )


def _loop_at(trace: Mapping[str, np.ndarray] | None, time_s: float) -> int | None:
    if trace is None or "time_s" not in trace or not len(trace["time_s"]):
        return None
    return int(np.argmin(np.abs(trace["time_s"].astype(float) - time_s)))


def _compare_floats(
    comparison: RunComparison,
    a: Mapping,
    b: Mapping,
    traces: tuple[Mapping[str, np.ndarray] | None, Mapping[str, np.ndarray] | None],
) -> None:
    """Every float figure's relative and absolute difference. A verdict's time (``when_s``) is
    the time of the loop its worst value came from, an argmax: when that is another loop in the
    other build (two loops' values within the builds' difference), the figure is a moved worst,
    kept apart from the continuous figures (its value, ``worst``, stays continuous)."""
    values_b = {(name, element): value for name, element, value in _float_figures(b)}
    for name, element, value in _float_figures(a):
        other = values_b.get((name, element))
        change = relative_difference(value, other)
        if change is None:
            where = f"{name}{' ' + element if element else ''}"
            comparison.discrete.append(f"{where} {value!r} -> {other!r}")
            continue
        comparison.relative[name] = max(comparison.relative.get(name, 0.0), change)
        if not change:
            continue
        delta = abs(value - other)  # type: ignore[operator]
        comparison.absolute[name] = max(comparison.absolute.get(name, 0.0), delta)
        if name.endswith(".when_s"):
            loops = _loop_at(traces[0], value), _loop_at(traces[1], other)  # type: ignore[arg-type]
            if None not in loops and loops[0] != loops[1]:
                comparison.moved_figures.add(name)
                comparison.moved.append(
                    f"{name.removesuffix('.when_s')} worst at loop {loops[0]} -> {loops[1]} "
                    f"({value:.3f} s -> {other:.3f} s)"
                )


def _compare_discrete(comparison: RunComparison, a: Mapping, b: Mapping) -> None:
    for name in ("seed", "parameters", "final_mode", "final_level", "passed"):
        if a[name] != b[name]:
            comparison.discrete.append(f"{name} {a[name]!r} -> {b[name]!r}")
    faults_a = [tuple(f.get(k) for k in FAULT_IDENTITY) for f in json.loads(a["faults"])]
    faults_b = [tuple(f.get(k) for k in FAULT_IDENTITY) for f in json.loads(b["faults"])]
    if faults_a != faults_b:
        comparison.discrete.append(f"faults {faults_a} -> {faults_b}")
    verdicts_a = {v["requirement"]: v for v in json.loads(a["verdicts"])}
    verdicts_b = {v["requirement"]: v for v in json.loads(b["verdicts"])}
    for requirement in sorted(set(verdicts_a) | set(verdicts_b)):
        va, vb = verdicts_a.get(requirement, {}), verdicts_b.get(requirement, {})
        for name in ("passed", "applicable"):
            if va.get(name) != vb.get(name):
                comparison.flips.append(f"{requirement} {name} {va.get(name)} -> {vb.get(name)}")
        if va.get("detail") != vb.get("detail"):
            comparison.details.append(
                f"{requirement}: {va.get('detail')!r} -> {vb.get('detail')!r}"
            )


def _compare_traces(
    comparison: RunComparison,
    a: Mapping[str, np.ndarray] | None,
    b: Mapping[str, np.ndarray] | None,
) -> None:
    if (a is None) != (b is None):
        comparison.discrete.append("a stored trace in one build only")
        return
    if a is None or b is None:
        return
    loop_a, loop_b = _estop_loop(a), _estop_loop(b)
    if loop_a != loop_b:
        comparison.discrete.append(f"e-stop loop {loop_a} -> {loop_b}")
    for name in sorted(set(a) | set(b)):
        x, y = a.get(name), b.get(name)
        if x is None or y is None or x.shape != y.shape:
            comparison.discrete.append(
                f"trace {name}: {getattr(x, 'shape', None)} -> {getattr(y, 'shape', None)} loops"
            )
            comparison.traces_equal = False
        elif x.dtype.kind == "f":
            if not np.array_equal(x, y, equal_nan=True):
                comparison.traces_equal = False
        elif not np.array_equal(x, y):
            changed = int(np.flatnonzero(x != y)[0])
            comparison.discrete.append(
                f"trace {name} from loop {changed}: {x[changed]} -> {y[changed]}"
            )
            comparison.traces_equal = False


def compare_stores(store_a: Path, store_b: Path) -> tuple[list[RunComparison], list[str]]:
    """Every run of ``store_a`` against ``store_b``, and the differences in run order."""
    for store in (store_a, store_b):
        if not (store / "campaign.sqlite").is_file():
            raise BenchError(f"{store} is not a campaign store")
    runs_a, runs_b = read_runs(store_a), read_runs(store_b)
    traces_a, traces_b = read_traces(store_a), read_traces(store_b)

    def order(runs: Mapping) -> list[tuple]:
        return sorted(
            (r["run_id"], r["scenario"], r["run_index"], r["seed"]) for r in runs.values()
        )

    problems = []
    if order(runs_a) != order(runs_b):
        only = sorted(set(order(runs_a)) ^ set(order(runs_b)))
        problems.append(f"the stores' runs differ in id, scenario, index or seed: {only[:6]}")
    comparisons = []
    for key in sorted(set(runs_a) & set(runs_b), key=lambda k: runs_a[k]["run_id"]):
        a, b = runs_a[key], runs_b[key]
        comparison = RunComparison(a["run_id"], a["scenario"], a["run_index"])
        _compare_discrete(comparison, a, b)
        traces = traces_a.get(a["run_id"]), traces_b.get(b["run_id"])
        _compare_floats(comparison, a, b, traces)
        _compare_traces(comparison, *traces)
        comparisons.append(comparison)
    return comparisons, problems


# --- the figures --------------------------------------------------------------------------


def _distribution(values: Sequence[float]) -> dict[str, float | int]:
    if not values:
        return {"differ": 0}
    array = np.asarray(values)
    return {
        "differ": len(values),
        "max": float(array.max()),
        "p99": float(np.percentile(array, 99)),
        "p50": float(np.percentile(array, 50)),
    }


def _continuous(comparison: RunComparison, name: str) -> bool:
    """Whether the figure ``name`` of the run counts towards the tolerance: the run's discrete
    outcomes agree and the figure is not a worst's time that moved to another loop."""
    return not comparison.discrete and name not in comparison.moved_figures


def figure_distributions(comparisons: Sequence[RunComparison]) -> dict[str, dict[str, Any]]:
    """Per figure: in how many runs it is stored, and its relative differences over the runs
    where it differs: the continuous ones (discrete outcomes agree, a worst in the same loop)
    and all of them."""
    names = sorted({name for c in comparisons for name in c.relative})
    table = {}
    for name in names:
        stored = [c for c in comparisons if name in c.relative]
        continuous = [c for c in stored if _continuous(c, name)]
        agree = [c.relative[name] for c in continuous if c.relative[name]]
        every = [c.relative[name] for c in stored if c.relative[name]]
        largest = [c.absolute[name] for c in continuous if name in c.absolute]
        table[name] = {
            "runs": len(stored),
            "agreeing": _distribution(agree),
            "all": _distribution(every),
            "largest_abs_agreeing": max(largest, default=0.0),
            "largest_abs_all": max((c.absolute.get(name, 0.0) for c in stored), default=0.0),
        }
    return table


def headroom(
    store_a: Path, store_b: Path, figures: Mapping[str, Mapping[str, Any]]
) -> dict[str, dict[str, Any]]:
    """Per requirement, its applicable verdict (in the default build) closest to the threshold
    by |margin| / |limit| (limit = worst + margin), against the largest change of that
    requirement's margin between the builds over every run."""
    runs_a, runs_b = read_runs(store_a), read_runs(store_b)
    closest: dict[str, dict[str, Any]] = {}
    applicable: dict[str, int] = {}
    for key, row in runs_a.items():
        other = (
            {v["requirement"]: v for v in json.loads(runs_b[key]["verdicts"])}
            if key in runs_b
            else {}
        )
        for verdict in json.loads(row["verdicts"]):
            requirement, margin, worst = verdict["requirement"], verdict["margin"], verdict["worst"]
            if not verdict["applicable"] or margin is None or worst is None:
                continue
            applicable[requirement] = applicable.get(requirement, 0) + 1
            limit = worst + margin
            relative = abs(margin) / abs(limit) if limit else math.inf
            best = closest.get(requirement)
            if best is None or relative < best["relative_margin"]:
                closest[requirement] = {
                    "run_id": row["run_id"],
                    "scenario": row["scenario"],
                    "index": row["run_index"],
                    "passed": verdict["passed"],
                    "worst": worst,
                    "margin": margin,
                    "limit": limit,
                    "relative_margin": relative,
                    "other_build_margin": other.get(requirement, {}).get("margin"),
                }
    for requirement, entry in closest.items():
        changes = figures.get(f"{requirement}.margin", {})
        largest = changes.get("largest_abs_all", 0.0)
        entry["applicable_runs"] = applicable[requirement]
        entry["largest_margin_change"] = largest
        entry["largest_margin_change_agreeing"] = changes.get("largest_abs_agreeing", 0.0)
        entry["margin_over_change"] = abs(entry["margin"]) / largest if largest else math.inf
    return dict(sorted(closest.items()))


def replay_rule(store_a: Path, store_b: Path) -> dict[str, Any]:
    """The build-b runs held to the build-a runs by the rule ``rcm-bench replay`` applies to a
    run recorded elsewhere (:func:`fault_scenarios.campaigns.reproducibility.replay_check`:
    the same verdicts, counts and seeds, every figure within the stated tolerance): how many
    it calls bit-identical, within tolerance, or different, and why."""
    from fault_scenarios.campaigns.reproducibility import RELATIVE_TOLERANCE, replay_check
    from fault_scenarios.campaigns.store import CampaignStore

    with CampaignStore(store_a) as a, CampaignStore(store_b) as b:
        records_a = list(a.records())
        records_b = {record.run_id: record for record in b.records()}
    counts = {"bit-identical": 0, "within tolerance": 0, "different": 0}
    different = []
    for record in records_a:
        other = records_b.get(record.run_id)
        if other is None:
            continue
        # Held to the rule for a run recorded elsewhere whatever the stores' platform records
        # say (two builds are two platforms, by definition of this benchmark).
        comparison = replay_check(record, other).comparison
        if comparison.identical:
            counts["bit-identical"] += 1
        elif comparison.within_tolerance:
            counts["within tolerance"] += 1
        else:
            counts["different"] += 1
            different.append(f"run {record.run_id} ({record.scenario}): {comparison.verdict()}")
    return {"relative_tolerance": RELATIVE_TOLERANCE, **counts, "different_runs": different}


def recommended_tolerance(largest: float) -> float | None:
    """The smallest power of ten at least 10x ``largest`` (None: nothing differed)."""
    if largest <= 0.0:
        return None
    return 10.0 ** math.ceil(math.log10(10.0 * largest) - 1e-12)


def summarise(
    comparisons: Sequence[RunComparison], problems: Sequence[str], store_a: Path, store_b: Path
) -> dict[str, Any]:
    figures = figure_distributions(comparisons)
    diverged = [c for c in comparisons if c.discrete]
    continuous = [
        (c.relative[n], n, c) for c in comparisons for n in c.relative if _continuous(c, n)
    ]
    agreeing_largest, name, run = max(continuous, default=(0.0, None, None), key=lambda e: e[0])
    diverged_largest = max((c.relative[n] for c in diverged for n in c.relative), default=0.0)
    return {
        "runs": len(comparisons),
        "run_order_same": not problems,
        "run_order_problems": list(problems),
        "bit_identical_runs": sum(c.identical for c in comparisons),
        "runs_with_float_differences": sum(any(c.relative.values()) for c in comparisons),
        "runs_with_trace_differences": sum(not c.traces_equal for c in comparisons),
        "verdict_flips": [{"run": c.label, "flips": c.flips} for c in comparisons if c.flips],
        "discrete_changes": [{"run": c.label, "changes": c.discrete} for c in diverged],
        "detail_text_changes": [
            {"run": c.label, "details": c.details} for c in comparisons if c.details
        ],
        "worst_moved": [{"run": c.label, "moves": c.moved} for c in comparisons if c.moved],
        "figures": figures,
        "headroom": headroom(store_a, store_b, figures),
        "largest_relative_difference_agreeing": agreeing_largest,
        "largest_relative_difference_where": None
        if run is None
        else {"figure": name, "run": run.label, "absolute": run.absolute.get(name, 0.0)},
        "largest_relative_difference_diverged": diverged_largest,
        "recommended_relative_tolerance": recommended_tolerance(agreeing_largest),
        "replay_rule": replay_rule(store_a, store_b),
    }


# --- output -------------------------------------------------------------------------------


def _g(value: float | None) -> str:
    return "-" if value is None else f"{value:.2g}" if math.isfinite(value) else str(value)


def render(summary: Mapping[str, Any], meta: Mapping[str, Any]) -> str:
    lines = [
        f"cross_build: {len(meta['scenarios'])} scenarios x {meta['runs']} runs, seed "
        f"{meta['seed']}, {meta['workers']} workers; a fresh NUMBA_CACHE_DIR per build",
    ]
    for name, build in meta["builds"].items():
        lines.append(
            f"  {name:<12} fastmath {build['record']['fastmath']}: {summary['runs']} runs in "
            f"{build['wall_s']:.0f} s (compiling the kernels included)"
        )
    lines.append(
        "run order: same run ids, scenarios, indices and seeds"
        if summary["run_order_same"]
        else "run order DIFFERS: " + "; ".join(summary["run_order_problems"])
    )
    lines.append(
        f"bit-identical runs (every stored field but wall time, and the trace): "
        f"{summary['bit_identical_runs']} of {summary['runs']}; float figures differ in "
        f"{summary['runs_with_float_differences']}, stored traces in "
        f"{summary['runs_with_trace_differences']}"
    )
    flips = summary["verdict_flips"]
    lines.append(f"verdict flips (passed or applicable): {sum(len(f['flips']) for f in flips)}")
    lines += [f"  FLIP {f['run']}: {'; '.join(f['flips'])}" for f in flips]
    changes = summary["discrete_changes"]
    lines.append(
        "discrete outcomes changed (e-stop or not and its loop, mode and level per loop, final "
        f"mode and level, faults seen; the store keeps no e-stop cause) in {len(changes)} runs"
    )
    lines += [f"  {c['run']}: {'; '.join(c['changes'][:4])}" for c in changes]
    details = summary["detail_text_changes"]
    lines.append(f"verdict detail texts changed in {len(details)} runs")
    lines += [f"  {d['run']}: {'; '.join(d['details'][:2])}" for d in details]
    moved = summary["worst_moved"]
    lines.append(
        f"a verdict's worst in another loop (two loops' values within the builds' difference: "
        f"its time is an argmax, its value stays continuous) in {len(moved)} runs"
    )
    lines += [f"  {m['run']}: {'; '.join(m['moves'])}" for m in moved]
    lines += _render_figures(summary["figures"])
    lines += _render_headroom(summary["headroom"])
    lines += _render_tolerance(summary)
    rule = summary["replay_rule"]
    lines.append(
        f"rcm-bench replay's rule across platforms (relative tolerance "
        f"{rule['relative_tolerance']:g}): {rule['bit-identical']} runs bit-identical, "
        f"{rule['within tolerance']} within tolerance, {rule['different']} different"
        + ("" if rule["different"] else " (bar: none)")
    )
    lines += [f"  {line}" for line in rule["different_runs"][:10]]
    return "\n".join(lines)


def _render_figures(figures: Mapping[str, Mapping[str, Any]]) -> list[str]:
    lines = [
        "relative difference |a-b|/max(|a|,|b|) per figure, over the runs where it differs "
        "(continuous: discrete outcomes agree and a worst stayed in its loop | all runs)",
        f"  {'figure':<28} {'stored':>6} {'differ':>6} {'max':>7} {'p99':>7} {'p50':>7} "
        f"{'max|a-b|':>8} | {'differ':>6} {'max':>7}",
    ]
    unchanged = []
    for name, figure in figures.items():
        agree, every = figure["agreeing"], figure["all"]
        if not every["differ"]:
            unchanged.append(name)
            continue
        lines.append(
            f"  {name:<28} {figure['runs']:>6} {agree['differ']:>6} {_g(agree.get('max')):>7} "
            f"{_g(agree.get('p99')):>7} {_g(agree.get('p50')):>7} "
            f"{_g(figure['largest_abs_agreeing']):>8} | {every['differ']:>6} "
            f"{_g(every.get('max')):>7}"
        )
    if unchanged:
        lines.append(f"  identical in every run: {', '.join(unchanged)}")
    return lines


def _render_headroom(table: Mapping[str, Mapping[str, Any]]) -> list[str]:
    lines = [
        "headroom: per requirement, the applicable verdict closest to its threshold (default "
        "build), against the largest change of that requirement's margin between the builds",
        f"  {'requirement':<18} {'runs':>5} {'|margin|/limit':>14} {'margin':>9} {'limit':>9} "
        f"{'max |Δmargin|':>13} {'margin/Δ':>9}  run",
    ]
    for requirement, entry in table.items():
        lines.append(
            f"  {requirement:<18} {entry['applicable_runs']:>5} {_g(entry['relative_margin']):>14} "
            f"{_g(entry['margin']):>9} {_g(entry['limit']):>9} "
            f"{_g(entry['largest_margin_change']):>13} {_g(entry['margin_over_change']):>9}  "
            f"{entry['run_id']} {entry['scenario']} #{entry['index']}"
            f"{'' if entry['passed'] else ' (failed)'}"
        )
    return lines


def _render_tolerance(summary: Mapping[str, Any]) -> list[str]:
    tolerance = summary["recommended_relative_tolerance"]
    largest = summary["largest_relative_difference_agreeing"]
    where = summary["largest_relative_difference_where"]
    lines = [
        "recommended relative tolerance: "
        + (
            "none needed (every continuous figure bit-identical)"
            if tolerance is None
            else f"{tolerance:g}: the smallest power of ten at least 10x the largest continuous "
            f"relative difference, {largest:.2g} ({where['figure']}, {where['run']}, "
            f"|a-b| = {where['absolute']:.2g})"
        )
    ]
    diverged = summary["discrete_changes"]
    if diverged:
        lines.append(
            f"diverged runs: {len(diverged)} (largest relative difference "
            f"{summary['largest_relative_difference_diverged']:.2g}): a discrete decision "
            "flipped, so the figures after it follow another trajectory and no small tolerance "
            "covers them; a cross-build comparison has to report such a run as different, not "
            "hold it to the tolerance"
        )
    return lines


# --- the command --------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=10, help="runs per scenario (default 10)")
    parser.add_argument("--seed", type=int, default=21, help="campaign seed (default 21)")
    parser.add_argument("--workers", type=int, default=2, help="workers per build (default 2)")
    parser.add_argument(
        "--scenarios", nargs="+", metavar="ID", help="default: every scenario tagged fault"
    )
    parser.add_argument("--keep", metavar="DIR", help="keep both builds' campaigns in DIR")
    parser.add_argument(
        "--compare-only", metavar="DIR", help="compare the campaigns --keep left in DIR, no runs"
    )
    parser.add_argument("--json", action="store_true", help="the figures as one JSON object")
    args = parser.parse_args(argv)
    try:
        with _workspace(args.compare_only or args.keep) as directory:
            meta = _read_meta(directory) if args.compare_only else _run_builds(args, directory)
            store_a, store_b = (directory / build / "campaign" for build in BUILDS)
            comparisons, problems = compare_stores(store_a, store_b)
            summary = summarise(comparisons, problems, store_a, store_b)
    except BenchError as error:
        print(f"cross_build: error: {error}", file=sys.stderr)
        return error.code
    if args.json:
        print(json.dumps(_finite({**meta, **summary}), allow_nan=False))
    else:
        print(render(summary, meta))
    beyond = summary["replay_rule"]["different"]
    return 1 if summary["verdict_flips"] or problems or beyond else 0


META = "cross_build.json"


def _run_builds(args: argparse.Namespace, directory: Path) -> dict[str, Any]:
    """Both builds' campaigns into ``directory``; what was run, as ``directory/META`` keeps."""
    scenarios = args.scenarios or fault_catalogue()
    meta: dict[str, Any] = {
        "scenarios": scenarios,
        "runs": args.runs,
        "seed": args.seed,
        "workers": args.workers,
        "builds": {},
    }
    for build in BUILDS:
        run = run_build(build, scenarios, args.runs, args.seed, args.workers, directory)
        meta["builds"][build] = {"record": run["record"], "wall_s": run["wall_s"]}
    (directory / META).write_text(json.dumps(meta, indent=1), encoding="utf-8")
    return meta


def _read_meta(directory: Path) -> dict[str, Any]:
    try:
        return json.loads((directory / META).read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as error:
        raise BenchError(f"{directory} holds no cross_build run ({error})") from None


def _finite(value: Any) -> Any:
    """JSON-ready: paths as strings, infinities (no change seen, a zero limit) as None."""
    if isinstance(value, Mapping):
        return {str(k): _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return str(value) if isinstance(value, Path) else value


@contextlib.contextmanager
def _workspace(keep: str | None) -> Iterator[Path]:
    """``keep`` (left in place) or a temporary directory (removed afterwards)."""
    if keep:
        Path(keep).mkdir(parents=True, exist_ok=True)
        yield Path(keep)
        return
    with tempfile.TemporaryDirectory(prefix="cross-build-") as directory:
        yield Path(directory)


if __name__ == "__main__":
    sys.exit(main())
