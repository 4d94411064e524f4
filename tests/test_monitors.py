"""The safety monitors one by one: Vmax reset, encoders, motion consistency, watchdog, OCT."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, example, given
from hypothesis import strategies as st

from safety_core.deviation_monitor import DeviationSafetyParams, update_vmax_scale
from safety_core.encoder_monitor import EncoderFrame, EncoderMonitor, EncoderReading
from safety_core.loop_watchdog import LoopWatchdog
from safety_core.motion_consistency import MotionConsistencyMonitor, MotionConsistencyParams
from safety_core.oct_monitor import DepthEstimator, OctMonitorParams, OctReading
from safety_core.safety_states import EStopCause
from safety_core.validation import ConfigError
from tests.strategies import NOMINAL

DT = 0.015
PARAMS = DeviationSafetyParams()

# -- Vmax reset -------------------------------------------------------------------------------


@given(scale=st.floats(PARAMS.floor_scale, 1.0), d_rcm=st.floats(0.0, 5e-3))
def test_vmax_scale_follows_the_deviation(scale: float, d_rcm: float) -> None:
    new = update_vmax_scale(scale, d_rcm, DT, PARAMS)
    assert PARAMS.floor_scale <= new <= 1.0
    if d_rcm >= PARAMS.limit_threshold_m:
        assert new <= max(PARAMS.floor_scale, scale * PARAMS.decrease_factor)
    elif d_rcm < PARAMS.restore_threshold_m:
        assert new == pytest.approx(min(1.0, scale + PARAMS.restore_per_s * DT))
    else:
        assert new == scale, "hysteresis band: hold"


def test_vmax_halves_to_the_floor_and_restores_in_about_a_second() -> None:
    scale = 1.0
    for _ in range(10):
        scale = update_vmax_scale(scale, 0.9e-3, DT, PARAMS)
    assert scale == PARAMS.floor_scale
    loops = 0
    while scale < 1.0:
        scale = update_vmax_scale(scale, 0.1e-3, DT, PARAMS)
        loops += 1
    assert loops * DT == pytest.approx((1.0 - PARAMS.floor_scale) / PARAMS.restore_per_s, abs=DT)


def test_unknown_deviation_counts_as_large_and_reference_never_limits() -> None:
    assert update_vmax_scale(1.0, math.nan, DT, PARAMS) == 0.5
    reference = DeviationSafetyParams.reference_configuration()
    assert update_vmax_scale(0.3, 5e-3, DT, reference) == 1.0
    assert not reference.deviation_estop


def test_deviation_params_validate() -> None:
    with pytest.raises(ConfigError, match="kappa"):
        DeviationSafetyParams(kappa=1.5)


# -- encoders ---------------------------------------------------------------------------------


def _readings(positions: list[float], stamp: float) -> list[EncoderReading | None]:
    return [EncoderReading(p, stamp) for p in positions]


HOME = list(NOMINAL.transmission.motors_from_joints(NOMINAL.home_q))


def test_plausible_readings_pass() -> None:
    monitor = EncoderMonitor(NOMINAL)
    check = monitor.check(_readings(HOME, 0.0), 0.0)
    assert check.valid and not check.causes
    moved = [p + 0.1e-3 for p in HOME]  # 0.1 mm in 15 ms: 6.7 mm/s, below 10 mm/s
    assert monitor.check(_readings(moved, DT), DT).valid


@pytest.mark.parametrize(
    ("corrupt", "cause"),
    [
        (lambda r: None, EStopCause.ENCODER_MISSING),
        (lambda r: EncoderReading(math.nan, r.timestamp_s), EStopCause.ENCODER_NON_FINITE),
        (lambda r: EncoderReading(r.position_m, math.inf), EStopCause.ENCODER_NON_FINITE),
        (lambda r: EncoderReading(r.position_m, r.timestamp_s - 0.1), EStopCause.ENCODER_FROZEN),
        (
            lambda r: EncoderReading(r.position_m + 1e-3, r.timestamp_s),
            EStopCause.ENCODER_IMPLAUSIBLE,
        ),
        (lambda r: EncoderReading(0.5, r.timestamp_s), EStopCause.ENCODER_IMPLAUSIBLE),
        (lambda r: EncoderReading("3", r.timestamp_s), EStopCause.ENCODER_MISSING),
    ],
)
def test_each_encoder_fault_is_named(corrupt, cause: EStopCause) -> None:
    monitor = EncoderMonitor(NOMINAL)
    monitor.check(_readings(HOME, 0.0), 0.0)
    readings = _readings(HOME, DT)
    readings[2] = corrupt(readings[2])
    check = monitor.check(readings, DT)
    assert not check.valid
    assert check.causes == {cause}
    assert check.faulty_motors == (2,)


def test_time_running_backwards_is_implausible() -> None:
    monitor = EncoderMonitor(NOMINAL)
    monitor.check(_readings(HOME, 1.0), 1.0)
    assert monitor.check(_readings(HOME, 0.99), 1.0).causes == {EStopCause.ENCODER_IMPLAUSIBLE}


def test_wrong_count_of_readings_is_missing() -> None:
    monitor = EncoderMonitor(NOMINAL)
    assert monitor.check(_readings(HOME[:4], 0.0), 0.0).causes == {EStopCause.ENCODER_MISSING}
    assert monitor.check(None, 0.0).causes == {EStopCause.ENCODER_MISSING}


samples = st.floats(-2e-3, 2e-3) | st.sampled_from([math.nan, math.inf, 1.0])
stamps = st.floats(-0.1, 0.1) | st.sampled_from([math.nan, -math.inf, 1.0])


@given(
    loops=st.lists(
        st.tuples(
            st.lists(samples, min_size=5, max_size=5), st.lists(stamps, min_size=5, max_size=5)
        ),
        min_size=1,
        max_size=8,
    )
)
def test_a_frame_of_readings_is_judged_as_the_same_readings_one_by_one(
    loops: list[tuple[list[float], list[float]]],
) -> None:
    """An EncoderFrame is only another form of five readings: loop after loop, the monitor's
    verdicts (positions, causes, failed channels) are those of the same EncoderReading list."""
    by_frame, by_list = EncoderMonitor(NOMINAL), EncoderMonitor(NOMINAL)
    for index, (offsets, ages) in enumerate(loops):
        now = DT * index
        positions = np.array(HOME) + np.array(offsets)
        times = now - np.array(ages)
        frame = EncoderFrame(positions, times)
        listed = [
            EncoderReading(p, t) for p, t in zip(positions.tolist(), times.tolist(), strict=True)
        ]
        np.testing.assert_array_equal(  # NaN as NaN
            [(r.position_m, r.timestamp_s) for r in frame.readings()],
            [(r.position_m, r.timestamp_s) for r in listed],
        )
        framed, one_by_one = by_frame.check(frame, now), by_list.check(listed, now)
        assert framed.causes == one_by_one.causes
        assert framed.faulty_motors == one_by_one.faulty_motors
        if one_by_one.positions_m is None:
            assert framed.positions_m is None
        else:
            np.testing.assert_array_equal(framed.positions_m, one_by_one.positions_m)


def test_the_monitor_keeps_its_own_copy_of_a_frame() -> None:
    """A caller reusing its frame's arrays changes nothing the monitor took from it."""
    monitor = EncoderMonitor(NOMINAL)
    positions, times = np.array(HOME), np.zeros(5)
    check = monitor.check(EncoderFrame(positions, times), 0.0)
    positions += 1e-3
    np.testing.assert_array_equal(check.positions_m, HOME)
    assert monitor.check(_readings(HOME, DT), DT).valid  # its baseline did not move either


