"""Rare-event estimation against brute-force Monte Carlo on a real catalogue scenario.

``motor-slip-rare-v1`` (a motor slipping at up to 2.5 mm/s) violates RCM-TRUE in about one run
in a hundred. The Monte Carlo reference is a campaign of ``--mc-runs`` runs (20,000 by
default) made once into ``OUT/montecarlo`` and reused when the script runs again (it resumes an
interrupted one; ``--reference-partial`` takes the runs stored so far instead, and says so).
Then ``rcm-bench estimate`` with ``--budget`` runs per method into ``OUT/estimate-seedS``
(reused likewise), and for each method and Monte Carlo the runs it needs for the same relative
error: the 95 % half-width over P, ``--relative-error`` (Monte Carlo: ``z^2 (1 - P) / (P r^2)``
at its own P; importance sampling: its adaptation runs plus its final stage's runs scaled by
the variance, which falls as 1 / runs; subset simulation: its runs scaled by its c.o.v.).

    python benchmarks/rare_event.py [--out runs/bench-rare] [--budget 1000] [--seed 0]
        [--workers 2]

Exit 1 when importance sampling needs more than a tenth of Monte Carlo's runs for that relative
error, or when its interval misses Monte Carlo's; ``--json``: one JSON object.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import time
from pathlib import Path
from typing import Any

from scipy import stats

from fault_scenarios.campaigns.campaign import resolve_scenario
from fault_scenarios.campaigns.rare_event import ALGORITHM_VERSION, EstimateConfig, run_estimate
from fault_scenarios.campaigns.rare_event_math import Z_95
from fault_scenarios.campaigns.runner import CampaignConfig, run_campaign
from fault_scenarios.campaigns.store import CampaignStore
from reports.campaign_results import read_only, read_runs

SCENARIO = "motor-slip-rare-v1"
REQUIREMENT = "RCM-TRUE"


def monte_carlo(
    directory: Path, runs: int, seed: int, workers: int, partial: bool
) -> dict[str, Any]:
    """The reference: made once, reused (or, ``partial``, what is stored so far)."""
    ref = resolve_scenario(SCENARIO, {})
    config = CampaignConfig((ref,), runs, seed, workers)
    store = CampaignStore(directory)
    start = time.perf_counter()
    if len(_stored_verdicts(store, config.config_hash)) < runs and not partial:
        run_campaign(config, directory, resume=store.exists())
    wall = time.perf_counter() - start
    margins = [_margin(v) for v in _stored_verdicts(store, config.config_hash)]
    n = len(margins)
    failures = sum(1 for m in margins if m <= 0.0)
    p = failures / n
    interval = stats.binomtest(failures, n).proportion_ci(0.95, method="exact")
    return {
        "runs": n,
        "runs_planned": runs,
        "complete": n >= runs,
        "seed": seed,
        "failures": failures,
        "probability": p,
        "ci_low": float(interval.low),
        "ci_high": float(interval.high),
        "wall_s_this_call": wall,
    }


def _finished_estimate(directory: Path, expected_hash: str) -> dict[str, Any] | None:
    """A finished estimate's result, read back (made once, like the reference)."""
    path = directory / "summary.json"
    if not path.exists():
        return None
    summary = json.loads(path.read_text(encoding="utf-8"))
    if summary.get("config_hash") != expected_hash:
        raise SystemExit(f"{directory} holds another estimate (budget, seed or algorithm)")
    about = summary.get("estimate") or {}
    return about.get("result") if summary.get("complete") else None


def _stored_verdicts(store: CampaignStore, expected_hash: str) -> list[list[dict[str, Any]]]:
    """Every stored run's verdicts, read-only (a campaign may be writing the store)."""
    if not store.exists():
        return []
    connection = read_only(store.path)
    try:
        row = connection.execute("SELECT value FROM campaign WHERE key = 'config_hash'").fetchone()
        if row is None or json.loads(row[0]) != expected_hash:
            raise SystemExit(f"{store.directory} holds another campaign than the reference")
        # Any store version (version 4 keeps the verdicts in their own table).
        version = connection.execute("PRAGMA user_version").fetchone()[0]
        runs = read_runs(connection, version)
    finally:
        connection.close()
    return [list(run.verdicts) for run in runs]


def _margin(verdicts: list[dict[str, Any]]) -> float:
    verdict = next(v for v in verdicts if v["requirement"] == REQUIREMENT)
    return -1.0 if not verdict["passed"] else 1.0


