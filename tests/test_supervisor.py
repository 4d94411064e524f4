"""The supervisor loop by loop on an exact plant: the workflow, every e-stop cause, reset."""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest

from safety_core.encoder_monitor import EncoderReading
from safety_core.input_shaping import ShapingReason, SpeedLimits, shape_master_input
from safety_core.needle_motion import StepOutcome
from safety_core.oct_monitor import OctReading
from safety_core.rcm_controller import RcmControllerParams
from safety_core.safety_states import Command, EStopCause, Mode, SafetyLevel
from safety_core.supervisor import LoopInput, LoopRecord, SupervisorParams
from tests.exact_plant import BLIND_MOTION, DT, NOMINAL, Bench, Readings

PIVOT = (0.0, 0.0, 0.0, 0.0, math.radians(12.0))


def test_the_whole_workflow_from_idle_back_to_idle() -> None:
    bench = Bench()
    assert bench.loop().mode is Mode.IDLE
    bench.into_rcm()
    # Insert 1.5 mm along the needle, then pivot 5 degrees.
    record = bench.run(110, (0.0, 0.0, -1e-3, 0.0, 0.0))
    assert record.lambda_ratio == pytest.approx(1.0 - 1.5e-3 / 0.03, abs=2e-3)
    record = bench.run(40, PIVOT)
    assert record.level is SafetyLevel.NORMAL
    assert max(r.d_rcm_m for r in bench.records if r.registered) < 1e-6
    # Not near the retina yet: insertion refused, with the guard named.
    bench.scan(1.0e-3)
    refused = bench.loop(command=Command.TO_INSERTION)
    assert not refused.command_result.accepted
    assert "tip_near_retina" in refused.command_result.reason
    # One volume is not enough to insert on; three more agreeing ones (a shift) are.
    bench.scan(0.4e-3, volumes=1)
    assert not bench.loop(command=Command.TO_INSERTION).command_result.accepted
    bench.scan(0.4e-3)
    entered = bench.loop(command=Command.TO_INSERTION)
    assert entered.mode is Mode.INSERTION
    latched = bench.records[-2].command.targets_m[:4].copy()
    lam = entered.lambda_ratio
    record = bench.run(20, (0.0, 0.0, -0.5e-3, 0.0, 0.0))
    assert all(np.array_equal(r.command.targets_m[:4], latched) for r in bench.records[-21:])
    assert record.lambda_ratio < lam
    assert bench.loop(command=Command.TO_RCM).mode is Mode.RCM
    # Out of the eye: pivot back upright, retract to the trocar, then leave RCM mode.
    assert not bench.loop(command=Command.TO_UNCONSTRAINED).command_result.accepted
    workspace = NOMINAL.create_workspace()
    for _ in range(400):
        tip, base = workspace.needle_points(bench.plant.joints)
        tilt = math.atan2(base[0] - tip[0], base[2] - tip[2])  # about y, 0 = upright
        if abs(tilt) < math.radians(0.05) and not bench.records[-1].command.moving:
            break
        rate = max(-PIVOT[4], min(PIVOT[4], -3.0 * tilt))
        bench.loop((0.0, 0.0, 0.0, 0.0, rate))
    assert abs(tilt) < math.radians(0.05)
    for _ in range(400):
        record = bench.loop((0.0, 0.0, 1e-3, 0.0, 0.0))
        if (1.0 - record.lambda_ratio) * 0.03 <= 40e-6:
            break
    assert (1.0 - record.lambda_ratio) * 0.03 <= 40e-6, record.step_outcome
    assert bench.loop(command=Command.TO_UNCONSTRAINED).mode is Mode.UNCONSTRAINED
    final = bench.loop(command=Command.DISABLE)
    assert final.mode is Mode.IDLE
    assert final.x_rcm is None
    assert all(r.level is not SafetyLevel.ESTOP for r in bench.records)


