"""What the regression gate can detect at a campaign's size, and how many runs it needs.

The gate (:mod:`reports.regression_gate`) calls these functions before it tests, and
``rcm-bench plan`` calls :func:`pairs_to_detect`, so the plan and the gate never disagree. Each
figure is computed with the gate's own rules and states its assumptions:

**Failures** (is a requirement broken in more runs?). The gate decides them by the *finding
rule*, which spends no alpha: in a paired comparison every run that fails a requirement its
twin of the same seed passed is a finding; in any comparison a run failing a requirement that
is no declared residual risk is one. A change that makes a fraction ``delta`` of runs fail
anew is therefore missed only when none of the ``n`` runs shows it: detection power
``1 - (1 - delta) ** n`` for independent runs (:func:`finding_power`), so 80 % power needs
``n >= log(0.2) / log(1 - delta)`` runs (:func:`runs_for_finding`: 16 for delta = 10 %, 32 for
5 %). (In a paired comparison the runs that fail anew are at least the increase of the failure
rate, so the figure is conservative there.) Only a declared residual risk compared *unpaired*
is tested statistically (its baseline fails too, on other seeds): Fisher's exact test, whose
power :func:`fisher_power` computes exactly by enumerating both binomial outcomes, with the
baseline's observed failure rate as the rate before the change.

**Values** (are the per-run worst values larger?). A rank test can only reach a level when its
smallest possible p-value is below it: ``2 ** -n`` for the exact Wilcoxon signed-rank test on
``n`` pairs, ``1 / C(n1 + n2, n1)`` for the exact Mann-Whitney test. Holm's procedure tests its
first p-value at ``alpha / m`` (``m`` the family size), the only threshold every test of the
family can count on, so attainability and power are computed at ``alpha / m``. Power against a
shift ``effect`` uses a shift model: the candidate's values are the baseline's plus
``effect``, with scatter ``spread`` (a standard deviation); the rank tests' asymptotic relative
efficiency to the t-test is at least 108/125 = 0.864 for every continuous distribution (Hodges
and Lehmann, 1956), so the power is that of a one-sided z-test with 0.864 times the runs:
``Phi(sqrt(0.864 n) * effect / spread - z(1 - alpha / m))`` paired (``spread`` the standard
deviation of the per-pair differences), ``n1 n2 / (n1 + n2)`` in place of ``n`` unpaired
(``spread`` the standard deviation of one campaign's values). A normal approximation: at a few
runs the exact test's discreteness makes it rougher, which the attainability rule bounds. With
``spread = 0`` every difference is the shift itself and the power is 1 wherever the level is
attainable. An effect of zero is detected by no finite campaign. This is the power of the test
alone: the gate flags a significant shift only when its estimate also exceeds the minimum
effect, which a true shift of exactly the minimum effect does about half the time.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable

import numpy as np
from scipy import special, stats

RANK_TEST_EFFICIENCY = 108 / 125
"""The smallest asymptotic relative efficiency of the Wilcoxon and Mann-Whitney tests to the
t-test over all continuous distributions (Hodges and Lehmann, 1956)."""
NEVER = 10**9
"""The run count returned when no finite campaign detects the effect (an effect of zero)."""
_EXACT_FISHER_LIMIT = 1500
"""Runs per side up to which Fisher's power is enumerated exactly; the arcsine normal
approximation beyond."""
MEASURES = ("failures", "values")


def _check_probability(name: str, value: float) -> None:
    if not 0.0 < value < 1.0:
        raise ValueError(f"{name} must be in (0, 1), got {value!r}")


def finding_power(effect: float, runs: int) -> float:
    """The probability that at least one of ``runs`` independent runs shows a failure that
    happens in a fraction ``effect`` of runs: ``1 - (1 - effect) ** runs``."""
    if runs <= 0 or effect <= 0.0:
        return 0.0
    return 1.0 - (1.0 - min(effect, 1.0)) ** runs


def runs_for_finding(effect: float, power: float = 0.8) -> int:
    """The fewest runs for which :func:`finding_power` reaches ``power``."""
    _check_probability("power", power)
    if effect <= 0.0:
        return NEVER
    if effect >= 1.0:
        return 1
    return max(1, math.ceil(math.log(1.0 - power) / math.log(1.0 - effect) - 1e-12))


def smallest_signed_rank_p(pairs: int) -> float:
    """The exact one-sided Wilcoxon signed-rank test's smallest p-value: every difference
    positive, ``2 ** -pairs``."""
    return 0.5**pairs if pairs > 0 else 1.0


def smallest_rank_sum_p(baseline_runs: int, candidate_runs: int) -> float:
    """The exact one-sided Mann-Whitney test's smallest p-value: complete separation,
    ``1 / C(n1 + n2, n1)``."""
    if baseline_runs <= 0 or candidate_runs <= 0:
        return 1.0
    runs = baseline_runs + candidate_runs
    log_choose = math.lgamma(runs + 1) - math.lgamma(baseline_runs + 1)
    return math.exp(-(log_choose - math.lgamma(candidate_runs + 1)))


def _z_power(effect: float, spread: float, effective_runs: float, level: float) -> float:
    if effect <= 0.0:
        return 0.0
    if spread == 0.0:
        return 1.0
    if not math.isfinite(spread):
        return 0.0
    shift = math.sqrt(RANK_TEST_EFFICIENCY * effective_runs) * effect / spread
    return float(stats.norm.cdf(shift - stats.norm.ppf(1.0 - level)))


def signed_rank_power(effect: float, spread: float, pairs: int, level: float) -> float:
    """The Wilcoxon signed-rank test's power at ``level`` against a shift ``effect`` of paired
    differences of standard deviation ``spread`` (0 where ``level`` is unattainable)."""
    if smallest_signed_rank_p(pairs) > level:
        return 0.0
    return _z_power(effect, spread, pairs, level)


def rank_sum_power(
    effect: float, spread: float, baseline_runs: int, candidate_runs: int, level: float
) -> float:
    """The Mann-Whitney test's power at ``level`` against a shift ``effect`` of values of
    standard deviation ``spread`` (0 where ``level`` is unattainable)."""
    if smallest_rank_sum_p(baseline_runs, candidate_runs) > level:
        return 0.0
    harmonic = baseline_runs * candidate_runs / (baseline_runs + candidate_runs)
    return _z_power(effect, spread, harmonic, level)


def fisher_power(
    baseline_rate: float, effect: float, baseline_runs: int, candidate_runs: int, level: float
) -> float:
    """The one-sided Fisher exact test's power at ``level`` when the failure rate rises from
    ``baseline_rate`` by ``effect``: the probability, over both binomial outcomes, that the
    test's p-value is at most ``level`` (exact up to 1,500 runs a side)."""
    if effect <= 0.0 or baseline_runs <= 0 or candidate_runs <= 0:
        return 0.0
    before = min(max(baseline_rate, 0.0), 1.0)
    after = min(before + effect, 1.0)
    if max(baseline_runs, candidate_runs) > _EXACT_FISHER_LIMIT:
        h = 2 * math.asin(math.sqrt(after)) - 2 * math.asin(math.sqrt(before))
        harmonic = baseline_runs * candidate_runs / (baseline_runs + candidate_runs)
        return float(stats.norm.cdf(h * math.sqrt(harmonic) - stats.norm.ppf(1.0 - level)))
    k_before = np.arange(baseline_runs + 1)[:, None]
    k_after = np.arange(candidate_runs + 1)[None, :]
    total = k_before + k_after
    p_values = _fisher_tails(baseline_runs, candidate_runs)[k_after, total]
    rejected = (p_values <= level) & (total > 0)
    weight = stats.binom.pmf(k_before, baseline_runs, before) * stats.binom.pmf(
        k_after, candidate_runs, after
    )
    return float(np.sum(weight * rejected))


