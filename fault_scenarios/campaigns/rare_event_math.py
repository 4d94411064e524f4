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

**Importance sampling** (:func:`importance_sampling`). The choices (categorical inputs, such as
which motor slips) are stratified, not importance-sampled: ``P = sum_c p(c) P(fail | c)``
over the cells ``c`` of choices. Within a cell the proposal (:class:`ConditionalProposal`) is
the worst-case search's family (:class:`~fault_scenarios.campaigns.cross_entropy.
CrossEntropyMethod`: per continuous input a Gaussian in the search's coordinate, on a log-like
scale for magnitudes spanning decades, here truncated to the support so that it has a
density), the cell's own fit mixed with one pooled over every cell, each fitted by the
multilevel cross-entropy method: stage 0 samples the nominal distribution; after each stage,
every run so far below a level (the pooled fit: the ``elite_fraction`` quantile of the stage;
a cell's: of the cell's runs in the stage; every failing run once enough fail) is an elite,
weighted by its own stage's likelihood ratio, and moves the fit towards it. The stages' runs
go to the cells in proportion to their mass in the nominal lower tail (with a floor); the
adaptation uses ``adaptation_share`` of the budget. The estimate comes from the final stage
alone, its runs allocated to the cells by their failing mass (:func:`allocate`), drawn in each
from the fitted proposal mixed with the nominal density (defensive mixture: ``q_c = a p + (1 -
a) g_c``, so that every weight ``p / q_c <= 1 / a``): ``P_c = mean(w 1[fail])`` in each cell,
unbiased for any proposal and allocation fixed before its draws. Its interval is the normal
approximation ``P +- z se`` with the stratified standard error: it assumes the weighted terms'
variance is finite and well estimated, which fails when a few weights carry the estimate
(**degenerate**: fewer than :data:`MIN_EFFECTIVE_FAILURES` effective failing runs, or one run
carrying more than :data:`MAX_WEIGHT_SHARE` of the estimate; then it is flagged, not trusted),
and it cannot see a failure region that no stage reached.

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

from fault_scenarios.campaigns.cross_entropy import CrossEntropyMethod, CrossEntropyParams
from fault_scenarios.campaigns.search_space import Dimension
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
    smoothing: float = 0.6
    """The new elites' share of each update. 0.7 narrowed the proposals faster than the
    elites could fill them (a test double whose failure region moves with the choice: 87 of
    100 intervals covered at a budget of 1000; 94 at 0.6); 0.5 climbed too slowly to reach
    P = 1e-6 in 2000 runs."""
    min_spread: float = 1e-4
    """Floor on the proposal's spread, a fraction of each input's search range."""
    defensive: float = 0.1
    """The nominal density's share of the final proposal (weights <= 1 / defensive)."""
    widen: float = 2.0
    """The proposal's spread is the fitted one times this: a proposal narrower than the
    conditional distribution it fits gives heavy-tailed weights (the estimate is then typically
    low, with an interval too short); a wider one costs a little efficiency."""
    pooled_share: float = 0.5
    """The pooled fit's share of each cell's proposal (the rest: the cell's own fit)."""
    categorical_floor: float = 0.2
    """Every cell of choices keeps at least this share of its nominal probability in the final
    stage's allocation (:func:`allocate`): a cell the adaptation saw no failure in is still
    sampled. (With choices importance-sampled by the cross-entropy update, motor-slip-rare-v1
    put 99.96 % on motor 1 and lost motor 0, a third of the failures: an estimate 30 % low.)"""
    adaptation_floor: float = 0.5
    """The same floor for the adaptation's stages: there each cell's fit must climb its own
    levels, and a cell drawn in two runs of fifty does not (one in eight seeds of a test
    double whose rarer failing cell is a quarter of P lost that cell with 0.2)."""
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
        if not 0.0 <= self.pooled_share < 1.0:
            raise ConfigError("pooled_share", f"must be in [0, 1), got {self.pooled_share}")
        if not 0.0 <= self.adaptation_floor <= 1.0:
            raise ConfigError("adaptation_floor", f"must be in [0, 1], got {self.adaptation_floor}")
        if not 0.0 < self.adaptation_share < 1.0:
            raise ConfigError("adaptation_share", f"must be in (0, 1), got {self.adaptation_share}")

    @classmethod
    def for_budget(cls, budget: int) -> ImportanceSamplingParams:
        # Stages of 40 or more where the budget allows: a smaller one spreads a few runs over
        # each cell of choices; at most 200, and at least 15 stages for the largest budgets.
        return cls(stage_size=max(min(40, budget // 4), min(200, budget // 30)))


IS_ASSUMPTIONS = (
    "stratified by the cells of choices (P = sum of p(c) P(fail | c)); within each cell, runs "
    "are independent draws of the continuous fault values from the proposal (the cell's "
    "cross-entropy fit and the pooled one, mixed with the nominal density), the plant noise "
    "drawn fresh from each run's seed as the scenario draws it",
    "the estimate uses the final stage only: its proposal and its allocation to the cells are "
    "fixed before its draws, so it is unbiased",
    "the 95 % interval is the normal approximation with the stratified standard error: it "
    "assumes a non-degenerate weight distribution (see degenerate, ess_failures, "
    "max_weight_share), and a failure region no stage reached (in any cell) is invisible to it",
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
    proposal = ConditionalProposal(inputs, params, rng)
    nominal = {c: proposal.nominal_probability(c) for c in proposal.all_cells}
    used, stage, fitted = 0, 0, False
    adaptation_budget = int(params.adaptation_share * budget)
    levels: list[float] = []
    # Stage 0 samples the nominal distribution (every weight 1).
    latent = {i.key: i.sample_nominal(rng, params.stage_size) for i in inputs}
    log_weights = np.zeros(params.stage_size)
    seen_points: list[dict[str, Any]] = []
    seen_margins = np.empty(0)
    seen_log_weights = np.empty(0)
    while True:
        points = _points(inputs, latent)
        margins = np.asarray((yield Batch(points, f"is-stage-{stage}")), dtype=float)
        used += len(points)
        elite_count = max(params.min_elites, math.ceil(params.elite_fraction * len(points)))
        order = np.sort(margins, kind="stable")
        level = max(float(order[elite_count - 1]), 0.0)
        levels.append(level)
        # Every run so far at or below the level is an elite, weighted by its own stage's
        # likelihood ratio (each is a draw from a known density: the fit is the cross-entropy
        # update with every stage's samples reused). A stage of a few dozen runs has a few
        # elites of its own; all stages together give each cell of choices enough to fit.
        seen_points.extend(points)
        seen_margins = np.concatenate([seen_margins, margins])
        seen_log_weights = np.concatenate([seen_log_weights, log_weights])
        proposal.tell(
            seen_points, seen_margins, seen_log_weights, level, len(seen_points) - len(points)
        )
        fitted = True
        stage += 1
        if used + params.stage_size > adaptation_budget:
            break
        # The next stage's runs go to each cell in proportion to its share of the runs below
        # the first level (the nominal lower tail; a cell without a run there keeps the
        # floor): a cell drawn in a fifth of a stage climbs its levels too slowly, and a cell
        # that cannot fail wastes it. Not the latest level: once the commoner cell reaches its
        # failures, a rarer one would lose its runs before reaching its own.
        latent, log_weights, _ = proposal.draw(
            rng,
            allocate(
                proposal.mass_below(seen_points, seen_margins, seen_log_weights, levels[0]),
                nominal,
                params.stage_size,
                params.adaptation_floor,
                minimum=0,
            ),
            defensive=0.0,
            widen=params.widen,
        )
    final = budget - used
    # The final runs by each cell's failing mass and, as much, by its mass below the first
    # level (the nominal lower tail): a cell whose fit had not reached its failures when the
    # adaptation ended still gets runs in proportion to how close it came.
    failing = proposal.mass_below(seen_points, seen_margins, seen_log_weights)
    tail = proposal.mass_below(seen_points, seen_margins, seen_log_weights, levels[0])
    mass = _blend(failing, tail)
    allocation = allocate(
        mass,
        nominal,
        final,
        params.categorical_floor,
    )
    # The final stage, stratified by cell: P = sum_c p(c) P_c, each P_c estimated from its
    # n_c draws of q_c = a p(x | c) + (1 - a) g_c(x); a run's weight in the whole estimate is
    # p(c) (p / q_c) N / n_c.
    latent, log_weights, stratum = proposal.draw(rng, allocation, params.defensive, params.widen)
    cells = sorted(allocation)
    log_weights = log_weights + np.array(
        [math.log(nominal[cells[k]] * final / allocation[cells[k]]) for k in stratum]
    )
    points = _points(inputs, latent)
    margins = np.asarray((yield Batch(points, "is-final")), dtype=float)
    failed = margins <= 0.0
    figures, low, high = _stratified_estimate(
        log_weights, failed, stratum, allocation, nominal, params.defensive
    )
    probability = figures["probability"]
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
        "proposal": proposal.describe(),
        "allocation": [
            {"choices": proposal.choices_of(c), "runs": n} for c, n in sorted(allocation.items())
        ],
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


def _stratified_estimate(
    log_weights: np.ndarray,
    failed: np.ndarray,
    stratum: np.ndarray,
    allocation: Mapping[Cell, int],
    nominal: Mapping[Cell, float],
    defensive: float,
) -> tuple[dict[str, Any], float, float]:
    """The final stage's estimate, its figures and its 95 % interval, from each run's weight
    in the whole estimate (``log_weights``), whether it failed and its cell (``stratum``: the
    index of its cell in order)."""
    final = len(log_weights)
    figures = weighted_estimate(log_weights, failed)
    # The stratified standard error: sum_c (N_c / N)^2 s_c^2 / n_c over the runs' weights in
    # the whole estimate (N_c = p(c) N / n_c times a cell's own weights), between-cell
    # variation excluded.
    hits = np.where(failed, np.exp(log_weights), 0.0)
    variance = 0.0
    for index in range(len(allocation)):
        in_cell = hits[stratum == index]
        share = len(in_cell) / final
        variance += share**2 * float(in_cell.var(ddof=1)) / len(in_cell)
    figures["standard_error"] = math.sqrt(variance)
    probability = figures["probability"]
    figures["relative_error"] = (
        figures["standard_error"] / probability if probability > 0.0 else None
    )
    if figures["failures"] == 0:
        # No failing run: in each cell the weights p / q_c are at most 1 / defensive, so
        # P_c <= P_q(fail) / defensive, and P_q(fail) <= 1 - 0.05^(1/n_c) at 95 % (no hit in
        # n_c draws); P <= sum_c p(c) of those bounds.
        high = min(
            1.0,
            sum(
                nominal[c] * min(1.0, (1.0 - 0.05 ** (1.0 / n)) / defensive)
                for c, n in allocation.items()
            ),
        )
        return figures, 0.0, high
    half = Z_95 * figures["standard_error"]
    return figures, max(0.0, probability - half), min(1.0, probability + half)


Cell = tuple[int, ...]
"""One value of every categorical input (their indices)."""


class ConditionalProposal:
    """The importance-sampling proposal, conditional on the choices: for each cell ``c`` (one
    value of every categorical input) a product of truncated Gaussians ``g_c`` over the
    continuous inputs in their search coordinates, fitted by the cross-entropy method from
    that cell's own elites, climbing that cell's own levels.

    Why per cell: where the failure region of the continuous values moves with a choice (in
    motor-slip-rare-v1 motor 1 fails for a slip triggered mid-pivot, motor 0 only for one late
    in it), one Gaussian fitted to every elite sits on the commoner cell's region, and the
    other's failures come only from the defensive component, with weights so large that the
    estimate is typically low and its interval short (a third low there). The choices
    themselves are not importance-sampled but stratified (:func:`allocate`): their likelihood
    ratio, multiplied into the continuous one, is what made the weights heavy-tailed.

    A cell with fewer than ``min_elites`` runs so far draws from the pooled fit (every
    elite's); a cell's fit starts from the pooled one of the stage it first has enough. Pure
    given its generator."""

    def __init__(
        self,
        inputs: Sequence[Input],
        params: ImportanceSamplingParams,
        rng: np.random.Generator,
    ) -> None:
        self.inputs = list(inputs)
        self.params = params
        self.categorical = [k for k, i in enumerate(self.inputs) if i.dimension.categorical]
        self.continuous = [k for k, i in enumerate(self.inputs) if not i.dimension.categorical]
        self._fit_params = CrossEntropyParams(
            population=params.stage_size,
            elite_fraction=params.elite_fraction,
            smoothing=params.smoothing,
            min_spread=params.min_spread,
        )
        self._rng = rng
        self.pooled = CrossEntropyMethod(
            [self.inputs[k].dimension for k in self.continuous], self._fit_params, rng
        )
        for j, k in enumerate(self.continuous):
            item = self.inputs[k]
            # Start from the nominal distribution where the search's coordinate is its own (a
            # normal's +-10 standard deviations would otherwise start the proposal ten times
            # too wide); elsewhere from the search's start, the middle of the support.
            if isinstance(item.nominal, Normal) and item.dimension.scale is None:
                self.pooled.mean[j], self.pooled.std[j] = item.nominal.mean, item.nominal.std
        self.cells: dict[Cell, CrossEntropyMethod] = {}
        self._seen_cells: list[Cell] = []

    @property
    def all_cells(self) -> list[Cell]:
        """Every cell of choices, in order (one, empty, without categorical inputs)."""
        sizes = [len(self.inputs[k].dimension.choices) for k in self.categorical]
        return [tuple(int(v) for v in c) for c in np.ndindex(*sizes)] if sizes else [()]

    def nominal_probability(self, cell: Cell) -> float:
        """p(c): the nominal choices are uniform and independent."""
        return math.prod(1.0 / len(self.inputs[k].dimension.choices) for k in self.categorical)

    def cells_of(self, points: Sequence[Mapping[str, Any]]) -> list[Cell]:
        """The cells of the runs so far: ``points`` is every run so far in order, each call's
        extending the last's (the cells of those already seen are kept)."""
        seen = self._seen_cells
        if len(points) < len(seen):
            raise ValueError("the runs so far cannot shrink")
        seen.extend(self.cell_of(point) for point in points[len(seen) :])
        return seen

    def cell_of(self, point: Mapping[str, Any]) -> Cell:
        return tuple(
            self.inputs[k].dimension.choices.index(point[self.inputs[k].key])
            for k in self.categorical
        )

    def tell(
        self,
        points: Sequence[dict[str, Any]],
        margins: np.ndarray,
        log_weights: np.ndarray,
        level: float,
        stage_start: int = 0,
    ) -> None:
        """Move the pooled fit towards the runs at or below ``level`` and each cell's fit
        towards its own smallest margins (its level: the elite fraction of its runs from
        ``stage_start`` on), every run weighted by its likelihood ratio (``log_weights``)."""
        margins = np.asarray(margins, dtype=float)
        log_weights = np.asarray(log_weights, dtype=float)
        self._fit(self.pooled, points, margins, log_weights, np.flatnonzero(margins <= level))
        if not self.categorical:
            return
        members: dict[Cell, list[int]] = {}
        for n, cell in enumerate(self.cells_of(points)):
            members.setdefault(cell, []).append(n)
        for cell in sorted(members):
            rows = np.array(members[cell])
            if len(rows) < self.params.min_elites:
                continue
            failing = rows[margins[rows] <= 0.0]
            latest = rows[rows >= stage_start]
            if len(failing) >= self.params.min_elites:
                elites = failing
            else:
                cell_level = -math.inf
                if len(latest):
                    count = math.ceil(self.params.elite_fraction * len(latest))
                    cell_level = float(np.sort(margins[latest], kind="stable")[count - 1])
                ordered = rows[np.argsort(margins[rows], kind="stable")]
                below = int(np.count_nonzero(margins[rows] <= cell_level))
                elites = ordered[: max(self.params.min_elites, below)]
            method = self.cells.get(cell)
            if method is None:
                method = CrossEntropyMethod(self.pooled.dimensions, self._fit_params, self._rng)
                method.mean, method.std = self.pooled.mean.copy(), self.pooled.std.copy()
                self.cells[cell] = method
            self._fit(method, points, margins, log_weights, elites)

    @staticmethod
    def _fit(
        method: CrossEntropyMethod,
        points: Sequence[dict[str, Any]],
        margins: np.ndarray,
        log_weights: np.ndarray,
        elites: np.ndarray,
    ) -> None:
        if len(elites) == 0:
            return
        # Likelihood ratios relative to the largest elite's: the update is scale-free, and
        # this keeps them from underflowing.
        relative = np.exp(log_weights[elites] - float(log_weights[elites].max()))
        method.tell(
            [points[int(n)] for n in elites],
            [-float(margins[n]) for n in elites],
            weights=[float(w) for w in relative],
            elite_count=len(elites),
        )

    def mass_below(
        self,
        points: Sequence[dict[str, Any]],
        margins: np.ndarray,
        log_weights: np.ndarray,
        level: float = 0.0,
    ) -> dict[Cell, float]:
        """Each cell's ``p(c) P(margin <= level | c)`` as the runs so far estimate it
        (self-normalised within the cell; ``log_weights`` are the within-cell likelihood
        ratios, the choices being stratified)."""
        margins = np.asarray(margins, dtype=float)
        weights = np.exp(np.asarray(log_weights, dtype=float) - float(np.max(log_weights)))
        cells = self.cells_of(points)
        mass: dict[Cell, float] = {}
        for cell in self.all_cells:
            rows = np.array([n for n, c in enumerate(cells) if c == cell], dtype=int)
            total = float(weights[rows].sum()) if len(rows) else 0.0
            failing = float(weights[rows][margins[rows] <= level].sum()) if len(rows) else 0.0
            mass[cell] = self.nominal_probability(cell) * (failing / total if total else 0.0)
        return mass

    def draw(
        self,
        rng: np.random.Generator,
        allocation: Mapping[Cell, int],
        defensive: float,
        widen: float,
    ) -> tuple[Columns, np.ndarray, np.ndarray]:
        """``allocation[c]`` draws in each cell (in cell order) of its continuous values from
        ``defensive * p + (1 - defensive) * g_c`` (the fits' spreads times ``widen``); their
        within-cell log likelihood ratios log p / q and each draw's cell (its index in the
        order). ``g_c`` is the cell's own fit mixed with the pooled one (``pooled_share``):
        where the cells' failure regions are alike, the pooled fit has every elite and the
        cell's own only some."""
        order = sorted(allocation)
        stratum = np.repeat(np.arange(len(order)), [allocation[c] for c in order])
        count = len(stratum)
        latent: Columns = {
            self.inputs[k].key: np.repeat(
                [float(c[position]) for c in order], [allocation[c] for c in order]
            )
            for position, k in enumerate(self.categorical)
        }
        share = self.params.pooled_share
        own_share = np.array([0.0 if c not in self.cells else 1.0 - share for c in order])
        if share <= 0.0:
            own_share = np.array([1.0 if c in self.cells else 0.0 for c in order])
        nominal = rng.random(count) < defensive
        from_own = rng.random(count) < own_share[stratum]
        methods = [self.cells.get(c, self.pooled) for c in order]
        log_own = np.where(
            own_share[stratum] > 0.0, np.log(np.maximum(own_share[stratum], 1e-300)), -np.inf
        )
        log_pooled = np.log1p(-own_share[stratum])
        log_p = np.zeros(count)
        for j, k in enumerate(self.continuous):
            item = self.inputs[k]
            dimension = item.dimension
            own = self._truncated_rows([methods[s] for s in stratum], j, widen)
            pooled = self._truncated_rows([self.pooled] * count, j, widen)
            chosen = {key: np.where(from_own, own[key], pooled[key]) for key in own}
            u = np.asarray(stats.truncnorm.rvs(size=count, random_state=rng, **chosen), dtype=float)
            values = np.where(nominal, item.sample_nominal(rng, count), _from_search(dimension, u))
            low, high = dimension.low, dimension.high
            inside = (values >= low) & (values <= high)
            u_of = _to_search(dimension, np.clip(values, low, high))
            jacobian = _log_jacobian(dimension, u_of)
            log_own = log_own + np.where(
                inside, stats.truncnorm.logpdf(u_of, **own) - jacobian, -np.inf
            )
            log_pooled = log_pooled + np.where(
                inside, stats.truncnorm.logpdf(u_of, **pooled) - jacobian, -np.inf
            )
            log_p += item.log_nominal(values)
            latent[item.key] = values
        log_g = np.logaddexp(log_own, log_pooled)
        if defensive <= 0.0:
            return latent, log_p - log_g, stratum
        # log p / (a p + (1 - a) g) = -log(a + (1 - a) g / p)
        ratio = np.where(np.isfinite(log_g), log_g - log_p, -np.inf)
        log_q_over_p = np.logaddexp(math.log(defensive), math.log1p(-defensive) + ratio)
        return latent, -log_q_over_p, stratum

    @staticmethod
    def _truncated_rows(
        methods: Sequence[CrossEntropyMethod], j: int, widen: float
    ) -> dict[str, np.ndarray]:
        """Per row, the truncated normal of input ``j`` in that row's fit (scipy.stats.truncnorm
        unfrozen, with array parameters: freezing one per cell builds its docstring each time,
        most of the time of a draw)."""
        if not methods:
            empty = np.empty(0)
            return {"a": empty, "b": empty, "loc": empty, "scale": empty}
        low, high = methods[0].dimensions[j].search_bounds
        mean = np.array([float(m.mean[j]) for m in methods])
        std = widen * np.array([float(m.std[j]) for m in methods])
        return {"a": (low - mean) / std, "b": (high - mean) / std, "loc": mean, "scale": std}

    def describe(self) -> dict[str, Any]:
        """The fitted proposal: the pooled fit and each cell's."""

        def continuous(method: CrossEntropyMethod) -> dict[str, Any]:
            return {
                d.key: {
                    "search_mean": float(method.mean[j]),
                    "search_std": float(method.std[j]),
                    "log_scale": d.scale,
                }
                for j, d in enumerate(method.dimensions)
            }

        described: dict[str, Any] = continuous(self.pooled)
        if self.cells:
            described["cells"] = [
                {"choices": self.choices_of(cell), "continuous": continuous(self.cells[cell])}
                for cell in sorted(self.cells)
            ]
        return described

    def choices_of(self, cell: Cell) -> dict[str, Any]:
        return {
            self.inputs[k].key: self.inputs[k].dimension.choices[index]
            for k, index in zip(self.categorical, cell, strict=True)
        }


def _blend(first: Mapping[Cell, float], second: Mapping[Cell, float]) -> dict[Cell, float]:
    """The mean of two allocations' shares (one that is all zero counts as the other)."""
    shares = []
    for mass in (first, second):
        total = sum(mass.values())
        if total > 0.0:
            shares.append({c: m / total for c, m in mass.items()})
    cells = set(first) | set(second)
    if not shares:
        return dict.fromkeys(cells, 0.0)
    return {c: sum(share.get(c, 0.0) for share in shares) / len(shares) for c in cells}


def allocate(
    mass: Mapping[Cell, float],
    nominal: Mapping[Cell, float],
    runs: int,
    floor: float,
    minimum: int = 2,
) -> dict[Cell, int]:
    """The final stage's runs per cell: in proportion to ``(1 - floor) * mass share + floor *
    nominal probability`` (Neyman's allocation where each cell's proposal fits its failure
    region, the standard deviation of a cell's weighted indicator then being about its
    failing mass; every cell keeps ``floor`` of its nominal share so that a cell the
    adaptation saw no failure in is still sampled), at least ``minimum`` runs a cell (two for
    an estimate: its variance), rounded by largest remainders."""
    cells = sorted(nominal)
    total_mass = sum(mass.get(c, 0.0) for c in cells)
    share = {
        c: (1.0 - floor) * (mass.get(c, 0.0) / total_mass if total_mass > 0.0 else nominal[c])
        + floor * nominal[c]
        for c in cells
    }
    if runs < minimum * len(cells):
        raise ConfigError(
            "--budget",
            f"the final stage needs at least {minimum} runs for each of {len(cells)} cells of "
            f"choices, got {runs}",
        )
    spare = runs - minimum * len(cells)
    exact = {c: spare * share[c] for c in cells}
    counts = {c: minimum + math.floor(exact[c]) for c in cells}
    left = runs - sum(counts.values())
    for c in sorted(cells, key=lambda c: (-(exact[c] - math.floor(exact[c])), c))[:left]:
        counts[c] += 1
    return counts


def _from_search(dimension: Dimension, u: np.ndarray) -> np.ndarray:
    """:meth:`Dimension.from_search` over an array."""
    scale = dimension.scale
    values = u if scale is None else scale * np.sinh(u)
    return np.clip(values, dimension.low, dimension.high)


def _to_search(dimension: Dimension, x: np.ndarray) -> np.ndarray:
    """:meth:`Dimension.to_search` over an array."""
    scale = dimension.scale
    return x if scale is None else np.arcsinh(x / scale)


def _log_jacobian(dimension: Dimension, u: np.ndarray) -> np.ndarray:
    """log |dx/du| of the search coordinate."""
    scale = dimension.scale
    if scale is None:
        return np.zeros(u.shape)
    return math.log(scale) + np.log(np.cosh(u))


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
