"""The worst-case search: its search space, determinism, storage, and that it finds a narrow
worst case that sampling the distributions as written rarely visits."""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from fault_scenarios.campaigns.campaign import resolve_scenario
from fault_scenarios.campaigns.search_space import Dimension, search_space, severest_points
from fault_scenarios.campaigns.worst_case_search import run_search
from fault_scenarios.cli import main

NARROW = "encoder-drift-window-v1"


@given(
    low=st.floats(-1e-2, 1e-2),
    width=st.floats(1e-9, 2e-2),
    fraction=st.floats(0.0, 1.0),
)
def test_search_coordinates_map_back_into_the_support(
    low: float, width: float, fraction: float
) -> None:
    dimension = Dimension("0.x", low, low + width)
    u_low, u_high = dimension.search_bounds
    value = dimension.from_search(u_low + fraction * (u_high - u_low))
    assert dimension.low <= value <= dimension.high
    assert dimension.from_search(dimension.to_search(value)) == pytest.approx(
        value, rel=1e-9, abs=1e-15
    )


def test_magnitudes_spanning_zero_are_searched_on_a_log_like_scale() -> None:
    (dimension,) = search_space(resolve_scenario(NARROW, {}).build())
    assert dimension.key == "0.rate_m_s" and dimension.scale is not None
    u_low, u_high = dimension.search_bounds
    window = dimension.to_search(50e-6) - dimension.to_search(-50e-6)
    assert window / (u_high - u_low) > 0.1, "the slow drifts are a tenth of the search range"
    assert Dimension("0.trigger", 0.2, 0.7).scale is None


def _points(directory: Path) -> list[tuple]:
    from fault_scenarios.campaigns.store import CampaignStore

    with CampaignStore(directory).open() as store:
        return [
            (r.run_id, r.seed, r.parameters["search_point"], r.worst_true_deviation_m)
            for r in store.records()
        ]


def test_the_search_is_seeded_and_worker_independent_and_finds_the_narrow_worst_case(
    tmp_path: Path,
) -> None:
    ref = resolve_scenario(NARROW, {})
    one = run_search(ref, 16, 1, tmp_path / "one", workers=1)
    run_search(ref, 16, 1, tmp_path / "two", workers=2)
    assert _points(tmp_path / "one") == _points(tmp_path / "two")
    assert one.ran == 16
    # Outside a band of drifts below about 12 um/s (under a fifth of an encoder count a loop)
    # the monitors catch the drift and the deviation stays near the eye's own 0.3-0.45 mm;
    # inside it the needle goes further.
    assert one.best.worst_true_deviation_m > 0.5e-3, one.best
    rate = one.best.parameters["search_point"]["0.rate_m_s"]
    assert abs(rate) < 15e-6
    summary = json.loads((tmp_path / "one" / "summary.json").read_text())
    assert summary["runs"] == 16 and summary["complete"]


def test_search_runs_replay_and_bad_input_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "s"
    assert main(["search", NARROW, "--budget", "4", "--out", str(out), "--quiet"]) in (0, 1)
    assert "worst case: run" in capsys.readouterr().out
    assert main(["replay", str(out), "3"]) == 0
    assert "identical" in capsys.readouterr().out
    assert main(["search", "paper-pivot-v1", "--budget", "4", "--out", str(tmp_path / "p")]) == 2
    assert main(["search", NARROW, "--budget", "0", "--out", str(tmp_path / "z")]) == 2
    assert main(["search", NARROW, "--budget", "4", "--out", str(out)]) == 2, "exists"
    errors = capsys.readouterr().err.strip().splitlines()
    assert len(errors) == 3 and all("Traceback" not in e for e in errors)


