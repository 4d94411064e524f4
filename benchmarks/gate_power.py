"""The regression gate's false-alarm rate on unchanged code and its power against real changes.

Measured, not assumed (``rcm-bench compare`` at its defaults: alpha = 0.05 family-wise, minimum
effect 1 % of a requirement's limit, 10 % of runs for failures, 80 % power required). Each
comparison has one of three verdicts: regression (exit 1; a "flag"), inconclusive (exit 4: too
few runs to detect the minimum effect, neither a pass nor a flag) and pass (exit 0); every
family reports all three. The same comparisons are also judged with ``--non-inferiority 1%``
(pass only where shown not worse by 1 % of the limit, 10 % of runs for failures), whose
false rejections on unchanged code (any verdict but pass) and false acceptances of a worse
candidate (a pass) are counted likewise.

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

Bars (issue 12, issue 22): at most alpha x pairs false alarms (regressions) in each family of
unchanged code (1 of 20); the reference method flagged in at least 95 % of the 40-run
motor-stall comparisons, paired and unpaired; non-inferiority shown for the reference method,
or for a degradation larger than its margin, in at most alpha x pairs comparisons (a false
acceptance). Exit 1 when a bar is missed.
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
from reports.regression_gate import PASS, REGRESSION, GateSettings, campaign_sample, compare

ALPHA = 0.05
MARGIN = 0.01
"""The non-inferiority margin measured: 1 % of each requirement's limit (10 um of eps)."""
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


def judged(
    baseline: dict, candidate: dict, allow_different: bool = False, margin: float | None = None
) -> str:
    """The gate's verdict on the candidate: pass, regression or inconclusive."""
    settings = GateSettings(alpha=ALPHA, allow_different=allow_different, non_inferiority=margin)
    return compare(baseline, candidate, settings).verdict


def rate(verdicts: list[str], counted: str = REGRESSION) -> dict[str, Any]:
    """How many of ``verdicts`` are ``counted``, with the exact 95 % interval, and all three
    verdicts' counts."""
    hits = sum(v == counted for v in verdicts)
    interval = stats.binomtest(hits, len(verdicts)).proportion_ci(0.95, method="exact")
    return {
        "counted": counted,
        "flagged": hits,
        "of": len(verdicts),
        "rate": hits / len(verdicts),
        "ci95": [round(interval.low, 3), round(interval.high, 3)],
        "verdicts": {v: verdicts.count(v) for v in ("pass", "regression", "inconclusive")},
    }


def both(baseline: dict, candidate: dict, allow_different: bool = False) -> tuple[str, str]:
    """The verdicts of the gate and of the non-inferiority gate."""
    return (
        judged(baseline, candidate, allow_different),
        judged(baseline, candidate, allow_different, MARGIN),
    )