@pytest.mark.parametrize(
    "positions, times, error",
    [
        ([0.0] * 5, np.zeros(5), TypeError),  # a list, not an array
        (np.zeros(5, dtype=np.float32), np.zeros(5), TypeError),
        (np.zeros((1, 5)), np.zeros((1, 5)), TypeError),
        (np.zeros(5), np.zeros(4), ValueError),
    ],
)
def test_a_malformed_frame_is_refused_where_it_is_built(
    positions: object, times: object, error: type[Exception]
) -> None:
    with pytest.raises(error, match=r"positions_m|timestamps_s"):
        EncoderFrame(positions, times)  # type: ignore[arg-type]


def test_a_frame_of_the_wrong_count_is_missing() -> None:
    monitor = EncoderMonitor(NOMINAL)
    frame = EncoderFrame(np.array(HOME[:4]), np.zeros(4))
    assert monitor.check(frame, 0.0).causes == {EStopCause.ENCODER_MISSING}


# -- motion consistency -----------------------------------------------------------------------


def _track(
    monitor: MotionConsistencyMonitor,
    loops: int,
    follows: float,
    rng: np.random.Generator,
    speed: float = 5e-3,
    noise: float = 0.0,
) -> int | None:
    """Command motor 0 at ``speed``; the motor achieves ``follows`` of each step. Returns the
    loop at which the monitor tripped, or None."""
    position = np.zeros(5)
    monitor.reset(position)
    commanded = np.zeros(5)
    commanded[0] = speed * DT
    for loop in range(loops):
        position = position.copy()
        position[0] += speed * DT * follows * (1.0 + noise * rng.standard_normal())
        check = monitor.update(position, commanded, DT)
        if check.tripped:
            return loop
    return None


