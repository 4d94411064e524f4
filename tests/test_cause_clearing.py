"""A latched e-stop cause clears only when a condition the safety core measures says so (SPEC §5).

No mode change, ``disable``, registration or time in idle clears a cause; ``reset`` is refused
naming each cause that has not cleared and what would clear it. In e-stop only commands that
cannot move the needle are valid (``estop``, ``reset``, ``disable``, re-``register`` at the
current pose, ``rebaseline`` in idle). Each test drives the supervisor on the exact plant
(motors reach their targets, encoders report them).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from safety_core.encoder_monitor import EncoderReading
from safety_core.oct_monitor import OctReading
from safety_core.safety_states import Command, EStopCause, Mode, SafetyLevel
from tests.exact_plant import BLIND_MOTION, DT, Bench, Readings

PIVOT = (0.0, 0.0, 0.0, 0.0, math.radians(2.0))
INSERT = (0.0, 0.0, -1e-3, 0.0, 0.0)


def _into_insertion(bench: Bench) -> None:
    bench.into_rcm(insert_m=3e-3)
    bench.scan(0.3e-3)
    assert bench.loop(command=Command.TO_INSERTION).mode is Mode.INSERTION


def test_a_depth_estop_survives_every_way_out_of_insertion() -> None:
    """Defect 1: a volume beyond the hard limit trips oct_depth_limit; leaving insertion is not
    valid in e-stop, disable keeps the cause, and reset stays refused until an OCT volume
    shows the tip above the retina."""
    bench = Bench()
    _into_insertion(bench)
    bench.oct = OctReading(-0.25e-3, bench.plant.time_s)
    tripped = bench.loop()
    assert EStopCause.OCT_DEPTH_LIMIT in tripped.new_causes
    for command in (Command.TO_RCM, Command.TO_UNCONSTRAINED, Command.ENABLE):
        refused = bench.loop(command=command)
        assert not refused.command_result.accepted, command
        assert refused.mode is Mode.INSERTION and refused.level is SafetyLevel.ESTOP
    reset = bench.loop(command=Command.RESET)
    assert not reset.command_result.accepted
    assert "oct_depth_limit" in reset.command_result.reason
    assert "above the retina" in reset.command_result.reason
    idle = bench.loop(command=Command.DISABLE)
    assert (idle.mode, idle.level) == (Mode.IDLE, SafetyLevel.ESTOP)
    assert EStopCause.OCT_DEPTH_LIMIT in idle.active_causes
    bench.run(100)
    assert not bench.loop(command=Command.RESET).command_result.accepted
    assert not bench.loop(command=Command.ENABLE).command_result.accepted
    # Two agreeing volumes (a shallow one needs confirming) put the tip above the retina.
    for _ in range(3):
        bench.oct = OctReading(50e-6, bench.plant.time_s)
        bench.run(200)
    cleared = bench.loop(command=Command.RESET)
    assert cleared.command_result.accepted, cleared.command_result.reason
    assert cleared.level is SafetyLevel.NORMAL


def test_rcm_motion_after_a_depth_estop_never_drives_the_tip_deeper() -> None:
    """Defect 1, the consequence: whatever the operator tries after the depth e-stop, the
    slider never advances again while the cause is latched."""
    bench = Bench()
    _into_insertion(bench)
    bench.oct = OctReading(-0.25e-3, bench.plant.time_s)
    assert bench.loop().level is SafetyLevel.ESTOP
    slider = bench.plant.motors_m[4]  # the command in flight before the e-stop has run
    for command in (Command.TO_RCM, Command.RESET, Command.DISABLE, Command.RESET, Command.ENABLE):
        bench.loop(INSERT, command=command)
        bench.run(20, INSERT)
    assert bench.plant.motors_m[4] <= slider + 1e-12


def _drive_off_the_rcm(bench: Bench) -> None:
    """Shove motor 1 a little every loop until d_rcm reaches eps (the motion monitors are
    blinded, so that the deviation monitor is the one that acts)."""
    for _ in range(400):
        bench.plant.shove(0, 15e-6)
        if bench.loop().level is SafetyLevel.ESTOP:
            return
    raise AssertionError("d_rcm never tripped")


def test_a_deviation_estop_is_not_left_by_disabling_with_the_needle_in_the_eye() -> None:
    """Defect 3: after a d_rcm >= eps e-stop, disable keeps x_rcm and the cause; reset is
    refused (the needle is in the eye and x_rcm was not re-registered), enable too. Re-
    registering at the current pose clears it, and enable then resumes RCM motion, not free
    motion, with the needle in the eye."""
    bench = Bench(BLIND_MOTION)
    bench.into_rcm(insert_m=2.2e-3)
    x_rcm = bench.records[-1].x_rcm
    _drive_off_the_rcm(bench)
    assert EStopCause.RCM_DEVIATION in bench.records[-1].active_causes
    idle = bench.loop(command=Command.DISABLE)
    assert (idle.mode, idle.level) == (Mode.IDLE, SafetyLevel.ESTOP)
    assert idle.x_rcm == x_rcm, "x_rcm is kept while the needle is in the eye"
    refused = bench.loop(command=Command.RESET)
    assert not refused.command_result.accepted
    assert "rcm_deviation" in refused.command_result.reason
    assert "register" in refused.command_result.reason
    assert not bench.loop(command=Command.ENABLE).command_result.accepted
    bench.run(30)
    assert not bench.loop(command=Command.RESET).command_result.accepted
    again = bench.loop(command=Command.REGISTER)
    assert again.command_result.accepted, again.command_result.reason
    assert (again.mode, again.level) == (Mode.IDLE, SafetyLevel.ESTOP)
    assert again.x_rcm != x_rcm
    reset = bench.loop(command=Command.RESET)
    assert reset.command_result.accepted, reset.command_result.reason
    enabled = bench.loop(command=Command.ENABLE)
    assert enabled.mode is Mode.RCM, "the needle is in the eye: RCM motion, not free motion"
    assert enabled.x_rcm == again.x_rcm


def test_reregistration_clears_only_the_deviation_cause() -> None:
    """A late loop latched with the deviation: re-registering clears rcm_deviation, not
    loop_overrun, which waits for loops on time."""
    bench = Bench(BLIND_MOTION)
    bench.into_rcm(insert_m=2.2e-3)
    _drive_off_the_rcm(bench)
    bench.loop(loop_time_s=0.031)
    assert EStopCause.LOOP_OVERRUN in bench.records[-1].active_causes
    assert bench.loop(command=Command.REGISTER, loop_time_s=0.020).command_result.accepted
    refused = bench.loop(command=Command.RESET, loop_time_s=0.020)
    assert not refused.command_result.accepted
    assert "loop_overrun" in refused.command_result.reason
    assert "rcm_deviation" not in refused.command_result.reason
    assert refused.command_result.reason.count(" latched (clears when ") == 1
    bench.run(3)
    assert bench.loop(command=Command.RESET).command_result.accepted


def _nan(motor: int):
    def corrupt(readings: Readings) -> Readings:
        reading = readings[motor]
        assert reading is not None
        readings[motor] = EncoderReading(math.nan, reading.timestamp_s)
        return readings

    return corrupt


def _offset(motor: int, offset_m: float):
    def corrupt(readings: Readings) -> Readings:
        reading = readings[motor]
        assert reading is not None
        readings[motor] = EncoderReading(reading.position_m + offset_m, reading.timestamp_s)
        return readings

    return corrupt


def test_an_encoder_rejected_while_holding_is_rebaselined_in_idle() -> None:
    """Defect 5: a 25 um bump while holding latches encoder_implausible; no time in idle
    clears it, but re-baselining the encoders in idle (motors unpowered) does, once the
    readings then stay steady, and the robot can be enabled again."""
    bench = Bench()
    bench.into_rcm(insert_m=1e-3)
    bench.run(10)
    bench.plant.shove(2, 25e-6)
    tripped = bench.loop()
    assert EStopCause.ENCODER_IMPLAUSIBLE in tripped.new_causes
    assert bench.loop(command=Command.DISABLE).mode is Mode.IDLE
    bench.run(int(30.0 / DT))
    refused = bench.loop(command=Command.RESET)
    assert not refused.command_result.accepted
    assert "rebaseline" in refused.command_result.reason
    assert not bench.loop(command=Command.ENABLE).command_result.accepted
    rebaselined = bench.loop(command=Command.REBASELINE)
    assert rebaselined.command_result.accepted, rebaselined.command_result.reason
    bench.run(3)
    reset = bench.loop(command=Command.RESET)
    assert reset.command_result.accepted, reset.command_result.reason
    assert bench.loop(command=Command.ENABLE).mode is Mode.RCM


def test_rebaseline_is_valid_only_in_idle_at_estop() -> None:
    bench = Bench()
    bench.into_rcm()
    assert not bench.loop(command=Command.REBASELINE).command_result.accepted
    bench.loop(command=Command.ESTOP)
    assert not bench.loop(command=Command.REBASELINE).command_result.accepted
    bench.loop(command=Command.DISABLE)
    assert bench.loop(command=Command.REBASELINE).command_result.accepted


def test_an_encoder_offset_stays_implausible_however_long_it_lasts() -> None:
    """Defect 7: a 0.3 mm offset appearing on a channel while its motor moves is implausible,
    and stays so while the robot holds in e-stop: the jump allowance grows only with the
    motion commanded since the last good sample, and a hold commands none. Reset is refused
    throughout; the offset reading is never accepted as the motor's position."""
    bench = Bench()
    bench.into_rcm(insert_m=2e-3)
    bench.run(10, PIVOT)
    bench.corrupt = _offset(1, 0.3e-3)
    records = [bench.loop(PIVOT) for _ in range(200)]
    assert EStopCause.ENCODER_IMPLAUSIBLE in records[0].new_causes
    assert all(EStopCause.ENCODER_IMPLAUSIBLE in r.present_causes for r in records)
    assert all(math.isnan(r.d_rcm_m) for r in records)
    refused = bench.loop(command=Command.RESET)
    assert not refused.command_result.accepted
    assert refused.level is SafetyLevel.ESTOP