def test_refused_command_changes_nothing_and_says_why() -> None:
    bench = Bench()
    record = bench.loop(command=Command.REGISTER)
    assert record.mode is Mode.IDLE
    assert record.command_result.reason == (
        "register is valid only in unconstrained at normal without x_rcm or idle, rcm, "
        "insertion at estop with x_rcm registered, not in idle at normal without x_rcm"
    )
    unknown = bench.loop(command="launch")
    assert unknown.command_result.command is None
    assert "unknown command 'launch'" in unknown.command_result.reason
    assert bench.loop(command="enable").mode is Mode.UNCONSTRAINED


def _drift(bench: Bench, motor: int, per_loop_m: float, loops: int) -> list[LoopRecord]:
    """Shove ``motor`` a little every loop (plausible for the encoder, wrong for the RCM)."""
    records = []
    for _ in range(loops):
        bench.plant.shove(motor, per_loop_m)
        records.append(bench.loop())
    return records


# The drift tests shove a holding motor, which the motion monitors would stop at once; blind
# them so that the d_rcm monitor is the one under test.
BLIND = BLIND_MOTION


def test_deviation_lowers_vmax_then_trips_the_estop_in_the_same_loop() -> None:
    bench = Bench(BLIND)
    bench.into_rcm(insert_m=6e-3)
    records = _drift(bench, 0, 15e-6, 100)
    for record in records:
        if record.d_rcm_m >= 0.8e-3:
            assert record.vmax_scale < 1.0
            assert record.level in (SafetyLevel.SPEED_LIMITED, SafetyLevel.ESTOP)
        if record.d_rcm_m >= 1e-3:
            assert record.level is SafetyLevel.ESTOP
            assert EStopCause.RCM_DEVIATION in record.present_causes
            break
    else:
        pytest.fail("the deviation never reached eps")
    assert any(r.level is SafetyLevel.SPEED_LIMITED for r in records)


def test_reference_configuration_neither_limits_nor_stops_on_deviation() -> None:
    params = SupervisorParams.reference_configuration()
    params = SupervisorParams(
        controller=params.controller,
        deviation=params.deviation,
        motion=BLIND.motion,
        following=BLIND.following,
    )
    bench = Bench(params)
    bench.into_rcm(insert_m=6e-3)
    records = _drift(bench, 0, 15e-6, 130)
    assert records[-1].d_rcm_m > 1.5e-3
    assert all(r.vmax_scale == 1.0 and r.level is SafetyLevel.NORMAL for r in records)


def _nan_reading(readings: Readings) -> Readings:
    readings[1] = EncoderReading(math.nan, readings[1].timestamp_s)
    return readings


def _missing_reading(readings: Readings) -> Readings:
    readings[3] = None
    return readings


def _frozen_reading(readings: Readings) -> Readings:
    readings[0] = EncoderReading(readings[0].position_m, readings[0].timestamp_s - 0.2)
    return readings


def _jumping_reading(readings: Readings) -> Readings:
    readings[4] = EncoderReading(readings[4].position_m + 2e-3, readings[4].timestamp_s)
    return readings


@pytest.mark.parametrize(
    ("corrupt", "cause"),
    [
        (_nan_reading, EStopCause.ENCODER_NON_FINITE),
        (_missing_reading, EStopCause.ENCODER_MISSING),
        (_frozen_reading, EStopCause.ENCODER_FROZEN),
        (_jumping_reading, EStopCause.ENCODER_IMPLAUSIBLE),
        (lambda readings: None, EStopCause.ENCODER_MISSING),
    ],
)
def test_encoder_faults_stop_at_once_and_reset_waits_for_them_to_clear(corrupt, cause) -> None:
    bench = Bench()
    bench.into_rcm(insert_m=2e-3)
    bench.run(5, PIVOT)
    bench.corrupt = corrupt
    record = bench.loop(PIVOT)
    assert record.level is SafetyLevel.ESTOP
    assert cause in record.new_causes
    assert not record.command.moving
    refused = bench.loop(command=Command.RESET)
    assert not refused.command_result.accepted
    assert refused.level is SafetyLevel.ESTOP
    bench.corrupt = None
    bench.run(2)
    reset = bench.loop(command=Command.RESET)
    assert reset.command_result.accepted
    assert reset.level is not SafetyLevel.ESTOP
    assert bench.run(10, PIVOT).command.moving