def test_faithful_motor_with_step_noise_never_trips() -> None:
    rng = np.random.default_rng(7)
    assert _track(MotionConsistencyMonitor(), 2000, 1.0, rng, noise=0.1) is None


def test_stalled_motor_trips_after_the_latency() -> None:
    params = MotionConsistencyParams()
    tripped = _track(MotionConsistencyMonitor(params), 200, 0.0, np.random.default_rng(1))
    assert tripped is not None
    assert tripped * DT >= params.latency_s - DT
    assert tripped * DT <= params.latency_s + 0.2


@pytest.mark.parametrize("follows", [0.0, 0.6, 1.0, 1.9])
def test_a_motor_within_its_command_adds_no_stray(follows: float) -> None:
    """What a command explains (none of it up to twice of it delivered: lag, a stall, an
    overshoot) moves the anchor with the motor: the stray stays where it was (the innovation
    and the following-error monitor judge how well the motor follows)."""
    monitor = MotionConsistencyMonitor()
    position = np.zeros(5)
    monitor.reset(position)
    step = np.array([10e-6, 0.0, 0.0, 0.0, 0.0])
    for _ in range(50):
        position = position + follows * step
        check = monitor.update(position, step, DT)
    assert check.hold_drift_m[0] == pytest.approx(0.0, abs=1e-15)


@pytest.mark.parametrize("command_m", [0.0, 1.5e-9, 0.12e-6])
def test_a_creep_under_sub_micrometre_commands_adds_up_to_the_tolerance(command_m: float) -> None:
    """Review of issue 21: a reading creeping 0.4 um a loop while its motor is commanded nothing,
    a 1.5 nm touch, or Algorithm 1's 0.12 um corrections: each loop's command explains at most
    its own size, the rest of the creep adds up, and the monitor trips once 20 um are past
    (a hold anchor that restarted at every commanded motion never did)."""
    params = MotionConsistencyParams()
    monitor = MotionConsistencyMonitor(params)
    position = np.zeros(5)
    monitor.reset(position)
    command = np.array([command_m, 0.0, 0.0, 0.0, 0.0])
    creep = 0.4e-6
    loop = 0
    for loop in range(1, 200):  # noqa: B007
        position = position + command + np.array([creep, 0.0, 0.0, 0.0, 0.0])
        check = monitor.update(position, command, DT)
        if check.tripped:
            break
    assert check.tripped_motors == (0,)
    unexplained = creep - command_m
    assert loop == pytest.approx(params.hold_tolerance_m / unexplained, abs=1.5)


