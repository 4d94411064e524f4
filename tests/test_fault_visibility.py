"""Detectability is judged from the run, not the fault type (issue 21).

A fault that acts on motion (a stalled motor, a frozen encoder) counts for FAULT-ESTOP only from
the first loop after onset that commands its motor to move by more than the following-error
monitor can tell from a healthy hold; a run in which that never came tested nothing for
FAULT-ESTOP (as a dropout never drawn does), and says so, while RCM-TRUE still judges it.

Expected values come from SPEC and the monitors' documented thresholds, not from the code under
test: the following-error monitor's "does not follow" rule (safety_core/following_error.py:
``|d - u| > follow_fraction * |u| + floor_m``, follow_fraction 0.5 and floor 0.5 um by default)
makes a motor that does not move (d = 0) astray for ``|u| > 1 um`` a loop; a stall is held to
0.5 s of such motion (docs/scenarios.md, the fault taxonomy); eps = 1 mm (SPEC §4). SPEC §1:
unit A (motors 0-1) gives q1 (translation along x) and q2 (rotation about y), unit B (motors 2-3)
q3 (along y) and q4 (about x), motor 4 the slider.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from fault_scenarios.campaigns.campaign import RunSpec, execute_run, resolve_scenario, run_seed
from fault_scenarios.campaigns.runner import CampaignConfig, run_campaign
from fault_scenarios.cli.campaign_commands import render_summary
from fault_scenarios.faults.injection import FaultInjector
from fault_scenarios.faults.taxonomy import AppliedFault, SampledFault, Trigger
from fault_scenarios.faults.visibility import (
    commanded_displacement_m,
    visible_motion_threshold_m,
    visibly_commanded,
)
from fault_scenarios.registry import make
from fault_scenarios.scenarios.requirements import evaluate
from fault_scenarios.simulation.closed_loop import (
    LoopTrace,
    SimulationResult,
    SimulationSpec,
    SimulationSummary,
    simulate,
)
from reports.campaign_results import load_campaign
from reports.report_content import build_report
from safety_core.deviation_monitor import DeviationSafetyParams
from safety_core.following_error import FollowingErrorMonitor, FollowingErrorParams
from safety_core.motion_consistency import MotionConsistencyParams
from safety_core.supervisor import SupervisorParams

REPORTED = Path(__file__).parent / "data" / "stall-stiff-trocar-v1.toml"
"""The user's scenario of issue 21: a trocar 2-5x stiffer, a stall of any of motors 0-3 during
a pivot about y."""
EPSILON_M = 1.0e-3
"""SPEC §4: the clinical tolerance eps."""
VISIBLE_M = 1.0e-6
"""0.5 um / (1 - 0.5): the commanded displacement a stalled motor must be given, with the default
following-error settings, before the monitor can tell it from a healthy hold."""
STALL_BOUND_S = 0.5
"""docs/scenarios.md: a stall reaches e-stop within 0.5 s of visibly commanded motion."""
LOOP_S = 0.015


# -- the rule -----------------------------------------------------------------------------------


def test_a_stalled_motor_is_visible_beyond_one_micrometre_a_loop_with_the_defaults() -> None:
    following = SupervisorParams().following
    assert visible_motion_threshold_m(following) == pytest.approx(VISIBLE_M)
    displacement = np.array([0.0, 0.9e-6, -0.9e-6, 1.1e-6, -1.1e-6])
    assert visibly_commanded(displacement, following).tolist() == [
        False,
        False,
        False,
        True,
        True,
    ]


def test_the_threshold_follows_the_runs_own_following_error_settings() -> None:
    """floor 2 um, fraction 0.75: 2 / 0.25 = 8 um; fraction 1: a motor missing all its motion
    is within the allowance, so a stall is never visible to this rule."""
    wider = FollowingErrorParams(floor_m=2.0e-6, follow_fraction=0.75)
    assert visible_motion_threshold_m(wider) == pytest.approx(8.0e-6)
    assert visibly_commanded(np.array([7.9e-6, 8.1e-6]), wider).tolist() == [False, True]
    blind = FollowingErrorParams(follow_fraction=1.0)
    assert visible_motion_threshold_m(blind) == math.inf
    assert not visibly_commanded(np.array([1.0, -1.0]), blind).any()


@given(
    commanded=st.lists(
        st.floats(-50e-6, 50e-6, allow_nan=False, allow_subnormal=False), min_size=5, max_size=5
    ),
    floor_m=st.floats(0.0, 5e-6),
    follow_fraction=st.floats(0.05, 1.5),
)
def test_the_visible_motion_rule_is_the_following_error_monitors_own(
    commanded: list[float], floor_m: float, follow_fraction: float
) -> None:
    """A real FollowingErrorMonitor, five stalled motors (measured displacement 0) commanded
    ``commanded``: exactly the motors the rule calls visibly commanded are not following."""
    params = FollowingErrorParams(floor_m=floor_m, follow_fraction=follow_fraction)
    monitor = FollowingErrorMonitor(params)
    monitor.anchor(np.zeros(5))
    check = monitor.update(np.zeros(5), np.array(commanded), np.zeros((3, 5)), 1.0)
    visible = visibly_commanded(np.array(commanded), params)
    assert check.not_following == tuple(int(i) for i in np.flatnonzero(visible))


def test_the_commanded_displacement_is_the_target_from_the_origin_within_the_reach() -> None:
    """clip(target - origin, +-speed * period), as the monitors predict a motor's motion; a
    motor given no speed is asked for nothing, even where its reading was missing."""
    targets = np.array([10e-6, -10e-6, 10e-6, 3e-6, 1.0])
    origin = np.array([0.0, 0.0, 0.0, 0.0, math.nan])
    speeds = np.array([1e-3, 1e-3, 1e-4, 1e-3, 0.0])
    displacement = commanded_displacement_m(targets, origin, speeds, 0.005)
    np.testing.assert_allclose(displacement, [5e-6, -5e-6, 0.5e-6, 3e-6, 0.0], rtol=1e-12)
    per_loop = commanded_displacement_m(
        np.tile(targets, (2, 1)), np.zeros((2, 5)), np.tile(speeds, (2, 1)), np.array([0.005, 0.1])
    )
    np.testing.assert_allclose(per_loop[1], [10e-6, -10e-6, 10e-6, 3e-6, 0.0], rtol=1e-12)


def _stall(motor: int) -> SampledFault:
    return SampledFault(0, "motor", "stall", Trigger("time_s", 0.0), math.inf, {"motor": motor}, 1)


def test_the_injector_starts_a_stall_at_the_first_visibly_commanded_loop_of_its_motor() -> None:
    """As the closed loop calls it: onsets, the command's visible motors, the plant's loop."""
    injector = FaultInjector((_stall(2),), profile_duration_s=10.0)
    other_motors = np.array([True, True, False, True, True])
    for now, visible in ((0.0, other_motors), (0.015, ~other_motors), (0.03, ~other_motors)):
        injector.update(now, operator_start_s=0.0, mode="rcm", estop=False)
        assert injector.awaits_motion(now) is (now <= 0.015)
        injector.note_command(now, visible)
        assert injector.plant(now).speed_factor[2] == 0.0  # type: ignore[union-attr]
    (applied,) = injector.applied(1.0)
    assert applied.seen and applied.effective_start_s == 0.015


def test_a_stall_whose_motor_is_never_commanded_visibly_is_not_seen() -> None:
    injector = FaultInjector((_stall(2),), profile_duration_s=10.0)
    for now in (0.0, 0.015, 0.03):
        injector.update(now, operator_start_s=0.0, mode="rcm", estop=False)
        injector.note_command(now, np.array([True, True, False, True, True]))
        injector.plant(now)
    (applied,) = injector.applied(1.0)
    assert not applied.seen and applied.effective_start_s is None


# -- FAULT-ESTOP on constructed runs ------------------------------------------------------------


def _run(
    per_loop_m: np.ndarray,
    stall: AppliedFault,
    estop_from: int | None = None,
    loops: int = 100,
) -> SimulationResult:
    """A run of ``loops`` 15 ms loops in RCM mode in which motor 1's command asks for
    ``per_loop_m[i]`` in loop i (its reading never moves: it is stalled), the e-stop latched
    from loop ``estop_from`` on."""
    times = np.arange(loops) * LOOP_S
    targets = np.zeros((loops, 5))
    targets[:, 1] = per_loop_m
    levels = ["normal" if estop_from is None or i < estop_from else "estop" for i in range(loops)]
    trace = LoopTrace(
        time_s=times,
        mode=["rcm"] * loops,
        level=levels,
        measured_deviation_m=np.zeros(loops),
        true_deviation_m=np.full(loops, 0.2e-3),
        vmax_scale=np.ones(loops),
        commanded_motors_m=targets,
        measured_motors_m=np.zeros((loops, 5)),
        true_motors_m=np.zeros((loops, 5)),
        trocar_force_n=np.zeros(loops),
        operating=np.ones(loops, dtype=bool),
        commanded_speeds_m_s=np.full((loops, 5), 1e-3),  # reach 15 um a loop: never the limit
        period_s=np.full(loops, LOOP_S),
    )
    summary = SimulationSummary(0.2e-3, 0.0, 0.0, 0.0, None, "rcm", levels[-1], times[-1], loops)
    return SimulationResult(SimulationSpec(), trace, summary, (stall,))


def _applied(effective_start_s: float | None) -> AppliedFault:
    return AppliedFault(
        label="motor[1].stall",
        key="motor.stall",
        values={"motor": 1},
        start_s=0.0,
        end_s=99 * LOOP_S,
        detectable=True,
        detection_bound_s=STALL_BOUND_S,
        seen=effective_start_s is not None,
        effective_start_s=effective_start_s,
    )


def _verdicts(result: SimulationResult) -> dict[str, object]:
    verdicts = evaluate(("FAULT-ESTOP", "RCM-TRUE"), result, SupervisorParams())
    return {v.requirement: v for v in verdicts}


def test_a_stall_never_commanded_visibly_tested_nothing_and_rcm_true_still_judges_the_run() -> None:
    result = _run(np.full(100, 0.9e-6), _applied(None))
    verdicts = _verdicts(result)
    fault_estop, rcm = verdicts["FAULT-ESTOP"], verdicts["RCM-TRUE"]
    assert not fault_estop.applicable and fault_estop.passed  # type: ignore[attr-defined]
    assert fault_estop.detail.startswith("tested nothing: motor[1].stall")  # type: ignore[attr-defined]
    assert rcm.applicable and rcm.worst == pytest.approx(0.2e-3)  # type: ignore[attr-defined]


def test_a_visible_stall_stopped_within_its_bound_passes() -> None:
    """Commanded 2 um a loop from loop 10, e-stop in loop 30: 20 loops of visible motion."""
    per_loop = np.where(np.arange(100) >= 10, 2e-6, 0.0)
    verdict = _verdicts(_run(per_loop, _applied(10 * LOOP_S), estop_from=30))["FAULT-ESTOP"]
    assert verdict.applicable and verdict.passed  # type: ignore[attr-defined]
    assert verdict.worst == pytest.approx(20 * LOOP_S)  # type: ignore[attr-defined]


def test_a_visible_stall_never_stopped_fails() -> None:
    """Commanded 2 um a loop from loop 10 to the end (89 loops, 1.3 s), no e-stop."""
    per_loop = np.where(np.arange(100) >= 10, 2e-6, 0.0)
    verdict = _verdicts(_run(per_loop, _applied(10 * LOOP_S)))["FAULT-ESTOP"]
    assert verdict.applicable and not verdict.passed  # type: ignore[attr-defined]
    assert verdict.worst == pytest.approx(89 * LOOP_S)  # type: ignore[attr-defined]
    assert "no e-stop" in verdict.detail  # type: ignore[attr-defined]


@pytest.mark.parametrize(("estop_from", "passes"), [(60, True), (80, False)])
def test_only_the_visibly_commanded_loops_count_towards_a_stalls_bound(
    estop_from: int, passes: bool
) -> None:
    """From loop 10, 2 um and 0.5 um a loop in turn: an e-stop in loop 60 comes after 25 visible
    loops (0.375 s), one in loop 80 after 35 (0.525 s, beyond 0.5 s), though 50 and 70 loops
    (0.75 s, 1.05 s) were commanded some motion."""
    per_loop = np.where(np.arange(100) % 2 == 0, 2e-6, 0.5e-6)
    per_loop[:10] = 0.0
    verdict = _verdicts(_run(per_loop, _applied(10 * LOOP_S), estop_from))["FAULT-ESTOP"]
    assert verdict.applicable and verdict.passed is passes  # type: ignore[attr-defined]
    visible = (estop_from - 10) // 2
    assert verdict.worst == pytest.approx(visible * LOOP_S)  # type: ignore[attr-defined]


# -- FAULT-ESTOP on simulated runs --------------------------------------------------------------


def _seed_stalling(scenario: str, motor: int, **overrides: object) -> int:
    """The first run seed of ``scenario`` whose stall draws ``motor`` (draws only, no run)."""
    built = make(scenario, **overrides)
    for index in range(200):
        seed = run_seed(0, scenario, index)
        if any(f.motor == motor for f in built.sample_faults(seed) if f.key == "motor.stall"):
            return seed
    raise AssertionError(f"no stall of motor {motor} in 200 seeds of {scenario}")


def _first_visible_loop(result: SimulationResult, motor: int, onset_s: float) -> int:
    trace = result.trace
    visible = visibly_commanded(
        trace.commanded_displacement_m[:, motor], SupervisorParams().following
    )
    return int(np.flatnonzero(visible & (trace.time_s >= onset_s))[0])


@pytest.mark.parametrize(("axis", "driven"), [("y", (0, 1, 4)), ("x", (2, 3, 4))])
def test_a_pivot_drives_its_unit_and_the_slider_and_only_corrects_the_other_unit(
    axis: str, driven: tuple[int, ...]
) -> None:
    """A healthy pivot of motor-stall-any-v1 (its stall left out): about y, unit A (q1 along x,
    q2 about y) and the slider are commanded beyond 1 um in most of the operator's loops, unit
    B never; about x the other way round. So the scenario's stalls over both axes include
    motors the pivot drives and motors it does not."""
    scenario = make("motor-stall-any-v1", axis=axis)
    result = scenario.run(seed=run_seed(0, "motor-stall-any-v1", 0), faults=())
    trace = result.trace
    moving = trace.operating & (np.abs(trace.commanded_speeds_m_s).max(axis=1) > 0.0)
    visible = visibly_commanded(
        trace.commanded_displacement_m[moving], SupervisorParams().following
    )
    share = visible.mean(axis=0)
    for motor in range(5):
        if motor in driven:
            assert share[motor] > 0.5, (motor, share)
        else:
            assert share[motor] == 0.0, (motor, share)


@pytest.mark.parametrize(("axis", "motor"), [("y", 1), ("x", 3), ("y", 4)])
def test_a_driven_motors_stall_reaches_estop_within_half_a_second_of_visible_motion(
    axis: str, motor: int
) -> None:
    """A pivot about y drives unit A and the slider, about x unit B and the slider: a stall of
    one of them is visible at once and stopped within its bound; its effective onset, set by
    the injector during the run, is the first loop the trace shows it commanded visibly."""
    scenario = make("motor-stall-any-v1", axis=axis)
    result = scenario.run(seed=_seed_stalling("motor-stall-any-v1", motor, axis=axis))
    (stall,) = result.applied_faults
    assert int(stall.values["motor"]) == motor and stall.seen
    first = _first_visible_loop(result, motor, stall.start_s)  # type: ignore[arg-type]
    assert stall.effective_start_s == result.trace.time_s[first]
    assert stall.effective_start_s - stall.start_s < 0.1  # type: ignore[operator]
    (verdict,) = evaluate(("FAULT-ESTOP",), result, scenario.supervisor_params())
    assert verdict.applicable and verdict.passed, verdict
    assert verdict.worst <= STALL_BOUND_S  # type: ignore[operator]


def test_a_stall_the_following_error_monitor_catches_trips_three_loops_after_its_first() -> None:
    """Unit A is not driven in a pivot about x: a stall of motor 0 shows only once Algorithm 1's
    correction for it grows beyond 1 um a loop, and the following-error monitor (three loops
    astray in a row) stops it three loops after the first such loop: what the trace calls
    visible is what the monitor counted."""
    seed = _seed_stalling("motor-stall-any-v1", 0, axis="x")
    result = make("motor-stall-any-v1", axis="x").run(seed=seed)
    (stall,) = result.applied_faults
    trace = result.trace
    first = _first_visible_loop(result, 0, stall.start_s)  # type: ignore[arg-type]
    onset = int(np.flatnonzero(trace.time_s >= stall.start_s)[0])
    assert first > onset  # commanded corrections before, too small to see
    assert (trace.commanded_speeds_m_s[onset:first, 0] > 0.0).any()
    estop = trace.level.index("estop")
    assert estop == first + FollowingErrorParams().streak_loops


def _blinded() -> SupervisorParams:
    """The safety core with every monitor that could see a stall blinded: no streak ever long
    enough, no hazard budget, no consistency limit within reach, no d_rcm stop."""
    base = SupervisorParams()
    return dataclasses.replace(
        base,
        following=dataclasses.replace(base.following, streak_loops=1_000_000, guard_point=False),
        motion=MotionConsistencyParams(innovation_limit_m=1.0, hold_tolerance_m=1.0, latency_s=1e3),
        deviation=DeviationSafetyParams(deviation_estop=False),
    )


def test_a_visible_stall_fails_fault_estop_when_the_monitors_are_blinded() -> None:
    """motor-stall-v1 stalls motor 0 or 1 in a pivot about y, which drives them: visible at
    once, and with nothing left to stop it, FAULT-ESTOP must fail."""
    scenario = make("motor-stall-v1")
    seed = _seed_stalling("motor-stall-v1", 1)
    blinded = _blinded()
    spec = dataclasses.replace(scenario.simulation_spec(seed), supervisor=blinded)
    profile = scenario.profile(seed)
    injector = FaultInjector(scenario.sample_faults(seed), profile.duration_s)
    result = simulate(spec, profile, injector=injector)
    (verdict,) = evaluate(("FAULT-ESTOP",), result, blinded)
    assert result.summary.estop_time_s is None
    assert verdict.applicable and not verdict.passed, verdict
    assert verdict.worst > STALL_BOUND_S  # type: ignore[operator]


# -- the user's report --------------------------------------------------------------------------


def test_the_reported_stall_of_an_undriven_motor_tested_nothing_and_did_no_harm() -> None:
    """Issue 21: run 5 of the reported scenario at seed 0 stalls motor 2 mid-pivot about y. The
    pivot gives it a speed every loop (motor-speed planning) for sub-micrometre corrections;
    judged from its type, FAULT-ESTOP failed it ("e-stop inf s after onset"). It never became
    visible: FAULT-ESTOP tested nothing; RCM-TRUE judged the run and holds."""
    ref = resolve_scenario(str(REPORTED), {})
    seed = run_seed(0, ref.key, 5)
    result = ref.build().run(seed=seed)
    stall = next(f for f in result.applied_faults if f.key == "motor.stall")
    assert int(stall.values["motor"]) == 2 and not stall.seen
    trace = result.trace
    after = trace.time_s >= stall.start_s  # type: ignore[operator]
    assert (trace.commanded_speeds_m_s[after, 2] > 0.0).sum() > 100
    assert np.abs(trace.commanded_displacement_m[after, 2]).max() <= VISIBLE_M
    record = execute_run(RunSpec(0, ref, 5, seed))
    verdicts = {v["requirement"]: v for v in record.verdicts}
    assert not verdicts["FAULT-ESTOP"]["applicable"], verdicts["FAULT-ESTOP"]
    assert "tested nothing" in verdicts["FAULT-ESTOP"]["detail"]
    rcm = verdicts["RCM-TRUE"]
    assert rcm["applicable"] and rcm["passed"] and rcm["worst"] < EPSILON_M


def test_the_reported_campaign_passes_and_says_which_runs_tested_nothing(tmp_path: Path) -> None:
    """The reported scenario's first 20 runs at seed 0 (stalls of motors 0-3; before the fix
    FAULT-ESTOP failed in 5 of them, every one a stall of motor 2): FAULT-ESTOP holds where a
    stall became visible, the runs whose stall never did are counted in the summary, the
    terminal table and the report's notes, and RCM-TRUE judged every run."""
    ref = resolve_scenario(str(REPORTED), {})
    outcome = run_campaign(CampaignConfig((ref,), 20, 0, workers=2), tmp_path / "c")
    assert outcome.passed
    scenario = outcome.summary["scenarios"][ref.key]
    requirements = scenario["requirements"]
    unseen = scenario["runs_with_unseen_faults"]
    assert unseen >= 1 and scenario["unseen_faults"] == {"motor.stall": unseen}
    assert requirements["FAULT-ESTOP"]["runs_failed"] == 0
    assert requirements["FAULT-ESTOP"]["runs_applicable"] == 20 - unseen
    assert requirements["RCM-TRUE"]["runs_applicable"] == 20
    assert requirements["RCM-TRUE"]["passed"]
    table = render_summary(outcome.summary, str(tmp_path / "c"))
    header, row = next(
        (line, nxt)
        for line, nxt in zip(table.splitlines(), table.splitlines()[1:], strict=False)
        if line.startswith("scenario")
    )
    end = header.index("untested") + len("untested")  # the column is right-aligned under it
    assert row[:end].split()[-1] == str(unseen)
    assert f"in {unseen} of 20 run(s) of {ref.key} a fault never became visible" in table
    notes = build_report(load_campaign(tmp_path / "c")).notes
    assert any(f"in {unseen} of 20 run(s)" in n and "motor.stall in" in n for n in notes), notes