def test_stalled_motor_is_a_motion_inconsistency_too() -> None:
    """With the following-error monitor blinded, the Kalman motion-consistency monitor still
    catches a motor that never moves (two views of one disagreement)."""
    bench = Bench(SupervisorParams(following=BLIND.following))
    bench.into_rcm(insert_m=2e-3)
    bench.plant.step_fraction[0] = 0.0
    records = [bench.loop((1e-3, 0.0, 0.0, 0.0, 0.0)) for _ in range(40)]
    tripped = [r for r in records if EStopCause.MOTION_INCONSISTENT in r.new_causes]
    assert tripped, "a motor that never moves must be caught"


@pytest.mark.parametrize("loop_times", [[0.031], [0.019, 0.019, 0.019], [math.nan]])
def test_overrun_trips_the_watchdog(loop_times: list[float]) -> None:
    bench = Bench()
    bench.into_rcm()
    for loop_time in loop_times:
        record = bench.loop(loop_time_s=loop_time)
    assert EStopCause.LOOP_OVERRUN in record.new_causes
    assert record.level is SafetyLevel.ESTOP


def test_invalid_clock_trips() -> None:
    bench = Bench()
    record = bench.loop(time_s=math.nan)
    assert EStopCause.CLOCK_INVALID in record.present_causes
    assert record.level is SafetyLevel.ESTOP


def test_solver_failure_streak_trips() -> None:
    strict = RcmControllerParams(tip_tolerance_m=1e-300, max_newton_iterations=1)
    bench = Bench(SupervisorParams(controller=strict))
    bench.loop(command=Command.ENABLE)
    bench.loop(command=Command.REGISTER)
    records = [bench.loop(PIVOT) for _ in range(10)]
    streak = next(r for r in records if EStopCause.IK_FAILURE_STREAK in r.new_causes)
    assert streak.level is SafetyLevel.ESTOP
    assert records.index(streak) + 1 >= 5


def _into_insertion(bench: Bench) -> LoopRecord:
    bench.into_rcm(insert_m=3e-3)
    bench.scan(0.3e-3)
    record = bench.loop(command=Command.TO_INSERTION)
    assert record.mode is Mode.INSERTION
    return record


def test_stale_oct_in_insertion_trips_in_the_loop_the_estimate_ages_out() -> None:
    """No new volume after the one that allowed insertion: the e-stop comes in the first loop
    after the reading is older than max_age_s, not before; a late, older reading arriving
    meanwhile does not refresh it."""
    bench = Bench()
    _into_insertion(bench)
    stamp = bench.oct.timestamp_s
    max_age = bench.supervisor.params.oct.max_age_s
    records = []
    while bench.plant.time_s - stamp <= max_age + 0.05:
        if len(records) == 10:
            bench.oct = OctReading(0.1e-3, stamp - 1.0)
        records.append(bench.loop())
    tripped = next(r for r in records if EStopCause.OCT_STALE in r.new_causes)
    assert max_age < tripped.time_s - stamp <= max_age + bench.supervisor.params.loop_period_s
    assert all(r.level is not SafetyLevel.ESTOP for r in records if r.time_s - stamp <= max_age)


def test_oct_outliers_on_the_shallow_side_are_rejected_on_the_deep_side_believed() -> None:
    """A volume that puts the tip 0.2 mm shallower than the filter expects would loosen the
    depth limit: rejected. One that puts it deeper tightens it: believed at once."""
    bench = Bench()
    _into_insertion(bench)
    before = bench.run(20).oct_distance_m  # the insertion's last command settles
    bench.oct = OctReading(before + 0.2e-3, bench.plant.time_s)
    shallow = bench.loop()
    assert shallow.oct_distance_m == pytest.approx(before, abs=1e-6)
    bench.oct = OctReading(before - 0.1e-3, bench.plant.time_s)
    deep = bench.loop()
    assert deep.oct_distance_m == pytest.approx(before - 0.1e-3, abs=1e-6)


