"""Tests written to kill mutmut survivors of ``safety_core/``: each survivor of the mutation
run that changed a behaviour the suite did not see gets a test here, named after the behaviour
it checks. The expectations come from SPEC.md §3-§5, docs/state_machine.md and the specified
design in the module docstrings (eps = 1 mm, the 50 um out-of-eye depth, three settle loops of
45 ms, the 7.5 ms clock tolerance, five solver failures, the scale bounding every motor speed,
config errors naming their field), never from re-running the code under test. The tests drive
the supervisor on the exact plant of ``tests/exact_plant.py``, or check a monitor or a
parameter object directly.
"""

from __future__ import annotations

import dataclasses
import math
import types

import numpy as np
import pytest

from safety_core.deviation_monitor import DeviationSafetyParams
from safety_core.encoder_monitor import EncoderMonitorParams, EncoderReading
from safety_core.following_error import FollowingErrorParams
from safety_core.input_shaping import SpeedLimits
from safety_core.loop_watchdog import WatchdogParams
from safety_core.needle_motion import StepOutcome
from safety_core.oct_monitor import OctReading
from safety_core.rcm_controller import RcmControllerParams
from safety_core.safety_states import Command, EStopCause, Mode, SafetyLevel
from safety_core.supervisor import SupervisorParams
from safety_core.validation import ConfigError
from tests.exact_plant import BLIND_MOTION, DT, NOMINAL, Bench, Readings

PIVOT = (0.0, 0.0, 0.0, 0.0, math.radians(2.0))
FAST_PIVOT = (0.0, 0.0, 0.0, 0.0, math.radians(12.0))
SHOVE_M = 15.0e-6
"""A shove per loop the encoder monitor finds plausible (under its 22 um allowance)."""


# -- helpers -------------------------------------------------------------------------------------


def _drive_off_until_tripped(bench: Bench, command: Command | None = None) -> None:
    """Shove motor 1 a little every loop until d_rcm >= eps trips the e-stop (the motion
    monitors are blinded, so that the deviation monitor is the one that acts)."""
    for _ in range(400):
        bench.plant.shove(0, SHOVE_M)
        record = bench.loop(command=command)
        if EStopCause.RCM_DEVIATION in record.present_causes:
            return
    raise AssertionError("d_rcm never reached eps")


def _into_insertion(bench: Bench) -> None:
    """Insert 3 mm in RCM mode, come to rest, scan two volumes 0.3 mm above the retina and
    switch to insertion (the tip within 0.5 mm of the retina [paper])."""
    bench.into_rcm(insert_m=3e-3)
    assert not bench.run(30).command.moving
    bench.scan(0.3e-3)
    assert bench.loop(command=Command.TO_INSERTION).mode is Mode.INSERTION


def _missing(motor: int):
    def corrupt(readings: Readings) -> Readings:
        readings[motor] = None
        return readings

    return corrupt


# -- rcm_deviation: when it has cleared --------------------------------------------------------


def test_a_deviation_that_returns_after_a_reregistration_waits_for_another_one() -> None:
    """docs: rcm_deviation clears once x_rcm is re-registered *since it tripped*; a cause on
    its rising edge restarts its clearing condition. A deviation that trips again after the
    re-registration (for a single loop, while still latched) is not cleared by it."""
    bench = Bench(BLIND_MOTION)
    bench.into_rcm(insert_m=2.2e-3)
    _drive_off_until_tripped(bench)
    assert bench.loop(command=Command.REGISTER).command_result.accepted
    # Off the new x_rcm until d_rcm >= eps again: a new rising edge, still in e-stop.
    for _ in range(400):
        bench.plant.shove(0, SHOVE_M)
        again = bench.loop()
        if EStopCause.RCM_DEVIATION in again.present_causes:
            break
    assert EStopCause.RCM_DEVIATION in again.new_causes
    assert again.level is SafetyLevel.ESTOP
    bench.plant.shove(0, -SHOVE_M)  # back where d_rcm < eps: the cause is absent, not cleared
    back = bench.loop()
    assert EStopCause.RCM_DEVIATION not in back.present_causes
    refused = bench.loop(command=Command.RESET)
    assert not refused.command_result.accepted
    assert "rcm_deviation" in refused.command_result.reason


def test_a_reregistration_in_the_loop_the_deviation_trips_clears_it() -> None:
    """docs: `register` in e-stop re-registers x_rcm at the current pose and clears
    rcm_deviation. Registered in the very loop d_rcm >= eps trips (the command is handled
    after the monitors), it is a re-registration since the trip."""
    bench = Bench(BLIND_MOTION)
    bench.into_rcm(insert_m=2.2e-3)
    _drive_off_until_tripped(bench, command=Command.REGISTER)
    tripped = bench.records[-1]
    assert EStopCause.RCM_DEVIATION in tripped.new_causes
    assert tripped.command_result.accepted, tripped.command_result.reason
    reset = bench.loop(command=Command.RESET)
    assert reset.command_result.accepted, reset.command_result.reason
    assert reset.level is not SafetyLevel.ESTOP


