"""Falsification against the peer: this bench's search and PSY-TaLiRo's, same box, seed, budget.

For each case (a scenario, the requirement to falsify and a seed) every method spends the same
``--budget`` runs on the scenario's search box (:func:`~fault_scenarios.campaigns.search_space.
search_space`), in the same search coordinates (magnitudes on the log-like scale, a choice as
an interval ``[0, n)`` read by its integer part for the peer), on the same plant seed
(``run_seed(seed, scenario, 0)``: common random numbers, so that every method minimises the same
deterministic function), minimising the requirement's STL robustness:

- ``search``: ``rcm-bench search`` (:func:`~fault_scenarios.campaigns.worst_case_search.
  run_search`, ``--optimizer`` ``gp`` by default, the search's own default);
- ``uniform-random`` and ``dual-annealing``: PSY-TaLiRo 3.2's optimizers through its own driver
  (benchmarks/psytaliro_peer.py), the bench's run as their black-box cost.

It prints, per case, the lowest robustness each found and the runs each needed to first
falsify (a run whose STL verdict fails), and then the bar (issue 24):

- the search's worst case is at least as bad (robustness no higher) as the best peer's in at
  least 90 % of the cases;
- over the cases in which any method falsified, the search's mean runs to first falsification
  is at most half the best peer's (per case the fewer of the two peers'); a method that never
  falsified in a case is counted at ``budget + 1`` (favouring it: it would need more).

Exit 1 when either is missed. Each figure comes with its evidence: the share with its 95 %
Clopper-Pearson interval (the cases read as independent trials of one chance to win), the ratio
with a 95 % paired percentile bootstrap over the falsifiable cases (fixed seed). Where an interval
holds its bar the verdict says so: the bar is then met or missed on these cases only, and other
seeds may say otherwise (for TPE then CMA-ES, seeds 0-4 alone measured 91 %, seeds 5-9 86 %,
on the same code; for the Gaussian process 97 % and 89 %). Ten seeds by default for that
reason (the issue asks for at least five). ``--json``: one JSON object. PSY-TaLiRo is a
benchmark extra (``pip install -e '.[peer]'``), not a dependency of the bench.

    python benchmarks/falsification.py [--budget 40] [--seeds 0,...,9] [--workers 2]
        [--optimizer gp|tpe-cma|tpe|cross-entropy] [--cases SCENARIO/REQUIREMENT,...] [--json]
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from fault_scenarios.campaigns.campaign import RunSpec, execute_run, resolve_scenario, run_seed
from fault_scenarios.campaigns.search_space import Dimension, search_space
from fault_scenarios.campaigns.worst_case_search import (
    OPTIMIZERS,
    falsifies,
    robustness_of,
    run_search,
)

CASES = (
    ("motor-slip-burst-v1", "RCM-TRUE"),
    ("motor-slip-rare-v1", "RCM-TRUE"),
    ("eye-jerk-v1", "RCM-TRUE"),
    ("encoder-drift-window-v1", "RCM-TRUE"),
    ("registration-offset-v1", "RCM-TRUE"),
    ("encoder-drift-v1", "RCM-TRUE"),
    ("encoder-scale-v1", "VMAX-RESET"),
)
"""Scenario and requirement: the residual-risk scenarios in which RCM-TRUE can be falsified
(slip bursts, an eye jerk), the narrow window of an unseen drift, a registration error, a drift
on any of four motors, and a requirement other than the true deviation (how near an encoder's
scale error brings the measured d_rcm to the Vmax reset's kappa eps). Every case's robustness
varies over its box: a case in which it hardly does would count ties, not evidence (left out:
master-spike-v1, 0.58-0.59 mm wherever the spike, since input shaping absorbs it;
loop-overrun-v1's FAULT-ESTOP, 49.2-50.8 ms wherever the overrun begins, the scatter being the
loop's jitter, since its latency counts from the first loop it lengthens; FAULT-ESTOP of
encoder-drift-v1 and ESTOP-STOPS of motor-runaway-v1, vacuous or constant in every run)."""
PEERS = ("uniform-random", "dual-annealing")
AS_BAD_SHARE = 0.9
FIRST_FALSIFICATION_RATIO = 0.5


@dataclass(frozen=True, slots=True)
class Trajectory:
    """One method on one case: every run's robustness and verdict, in run order."""

    method: str
    robustness: tuple[float, ...]
    falsified: tuple[bool, ...]
    wall_s: float

    @property
    def worst(self) -> float:
        return min(self.robustness)

    def first_falsified(self, budget: int) -> int:
        """Runs needed to first falsify (1-based); ``budget + 1`` when none did."""
        return next((k + 1 for k, f in enumerate(self.falsified) if f), budget + 1)


def _point(dimensions: list[Dimension], x: np.ndarray) -> dict[str, Any]:
    """The peer's vector in the search coordinates as the search's point."""
    point: dict[str, Any] = {}
    for dimension, u in zip(dimensions, x, strict=True):
        if dimension.categorical:
            index = min(math.floor(u), len(dimension.choices) - 1)
            point[dimension.key] = dimension.choices[max(index, 0)]
        else:
            point[dimension.key] = dimension.from_search(float(u))
    return point


def _bounds(dimensions: list[Dimension]) -> list[tuple[float, float]]:
    return [(0.0, float(len(d.choices))) if d.categorical else d.search_bounds for d in dimensions]


def run_case(job: tuple[str, str, int, str, int, str]) -> Trajectory:
    """One method on one case (a process-pool job)."""
    scenario, requirement, seed, method, budget, directory = job
    logging.disable(logging.WARNING)  # the runs' e-stop log lines
    ref = resolve_scenario(scenario, {})
    started = time.perf_counter()
    if method in PEERS:
        from psytaliro_peer import run_peer

        dimensions = search_space(ref.build())
        plant_seed = run_seed(seed, ref.key, 0)
        verdicts: list[bool] = []

        def evaluate(x: np.ndarray) -> float:
            k = len(verdicts)
            record = execute_run(RunSpec(k, ref, k, plant_seed, _point(dimensions, x)))
            verdicts.append(falsifies(record, requirement))  # type: ignore[arg-type]
            return robustness_of(record, requirement)  # type: ignore[arg-type]

        values = run_peer(method, _bounds(dimensions), evaluate, budget, seed)
        return Trajectory(method, tuple(values), tuple(verdicts), time.perf_counter() - started)
    out = Path(directory) / f"{scenario}-{requirement}-{seed}-{method}"
    run_search(ref, budget, seed, out, 1, objective=requirement, optimizer=method)
    from fault_scenarios.campaigns.store import CampaignStore

    with CampaignStore(out).open() as store:
        records = sorted(store.records(), key=lambda r: r.run_id)
    return Trajectory(
        f"search ({method})",
        tuple(robustness_of(r, requirement) for r in records),
        tuple(falsifies(r, requirement) for r in records),
        time.perf_counter() - started,
    )


def compare(
    budget: int, seeds: list[int], workers: int, optimizer: str, cases: tuple = CASES
) -> dict[str, Any]:
    with tempfile.TemporaryDirectory(prefix="rcm-falsify-") as directory:
        jobs = [
            (scenario, requirement, seed, method, budget, directory)
            for scenario, requirement in cases
            for seed in seeds
            for method in (optimizer, *PEERS)
        ]
        with ProcessPoolExecutor(max_workers=workers) as pool:
            trajectories = list(pool.map(run_case, jobs))
    rows = []
    for index in range(0, len(jobs), 1 + len(PEERS)):
        scenario, requirement, seed = jobs[index][:3]
        ours, *peers = trajectories[index : index + 1 + len(PEERS)]
        best_peer = min(p.worst for p in peers)
        falsifiable = any(any(t.falsified) for t in (ours, *peers))
        rows.append(
            {
                "scenario": scenario,
                "requirement": requirement,
                "seed": seed,
                "worst": {t.method: t.worst for t in (ours, *peers)},
                "first_falsified": {t.method: t.first_falsified(budget) for t in (ours, *peers)},
                "as_bad_as_best_peer": ours.worst <= best_peer,
                "falsifiable": falsifiable,
                "ours_first": ours.first_falsified(budget),
                "peer_first": min(p.first_falsified(budget) for p in peers),
                "wall_s": {t.method: t.wall_s for t in (ours, *peers)},
            }
        )
    return _verdict(rows, budget, optimizer)


def _verdict(rows: list[dict[str, Any]], budget: int, optimizer: str) -> dict[str, Any]:
    wins = sum(r["as_bad_as_best_peer"] for r in rows)
    share = wins / len(rows)
    falsifiable = [r for r in rows if r["falsifiable"]]
    ours_mean = float(np.mean([r["ours_first"] for r in falsifiable])) if falsifiable else None
    peer_mean = float(np.mean([r["peer_first"] for r in falsifiable])) if falsifiable else None
    first_ok = ours_mean is not None and ours_mean <= FIRST_FALSIFICATION_RATIO * peer_mean
    share_interval = _share_interval(wins, len(rows))
    ratio_interval = _ratio_interval(falsifiable)
    return {
        "budget": budget,
        "optimizer": optimizer,
        "cases": rows,
        "as_bad_share": share,
        "as_bad_share_interval": share_interval,
        "falsifiable_cases": len(falsifiable),
        "mean_first_falsified_search": ours_mean,
        "mean_first_falsified_best_peer": peer_mean,
        "first_falsification_ratio": None if ours_mean is None else ours_mean / peer_mean,
        "first_falsification_ratio_interval": ratio_interval,
        "bar": {
            "as_bad_share_at_least": AS_BAD_SHARE,
            "first_falsification_ratio_at_most": FIRST_FALSIFICATION_RATIO,
        },
        "passed": share >= AS_BAD_SHARE and first_ok,
        "conclusive": _conclusive(share >= AS_BAD_SHARE, first_ok, share_interval, ratio_interval),
    }


CONFIDENCE = 0.95
BOOTSTRAP_RESAMPLES = 4000


def _share_interval(wins: int, cases: int) -> tuple[float, float]:
    """Clopper-Pearson interval of the share of cases won, reading the cases as independent
    trials of one chance to win (they are not identically distributed: seven scenarios, so the
    interval says how far these cases' count pins a common chance down, not a per-scenario one)."""
    from scipy.stats import binomtest

    interval = binomtest(wins, cases).proportion_ci(CONFIDENCE, method="exact")
    return float(interval.low), float(interval.high)


def _ratio_interval(falsifiable: list[dict[str, Any]]) -> tuple[float, float] | None:
    """Percentile bootstrap of the ratio of mean runs to first falsification, resampling the
    cases as pairs (the search's and the best peer's runs on one case stay together: a paired
    comparison), from a fixed seed so that the interval is the same on every run."""
    if len(falsifiable) < 2:
        return None
    ours = np.array([r["ours_first"] for r in falsifiable], dtype=float)
    peer = np.array([r["peer_first"] for r in falsifiable], dtype=float)
    rng = np.random.default_rng(np.random.SeedSequence(24))
    picks = rng.integers(0, len(ours), size=(BOOTSTRAP_RESAMPLES, len(ours)))
    ratios = ours[picks].mean(axis=1) / peer[picks].mean(axis=1)
    tail = (1.0 - CONFIDENCE) / 2.0
    return float(np.quantile(ratios, tail)), float(np.quantile(ratios, 1.0 - tail))


def _conclusive(
    share_ok: bool,
    first_ok: bool,
    share_interval: tuple[float, float],
    ratio_interval: tuple[float, float] | None,
) -> bool:
    """Whether the intervals settle the verdict: a pass when every interval lies on its
    passing side of its bar; a miss when the interval of a bar missed lies wholly on the
    failing side. Too few falsifiable cases for an interval (fewer than two) settle nothing."""
    share_met = share_interval[0] > AS_BAD_SHARE
    share_missed = share_interval[1] < AS_BAD_SHARE
    ratio_met = ratio_interval is not None and ratio_interval[1] < FIRST_FALSIFICATION_RATIO
    ratio_missed = ratio_interval is not None and ratio_interval[0] > FIRST_FALSIFICATION_RATIO
    if share_ok and first_ok:
        return share_met and ratio_met
    return (not share_ok and share_missed) or (not first_ok and ratio_missed)


def _print(result: dict[str, Any]) -> None:
    budget = result["budget"]
    print(f"falsification at a budget of {budget} runs (robustness: lower is worse)")
    header = f"{'scenario':<26}{'requirement':<13}{'seed':>5}"
    methods = list(result["cases"][0]["worst"])
    print(header + "".join(f"{m:>22}" for m in methods) + "  as bad")
    for row in result["cases"]:
        cells = "".join(
            f"{row['worst'][m]:>13.4g} ({_first(row['first_falsified'][m], budget):>5})"
            for m in methods
        )
        print(
            f"{row['scenario']:<26}{row['requirement']:<13}{row['seed']:>5}{cells}  "
            f"{'yes' if row['as_bad_as_best_peer'] else 'NO'}"
        )
    print("(in brackets: runs to first falsification; '-': none in the budget)")
    low, high = result["as_bad_share_interval"]
    print(
        f"as bad as the best peer in {result['as_bad_share']:.0%} of {len(result['cases'])} "
        f"cases (95 % interval {low:.0%}-{high:.0%}; bar {AS_BAD_SHARE:.0%})"
    )
    if result["falsifiable_cases"]:
        interval = result["first_falsification_ratio_interval"]
        spread = ""
        if interval is not None:
            spread = f", paired bootstrap 95 % {interval[0]:.2f}-{interval[1]:.2f}"
        print(
            f"first falsification, mean over the {result['falsifiable_cases']} cases any method "
            f"falsified: search {result['mean_first_falsified_search']:.1f} runs, best peer "
            f"{result['mean_first_falsified_best_peer']:.1f}: ratio "
            f"{result['first_falsification_ratio']:.2f}{spread} (bar: at most "
            f"{FIRST_FALSIFICATION_RATIO:.2f})"
        )
    verdict = "PASS" if result["passed"] else "FAIL: the bar is missed"
    if not result["conclusive"]:
        verdict += " on these cases; a 95 % interval holds the bar: other seeds may say otherwise"
    print(verdict)


def _first(value: int, budget: int) -> str:
    return "-" if value > budget else str(value)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--budget", type=int, default=40)
    parser.add_argument("--seeds", default="0,1,2,3,4,5,6,7,8,9")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--optimizer", default="gp", choices=OPTIMIZERS)
    parser.add_argument(
        "--cases",
        default=",".join(f"{s}/{r}" for s, r in CASES),
        help="SCENARIO/REQUIREMENT,... (default: the cases above)",
    )
    parser.add_argument("--json", action="store_true", help="one JSON object")
    args = parser.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",")]
    cases = tuple(tuple(c.split("/", 1)) for c in args.cases.split(","))
    result = compare(args.budget, seeds, args.workers, args.optimizer, cases)
    if args.json:
        print(json.dumps(result, sort_keys=True))
    else:
        _print(result)
    return 0 if result["passed"] else 1


if __name__ == "__main__":
    sys.exit(main())