def test_the_search_can_maximise_a_requirements_worst_value(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """--objective DEPTH-LIMIT: the insertion search minimises the requirement's robustness
    (the hard limit minus the deepest tip), so its best run is the deepest; an objective the
    scenario does not check is bad input."""
    from fault_scenarios.campaigns.campaign import resolve_scenario
    from fault_scenarios.campaigns.store import CampaignStore
    from fault_scenarios.campaigns.worst_case_search import robustness_of, run_search

    outcome = run_search(
        resolve_scenario("tissue-stiffness-v1", {}),
        4,
        0,
        tmp_path / "depth",
        objective="DEPTH-LIMIT",
    )
    assert outcome.objective == "DEPTH-LIMIT" and outcome.ran == 4
    records = list(CampaignStore(tmp_path / "depth").open().records())
    depth = {r.run_id: _verdict(r, "DEPTH-LIMIT") for r in records}
    assert outcome.best.run_id == max(depth, key=lambda k: depth[k]["worst"])
    best = depth[outcome.best.run_id]
    assert best["worst"] > 100e-6, "the deepest run punctured"
    assert robustness_of(outcome.best, "DEPTH-LIMIT") == pytest.approx(best["margin"], abs=1e-12)
    bad = ["search", "tissue-stiffness-v1", "--budget", "2", "--objective", "VMAX-RESET"]
    assert main([*bad, "--out", str(tmp_path / "bad")]) == 2
    assert "--objective: must be one of" in capsys.readouterr().err


def _verdict(record: object, requirement: str) -> dict:
    return next(v for v in record.verdicts if v["requirement"] == requirement)  # type: ignore[attr-defined]


@pytest.mark.parametrize("optimizer", ["tpe-cma", "tpe", "cross-entropy"])
def test_every_optimizer_is_seeded_and_worker_independent(tmp_path: Path, optimizer: str) -> None:
    """(The default, gp, is held to the same by the test above.)"""
    ref = resolve_scenario("eye-jerk-v1", {})
    run_search(ref, 8, 3, tmp_path / "one", workers=1, optimizer=optimizer, objective="RCM-TRUE")
    run_search(ref, 8, 3, tmp_path / "two", workers=2, optimizer=optimizer, objective="RCM-TRUE")
    assert _points(tmp_path / "one") == _points(tmp_path / "two")


def test_the_gaussian_process_reads_a_run_with_no_value_as_the_least_harmful_and_moves_on() -> None:
    """A vacuous requirement's stand-in score (a thousand, against robustnesses of micrometres)
    is told as minus infinity (optuna clips it to the least harmful score it has), an unbounded
    violation's as plus infinity; every run stays in the model, so the point is not asked again;
    and neither numpy's nor torch's global generator is touched."""
    import numpy as np
    import torch

    from fault_scenarios.campaigns.gp_optimizer import GpOptimizer
    from fault_scenarios.campaigns.study_optimizer import StudyParams
    from fault_scenarios.campaigns.worst_case_search import VACUOUS_ROBUSTNESS

    numpy_state = np.random.get_state()[1].copy()
    torch_state = torch.random.get_rng_state().clone()
    dimensions = _box("eye-jerk-v1")
    gp = GpOptimizer(dimensions, StudyParams(startup=2), 5, unscored=VACUOUS_ROBUSTNESS)
    gp.tell(gp.ask(2), [-VACUOUS_ROBUSTNESS, -0.4e-3])
    gp.tell(gp.ask(2), [-0.3e-3, VACUOUS_ROBUSTNESS])
    assert [t.value for t in gp.study.trials] == [-math.inf, -0.4e-3, -0.3e-3, math.inf]
    asked = [tuple(sorted(t.params.items())) for t in gp.study.trials]
    for _ in range(3):  # modelled batches: none repeats a point already run
        points = gp.ask(2)
        gp.tell(points, [-VACUOUS_ROBUSTNESS, -VACUOUS_ROBUSTNESS])
        new = [tuple(sorted(t.params.items())) for t in gp.study.trials[-2:]]
        assert not set(new) & set(asked) and new[0] != new[1]
        asked += new
    assert (np.random.get_state()[1] == numpy_state).all()
    assert torch.equal(torch.random.get_rng_state(), torch_state)


def test_the_falsifier_refines_its_best_point_without_numpys_global_generator() -> None:
    """TPE for the global share of the budget, then CMA-ES: its points keep the incumbent's
    choice (the motor) and stay in the box, and nothing touches numpy's global generator."""
    import numpy as np

    from fault_scenarios.campaigns.falsifier import Falsifier, FalsifierParams

    dimensions = search_space(resolve_scenario("motor-slip-burst-v1", {}).build())
    before = np.random.get_state()[1].copy()
    falsifier = Falsifier(dimensions, FalsifierParams(), 24, seed=11)
    assert falsifier.global_runs == 16
    asked = []
    while len(asked) < 24:
        points = falsifier.ask(4)
        # A made-up objective: worst on motor 2 at the fastest slip.
        scores = [(p["0.motor"] == 2) + p["0.speed_m_s"] for p in points]
        falsifier.tell(points, scores)
        asked += points
    best_global = max(asked[:16], key=lambda p: (p["0.motor"] == 2) + p["0.speed_m_s"])
    for point in asked[16:]:
        assert point["0.motor"] == best_global["0.motor"]
        for dimension in dimensions:
            if not dimension.categorical:
                assert dimension.low <= point[dimension.key] <= dimension.high
    assert np.array_equal(np.random.get_state()[1], before), "numpy's global generator untouched"


def test_the_falsifier_bisects_a_single_dimension_to_the_bracket_precision() -> None:
    """A box of one continuous value: after TPE, each batch halves the bracket the told points
    make about the best one, so 8 batches of 2 end within 2^-8 of that bracket of a narrow
    optimum TPE's 24 points straddled (CMA-ES's two points a generation did not)."""
    from fault_scenarios.campaigns.falsifier import BracketRefinement, Falsifier, FalsifierParams
    from fault_scenarios.campaigns.search_space import Dimension

    dimensions = [Dimension("0.x", -5.0, 5.0, magnitude=False)]
    optimum = 1.234567
    falsifier = Falsifier(dimensions, FalsifierParams(), 40, seed=3)
    told: list[float] = []
    while len(told) < 40:
        points = falsifier.ask(2)
        scores = [-abs(p["0.x"] - optimum) for p in points]
        falsifier.tell(points, scores)
        told += [p["0.x"] for p in points]
    assert isinstance(falsifier.refinement, BracketRefinement)
    tpe = sorted(told[:24])
    bracket = max(b - a for a, b in itertools.pairwise(tpe))
    assert min(abs(x - optimum) for x in told) <= bracket * 2.0**-8


def test_the_bisection_tries_the_box_bound_beside_a_best_point_with_no_neighbour() -> None:
    """The best told point has nothing told below it: the box's lower bound is asked first,
    then the bracket about the best is halved (its wider side first), the choice held."""
    from fault_scenarios.campaigns.falsifier import BracketRefinement
    from fault_scenarios.campaigns.search_space import Dimension

    line = Dimension("0.x", 0.0, 8.0, magnitude=False)
    told = [({"0.x": 2.0, "0.motor": 1}, 5.0), ({"0.x": 6.0, "0.motor": 1}, 1.0)]
    told.append(({"0.x": 1.0, "0.motor": 3}, 9.0))  # another motor: not on this line
    search = BracketRefinement(line, {"0.x": 2.0, "0.motor": 1}, told)
    first = search.ask(2)
    assert [p["0.x"] for p in first] == [0.0, 4.0]
    assert all(p["0.motor"] == 1 for p in first)
    search.tell(first, [4.0, 6.0])  # 4 is now the best, between 2 and 6
    assert [p["0.x"] for p in search.ask(2)] == [3.0, 5.0]


def test_the_bisection_asks_a_bound_once_though_it_does_not_survive_the_log_scale() -> None:
    """A many-decade box whose lower bound, read back through the log-like scale, lands an ulp
    inside the box: the bisection keeps the coordinate it asked, so a worst case at that bound
    is asked once and the bracket beside it is halved after (not the bound again each batch)."""
    from fault_scenarios.campaigns.falsifier import BracketRefinement

    line = Dimension("0.x", 3.530585630408593e-05, 0.3463964459891802)
    low, high = line.search_bounds
    assert line.to_search(line.from_search(low)) != low  # the round trip this guards against
    at_low = line.from_search(low)
    middle = {"0.x": line.from_search(0.5 * (low + high))}
    search = BracketRefinement(line, middle, [(middle, 1.0)])
    asked = []
    for _ in range(5):
        points = search.ask(2)
        search.tell(points, [10.0 if p["0.x"] == at_low else 0.0 for p in points])
        asked += [p["0.x"] for p in points]
    assert asked.count(at_low) == 1


def test_a_box_of_choices_and_fixed_values_is_searched_by_tpe_alone() -> None:
    """No continuous value to move (a choice beside a value whose range is one point): the
    falsifier has no local phase and spends the whole budget on TPE, without error."""
    from fault_scenarios.campaigns.falsifier import Falsifier, FalsifierParams

    dimensions = [Dimension("0.motor", choices=(0, 1, 2)), Dimension("0.x", 0.5, 0.5)]
    falsifier = Falsifier(dimensions, FalsifierParams(), 20, seed=5)
    for _ in range(10):
        points = falsifier.ask(2)
        falsifier.tell(points, [float(p["0.motor"]) for p in points])
    assert falsifier.refinement is None


def _box(scenario: str) -> list[Dimension]:
    return search_space(resolve_scenario(scenario, {}).build())


def test_the_severest_faults_are_every_magnitude_at_its_largest_of_either_sign() -> None:
    """From the scenario files' supports: an eye jerk of up to 2 mm (its trigger drawn, twice),
    an encoder drift of +-0.3 mm/s (both signs), a registration error of up to 1 mm (once: the
    box has nothing else to draw), a stuck encoder (no magnitude: none)."""
    (jerk, _trigger) = _box("eye-jerk-v1")
    assert severest_points(_box("eye-jerk-v1"), 2) == [{jerk.key: 0.002}] * 2
    drift = _box("encoder-drift-v1")[1]
    assert drift.key == "0.rate_m_s"
    points = severest_points(_box("encoder-drift-v1"), 2)
    assert [drift.from_search(p[drift.key]) for p in points] == pytest.approx([3e-4, -3e-4])
    (offset,) = _box("registration-offset-v1")
    assert severest_points([offset], 2) == [{offset.key: 1e-3}]
    assert severest_points(_box("encoder-stuck-v1"), 2) == []
    assert len(severest_points(_box("encoder-drift-v1"), 1)) == 1


def test_the_gaussian_process_tries_the_severest_faults_first() -> None:
    """Its first batch: the slip at its fastest (2.5 mm/s), the motor, duration and onset
    drawn; then the start-up design's uniform draws."""
    from fault_scenarios.campaigns.gp_optimizer import GpOptimizer
    from fault_scenarios.campaigns.study_optimizer import StudyParams

    dimensions = _box("motor-slip-rare-v1")
    gp = GpOptimizer(dimensions, StudyParams(), 11, unscored=1e3)
    first = gp.ask(2)
    assert [p["0.speed_m_s"] for p in first] == [0.0025, 0.0025]
    assert first[0] != first[1], "the values left out are drawn anew"
    gp.tell(first, [0.1e-3, 0.2e-3])
    gp.ask(2)
    fixed = [t.system_attrs.get("fixed_params") for t in gp.study.trials]
    assert fixed == [{"0.speed_m_s": 0.0025}] * 2 + [None] * 2, "then the uniform start-up"


@given(
    low=st.floats(-1e-2, 1e-2),
    width=st.floats(1e-6, 2e-2),
    spans=st.booleans(),
)
def test_the_severest_point_is_each_magnitudes_bound_of_larger_size(
    low: float, width: float, spans: bool
) -> None:
    """Any range: the first point is the bound of the larger absolute value (the upper on a
    tie); the second, where the range spans zero, the other bound; a one-signed range beside
    a drawn trigger repeats the first."""
    high = low + width
    if spans:
        low, high = -abs(low) - 1e-6, abs(high) + 1e-6
    magnitude = Dimension("0.x", low, high)
    trigger = Dimension("0.trigger", 0.1, 0.9, magnitude=False)
    points = severest_points([magnitude, trigger], 2)
    larger = high if abs(high) >= abs(low) else low
    other = low if larger == high else high
    expected = [larger, other] if low < 0.0 < high else [larger, larger]
    assert [magnitude.from_search(p["0.x"]) for p in points] == pytest.approx(
        expected, rel=1e-9, abs=1e-15
    )
    assert all(set(p) == {"0.x"} for p in points), "the trigger is left to draw"
    assert len(severest_points([magnitude, trigger], 1)) == 1
    single = Dimension("0.y", 2.0, 2.0)
    assert len(severest_points([magnitude, single], 2)) == (2 if low < 0.0 < high else 1)
