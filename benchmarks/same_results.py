"""Whether two campaigns of the same scenarios and seed give the same results, run by run.

A change that is meant not to move results (compiled kernels, a refactor) is checked by running
one campaign before it and one after, with the same arguments, and comparing their stores:

    python benchmarks/same_results.py BEFORE_DIR AFTER_DIR [--tolerance-m 1e-9]

Each run (matched by scenario and index, so the run ids may differ) must have the same seed and
the same verdicts, its worst true and measured deviations and every requirement's worst value
within the tolerance (metres; seconds for latencies are held to 1 ns as well), and the same
e-stop time. Prints the largest difference of each figure and every run that differs; exits 1
when any does, 2 when a directory is not a campaign.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from reports.campaign_results import read_only, stored_rows

FIGURES = ("worst_true_deviation_m", "worst_measured_deviation_m", "estop_time_s")


def read_runs(directory: str | Path) -> dict[tuple[str, int], dict]:
    """The stored runs of campaign ``directory`` by (scenario, index), each row as a dict."""
    path = Path(directory) / "campaign.sqlite"
    if not path.is_file():
        raise SystemExit(f"same_results: error: {path} is not a campaign store")
    with read_only(path) as connection:
        rows = stored_rows(connection)
    return {(row["scenario"], row["run_index"]): row for row in rows}


def _difference(a: float | None, b: float | None) -> float:
    if a is None or b is None:
        return 0.0 if a is b else math.inf
    if math.isnan(a) and math.isnan(b):
        return 0.0
    if a == b:  # equal infinities included
        return 0.0
    return abs(a - b)


def compare(before: dict, after: dict, tolerance: float) -> tuple[dict[str, float], list[str]]:
    largest = {name: 0.0 for name in (*FIGURES, "requirement worst values")}
    problems = []
    if set(before) != set(after):
        problems.append(f"different runs: {sorted(set(before) ^ set(after))}")
    for key in sorted(set(before) & set(after)):
        old, new = before[key], after[key]
        label = f"{key[0]} #{key[1]}"
        if old["seed"] != new["seed"]:
            problems.append(f"{label}: seed {old['seed']} != {new['seed']}")
        for name in FIGURES:
            change = _difference(old[name], new[name])
            largest[name] = max(largest[name], change)
            if change > tolerance:
                problems.append(f"{label}: {name} {old[name]!r} -> {new[name]!r}")
        old_verdicts = {v["requirement"]: v for v in json.loads(old["verdicts"])}
        new_verdicts = {v["requirement"]: v for v in json.loads(new["verdicts"])}
        for requirement in sorted(set(old_verdicts) | set(new_verdicts)):
            a, b = old_verdicts.get(requirement), new_verdicts.get(requirement)
            if a is None or b is None or a["passed"] != b["passed"]:
                problems.append(f"{label}: {requirement} verdict changed")
                continue
            change = _difference(a.get("worst"), b.get("worst"))
            largest["requirement worst values"] = max(largest["requirement worst values"], change)
            if change > tolerance:
                problems.append(f"{label}: {requirement} worst {a['worst']!r} -> {b['worst']!r}")
    return largest, problems


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("before")
    parser.add_argument("after")
    parser.add_argument("--tolerance-m", type=float, default=1e-9)
    args = parser.parse_args(argv)
    try:
        before, after = read_runs(args.before), read_runs(args.after)
    except SystemExit as error:
        print(error, file=sys.stderr)
        return 2
    largest, problems = compare(before, after, args.tolerance_m)
    print(f"{len(before)} runs before, {len(after)} after; tolerance {args.tolerance_m:g}")
    for name, value in largest.items():
        print(f"  largest difference in {name}: {value:.3g}")
    for problem in problems:
        print(f"  DIFFERS {problem}")
    print("same results" if not problems else f"{len(problems)} differences")
    return 0 if not problems else 1


if __name__ == "__main__":
    sys.exit(main())