def test_a_gap_in_the_readings_keeps_the_stray_and_forgets_the_unseen_loop() -> None:
    """A loop without readings (skip): its command is not known, so the next update takes the
    motor where it then is, but the stray it had before the gap stays."""
    monitor = MotionConsistencyMonitor()
    position = np.zeros(5)
    monitor.reset(position)
    position = position + np.array([15e-6, 0.0, 0.0, 0.0, 0.0])  # moved while holding
    assert monitor.update(position, np.zeros(5), DT).hold_drift_m[0] == pytest.approx(15e-6)
    monitor.skip()
    position = position + np.array([50e-6, 0.0, 0.0, 0.0, 0.0])  # during the gap, commanded
    assert monitor.update(position, np.zeros(5), DT).hold_drift_m[0] == pytest.approx(15e-6)
    position = position + np.array([6e-6, 0.0, 0.0, 0.0, 0.0])
    assert monitor.update(position, np.zeros(5), DT).tripped_motors == (0,)


def test_runaway_motor_trips() -> None:
    monitor = MotionConsistencyMonitor()
    position = np.zeros(5)
    monitor.reset(position)
    tripped = None
    for loop in range(100):
        position = position + np.array([0.0, 0.0, 2e-3 * DT, 0.0, 0.0])  # moves, uncommanded
        if monitor.update(position, np.zeros(5), DT).tripped_motors == (2,):
            tripped = loop
            break
    assert tripped is not None


# -- watchdog ---------------------------------------------------------------------------------


def test_watchdog_trips_on_one_missed_loop_or_a_late_streak() -> None:
    dog = LoopWatchdog()
    assert not dog.check(0.014)
    assert dog.check(0.031)
    dog.reset()
    late = [dog.check(t) for t in (0.019, 0.019, 0.014, 0.019, 0.019, 0.019)]
    assert late == [False, False, False, False, False, True]
    jitter = np.random.default_rng(3).uniform(0.0148, 0.0152, 10_000)
    assert not any(LoopWatchdog().check(float(t)) for t in jitter), "jitter must never trip"
    for bad in (math.nan, -0.01, 0.0, math.inf, "15 ms", True, 10**400):
        assert LoopWatchdog().check(bad)


# -- OCT --------------------------------------------------------------------------------------


def _estimator(slider_history: list[tuple[float, float]]) -> DepthEstimator:
    estimator = DepthEstimator(OctMonitorParams())
    for time_s, slider in slider_history:
        estimator.record_slider(time_s, slider)
    return estimator


def _observed(reading: object, now: float = 10.5) -> DepthEstimator:
    estimator = _estimator([(10.0, 0.005), (10.5, 0.005)])
    estimator.observe(reading, now)
    return estimator


def test_oct_guard_stale_and_depth() -> None:
    params = OctMonitorParams()
    near = _observed(OctReading(0.4e-3, 10.0))
    assert not near.tip_near_retina(10.5), "one volume is no ground to insert on"
    near.observe(OctReading(0.41e-3, 10.4), 10.5)
    assert near.tip_near_retina(10.5), "two that agree are"
    assert not near.tip_near_retina(10.4 + params.max_age_s + 0.1), "stale"
    assert not _observed(OctReading(0.6e-3, 10.0)).tip_near_retina(10.5)
    assert not _observed(OctReading(-1.0e-3, 10.0)).tip_near_retina(10.5), "already too deep"
    assert not _observed(None).tip_near_retina(10.0)
    assert _observed(None).insertion_causes(10.5) == {EStopCause.OCT_STALE}
    assert _observed(OctReading(-0.1e-3, 10.0)).insertion_causes(10.5) == frozenset()
    assert _observed(OctReading(-0.25e-3, 10.0)).insertion_causes(10.5) == {
        EStopCause.OCT_DEPTH_LIMIT
    }
    for garbage in (OctReading(math.nan, 10.0), OctReading(10**400, 10.0), "deep"):
        assert _observed(garbage).insertion_causes(10.5) == {EStopCause.OCT_STALE}
    assert _observed(OctReading(0.1e-3, 11.0)).insertion_causes(10.5) == {EStopCause.OCT_STALE}, (
        "a reading from the future is not believed"
    )


