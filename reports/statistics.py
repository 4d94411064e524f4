"""The statistics reports and the regression gate use, each with the assumptions it needs.

All of them come from scipy: the Clopper-Pearson bound from the beta distribution, the tests from
``scipy.stats``. Every function here takes the samples of *independent runs of one
configuration*; a comparison says whether it is paired (common random numbers: run i of both
campaigns shares its seed) or not.

* :func:`clopper_pearson_upper`, :func:`clopper_pearson_lower`: one-sided exact bounds on a
  probability seen k times in n independent runs (the runs' outcomes independent with one
  probability: what a campaign's runs of one scenario are, each with its own seed);
  :func:`clopper_pearson_interval` the two-sided exact interval; :func:`runs_to_show` how many
  runs with at most k failures show a probability below a target.
* :func:`failures_increased`: is the candidate's failure probability larger? Paired: the exact
  McNemar test (a one-sided binomial test on the discordant pairs: under no change a pair that
  now fails and one that now passes are equally likely). Unpaired: Fisher's exact test,
  one-sided.
* :func:`values_increased`: are the candidate's per-run worst values larger? Paired: the
  Wilcoxon signed-rank test on the per-run differences (assumes the differences of a change
  that does nothing are symmetric about zero). Unpaired: the Mann-Whitney U test, one-sided
  (assumes the runs of each campaign are independent and identically distributed). The effect
  is the median difference (paired) or the Hodges-Lehmann shift, the median of all
  candidate-minus-baseline differences (unpaired).
* :func:`values_within` (non-inferiority): are the candidate's values shown *less* than the
  baseline's plus a margin? The same rank tests on the candidate's values minus the margin,
  one-sided the other way (H0: the shift is at least the margin).
* :func:`no_new_failures_p` and :func:`failure_rate_difference_upper` (non-inferiority of
  failures): the exact probability of seeing no new failure in n runs if a fraction ``margin``
  failed anew, and a Bonferroni pair of Clopper-Pearson bounds on a rate difference.
* :func:`holm`: the Holm-Bonferroni step-down procedure, which keeps the family-wise error
  rate at alpha across any number of tests, whatever their dependence.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats


def clopper_pearson_upper(failures: int, runs: int, confidence: float = 0.95) -> float:
    """The one-sided Clopper-Pearson upper confidence bound for a probability seen ``failures``
    times in ``runs`` independent runs: the beta distribution's ``confidence`` quantile with
    parameters (failures + 1, runs - failures). Zero failures in N runs gives about 3 / N at
    95 % (the rule of three)."""
    if runs <= 0 or failures >= runs:
        return 1.0
    return float(stats.beta.ppf(confidence, failures + 1, runs - failures))


def clopper_pearson_lower(failures: int, runs: int, confidence: float = 0.95) -> float:
    """The one-sided Clopper-Pearson lower confidence bound: the beta distribution's
    ``1 - confidence`` quantile with parameters (failures, runs - failures + 1); 0 with no
    failure."""
    if runs <= 0 or failures <= 0:
        return 0.0
    return float(stats.beta.ppf(1.0 - confidence, failures, runs - failures + 1))


def clopper_pearson_interval(
    failures: int, runs: int, confidence: float = 0.95
) -> tuple[float, float]:
    """The two-sided exact (Clopper-Pearson) interval at ``confidence``: each end the one-sided
    bound at (1 + confidence) / 2, so that it covers the probability at least ``confidence`` of
    the time whatever the probability is."""
    one_sided = 0.5 * (1.0 + confidence)
    return (
        clopper_pearson_lower(failures, runs, one_sided),
        clopper_pearson_upper(failures, runs, one_sided),
    )


def runs_to_show(target: float, confidence: float = 0.95, failures: int = 0) -> int:
    """The fewest independent runs with ``failures`` failures among them whose one-sided
    Clopper-Pearson upper bound at ``confidence`` is at or below ``target``: with no failure
    ln(1 - confidence) / ln(1 - target) rounded up (2,995 for 1e-3 at 95 %)."""
    if not 0.0 < target < 1.0:
        raise ValueError(f"target must be in (0, 1), got {target!r}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    if failures < 0:
        raise ValueError(f"failures must be at least 0, got {failures!r}")

    def shows(runs: int) -> bool:
        return clopper_pearson_upper(failures, runs, confidence) <= target

    low = failures  # never shows: the bound is 1 until a run has passed
    high = max(failures + 1, math.ceil(math.log1p(-confidence) / math.log1p(-target)))
    while not shows(high):
        low, high = high, 2 * high
    while high - low > 1:  # the bound falls as runs grow: bisect for the first that shows
        middle = (low + high) // 2
        low, high = (low, middle) if shows(middle) else (middle, high)
    return high


def no_new_failures_p(runs: int, margin: float) -> float:
    """The p-value of "a fraction ``margin`` or more of runs fails anew" when none of ``runs``
    independent runs did: ``(1 - margin) ** runs``, exact."""
    return (1.0 - min(max(margin, 0.0), 1.0)) ** runs if runs > 0 else 1.0


def failure_rate_difference_upper(
    failed_before: int, runs_before: int, failed_after: int, runs_after: int, alpha: float
) -> float:
    """An upper confidence bound, at level 1 - alpha, on the candidate's failure rate minus the
    baseline's from independent samples: the candidate's Clopper-Pearson upper bound at
    1 - alpha/2 minus the baseline's lower bound at 1 - alpha/2 (Bonferroni: each misses with
    probability at most alpha/2). Exact and conservative."""
    return clopper_pearson_upper(failed_after, runs_after, 1.0 - alpha / 2) - (
        clopper_pearson_lower(failed_before, runs_before, 1.0 - alpha / 2)
    )


@dataclass(frozen=True, slots=True)
class TestResult:
    test: str
    """The test's name as a report prints it."""
    statistic: float
    p_value: float
    """One-sided: small when the candidate is worse."""
    effect: float
    """Candidate minus baseline: the failure-rate difference, or the value shift."""
    samples: str
    """What was compared, e.g. ``40 pairs`` or ``40 vs 40 runs``."""


