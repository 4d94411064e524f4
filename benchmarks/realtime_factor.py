"""Simulated seconds per wall second of one closed-loop run on one core.

Runs the paper's pivot (30 deg at 12 deg/s, lambda 0.8, proposed method) through the closed loop
of plant and safety core at the default fidelity and at the 10 kHz reference, and prints the
real-time factor of each (``--json``: one JSON object).

    python benchmarks/realtime_factor.py [--seed 0] [--json]

Bar (issue 4): default >= 300x real time on the 2-core development machine.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from fault_scenarios.closed_loop import (
    DEFAULT_SUBSTEP_HZ,
    REFERENCE_SUBSTEP_HZ,
    PlantParams,
    SimulationSpec,
    simulate,
)
from plant_models.surgeon import PivotProfile


def measure(substep_hz: float, seed: int) -> dict[str, float]:
    spec = SimulationSpec(plant=PlantParams(substep_hz=substep_hz), lambda_ratio=0.8, seed=seed)
    start = time.perf_counter()
    result = simulate(spec, PivotProfile())
    wall = time.perf_counter() - start
    simulated = result.summary.loops * spec.supervisor.loop_period_s
    return {
        "substep_hz": substep_hz,
        "simulated_s": simulated,
        "wall_s": wall,
        "realtime_factor": simulated / wall,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    figures = {
        "benchmark": "realtime_factor",
        "default": measure(DEFAULT_SUBSTEP_HZ, args.seed),
        "reference": measure(REFERENCE_SUBSTEP_HZ, args.seed),
    }
    if args.json:
        print(json.dumps(figures))
    else:
        for name in ("default", "reference"):
            f = figures[name]
            print(
                f"{name:9s} {f['substep_hz']:>7.0f} Hz sub-steps: {f['simulated_s']:.1f} s "
                f"simulated in {f['wall_s']:.2f} s wall = {f['realtime_factor']:.1f}x real time"
            )
        print("bar: default >= 300x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
