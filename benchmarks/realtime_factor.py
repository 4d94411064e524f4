"""Simulated seconds per wall second of one closed-loop run on one core.

Runs the paper's pivot (30 deg at 12 deg/s, lambda 0.8, proposed method) through the closed loop
of plant and safety core at the default fidelity and at the 10 kHz reference, and prints the
real-time factor of each (``--json``: one JSON object), with where a loop's wall time goes,
measured in the same runs so that the parts add up to the whole: the safety core
(``SafetySupervisor.step``), the plant (one command's servo sub-steps, ``_Plant.run``) and the
rest (encoder readings, faults, the operator, the trace). The best of ``REPEATS`` runs is
reported: the one least disturbed by the rest of the machine (a shared VM, here, whose other
tenants move a single run by 10 % and more), i.e. what the code itself costs. A warm-up run
first loads the compiled kernels (numba's on-disk cache; the first run after an install
compiles them, reported as ``warmup_s``). Also: the plant alone, replaying the recorded
commands.

    python benchmarks/realtime_factor.py [--seed 0] [--json]

Bar (issue 14): the default >= 150x real time on one core of the 2-core development machine;
the aim beyond that is 1000x. Exits 1 when the bar is missed.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from fault_scenarios.simulation import closed_loop
from fault_scenarios.simulation.closed_loop import (
    DEFAULT_SUBSTEP_HZ,
    REFERENCE_SUBSTEP_HZ,
    PlantParams,
    SimulationSpec,
    simulate,
)
from plant_models.surgeon import PivotProfile
from plant_models.true_geometry import true_model
from safety_core.kinematics import RobotModel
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


REPEATS = 15
BAR = 150.0


def measure(substep_hz: float, seed: int) -> dict[str, float]:
    spec = SimulationSpec(plant=PlantParams(substep_hz=substep_hz), lambda_ratio=0.8, seed=seed)
    best: tuple[float, float, float, int] | None = None
    for _ in range(REPEATS):
        with _Timed(SafetySupervisor, "step") as core, _Timed(closed_loop._Plant, "run") as plant:
            start = time.perf_counter()
            result = simulate(spec, PivotProfile())
            wall = time.perf_counter() - start
        if best is None or wall < best[0]:
            best = (wall, core.seconds, plant.seconds, result.summary.loops)
    assert best is not None
    wall, core_s, plant_s, loops = best
    simulated = loops * spec.supervisor.loop_period_s
    # A further run records the commands the plant ran, for the plant alone.
    commands: list[tuple[np.ndarray, np.ndarray, float, float]] = []
    original_run = closed_loop._Plant.run

    def recording(plant, targets, speeds, period, overrides=None):  # type: ignore[no-untyped-def]
        worst, force = original_run(plant, targets, speeds, period, overrides)
        commands.append((targets, speeds, period, worst))
        return worst, force

    closed_loop._Plant.run = recording  # type: ignore[method-assign]
    try:
        simulate(spec, PivotProfile())
    finally:
        closed_loop._Plant.run = original_run  # type: ignore[method-assign]
    plant_alone = _replay_plant(spec, commands)
    per_loop = 1e6 / loops
    return {
        "substep_hz": substep_hz,
        "simulated_s": simulated,
        "wall_s": wall,
        "realtime_factor": simulated / wall,
        "loops": loops,
        "total_us_per_loop": wall * per_loop,
        "safety_core_us_per_loop": core_s * per_loop,
        "plant_us_per_loop": plant_s * per_loop,
        "rest_us_per_loop": (wall - core_s - plant_s) * per_loop,
        "plant_alone_realtime_factor": simulated / plant_alone,
    }


def _replay_plant(
    spec: SimulationSpec, commands: list[tuple[np.ndarray, np.ndarray, float, float]]
) -> float:
    """Wall time of the plant alone running the recorded commands, built as ``simulate`` builds
    it (same seed, same streams); checks it reproduces the recorded true deviations."""
    nominal = RobotModel.nominal()
    children = np.random.SeedSequence(spec.seed).spawn(len(closed_loop.STREAMS))
    streams = {
        name: np.random.default_rng(child)
        for name, child in zip(closed_loop.STREAMS, children, strict=True)
    }
    geometry = true_model(
        nominal.description, streams["geometry"], spec.plant.manufacturing_sigma_m
    )
    plant = closed_loop._Plant(geometry, spec.plant, streams, trocar_lambda=1.0)
    start = time.perf_counter()
    replayed = [plant.run(targets, speeds, period)[0] for targets, speeds, period, _ in commands]
    wall = time.perf_counter() - start
    if replayed != [worst for *_, worst in commands]:
        raise RuntimeError("the plant alone did not reproduce the closed loop's plant")
    return wall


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
    met = figures["default"]["realtime_factor"] >= BAR
    figures["bar"] = {"default_realtime_factor_at_least": BAR, "met": met}
    if args.json:
        print(json.dumps(figures))
    else:
        for name in ("default", "reference"):
            f = figures[name]
            print(
                f"{name:9s} {f['substep_hz']:>7.0f} Hz sub-steps: {f['simulated_s']:.1f} s "
                f"simulated in {f['wall_s']:.3f} s wall = {f['realtime_factor']:.1f}x real time "
                f"(best of {REPEATS})"
            )
            print(
                f"          per loop {f['total_us_per_loop']:.0f} us = safety core "
                f"{f['safety_core_us_per_loop']:.0f} + plant {f['plant_us_per_loop']:.0f} + rest "
                f"{f['rest_us_per_loop']:.0f} us ({BAR:.0f}x needs {spec_period_us / BAR:.0f} "
                f"us); the plant alone: {f['plant_alone_realtime_factor']:.0f}x real time"
            )
        print(f"warm-up run (loads or compiles the kernels): {figures['warmup_s']:.1f} s")
        print(f"bar: default >= {BAR:.0f}x real time: {'met' if met else 'MISSED'}")
    return 0 if met else 1


if __name__ == "__main__":
    sys.exit(main())
