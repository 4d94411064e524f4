"""Simulated seconds per wall second of one closed-loop run on one core.

Runs the paper's pivot (30 deg at 12 deg/s, lambda 0.8, proposed method) through the closed loop
of plant and safety core at the default fidelity and at the 10 kHz reference, and prints the
real-time factor of each (``--json``: one JSON object), with where a loop's wall time goes: the
safety core (``SafetySupervisor.step``), the plant (one command's servo sub-steps) and the rest
(encoder readings, trace). A warm-up run first loads the compiled kernels (numba's on-disk
cache; the first run after an install compiles them, which is reported as ``warmup_s``).

    python benchmarks/realtime_factor.py [--seed 0] [--json]

Bar (issue 4): default >= 300x real time on the 2-core development machine.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from fault_scenarios import closed_loop
from fault_scenarios.closed_loop import (
    DEFAULT_SUBSTEP_HZ,
    REFERENCE_SUBSTEP_HZ,
    PlantParams,
    SimulationSpec,
    simulate,
)
from plant_models.surgeon import PivotProfile
from safety_core.supervisor import SafetySupervisor, SupervisorParams


class _Timed:
    """Accumulates the wall time of calls to one method, while installed."""

    def __init__(self, owner: type, name: str) -> None:
        self.owner, self.name, self.original = owner, name, getattr(owner, name)
        self.seconds = 0.0

    def __enter__(self) -> _Timed:
        original = self.original

        def timed(*args: object, **kwargs: object) -> object:
            start = time.perf_counter()
            try:
                return original(*args, **kwargs)
            finally:
                self.seconds += time.perf_counter() - start

        setattr(self.owner, self.name, timed)
        return self

    def __exit__(self, *exc: object) -> None:
        setattr(self.owner, self.name, self.original)


def measure(substep_hz: float, seed: int) -> dict[str, float]:
    spec = SimulationSpec(plant=PlantParams(substep_hz=substep_hz), lambda_ratio=0.8, seed=seed)
    start = time.perf_counter()
    result = simulate(spec, PivotProfile())
    wall = time.perf_counter() - start
    loops = result.summary.loops
    simulated = loops * spec.supervisor.loop_period_s
    # A second, instrumented run for the breakdown (the timers add a little overhead).
    with _Timed(SafetySupervisor, "step") as core, _Timed(closed_loop._Plant, "run") as plant:
        simulate(spec, PivotProfile())
    return {
        "substep_hz": substep_hz,
        "simulated_s": simulated,
        "wall_s": wall,
        "realtime_factor": simulated / wall,
        "loops": loops,
        "safety_core_us_per_loop": core.seconds / loops * 1e6,
        "plant_us_per_loop": plant.seconds / loops * 1e6,
        "total_us_per_loop": wall / loops * 1e6,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    simulate(SimulationSpec(lambda_ratio=0.8, seed=args.seed), PivotProfile())
    warmup = time.perf_counter() - start
    figures = {
        "benchmark": "realtime_factor",
        "warmup_s": warmup,
        "default": measure(DEFAULT_SUBSTEP_HZ, args.seed),
        "reference": measure(REFERENCE_SUBSTEP_HZ, args.seed),
    }
    spec_period_us = SupervisorParams().loop_period_s * 1e6
    if args.json:
        print(json.dumps(figures))
    else:
        for name in ("default", "reference"):
            f = figures[name]
            print(
                f"{name:9s} {f['substep_hz']:>7.0f} Hz sub-steps: {f['simulated_s']:.1f} s "
                f"simulated in {f['wall_s']:.2f} s wall = {f['realtime_factor']:.1f}x real time"
            )
            print(
                f"          per loop: safety core {f['safety_core_us_per_loop']:.0f} us, plant "
                f"{f['plant_us_per_loop']:.0f} us, all {f['total_us_per_loop']:.0f} us "
                f"(300x needs {spec_period_us / 300:.0f} us)"
            )
        print(f"warm-up run (loads or compiles the kernels): {figures['warmup_s']:.1f} s")
        print("bar: default >= 300x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