def test_oct_depth_beyond_the_limit_trips() -> None:
    bench = Bench()
    _into_insertion(bench)
    bench.oct = OctReading(-0.25e-3, bench.plant.time_s)
    record = bench.loop((0.0, 0.0, -0.5e-3, 0.0, 0.0))
    assert EStopCause.OCT_DEPTH_LIMIT in record.new_causes
    assert not record.command.moving


def test_operator_estop_latches_until_reset_and_causes_log_once(
    caplog: pytest.LogCaptureFixture,
) -> None:
    bench = Bench()
    bench.into_rcm(insert_m=2e-3)
    with caplog.at_level(logging.WARNING, logger="safety_core.supervisor"):
        stopped = bench.loop(PIVOT, command=Command.ESTOP)
        later = [bench.loop(PIVOT) for _ in range(20)]
    assert stopped.level is SafetyLevel.ESTOP
    assert EStopCause.OPERATOR in stopped.new_causes
    assert all(r.level is SafetyLevel.ESTOP and not r.command.moving for r in later)
    assert all(EStopCause.OPERATOR in r.active_causes for r in later)
    assert sum("operator" in message for message in caplog.messages) == 1
    reset = bench.loop(command=Command.RESET)
    assert reset.level is SafetyLevel.NORMAL
    assert reset.active_causes == frozenset()


def test_repeated_cause_is_logged_once_per_rising_edge(caplog: pytest.LogCaptureFixture) -> None:
    bench = Bench()
    bench.into_rcm()
    bench.corrupt = _nan_reading
    with caplog.at_level(logging.WARNING, logger="safety_core.supervisor"):
        bench.run(30)
    assert sum("encoder_non_finite" in m for m in caplog.messages) == 1


def test_non_finite_master_input_never_moves() -> None:
    bench = Bench()
    bench.into_rcm(insert_m=2e-3)
    for bad in ([math.nan, 0, 0, 0, 0], [0, 0, 0, math.inf, 0], [1e308] * 5, "fast", None):
        record = bench.loop(bad)
        assert np.all(np.isfinite(record.command.targets_m))
        assert np.all(np.isfinite(record.command.speeds_m_s))


def test_a_holding_motor_that_drifts_is_caught_at_once() -> None:
    bench = Bench()
    bench.into_rcm(insert_m=2e-3)
    assert not bench.run(30).command.moving
    records = _drift(bench, 0, 10e-6, 5)  # 0.67 mm/s of drift while commanded to hold
    tripped = [r for r in records if EStopCause.MOTION_INCONSISTENT in r.new_causes]
    assert tripped and records.index(tripped[0]) <= 2


@pytest.mark.parametrize(
    "hostile",
    [
        {"encoders": 5},
        {"encoders": "readings"},
        {"encoders": (x for x in range(5))},
        {"encoders": [(0.0, 0.0)] * 5},
        {"encoders": np.zeros(5)},
        {"time_s": 10**400},
        {"loop_time_s": 10**400},
        {"master": [10**400, 0, 0, 0, 0]},
        {"oct": "deep"},
        {"command": 3.5},
        {"command": ["reset"]},
    ],
)
def test_hostile_inputs_never_raise_and_never_move(hostile: dict) -> None:
    bench = Bench()
    bench.into_rcm(insert_m=2e-3)
    plant = bench.plant
    loop = {
        "time_s": plant.time_s + DT,
        "encoders": plant.readings(),
        "master": PIVOT,
        "loop_time_s": DT,
        "oct": None,
        "command": None,
    }
    plant.time_s += DT
    loop.update(hostile)
    record = bench.supervisor.step(LoopInput(**loop))
    assert np.all(np.isfinite(record.command.targets_m))
    if record.level is SafetyLevel.ESTOP:
        assert not record.command.moving