@functools.lru_cache(maxsize=32)
def _fisher_tails(baseline_runs: int, candidate_runs: int) -> np.ndarray:
    """The one-sided Fisher p-values P(X >= k) for every k (rows) and total of failures K
    (columns), X hypergeometric: ``candidate_runs`` drawn from both campaigns' runs, ``K`` of
    them failed. From log binomial coefficients; scipy's hypergeom.sf gives the same, slowly."""
    runs = baseline_runs + candidate_runs
    k = np.arange(candidate_runs + 1)[:, None]
    total = np.arange(runs + 1)[None, :]

    def log_choose(n: np.ndarray, r: np.ndarray) -> np.ndarray:
        return special.gammaln(n + 1) - special.gammaln(r + 1) - special.gammaln(n - r + 1)

    possible = (k <= total) & (candidate_runs - k <= runs - total)
    with np.errstate(invalid="ignore"):
        log_pmf = (
            log_choose(total, np.minimum(k, total))
            + log_choose(runs - total, np.clip(candidate_runs - k, 0, None))
            - log_choose(np.asarray(runs), np.asarray(candidate_runs))
        )
    pmf = np.where(possible, np.exp(np.where(possible, log_pmf, 0.0)), 0.0)
    tails = np.minimum(np.cumsum(pmf[::-1], axis=0)[::-1], 1.0)
    tails.flags.writeable = False
    return tails


def _smallest(predicate: Callable[[int], bool], start: int = 1) -> int:
    """The smallest n >= start for which ``predicate(n)`` holds, assuming it stays true once
    true (doubling, then bisection); :data:`NEVER` when it holds nowhere below it."""
    low, high = start, start
    while not predicate(high):
        low, high = high + 1, high * 2
        if high >= NEVER:
            return NEVER
    while low < high:
        middle = (low + high) // 2
        if predicate(middle):
            high = middle
        else:
            low = middle + 1
    return high