def paired_effect(baselines: list[dict], candidates: list[dict], requirement: str) -> dict:
    """The mean per-run difference of a requirement's worst value over all paired runs, with
    its 95 % t interval; runs where it did not apply on either side left out."""
    differences = []
    for before, after in zip(baselines, candidates, strict=True):
        b, a = before["scenarios"][STALL]["runs"], after["scenarios"][STALL]["runs"]
        both = b.applicable(requirement) & a.applicable(requirement)
        worst_b, worst_a = b.requirements[requirement].worst, a.requirements[requirement].worst
        both &= ~np.isnan(worst_b) & ~np.isnan(worst_a)
        differences.append(worst_a[both] - worst_b[both])
    values = np.concatenate(differences)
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
    suite_alarms, suite_within = [], []
    for a, b in seeds:
        base = run(f"suite-{a}", [DEFAULT_SUITE], {}, 8, a)
        other = run(f"suite-{b}", [DEFAULT_SUITE], {}, 8, b)
        verdict, within = both(base, other)
        suite_alarms.append(verdict)
        suite_within.append(within)
        log(f"default suite seeds {a}/{b}: {verdict}, non-inferiority {within}")

    stall_base, stall_other, reference_paired, reference_unpaired = [], [], [], []
    for a, b in seeds:
        stall_base.append(run(f"stall-{a}", [STALL], STALL_SPEED, args.runs, a))
        stall_other.append(run(f"stall-{b}", [STALL], STALL_SPEED, args.runs, b))
        reference = {**STALL_SPEED, "method": "reference"}
        reference_paired.append(run(f"stall-ref-{a}", [STALL], reference, args.runs, a))
        reference_unpaired.append(run(f"stall-ref-{b}", [STALL], reference, args.runs, b))
        log(f"motor-stall seeds {a}/{b} stored")
    stall = [both(x, y) for x, y in zip(stall_base, stall_other, strict=True)]
    ref_paired = [both(x, y, True) for x, y in zip(stall_base, reference_paired, strict=True)]
    ref_unpaired = [both(x, y, True) for x, y in zip(stall_base, reference_unpaired, strict=True)]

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
        paired_verdicts = [both(x, y) for x, y in zip(stall_base, paired_runs, strict=True)]
        unpaired_verdicts = [both(x, y) for x, y in zip(stall_base, unpaired_runs, strict=True)]
        deviation = paired_effect(stall_base, paired_runs, "RCM-TRUE")
        degradations[label] = {
            "effect_fault_estop_s": paired_effect(stall_base, paired_runs, "FAULT-ESTOP"),
            "effect_rcm_true_m": deviation,
            "beyond_margin": deviation["ci95"][0] > MARGIN * 1e-3,
            "power_paired": rate([v for v, _ in paired_verdicts]),
            "power_unpaired": rate([v for v, _ in unpaired_verdicts]),
            "within_paired": rate([w for _, w in paired_verdicts], PASS),
            "within_unpaired": rate([w for _, w in unpaired_verdicts], PASS),
        }

    allowed = math.floor(ALPHA * args.pairs + 1e-9)
    figures = {
        "alpha": ALPHA,
        "pairs": args.pairs,
        "margin": MARGIN,
        "false_alarms_default_suite": rate(suite_alarms),
        "false_alarms_motor_stall": rate([v for v, _ in stall]),
        "power_reference_paired": rate([v for v, _ in ref_paired]),
        "power_reference_unpaired": rate([v for v, _ in ref_unpaired]),
        "within_default_suite": rate(suite_within, PASS),
        "within_motor_stall": rate([w for _, w in stall], PASS),
        "within_reference_paired": rate([w for _, w in ref_paired], PASS),
        "within_reference_unpaired": rate([w for _, w in ref_unpaired], PASS),
        "degradations": degradations,
        "runs_per_stall_campaign": args.runs,
        "wall_s": round(time.perf_counter() - started, 1),
    }
    false_acceptances = [
        figures["within_reference_paired"]["flagged"],
        figures["within_reference_unpaired"]["flagged"],
    ] + [
        entry[key]["flagged"]
        for entry in degradations.values()
        if entry["beyond_margin"]
        for key in ("within_paired", "within_unpaired")
    ]
    bars = {
        "false alarms, default suite": figures["false_alarms_default_suite"]["flagged"] <= allowed,
        "false alarms, motor-stall": figures["false_alarms_motor_stall"]["flagged"] <= allowed,
        "non-inferiority never accepts a worse candidate": max(false_acceptances) <= allowed,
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
        counts = entry["verdicts"]
        return (
            f"  {name:<44} {entry['flagged']:>3} of {entry['of']:<3} {entry['counted']} "
            f"({entry['rate']:.0%}, 95 % CI {low:.0%}-{high:.0%}); verdicts: "
            f"{counts['regression']} regression, {counts['inconclusive']} inconclusive, "
            f"{counts['pass']} pass"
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
    print(
        f"non-inferiority within {figures['margin']:.0%} of the limit (a pass is shown within; on "
        "unchanged code anything else is a false rejection, on the reference a pass is a false "
        f"acceptance, bar: at most {allowed}):"
    )
    print(line("unchanged, default suite", figures["within_default_suite"]))
    print(line("unchanged, motor-stall-v1", figures["within_motor_stall"]))
    print(line("reference, paired", figures["within_reference_paired"]))
    print(line("reference, unpaired", figures["within_reference_unpaired"]))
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
        beyond = "beyond" if entry["beyond_margin"] else "not shown beyond"
        print(f"  non-inferiority ({beyond} the margin by its 95 % CI):")
        print(line("paired", entry["within_paired"]))
        print(line("unpaired", entry["within_unpaired"]))
    verdict = "every bar met" if all(figures["bars"].values()) else "a bar is MISSED"
    print(f"{verdict}; {figures['wall_s']:.0f} s")


if __name__ == "__main__":
    sys.exit(main())
