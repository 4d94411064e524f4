"""Campaigns at certification scale: time and peak memory of summary, report, baseline and
compare at 1,000, 10,000 and 100,000 runs.

The campaigns are **synthetic rows from real runs**: a real campaign of the default suite (7
scenarios, ``--runs 2``, simulated here) gives each scenario its run templates; a campaign of
N runs stores N/7 runs of each scenario through the bench's own store (``CampaignStore.add``,
the ``witness`` trace policy, one transaction a run, as ``rcm-bench run`` stores them), each a
template's row with a new run id, index and seed and its true deviation (and RCM-TRUE's worst
and margin) scaled by a lognormal factor drawn from the benchmark's seed, so that percentiles,
witnesses and the gate's tests have real spread. Their verdicts, faults, parameters and
sketches are the real runs'. Nothing but the runs' rows is synthetic: the summary, the report,
the baseline and the comparison are the commands' own, each measured in a fresh process as a
user runs it (wall time from start to exit, imports included; peak resident memory from the
kernel's accounting of that process).

Peak memory is the command process's own (``VmHWM``, its resident peak since exec).

Bars (issue 25, this machine): 10,000 runs: ``report`` under 2 s, ``baseline`` and
``compare`` under 1 s each; 100,000 runs: each command under 10 s and under 500 MB; a run's
stored size without its trace under 2 KB (SQLite's page accounting of the runs and verdicts
tables). The times are held on each command's **work**, after its start-up: on the
development VM, importing scipy.stats takes 2.5 s and matplotlib 2 s, so that ``compare``
and ``report`` of an empty campaign already take 3 and 5 s; the start-up is printed beside
the work, and memory is the whole process's peak. Exit 1 when a bar is missed, 2 on bad
input.

    python benchmarks/scale.py [--sizes 1000,10000,100000] [--work DIR] [--seed 0]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sqlite3
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from fault_scenarios.campaigns.campaign import RunRecord
from fault_scenarios.campaigns.store import CampaignStore
from reports.run_sketch import RunSummary

REPORT_BAR_10K_S = 2.0
GATE_BAR_10K_S = 1.0
BAR_100K_S = 10.0
BAR_100K_MB = 500.0
BYTES_PER_RUN_BAR = 2048
COMMANDS = ("summary", "report", "baseline", "compare")


def template_campaign(work: Path) -> Path:
    """A real campaign of the default suite, 2 runs a scenario, every trace kept."""
    directory = work / "template"
    if not (directory / "summary.json").exists():
        subprocess.run(
            [sys.executable, "-m", "fault_scenarios.cli", "run", "--runs", "2", "--out",
             str(directory), "--traces", "all", "--quiet"],
            check=True,
            stdout=subprocess.DEVNULL,
        )  # fmt: skip
    return directory


def templates(directory: Path) -> tuple[dict[str, Any], dict[str, list[RunRecord]]]:
    """The template campaign's identity and its runs by scenario, with traces and summaries."""
    with CampaignStore(directory).open() as store:
        identity = store.identity()
        records = list(store.records())
    connection = sqlite3.connect(directory / "campaign.sqlite")
    traces = dict(connection.execute("SELECT run_id, data FROM traces").fetchall())
    summaries = {
        row[0]: RunSummary(row[1], row[2], row[3], None if row[4] is None else json.loads(row[4]))
        for row in connection.execute(
            "SELECT run_id, deviation_sketch, modelled_loop_sketch, measured_loop_sketch, "
            "insertion FROM runs"
        )
    }
    connection.close()
    by_scenario: dict[str, list[RunRecord]] = {}
    for record in records:
        full = dataclasses.replace(
            record, trace=traces.get(record.run_id), summary=summaries[record.run_id]
        )
        by_scenario.setdefault(record.scenario, []).append(full)
    return identity, by_scenario


def synthetic_campaign(
    directory: Path, size: int, seed: int, identity: dict, by_scenario: dict[str, list]
) -> float:
    """Store ``size`` synthetic runs (see the module docstring); the seconds it took."""
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    per_scenario = size // len(by_scenario)
    started = time.perf_counter()
    with CampaignStore(directory, "witness").open() as store:
        store.write_identity({**identity, "runs_per_scenario": per_scenario})
        run_id = 0
        for runs in by_scenario.values():
            factors = rng.lognormal(0.0, 0.1, per_scenario)
            seeds = rng.integers(0, 2**62, per_scenario)
            for index in range(per_scenario):
                template = runs[index % len(runs)]
                store.add(_varied(template, run_id, index, int(seeds[index]), factors[index]))
                run_id += 1
    return time.perf_counter() - started


