"""Rare-event estimation, the mathematics: cross-entropy importance sampling and subset
simulation over a space of fault values, with no simulator in sight.

Both estimators are generators in ask/tell style: each yields a :class:`Batch` of input points
(columns: one array per input, applied values as a run takes them) and is sent back the
batch's margins (the requirement's limit minus its worst value; a run *fails* when its margin is
``<= 0``); it returns an :class:`Estimate`. The driver decides what a margin is: a closed-loop
run judged by a requirement (:mod:`fault_scenarios.campaigns.rare_event`) or an analytic
limit-state function with a known probability (the tests). Whatever else a run draws for itself
(the plant's noise, from the run's own seed) is not an input: it is drawn fresh for every
evaluation, under the proposal as under the nominal distribution, so it needs no weight.

**Importance sampling** (:func:`importance_sampling`). The proposal is the worst-case search's
family (:class:`~fault_scenarios.campaigns.worst_case_search.CrossEntropyMethod`: per input a
Gaussian in the search's coordinate, on a log-like scale for magnitudes spanning decades, here
truncated to the support so that it has a density; categorical probabilities for choices),
fitted by the multilevel cross-entropy method: stage 0 samples the nominal distribution; each
stage's elites (the ``elite_fraction`` smallest margins, or every failing run once that many
fail) move the proposal towards them, weighted by their likelihood ratios. The estimate comes
from the final stage alone, drawn from the fitted proposal mixed with the nominal density
(defensive mixture: ``q = a p + (1 - a) g``, so that every weight ``p / q <= 1 / a``):
``P = mean(w 1[fail])``, unbiased for any proposal fixed before its draws. Its interval is the
normal approximation ``P +- z se`` with the weighted terms' standard error: it assumes their
variance is finite and well estimated, which fails when a few weights carry the estimate
(**degenerate**: fewer than :data:`MIN_EFFECTIVE_FAILURES` effective failing runs, or one run
carrying more than :data:`MAX_WEIGHT_SHARE` of the estimate; then it is flagged, not trusted).

**Subset simulation** (:func:`subset_simulation`, Au and Beck 2001) on the margin, in the
standard normal space of the inputs (uniforms through the normal CDF, choices by equal slices
of it): level 0 is plain Monte Carlo; each further level grows ``1 / p0`` long Markov chains
from the ``p0`` fraction with the smallest margins with the modified Metropolis sampler
(component-wise random walk accepted on the standard normal density, the candidate kept only if
its margin is within the level). The run's plant seed is part of the chain's state, proposed
afresh with every candidate from its own distribution (an independence proposal from the
prior, accepted by the level alone); a rejected candidate keeps the state's seed and margin,
never re-evaluated. So every level's chains are stationary for the joint distribution of fault
values *and* plant noise conditioned on the level, and the product of the levels' fractions
estimates the same probability Monte Carlo does. Fixing the seed along a chain would also
leave that distribution invariant, but each chain would then see one plant noise only; a seed
re-drawn for the *current* state at every step (a noisy margin compared afresh) would not: it
is biased. The estimate is asymptotically unbiased (bias of order 1 / level size); its interval
is lognormal with the coefficient of variation of Au and Beck (chain correlation estimated from
the chains; the levels taken as fully correlated, the upper of their two bounds, since the
uncorrelated one understated the spread on the test doubles).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Generator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import stats

from fault_scenarios.campaigns.worst_case_search import (
    CrossEntropyMethod,
    CrossEntropyParams,
    Dimension,
)
from fault_scenarios.faults.distributions import Choice, Normal, Uniform
from safety_core.validation import ConfigError

Z_95 = float(stats.norm.ppf(0.975))
"""Two-sided 95 % intervals."""
MIN_EFFECTIVE_FAILURES = 10.0
"""Fewer effective failing runs than this in the final stage: the weights have degenerated."""
MAX_WEIGHT_SHARE = 0.25
"""One run carrying more than this share of the estimate: the weights have degenerated."""
NORMAL_SPAN = 10.0
"""A normal input's proposal support: its mean +- this many standard deviations (within its
parameter's range); the defensive mixture covers the rest."""

Columns = dict[str, np.ndarray]


