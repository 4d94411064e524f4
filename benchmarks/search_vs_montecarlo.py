"""Worst-case search against Monte Carlo on a scenario whose worst case lies in a narrow region.

``encoder-drift-window-v1``: an encoder drifting at up to +-5 mm/s. Drifts faster than about
12 um/s (a fifth of an encoder count a loop) are caught by the monitors within a few loops; the
slow ones, about 0.1 % of the range, go unseen and take the needle furthest from the RCM. For
each seed, Monte Carlo runs the scenario as written ``--mc-runs`` times (a campaign), the
search (its default optimiser) gets a tenth of that budget, and the script prints both worst true
deviations. ``--json``: one JSON object.

    python benchmarks/search_vs_montecarlo.py [--mc-runs 200] [--seeds 0,1,2] [--workers 2]

Bar (issue 5): the search reaches a deviation >= Monte Carlo's worst in <= 1/10 of the runs.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import tempfile
import time
from pathlib import Path

from fault_scenarios.campaigns.campaign import resolve_scenario
from fault_scenarios.campaigns.runner import CampaignConfig, run_campaign
from fault_scenarios.campaigns.worst_case_search import run_search

SCENARIO = "encoder-drift-window-v1"


def compare(seed: int, mc_runs: int, workers: int, directory: Path) -> dict[str, float]:
    ref = resolve_scenario(SCENARIO, {})
    start = time.perf_counter()
    campaign = run_campaign(CampaignConfig((ref,), mc_runs, seed, workers), directory / "mc")
    mc_wall = time.perf_counter() - start
    budget = mc_runs // 10
    start = time.perf_counter()
    search = run_search(ref, budget, seed, directory / "search", workers)
    search_wall = time.perf_counter() - start
    mc_worst = campaign.summary["scenarios"][SCENARIO]["worst_true_deviation_mm"]
    search_worst = search.best.worst_true_deviation_m * 1e3
    return {
        "seed": seed,
        "monte_carlo_runs": mc_runs,
        "monte_carlo_worst_mm": mc_worst,
        "monte_carlo_wall_s": mc_wall,
        "search_runs": budget,
        "search_worst_mm": search_worst,
        "search_wall_s": search_wall,
        "search_point": search.best.parameters.get("search_point"),
        "search_reaches_monte_carlo": search_worst >= mc_worst,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mc-runs", type=int, default=200)
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    rows = []
    for seed in (int(s) for s in args.seeds.split(",")):
        with tempfile.TemporaryDirectory() as scratch:
            rows.append(compare(seed, args.mc_runs, args.workers, Path(scratch)))
    met = all(r["search_reaches_monte_carlo"] for r in rows)
    if args.json:
        print(
            json.dumps(
                {
                    "benchmark": "search_vs_montecarlo",
                    "scenario": SCENARIO,
                    "comparisons": rows,
                    "bar_met": met,
                }
            )
        )
    else:
        print(f"{SCENARIO}: worst true deviation, Monte Carlo vs the search")
        for r in rows:
            print(
                f"seed {r['seed']}: Monte Carlo {r['monte_carlo_runs']} runs "
                f"{r['monte_carlo_worst_mm']:.3f} mm ({r['monte_carlo_wall_s']:.0f} s); search "
                f"{r['search_runs']} runs {r['search_worst_mm']:.3f} mm "
                f"({r['search_wall_s']:.0f} s) at {r['search_point']}"
            )
        print(
            f"bar (search >= Monte Carlo with 1/10 of the runs, every seed): "
            f"{'met' if met else 'NOT met'}"
        )
    return 0 if met else 1


if __name__ == "__main__":
    sys.exit(main())