def test_a_deviation_clears_once_the_needle_is_measured_out_of_the_eye() -> None:
    """docs: rcm_deviation clears when the tip is measured at most 50 um past x_rcm. With
    x_rcm registered at the tip and the needle not inserted, a deviation that has gone again
    clears without a re-registration."""
    bench = Bench(BLIND_MOTION)
    bench.into_rcm()
    _drive_off_until_tripped(bench)
    bench.plant.shove(0, -SHOVE_M)
    assert EStopCause.RCM_DEVIATION not in bench.loop().present_causes
    reset = bench.loop(command=Command.RESET)
    assert reset.command_result.accepted, reset.command_result.reason


# -- the settle loops: three clean loops, not two, not four ------------------------------------


def test_a_motion_inconsistency_clears_after_exactly_three_consistent_loops() -> None:
    """docs: motion_inconsistent clears when the filter agrees with the encoders (innovation
    within its limit, no holding motor straying) for 3 loops (SETTLE_LOOPS, 45 ms)."""
    params = SupervisorParams(following=BLIND_MOTION.following)
    limit = params.motion.innovation_limit_m
    bench = Bench(params)
    bench.into_rcm(insert_m=2e-3)
    bench.plant.step_fraction[4] = 0.0  # a stalled slider, seen by the Kalman filter alone
    for _ in range(60):
        if EStopCause.MOTION_INCONSISTENT in bench.loop((0.0, 0.0, -1e-3, 0.0, 0.0)).new_causes:
            break
    assert bench.records[-1].active_causes == {EStopCause.MOTION_INCONSISTENT}
    # Holding, the filter's innovation decays; the first loop within the limit is good loop 1.
    for _ in range(200):
        record = bench.loop()
        if record.max_innovation_m <= limit and not record.present_causes:
            break
    assert record.max_innovation_m <= limit
    refused = bench.loop(command=Command.RESET)
    assert not refused.command_result.accepted, "two consistent loops are not three"
    assert "motion_inconsistent" in refused.command_result.reason
    accepted = bench.loop(command=Command.RESET)
    assert accepted.command_result.accepted, accepted.command_result.reason


def test_an_invalid_clock_clears_after_exactly_three_good_loops() -> None:
    """docs: clock_invalid trips when the loop clock disagrees with the measured period by
    7.5 ms, and clears when the clock advances by the measured period for 3 loops."""
    bench = Bench()
    bench.into_rcm()
    # The plant ran 15 ms but the host reports 25 ms: 10 ms apart, one late loop (no overrun).
    tripped = bench.loop(loop_time_s=0.025, period_s=DT)
    assert tripped.present_causes == {EStopCause.CLOCK_INVALID}
    bench.run(1)
    refused = bench.loop(command=Command.RESET)
    assert not refused.command_result.accepted, "two good loops are not three"
    assert "clock_invalid" in refused.command_result.reason
    accepted = bench.loop(command=Command.RESET)
    assert accepted.command_result.accepted, accepted.command_result.reason


# -- the failsafe hold -------------------------------------------------------------------------


def test_an_unreadable_loop_after_oct_volumes_still_answers_with_a_hold() -> None:
    """SPEC §5 / supervisor: an input the loop cannot read gives a hold and an e-stop, never an
    exception, also once the depth filter holds an estimate (its freshness needs a time)."""
    bench = Bench()
    bench.into_rcm(insert_m=1e-3)
    bench.scan(0.3e-3)
    assert bench.records[-1].oct_readings_accepted >= 1
    record = bench.supervisor.step(None)  # type: ignore[arg-type]
    assert record.level is SafetyLevel.ESTOP
    assert EStopCause.INPUT_UNREADABLE in record.active_causes
    assert not record.command.moving
    assert isinstance(record.time_s, float) and math.isnan(record.time_s)


def test_a_failsafe_hold_is_recorded_at_the_loop_time_as_a_hold() -> None:
    """An input whose time can be read but not the rest: the failsafe record carries that
    loop's time, and says hold (LoopRecord: step_fraction 0 on hold; no shaped speed, before
    or now)."""
    bench = Bench()
    bench.into_rcm(insert_m=1e-3)
    now = bench.plant.time_s + DT
    record = bench.supervisor.step(types.SimpleNamespace(time_s=now))  # type: ignore[arg-type]
    assert record.level is SafetyLevel.ESTOP
    assert EStopCause.INPUT_UNREADABLE in record.new_causes
    assert record.time_s == now
    assert record.step_fraction == 0.0
    assert record.step_outcome is None
    assert np.array_equal(record.previous_shaped_speeds, np.zeros(5))
    assert np.array_equal(record.shaped_speeds, np.zeros(5))
    assert not record.command.moving


