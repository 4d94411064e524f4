"""Campaign throughput with 1 and 2 local workers, and that both give the same summary.

Runs the same campaign (the default suite's fault scenarios, ``--runs`` each, one seed) with one
worker and with two, and prints runs per wall second for each, their ratio, and whether the two
summaries agree value for value (wall-clock fields aside). ``--json``: one JSON object.

    python benchmarks/campaign_scaling.py [--runs 6] [--seed 0] [--json]

Bar (issue 5): 2 workers >= 1.7x the throughput of 1 on the 2-core development machine.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import tempfile
import time
from pathlib import Path

from fault_scenarios.campaigns.campaign import resolve_scenarios
from fault_scenarios.campaigns.runner import CampaignConfig, run_campaign
from fault_scenarios.scenarios.suites import DEFAULT_SUITE

VOLATILE = ("wall_s", "created_utc", "machine")


def measure(workers: int, runs: int, seed: int, directory: Path) -> tuple[float, dict]:
    refs = resolve_scenarios([DEFAULT_SUITE], {})
    config = CampaignConfig(refs, runs, seed, workers=workers)
    start = time.perf_counter()
    outcome = run_campaign(config, directory / f"workers-{workers}")
    wall = time.perf_counter() - start
    summary = {k: v for k, v in outcome.summary.items() if k not in VOLATILE}
    return outcome.summary["runs"] / wall, summary


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=6, help="runs per scenario")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    with tempfile.TemporaryDirectory() as scratch:
        directory = Path(scratch)
        # Warm the compiled kernels' cache so that neither measurement pays for compiling.
        measure(1, 1, args.seed + 1, directory / "warmup")
        one, first = measure(1, args.runs, args.seed, directory)
        two, second = measure(2, args.runs, args.seed, directory)
    figures = {
        "benchmark": "campaign_scaling",
        "runs": args.runs * len(resolve_scenarios([DEFAULT_SUITE], {})),
        "runs_per_s_1_worker": one,
        "runs_per_s_2_workers": two,
        "speedup": two / one,
        "same_summary": first == second,
    }
    if args.json:
        print(json.dumps(figures))
    else:
        print(
            f"{figures['runs']} runs: 1 worker {one:.2f} runs/s, 2 workers {two:.2f} runs/s, "
            f"speedup {two / one:.2f}x (bar >= 1.7x); same summary: {figures['same_summary']}"
        )
    return 0 if figures["same_summary"] else 1


if __name__ == "__main__":
    sys.exit(main())
