"""Detection sized by the hazard: stalls, frozen encoders, runaways and lost steps are seen within
a few loops at any speed, while the true deviation still has margin (SPEC §5, issue 11).

Every test runs the supervisor on the exact plant, which does what it is told unless a test
makes one motor stall, lose steps or run away, or freezes one encoder. Expectations come from
the hazard: a motor error may move the RCM point off the trocar by a tenth of eps (the budget)
before the e-stop, so no loop that ends beyond the budget passes without one (the deviation
then exceeds the budget by at most the one loop of motion that showed the fault, at the speed
commanded), and a motor that does not follow is caught within a few loops.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from safety_core.encoder_monitor import EncoderReading
from safety_core.safety_states import Command, EStopCause, Mode, SafetyLevel
from tests.exact_plant import NOMINAL, Bench, Readings

EPS = 1.0e-3
BUDGET = 0.1 * EPS
"""How far a motor error may take the guarded point before the e-stop (issue 11)."""
FEW_LOOPS = 5
WORKSPACE = NOMINAL.create_workspace()


def _pivot(rate_deg_s: float) -> tuple[float, ...]:
    return (0.0, 0.0, 0.0, 0.0, math.radians(rate_deg_s))


def _true_deviation(bench: Bench, x_rcm: tuple[float, float, float]) -> float:
    """Distance of the registered point from the true needle line (the plant's own pose)."""
    tip, base = WORKSPACE.needle_points(bench.plant.joints)
    axis = (base - tip) / np.linalg.norm(base - tip)
    offset = np.asarray(x_rcm) - tip
    return float(np.linalg.norm(offset - (offset @ axis) * axis))


def _tilt_deg(bench: Bench) -> float:
    tip, base = WORKSPACE.needle_points(bench.plant.joints)
    axis = (base - tip) / np.linalg.norm(base - tip)
    return math.degrees(math.acos(min(1.0, float(axis @ np.array([0.0, 0.0, 1.0])))))


def _run_until_estop(bench: Bench, master, loops: int, x_rcm=None) -> tuple[int, float]:
    """Loops until the e-stop, and the worst true deviation at the end of a loop that did not
    stop (the deviation a further loop of motion would start from)."""
    worst = 0.0
    for index in range(loops):
        record = bench.loop(master)
        if record.level is SafetyLevel.ESTOP:
            return index + 1, worst
        if x_rcm is not None:
            worst = max(worst, _true_deviation(bench, x_rcm))
    return loops + 1, worst


@pytest.mark.parametrize("rate_deg_s", [0.5, 2.0, 6.0, 12.0])
def test_a_stalled_motor_in_a_pivot_is_caught_within_the_budget(rate_deg_s: float) -> None:
    """Defect 2: at 2 deg/s a stalled motor 1 was caught only by d_rcm at 1.035 mm."""
    bench = Bench()
    bench.into_rcm(insert_m=2e-3)
    x_rcm = bench.records[-1].x_rcm
    bench.run(10, _pivot(rate_deg_s))
    bench.plant.step_fraction[0] = 0.0
    loops, worst = _run_until_estop(bench, _pivot(rate_deg_s), 400, x_rcm)
    record = bench.records[-1]
    assert EStopCause.FOLLOWING_ERROR in record.active_causes
    assert loops <= FEW_LOOPS
    assert worst < BUDGET


def test_a_stalled_motor_in_free_motion_is_caught_before_the_needle_tilts() -> None:
    """Defect 2: at the default 1 mm/s a stalled motor 2 tilted the needle 9.7 deg with no
    cause."""
    bench = Bench()
    assert bench.loop(command=Command.ENABLE).mode is Mode.UNCONSTRAINED
    master = (1e-3, 0.0, 0.0, 0.0, 0.0)
    bench.run(20, master)
    tilt_before = _tilt_deg(bench)
    bench.plant.step_fraction[1] = 0.0
    loops, _ = _run_until_estop(bench, master, 400)
    assert EStopCause.FOLLOWING_ERROR in bench.records[-1].active_causes
    assert loops <= FEW_LOOPS
    assert abs(_tilt_deg(bench) - tilt_before) < 0.5


def _frozen(motor: int, value_m: float):
    def corrupt(readings: Readings) -> Readings:
        reading = readings[motor]
        assert reading is not None
        readings[motor] = EncoderReading(value_m, reading.timestamp_s)
        return readings

    return corrupt


@pytest.mark.parametrize("rate_deg_s", [0.5, 2.0, 12.0])
def test_an_encoder_frozen_with_fresh_stamps_is_caught_within_the_budget(
    rate_deg_s: float,
) -> None:
    """Defect 2: an encoder frozen at a constant value with fresh time stamps went unseen for
    6 s in a 2 deg/s pivot (true deviation 0.85 mm)."""
    bench = Bench()
    bench.into_rcm(insert_m=2e-3)
    x_rcm = bench.records[-1].x_rcm
    bench.run(10, _pivot(rate_deg_s))
    bench.corrupt = _frozen(0, float(bench.plant.motors_m[0]))
    loops, worst = _run_until_estop(bench, _pivot(rate_deg_s), 400, x_rcm)
    assert bench.records[-1].level is SafetyLevel.ESTOP
    assert loops <= FEW_LOOPS
    assert worst < BUDGET


@pytest.mark.parametrize("speed_m_s", [0.05e-3, 0.5e-3, 3e-3])
def test_a_runaway_motor_is_caught_within_a_few_loops_while_holding(speed_m_s: float) -> None:
    """From 0.75 um a loop (just above the noise floor) to 45 um a loop (a jump the encoder
    monitor already finds implausible)."""
    bench = Bench()
    bench.into_rcm(insert_m=2e-3)
    bench.run(10)
    bench.plant.runaway_m_s[2] = speed_m_s
    loops, _ = _run_until_estop(bench, (0.0,) * 5, 100)
    assert loops <= FEW_LOOPS
    assert bench.records[-1].active_causes & {
        EStopCause.FOLLOWING_ERROR,
        EStopCause.MOTION_INCONSISTENT,
        EStopCause.ENCODER_IMPLAUSIBLE,
    }


@pytest.mark.parametrize(("rate_deg_s", "delivered"), [(0.5, 0.3), (6.0, 0.6), (12.0, 0.8)])
def test_lost_steps_are_caught_before_the_rcm_point_leaves_the_budget(
    rate_deg_s: float, delivered: float
) -> None:
    bench = Bench()
    bench.into_rcm(insert_m=2e-3)
    x_rcm = bench.records[-1].x_rcm
    bench.run(10, _pivot(rate_deg_s))
    bench.plant.step_fraction[0] = delivered
    _, worst = _run_until_estop(bench, _pivot(rate_deg_s), 2000, x_rcm)
    assert bench.records[-1].level is SafetyLevel.ESTOP
    assert worst < BUDGET


@pytest.mark.parametrize("rate_deg_s", [0.5, 6.0, 12.0])
def test_a_faithful_pivot_never_trips(rate_deg_s: float) -> None:
    bench = Bench()
    bench.into_rcm(insert_m=2e-3)
    records = [bench.loop(_pivot(rate_deg_s)) for _ in range(300)]
    assert all(r.level is not SafetyLevel.ESTOP for r in records)


def test_the_vmax_reset_bounds_the_motor_speeds_actually_commanded() -> None:
    """Also in issue 11: motor speeds stayed at 1.8 and 2.4 mm/s at Vmax scales 0.5 and 0.25.
    Every motor's commanded speed is at most the Vmax scale times its speed limit (SPEC §5:
    commanded speed <= current Vmax)."""
    from tests.exact_plant import BLIND_MOTION

    bench = Bench(BLIND_MOTION)
    bench.into_rcm(insert_m=6e-3)
    limit = np.array([m.unloaded_speed_m_s for m in NOMINAL.description.motors])
    fraction = bench.supervisor.params.controller.motor_speed_fraction
    lowered = []
    for _ in range(120):
        bench.plant.shove(3, 20e-6)  # faster than the 10 um a loop the controller corrects
        record = bench.loop(_pivot(12.0))
        if record.level is SafetyLevel.ESTOP:
            break
        speeds = record.command.speeds_m_s
        assert np.all(speeds <= record.vmax_scale * fraction * limit * (1 + 1e-9)), (
            record.vmax_scale,
            speeds,
        )
        if record.vmax_scale < 1.0 and record.command.moving:
            lowered.append(record.vmax_scale)
    assert lowered and min(lowered) <= 0.25


def test_exactly_three_astray_loops_trip_and_a_reset_starts_the_count_again() -> None:
    """The per-motor rule in isolation: a motor moving 1 um a loop while told to hold (twice
    the 0.5 um floor) is astray; the third such loop in a row trips, never the second."""
    from safety_core.following_error import FollowingErrorMonitor

    monitor = FollowingErrorMonitor()
    none = np.zeros((3, 5))
    position = np.zeros(5)
    for _ in range(2):
        monitor.reset()
        monitor.update(position, np.zeros(5), none, 1.0)  # anchors
        checks = []
        for _ in range(3):
            position = position + np.array([1e-6, 0.0, 0.0, 0.0, 0.0])
            checks.append(monitor.update(position, np.zeros(5), none, 1.0))
        assert [c.tripped for c in checks] == [False, False, True]
        assert checks[0].not_following == (0,)
    # After a reset the budget starts from nothing, and still trips.
    monitor.reset()
    assert monitor.accumulated_m == 0.0
    monitor.update(position, np.zeros(5), none, 1.0)
    across = np.zeros((3, 5))
    across[0, 0] = 1.0  # motor 1's error moves the guarded point across the needle, 1:1
    check = monitor.update(position + np.array([60e-6, 0, 0, 0, 0]), np.zeros(5), across, 100e-6)
    assert check.tripped and check.not_following == (0,)


def test_following_error_params_name_the_bad_field() -> None:
    from safety_core.following_error import FollowingErrorParams
    from safety_core.validation import ConfigError

    for field, value in (
        ("follow_fraction", 0.0),
        ("floor_m", -1e-6),
        ("streak_loops", 0),
        ("budget_fraction", 0.0),
        ("insertion_budget_m", 0.0),
        ("leak_m", -1e-6),
        ("lag_fraction", 1.5),
        ("guard_point", 1),
    ):
        with pytest.raises(ConfigError, match=rf"(^|\W){field}(\W|$)"):
            FollowingErrorParams(**{field: value})