@dataclass(frozen=True, kw_only=True, slots=True)
class Input:
    """One uncertain input: its search dimension and its nominal distribution; ``clip`` is the
    parameter's range a normal draw is clipped to (as the scenario's sampler does)."""

    dimension: Dimension
    nominal: Uniform | Normal | Choice
    clip: tuple[float, float] = (-math.inf, math.inf)

    def __post_init__(self) -> None:
        if isinstance(self.nominal, Choice) != self.dimension.categorical:
            raise ConfigError(self.dimension.key, "a choice needs a categorical dimension")
        if isinstance(self.nominal, Normal) and self.nominal.std <= 0.0:
            raise ConfigError(self.dimension.key, "a normal input needs std > 0")
        if isinstance(self.nominal, Uniform) and not self.nominal.high > self.nominal.low:
            raise ConfigError(self.dimension.key, "a uniform input needs low < high")

    @property
    def key(self) -> str:
        return self.dimension.key

    @classmethod
    def of(
        cls,
        key: str,
        nominal: Uniform | Normal | Choice,
        clip: tuple[float, float] = (-math.inf, math.inf),
        magnitude: bool = False,
    ) -> Input:
        """An input with its dimension built from its distribution (a normal's support is
        its mean +- :data:`NORMAL_SPAN` standard deviations within ``clip``)."""
        if isinstance(nominal, Choice):
            return cls(dimension=Dimension(key, choices=nominal.values), nominal=nominal)
        if isinstance(nominal, Uniform):
            low, high = nominal.low, nominal.high
        else:
            low = max(clip[0], nominal.mean - NORMAL_SPAN * nominal.std)
            high = min(clip[1], nominal.mean + NORMAL_SPAN * nominal.std)
        return cls(
            dimension=Dimension(key, low, high, magnitude=magnitude), nominal=nominal, clip=clip
        )

    # -- the nominal distribution, on the latent value (a normal's before clipping) ------------

    def sample_nominal(self, rng: np.random.Generator, count: int) -> np.ndarray:
        nominal = self.nominal
        if isinstance(nominal, Choice):
            return rng.integers(len(nominal.values), size=count).astype(float)
        if isinstance(nominal, Uniform):
            return rng.uniform(nominal.low, nominal.high, size=count)
        return rng.normal(nominal.mean, nominal.std, size=count)

    def log_nominal(self, latent: np.ndarray) -> np.ndarray:
        """log p of the latent (choices: of the index)."""
        nominal = self.nominal
        if isinstance(nominal, Choice):
            return np.full(latent.shape, -math.log(len(nominal.values)))
        if isinstance(nominal, Uniform):
            return stats.uniform.logpdf(latent, nominal.low, nominal.high - nominal.low)
        return stats.norm.logpdf(latent, nominal.mean, nominal.std)

    def applied(self, latent: np.ndarray) -> list[Any]:
        """The values a run takes: a choice's value, a normal clipped to its range."""
        if isinstance(self.nominal, Choice):
            return [self.nominal.values[int(k)] for k in latent]
        return [float(v) for v in np.clip(latent, *self.clip)]

    # -- the standard normal space of subset simulation ------------------------------------

    def from_standard(self, z: np.ndarray) -> np.ndarray:
        nominal = self.nominal
        if isinstance(nominal, Normal):
            return nominal.mean + nominal.std * z
        v = stats.norm.cdf(z)
        if isinstance(nominal, Choice):
            k = len(nominal.values)
            return np.minimum(np.floor(v * k), k - 1).astype(float)
        return nominal.low + (nominal.high - nominal.low) * v


@dataclass(frozen=True, slots=True)
class Batch:
    """Points to evaluate: per input its applied values (one per point)."""

    points: list[dict[str, Any]]
    stage: str
    """What the batch is for: ``is-stage-0`` ..., ``is-final``, ``sus-level-0`` ..."""

    def __len__(self) -> int:
        return len(self.points)


def _points(inputs: Sequence[Input], latent: Columns) -> list[dict[str, Any]]:
    columns = {i.key: i.applied(latent[i.key]) for i in inputs}
    count = len(next(iter(latent.values()))) if latent else 0
    return [{key: values[n] for key, values in columns.items()} for n in range(count)]