def test_a_loop_input_that_is_not_one_is_a_failsafe_estop() -> None:
    bench = Bench()
    bench.into_rcm()
    record = bench.supervisor.step(None)  # type: ignore[arg-type]
    assert record.level is SafetyLevel.ESTOP
    assert EStopCause.INPUT_UNREADABLE in record.new_causes
    assert not record.command.moving


def test_numpy_scalar_encoder_values_are_accepted() -> None:
    bench = Bench()
    bench.loop()
    readings = [
        EncoderReading(np.float32(p), np.float64(bench.plant.time_s + DT))
        for p in bench.plant.motors_m
    ]
    bench.plant.time_s += DT
    record = bench.supervisor.step(LoopInput(time_s=bench.plant.time_s, encoders=readings))
    assert record.present_causes == frozenset()


def test_a_stuck_loop_clock_trips() -> None:
    bench = Bench()
    bench.into_rcm()
    stuck = bench.plant.time_s
    bench.loop(time_s=stuck)
    record = bench.loop(time_s=stuck)
    assert EStopCause.CLOCK_INVALID in record.present_causes
    assert record.level is SafetyLevel.ESTOP


def test_loop_clock_that_disagrees_with_the_measured_period_trips() -> None:
    bench = Bench()
    bench.loop()
    bench.loop()
    record = bench.loop(time_s=bench.plant.time_s + 0.5)  # clock jumped half a second
    assert EStopCause.CLOCK_INVALID in record.present_causes


def test_encoder_sample_from_the_future_is_implausible() -> None:
    bench = Bench()
    bench.into_rcm()

    def future(readings: Readings) -> Readings:
        readings[1] = EncoderReading(readings[1].position_m + 1e-3, readings[1].timestamp_s + 1.0)
        return readings

    bench.corrupt = future
    record = bench.loop()
    assert EStopCause.ENCODER_IMPLAUSIBLE in record.new_causes


def test_insertion_stops_at_the_hard_depth_limit_between_oct_volumes() -> None:
    """One reading 0.1 mm above the retina, then the stick held deeper for seconds: the slider
    may advance only until the predicted depth reaches the 200 um limit."""
    bench = Bench()
    bench.into_rcm(insert_m=3e-3)
    bench.run(30)  # the insertion along the needle has come to rest
    bench.scan(0.1e-3)
    slider_before = bench.plant.motors_m[4]
    assert bench.loop(command=Command.TO_INSERTION).mode is Mode.INSERTION
    records = [bench.loop((0.0, 0.0, -1e-3, 0.0, 0.0)) for _ in range(200)]
    advance = bench.plant.motors_m[4] - slider_before
    assert advance == pytest.approx(0.3e-3, abs=1e-6)  # 0.1 mm to the surface + 0.2 mm
    assert records[-1].step_outcome is StepOutcome.HOLD_DEPTH_LIMIT
    assert all(r.level is not SafetyLevel.ESTOP for r in records)


def test_insertion_is_refused_for_a_tip_already_too_deep() -> None:
    bench = Bench()
    bench.into_rcm(insert_m=3e-3)
    bench.scan(-1.0e-3, volumes=1)
    record = bench.loop(command=Command.TO_INSERTION)
    assert record.mode is Mode.RCM
    assert not record.command_result.accepted
    assert EStopCause.OCT_DEPTH_LIMIT in record.present_causes, "RCM motion has the limit too"


def _depth_um(bench: Bench, slider_at_scan: float, distance_m: float, slider: float) -> float:
    """The tip's depth below the surface one volume placed ``distance_m`` ahead of the tip when
    the slider stood at ``slider_at_scan`` (the estimate's own slider coordinate), in um."""
    return (slider - slider_at_scan - distance_m) * 1e6