def test_depth_is_predicted_from_the_slider_advance_since_the_reading() -> None:
    """A reading 0.1 mm above the retina, then 0.25 mm of slider advance: 0.15 mm deep now."""
    estimator = _estimator([(1.0, 0.010), (2.0, 0.01025)])
    estimator.observe(OctReading(0.1e-3, 1.0), 2.0)
    assert estimator.predicted_distance_m(2.0) == pytest.approx(-0.15e-3)
    assert estimator.insertion_causes(2.0) == frozenset()
    assert estimator.depth_budget_m(2.0) == pytest.approx(0.05e-3)
    estimator.record_slider(2.5, 0.01031)
    assert estimator.insertion_causes(2.5) == {EStopCause.OCT_DEPTH_LIMIT}
    assert estimator.depth_budget_m(2.5) == 0.0


def test_a_late_reading_is_placed_at_its_scan_time() -> None:
    """A volume scanned at t = 1 s (slider at 10 mm) arrives at 3 s, after 0.1 mm of advance:
    it measures the surface where the slider stood then, not where it stands now."""
    estimator = _estimator([(1.0, 0.010), (2.0, 0.0101), (3.0, 0.0101)])
    estimator.observe(OctReading(0.3e-3, 1.0), 3.0)
    assert estimator.predicted_distance_m(3.0) == pytest.approx(0.2e-3)


def _within_the_gate(errors: list[float]) -> bool:
    """Whether each still volume lies within the gate of the mean before it: the OCT's error
    bound plus gate_sigmas of the mean's spread (sd / sqrt(n) after n volumes)."""
    p = OctMonitorParams()
    return all(
        abs(errors[n] - float(np.mean(errors[:n])))
        <= p.max_error_m + p.gate_sigmas * p.measurement_sd_m / math.sqrt(n)
        for n in range(1, len(errors))
    )


@example(errors=[-16.5e-6, 16.5e-6, -16.5e-6, 16.5e-6, 16.5e-6])
@given(errors=st.lists(st.floats(-16.5e-6, 16.5e-6), min_size=5, max_size=5))
def test_five_still_volumes_average_their_errors(errors: list[float]) -> None:
    """The calibration: five volumes with the slider still give their mean, with a fifth of
    one volume's variance, whenever each lies within the gate of the mean before it (an honest
    OCT, Gaussian with sd 5.5 um, falls outside in well under 0.3 % of volumes; such a volume
    waits as a candidate, see the next test)."""
    assume(_within_the_gate(errors))
    estimator = _estimator([(0.0, 0.01)])
    for index, error in enumerate(errors):
        estimator.record_slider(3.0 * index + 0.5, 0.01)
        estimator.observe(OctReading(0.3e-3 + error, 3.0 * index + 0.4), 3.0 * index + 0.5)
    assert estimator.accepted == 5
    assert estimator.predicted_distance_m(12.5) == pytest.approx(
        0.3e-3 + float(np.mean(errors)), abs=1e-9
    )
    sd = OctMonitorParams().measurement_sd_m
    assert estimator.distance_sd_m() == pytest.approx(sd / math.sqrt(5), rel=1e-6)


CLUSTER = [1.5661666819215037e-05] * 2 + [1.1215783400855553e-05] * 2
"""Four still volumes 13.4 um off on average: a 5-sigma cluster of the OCT's error."""


def _calibrate(errors: list[float]) -> DepthEstimator:
    estimator = _estimator([(0.0, 0.01)])
    for index, error in enumerate(errors):
        estimator.record_slider(3.0 * index + 0.5, 0.01)
        estimator.observe(OctReading(0.3e-3 + error, 3.0 * index + 0.4), 3.0 * index + 0.5)
    return estimator


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_a_still_volume_beyond_the_gate_is_judged_on_the_safe_side(sign: float) -> None:
    """A fifth volume 25 um from the mean of four, beyond its gate (16.5 + 3 x 2.75 um), is not
    averaged in. Deeper (the tip closer to the retina than the estimate): believed at once.
    Shallower: held as a candidate, the estimate stays where the four put it and the
    calibration asks for another volume."""
    errors = [sign * e for e in CLUSTER] + [-sign * 1.1608056806592916e-05]
    assert not _within_the_gate(errors)
    estimator = _calibrate(errors)
    predicted = estimator.predicted_distance_m(12.5)
    if sign > 0:  # the fifth reads a smaller distance: deeper
        assert predicted == pytest.approx(0.3e-3 + errors[4], abs=1e-9)
    else:
        assert estimator.candidates == 1
        assert predicted == pytest.approx(0.3e-3 + float(np.mean(errors[:4])), abs=1e-9)