def test_in_estop_only_commands_that_cannot_move_the_needle_are_valid() -> None:
    """Every mode-changing command but disable is refused in e-stop, in every mode."""
    bench = Bench()
    bench.into_rcm(insert_m=3e-3)
    bench.loop(command=Command.ESTOP)
    for command in (Command.TO_UNCONSTRAINED, Command.TO_INSERTION, Command.ENABLE):
        assert not bench.loop(command=command).command_result.accepted, command
    assert bench.records[-1].mode is Mode.RCM
    bench.scan(0.3e-3)
    assert not bench.loop(command=Command.TO_INSERTION).command_result.accepted


def test_every_cause_has_a_measured_clearing_condition() -> None:
    from safety_core.cause_clearing import CLEARING_CONDITIONS

    assert set(CLEARING_CONDITIONS) == set(EStopCause)


def test_a_deviation_exactly_at_eps_trips() -> None:
    """SPEC §5: the e-stop cause is d_rcm >= eps. Replay a drift with eps set to the very
    deviation one loop measured: that loop trips."""
    import dataclasses

    probe = Bench(BLIND_MOTION)
    probe.into_rcm(insert_m=6e-3)
    for _ in range(30):
        probe.plant.shove(0, 15e-6)
        measured = probe.loop().d_rcm_m
    params = dataclasses.replace(
        BLIND_MOTION,
        deviation=dataclasses.replace(BLIND_MOTION.deviation, tolerance_m=measured),
    )
    bench = Bench(params)
    bench.into_rcm(insert_m=6e-3)
    for _ in range(30):
        bench.plant.shove(0, 15e-6)
        record = bench.loop()
    assert record.d_rcm_m == measured
    assert EStopCause.RCM_DEVIATION in record.present_causes


