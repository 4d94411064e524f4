"""Insertion with OCT depth tracking: tissue and OCT models, the programmed workflow in the
closed loop, the paper's shape (Figs. 13-14) and the insertion requirements."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fault_scenarios.scenarios.registry import make
from fault_scenarios.scenarios.requirements import evaluate
from fault_scenarios.simulation.closed_loop import SimulationResult
from plant_models.oct_imaging import OctParams, OctScanner, VolumeFault
from plant_models.tissue import TISSUES, TissueParams, sample_tissue, tissue_step
from safety_core.insertion_workflow import InsertionWorkflowParams
from safety_core.safety_states import Mode

STEP_M = InsertionWorkflowParams().step_m

# -- tissue -------------------------------------------------------------------------------------


def _ramp(params: TissueParams, seed: int, to_m: float = 600e-6, step_m: float = 1.5e-6):
    rng = np.random.default_rng(seed)
    state = sample_tissue(params, rng)
    rows = []
    for z in np.arange(-50e-6, to_m, step_m):
        before = state
        state = tissue_step(state, float(z), rng, params)
        rows.append((float(z), before, state))
    return rows


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), tissue=st.sampled_from(sorted(TISSUES)))
def test_tissue_deforms_until_the_puncture_force_then_the_depth_follows_the_tip(
    seed: int, tissue: str
) -> None:
    """Before puncture the surface goes with the tip (no depth) and pushes back with
    surface / C; puncture comes at the run's puncture force; after it the depth lags the tip by
    at most the largest grip deflection."""
    params = TISSUES[tissue]
    rows = _ramp(params, seed)
    punctures = [
        i for i, (_, before, after) in enumerate(rows) if after.punctured and not before.punctured
    ]
    assert len(punctures) == 1
    for z, _, state in rows[: punctures[0]]:
        assert state.depth_m == 0.0
        assert state.surface_m == pytest.approx(max(0.0, z))
        assert state.force_n < state.puncture_force_n
    z, before, _ = rows[punctures[0]]
    assert z / before.compliance_m_per_n >= before.puncture_force_n
    largest_grip = 3.0 * params.grip_force_n * before.compliance_m_per_n
    for z, _, state in rows[punctures[0] :]:
        assert 0.0 <= z - state.depth_m <= largest_grip + 1e-12


def _depth_scatter_um(params: TissueParams, seeds: range) -> float:
    """Residual of the depth about its straight line after puncture, averaged over runs."""
    residuals = []
    for seed in seeds:
        rows = [(z, s.depth_m) for z, _, s in _ramp(params, seed, step_m=STEP_M) if s.punctured]
        z, depth = np.array(rows).T
        fit = np.polyfit(z, depth, 1)
        residuals.append(float(np.std(depth - np.polyval(fit, z))))
    return float(np.mean(residuals)) * 1e6


def test_the_compliant_retina_scatters_the_depth_more_than_the_phantom() -> None:
    """Figs. 13-14: depth is noisier in the pig eye (2.0 mm/N) than in the phantom (0.67)."""
    pig = _depth_scatter_um(TISSUES["pig-eye"], range(8))
    phantom = _depth_scatter_um(TISSUES["phantom"], range(8))
    assert pig > 2.0 * phantom, (pig, phantom)


def test_a_stiffer_tissue_punctures_after_less_deformation() -> None:
    params = TISSUES["pig-eye"]

    def deformation_at_puncture(factor: float) -> float:
        rng = np.random.default_rng(3)
        state = sample_tissue(params, rng)
        for z in np.arange(0.0, 300e-6, 0.5e-6):
            state = tissue_step(state, float(z), rng, params, stiffness_factor=factor)
            if state.punctured:
                return float(z)
        return math.inf

    assert (
        deformation_at_puncture(4.0) < deformation_at_puncture(1.0) < deformation_at_puncture(0.25)
    )


# -- OCT --------------------------------------------------------------------------------------


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), distance=st.floats(-300e-6, 500e-6))
def test_a_volume_arrives_after_scan_and_processing_stamped_mid_scan_within_the_error(
    seed: int, distance: float
) -> None:
    params = OctParams()
    scanner = OctScanner(params, np.random.default_rng(seed))
    assert scanner.request(1.0)
    assert not scanner.request(1.1), "one volume at a time"
    arrived = None
    for now in np.arange(1.0, 6.0, 0.015):
        scanner.observe(float(now), distance)
        if scanner.latest() is not None:
            arrived = float(now)
            break
    assert arrived is not None
    ready = 1.0 + params.scan_s + params.processing_s
    assert (
        ready - params.processing_jitter_s - 0.015
        <= arrived
        <= ready + params.processing_jitter_s + 0.015
    )
    reading, stamp = scanner.latest()  # type: ignore[misc]
    assert stamp == pytest.approx(1.0 + 0.5 * params.scan_s)
    assert abs(reading - distance) <= params.max_depth_error_m
    assert params.scan_s == pytest.approx(128 * 512 / 27_000)


def test_lost_volumes_never_arrive_and_an_engine_off_loses_those_in_flight() -> None:
    params = OctParams()
    scanner = OctScanner(params, np.random.default_rng(0))
    scanner.request(0.0, VolumeFault(lost=True))
    for now in np.arange(0.0, 4.0, 0.015):
        scanner.observe(float(now), 1e-4)
    assert scanner.latest() is None
    scanner.request(4.0)
    for now in np.arange(4.0, 4.0 + params.scan_s + 0.1, 0.015):
        scanner.observe(float(now), 1e-4)  # scanned, now processing
    scanner.observe(4.0 + params.scan_s + 0.12, 1e-4, delivering=False)
    for now in np.arange(4.0 + params.scan_s + 0.13, 9.0, 0.015):
        scanner.observe(float(now), 1e-4)
    assert scanner.latest() is None and math.isinf(scanner.age_s(9.0))


# -- the closed loop ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def insertions() -> dict[str, SimulationResult]:
    return {
        tissue: make("paper-insertion-v1", tissue=tissue).run(seed=2)
        for tissue in ("phantom", "pig-eye")
    }


def _advances_at_volumes(result: SimulationResult) -> np.ndarray:
    insertion = result.insertion
    assert insertion is not None
    readings = insertion.oct_distance_m
    new = np.isfinite(readings) & np.isfinite(insertion.slider_advance_m)
    new[1:] &= readings[1:] != readings[:-1]
    return insertion.slider_advance_m[new]


@pytest.mark.parametrize("tissue", ["phantom", "pig-eye"])
def test_the_workflow_calibrates_then_steps_20_um_with_a_volume_after_each(
    insertions: dict[str, SimulationResult], tissue: str
) -> None:
    result = insertions[tissue]
    advances = _advances_at_volumes(result)
    calibration = InsertionWorkflowParams().calibration_volumes
    assert np.all(np.abs(advances[:calibration]) < 1e-7), "the slider waits for five volumes"
    steps = np.diff(advances[calibration - 1 :])
    # A volume that the vote has not confirmed yet (a candidate) is followed by another one at
    # the same place before the next step.
    steps = steps[np.abs(steps) > 1e-7]
    assert len(steps) >= 10
    # Every step but the last is the paper's 20 um; the last is shortened to end on the target.
    assert np.all(np.abs(steps[:-1] - STEP_M) < 1.5e-6), steps * 1e6
    assert 0.0 < steps[-1] < STEP_M + 1.5e-6
    trace = result.trace
    inside = [i for i, m in enumerate(trace.mode) if m == Mode.INSERTION.value]
    moved = np.abs(trace.true_motors_m[inside, :4] - trace.true_motors_m[inside[0], :4])
    assert moved.max() < 1e-7, "only the slider moves"


@pytest.mark.parametrize("tissue", ["phantom", "pig-eye"])
def test_the_insertion_reaches_its_target_depth_linearly_and_meets_its_requirements(
    insertions: dict[str, SimulationResult], tissue: str
) -> None:
    """Figs. 13-14: depth roughly linear in motor advance once punctured; the program stops
    near its target, short of the hard limit; the surface deformed first, so puncture came
    after the program assumed it."""
    result = insertions[tissue]
    insertion = result.insertion
    assert insertion is not None and insertion.final_phase == "done"
    target = insertion.target_depth_m
    assert abs(insertion.final_depth_m - target) <= 25e-6
    assert np.nanmax(insertion.tip_depth_m) < insertion.hard_limit_m
    punctured = np.nan_to_num(insertion.tip_depth_m) > 0.0
    slope = np.polyfit(insertion.slider_advance_m[punctured], insertion.tip_depth_m[punctured], 1)[
        0
    ]
    assert 0.9 <= slope <= 1.1
    assert insertion.assumed_puncture_advance_m < insertion.punctured_advance_m  # type: ignore[operator]
    scenario = make("paper-insertion-v1", tissue=tissue)
    verdicts = evaluate(scenario.requirements, result, result.spec.supervisor)
    applicable = {v.requirement for v in verdicts if v.applicable}
    assert {"DEPTH-LIMIT", "INSERTION-LATERAL", "INSERTION-Q5"} <= applicable
    assert all(v.passed for v in verdicts), [v for v in verdicts if not v.passed]


def test_the_depth_requirements_fail_on_what_really_happened(
    insertions: dict[str, SimulationResult],
) -> None:
    """The verdicts read the plant's truth: a tip pushed past the hard limit, a sideways slide
    and an OCT gone stale without an e-stop each fail their requirement."""
    result = insertions["pig-eye"]
    insertion = result.insertion
    assert insertion is not None
    supervisor = result.spec.supervisor
    inside = np.array([m == Mode.INSERTION.value for m in result.trace.mode])
    deep = dataclasses.replace(insertion, tip_depth_m=insertion.tip_depth_m + 60e-6)
    sideways = dataclasses.replace(
        insertion, lateral_tip_m=np.where(inside, 30e-6, insertion.lateral_tip_m)
    )
    stale = dataclasses.replace(
        insertion, oct_age_s=np.where(inside, supervisor.oct.max_age_s + 1.0, 0.0)
    )
    for broken, requirement in (
        (deep, "DEPTH-LIMIT"),
        (sideways, "INSERTION-LATERAL"),
        (stale, "OCT-STALE-ESTOP"),
    ):
        (verdict,) = evaluate(
            [requirement], dataclasses.replace(result, insertion=broken), supervisor
        )
        assert verdict.applicable and not verdict.passed, verdict


def test_an_oct_that_stops_delivering_trips_the_estop_within_its_bound() -> None:
    scenario = make("oct-off-v1")
    result = scenario.run(seed=5)
    verdicts = {
        v.requirement: v for v in evaluate(scenario.requirements, result, result.spec.supervisor)
    }
    assert verdicts["FAULT-ESTOP"].applicable and verdicts["FAULT-ESTOP"].passed
    assert verdicts["OCT-STALE-ESTOP"].passed
    assert result.summary.estop_time_s is not None


@pytest.mark.parametrize("seed", [0, 1])
def test_oct_outliers_never_drive_the_tip_past_the_hard_limit(seed: int) -> None:
    scenario = make("oct-outlier-v1")
    result = scenario.run(seed=seed)
    (verdict,) = evaluate(["DEPTH-LIMIT"], result, result.spec.supervisor)
    assert verdict.passed, verdict


def test_eye_motion_during_insertion_is_a_hazard_the_monitors_cannot_see() -> None:
    """In vivo, breathing moves the retina across the needle by tens of um: the lateral-motion
    requirement fails, as it must be reported, rather than being hidden."""
    scenario = make("insertion-eye-motion-v1")
    result = scenario.run(seed=1)
    (verdict,) = evaluate(["INSERTION-LATERAL"], result, result.spec.supervisor)
    assert verdict.applicable and not verdict.passed


@pytest.mark.parametrize("tissue", ["phantom", "pig-eye"])
def test_lambda_follows_the_slider_so_the_measured_deviation_stays_put(
    insertions: dict[str, SimulationResult], tissue: str
) -> None:
    """Hundreds of small steps of a slider that lags its targets: lambda follows the slider's
    target from where insertion began, so d_rcm does not creep (it once grew 37 um)."""
    trace = insertions[tissue].trace
    inside = np.array([m == Mode.INSERTION.value for m in trace.mode])
    assert np.nanmax(trace.measured_deviation_m[inside]) < 5e-6


@pytest.mark.parametrize("seed", [1, 4])
def test_a_much_softer_tissue_is_held_at_the_limit_not_punctured_past_it(
    tmp_path, seed: int
) -> None:  # type: ignore[no-untyped-def]
    """Ten times softer than the retina: the tip presses the surface a long way before it
    punctures, and the surface then springs back around it. The depth bound counts what the
    pressing stored, so the slider is held before the jump could pass the hard limit."""
    from fault_scenarios.scenarios.fault_scenario import FaultScenario
    from fault_scenarios.scenarios.scenario_file import load_scenario_file

    path = tmp_path / "soft.toml"
    path.write_text(
        'id = "tissue-soft-v1"\n[task]\nprofile = "insertion"\nlambda = 0.7\n'
        "[plant]\neye_motion = false\n"
        '[[faults]]\nchannel = "tissue"\ntype = "stiffness"\ntrigger = { mode = "insertion" }\n'
        "duration_s = 1000.0\nfactor = 0.1\n"
    )
    scenario = FaultScenario(load_scenario_file(path))
    result = scenario.run(seed=seed)
    (verdict,) = evaluate(["DEPTH-LIMIT"], result, result.spec.supervisor)
    assert verdict.applicable and verdict.passed, verdict


# -- the program alone --------------------------------------------------------------------------

SCAN_S = InsertionWorkflowParams().volume_scan_s


class _Program:
    """The workflow fed records by hand: a slider that arrives where it is sent, volumes that
    arrive when the test says."""

    def __init__(self) -> None:
        from safety_core.insertion_workflow import InsertionWorkflow

        self.workflow = InsertionWorkflow(
            InsertionWorkflowParams(), np.array([0.0, 0.0, -1.0]), 0.015
        )
        self.now, self.slider, self.volumes, self.stamp = 0.0, 0.0, 0, math.nan

    def loop(self, distance: float, confirmed: bool = True):  # type: ignore[no-untyped-def]
        from safety_core.safety_states import SafetyLevel

        output = self.workflow.step(
            self.now,
            Mode.INSERTION,
            SafetyLevel.NORMAL,
            distance,
            self.volumes,
            self.slider,
            self.stamp,
            confirmed,
        )
        self.slider += -output.master[2] * 0.015  # the needle points down
        self.now += 0.015
        return output

    def volume(self, scanned_from: float) -> None:
        self.volumes += 1
        self.stamp = scanned_from + 0.5 * SCAN_S


def _calibrated() -> _Program:
    program = _Program()
    for _ in range(InsertionWorkflowParams().calibration_volumes):
        program.loop(300e-6)
        program.volume(program.now)
    return program


def test_the_program_decides_only_on_a_confirmed_volume_scanned_after_the_step() -> None:
    program = _calibrated()
    first = program.loop(300e-6)
    assert first.phase.value == "approaching" and any(first.master), "the first step starts"
    while any(program.loop(300e-6).master):
        pass
    step_end = program.now
    assert program.slider == pytest.approx(20e-6, abs=1e-7)
    program.volume(step_end - 0.2)  # began scanning during the step: not the volume after it
    assert not any(program.loop(280e-6).master)
    program.volume(step_end + 0.1)
    assert not any(program.loop(280e-6, confirmed=False).master), "waits for confirmation"
    assert not any(program.loop(10e-6, confirmed=False).master)
    assert program.workflow.phase.value == "approaching", "no puncture on an unconfirmed depth"
    assert any(program.loop(280e-6).master), "the next step"


def test_the_program_asks_for_each_volume_once_and_again_after_a_timeout() -> None:
    program = _calibrated()
    while any(program.loop(300e-6).master) or program.slider < 1e-9:
        pass
    requests = [program.loop(280e-6).request_volume for _ in range(int(2.8 / 0.015))]
    assert requests[0] and not any(requests[1:]), "once"
    later = [program.loop(280e-6).request_volume for _ in range(int(0.3 / 0.015))]
    assert sum(later) == 1, "again after the timeout"


def test_each_oct_outlier_has_its_own_size_and_sign() -> None:
    from fault_scenarios.faults.distributions import Fixed
    from fault_scenarios.faults.injection import FaultInjector
    from fault_scenarios.faults.taxonomy import FaultSpec, Trigger

    spec = FaultSpec(
        "oct",
        "garbage",
        Trigger("time_s", 0.0),
        Fixed(1000.0),
        {"outlier_probability": Fixed(1.0), "outlier_m": Fixed(100e-6)},
    )
    injector = FaultInjector([spec.sample(np.random.default_rng(0), 0)], 100.0)
    injector.update(1.0, 0.0, "insertion", False)
    sizes = np.array([injector.oct_volume(1.0 + k).outlier_m for k in range(200)])
    assert np.all((np.abs(sizes) >= 25e-6) & (np.abs(sizes) <= 100e-6))
    assert (sizes > 0).any() and (sizes < 0).any()
    assert np.std(np.abs(sizes)) > 15e-6, "not one size for the whole run"


def test_lateral_motion_is_measured_from_the_first_contact(
    insertions: dict[str, SimulationResult],
) -> None:
    insertion = insertions["phantom"].insertion
    assert insertion is not None
    touching = np.nan_to_num(insertion.tip_distance_m, nan=1.0) <= 0.0
    first = int(np.argmax(touching))
    assert np.all(np.isnan(insertion.lateral_tip_m[:first]))
    assert np.all(np.isfinite(insertion.lateral_tip_m[first:]))


def test_a_target_depth_without_margin_to_the_hard_limit_is_refused(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from fault_scenarios.scenarios.scenario_file import load_scenario_file
    from safety_core.validation import ConfigError

    path = tmp_path / "deep.toml"
    path.write_text('id = "deep-v1"\n[task]\nprofile = "insertion"\ntarget_depth_m = 190e-6\n')
    with pytest.raises(ConfigError, match=r"task\.target_depth_m"):
        load_scenario_file(path)