def test_motor_slowed_ten_percent_by_load_is_not_a_fault() -> None:
    """The fastest motor of a 12 deg/s pivot, 10 % short of every step (SPEC §6: step size falls
    with load), for ten seconds."""
    assert (
        _track(
            MotionConsistencyMonitor(), 700, 0.9, np.random.default_rng(5), speed=7e-3, noise=0.05
        )
        is None
    )


def test_motor_delivering_half_its_steps_is_a_fault() -> None:
    assert (
        _track(MotionConsistencyMonitor(), 200, 0.5, np.random.default_rng(5), speed=7e-3)
        is not None
    )


def test_slow_drift_while_holding_is_caught() -> None:
    monitor = MotionConsistencyMonitor()
    position = np.zeros(5)
    monitor.reset(position)
    loops = 0
    for loops in range(1, 21):  # noqa: B007
        position = position + np.array([0.3e-3 * DT, 0.0, 0.0, 0.0, 0.0])  # 0.3 mm/s
        check = monitor.update(position, np.zeros(5), DT)
        if check.tripped:
            break
    assert check.tripped_motors == (0,)
    assert loops * 0.3e-3 * DT <= 20e-6 + 2 * 0.3e-3 * DT  # the tolerance plus two loops


def test_a_shallow_shift_is_believed_only_when_three_volumes_agree() -> None:
    """Tissue pressed by the tip moves with it: three volumes agreeing on a shallower surface
    are believed; outliers that disagree with each other, or two that agree, are not."""
    estimator = _estimator([(0.0, 0.010)])
    estimator.observe(OctReading(0.1e-3, 0.0), 0.5)
    for time_s, distance in ((1.5, 0.16e-3), (3.0, 0.22e-3), (4.5, 0.221e-3)):
        estimator.record_slider(time_s + 0.5, 0.010)
        estimator.observe(OctReading(distance, time_s), time_s + 0.5)
        assert estimator.predicted_distance_m(time_s + 0.5) == pytest.approx(0.1e-3)
        assert not estimator.confirmed
    estimator.record_slider(6.5, 0.010)
    estimator.observe(OctReading(0.219e-3, 6.0), 6.5)
    assert estimator.predicted_distance_m(6.5) == pytest.approx(0.219e-3), "confirmed"
    assert estimator.confirmed
    assert estimator.candidates == 4


def test_shallow_candidates_a_pressed_surface_cannot_explain_let_the_depth_go_stale() -> None:
    """A surface that moves away further than the slider advanced (a breathing retina) is no
    evidence: volumes that say so, and disagree, do not keep the depth fresh."""
    estimator = _estimator([(0.0, 0.010)])
    estimator.observe(OctReading(0.1e-3, 0.0), 0.5)
    max_age = OctMonitorParams().max_age_s
    for index, distance in enumerate((0.2e-3, 0.3e-3, 0.2e-3, 0.3e-3)):
        now = 3.0 * (index + 1)
        estimator.record_slider(now, 0.010)
        estimator.observe(OctReading(distance, now), now + 0.1)
    assert not estimator.fresh(max_age + 0.6)
    assert estimator.insertion_causes(max_age + 0.6) == {EStopCause.OCT_STALE}


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_two_agreeing_outliers_do_not_confirm_a_depth(sign: float) -> None:
    """Issue 11: two same-sign outliers within the gate of each other confirmed each other (and
    an insertion ended 'done' 29 um short). Two are only candidates; the next honest volume
    ends them, and the estimate is where the honest volumes put it."""
    estimator = _estimator([(0.0, 0.010)])
    for index in range(5):
        estimator.observe(OctReading(-80e-6, 3.0 * index), 3.0 * index + 0.1)
    for index, outlier in enumerate((35e-6, 42e-6)):
        now = 15.0 + 3.0 * index
        estimator.record_slider(now, 0.010)
        estimator.observe(OctReading(-80e-6 + sign * outlier, now), now + 0.1)
        assert not estimator.confirmed
    estimator.record_slider(21.0, 0.010)
    estimator.observe(OctReading(-81e-6, 21.0), 21.1)
    assert estimator.confirmed
    assert estimator.predicted_distance_m(21.1) == pytest.approx(-80e-6, abs=2e-6)