@dataclass(frozen=True, kw_only=True, slots=True)
class Estimate:
    """One method's estimate of P(margin <= 0)."""

    method: str
    probability: float | None
    """None: the method did not reach the failure region within its budget."""
    ci_low: float | None
    ci_high: float | None
    runs: int
    failing_runs: tuple[int, ...]
    """The failing runs' ordinals (in evaluation order) that the estimate counts."""
    diagnostics: Mapping[str, Any] = field(default_factory=dict)
    assumptions: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.runs < 0:
            raise ValueError(f"runs must be >= 0, got {self.runs}")
        if self.probability is not None and not 0.0 <= self.probability <= 1.0:
            raise ValueError(f"probability must be in [0, 1], got {self.probability}")

    def covers(self, value: float) -> bool:
        return (
            self.ci_low is not None
            and self.ci_high is not None
            and self.ci_low <= value <= self.ci_high
        )

    def as_dict(self) -> dict[str, Any]:
        return {
            "method": self.method,
            "probability": self.probability,
            "ci_low": self.ci_low,
            "ci_high": self.ci_high,
            "runs": self.runs,
            "failing_runs": list(self.failing_runs),
            "diagnostics": dict(self.diagnostics),
            "assumptions": list(self.assumptions),
        }


def weighted_estimate(log_weights: np.ndarray, failed: np.ndarray) -> dict[str, Any]:
    """The importance-sampling estimate and its diagnostics from one stage's log likelihood
    ratios and failure indicators (independent draws from one proposal)."""
    n = len(log_weights)
    if n < 2:
        raise ValueError("an importance-sampling estimate needs at least two runs")
    weights = np.exp(np.asarray(log_weights, dtype=float))
    hits = np.where(np.asarray(failed, dtype=bool), weights, 0.0)
    probability = float(hits.mean())
    standard_error = float(hits.std(ddof=1) / math.sqrt(n))
    total = float(hits.sum())
    ess_failures = total**2 / float((hits**2).sum()) if total > 0.0 else 0.0
    share = float(hits.max() / total) if total > 0.0 else 1.0
    ess = float(weights.sum() ** 2 / (weights**2).sum())
    return {
        "probability": probability,
        "standard_error": standard_error,
        "relative_error": standard_error / probability if probability > 0.0 else None,
        "failures": int(np.count_nonzero(failed)),
        "ess": ess,
        "ess_failures": ess_failures,
        "max_weight_share": share,
        "max_weight": float(weights.max()),
        "degenerate": ess_failures < MIN_EFFECTIVE_FAILURES or share > MAX_WEIGHT_SHARE,
    }


