"""Small exact statistics for reports: the Clopper-Pearson bound on a failure probability."""

from __future__ import annotations

import math


def _binomial_cdf(k: int, n: int, p: float) -> float:
    """P(X <= k) for X ~ Binomial(n, p), summed in log space (exact enough for n in the
    thousands)."""
    if p <= 0.0:
        return 1.0
    if p >= 1.0:
        return 1.0 if k >= n else 0.0
    log_p, log_q = math.log(p), math.log1p(-p)
    total = 0.0
    for i in range(k + 1):
        log_term = (
            math.lgamma(n + 1)
            - math.lgamma(i + 1)
            - math.lgamma(n - i + 1)
            + i * log_p
            + (n - i) * log_q
        )
        total += math.exp(log_term)
    return min(1.0, total)


def clopper_pearson_upper(failures: int, runs: int, confidence: float = 0.95) -> float:
    """The one-sided Clopper-Pearson upper confidence bound for a probability seen ``failures``
    times in ``runs``: the p with P(X <= failures | p) = 1 - confidence. Zero failures in N
    runs gives about 3 / N at 95 % (the rule of three)."""
    if runs <= 0:
        return 1.0
    if failures >= runs:
        return 1.0
    target = 1.0 - confidence
    low, high = failures / runs, 1.0
    for _ in range(100):  # bisection: the CDF falls as p grows
        middle = 0.5 * (low + high)
        if _binomial_cdf(failures, runs, middle) > target:
            low = middle
        else:
            high = middle
    return high