def test_rcm_motion_along_the_needle_holds_at_the_depth_limit() -> None:
    """Issue 21: RCM mode's translation along the needle drives the slider too; with a fresh
    depth estimate it stops at the 200 um hard limit, as insertion's budget does, instead of
    passing it and tripping a loop later: neither the command nor the slider goes deeper, and
    nothing trips."""
    bench = Bench()
    bench.into_rcm(insert_m=3e-3)
    bench.run(30)  # the insertion along the needle has come to rest
    bench.scan(0.3e-3)
    slider = bench.plant.motors_m[4]
    records = [bench.loop((0.0, 0.0, -1e-3, 0.0, 0.0)) for _ in range(300)]
    deepest_target = max(_depth_um(bench, slider, 0.3e-3, r.command.targets_m[4]) for r in records)
    assert deepest_target <= 200.0 + 1e-3
    assert _depth_um(bench, slider, 0.3e-3, bench.plant.motors_m[4]) == pytest.approx(
        200.0, abs=1e-3
    )
    assert records[-1].step_outcome is StepOutcome.HOLD_DEPTH_LIMIT
    assert all(r.level is SafetyLevel.NORMAL for r in records)
    # Backing out along the needle is still allowed (once Amax has turned the stick around).
    backing = [bench.loop((0.0, 0.0, 1e-3, 0.0, 0.0)) for _ in range(40)]
    assert backing[-1].step_outcome is StepOutcome.MOVED
    assert _depth_um(bench, slider, 0.3e-3, bench.plant.motors_m[4]) < 200.0 - 10.0


def test_leaving_insertion_at_the_limit_with_the_stick_pushed_goes_no_deeper() -> None:
    """Issue 21: the slider held at exactly 200 um in insertion, then `to_rcm` with the master
    still pushing along the needle: the old code accepted it with motion and its target took
    the tip to 215 um before oct_depth_limit tripped a loop later. Now the loop that changes
    mode, and every loop after it, holds at the limit."""
    bench = Bench()
    bench.into_rcm(insert_m=3e-3)
    bench.run(30)
    bench.scan(0.1e-3)
    slider = bench.plant.motors_m[4]
    assert bench.loop(command=Command.TO_INSERTION).mode is Mode.INSERTION
    push = (0.0, 0.0, -1e-3, 0.0, 0.0)
    for _ in range(200):
        bench.loop(push)
    assert _depth_um(bench, slider, 0.1e-3, bench.plant.motors_m[4]) == pytest.approx(
        200.0, abs=1e-3
    )
    switched = bench.loop(push, command=Command.TO_RCM)
    assert switched.mode is Mode.RCM and switched.command_result.accepted
    records = [switched, *(bench.loop(push) for _ in range(50))]
    for record in records:
        assert _depth_um(bench, slider, 0.1e-3, record.command.targets_m[4]) <= 200.0 + 1e-3
        assert record.step_outcome is StepOutcome.HOLD_DEPTH_LIMIT
        assert record.level is SafetyLevel.NORMAL
    assert _depth_um(bench, slider, 0.1e-3, bench.plant.motors_m[4]) <= 200.0 + 1e-3


def test_a_stale_depth_near_the_retina_allows_no_advance_outside_insertion() -> None:
    """With the OCT silent for longer than its maximum age, RCM translation along the needle
    may not bring the tip within the insertion distance (0.5 mm) of the surface the last
    volume placed: nothing sees the retina now, so the old estimate only ever forbids."""
    bench = Bench()
    bench.into_rcm(insert_m=3e-3)
    bench.run(30)
    bench.scan(0.8e-3)
    slider = bench.plant.motors_m[4]
    max_age = bench.supervisor.params.oct.max_age_s
    bench.run(int(max_age / DT) + 2)  # the estimate goes stale with the slider still
    assert math.isnan(bench.records[-1].oct_distance_m)
    for _ in range(200):
        record = bench.loop((0.0, 0.0, -1e-3, 0.0, 0.0))
    advance = bench.plant.motors_m[4] - slider
    assert advance == pytest.approx(0.8e-3 - 0.5e-3, abs=1e-9)
    assert record.step_outcome is StepOutcome.HOLD_DEPTH_LIMIT


