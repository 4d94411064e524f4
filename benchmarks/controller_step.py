"""Per-loop compute time of the controller, as the paper's 50,000-loop loop-time test (Fig. 8).

Each loop does what the host does once per 15 ms: shape the master input (eq. 11-12) and run
Algorithm 1 for the shaped motion. The surgeon pivots the needle back and forth between -15 and
+15 degrees at 12 deg/s on an exact plant (the commanded joints become the measured ones), so
every loop is a busy loop. Prints p50, p99 and max in microseconds; ``--json`` prints one JSON
object with the same figures.

    python benchmarks/controller_step.py [--loops 50000] [--lambda 0.8] [--json]

Bar (issue 2): p99 <= 1 ms on the 2-core development machine; aim p50 <= 100 us.
``--worst-case`` times a loop whose every step exhausts the step-size decrease and holds: the
bounded worst-case work per loop, to compare with the 15 ms loop.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time

import numpy as np

from safety_core.input_shaping import SpeedLimits, shape_master_input
from safety_core.kinematics import RobotModel
from safety_core.needle_motion import NeedleMotion
from safety_core.rcm_controller import RcmController, RcmControllerParams
from safety_core.rcm_geometry import rcm_point

LOOP_PERIOD_S = 0.015
WARMUP_LOOPS = 200


def run(
    loops: int, lambda_ratio: float, method: str, speed_deg_s: float, worst_case: bool = False
) -> dict[str, object]:
    model = RobotModel.nominal()
    if worst_case:
        # An eps2 no step can meet: every loop exhausts the step-size decrease (max_halvings
        # solves and mid-step checks) and then holds. This is the bounded worst-case work.
        params = RcmControllerParams(rcm_tolerance_m=1e-300)
    elif method == "reference":
        params = RcmControllerParams.reference_method()
    else:
        params = RcmControllerParams()
    controller = RcmController(model, params)
    limits = SpeedLimits()
    q = model.home_q
    tip, base = model.create_workspace().needle_points(q)
    x_rcm = np.array(rcm_point(lambda_ratio, tip, base))
    lam = lambda_ratio
    rate = math.radians(speed_deg_s)
    half_amplitude = math.radians(15.0)
    angle = 0.0
    direction = 1.0
    speeds = np.zeros(5)
    stick = np.zeros(5)
    durations_ns = np.empty(loops, dtype=np.int64)
    outcomes: dict[str, int] = {}
    clock = time.perf_counter_ns
    for index in range(-WARMUP_LOOPS, loops):
        if direction * angle >= half_amplitude:
            direction = -direction
        stick[4] = direction * rate
        start = clock()
        shaped = shape_master_input(stick, speeds, limits, LOOP_PERIOD_S)
        result = controller.step(
            q, NeedleMotion.from_speeds(shaped.speeds, LOOP_PERIOD_S), x_rcm, lam, LOOP_PERIOD_S
        )
        elapsed = clock() - start
        speeds = shaped.speeds
        if result.moved:
            q = result.joint_targets
            lam = result.lambda_ratio
            angle += speeds[4] * LOOP_PERIOD_S * result.applied_fraction
        if index >= 0:
            durations_ns[index] = elapsed
            outcomes[result.outcome.value] = outcomes.get(result.outcome.value, 0) + 1
    micros = durations_ns / 1000.0
    return {
        "benchmark": "controller_step",
        "loops": loops,
        "lambda": lambda_ratio,
        "method": "worst-case (every step exhausts the decrease)" if worst_case else method,
        "speed_deg_s": speed_deg_s,
        "p50_us": float(np.percentile(micros, 50)),
        "p99_us": float(np.percentile(micros, 99)),
        "max_us": float(micros.max()),
        "mean_us": float(micros.mean()),
        "outcomes": outcomes,
        "python": platform.python_version(),
        "machine": platform.machine(),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--loops", type=int, default=50_000)
    parser.add_argument("--lambda", dest="lambda_ratio", type=float, default=0.8)
    parser.add_argument("--method", choices=("proposed", "reference"), default="proposed")
    parser.add_argument("--speed-deg-s", type=float, default=12.0)
    parser.add_argument(
        "--worst-case",
        action="store_true",
        help="time the bounded worst case: every step decreased to the limit",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    figures = run(args.loops, args.lambda_ratio, args.method, args.speed_deg_s, args.worst_case)
    if args.json:
        print(json.dumps(figures))
    else:
        print(
            f"controller step (shaping + Algorithm 1), {figures['loops']} loops of a "
            f"{figures['speed_deg_s']:g} deg/s pivot, lambda {figures['lambda']:g}, "
            f"{figures['method']}"
        )
        print(f"  p50 {figures['p50_us']:8.1f} us")
        print(f"  p99 {figures['p99_us']:8.1f} us   (bar: <= 1000 us)")
        print(f"  max {figures['max_us']:8.1f} us")
        print(f"  outcomes {figures['outcomes']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