def test_a_failsafe_hold_after_a_non_finite_target_is_finite() -> None:
    """SPEC §5: non-finite values never reach the motors. Should a defect have left the
    targets non-finite when an unreadable input comes, the hold is at finite targets."""
    bench = Bench()
    bench.into_rcm()
    bench.supervisor._targets = np.full(5, math.nan)  # the defect, injected
    record = bench.supervisor.step(None)  # type: ignore[arg-type]
    assert record.level is SafetyLevel.ESTOP
    assert np.isfinite(record.command.targets_m).all()
    assert not record.command.moving


# -- rebaseline needs readable encoders ----------------------------------------------------------


@pytest.mark.parametrize(
    "corrupt",
    [lambda readings: None, lambda readings: readings[:4], lambda readings: 12345],
    ids=["no-readings", "four-readings", "not-a-sequence"],
)
def test_rebaseline_is_refused_without_five_readable_readings(corrupt) -> None:
    """docs: `rebaseline` (idle, e-stop) needs encoders_readable: every reading present,
    finite, fresh and within its stroke. Missing or malformed readings refuse it with the
    guard named; the loop itself goes on (no failsafe)."""
    bench = Bench()
    bench.into_rcm()
    bench.loop(command=Command.ESTOP)
    assert bench.loop(command=Command.DISABLE).mode is Mode.IDLE
    bench.corrupt = corrupt
    refused = bench.loop(command=Command.REBASELINE)
    assert refused.command_result is not None
    assert not refused.command_result.accepted
    assert "encoders_readable" in refused.command_result.reason
    assert EStopCause.INPUT_UNREADABLE not in refused.present_causes


# -- out of the eye: at most 50 um past x_rcm along the needle ----------------------------------


def _insert_a_little(bench: Bench) -> None:
    """Register at the tip, then insert about 0.16 mm along the needle and come to rest."""
    bench.into_rcm()
    bench.run(12, (0.0, 0.0, -1e-3, 0.0, 0.0))
    assert not bench.run(30).command.moving


def _depth_past_x_rcm(bench: Bench) -> float:
    """How far the tip the encoders now report is past x_rcm along the needle (m)."""
    q = NOMINAL.transmission.joints_from_motors(bench.plant.motors_m)
    tip, base, _ = NOMINAL.create_workspace().needle_points_and_jacobian(q)
    inward = (tip - base) / np.linalg.norm(tip - base)
    x_rcm = np.array(bench.records[-1].x_rcm)
    return float((tip - x_rcm) @ inward)


def test_leaving_rcm_mode_is_refused_with_the_tip_a_fifth_of_a_millimetre_in() -> None:
    """docs: to_unconstrained needs needle_out_of_eye, the tip at most 50 um past x_rcm. With
    the tip inserted 0.1-0.25 mm (lambda says how far) it is in the eye: refused."""
    bench = Bench()
    _insert_a_little(bench)
    inserted = (1.0 - bench.records[-1].lambda_ratio) * 0.03  # the 30 mm operative segment
    assert 0.1e-3 < inserted < 0.25e-3
    refused = bench.loop(command=Command.TO_UNCONSTRAINED)
    assert not refused.command_result.accepted
    assert "needle_out_of_eye" in refused.command_result.reason
    assert refused.mode is Mode.RCM and refused.x_rcm is not None


def test_a_tip_exactly_at_the_out_of_eye_depth_counts_as_out() -> None:
    """docs: out of the eye is *at most* the depth past x_rcm. Replay an insertion with the
    depth set to the very depth the encoders will report: leaving RCM mode is accepted."""
    probe = Bench()
    _insert_a_little(probe)
    probe.run(1)
    depth = _depth_past_x_rcm(probe)
    assert 0.1e-3 < depth < 0.25e-3
    bench = Bench(SupervisorParams(out_of_eye_depth_m=depth))
    _insert_a_little(bench)
    left = bench.loop(command=Command.TO_UNCONSTRAINED)
    assert np.array_equal(bench.plant.motors_m, probe.plant.motors_m), "the same pose"
    assert left.command_result.accepted, left.command_result.reason
    assert left.mode is Mode.UNCONSTRAINED


# -- a refused reset names every cause still waiting -------------------------------------------


def test_a_reset_refused_with_an_encoder_missing_still_names_the_deviation() -> None:
    """docs: a refused reset names each cause still waiting. With a reading missing the pose is
    unknown, so the needle is not known to be out of the eye: rcm_deviation still waits."""
    bench = Bench(BLIND_MOTION)
    bench.into_rcm(insert_m=2.2e-3)
    _drive_off_until_tripped(bench)
    bench.corrupt = _missing(2)
    refused = bench.loop(command=Command.RESET)
    assert not refused.command_result.accepted
    assert "encoder_missing" in refused.command_result.reason
    assert "rcm_deviation" in refused.command_result.reason


