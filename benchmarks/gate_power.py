"""The regression gate's false-alarm rate on unchanged code and its power against real changes.

Measured, not assumed (``rcm-bench compare`` at its defaults: alpha = 0.05 family-wise, minimum
effect 1 % of a requirement's limit):

1. **False alarms, default suite**: the default suite as ``rcm-bench run`` runs it (8 runs per
   scenario) at ``--pairs`` pairs of seeds (2k, 2k + 1), unchanged code, compared unpaired.
2. **False alarms, larger campaigns**: motor-stall-v1 at 9 deg/s, ``--runs`` runs, the same way.
   (Unchanged code at the *same* seed is identical run for run: the paired gate cannot raise a
   false alarm there, and :mod:`tests.test_regression_gate` checks that it does not.)
3. **Power against the reference method** (SPEC §3) on those motor-stall campaigns: paired (the
   reference at the baseline's seed) and unpaired (at the other seed of the pair).
4. **Power against smaller degradations**, code changes that keep the configuration (the
   campaign is the same, only the safety core differs), first shown to be real over all the
   paired runs pooled: the following-error monitor's hazard budget at the trocar raised from
   eps / 10 to 0.6 eps (a stall is stopped about two loops later), to 0.4 eps (about one) and
   to 0.2 eps (one loop later in a few runs only).

Campaigns are kept under ``--out`` and reused when the script runs again with the same ``--out``.

    python benchmarks/gate_power.py [--pairs 20] [--runs 40] [--workers 2] [--out gate-power]
        [--json]

Bars (issue 12): at most alpha x pairs false alarms in each family (1 of 20); the reference
method flagged in at least 95 % of the 40-run motor-stall comparisons, paired and unpaired.
Exit 1 when a bar is missed.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from fault_scenarios.campaigns.campaign import resolve_scenarios
from fault_scenarios.campaigns.runner import CampaignConfig, run_campaign
from fault_scenarios.scenarios.fault_scenario import FaultScenario
from fault_scenarios.scenarios.suites import DEFAULT_SUITE
from reports.campaign_results import load_campaign
from reports.regression_gate import GateSettings, campaign_sample, compare

ALPHA = 0.05
STALL = "motor-stall-v1"
STALL_SPEED = {"speed_deg_s": 9}


@contextmanager
def hazard_budget(fraction: float) -> Iterator[None]:
    """A code change to the safety core: the following-error budget at the trocar raised to
    ``fraction`` of eps. Patched in this process before the pool forks (Linux), so the
    workers run it too; the campaign's configuration is unchanged, as for any code change."""
    original = FaultScenario.supervisor_params

    def degraded(self: FaultScenario) -> Any:
        params = original(self)
        return dataclasses.replace(
            params, following=dataclasses.replace(params.following, budget_fraction=fraction)
        )

    FaultScenario.supervisor_params = degraded  # type: ignore[method-assign]
    try:
        yield
    finally:
        FaultScenario.supervisor_params = original  # type: ignore[method-assign]


def campaign(
    directory: Path, names: list[str], overrides: dict, runs: int, seed: int, workers: int
) -> dict[str, Any]:
    """Run (or reuse) one campaign; its sample as the gate reads it."""
    refs = resolve_scenarios(names, overrides)
    config = CampaignConfig(refs, runs, seed, workers=workers, requested=tuple(names))
    if not (directory / "summary.json").is_file():
        run_campaign(config, directory, resume=(directory / "campaign.sqlite").exists())
    return campaign_sample(load_campaign(directory))


def judged(baseline: dict, candidate: dict, allow_different: bool = False) -> bool:
    """Whether the gate flags the candidate."""
    settings = GateSettings(alpha=ALPHA, allow_different=allow_different)
    return bool(compare(baseline, candidate, settings).regressions)


def rate(flags: list[bool]) -> dict[str, Any]:
    hits = sum(flags)
    interval = stats.binomtest(hits, len(flags)).proportion_ci(0.95, method="exact")
    return {
        "flagged": hits,
        "of": len(flags),
        "rate": hits / len(flags),
        "ci95": [round(interval.low, 3), round(interval.high, 3)],
    }