def failures_increased(
    baseline: Sequence[bool], candidate: Sequence[bool], paired: bool
) -> TestResult:
    """One-sided exact test that the candidate fails more often (True = failed)."""
    before, after = np.asarray(baseline, dtype=bool), np.asarray(candidate, dtype=bool)
    effect = float(after.mean() - before.mean()) if len(after) and len(before) else 0.0
    if paired:
        if len(before) != len(after):
            raise ValueError("a paired comparison needs as many runs on both sides")
        now_failing = int(np.sum(after & ~before))
        now_passing = int(np.sum(before & ~after))
        discordant = now_failing + now_passing
        p_value = (
            1.0
            if discordant == 0
            else float(stats.binomtest(now_failing, discordant, 0.5, alternative="greater").pvalue)
        )
        return TestResult(
            "exact McNemar", float(now_failing), p_value, effect, f"{len(after)} pairs"
        )
    table = [
        [int(after.sum()), int((~after).sum())],
        [int(before.sum()), int((~before).sum())],
    ]
    if table[0][0] + table[1][0] == 0:  # no failure on either side: nothing to test
        p_value, statistic = 1.0, float("nan")
    else:
        result = stats.fisher_exact(table, alternative="greater")
        statistic, p_value = float(result.statistic), float(result.pvalue)
    return TestResult(
        "Fisher exact", statistic, p_value, effect, f"{len(after)} vs {len(before)} runs"
    )


def paired_differences(before: np.ndarray, after: np.ndarray) -> np.ndarray:
    """Candidate minus baseline, run by run; two infinities of one sign (a failure without bound
    on both sides) are a tie, 0."""
    if len(before) != len(after):
        raise ValueError("a paired comparison needs as many runs on both sides")
    both_infinite = np.isinf(before) & np.isinf(after) & (np.sign(before) == np.sign(after))
    with np.errstate(invalid="ignore"):
        return np.where(both_infinite, 0.0, after - before)