def test_a_failsafe_stop_is_logged_once_and_clears_after_three_readable_loops() -> None:
    bench = Bench()
    bench.into_rcm(insert_m=1e-3)
    targets = bench.records[-1].command.targets_m.copy()
    first = bench.supervisor.step(None)  # type: ignore[arg-type]
    second = bench.supervisor.step("not a loop input")  # type: ignore[arg-type]
    assert first.new_causes == {EStopCause.INPUT_UNREADABLE}
    assert second.new_causes == frozenset(), "a cause is logged on its rising edge only"
    for record in (first, second):
        assert record.level is SafetyLevel.ESTOP
        assert EStopCause.INPUT_UNREADABLE in record.active_causes
        assert (record.command.targets_m == targets).all() and not record.command.moving
        assert record.shaped_speeds.tolist() == [0.0] * 5
    bench.run(2)
    refused = bench.loop(command=Command.RESET)
    assert not refused.command_result.accepted, "two readable loops are not three"
    assert "input_unreadable" in refused.command_result.reason
    assert bench.loop(command=Command.RESET).command_result.accepted


def test_a_solver_failure_streak_clears_when_a_probe_step_is_found_again() -> None:
    """One Newton iteration cannot take a 12 deg/s pivot to 0.1 um, so five loops of it trip;
    a small probe step converges in one, so the cause clears once the operator lets go."""
    from safety_core.rcm_controller import RcmControllerParams
    from safety_core.supervisor import SupervisorParams

    params = SupervisorParams(
        controller=RcmControllerParams(max_newton_iterations=1, tip_tolerance_m=1e-7)
    )
    bench = Bench(params)
    bench.into_rcm(insert_m=2e-3)
    pivot = (0.0, 0.0, 0.0, 0.0, math.radians(12.0))
    records = [bench.loop(pivot) for _ in range(40)]
    assert any(EStopCause.IK_FAILURE_STREAK in r.new_causes for r in records)
    assert bench.loop(command=Command.RESET).command_result.accepted

    never = SupervisorParams(controller=RcmControllerParams(tip_tolerance_m=1e-300))
    stuck = Bench(never)
    stuck.into_rcm(insert_m=2e-3)
    for _ in range(10):
        stuck.loop(pivot)
    refused = stuck.loop(command=Command.RESET)
    assert not refused.command_result.accepted
    assert "ik_failure_streak" in refused.command_result.reason