def test_a_reset_refused_with_an_encoder_missing_still_names_the_solver_streak() -> None:
    """docs: ik_failure_streak clears when Algorithm 1 finds a probe step from the *measured*
    pose; with a reading missing there is none, and a refused reset names the streak."""
    never = SupervisorParams(controller=RcmControllerParams(tip_tolerance_m=1e-300))
    bench = Bench(never)
    bench.into_rcm(insert_m=2e-3)
    for _ in range(10):
        bench.loop(FAST_PIVOT)
    assert EStopCause.IK_FAILURE_STREAK in bench.records[-1].active_causes
    bench.corrupt = _missing(2)
    refused = bench.loop(command=Command.RESET)
    assert not refused.command_result.accepted
    assert "encoder_missing" in refused.command_result.reason
    assert "ik_failure_streak" in refused.command_result.reason


def test_a_solver_failure_streak_in_free_motion_clears_when_a_probe_step_is_found() -> None:
    """docs: ik_failure_streak (five loops without a step) clears when the solver finds a
    probe step from the measured pose again; unregistered, the probe is a free-motion step.
    One Newton iteration cannot take a 12 deg/s pivot to 0.1 um; a small probe converges."""
    params = SupervisorParams(
        controller=RcmControllerParams(max_newton_iterations=1, tip_tolerance_m=1e-7)
    )
    bench = Bench(params)
    assert bench.loop(command=Command.ENABLE).mode is Mode.UNCONSTRAINED
    records = [bench.loop(FAST_PIVOT) for _ in range(40)]
    assert any(EStopCause.IK_FAILURE_STREAK in r.new_causes for r in records)
    assert bench.records[-1].x_rcm is None
    reset = bench.loop(command=Command.RESET)
    assert reset.command_result.accepted, reset.command_result.reason


# -- the OCT causes: cleared by what the OCT measures -------------------------------------------


def test_a_stale_depth_clears_when_a_fresh_volume_comes() -> None:
    """docs: oct_stale trips in insertion when no volume keeps the depth fresh for 8 s, and
    clears on a fresh OCT depth estimate (a volume accepted within the maximum age)."""
    bench = Bench()
    _into_insertion(bench)
    known = bench.records[-1].oct_distance_m
    for _ in range(int(8.0 / DT) + 10):
        if EStopCause.OCT_STALE in bench.loop().new_causes:
            break
    assert bench.records[-1].active_causes == {EStopCause.OCT_STALE}
    assert not bench.loop(command=Command.RESET).command_result.accepted
    bench.oct = OctReading(known, bench.plant.time_s)  # the motors held: the same distance
    assert not bench.loop().present_causes
    reset = bench.loop(command=Command.RESET)
    assert reset.command_result.accepted, reset.command_result.reason


def test_an_inconsistent_depth_clears_when_a_volume_agrees_again() -> None:
    """docs: oct_inconsistent trips in insertion after three volumes in a row that disagree
    with the estimate and with each other, and clears when a volume agrees with the depth
    estimate again."""
    bench = Bench()
    _into_insertion(bench)
    known = bench.records[-1].oct_distance_m
    for distance in (known + 0.1e-3, known + 0.2e-3, known + 0.3e-3):
        bench.oct = OctReading(distance, bench.plant.time_s)
        bench.loop()
    assert bench.records[-1].active_causes == {EStopCause.OCT_INCONSISTENT}
    assert not bench.loop(command=Command.RESET).command_result.accepted
    bench.oct = OctReading(known, bench.plant.time_s)
    assert not bench.loop().present_causes
    reset = bench.loop(command=Command.RESET)
    assert reset.command_result.accepted, reset.command_result.reason


def test_a_depth_estop_is_not_cleared_by_a_confirmed_depth_still_below_the_surface() -> None:
    """docs: oct_depth_limit clears when a confirmed OCT estimate puts the tip *above* the
    retina. Three agreeing volumes 100 um below the surface (inside the 200 um limit, so the
    cause is absent) confirm a depth, but not one above the retina: reset stays refused."""
    bench = Bench()
    _into_insertion(bench)
    bench.oct = OctReading(-0.25e-3, bench.plant.time_s)
    assert EStopCause.OCT_DEPTH_LIMIT in bench.loop().new_causes
    for _ in range(3):
        bench.oct = OctReading(-0.1e-3, bench.plant.time_s)
        record = bench.loop()
    assert record.oct_confirmed and record.oct_distance_m < 0.0
    assert not record.present_causes
    refused = bench.loop(command=Command.RESET)
    assert not refused.command_result.accepted
    assert "oct_depth_limit" in refused.command_result.reason