def test_the_depth_budget_counts_the_deformation_a_pressing_tip_stores() -> None:
    """The filter follows a surface that moves ahead of a pressing tip (distance stays 0); the
    budget still shrinks with every micrometre the slider advances past the surface as it
    was when insertion began."""
    estimator = _estimator([(0.0, 0.010)])
    estimator.observe(OctReading(0.05e-3, 0.0), 0.5)
    estimator.begin_insertion()
    for index, slider in enumerate((0.01005, 0.01010, 0.01015)):
        now = 3.0 * (index + 1)
        estimator.record_slider(now, slider)
        for repeat in (0.0, 0.1, 0.2):  # each pressed surface confirmed by the vote
            estimator.observe(OctReading(0.0, now + repeat), now + repeat + 0.05)
    assert estimator.predicted_distance_m(9.3) == pytest.approx(0.0, abs=1e-9)
    # 0.15 mm of advance, 0.05 mm of it to the surface: 0.1 mm pressed into the tissue.
    assert estimator.depth_bound_m(9.3) == pytest.approx(0.1e-3)
    assert estimator.depth_budget_m(9.3) == pytest.approx(0.1e-3)


def test_a_deep_outlier_is_believed_at_once_and_undone_by_an_agreeing_volume() -> None:
    estimator = _estimator([(0.0, 0.010)])
    estimator.observe(OctReading(0.2e-3, 0.0), 0.5)
    estimator.begin_insertion()
    estimator.record_slider(3.0, 0.010)
    estimator.observe(OctReading(0.05e-3, 3.0), 3.1)  # 150 um deeper: believed, unconfirmed
    assert estimator.predicted_distance_m(3.1) == pytest.approx(0.05e-3)
    assert not estimator.confirmed
    assert estimator.depth_bound_m(3.1) == pytest.approx(-0.2e-3), "the bound is not poisoned"
    estimator.record_slider(6.0, 0.010)
    estimator.observe(OctReading(0.201e-3, 6.0), 6.1)  # agrees with the estimate: outlier undone
    assert estimator.confirmed
    assert estimator.predicted_distance_m(6.1) == pytest.approx(0.2e-3, abs=2e-6)


def test_a_deep_shift_is_confirmed_by_three_agreeing_volumes() -> None:
    """Puncture: the surface springs back and the tip is suddenly deeper, in every volume."""
    estimator = _estimator([(0.0, 0.010)])
    estimator.observe(OctReading(0.0, 0.0), 0.5)
    for index, distance in enumerate((-60e-6, -62e-6, -59e-6)):
        now = 3.0 * (index + 1)
        estimator.record_slider(now, 0.010)
        estimator.observe(OctReading(distance, now), now + 0.1)
        assert estimator.predicted_distance_m(now + 0.1) <= distance + 1e-12, "believed at once"
        assert estimator.confirmed is (index == 2)
    assert estimator.predicted_distance_m(9.1) == pytest.approx(-59e-6)


def test_the_depth_limit_trips_on_the_bound_when_a_shallow_anchor_would_mask_it() -> None:
    """Two agreeing shallow volumes put the tip 0.3 mm above the surface, yet the slider has
    gone 0.21 mm past where the surface was when insertion began."""
    estimator = _estimator([(0.0, 0.010)])
    estimator.observe(OctReading(0.0, 0.0), 0.5)
    estimator.begin_insertion()
    estimator.record_slider(3.0, 0.01021)
    for stamp in (3.0, 6.0, 9.0):
        estimator.observe(OctReading(0.3e-3, stamp), stamp + 0.1)
    assert estimator.predicted_distance_m(9.1) == pytest.approx(0.3e-3)
    assert estimator.insertion_causes(9.1) == {EStopCause.OCT_DEPTH_LIMIT}
    estimator.record_slider(9.2, 0.010201)  # 201 um: within the measured slider's slack
    assert estimator.insertion_causes(9.3) == frozenset()