def _varied(template: RunRecord, run_id: int, index: int, seed: int, factor: float) -> RunRecord:
    worst = template.worst_true_deviation_m
    if worst is None or not math.isfinite(worst):
        return dataclasses.replace(template, run_id=run_id, index=index, seed=seed)
    worst = worst * factor
    verdicts = []
    for verdict in template.verdicts:
        if verdict["requirement"] == "RCM-TRUE" and verdict["worst"] is not None:
            limit = verdict["worst"] + verdict["margin"]
            verdict = {
                **verdict,
                "worst": worst,
                "margin": limit - worst,
                "passed": worst < limit,
                "robustness": limit - worst,
                "stl_passed": worst < limit,
            }
        verdicts.append(verdict)
    return dataclasses.replace(
        template,
        run_id=run_id,
        index=index,
        seed=seed,
        worst_true_deviation_m=worst,
        verdicts=verdicts,
    )


CHILD = """
import importlib, json, sys, time
started = time.perf_counter()
modules, script, arguments = json.loads(sys.argv[1]), sys.argv[2], sys.argv[3:]
for name in modules:
    importlib.import_module(name)
imported = time.perf_counter()
code = 0
if script == "summary":
    from fault_scenarios.campaigns.runner import summarise, write_summary
    from fault_scenarios.campaigns.store import CampaignStore
    with CampaignStore(arguments[0]).open() as store:
        summary = summarise(store)
    write_summary(arguments[0], summary)
else:
    from fault_scenarios.cli.command_line import main
    code = main(arguments)
done = time.perf_counter()
# The peak resident set since exec (VmHWM): a fork's copy of the benchmark is not counted.
peak = next(int(line.split()[1]) for line in open("/proc/self/status") if line.startswith("VmHWM"))
print("SCALE " + json.dumps([imported - started, done - imported, peak / 1024]), file=sys.stderr)
sys.exit(code)
"""
MODULES = {
    "summary": ["fault_scenarios.campaigns.runner", "fault_scenarios.campaigns.store"],
    "report": [
        "fault_scenarios.cli.command_line",
        "fault_scenarios.cli.report_commands",
        "reports.report_content",
        "reports.render_text",
        "reports.render_html",
    ],
    "baseline": [
        "fault_scenarios.cli.command_line",
        "fault_scenarios.cli.report_commands",
        "reports.baseline_file",
    ],
    "compare": [
        "fault_scenarios.cli.command_line",
        "fault_scenarios.cli.report_commands",
        "reports.baseline_file",
        "reports.regression_gate",
        "reports.render_text",
    ],
}
"""What each command imports before it reads a row (its start-up, timed apart)."""


@dataclasses.dataclass(frozen=True)
class Measured:
    wall_s: float
    """From the process's start to its exit, as a user waits."""
    startup_s: float
    """Interpreter start and the command's imports (scipy.stats, matplotlib): the same for an
    empty campaign."""
    work_s: float
    """The command's own work, after its imports: what the campaign's size costs."""
    peak_mb: float