def test_the_reference_configuration_is_spec_3s() -> None:
    """SPEC §3: no step-size decrease, no online Vmax update, no d_rcm stop (nor the
    following-error budget at the RCM point, which is one); every other stop stays."""
    from safety_core.supervisor import SupervisorParams

    reference = SupervisorParams.reference_configuration()
    assert reference.controller.step_size_decrease is False
    assert reference.controller.max_correction_m == 0.0
    assert reference.controller.motor_speed_fraction == 1.0
    assert reference.deviation.vmax_reset is False
    assert reference.deviation.deviation_estop is False
    assert reference.following.guard_point is False
    assert reference.following.streak_loops == SupervisorParams().following.streak_loops
    assert reference.encoders == SupervisorParams().encoders
    assert reference.watchdog == SupervisorParams().watchdog


def test_a_late_loop_clears_after_exactly_three_loops_on_time() -> None:
    """SETTLE_LOOPS = 3 (45 ms, the encoder's maximum age): two good loops are not enough."""
    bench = Bench()
    bench.into_rcm()
    bench.loop(loop_time_s=0.031)
    bench.run(1)
    refused = bench.loop(command=Command.RESET)
    assert not refused.command_result.accepted
    assert "loop_overrun" in refused.command_result.reason
    assert bench.loop(command=Command.RESET).command_result.accepted