@dataclass(frozen=True, kw_only=True, slots=True)
class ImportanceSamplingParams:
    stage_size: int
    """Runs per adaptation stage."""
    elite_fraction: float = 0.1
    min_elites: int = 5
    """A stage's elites are at least this many runs (a small stage's tenth is too few to fit)."""
    smoothing: float = 0.7
    min_spread: float = 1e-4
    """Floor on the proposal's spread, a fraction of each input's search range."""
    defensive: float = 0.1
    """The nominal density's share of the final proposal (weights <= 1 / defensive)."""
    widen: float = 2.0
    """The proposal's spread is the fitted one times this: a proposal narrower than the
    conditional distribution it fits gives heavy-tailed weights (the estimate is then typically
    low, with an interval too short); a wider one costs a little efficiency."""
    categorical_floor: float = 0.2
    """The nominal choice probabilities' share of each choice's proposal: the cross-entropy
    update can put every elite on one choice within a few stages (motor-slip-rare-v1 put 99.96 %
    on motor 1 and lost motor 0, a third of the failures, to the defensive mixture alone: an
    estimate 30 % low); so every choice keeps at least this share of its nominal probability."""
    adaptation_share: float = 0.5
    """At most this share of the budget fits the proposal; the final stage has the rest."""

    def __post_init__(self) -> None:
        if self.stage_size < 10:
            raise ConfigError("stage_size", f"must be at least 10, got {self.stage_size}")
        if not 0.0 < self.elite_fraction < 1.0:
            raise ConfigError("elite_fraction", f"must be in (0, 1), got {self.elite_fraction}")
        if not 0.0 < self.defensive < 1.0:
            raise ConfigError("defensive", f"must be in (0, 1), got {self.defensive}")
        if not 0.0 <= self.categorical_floor <= 1.0:
            raise ConfigError(
                "categorical_floor", f"must be in [0, 1], got {self.categorical_floor}"
            )
        if not 0.0 < self.adaptation_share < 1.0:
            raise ConfigError("adaptation_share", f"must be in (0, 1), got {self.adaptation_share}")

    @classmethod
    def for_budget(cls, budget: int) -> ImportanceSamplingParams:
        return cls(stage_size=max(20, min(200, budget // 40)))


IS_ASSUMPTIONS = (
    "runs are independent draws of the fault values from the proposal (the fitted "
    "cross-entropy density mixed with the nominal one), the plant noise drawn fresh from each "
    "run's seed as the scenario draws it",
    "the estimate uses the final stage only: its proposal is fixed before its draws, so it is "
    "unbiased",
    "the 95 % interval is the normal approximation with the weighted runs' standard error: it "
    "assumes a non-degenerate weight distribution (see degenerate, ess_failures, "
    "max_weight_share)",
)


def importance_sampling(
    inputs: Sequence[Input],
    budget: int,
    rng: np.random.Generator,
    params: ImportanceSamplingParams | None = None,
) -> Generator[Batch, np.ndarray, Estimate]:
    """Cross-entropy importance sampling of P(margin <= 0) in ``budget`` evaluations."""
    params = params or ImportanceSamplingParams.for_budget(budget)
    if budget < 2 * params.stage_size:
        raise ConfigError(
            "--budget",
            f"must be at least {2 * params.stage_size} for stages of "
            f"{params.stage_size} runs, got {budget}",
        )
    dimensions = [i.dimension for i in inputs]
    method = CrossEntropyMethod(
        dimensions,
        CrossEntropyParams(
            population=params.stage_size,
            elite_fraction=params.elite_fraction,
            smoothing=params.smoothing,
            min_spread=params.min_spread,
        ),
        rng,
    )
    for index, item in enumerate(inputs):
        # Start from the nominal distribution where the search's coordinate is its own (a
        # normal's +-10 standard deviations would otherwise start the proposal ten times too
        # wide); elsewhere from the search's start, the middle of the support.
        if isinstance(item.nominal, Normal) and item.dimension.scale is None:
            method.mean[index], method.std[index] = item.nominal.mean, item.nominal.std
    used, stage, fitted = 0, 0, False
    adaptation_budget = int(params.adaptation_share * budget)
    levels: list[float] = []
    # Stage 0 samples the nominal distribution (every weight 1).
    latent = {i.key: i.sample_nominal(rng, params.stage_size) for i in inputs}
    log_weights = np.zeros(params.stage_size)
    while True:
        points = _points(inputs, latent)
        margins = np.asarray((yield Batch(points, f"is-stage-{stage}")), dtype=float)
        used += len(points)
        elite_count = max(params.min_elites, math.ceil(params.elite_fraction * len(points)))
        order = np.sort(margins, kind="stable")
        level = max(float(order[elite_count - 1]), 0.0)
        levels.append(level)
        failing = int(np.count_nonzero(margins <= 0.0))
        reached = level <= 0.0
        count = failing if reached else elite_count
        elites = np.argsort(margins, kind="stable")[:count]
        # Likelihood ratios relative to the largest elite's: the update is scale-free, and this
        # keeps them from underflowing.
        relative = np.exp(log_weights - float(log_weights[elites].max()))
        method.tell(points, list(-margins), weights=list(relative), elite_count=count)
        fitted = True
        stage += 1
        if reached or used + params.stage_size > adaptation_budget:
            break
        latent, log_weights = _draw_mixture(
            inputs,
            method,
            rng,
            params.stage_size,
            0.0,
            params.widen,
            params.categorical_floor,
        )
    final = budget - used
    latent, log_weights = _draw_mixture(
        inputs, method, rng, final, params.defensive, params.widen, params.categorical_floor
    )
    points = _points(inputs, latent)
    margins = np.asarray((yield Batch(points, "is-final")), dtype=float)
    failed = margins <= 0.0
    figures = weighted_estimate(log_weights, failed)
    probability = figures["probability"]
    if figures["failures"] == 0:
        # No failing run: the weights are at most 1 / defensive, so P <= P_q(fail) / defensive,
        # and P_q(fail) <= 1 - 0.05^(1/n) at 95 % (no hit in n draws).
        low, high = 0.0, min(1.0, (1.0 - 0.05 ** (1.0 / final)) / params.defensive)
    else:
        half = Z_95 * figures["standard_error"]
        low, high = max(0.0, probability - half), min(1.0, probability + half)
    ordinals = tuple(int(used + k) for k in np.flatnonzero(failed))
    diagnostics = {
        **figures,
        "stages": stage,
        "adaptation_runs": used,
        "final_runs": final,
        "levels": levels,
        "reached_failure_level": bool(levels and levels[-1] <= 0.0),
        "defensive": params.defensive,
        "fitted": fitted,
        "proposal": _describe(inputs, method),
    }
    return Estimate(
        method="cross-entropy importance sampling",
        probability=probability,
        ci_low=low,
        ci_high=high,
        runs=budget,
        failing_runs=ordinals,
        diagnostics=diagnostics,
        assumptions=IS_ASSUMPTIONS,
    )


def _truncated(
    inputs: Sequence[Input], method: CrossEntropyMethod, index: int, widen: float
) -> Any:
    low, high = inputs[index].dimension.search_bounds
    mean, std = float(method.mean[index]), widen * float(method.std[index])
    return stats.truncnorm((low - mean) / std, (high - mean) / std, loc=mean, scale=std)


def _log_jacobian(dimension: Dimension, u: np.ndarray) -> np.ndarray:
    """log |dx/du| of the search coordinate."""
    scale = dimension.scale
    if scale is None:
        return np.zeros(u.shape)
    return math.log(scale) + np.log(np.cosh(u))


def _draw_mixture(
    inputs: Sequence[Input],
    method: CrossEntropyMethod,
    rng: np.random.Generator,
    count: int,
    defensive: float,
    widen: float,
    categorical_floor: float,
) -> tuple[Columns, np.ndarray]:
    """``count`` draws from ``defensive * p + (1 - defensive) * g`` (``g`` the fitted
    proposal) and their log likelihood ratios log p / q."""
    nominal = rng.random(count) < defensive
    latent: Columns = {}
    log_g = np.zeros(count)
    log_p = np.zeros(count)
    for index, item in enumerate(inputs):
        dimension = item.dimension
        if dimension.categorical:
            uniform = np.full(len(dimension.choices), 1.0 / len(dimension.choices))
            probabilities = (1.0 - categorical_floor) * method.probabilities[
                index
            ] + categorical_floor * uniform
            drawn = rng.choice(len(dimension.choices), size=count, p=probabilities).astype(float)
            values = np.where(nominal, item.sample_nominal(rng, count), drawn)
            log_g += np.log(np.maximum(probabilities[values.astype(int)], 1e-300))
        else:
            proposal = _truncated(inputs, method, index, widen)
            u = np.asarray(proposal.rvs(size=count, random_state=rng), dtype=float)
            drawn = np.array([dimension.from_search(x) for x in u])
            values = np.where(nominal, item.sample_nominal(rng, count), drawn)
            low, high = dimension.low, dimension.high
            inside = (values >= low) & (values <= high)
            u_of = np.array([dimension.to_search(float(np.clip(x, low, high))) for x in values])
            density = proposal.logpdf(u_of) - _log_jacobian(dimension, u_of)
            log_g += np.where(inside, density, -np.inf)
        latent[item.key] = values
        log_p += item.log_nominal(values)
    if defensive <= 0.0:
        return latent, log_p - log_g
    # log p / (a p + (1 - a) g) = -log(a + (1 - a) g / p)
    ratio = np.where(np.isfinite(log_g), log_g - log_p, -np.inf)
    log_q_over_p = np.logaddexp(math.log(defensive), math.log1p(-defensive) + ratio)
    return latent, -log_q_over_p


def _describe(inputs: Sequence[Input], method: CrossEntropyMethod) -> dict[str, Any]:
    described: dict[str, Any] = {}
    for index, item in enumerate(inputs):
        if item.dimension.categorical:
            described[item.key] = {
                "choices": list(item.dimension.choices),
                "probabilities": [float(p) for p in method.probabilities[index]],
            }
        else:
            described[item.key] = {
                "search_mean": float(method.mean[index]),
                "search_std": float(method.std[index]),
                "log_scale": item.dimension.scale,
            }
    return described


# -- subset simulation ------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True, slots=True)
class SubsetParams:
    level_size: int
    level_probability: float = 0.1
    spread: float = 1.0
    """Standard deviation of the component-wise random walk in standard normal space."""

    def __post_init__(self) -> None:
        if not 0.0 < self.level_probability < 0.5:
            raise ConfigError(
                "level_probability", f"must be in (0, 0.5), got {self.level_probability}"
            )
        chains = self.level_size * self.level_probability
        if chains < 2 or abs(chains - round(chains)) > 1e-9:
            raise ConfigError(
                "level_size",
                f"times level_probability must be a whole number of at least 2 chains, got "
                f"{self.level_size} x {self.level_probability}",
            )
        if self.spread <= 0.0:
            raise ConfigError("spread", f"must be positive, got {self.spread}")

    @property
    def chains(self) -> int:
        return round(self.level_size * self.level_probability)

    @classmethod
    def for_budget(cls, budget: int) -> SubsetParams:
        """A level size that reaches four levels (P down to about 1e-4) within ``budget``."""
        size = max(20, (budget // 4) // 10 * 10)
        return cls(level_size=size)


SUS_ASSUMPTIONS = (
    "fault values in the standard normal space of their nominal distributions; the plant seed "
    "is part of each chain's state, proposed afresh with every candidate (never re-drawn for a "
    "state already judged), so every level samples the same joint distribution Monte Carlo "
    "does, conditioned on the level",
    "asymptotically unbiased (bias of order 1 / level size); the 95 % interval is lognormal "
    "with Au and Beck's coefficient of variation, chain correlation estimated from the chains "
    "and the levels taken as fully correlated (their upper bound: uncorrelated levels "
    "understate it, the level estimates sharing their seeds)",
    "the margin must order runs continuously: ties (a requirement not applicable) make the "
    "levels coarse",
)


def subset_simulation(
    inputs: Sequence[Input],
    budget: int,
    rng: np.random.Generator,
    params: SubsetParams | None = None,
) -> Generator[Batch, np.ndarray, Estimate]:
    """Subset simulation of P(margin <= 0) in at most ``budget`` evaluations."""
    params = params or SubsetParams.for_budget(budget)
    n, p0, chains = params.level_size, params.level_probability, params.chains
    if budget < n:
        raise ConfigError("--budget", f"must be at least one level of {n} runs, got {budget}")
    keys = [i.key for i in inputs]
    z = rng.standard_normal((n, len(inputs)))
    margins = np.asarray((yield Batch(_standard_points(inputs, z), "sus-level-0")), dtype=float)
    ordinals = np.arange(n)
    used, level = n, 0
    levels: list[float] = []
    fractions: list[float] = []
    gammas: list[float] = [0.0]
    chain_margins = np.empty((0, 0))
    while True:
        failing = margins <= 0.0
        if np.count_nonzero(failing) >= chains:
            fraction = float(np.count_nonzero(failing) / n)
            fractions.append(fraction)
            if level > 0:
                gammas.append(_gamma(chain_margins <= 0.0))
            break
        if used + n - chains > budget:
            # Out of budget before the failure level: the last level's fraction still estimates
            # it if any run failed there (less precisely than p0 would).
            fractions.append(float(np.count_nonzero(failing) / n))
            if level > 0:
                gammas.append(_gamma(chain_margins <= 0.0))
            break
        order = np.argsort(margins, kind="stable")
        threshold = float(margins[order[chains - 1]])
        levels.append(threshold)
        fractions.append(p0)
        if level > 0:
            gammas.append(_gamma(chain_margins <= threshold))
        seeds = order[:chains]
        state_z, state_m, state_o = z[seeds], margins[seeds], ordinals[seeds]
        steps = n // chains
        chain_z = [state_z]
        chain_m = [state_m]
        chain_o = [state_o]
        for _ in range(steps - 1):
            candidate = state_z + params.spread * rng.standard_normal(state_z.shape)
            accept = np.log(rng.random(state_z.shape)) < (
                stats.norm.logpdf(candidate) - stats.norm.logpdf(state_z)
            )
            candidate = np.where(accept, candidate, state_z)
            batch = Batch(_standard_points(inputs, candidate), f"sus-level-{level + 1}")
            candidate_m = np.asarray((yield batch), dtype=float)
            candidate_o = used + np.arange(chains)
            used += chains
            inside = candidate_m <= threshold
            state_z = np.where(inside[:, None], candidate, state_z)
            state_m = np.where(inside, candidate_m, state_m)
            state_o = np.where(inside, candidate_o, state_o)
            chain_z.append(state_z)
            chain_m.append(state_m)
            chain_o.append(state_o)
        # steps x chains -> samples of the new level, chain-major
        z = np.stack(chain_z, axis=1).reshape(-1, len(inputs))
        chain_margins = np.stack(chain_m, axis=1)  # chains x steps
        margins = chain_margins.reshape(-1)
        ordinals = np.stack(chain_o, axis=1).reshape(-1)
        level += 1
    failing_final = margins <= 0.0
    reached = bool(np.count_nonzero(failing_final) > 0)
    probability: float | None = float(np.prod(fractions))
    deltas = [
        (1.0 - fraction) / (fraction * n) * (1.0 + (gammas[k] if k < len(gammas) else 0.0))
        for k, fraction in enumerate(fractions)
        if fraction > 0.0
    ]
    # Au and Beck's bounds on the c.o.v.: levels uncorrelated (sqrt of the sum of squares) and
    # fully correlated (the sum). The levels' seeds are the previous level's samples, so they
    # are correlated; the interval takes the bound.
    cov_uncorrelated = math.sqrt(sum(deltas)) if deltas else None
    cov = sum(math.sqrt(d) for d in deltas) if deltas else None
    low = high = None
    if reached and probability and cov is not None:
        sigma = math.sqrt(math.log1p(cov**2))
        low = probability * math.exp(-Z_95 * sigma)
        high = min(1.0, probability * math.exp(Z_95 * sigma))
    elif not reached:
        probability = None
    counted = tuple(sorted({int(o) for o in ordinals[failing_final]}))
    return Estimate(
        method="subset simulation",
        probability=probability,
        ci_low=low,
        ci_high=high,
        runs=used,
        failing_runs=counted if reached else (),
        diagnostics={
            "levels": levels,
            "level_fractions": fractions,
            "level_size": n,
            "level_probability": p0,
            "chains": chains,
            "coefficient_of_variation": cov,
            "coefficient_of_variation_uncorrelated": cov_uncorrelated,
            "chain_correlation": gammas,
            "reached_failure_level": reached,
            "inputs": keys,
        },
        assumptions=SUS_ASSUMPTIONS,
    )


def _standard_points(inputs: Sequence[Input], z: np.ndarray) -> list[dict[str, Any]]:
    latent = {item.key: item.from_standard(z[:, k]) for k, item in enumerate(inputs)}
    return _points(inputs, latent)


def _gamma(indicator: np.ndarray) -> float:
    """Au and Beck's correlation factor of a level's chains (chains x steps indicators)."""
    steps = indicator.shape[1]
    values = indicator.astype(float)
    p = values.mean()
    variance = p * (1.0 - p)
    if variance <= 0.0 or steps < 2:
        return 0.0
    gamma = 0.0
    for lag in range(1, steps):
        r = float((values[:, : steps - lag] * values[:, lag:]).mean()) - p * p
        gamma += 2.0 * (1.0 - lag / steps) * r / variance
    return max(0.0, gamma)


# -- evaluating a generator ---------------------------------------------------------------


def drive(
    estimator: Generator[Batch, np.ndarray, Estimate],
    evaluate: Callable[[Batch], np.ndarray],
) -> Estimate:
    """Run an estimator to its end, ``evaluate`` giving each batch's margins."""
    batch = next(estimator)
    while True:
        try:
            batch = estimator.send(np.asarray(evaluate(batch), dtype=float))
        except StopIteration as stop:
            return stop.value