def _validate(measure: str, alpha: float, power: float, family_size: int) -> None:
    if measure not in MEASURES:
        raise ValueError(f"measure must be one of {', '.join(MEASURES)}, got {measure!r}")
    _check_probability("alpha", alpha)
    _check_probability("power", power)
    if family_size < 1:
        raise ValueError(f"family_size must be at least 1, got {family_size!r}")


@functools.lru_cache(maxsize=4096)
def pairs_to_detect(
    effect: float,
    *,
    measure: str = "failures",
    alpha: float = 0.05,
    power: float = 0.8,
    family_size: int = 1,
    spread: float | None = None,
) -> int:
    """The number of paired runs (same seeds on both sides) the gate needs to detect an effect
    of ``effect`` with probability ``power``, by the gate's own rules.

    ``measure="failures"``: ``effect`` is an increase of the failure rate as a fraction of
    runs (0.1: one run in ten newly fails). The gate decides paired failures by the finding
    rule (a run that fails where its twin passed fails the gate), so the answer is
    :func:`runs_for_finding` and does not depend on ``alpha`` or ``family_size``.

    ``measure="values"``: ``effect`` is a shift of the per-run worst value in the unit of
    ``spread``, the standard deviation of the paired differences (``spread=1`` reads
    ``effect`` in standard deviations; ``spread=0``, no scatter, gives the fewest pairs at
    which the exact Wilcoxon test can reach Holm's strictest threshold ``alpha /
    family_size`` at all). The answer is the smallest ``n`` with ``2 ** -n <= alpha /
    family_size`` and ``Phi(sqrt(0.864 n) effect / spread - z(1 - alpha / family_size)) >=
    power`` (the module docstring gives the model and its assumptions).

    An effect of zero is detected by no finite campaign: :data:`NEVER` is returned.
    """
    _validate(measure, alpha, power, family_size)
    if measure == "failures":
        return runs_for_finding(effect, power)
    if spread is None or not spread >= 0.0:
        raise ValueError(f"spread must be a standard deviation >= 0 for values, got {spread!r}")
    if effect <= 0.0:
        return NEVER
    level = alpha / family_size
    return _smallest(lambda n: signed_rank_power(effect, spread, n, level) >= power)


@functools.lru_cache(maxsize=4096)
def runs_per_side_to_detect(
    effect: float,
    *,
    measure: str = "failures",
    alpha: float = 0.05,
    power: float = 0.8,
    family_size: int = 1,
    spread: float | None = None,
    residual_risk: bool = False,
    baseline_rate: float = 0.0,
) -> int:
    """The runs each campaign needs in an *unpaired* comparison (no shared seeds), by the
    gate's rules: failures of a requirement that is no declared residual risk by the finding
    rule (:func:`runs_for_finding`); of a residual risk by Fisher's exact test at ``alpha /
    family_size`` from ``baseline_rate``; values by the Mann-Whitney test, ``spread`` the
    standard deviation of one campaign's values."""
    _validate(measure, alpha, power, family_size)
    level = alpha / family_size
    if measure == "failures":
        if not residual_risk:
            return runs_for_finding(effect, power)
        if effect <= 0.0:
            return NEVER
        return _smallest(lambda n: fisher_power(baseline_rate, effect, n, n, level) >= power)
    if spread is None or not spread >= 0.0:
        raise ValueError(f"spread must be a standard deviation >= 0 for values, got {spread!r}")
    if effect <= 0.0:
        return NEVER
    return _smallest(lambda n: rank_sum_power(effect, spread, n, n, level) >= power)


def runs_to_show_non_inferiority(
    margin: float,
    *,
    measure: str = "failures",
    paired: bool = True,
    alpha: float = 0.05,
    power: float = 0.8,
    spread: float | None = None,
) -> int:
    """The runs (pairs, or runs a side unpaired) with which a candidate that changed nothing
    is shown non-inferior within ``margin`` with probability ``power``: failures, the fewest
    runs in which no failure at all shows a new-failure rate below ``margin`` at ``alpha``
    (``(1 - margin) ** n <= alpha``; an unchanged candidate shows none, so this is certain);
    values, the rank test of the differences against ``margin`` (same shift model as
    :func:`pairs_to_detect`, at ``alpha`` itself: every test of a non-inferiority claim must
    pass, an intersection-union test, so none is corrected for multiplicity)."""
    _validate(measure, alpha, power, 1)
    if margin <= 0.0:
        return NEVER
    if measure == "failures":
        if margin >= 1.0:
            return 1
        return max(1, math.ceil(math.log(alpha) / math.log(1.0 - margin) - 1e-12))
    if spread is None or not spread >= 0.0:
        raise ValueError(f"spread must be a standard deviation >= 0 for values, got {spread!r}")
    if paired:
        return _smallest(lambda n: signed_rank_power(margin, spread, n, alpha) >= power)
    return _smallest(lambda n: rank_sum_power(margin, spread, n, n, alpha) >= power)