# -- parameter objects: a bad value is one ConfigError naming its field ------------------------


@pytest.mark.parametrize(
    ("params", "field", "value"),
    [
        (SpeedLimits, "vmax_translation_m_s", 0.0),
        (SpeedLimits, "vmax_rotation_rad_s", -1.0),
        (SpeedLimits, "amax_translation_m_s2", 0.0),
        (SpeedLimits, "amax_rotation_rad_s2", -1.0),
        (WatchdogParams, "period_s", 0.0),
        (WatchdogParams, "overrun_factor", 0.0),
        (WatchdogParams, "late_factor", 0.0),
        (WatchdogParams, "late_streak", 0),
        (EncoderMonitorParams, "max_age_s", 0.0),
        (EncoderMonitorParams, "speed_margin", 0.0),
        (EncoderMonitorParams, "jump_allowance_m", -1e-6),
        (EncoderMonitorParams, "slip_allowance_m", -1e-6),
        (EncoderMonitorParams, "stroke_margin_m", -1e-6),
        (EncoderMonitorParams, "future_tolerance_s", -1e-3),
        (SupervisorParams, "loop_period_s", 0.0),
        (SupervisorParams, "ik_failure_streak", 0),
        (SupervisorParams, "out_of_eye_depth_m", 0.0),
        (SupervisorParams, "registration_lambda", 0.0),
    ],
)
def test_a_bad_parameter_is_rejected_naming_its_field(params, field: str, value) -> None:
    """safety_core.validation: every parameter object raises ConfigError naming the offending
    field, so a bad value is reported as one line wherever it came from."""
    with pytest.raises(ConfigError) as caught:
        params(**{field: value})
    assert caught.value.field == field
    assert str(caught.value).startswith(f"{field}: ")


def test_the_vmax_floor_cannot_exceed_full_scale() -> None:
    """SPEC §4 / deviation_monitor: the lowered Vmax scale lies in [floor, 1] (eq. 11 clamps
    to Vmax); a floor above full scale would make lowering Vmax raise it. Refused, named."""
    for floor in (1.5, 2.0):
        with pytest.raises(ConfigError) as caught:
            DeviationSafetyParams(floor_scale=floor)
        assert caught.value.field == "floor_scale"
    assert DeviationSafetyParams(floor_scale=1.0).floor_scale == 1.0
    with pytest.raises(ConfigError) as caught:
        DeviationSafetyParams(restore_per_s=0.0)
    assert caught.value.field == "restore_per_s"


def test_the_strictest_following_settings_are_valid() -> None:
    """following_error: a streak of one loop (trip on the first loop a motor fails to follow)
    and a lag fraction of 0 (no lag along the path excused) are the strictest settings of
    the documented ranges, and valid."""
    assert FollowingErrorParams(streak_loops=1).streak_loops == 1
    assert FollowingErrorParams(lag_fraction=0.0).lag_fraction == 0.0
    assert FollowingErrorParams(lag_fraction=0.5).lag_fraction == 0.5


# -- refusal reasons ------------------------------------------------------------------------------


def test_a_refusal_names_every_level_a_command_is_valid_at() -> None:
    """docs: to_rcm is valid in insertion at normal and speed_limited; refused in idle, the
    reason says where it is valid in the words of the command-validity table."""
    bench = Bench()
    refused = bench.loop(command=Command.TO_RCM)
    assert not refused.command_result.accepted
    assert refused.command_result.reason == (
        "to_rcm is valid only in insertion at normal, speed_limited, not in idle at normal"
    )


# -- the following-error budget: across the needle, lag along the path excused ------------------


def test_the_guarded_points_sensitivity_has_no_component_along_the_needle() -> None:
    """following_error: the motor errors are mapped onto the guarded point *across* the
    needle; motion along the needle (depth) is the OCT's business, not the lateral budget."""
    from safety_core.following_error import lateral_sensitivity

    rng = np.random.default_rng(7)
    point_jacobian = rng.normal(size=(3, 5))
    joint_jacobian = rng.normal(size=(5, 5))
    axis = np.array([1.0, 2.0, -2.0]) / 3.0
    across = lateral_sensitivity(point_jacobian, joint_jacobian, axis)
    assert np.allclose(axis @ across, 0.0, atol=1e-12)
    # Across the needle nothing is lost: the full motion less its component along the axis.
    full = point_jacobian @ joint_jacobian
    assert np.allclose(across, full - np.outer(axis, axis @ full), atol=1e-12)