def measure(command: str, arguments: Sequence[str]) -> Measured:
    """Time and peak resident memory of a fresh process running ``command``."""
    started = time.perf_counter()
    process = subprocess.Popen(
        [sys.executable, "-c", CHILD, json.dumps(MODULES[command]), command, *arguments],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    assert process.stderr is not None
    error = process.stderr.read().decode()
    process.stderr.close()
    code = process.wait()
    wall = time.perf_counter() - started
    times = [line for line in error.splitlines() if line.startswith("SCALE ")]
    if code not in (0, 4) or not times:
        raise RuntimeError(f"{command} {' '.join(arguments)} exited {code}: {error.strip()}")
    _, work, peak_mb = json.loads(times[-1][6:])
    return Measured(wall, wall - work, work, peak_mb)


def stored_bytes_per_run(directory: Path, runs: int) -> float:
    """Bytes of the runs and verdicts tables (SQLite's page accounting), per run."""
    with sqlite3.connect(directory / "campaign.sqlite") as connection:
        sizes = dict(
            connection.execute("SELECT name, SUM(pgsize) FROM dbstat GROUP BY name").fetchall()
        )
    return (sizes.get("runs", 0) + sizes.get("verdicts", 0)) / runs


def run_size(work: Path, size: int, seed: int, identity: dict, by_scenario: dict) -> dict:
    directory = work / f"runs-{size}"
    if directory.exists():
        subprocess.run(["rm", "-rf", str(directory)], check=True)
    build_s = synthetic_campaign(directory, size, seed, identity, by_scenario)
    stored = len(by_scenario) * (size // len(by_scenario))
    figures: dict[str, Any] = {"runs": stored, "build_s": build_s}
    baseline = work / f"baseline-{size}.json"
    figures["summary"] = measure("summary", [str(directory)])
    figures["report"] = measure(
        "report", ["report", str(directory), "--out", str(work / f"report-{size}")]
    )
    figures["baseline"] = measure(
        "baseline", ["baseline", str(directory), "--write", str(baseline)]
    )
    figures["compare"] = measure(
        "compare", ["compare", str(directory), "--baseline", str(baseline)]
    )
    figures["bytes_per_run"] = stored_bytes_per_run(directory, stored)
    figures["store_mb"] = (directory / "campaign.sqlite").stat().st_size / 2**20
    figures["baseline_mb"] = baseline.stat().st_size / 2**20
    return figures


def misses(size: int, figures: dict) -> list[str]:
    """The bars ``figures`` miss: times on the command's work after its imports (see the
    module docstring), memory on the whole process."""
    missed = []
    if size >= 10_000 and figures["bytes_per_run"] > BYTES_PER_RUN_BAR:
        missed.append(f"{size} runs: {figures['bytes_per_run']:.0f} B a run > 2 KB")
    if 10_000 <= size < 100_000:
        bars = {"report": REPORT_BAR_10K_S, "baseline": GATE_BAR_10K_S, "compare": GATE_BAR_10K_S}
        for command, bar in bars.items():
            if figures[command].work_s > bar:
                missed.append(f"{size} runs: {command} {figures[command].work_s:.2f} s > {bar:g} s")
    if size >= 100_000:
        for command in COMMANDS:
            measured = figures[command]
            if measured.work_s > BAR_100K_S:
                missed.append(f"{size} runs: {command} {measured.work_s:.2f} s > {BAR_100K_S:g} s")
            if measured.peak_mb > BAR_100K_MB:
                missed.append(
                    f"{size} runs: {command} {measured.peak_mb:.0f} MB > {BAR_100K_MB:g} MB"
                )
    return missed


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="1000,10000,100000")
    parser.add_argument("--work", default=None, help="where the campaigns go (default: a temp dir)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    try:
        sizes = [int(s) for s in args.sizes.split(",") if s.strip()]
        if not sizes or min(sizes) < 7:
            raise ValueError
    except ValueError:
        message = f"error: --sizes: must be run counts of at least 7, got {args.sizes!r}"
        print(message, file=sys.stderr)
        return 2
    work = Path(args.work or tempfile.mkdtemp(prefix="rcm-scale-"))
    work.mkdir(parents=True, exist_ok=True)
    identity, by_scenario = templates(template_campaign(work))
    print(f"synthetic rows from {sum(map(len, by_scenario.values()))} real runs of "
          f"{len(by_scenario)} scenarios, in {work}")  # fmt: skip
    print("per command: work s (after start-up) / start-up s / peak MB")
    print(f"{'runs':>7} {'build s':>8} " + " ".join(f"{c:>20}" for c in COMMANDS)
          + f" {'B/run':>6} {'store MB':>8} {'baseline MB':>11}")  # fmt: skip
    missed = []
    results = {}
    for size in sizes:
        figures = run_size(work, size, args.seed, identity, by_scenario)
        results[size] = figures
        cells = " ".join(
            f"{m.work_s:>6.2f} /{m.startup_s:>5.1f} /{m.peak_mb:>5.0f}"
            for m in (figures[c] for c in COMMANDS)
        )
        print(
            f"{figures['runs']:>7} {figures['build_s']:>8.1f} {cells} "
            f"{figures['bytes_per_run']:>6.0f} {figures['store_mb']:>8.1f} "
            f"{figures['baseline_mb']:>11.2f}",
            flush=True,
        )
        missed += misses(size, figures)
    (work / "scale.json").write_text(json.dumps(results, indent=1, default=vars) + "\n")
    for line in missed:
        print(f"MISSED: {line}")
    print("bars met" if not missed else f"{len(missed)} bar(s) missed")
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())