def test_reentering_insertion_never_widens_the_depth_bound() -> None:
    """Pressing, back to RCM mode and into insertion again: the rest surface is the nearer one
    seen before, not the pressed surface of now."""
    estimator = _estimator([(0.0, 0.010)])
    estimator.observe(OctReading(0.0, 0.0), 0.5)
    estimator.begin_insertion()
    for index, slider in enumerate((0.01005, 0.01010)):
        now = 3.0 * (index + 1)
        estimator.record_slider(now, slider)
        for repeat in (0.0, 0.1, 0.2):
            estimator.observe(OctReading(0.0, now + repeat), now + repeat + 0.05)
    pressed = estimator.depth_bound_m(6.3)
    estimator.begin_insertion()
    assert estimator.depth_bound_m(6.3) == pytest.approx(pressed) == pytest.approx(0.1e-3)


def test_volumes_that_agree_with_nothing_make_the_depth_untrackable() -> None:
    """A surface breathing by +-80 um between volumes: three volumes in a row that disagree
    with the estimate and with each other are an e-stop cause in insertion, until a volume
    agrees with the estimate again."""
    estimator = _estimator([(0.0, 0.010)])
    for index in range(5):
        estimator.observe(OctReading(0.2e-3, 3.0 * index), 3.0 * index + 0.1)
    for index, offset in enumerate((80e-6, -80e-6, 75e-6)):
        now = 15.0 + 3.0 * index
        estimator.record_slider(now, 0.010)
        estimator.observe(OctReading(0.2e-3 + offset, now), now + 0.1)
        assert estimator.consistent is (index < 2)
    assert EStopCause.OCT_INCONSISTENT in estimator.insertion_causes(21.2)
    estimator.record_slider(24.0, 0.010)
    estimator.observe(OctReading(0.201e-3, 24.0), 24.1)
    assert estimator.consistent
    assert estimator.insertion_causes(24.2) == frozenset()


# -- expectations from SPEC's numbers (each kills a mutant that the code's own values hide) ---


@pytest.mark.parametrize(
    ("d_rcm_mm", "expected"),
    [(0.65, "hold"), (0.63, "restore"), (0.81, "lower"), (0.79, "hold")],
)
def test_vmax_hysteresis_band_is_where_spec_puts_it(d_rcm_mm: float, expected: str) -> None:
    """SPEC §4 with eps = 1 mm, kappa = 0.8 [paper] and a hysteresis of 0.8: lowered from
    0.8 mm on, restored only below 0.64 mm, held in between."""
    new = update_vmax_scale(0.5, d_rcm_mm * 1e-3, DT, DeviationSafetyParams())
    assert {"hold": 0.5, "restore": 0.5 + DT, "lower": 0.25}[expected] == pytest.approx(new)


def test_a_first_reading_outside_its_stroke_is_implausible() -> None:
    """No earlier reading to jump from: only the stroke check can see it. The slider's stroke
    is 0-25 mm (SPEC §1); 0.6 mm beyond it is past the 0.5 mm margin."""
    monitor = EncoderMonitor(NOMINAL)
    positions = list(HOME)
    positions[4] = 25.6e-3
    check = monitor.check(_readings(positions, 0.0), 0.0, np.zeros(5))
    assert check.causes == {EStopCause.ENCODER_IMPLAUSIBLE}
    assert check.faulty_motors == (4,)
    positions[4] = 25.4e-3
    assert EncoderMonitor(NOMINAL).check(_readings(positions, 0.0), 0.0).valid


def test_a_fast_motor_reading_outside_its_stroke_is_implausible() -> None:
    """A motor commanded at full speed could jump far, but not out of its stroke."""
    monitor = EncoderMonitor(NOMINAL)
    positions = list(HOME)
    positions[0] = 14.99e-3
    assert monitor.check(_readings(positions, 0.0), 0.0, np.full(5, 10e-3)).valid
    positions[0] = 15.55e-3  # 0.56 mm further, within 1.5 x 10 mm/s x 45 ms of reach
    check = monitor.check(_readings(positions, 0.045), 0.045, np.full(5, 10e-3))
    assert check.causes == {EStopCause.ENCODER_IMPLAUSIBLE}