def test_a_motor_lagging_along_its_commanded_path_is_slowness_not_a_fault() -> None:
    """following_error: the part of the guarded point's error that lags along the commanded
    motion is excused up to lag_fraction (the whole of it): a motor delivering 60 % of its
    commanded 10 um a loop (inside the per-motor 50 % rule) uses none of the budget."""
    from safety_core.following_error import FollowingErrorMonitor

    monitor = FollowingErrorMonitor(FollowingErrorParams())
    sensitivity = np.zeros((3, 5))
    sensitivity[0, 0] = 1.0  # motor 1 moves the guarded point across the needle, 1:1
    commanded = np.array([10e-6, 0.0, 0.0, 0.0, 0.0])
    position = np.zeros(5)
    monitor.update(position, np.zeros(5), sensitivity, 0.1 * 1e-3)
    for _ in range(200):
        position = position + 0.6 * commanded
        check = monitor.update(position, commanded, sensitivity, 0.1 * 1e-3)
        assert np.allclose(check.error_m, -0.4 * commanded, rtol=0.0, atol=1e-15)  # f = d - u
        assert not check.tripped
        assert check.following
    assert check.accumulated_m == 0.0


# -- the solver-failure streak counts from zero after a reset ---------------------------------


def test_after_a_reset_the_solver_failure_streak_needs_five_loops_again() -> None:
    """docs: ik_failure_streak trips after five consecutive loops in which the solver found no
    step (75 ms); a reset starts the count from nothing, so the reset loop's failure is the
    first of five."""
    strict = RcmControllerParams(tip_tolerance_m=1e-300, max_newton_iterations=1)
    bench = Bench(SupervisorParams(controller=strict))
    assert bench.loop(command=Command.ENABLE).mode is Mode.UNCONSTRAINED
    bench.loop(command=Command.ESTOP)
    failures = 0
    record = bench.loop(FAST_PIVOT, command=Command.RESET)
    assert record.command_result.accepted, record.command_result.reason
    for _ in range(10):
        assert record.step_outcome is StepOutcome.HOLD_IK_NOT_CONVERGED
        failures += 1
        if EStopCause.IK_FAILURE_STREAK in record.new_causes:
            break
        record = bench.loop(FAST_PIVOT)
    assert EStopCause.IK_FAILURE_STREAK in record.new_causes
    assert failures == 5


# -- leaving RCM mode ---------------------------------------------------------------------------


def test_leaving_rcm_mode_forgets_x_rcm_and_its_lambda() -> None:
    """docs: to_unconstrained forgets x_rcm (free motion); with nothing registered lambda is
    back to 1, the tip, where the next registration puts x_rcm (SPEC §2)."""
    bench = Bench()
    assert bench.loop().lambda_ratio == 1.0, "nothing registered yet"
    bench.into_rcm()
    left = bench.loop(command=Command.TO_UNCONSTRAINED)
    assert left.command_result.accepted, left.command_result.reason
    assert left.x_rcm is None
    assert left.lambda_ratio == 1.0
    assert bench.run(5, FAST_PIVOT).lambda_ratio == 1.0


# -- the Vmax scale bounds every motor speed, in every mode -----------------------------------

MOTOR_LIMITS = np.array([m.unloaded_speed_m_s for m in NOMINAL.description.motors])
"""Each motor's unloaded speed (10 mm/s, SPEC §1)."""


def _motor_speed_use(record, fraction: float) -> float:
    """The largest commanded motor speed as a share of its limit times the Vmax scale."""
    return float(np.max(record.command.speeds_m_s / (MOTOR_LIMITS * fraction * record.vmax_scale)))


def test_free_motion_while_vmax_is_lowered_keeps_every_motor_under_its_scaled_limit() -> None:
    """docs: the Vmax scale bounds every speed commanded, each motor's speed included (its
    limit times the scale). Leaving RCM mode while speed-limited (d_rcm >= kappa eps, tip out
    of the eye), a 12 deg/s free pivot asks no motor for more than that."""
    bench = Bench(BLIND_MOTION)
    bench.into_rcm()
    for _ in range(100):
        bench.plant.shove(0, SHOVE_M)
        if bench.loop().vmax_scale < 1.0:
            break
    assert bench.records[-1].level is SafetyLevel.SPEED_LIMITED
    left = bench.loop(command=Command.TO_UNCONSTRAINED)
    assert left.mode is Mode.UNCONSTRAINED and left.vmax_scale < 1.0
    fraction = BLIND_MOTION.controller.motor_speed_fraction
    records = [bench.loop(FAST_PIVOT) for _ in range(20)]
    assert all(r.vmax_scale < 1.0 for r in records)
    assert any(r.command.moving for r in records)
    assert max(_motor_speed_use(r, fraction) for r in records) <= 1.0 + 1e-9