def runs_needed(result: dict[str, Any], relative_error: float) -> dict[str, float | None]:
    """Runs each method needs for ``relative_error`` (95 % half-width over P)."""
    mc = result["monte_carlo"]
    p = mc["probability"]
    needed: dict[str, float | None] = {
        "monte_carlo": Z_95**2 * (1.0 - p) / (p * relative_error**2) if p > 0 else None
    }
    estimate = result["estimate"]
    d = estimate["diagnostics"]
    if estimate["probability"] and d["relative_error"]:
        reached = Z_95 * d["relative_error"]
        needed["importance_sampling"] = (
            d["adaptation_runs"] + d["final_runs"] * (reached / relative_error) ** 2
        )
    else:
        needed["importance_sampling"] = None
    check = estimate["cross_check"]
    cov = check["diagnostics"]["coefficient_of_variation"]
    needed["subset_simulation"] = (
        check["runs"] * (Z_95 * cov / relative_error) ** 2 if check["probability"] and cov else None
    )
    return needed


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="runs/bench-rare")
    parser.add_argument("--mc-runs", type=int, default=20000)
    parser.add_argument("--mc-seed", type=int, default=2212)
    parser.add_argument("--budget", type=int, default=1000, help="runs per method")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--relative-error", type=float, default=0.1)
    parser.add_argument("--reference-partial", action="store_true")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    logging.basicConfig(level="ERROR")
    out = Path(args.out)
    mc = monte_carlo(
        out / "montecarlo", args.mc_runs, args.mc_seed, args.workers, args.reference_partial
    )
    estimate_dir = out / f"estimate-seed{args.seed}-budget{args.budget}-v{ALGORITHM_VERSION}"
    config = EstimateConfig(
        scenario=resolve_scenario(SCENARIO, {}),
        requirement=REQUIREMENT,
        budget=args.budget,
        seed=args.seed,
        workers=args.workers,
    )
    start = time.perf_counter()
    estimate = (
        _finished_estimate(estimate_dir, config.config_hash)
        or run_estimate(config, estimate_dir, resume=estimate_dir.exists()).as_dict()
    )
    result: dict[str, Any] = {
        "scenario": SCENARIO,
        "requirement": REQUIREMENT,
        "relative_error": args.relative_error,
        "monte_carlo": mc,
        "estimate": estimate,
        "estimate_wall_s_this_call": time.perf_counter() - start,
    }
    needed = runs_needed(result, args.relative_error)
    result["runs_needed"] = needed
    is_needed, mc_needed = needed["importance_sampling"], needed["monte_carlo"]
    result["within_a_tenth"] = bool(
        is_needed is not None and mc_needed is not None and is_needed <= mc_needed / 10.0
    )
    result["agrees_with_monte_carlo"] = bool(
        estimate["ci_low"] <= mc["ci_high"] and mc["ci_low"] <= estimate["ci_high"]
    )
    if args.json:
        print(json.dumps(result, indent=2, sort_keys=True))
    else:
        check = estimate["cross_check"]
        rows = [
            ("Monte Carlo", mc["probability"], mc["ci_low"], mc["ci_high"], mc["runs"]),
            (
                "importance sampling",
                estimate["probability"],
                estimate["ci_low"],
                estimate["ci_high"],
                estimate["runs"],
            ),
            (
                "subset simulation",
                check["probability"],
                check["ci_low"],
                check["ci_high"],
                check["runs"],
            ),
        ]
        print(
            f"P({SCENARIO} violates {REQUIREMENT}); runs for a 95 % half-width of "
            f"{100 * args.relative_error:g} % of P"
        )
        print(f"{'method':<20} {'P':>9} {'95 % interval':>22} {'runs':>6} {'runs needed':>12}")
        for (name, p, low, high, runs), key in zip(
            rows, ("monte_carlo", "importance_sampling", "subset_simulation"), strict=True
        ):
            interval = "-" if low is None else f"[{low:.3g}, {high:.3g}]"
            value = needed[key]
            shown = "-" if value is None or not math.isfinite(value) else f"{value:.0f}"
            p_text = "-" if p is None else f"{p:.3g}"
            print(f"{name:<20} {p_text:>9} {interval:>22} {runs:>6} {shown:>12}")
        d = estimate["diagnostics"]
        print(
            f"importance sampling: {d['failures']} failing of {d['final_runs']} final runs, "
            f"effective {d['ess_failures']:.1f}, largest weight share "
            f"{100 * d['max_weight_share']:.1f} %, degenerate {estimate['degenerate']}; "
            f"cross-check agrees {estimate['agree']}"
        )
        if not mc["complete"]:
            print(
                f"NOTE: the Monte Carlo reference holds {mc['runs']} of {mc['runs_planned']} "
                "runs (--reference-partial)"
            )
        print(
            f"agrees with Monte Carlo: {result['agrees_with_monte_carlo']}; needs at most a "
            f"tenth of Monte Carlo's runs: {result['within_a_tenth']}"
        )
    return 0 if result["within_a_tenth"] and result["agrees_with_monte_carlo"] else 1


if __name__ == "__main__":
    sys.exit(main())
