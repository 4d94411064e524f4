"""How a falsification case's robustness varies along one dimension of its box, finely scanned.

The falsification benchmark (benchmarks/falsification.py) compares optimisers; a case only
tells optimisers apart if its robustness has structure at the scale a budget of tens of runs can
resolve. This scan shows whether it does: it judges ``--points`` runs evenly spaced along one
dimension of the case's search box (in the search coordinates; every other continuous dimension at
the middle of its range, every choice at its first value), on the plant seed the benchmark uses
for that seed (``run_seed(seed, scenario, 0)``: common random numbers), and prints the local
minima along the line: how many, how far apart, and how their values scatter.

Many minima closer together than a budget's points can be, whose depths scatter, make a
robustness that every method can only sample: the best of a peer pair's 80 runs is then lower
than one method's best of 40 with probability 2/3 (iid order statistics), whatever the
optimiser. No bar: it measures and exits 0 (2 on bad input).

    python benchmarks/robustness_scan.py SCENARIO REQUIREMENT [--dimension KEY] [--points 1000]
        [--seed 0] [--workers 2]
"""

from __future__ import annotations

import argparse
import logging
import sys
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from fault_scenarios.campaigns.campaign import RunSpec, execute_run, resolve_scenario, run_seed
from fault_scenarios.campaigns.search_space import Dimension, search_space
from fault_scenarios.campaigns.worst_case_search import robustness_of
from safety_core.validation import ConfigError


def line_points(dimensions: list[Dimension], key: str, points: int) -> list[dict[str, Any]]:
    """``points`` evenly spaced along ``key``, the rest of the box at its middle."""
    base: dict[str, Any] = {}
    for dimension in dimensions:
        if dimension.categorical:
            base[dimension.key] = dimension.choices[0]
        else:
            low, high = dimension.search_bounds
            base[dimension.key] = dimension.from_search(0.5 * (low + high))
    axis = next(d for d in dimensions if d.key == key)
    low, high = axis.search_bounds
    return [{**base, key: axis.from_search(float(u))} for u in np.linspace(low, high, points)]


def _judge(job: tuple[str, str, int, int, dict[str, Any]]) -> float:
    scenario, requirement, seed, index, point = job
    logging.disable(logging.WARNING)  # the runs' e-stop log lines
    ref = resolve_scenario(scenario, {})
    record = execute_run(RunSpec(index, ref, index, run_seed(seed, ref.key, 0), point))
    return robustness_of(record, requirement)  # type: ignore[arg-type]


def local_minima(values: np.ndarray) -> np.ndarray:
    """Indices of the points lower than both neighbours (an end counts against its one)."""
    padded = np.concatenate(([np.inf], values, [np.inf]))
    return np.flatnonzero((padded[1:-1] < padded[:-2]) & (padded[1:-1] < padded[2:]))


def scan(
    scenario: str, requirement: str, key: str | None, points: int, seed: int, workers: int
) -> dict[str, Any]:
    dimensions = search_space(resolve_scenario(scenario, {}).build())
    moving = [d for d in dimensions if not d.categorical]
    if not moving:
        raise ConfigError("scenario", f"{scenario} has no continuous dimension to scan")
    keys = [d.key for d in moving]
    key = key or keys[0]
    if key not in keys:
        raise ConfigError("--dimension", f"must be one of {', '.join(keys)}, got {key!r}")
    line = line_points(dimensions, key, points)
    jobs = [(scenario, requirement, seed, k, p) for k, p in enumerate(line)]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        values = np.array(list(pool.map(_judge, jobs, chunksize=8)))
    minima = local_minima(values)
    axis = next(d for d in moving if d.key == key)
    low, high = axis.search_bounds
    spacing = np.diff(minima) * (high - low) / (points - 1) if len(minima) > 1 else np.array([])
    return {
        "scenario": scenario,
        "requirement": requirement,
        "dimension": key,
        "points": points,
        "seed": seed,
        "lowest": float(values.min()),
        "highest": float(values.max()),
        "local_minima": len(minima),
        "minimum_values": values[minima].tolist(),
        "median_spacing": float(np.median(spacing)) if len(spacing) else None,
        "range": [low, high],
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario")
    parser.add_argument("requirement")
    parser.add_argument("--dimension", default=None, help="a continuous dimension's key")
    parser.add_argument("--points", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)
    try:
        if args.points < 3:
            raise ConfigError("--points", f"must be at least 3, got {args.points}")
        result = scan(
            args.scenario, args.requirement, args.dimension, args.points, args.seed, args.workers
        )
    except ConfigError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    depths = np.array(result["minimum_values"])
    low, high = result["range"]
    print(
        f"{result['scenario']} {result['requirement']} along {result['dimension']} "
        f"[{low:.4g}, {high:.4g}] (search coordinates), {result['points']} points, seed "
        f"{result['seed']}: robustness {result['lowest']:.6g} to {result['highest']:.6g}"
    )
    print(f"local minima: {result['local_minima']}", end="")
    spacing = result["median_spacing"]
    if spacing is not None:
        print(
            f", median {spacing:.3g} apart ({spacing / (high - low):.2%} of the range); their "
            f"values {np.min(depths):.6g} to {np.max(depths):.6g} (median "
            f"{np.median(depths):.6g})"
        )
    else:
        print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