def test_insertion_while_vmax_is_lowered_keeps_the_slider_under_its_scaled_limit() -> None:
    """docs: as above, in insertion: with a joystick allowed faster than the slider (a
    configurable limit, SPEC §4) and Vmax lowered by a deviation, the slider moves at most its
    limit times the scale."""
    blind = FollowingErrorParams(budget_fraction=100.0, streak_loops=10_000, insertion_budget_m=1.0)
    fast = SpeedLimits(vmax_translation_m_s=20e-3, amax_translation_m_s2=2.0)
    params = dataclasses.replace(BLIND_MOTION, following=blind, limits=fast)
    bench = Bench(params)
    _into_insertion(bench)
    for _ in range(100):
        bench.plant.shove(0, SHOVE_M)
        if bench.loop().vmax_scale < 1.0:
            break
    assert bench.records[-1].level is SafetyLevel.SPEED_LIMITED
    fraction = params.controller.motor_speed_fraction
    records = [bench.loop((0.0, 0.0, -20e-3, 0.0, 0.0)) for _ in range(10)]
    assert all(r.mode is Mode.INSERTION and r.vmax_scale < 1.0 for r in records)
    assert any(r.command.moving for r in records)
    assert max(_motor_speed_use(r, fraction) for r in records) <= 1.0 + 1e-9


# -- the supervisor runs its monitors with the settings it was given ---------------------------


def test_the_encoder_monitor_uses_the_configured_maximum_age() -> None:
    """SPEC: thresholds are configurable; a supervisor built with a 100 ms encoder age accepts
    readings that always arrive 60 ms old (the default 45 ms would call them frozen)."""

    def sixty_ms_old(readings: Readings) -> Readings:
        return [
            None if r is None else EncoderReading(r.position_m, r.timestamp_s - 0.06)
            for r in readings
        ]

    bench = Bench(SupervisorParams(encoders=EncoderMonitorParams(max_age_s=0.1)))
    bench.corrupt = sixty_ms_old
    bench.into_rcm()
    records = [*bench.records, *(bench.loop(PIVOT) for _ in range(5))]
    assert all(not r.present_causes for r in records)
    assert records[-1].mode is Mode.RCM and records[-1].level is SafetyLevel.NORMAL


def test_the_watchdog_uses_the_configured_overrun_factor() -> None:
    """SPEC: thresholds are configurable; with an overrun factor of 1.5 one 25 ms period (a
    whole loop late by the configured rule, not yet by the default 30 ms) trips."""
    bench = Bench(SupervisorParams(watchdog=WatchdogParams(overrun_factor=1.5)))
    bench.into_rcm()
    record = bench.loop(loop_time_s=0.025)
    assert EStopCause.LOOP_OVERRUN in record.new_causes


# -- the last guard: a non-finite or negative command never leaves ----------------------------


class _Defective:
    """A free-motion controller with a defect: each step it commands is corrupted."""

    def __init__(self, inner, corrupt) -> None:
        self._inner = inner
        self._corrupt = corrupt

    def step(self, *args, **kwargs):
        result = self._inner.step(*args, **kwargs)
        return self._corrupt(result) if result.moved else result


@pytest.mark.parametrize(
    "corrupt",
    [
        lambda r: dataclasses.replace(r, motor_targets_m=np.full(5, math.nan)),
        lambda r: dataclasses.replace(r, motor_speeds_m_s=-np.abs(r.motor_speeds_m_s) - 1e-3),
    ],
    ids=["nan-targets", "negative-speeds"],
)
def test_a_defective_command_is_replaced_by_a_hold_and_named(corrupt) -> None:
    """supervisor / SPEC §5: a computed command that is not finite (or asks a negative speed)
    never leaves; it is replaced by a hold at the measured pose and trips the e-stop with
    command_non_finite."""
    bench = Bench()
    assert bench.loop(command=Command.ENABLE).mode is Mode.UNCONSTRAINED
    bench.supervisor._free = _Defective(bench.supervisor._free, corrupt)
    for _ in range(10):
        record = bench.loop(FAST_PIVOT)
        if record.level is SafetyLevel.ESTOP:
            break
    assert EStopCause.COMMAND_NON_FINITE in record.new_causes
    assert EStopCause.INPUT_UNREADABLE not in record.present_causes
    assert np.isfinite(record.command.targets_m).all()
    assert np.array_equal(record.command.speeds_m_s, np.zeros(5))
    assert np.allclose(record.command.targets_m, bench.plant.motors_m, rtol=0.0, atol=1e-12)


# -- the motion monitors predict the motion of the period the loop measured -------------------


@pytest.mark.parametrize("period_s", [0.012, 0.014])
def test_the_consistency_filter_predicts_the_measured_period(period_s: float) -> None:
    """motion_consistency: the filter predicts each motor's displacement as the servo drives
    it, clip(target - origin, +-speed x dt), dt the loop's measured period. On the exact plant
    (motors do what they are told) run at a period shorter than 15 ms, the prediction is the
    motion: the innovation stays at nothing and no cause trips during a 12 deg/s pivot."""
    bench = Bench()
    bench.into_rcm(insert_m=2e-3)
    records = [bench.loop(FAST_PIVOT, loop_time_s=period_s, period_s=period_s) for _ in range(100)]
    assert any(r.command.moving for r in records)
    assert all(not r.present_causes for r in records)
    assert max(r.max_innovation_m for r in records) < 1e-6