def test_a_rebaselined_robot_moves_from_where_it_is() -> None:
    """After a rebaseline in idle the baseline is the readings' positions: enabling and
    pivoting trips nothing (a baseline taken from anything else would jump the targets)."""
    bench = Bench()
    bench.into_rcm(insert_m=1e-3)
    bench.run(10)
    bench.plant.shove(2, 25e-6)
    bench.loop()
    bench.loop(command=Command.DISABLE)
    rebaselined = bench.loop(command=Command.REBASELINE)
    assert np.allclose(rebaselined.command.targets_m, bench.plant.motors_m, atol=1e-9), (
        "the hold is where the motors are"
    )
    bench.run(3)
    assert bench.loop(command=Command.RESET).command_result.accepted
    enabled = bench.loop(command=Command.ENABLE)
    assert np.allclose(enabled.command.targets_m, bench.plant.motors_m, atol=1e-9)
    records = bench.run(60, PIVOT), *[bench.loop(PIVOT) for _ in range(5)]
    assert all(r.level is not SafetyLevel.ESTOP for r in records)


def test_a_following_error_clears_after_exactly_three_loops_holding_where_told() -> None:
    bench = Bench()
    bench.into_rcm(insert_m=2e-3)
    bench.run(10, PIVOT)
    bench.plant.step_fraction[0] = 0.0
    while bench.loop(PIVOT).level is not SafetyLevel.ESTOP:
        pass
    assert EStopCause.FOLLOWING_ERROR in bench.records[-1].active_causes
    bench.run(1)
    refused = bench.loop(command=Command.RESET)
    assert not refused.command_result.accepted, "two loops holding are not three"
    assert "following_error" in refused.command_result.reason
    assert bench.loop(command=Command.RESET).command_result.accepted


def _creeping(motor: int, per_loop_m: float, stray: list[float]) -> Callable[[Readings], Readings]:
    """An encoder whose reading creeps ``per_loop_m`` a loop while its motor stands still."""

    def corrupt(readings: Readings) -> Readings:
        stray[0] += per_loop_m
        reading = readings[motor]
        assert reading is not None
        readings[motor] = EncoderReading(reading.position_m + stray[0], reading.timestamp_s)
        return readings

    return corrupt


@pytest.mark.parametrize(
    ("motor", "per_loop_um", "loops_per_stop"),
    [(0, 0.4, 45), (1, 0.4, 45), (2, 0.1, 49), (3, 1.0, 10), (4, 0.4, 45), (2, 0.25, 30)],
)
def test_a_creeping_reading_trips_however_many_resets_come_between(
    motor: int, per_loop_um: float, loops_per_stop: int
) -> None:
    """Issue 21: a reading creeping under every per-loop allowance (the encoder's 22 um,
    the following monitor's 0.5 um floor) while its motor is still, in RCM mode, with the
    operator pressing estop, waiting and reset, 17 times over. Each stop alone sees less than
    the 20 um hold tolerance; the old reset re-anchored the hold at the crept reading, and the
    reading ended 306 um off with no cause raised. A reading moves its baseline only by
    commanded motion or rebaseline, so the strays add up across the stops: motion_inconsistent
    trips before 25 um, and no reset is accepted after it (only a rebaseline in idle clears
    it)."""
    bench = Bench()
    bench.into_rcm(insert_m=1e-3)
    bench.run(10)
    stray = [0.0]
    bench.corrupt = _creeping(motor, per_loop_um * 1e-6, stray)
    tripped_at = None
    for _ in range(17):
        assert bench.loop(command=Command.ESTOP).level is SafetyLevel.ESTOP
        for _ in range(loops_per_stop):
            record = bench.loop()
            if tripped_at is None and EStopCause.MOTION_INCONSISTENT in record.present_causes:
                tripped_at = stray[0]
        reset = bench.loop(command=Command.RESET)
        if tripped_at is not None:
            assert not reset.command_result.accepted
            assert "motion_inconsistent" in reset.command_result.reason
    assert tripped_at is not None, f"no cause after {stray[0] * 1e6:.0f} um of stray"
    assert tripped_at <= 25e-6
    # The way out: power down, take the readings as the motors' positions, then reset.
    bench.corrupt = None
    assert bench.loop(command=Command.DISABLE).mode is Mode.IDLE
    assert bench.loop(command=Command.REBASELINE).command_result.accepted
    bench.run(3)
    assert bench.loop(command=Command.RESET).command_result.accepted