def paired_effect(baselines: list[dict], candidates: list[dict], requirement: str) -> dict:
    """The mean per-run difference of a requirement's worst value over all paired runs, with
    its 95 % t interval; runs where it did not apply on either side left out."""
    differences = []
    for before, after in zip(baselines, candidates, strict=True):
        for b, a in zip(
            before["scenarios"][STALL]["runs"], after["scenarios"][STALL]["runs"], strict=True
        ):
            vb, va = b["verdicts"].get(requirement), a["verdicts"].get(requirement)
            if not (vb and va and vb["applicable"] and va["applicable"]):
                continue
            if vb["worst"] is None or va["worst"] is None:
                continue
            differences.append(va["worst"] - vb["worst"])
    values = np.asarray(differences)
    mean = float(values.mean())
    half = float(stats.t.ppf(0.975, len(values) - 1) * values.std(ddof=1) / math.sqrt(len(values)))
    return {"runs": len(values), "mean": mean, "ci95": [mean - half, mean + half]}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=20)
    parser.add_argument("--runs", type=int, default=40, help="runs per motor-stall campaign")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", default="gate-power", help="where the campaigns are kept")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    root = Path(args.out)
    started = time.perf_counter()

    def run(name: str, names: list[str], overrides: dict, runs: int, seed: int) -> dict:
        return campaign(root / name, names, overrides, runs, seed, args.workers)

    def log(text: str) -> None:
        print(f"[{time.perf_counter() - started:6.0f} s] {text}", file=sys.stderr, flush=True)

    seeds = [(1000 + 2 * k, 1000 + 2 * k + 1) for k in range(args.pairs)]
    suite_alarms = []
    for a, b in seeds:
        base = run(f"suite-{a}", [DEFAULT_SUITE], {}, 8, a)
        other = run(f"suite-{b}", [DEFAULT_SUITE], {}, 8, b)
        suite_alarms.append(judged(base, other))
        log(f"default suite seeds {a}/{b}: {'ALARM' if suite_alarms[-1] else 'pass'}")

    stall_base, stall_other, reference_paired, reference_unpaired = [], [], [], []
    for a, b in seeds:
        stall_base.append(run(f"stall-{a}", [STALL], STALL_SPEED, args.runs, a))
        stall_other.append(run(f"stall-{b}", [STALL], STALL_SPEED, args.runs, b))
        reference = {**STALL_SPEED, "method": "reference"}
        reference_paired.append(run(f"stall-ref-{a}", [STALL], reference, args.runs, a))
        reference_unpaired.append(run(f"stall-ref-{b}", [STALL], reference, args.runs, b))
        log(f"motor-stall seeds {a}/{b} stored")
    stall_alarms = [judged(x, y) for x, y in zip(stall_base, stall_other, strict=True)]
    ref_paired = [judged(x, y, True) for x, y in zip(stall_base, reference_paired, strict=True)]
    ref_unpaired = [judged(x, y, True) for x, y in zip(stall_base, reference_unpaired, strict=True)]

    degradations: dict[str, Any] = {}
    for fraction in (0.6, 0.4, 0.2):
        label = f"hazard budget at the trocar {fraction:g} eps instead of 0.1 eps"
        paired_runs, unpaired_runs = [], []
        tag = f"stall-budget{fraction:g}"
        with hazard_budget(fraction):
            for a, b in seeds:
                paired_runs.append(run(f"{tag}-{a}", [STALL], STALL_SPEED, args.runs, a))
                unpaired_runs.append(run(f"{tag}-{b}", [STALL], STALL_SPEED, args.runs, b))
        log(f"degradation {label} stored")
        degradations[label] = {
            "effect_fault_estop_s": paired_effect(stall_base, paired_runs, "FAULT-ESTOP"),
            "effect_rcm_true_m": paired_effect(stall_base, paired_runs, "RCM-TRUE"),
            "power_paired": rate(
                [judged(x, y) for x, y in zip(stall_base, paired_runs, strict=True)]
            ),
            "power_unpaired": rate(
                [judged(x, y) for x, y in zip(stall_base, unpaired_runs, strict=True)]
            ),
        }

    allowed = math.floor(ALPHA * args.pairs + 1e-9)
    figures = {
        "alpha": ALPHA,
        "pairs": args.pairs,
        "false_alarms_default_suite": rate(suite_alarms),
        "false_alarms_motor_stall": rate(stall_alarms),
        "power_reference_paired": rate(ref_paired),
        "power_reference_unpaired": rate(ref_unpaired),
        "degradations": degradations,
        "runs_per_stall_campaign": args.runs,
        "wall_s": round(time.perf_counter() - started, 1),
    }
    bars = {
        "false alarms, default suite": sum(suite_alarms) <= allowed,
        "false alarms, motor-stall": sum(stall_alarms) <= allowed,
        "reference flagged, paired": figures["power_reference_paired"]["rate"] >= 0.95,
        "reference flagged, unpaired": figures["power_reference_unpaired"]["rate"] >= 0.95,
    }
    figures["bars"] = bars
    if args.json:
        print(json.dumps(figures, indent=2))
    else:
        _print(figures, allowed)
    return 0 if all(bars.values()) else 1


def _print(figures: dict[str, Any], allowed: int) -> None:
    def line(name: str, entry: dict) -> str:
        low, high = entry["ci95"]
        return (
            f"  {name:<44} {entry['flagged']:>3} of {entry['of']:<3} ({entry['rate']:.0%}, "
            f"95 % CI {low:.0%}-{high:.0%})"
        )

    print(
        f"regression gate at alpha = {figures['alpha']} family-wise, {figures['pairs']} seed "
        f"pairs, motor-stall campaigns of {figures['runs_per_stall_campaign']} runs at 9 deg/s"
    )
    print(f"false alarms on unchanged code (bar: at most {allowed}):")
    print(line("default suite (8 runs per scenario)", figures["false_alarms_default_suite"]))
    print(line("motor-stall-v1", figures["false_alarms_motor_stall"]))
    print("power against the reference method (bar: 95 %):")
    print(line("paired (same seeds)", figures["power_reference_paired"]))
    print(line("unpaired (other seeds)", figures["power_reference_unpaired"]))
    for label, entry in figures["degradations"].items():
        latency, deviation = entry["effect_fault_estop_s"], entry["effect_rcm_true_m"]
        print(f"power against a smaller degradation: {label}")
        print(
            f"  effect over {latency['runs']} paired runs: FAULT-ESTOP latency "
            f"{latency['mean'] * 1e3:+.1f} ms (95 % CI {latency['ci95'][0] * 1e3:+.1f} to "
            f"{latency['ci95'][1] * 1e3:+.1f}); worst true deviation "
            f"{deviation['mean'] * 1e6:+.1f} um (95 % CI {deviation['ci95'][0] * 1e6:+.1f} to "
            f"{deviation['ci95'][1] * 1e6:+.1f})"
        )
        print(line("paired", entry["power_paired"]))
        print(line("unpaired", entry["power_unpaired"]))
    verdict = "every bar met" if all(figures["bars"].values()) else "a bar is MISSED"
    print(f"{verdict}; {figures['wall_s']:.0f} s")


if __name__ == "__main__":
    sys.exit(main())