def values_increased(
    baseline: Sequence[float], candidate: Sequence[float], paired: bool
) -> TestResult:
    """One-sided rank test that the candidate's values are larger. ``inf`` (a failure without
    bound, such as a fault never detected) ranks above every finite value."""
    before, after = np.asarray(baseline, dtype=float), np.asarray(candidate, dtype=float)
    if paired:
        differences = paired_differences(before, after)
        effect = float(np.median(differences)) if len(differences) else 0.0
        nonzero = differences[differences != 0.0]
        if len(nonzero) == 0:
            return TestResult("Wilcoxon signed-rank", 0.0, 1.0, effect, f"{len(after)} pairs")
        # Ranks need finite numbers: an infinite difference becomes the largest of all.
        finite = np.abs(nonzero[np.isfinite(nonzero)])
        top = (finite.max() if len(finite) else 1.0) * 2.0 + 1.0
        ranked = np.where(np.isfinite(nonzero), nonzero, np.sign(nonzero) * top)
        result = stats.wilcoxon(ranked, alternative="greater")
        return TestResult(
            "Wilcoxon signed-rank",
            float(result.statistic),
            float(result.pvalue),
            effect,
            f"{len(after)} pairs",
        )
    samples = f"{len(after)} vs {len(before)} runs"
    if len(before) == 0 or len(after) == 0:
        return TestResult("Mann-Whitney U", float("nan"), 1.0, 0.0, samples)
    with np.errstate(invalid="ignore"):
        shifts = np.subtract.outer(after, before)
    shifts = np.where(np.isnan(shifts), 0.0, shifts)  # inf - inf: a tie
    effect = float(np.median(shifts))
    pooled = np.concatenate([before, after])
    if np.all(pooled == pooled[0]):
        return TestResult("Mann-Whitney U", float("nan"), 1.0, effect, samples)
    finite = pooled[np.isfinite(pooled)]
    top = (np.abs(finite).max() if len(finite) else 1.0) * 2.0 + 1.0
    before_ranked = np.where(np.isfinite(before), before, np.sign(before) * top)
    after_ranked = np.where(np.isfinite(after), after, np.sign(after) * top)
    result = stats.mannwhitneyu(after_ranked, before_ranked, alternative="greater")
    return TestResult(
        "Mann-Whitney U", float(result.statistic), float(result.pvalue), effect, samples
    )


def _ranked(values: np.ndarray) -> np.ndarray:
    """Infinite entries replaced by a finite number beyond every finite one, sign kept."""
    finite = values[np.isfinite(values)]
    top = (np.abs(finite).max() if len(finite) else 1.0) * 2.0 + 1.0
    return np.where(np.isfinite(values), values, np.sign(values) * top)


def values_within(
    baseline: Sequence[float], candidate: Sequence[float], paired: bool, margin: float
) -> TestResult:
    """One-sided rank test of non-inferiority: H0 the candidate's values exceed the baseline's
    by ``margin`` or more, rejected (small p) when they are shown to exceed them by less.
    Paired: Wilcoxon signed-rank on the differences minus ``margin`` (assumes them symmetric
    about their median); unpaired: Mann-Whitney U of the candidate's values minus ``margin``
    against the baseline's (independent runs, a shift model). The effect is the estimated
    shift, as in :func:`values_increased`."""
    before, after = np.asarray(baseline, dtype=float), np.asarray(candidate, dtype=float)
    if paired:
        differences = paired_differences(before, after)
        effect = float(np.median(differences)) if len(differences) else 0.0
        excess = differences - margin
        nonzero = excess[excess != 0.0]
        samples = f"{len(after)} pairs"
        if len(nonzero) == 0:
            return TestResult("Wilcoxon signed-rank", 0.0, 1.0, effect, samples)
        result = stats.wilcoxon(_ranked(nonzero), alternative="less")
        return TestResult(
            "Wilcoxon signed-rank", float(result.statistic), float(result.pvalue), effect, samples
        )
    samples = f"{len(after)} vs {len(before)} runs"
    if len(before) == 0 or len(after) == 0:
        return TestResult("Mann-Whitney U", float("nan"), 1.0, 0.0, samples)
    with np.errstate(invalid="ignore"):
        shifts = np.subtract.outer(after, before)
    effect = float(np.median(np.where(np.isnan(shifts), 0.0, shifts)))
    lowered = after - margin
    pooled = _ranked(np.concatenate([before, lowered]))
    if np.all(pooled == pooled[0]):
        return TestResult("Mann-Whitney U", float("nan"), 1.0, effect, samples)
    result = stats.mannwhitneyu(pooled[len(before) :], pooled[: len(before)], alternative="less")
    return TestResult(
        "Mann-Whitney U", float(result.statistic), float(result.pvalue), effect, samples
    )


def holm(p_values: Sequence[float], alpha: float) -> list[bool]:
    """Which of ``p_values`` are rejected by Holm's step-down procedure at family-wise level
    ``alpha``: the i-th smallest is compared with alpha / (m - i) until one is not below it."""
    order = np.argsort(np.asarray(p_values, dtype=float), kind="stable")
    rejected = [False] * len(p_values)
    m = len(p_values)
    for rank, index in enumerate(order):
        if p_values[index] > alpha / (m - rank):
            break
        rejected[int(index)] = True
    return rejected
