"""What the gate can detect at a size, and the runs it needs: against figures computed by hand
and, for the approximations, against the exact tests simulated; and the gate and the plan
agree."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from reports.gate_sizing import (
    NEVER,
    finding_power,
    fisher_power,
    pairs_to_detect,
    runs_for_finding,
    runs_per_side_to_detect,
    runs_to_show_non_inferiority,
    signed_rank_power,
    smallest_rank_sum_p,
    smallest_signed_rank_p,
)
from reports.regression_gate import SCHEMA, compare


def test_the_finding_rule_needs_sixteen_runs_for_a_tenth_and_thirty_two_for_a_twentieth() -> None:
    # 0.9 ** 15 = 0.206 > 0.2 >= 0.9 ** 16 = 0.185; 0.95 ** 31 = 0.204, 0.95 ** 32 = 0.194.
    assert pairs_to_detect(0.1) == 16 and pairs_to_detect(0.05) == 32
    assert finding_power(0.1, 20) == pytest.approx(1 - 0.9**20)
    # Findings spend no alpha: the family and alpha do not change the count.
    assert pairs_to_detect(0.1, alpha=0.001, family_size=50) == 16
    assert runs_for_finding(1.0) == 1


def test_a_zero_effect_is_detected_by_no_finite_campaign() -> None:
    assert pairs_to_detect(0.0) == NEVER
    assert pairs_to_detect(0.0, measure="values", spread=1.0) == NEVER


def test_the_signed_rank_test_reaches_holms_strictest_threshold_only_from_its_smallest_p() -> None:
    # No scatter: only attainability counts. 2 ** -5 = 0.031 <= 0.05 < 2 ** -4; with 18 tests
    # alpha / 18 = 0.00278: 2 ** -9 = 0.00195 reaches it, 2 ** -8 = 0.0039 does not.
    assert smallest_signed_rank_p(4) == 1 / 16
    assert pairs_to_detect(1.0, measure="values", spread=0.0) == 5
    assert pairs_to_detect(1.0, measure="values", spread=0.0, family_size=18) == 9
    assert signed_rank_power(1.0, 0.0, 4, 0.05) == 0.0


def test_the_values_power_is_the_z_test_at_the_rank_tests_least_efficiency() -> None:
    # One standard deviation, alpha 0.05, 80 %: n >= (1.6449 + 0.8416) ** 2 / 0.864 = 7.16.
    assert pairs_to_detect(1.0, measure="values", spread=1.0) == 8
    assert signed_rank_power(1.0, 1.0, 7, 0.05) == pytest.approx(
        stats.norm.cdf(math.sqrt(0.864 * 7) - stats.norm.ppf(0.95))
    )
    # The same shift in micrometres with a 2 um scatter is half a standard deviation.
    assert pairs_to_detect(1e-6, measure="values", spread=2e-6) == pairs_to_detect(
        0.5, measure="values", spread=1.0
    )


def test_the_stated_signed_rank_power_is_no_more_than_the_exact_tests_simulated() -> None:
    """Normal differences, 20 pairs, a shift of 0.6 standard deviations at 0.05: the stated
    power (0.80) must not exceed the simulated power of the exact test (about 0.84)."""
    rng = np.random.default_rng(np.random.SeedSequence(22))
    trials = 1500
    hits = sum(
        stats.wilcoxon(rng.normal(0.6, 1.0, 20), alternative="greater").pvalue <= 0.05
        for _ in range(trials)
    )
    stated = signed_rank_power(0.6, 1.0, 20, 0.05)
    assert stated <= hits / trials + 3 * math.sqrt(0.25 / trials)


def test_fisher_power_is_the_sum_over_both_binomial_outcomes() -> None:
    """Against a direct enumeration with scipy's Fisher test."""
    n0, n1, p0, delta, level = 6, 8, 0.1, 0.4, 0.05
    expected = sum(
        stats.binom.pmf(k0, n0, p0) * stats.binom.pmf(k1, n1, p0 + delta)
        for k0 in range(n0 + 1)
        for k1 in range(n1 + 1)
        if (k0 + k1) > 0
        and stats.fisher_exact([[k1, n1 - k1], [k0, n0 - k0]], alternative="greater").pvalue
        <= level
    )
    assert fisher_power(p0, delta, n0, n1, level) == pytest.approx(expected, rel=1e-9)
    # Every candidate run failing, none of the baseline's: p = 1 / C(2n, n), 1/20 at n = 3.
    assert fisher_power(0.0, 1.0, 3, 3, 0.05) == pytest.approx(1.0)
    assert fisher_power(0.0, 1.0, 2, 2, 0.05) == 0.0
    assert smallest_rank_sum_p(5, 5) == pytest.approx(1 / math.comb(10, 5))


def test_unpaired_residual_risks_need_far_more_runs_than_the_finding_rule() -> None:
    fisher = runs_per_side_to_detect(0.1, residual_risk=True, baseline_rate=0.1)
    assert fisher > 100 > runs_per_side_to_detect(0.1)
    assert fisher_power(0.1, 0.1, fisher, fisher, 0.05) >= 0.8
    assert fisher_power(0.1, 0.1, fisher - 1, fisher - 1, 0.05) < 0.8 + 0.02


def test_non_inferiority_of_failures_needs_no_failure_in_twenty_nine_runs() -> None:
    # 0.9 ** 28 = 0.052 > 0.05 >= 0.9 ** 29 = 0.047.
    assert runs_to_show_non_inferiority(0.1) == 29
    assert runs_to_show_non_inferiority(0.01, measure="values", spread=0.0) == 5


@pytest.mark.parametrize(
    ("arguments", "field"),
    [
        ({"measure": "latency"}, "measure"),
        ({"alpha": 0.0}, "alpha"),
        ({"power": 1.0}, "power"),
        ({"family_size": 0}, "family_size"),
        ({"measure": "values"}, "spread"),
    ],
)
def test_bad_arguments_name_the_argument(arguments: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        pairs_to_detect(0.1, **arguments)


def test_the_gate_names_the_runs_the_plan_computes() -> None:
    """The gate sizes its checks with these functions: four identical pairs of one scenario and
    one requirement need what pairs_to_detect says, for each measure."""
    runs = [
        {
            "index": i,
            "seed": i,
            "worst_true_deviation_m": 1e-4,
            "verdicts": {"RCM-TRUE": {"applicable": True, "passed": True, "worst": 1e-4}},
        }
        for i in range(4)
    ]
    sample = {
        "schema": SCHEMA,
        "campaign": {"seed": 0},
        "configuration": {"scenarios": ["s"], "overrides": {}, "robot": {}},
        "scenarios": {"s": {"runs": runs, "limits": {"RCM-TRUE": 1e-3}, "residual_risks": []}},
    }
    checks = {c.measure: c for c in compare(sample, sample).checks}
    assert checks["failures"].runs_needed == pairs_to_detect(0.1)
    assert checks["values"].runs_needed == pairs_to_detect(
        1e-5, measure="values", family_size=1, spread=0.0
    )
