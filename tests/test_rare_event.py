"""Rare-event estimation: the estimators on limit states whose probability is known, and
``rcm-bench estimate`` on a real scenario (deterministic with any number of workers, resumable,
replayable, its JSON, its bad input).

The test doubles' probabilities are analytic (scipy's normal tail; a closed form for a product
of uniforms), never taken from the code under test. Coverage is counted over 50 seeds per
probability: a 95 % interval that is right covers the truth in at least 45 of 50 seeds with
probability 0.96 (binomial), so the bar of 90 % is met by a right interval almost always and
missed by one that covers 80 % of the time with probability 0.97.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy import optimize, stats

from fault_scenarios.campaigns import runner
from fault_scenarios.campaigns.campaign import ScenarioRef
from fault_scenarios.campaigns.rare_event import EstimateConfig, margin_of, run_estimate
from fault_scenarios.campaigns.rare_event_math import (
    Batch,
    ImportanceSamplingParams,
    Input,
    SubsetParams,
    allocate,
    drive,
    importance_sampling,
    subset_simulation,
    weighted_estimate,
)
from fault_scenarios.campaigns.store import CampaignStore
from fault_scenarios.cli import main
from fault_scenarios.faults.distributions import Choice, Normal, Uniform
from safety_core.validation import ConfigError

SEEDS = 100
PROBABILITIES = (1e-2, 1e-4, 1e-6)


# -- analytic test doubles ------------------------------------------------------------------


def _column(batch: Batch, key: str) -> np.ndarray:
    return np.array([point[key] for point in batch.points], dtype=float)


def _product_tail(s: float) -> float:
    """P(u1 u2 > s) for two independent uniforms on [0, 1]: 1 - s + s ln s."""
    return 1.0 - s + s * math.log(s)


def _uniforms_and_a_choice(*names: str) -> list[Input]:
    """Uniforms on [0, 1] named ``names`` and a choice ``m`` of five."""
    return [Input.of(name, Uniform(0.0, 1.0)) for name in names] + [
        Input.of("m", Choice((0, 1, 2, 3, 4)))
    ]


def gaussian_double(probability: float) -> tuple[list[Input], float, Any]:
    """Two standard normals through a linear threshold: P((x1 + x2) / sqrt 2 > beta) =
    Phi(-beta)."""
    beta = float(stats.norm.isf(probability))
    inputs = [Input.of("x1", Normal(0.0, 1.0)), Input.of("x2", Normal(0.0, 1.0))]

    def margin(batch: Batch) -> np.ndarray:
        return beta - (_column(batch, "x1") + _column(batch, "x2")) / math.sqrt(2.0)

    return inputs, float(stats.norm.sf(beta)), margin


def uniform_double(probability: float) -> tuple[list[Input], float, Any]:
    """A choice of five and two uniforms: the run fails when the choice is 0 and u1 u2 > t;
    P(u1 u2 > t) = 1 - t + t ln t, so P = (1 - t + t ln t) / 5."""

    def exact(t: float) -> float:
        return _product_tail(t) / 5.0

    t = float(optimize.brentq(lambda t: exact(t) - probability, 1e-9, 1.0 - 1e-12))
    inputs = _uniforms_and_a_choice("u1", "u2")

    def margin(batch: Batch) -> np.ndarray:
        product = _column(batch, "u1") * _column(batch, "u2")
        return np.where(_column(batch, "m") == 0, t - product, 1.0)

    return inputs, exact(t), margin


def moving_double(probability: float) -> tuple[list[Input], float, Any]:
    """A choice of five and three uniforms, the failure region moving with the choice (as the
    slip's trigger does with the motor in motor-slip-rare-v1): choice 1 fails when u1 u2 > t
    and u3 < 0.4, choice 0 when u1 u2 > t + 0.3 (1 - t) and u3 > 0.7, no other choice fails.
    P = (0.3 tail(t + 0.3 (1 - t)) + 0.4 tail(t)) / 5 with tail(s) = P(u1 u2 > s)."""

    def exact(t: float) -> float:
        return (0.3 * _product_tail(t + 0.3 * (1.0 - t)) + 0.4 * _product_tail(t)) / 5.0

    t = float(optimize.brentq(lambda t: exact(t) - probability, 1e-9, 1.0 - 1e-12))
    rarer = t + 0.3 * (1.0 - t)
    inputs = _uniforms_and_a_choice("u1", "u2", "u3")

    def margin(batch: Batch) -> np.ndarray:
        product = _column(batch, "u1") * _column(batch, "u2")
        u3, choice = _column(batch, "u3"), _column(batch, "m")
        late = np.maximum(rarer - product, 0.7 - u3)
        early = np.maximum(t - product, u3 - 0.4)
        return np.where(choice == 0, late, np.where(choice == 1, early, 1.0))

    return inputs, exact(t), margin


DOUBLES = {"gaussian": gaussian_double, "uniform-choice": uniform_double}


@pytest.mark.parametrize("probability", PROBABILITIES)
@pytest.mark.parametrize("double", sorted(DOUBLES))
def test_importance_sampling_intervals_cover_the_analytic_probability(
    double: str, probability: float
) -> None:
    inputs, truth, margin = DOUBLES[double](probability)
    covered, degenerate, ratios = 0, 0, []
    for seed in range(SEEDS):
        rng = np.random.default_rng(np.random.SeedSequence([seed, 1]))
        estimate = drive(importance_sampling(inputs, 2000, rng), margin)
        covered += estimate.covers(truth)
        degenerate += bool(estimate.diagnostics["degenerate"])
        ratios.append(estimate.probability / truth)
    assert covered >= 0.9 * SEEDS, f"{covered} of {SEEDS} intervals cover P = {truth:.3g}"
    assert degenerate <= 0.1 * SEEDS
    # Unbiased: the mean of 50 estimates is within a few of their standard errors of P.
    assert abs(np.mean(ratios) - 1.0) < 4.0 * np.std(ratios) / math.sqrt(SEEDS) + 0.02


def test_importance_sampling_keeps_every_failing_choice_in_its_proposal() -> None:
    """Two choices of five fail (as motors 0 and 1 do in motor-slip-rare-v1), one a little
    more often: a proposal that let the cross-entropy update put everything on the commoner
    one covered the truth in 51 of 100 seeds here; stratifying by the choice keeps both."""

    def total(t: float) -> float:
        return (_product_tail(t) + _product_tail(t + 0.3 * (1.0 - t))) / 5.0

    t = float(optimize.brentq(lambda t: total(t) - 1e-3, 1e-9, 1.0 - 1e-12))
    rarer = t + 0.3 * (1.0 - t)
    inputs = _uniforms_and_a_choice("u1", "u2")

    def margin(batch: Batch) -> np.ndarray:
        product = _column(batch, "u1") * _column(batch, "u2")
        choice = _column(batch, "m")
        return np.where(choice == 1, t - product, np.where(choice == 0, rarer - product, 1.0))

    covered = 0
    for seed in range(100):
        rng = np.random.default_rng(np.random.SeedSequence([seed, 1]))
        covered += drive(importance_sampling(inputs, 600, rng), margin).covers(total(t))
    assert covered >= 90


def test_importance_sampling_follows_a_failure_region_that_moves_with_the_choice() -> None:
    """One Gaussian over every choice's elites sits on the commoner choice's region and
    misses the other's: the previous estimator (one fit, the choices importance-sampled)
    covered P here in 48 of 100 seeds. A fit per choice, each climbing its own levels, and
    the choices stratified, cover it."""
    inputs, truth, margin = moving_double(1e-2)
    covered, by_choice = 0, []
    for seed in range(SEEDS):
        rng = np.random.default_rng(np.random.SeedSequence([seed, 1]))
        estimate = drive(importance_sampling(inputs, 1000, rng), margin)
        covered += estimate.covers(truth)
        cells = {tuple(c["choices"].values()) for c in estimate.diagnostics["proposal"]["cells"]}
        by_choice.append({(0,), (1,)} <= cells)
    assert covered >= 0.9 * SEEDS, f"{covered} of {SEEDS} intervals cover P = {truth:.3g}"
    assert all(by_choice), "both failing choices have a fit of their own"


def test_the_final_runs_go_to_the_cells_by_failing_mass_with_a_floor() -> None:
    # Five cells of nominal probability 0.2; failing mass 0.01 in one, 0.03 in another. With
    # floor 0.2 a cell's share is 0.8 x its share of the mass + 0.2 x 0.2; 100 runs, two of
    # them in each cell first, the other 90 by share: 0.8 x 0.25 + 0.04 = 0.24 -> 21.6,
    # 0.8 x 0.75 + 0.04 = 0.64 -> 57.6, 0.04 -> 3.6 each; largest remainders round them.
    nominal = {(c,): 0.2 for c in range(5)}
    mass = {(0,): 0.01, (1,): 0.03, (2,): 0.0, (3,): 0.0, (4,): 0.0}
    counts = allocate(mass, nominal, 100, 0.2)
    assert counts == {(0,): 24, (1,): 60, (2,): 6, (3,): 5, (4,): 5}
    assert sum(counts.values()) == 100
    # No failing mass anywhere: by the nominal probabilities.
    assert allocate(dict.fromkeys(nominal, 0.0), nominal, 10, 0.2) == dict.fromkeys(nominal, 2)
    with pytest.raises(ConfigError, match="--budget"):
        allocate(mass, nominal, 9, 0.2)


@pytest.mark.parametrize("probability", PROBABILITIES)
@pytest.mark.parametrize("double", sorted(DOUBLES))
def test_subset_simulation_intervals_cover_the_analytic_probability(
    double: str, probability: float
) -> None:
    inputs, truth, margin = DOUBLES[double](probability)
    covered = 0
    for seed in range(SEEDS):
        rng = np.random.default_rng(np.random.SeedSequence([seed, 2]))
        params = SubsetParams(level_size=500)
        estimate = drive(subset_simulation(inputs, 5000, rng, params), margin)
        assert estimate.diagnostics["reached_failure_level"]
        covered += estimate.covers(truth)
    assert covered >= 0.9 * SEEDS, f"{covered} of {SEEDS} intervals cover P = {truth:.3g}"


def test_importance_sampling_needs_far_fewer_runs_than_monte_carlo_at_1e_6() -> None:
    inputs, truth, margin = gaussian_double(1e-6)
    rng = np.random.default_rng(np.random.SeedSequence([7, 1]))
    estimate = drive(importance_sampling(inputs, 2000, rng), margin)
    relative = estimate.diagnostics["relative_error"]
    # Monte Carlo's relative standard error in 2000 runs: sqrt((1 - P) / (P n)) = 22.
    assert relative < 0.2 < math.sqrt((1 - truth) / (truth * 2000))


def test_a_run_seed_drawn_for_every_evaluation_is_not_reweighted() -> None:
    """A limit state with noise drawn afresh per evaluation (the plant's, in a real run):
    P((x1 + x2) / sqrt 2 + 0.5 e > beta) = Phi(-beta / sqrt 1.25); the estimate's mean over
    seeds is unbiased for it."""
    beta = 3.0
    truth = float(stats.norm.sf(beta / math.sqrt(1.25)))
    inputs = [Input.of("x1", Normal(0.0, 1.0)), Input.of("x2", Normal(0.0, 1.0))]
    estimates = []
    for seed in range(30):
        noise = np.random.default_rng(np.random.SeedSequence([seed, 3]))

        def margin(batch: Batch, noise: np.random.Generator = noise) -> np.ndarray:
            s = (_column(batch, "x1") + _column(batch, "x2")) / math.sqrt(2.0)
            return beta - (s + 0.5 * noise.standard_normal(len(batch)))

        rng = np.random.default_rng(np.random.SeedSequence([seed, 1]))
        estimates.append(drive(importance_sampling(inputs, 1000, rng), margin).probability)
    mean, spread = np.mean(estimates), np.std(estimates) / math.sqrt(len(estimates))
    assert abs(mean - truth) < 4.0 * spread


def test_weighted_estimate_reports_ess_share_and_degeneracy_by_hand() -> None:
    # Four runs, two failing with weights 0.5 and 0.1: P = 0.6 / 4 = 0.15; ESS of the
    # failing ones (0.6)^2 / (0.25 + 0.01) = 1.3846; the largest carries 0.5 / 0.6.
    figures = weighted_estimate(np.log([0.5, 0.1, 2.0, 1.0]), np.array([True, True, False, False]))
    assert figures["probability"] == pytest.approx(0.15)
    assert figures["ess_failures"] == pytest.approx(0.36 / 0.26)
    assert figures["max_weight_share"] == pytest.approx(0.5 / 0.6)
    assert figures["ess"] == pytest.approx(3.6**2 / (0.25 + 0.01 + 4.0 + 1.0))
    assert figures["degenerate"]
    # Hits of equal weight, many of them: not degenerate.
    many = weighted_estimate(np.zeros(100), np.arange(100) < 30)
    assert many["ess_failures"] == pytest.approx(30.0) and not many["degenerate"]


def test_no_failing_run_gives_zero_with_a_bounded_upper_limit_and_a_degenerate_flag() -> None:
    inputs = [Input.of("u", Uniform(0.0, 1.0))]
    rng = np.random.default_rng(0)
    estimate = drive(importance_sampling(inputs, 200, rng), lambda batch: np.ones(len(batch)))
    assert estimate.probability == 0.0 and estimate.diagnostics["degenerate"]
    # Weights are at most 1 / 0.1 and no hit in the final stage's runs.
    final = estimate.diagnostics["final_runs"]
    assert estimate.ci_high == pytest.approx((1.0 - 0.05 ** (1.0 / final)) / 0.1)


def test_the_estimators_are_the_same_for_the_same_generator_seed() -> None:
    inputs, _, margin = uniform_double(1e-3)
    runs = [
        drive(importance_sampling(inputs, 400, np.random.default_rng(5)), margin) for _ in range(2)
    ]
    assert runs[0] == runs[1]


def test_bad_estimator_parameters_name_the_field() -> None:
    from safety_core.validation import ConfigError

    with pytest.raises(ConfigError, match="level_size"):
        SubsetParams(level_size=15)
    with pytest.raises(ConfigError, match="defensive"):
        ImportanceSamplingParams(stage_size=20, defensive=0.0)


# -- a real scenario ---------------------------------------------------------------------------

SCENARIO = "motor-slip-rare-v1"
BUDGET = 40


def _config(workers: int = 1) -> EstimateConfig:
    return EstimateConfig(
        scenario=ScenarioRef(SCENARIO),
        requirement="RCM-TRUE",
        budget=BUDGET,
        seed=3,
        workers=workers,
    )


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    directory = tmp_path_factory.mktemp("estimate") / "one-worker"
    return directory, run_estimate(_config(1), directory).as_dict()


def test_an_estimate_is_the_same_with_one_and_two_workers(
    reference: tuple[Path, dict[str, Any]], tmp_path: Path
) -> None:
    directory, expected = reference
    assert run_estimate(_config(2), tmp_path / "two").as_dict() == expected
    with CampaignStore(directory).open() as one, CampaignStore(tmp_path / "two").open() as two:
        assert [r.as_dict() | {"wall_s": 0} for r in one.records()] == [
            r.as_dict() | {"wall_s": 0} for r in two.records()
        ]


def test_an_interrupted_estimate_resumes_to_the_uninterrupted_result(
    reference: tuple[Path, dict[str, Any]], tmp_path: Path
) -> None:
    _, expected = reference
    out = tmp_path / "interrupted"

    def interrupt(record: Any, done: int, total: int) -> None:
        if done == 25:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_estimate(_config(1), out, progress=interrupt)
    with CampaignStore(out).open() as store:
        assert len(store.stored_run_ids()) == 25
    ran = []
    resumed = run_estimate(_config(1), out, resume=True, progress=lambda r, d, t: ran.append(d))
    assert resumed.as_dict() == expected
    assert len(ran) == expected["runs_total"] - 25


def test_estimate_json_has_the_estimate_its_cross_check_and_diagnostics(
    reference: tuple[Path, dict[str, Any]], capsys: pytest.CaptureFixture[str]
) -> None:
    directory, expected = reference
    argv = ["estimate", SCENARIO, "--requirement", "RCM-TRUE", "--budget", str(BUDGET)]
    code = main([*argv, "--seed", "3", "--out", str(directory), "--resume", "--json", "-q"])
    data = json.loads(capsys.readouterr().out)
    assert code == (0 if data["trustworthy"] else 1)
    for key in ("probability", "ci_low", "ci_high", "runs", "diagnostics", "cross_check"):
        assert key in data
    assert data["runs"] == BUDGET and data["probability"] == expected["probability"]
    for key in ("ess", "ess_failures", "max_weight_share", "degenerate", "stages"):
        assert key in data["diagnostics"]
    assert data["cross_check"]["method"] == "subset simulation"
    assert data["ci_low"] <= data["probability"] <= data["ci_high"]
    summary = json.loads((directory / "summary.json").read_text(encoding="utf-8"))
    assert summary["kind"] == "estimate" and summary["complete"]
    assert summary["estimate"]["result"]["probability"] == data["probability"]


def test_every_stored_run_carries_its_margin_and_replays(
    reference: tuple[Path, dict[str, Any]], capsys: pytest.CaptureFixture[str]
) -> None:
    directory, expected = reference
    with CampaignStore(directory).open() as store:
        records = list(store.records())
    assert len(records) == expected["runs_total"]
    failing = {r.run_id for r in records if margin_of(r, "RCM-TRUE") <= 0.0}
    assert set(expected["failing_runs"]) <= failing
    run_id = (expected["failing_runs"] or [BUDGET + 1])[0]
    assert main(["replay", str(directory), str(run_id), "-q"]) == 0
    assert "bit-identical" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("arguments", "named"),
    [
        (["--requirement", "DEPTH-LIMIT"], "--requirement"),
        (["--requirement", "RCM-TRUE", "--budget", "10"], "--budget"),
        (["--requirement", "RCM-TRUE", "--workers", "0"], "--workers"),
        (["--requirement", "RCM-TRUE", "--scheduler", "tcp://127.0.0.1:9"], "--scheduler"),
    ],
)
def test_bad_estimate_input_is_one_line_and_exit_2(
    arguments: list[str],
    named: str,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # A refused connection is retried until the timeout: half a second shows the same error.
    monkeypatch.setattr(runner, "SCHEDULER_TIMEOUT_S", 0.5)
    code = main(["estimate", SCENARIO, *arguments, "--out", str(tmp_path / "x"), "-q"])
    error = capsys.readouterr().err
    assert code == 2
    assert named in error and len(error.strip().splitlines()) == 1
    assert "Traceback" not in error and not (tmp_path / "x").exists()


def test_an_estimate_of_a_scenario_without_fault_distributions_is_bad_input(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["estimate", "paper-pivot-v1", "--requirement", "RCM-TRUE", "--out", str(tmp_path)]
    assert main([*argv, "-q"]) == 2
    assert "SCENARIO" in capsys.readouterr().err


def test_an_estimate_into_a_campaign_directory_without_resume_is_refused(
    reference: tuple[Path, dict[str, Any]], capsys: pytest.CaptureFixture[str]
) -> None:
    directory, _ = reference
    argv = ["estimate", SCENARIO, "--requirement", "RCM-TRUE", "--budget", str(BUDGET)]
    assert main([*argv, "--seed", "3", "--out", str(directory), "-q"]) == 2
    assert "--resume" in capsys.readouterr().err