def test_leaving_the_eye_forgets_where_the_oct_placed_the_retina() -> None:
    """The review of issue 21: an estimate gone stale near the retina holds the slider 0.5 mm
    short of the surface it last placed; after the needle is withdrawn and `to_unconstrained`,
    that surface described another insertion (slider coordinates of a needle that has left
    the eye) and bounds nothing: registering again and inserting along the needle moves."""
    bench = Bench()
    bench.into_rcm(insert_m=1e-3)
    bench.run(30)
    bench.scan(0.6e-3)
    bench.run(int(bench.supervisor.params.oct.max_age_s / DT) + 2)  # the estimate goes stale
    out = (0.0, 0.0, 1e-3, 0.0, 0.0)
    for _ in range(200):
        record = bench.loop(out)
        if (1.0 - record.lambda_ratio) * bench.supervisor.model.needle_length_m <= 40e-6:
            break
    bench.run(10)
    assert bench.loop(command=Command.TO_UNCONSTRAINED).mode is Mode.UNCONSTRAINED
    assert bench.loop(command=Command.REGISTER).mode is Mode.RCM
    slider = bench.plant.motors_m[4]
    records = [bench.loop((0.0, 0.0, -1e-3, 0.0, 0.0)) for _ in range(150)]
    assert bench.plant.motors_m[4] - slider > 1.0e-3
    assert all(r.step_outcome is not StepOutcome.HOLD_DEPTH_LIMIT for r in records)


def test_disable_in_estop_powers_down_and_keeps_the_cause_and_x_rcm() -> None:
    """A deviation e-stop that cannot clear while the robot holds: disable powers down with
    the needle in the eye, x_rcm and the cause kept (reset refused), and re-registering at the
    current pose is the way back."""
    bench = Bench(BLIND)
    bench.into_rcm(insert_m=6e-3)
    _drift(bench, 0, 15e-6, 100)
    assert bench.records[-1].level is SafetyLevel.ESTOP
    assert not bench.loop(command=Command.RESET).command_result.accepted
    x_rcm = bench.records[-1].x_rcm
    record = bench.loop(command=Command.DISABLE)
    assert (record.mode, record.level, record.x_rcm) == (Mode.IDLE, SafetyLevel.ESTOP, x_rcm)
    assert bench.loop(command=Command.RESET).level is SafetyLevel.ESTOP
    assert bench.loop(command=Command.REGISTER).command_result.accepted
    # Out of the e-stop; Vmax, lowered by the deviation, is restored gradually from here.
    assert bench.loop(command=Command.RESET).level is SafetyLevel.SPEED_LIMITED


def test_the_watchdog_judges_its_own_clock_not_only_the_reported_period() -> None:
    """Defect 4 of issue 11: loops really 22 ms apart but reported as 15 ms stayed normal (the
    clock cross-check tolerates 7.5 ms). Three such loops are a late streak."""
    bench = Bench()
    bench.into_rcm()
    records = [bench.loop(loop_time_s=DT, period_s=0.022) for _ in range(200)]
    tripped = [i for i, r in enumerate(records) if EStopCause.LOOP_OVERRUN in r.new_causes]
    assert tripped and tripped[0] < 3
    assert all(r.level is SafetyLevel.ESTOP for r in records[tripped[0] :])


def test_an_overflowing_master_input_is_no_motion_with_a_reason() -> None:
    """Defect 6 of issue 11: an integer too large for a float raised OverflowError."""
    shaped = shape_master_input((10**400, 0, 0, 0, 0), (0.0,) * 5, SpeedLimits(), DT)
    assert not shaped.is_motion
    assert shaped.reason is ShapingReason.NON_FINITE_INPUT


def test_register_with_an_overflowing_master_input_is_recorded() -> None:
    """Defect 6 of issue 11: with REGISTER in the same loop the mode became rcm with x_rcm set
    while the record showed no command result."""
    bench = Bench()
    bench.loop(command=Command.ENABLE)
    record = bench.loop((10**400, 0, 0, 0, 0), command=Command.REGISTER)
    assert record.command_result is not None and record.command_result.accepted
    assert record.mode is Mode.RCM and record.x_rcm is not None
    assert record.shaping_reason is ShapingReason.NON_FINITE_INPUT
    assert not record.command.moving
    assert record.level is SafetyLevel.NORMAL
