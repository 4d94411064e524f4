"""The paper's RCM results beside the bench's: pivot sweeps, vessel tracking, loop time.

Runs the built-in paper scenarios (``paper-pivot-v1`` over lambda x speed x method x trocar drag,
``paper-vessel-tracking-v1`` robot and human, ``paper-loop-time-v1`` idle and busy) on a few
seeds and prints each worst true RCM deviation next to the paper's figure (SPEC §8).

    python benchmarks/paper_reproduction.py [--seeds 0,1,2] [--quick]

``--quick`` runs one seed and only the 12 and 6 deg/s pivots.
"""

from __future__ import annotations

import argparse
import sys
import time

from fault_scenarios.registry import make

PAPER = {
    ("reference", 12.0): "5.5 mm worst at 12°/s; rises with speed and lambda (Fig. 9)",
    ("proposed", 12.0): "<= 1.0 mm every lambda; < 0.1 mm below 6°/s (Fig. 10)",
}


def worst_mm(scenario: str, seeds: list[int], **parameters: object) -> float:
    return worst_pair_mm(scenario, seeds, **parameters)[0]


def worst_pair_mm(scenario: str, seeds: list[int], **parameters: object) -> tuple[float, float]:
    """Worst true and worst measured (encoder-based d_rcm, the paper's metric) deviation, mm."""
    results = [make(scenario, **parameters).run(seed) for seed in seeds]
    true = max(r.worst_true_deviation_m for r in results)
    measured = max(
        getattr(getattr(r, "summary", None), "worst_measured_deviation_m", 0.0) for r in results
    )
    return true * 1e3, measured * 1e3


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args(argv)
    seeds = [0] if args.quick else [int(s) for s in args.seeds.split(",")]
    speeds = (6.0, 12.0) if args.quick else (3.0, 6.0, 9.0, 12.0)
    start = time.perf_counter()
    print(
        f"30-degree pivot, worst deviation in mm over seeds {seeds}: true / measured "
        "(the paper's figure is the encoder-based one)"
    )
    print(
        "  reference = the paper's reference configuration: no step-size decrease, no Vmax "
        "reset, no d_rcm >= eps e-stop (SPEC §3)"
    )
    print(
        "  setting: free air = the paper's Figs. 9-10 (trocar_drag=false); eye = through a "
        "trocar in the ex vivo eye (trocar_drag=true)"
    )
    print(
        f"{'method':<10} {'setting':<8} {'lambda':>6} "
        + " ".join(f"{s:>11.0f}°/s" for s in speeds)
        + "   paper"
    )
    for method in ("reference", "proposed"):
        for drag in (False, True):
            for lam in (1.0, 0.8, 0.6):
                row = [
                    worst_pair_mm(
                        "paper-pivot-v1",
                        seeds,
                        method=method,
                        trocar_drag=drag,
                        speed_deg_s=speed,
                        **{"lambda": lam},
                    )
                    for speed in speeds
                ]
                paper = "" if drag else PAPER.get((method, 12.0), "")
                cells = " ".join(f"{t:>7.3f}/{m:<7.3f}" for t, m in row)
                setting = "eye" if drag else "free air"
                print(f"{method:<10} {setting:<8} {lam:>6.1f} {cells}   {paper}")
    robot = [worst_mm("paper-vessel-tracking-v1", [seed], operator="robot") for seed in seeds]
    human = [worst_mm("paper-vessel-tracking-v1", [seed], operator="human") for seed in seeds]
    print(
        f"vessel tracking (90 s, ex vivo eye, trocar drag), worst true deviation per seed: robot "
        f"{', '.join(f'{v:.3f}' for v in robot)} mm (paper 0.39), human "
        f"{', '.join(f'{v:.3f}' for v in human)} mm (paper 2.11)"
    )
    for load in ("idle", "busy"):
        figures = make("paper-loop-time-v1", load=load).run(seeds[0]).figures_ms()
        print(
            f"loop time {load}: modelled p99 {figures['modelled_p99_ms']:.2f} ms, max "
            f"{figures['modelled_max_ms']:.2f} ms (paper < 14 ms); our compute p50 "
            f"{figures['measured_p50_ms']:.3f} ms, p99 {figures['measured_p99_ms']:.3f} ms"
        )
    print(f"({time.perf_counter() - start:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