# -- what a loop record says ------------------------------------------------------------------


def test_a_hold_in_idle_or_estop_records_no_step() -> None:
    """LoopRecord: step_fraction is the fraction of the shaped motion commanded, 0 on hold.
    In idle and in e-stop the command is a hold: 0, whatever the joystick asks."""
    bench = Bench()
    idle = bench.loop(FAST_PIVOT)
    assert idle.mode is Mode.IDLE and idle.step_fraction == 0.0 and not idle.command.moving
    bench.into_rcm()
    stopped = bench.loop(FAST_PIVOT, command=Command.ESTOP)
    assert stopped.level is SafetyLevel.ESTOP
    assert stopped.step_fraction == 0.0 and not stopped.command.moving


def test_the_recorded_line_error_never_exceeds_the_rcm_deviation() -> None:
    """SPEC §3-§4: e_rcm (eq. 10) is the distance of x_rcm from the needle line, d_rcm (eq. 13)
    its distance from the RCM point on that line, so 0 <= e_rcm <= d_rcm; both are 0 in the
    loop that registers x_rcm at the measured tip, and NaN while nothing is registered."""
    bench = Bench()
    assert math.isnan(bench.loop(command=Command.ENABLE).e_rcm_m)
    registered = bench.loop(command=Command.REGISTER)
    assert registered.e_rcm_m == 0.0 and registered.d_rcm_m == 0.0
    records = [bench.loop((0.0, 0.0, -1e-3, 0.0, 0.0)) for _ in range(40)]
    records += [bench.loop(FAST_PIVOT) for _ in range(40)]
    for record in records:
        assert isinstance(record.e_rcm_m, float) and math.isfinite(record.e_rcm_m)
        assert 0.0 <= record.e_rcm_m <= record.d_rcm_m + 1e-12


# -- survivors of the uniform sample (seed 20261216) not covered above -----------------------


def test_a_lowered_vmax_clamps_a_reversing_speed_at_once() -> None:
    """SPEC §5 invariant: commanded speed <= the current Vmax. Moving at full speed backwards
    when the Vmax reset halves Vmax, the next shaped speed is -Vmax/2 at once (the Amax rate
    limit does not keep it above the new bound)."""
    from safety_core.input_shaping import shape_master_input

    limits = SpeedLimits()
    full = -limits.vmax_translation_m_s
    shaped = shape_master_input((full, 0, 0, 0, 0), (full, 0, 0, 0, 0), limits, DT, 0.5)
    assert shaped.speeds[0] == pytest.approx(0.5 * full)
    assert shaped.vmax_clamped


def test_the_record_reports_the_vmax_in_force_and_the_newest_oct_volume() -> None:
    """The LoopRecord states the rotation Vmax now in force (full scale x the Vmax scale), and
    the OCT fields are NaN until a volume is accepted, then its scan time; the depth bound is
    NaN until insertion began (it is measured from the surface at rest then), finite after."""
    bench = Bench(BLIND_MOTION)
    first = bench.loop()
    assert first.vmax_rotation_rad_s == pytest.approx(SpeedLimits().vmax_rotation_rad_s)
    assert math.isnan(first.oct_scan_time_s) and math.isnan(first.oct_depth_bound_m)
    bench.into_rcm(insert_m=3e-3)
    stamp = bench.plant.time_s
    bench.oct = OctReading(0.3e-3, stamp)
    scanned = bench.loop()
    assert scanned.oct_scan_time_s == pytest.approx(stamp)
    assert math.isnan(scanned.oct_depth_bound_m)
    bench.scan(0.3e-3)
    assert bench.loop(command=Command.TO_INSERTION).mode is Mode.INSERTION
    inserting = bench.scan(0.3e-3, volumes=1)
    assert math.isfinite(inserting.oct_depth_bound_m)


def test_the_mode_and_level_machines_have_no_automatic_transitions() -> None:
    """SPEC §5: modes change only through guarded, table-checked transitions. The mode and
    level machines carry no automatic ``to_<state>`` transitions that would bypass the table."""
    from safety_core.safety_machine import SafetyStateMachine

    machine = SafetyStateMachine()
    for engine, attribute in ((machine._mode_machine, "mode"), (machine._level_machine, "level")):
        triggers = {t for state in engine.states for t in engine.get_triggers(state)}
        # transitions names its automatic transitions to_<attribute>_<state>.
        automatic = {t for t in triggers if t.startswith(f"to_{attribute}_")}
        assert not automatic, f"unguarded transitions {sorted(automatic)}"
