"""The safety core's boundary after its numerics were compiled: bad input is refused or judged
exactly as the safety rules say, never turned into motion, never an exception where the
contract is "never raises".

Each case here is one an adversarial review found to behave differently once the Python code
became numba kernels (a corrupted motion request, an underflowing speed scale, a NaN or an
infinite value, a wrong length); the expected behaviour is the rule's, not the kernel's:
corrupted requests hold (SPEC §3), an undefined figure is never a good one (SPEC §5), and a
wrong number of motor values is a caller's error.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant_models.piezo_motor import MotorBank, PiezoMotorParams, step_noise_factors
from safety_core.encoder_monitor import EncoderMonitor, EncoderReading
from safety_core.following_error import FollowingErrorMonitor
from safety_core.free_motion import FreeMotionController
from safety_core.kinematics import RobotModel
from safety_core.motion_consistency import MotionConsistencyMonitor
from safety_core.needle_ik import check_move
from safety_core.needle_motion import NeedleMotion, StepOutcome
from safety_core.rcm_controller import RcmController
from safety_core.rcm_geometry import rcm_deviation, rcm_line_error, rcm_point

NOMINAL = RobotModel.nominal()
Q = NOMINAL.home_q.copy()
LOOP_S = 0.015


def _x_rcm(lam: float = 0.8) -> np.ndarray:
    tip, base = NOMINAL.create_workspace().needle_points(Q)
    return np.array(rcm_point(lam, tip, base))


CORRUPTED_MOTIONS = [
    NeedleMotion(None, (0.0, 0.0, 0.0)),  # type: ignore[arg-type]
    NeedleMotion(1.0, (0.0, 0.0, 0.0)),  # type: ignore[arg-type]
    NeedleMotion(("0.0005", "0", "0"), ("0", "0", "0")),  # type: ignore[arg-type]
    NeedleMotion((0.0, 0.0, 0.0), ("0", "0", "0.001")),  # type: ignore[arg-type]
    NeedleMotion((True, 0.0, 0.0), (0.0, 0.0, 0.0)),  # type: ignore[arg-type]
    NeedleMotion((0.0, 0.0), (0.0, 0.0, 0.0)),  # type: ignore[arg-type]
    NeedleMotion((math.nan, 0.0, 0.0), (0.0, 0.0, 0.0)),
    NeedleMotion(b"\x01\x00\x00", (0.0, 0.0, 0.0)),  # type: ignore[arg-type]
]


@pytest.mark.parametrize("motion", CORRUPTED_MOTIONS, ids=range(len(CORRUPTED_MOTIONS)))
def test_a_corrupted_motion_request_holds_in_every_mode_and_never_raises(
    motion: NeedleMotion,
) -> None:
    assert motion.is_valid is False
    rcm = RcmController(NOMINAL).step(Q, motion, _x_rcm(), 0.8, LOOP_S)
    free = FreeMotionController(NOMINAL).step(Q, motion, LOOP_S)
    for result in (rcm, free):
        assert result.outcome is StepOutcome.HOLD_BAD_INPUT
        assert not result.motor_speeds_m_s.any()


def test_numpy_scalars_are_a_valid_motion() -> None:
    motion = NeedleMotion((np.float64(1e-5), 0.0, 0.0), (0.0, np.float32(0.001), 0.0))
    assert motion.is_valid


def test_a_speed_scale_that_underflows_the_limits_commands_nothing_and_does_not_raise() -> None:
    """5e-324 passes 0 < scale <= 1, and every motor's limit times it is 0: no motor may move."""
    motion = NeedleMotion((0.0, 0.0, 0.0), (0.0, math.radians(12.0) * LOOP_S, 0.0))
    for result in (
        RcmController(NOMINAL).step(Q, motion, _x_rcm(), 0.8, LOOP_S, speed_scale=5e-324),
        FreeMotionController(NOMINAL).step(Q, motion, LOOP_S, speed_scale=5e-324),
    ):
        assert not result.moved
        assert not result.motor_speeds_m_s.any()


def test_an_undefined_speed_limit_is_never_within_it() -> None:
    limits = np.array([math.nan, 1.0, 1.0, 1.0, 1.0])
    motors = NOMINAL.transmission.motors_from_joints(Q)
    move = check_move(NOMINAL, Q, np.full(5, 1e-6), motors, LOOP_S, limits)
    assert math.isnan(move.overspeed) and not move.overspeed <= 1.0


def test_an_infinite_displacement_trips_the_following_error_monitor() -> None:
    monitor = FollowingErrorMonitor()
    sensitivity = np.zeros((3, 5))
    sensitivity[0, 0] = 1.0
    monitor.update(np.zeros(5), np.zeros(5), sensitivity, 1e-4)
    check = monitor.update(np.array([math.inf, 0, 0, 0, 0]), np.zeros(5), sensitivity, 1e-4)
    assert check.tripped


def test_an_undefined_innovation_is_not_a_consistent_loop() -> None:
    monitor = MotionConsistencyMonitor()
    monitor.update(np.zeros(5), np.zeros(5), LOOP_S)
    monitor.update(np.array([math.nan, 0, 0, 0, 0]), np.zeros(5), LOOP_S)
    assert math.isnan(monitor.worst_innovation_m)
    assert not monitor.worst_innovation_m <= monitor.params.innovation_limit_m


@pytest.mark.parametrize(
    "call",
    [
        lambda: MotionConsistencyMonitor().update(np.zeros(3), np.zeros(5), LOOP_S),
        lambda: MotionConsistencyMonitor().update(np.zeros(5), np.zeros(3), LOOP_S),
        lambda: FollowingErrorMonitor().update(np.zeros(3), np.zeros(5), np.zeros((3, 5)), 1.0),
        lambda: FollowingErrorMonitor().update(np.zeros(5), np.zeros(5), np.zeros((3, 4)), 1.0),
        lambda: EncoderMonitor(NOMINAL).check(
            [EncoderReading(0.0, 0.0)] * 5, 0.0, commanded_speeds_m_s=[1e-3]
        ),
        lambda: NOMINAL.transmission.joints_from_motors([None, 0.0, 0.0, 0.0, 0.0]),
        lambda: NOMINAL.transmission.motors_from_joints(np.zeros(4)),
    ],
    ids=["consistency-3", "consistency-u3", "following-3", "following-s", "encoder", "none", "4"],
)
def test_a_wrong_number_of_motor_values_is_an_error_not_a_reading(call) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises((ValueError, TypeError)):
        call()


def test_the_rcm_geometry_takes_any_three_real_numbers_per_point() -> None:
    """Lists of ints and floats, huge ints: e_rcm, p_rcm and d_rcm as for the same floats."""
    x_rcm, tip, base = [0, 0.5, 1], (0, 0, 0), [0, 0, 10**20]
    floats = [float(v) for v in x_rcm], (0.0, 0.0, 0.0), [0.0, 0.0, 1e20]
    assert rcm_line_error(x_rcm, tip, base) == rcm_line_error(*floats) == 0.5
    assert rcm_point(0.5, tip, base) == (0.0, 0.0, 5e19)
    assert rcm_deviation(x_rcm, 1.0, tip, base) == pytest.approx(math.hypot(0.5, 1.0))


def test_an_undefined_commanded_speed_gives_an_undefined_step_factor() -> None:
    bank = MotorBank.sample(
        NOMINAL.description, PiezoMotorParams(), np.random.default_rng(np.random.SeedSequence(7))
    )
    speeds = np.array([math.nan, 1e-3, 0.0, 0.0, 0.0])
    factors = step_noise_factors(speeds, LOOP_S, np.random.default_rng(1), bank)
    assert math.isnan(factors[0]) and np.isfinite(factors[1:]).all()


def test_a_point_of_two_numbers_is_an_error_not_memory_past_its_end() -> None:
    with pytest.raises(IndexError):
        rcm_line_error(np.zeros(2), np.zeros(3), np.array([0.0, 0.0, 1.0]))


def test_a_zero_length_needle_gives_an_undefined_error_and_never_raises() -> None:
    """Every kernel follows numpy's rules for a division by zero, whichever compiled first."""
    assert math.isnan(rcm_line_error(np.ones(3), np.zeros(3), np.zeros(3)))


@pytest.mark.parametrize(
    "speed_m_s, expected",
    [
        (1e-4, 1e-4 * 1.5 * LOOP_S),  # the commanded speed with the monitor's margin
        (1.0, "unloaded"),  # at most the motor's unloaded speed (with the margin)
        (math.inf, "unloaded"),
        (math.nan, math.nan),  # an undefined speed leaves an undefined reach, as np.minimum
    ],
)
def test_an_encoders_reach_grows_by_its_commanded_speed_at_most_its_unloaded_one(
    speed_m_s: float, expected: float | str
) -> None:
    """How far a reading may be from its baseline grows with the loop's commanded speed, times
    the speed margin, never by more than the motor can move unloaded."""
    monitor = EncoderMonitor(NOMINAL)
    monitor.check([EncoderReading(0.0, 0.0)] * 5, 0.0, np.zeros(5))
    speeds = np.full(5, speed_m_s)
    monitor.check([None] * 5, LOOP_S, speeds)  # missing readings: the reach keeps growing
    reach = monitor._reach  # the monitor's own record of it
    unloaded = np.array([m.unloaded_speed_m_s for m in NOMINAL.description.motors])
    if expected == "unloaded":
        np.testing.assert_allclose(reach, unloaded * 1.5 * LOOP_S, rtol=1e-12)
    elif isinstance(expected, float) and math.isnan(expected):
        assert np.isnan(reach).all()
    else:
        np.testing.assert_allclose(reach, expected, rtol=1e-12)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_motion_at_its_bound_is_judged_alike_by_the_request_and_the_kernel(seed: int) -> None:
    """NeedleMotion.is_valid and Algorithm 1's kernel measure a request's size the same way
    (safety_core.needle_motion.motion_length): a motion a rounding either side of its bound is
    accepted by both or refused by both, never let through by one alone."""
    from safety_core.needle_motion import MAX_ROTATION_RAD, MAX_TRANSLATION_M

    rng = np.random.default_rng(seed)
    controller, x_rcm = RcmController(NOMINAL), _x_rcm()
    verdicts = set()
    for _ in range(200):
        v = rng.normal(size=3)
        v = v / math.hypot(*v)
        for bound, is_rotation in ((MAX_ROTATION_RAD, True), (MAX_TRANSLATION_M, False)):
            w = tuple(float(x) for x in v * bound)
            motion = (
                NeedleMotion((0.0, 0.0, 0.0), w) if is_rotation else NeedleMotion(w, (0, 0, 0.0))
            )
            move = controller.step_arrays(
                Q,
                x_rcm,
                0.8,
                LOOP_S,
                1.0,
                np.array(motion.tip_translation_m),
                np.array(motion.pivot_rotation_rad),
            )
            kernel_accepts = move.outcome is not StepOutcome.HOLD_BAD_INPUT
            assert motion.is_valid is kernel_accepts
            verdicts.add(kernel_accepts)
    assert verdicts == {True, False}  # the bound was met from both sides


@pytest.mark.parametrize(
    "case",
    ["short rotation", "short q", "list q", "int lambda", "float32 x_rcm", "2-D translation"],
)
def test_the_supervisors_entry_to_algorithm_1_holds_on_anything_but_its_arrays(case: str) -> None:
    """RcmController.step_arrays skips the conversions, not the checks: a wrong shape, dtype or
    type is a hold on bad input (never a read past an array's end, never an exception)."""
    args: dict[str, object] = {
        "q": Q.copy(),
        "x_rcm": _x_rcm(),
        "lambda_ratio": 0.8,
        "loop_period_s": LOOP_S,
        "speed_scale": 1.0,
        "tip_translation": np.zeros(3),
        "pivot_rotation": np.array([0.0, 1e-3, 0.0]),
    }
    if case == "short rotation":
        args["pivot_rotation"] = np.array([0.0, 1e-3])
    elif case == "short q":
        args["q"] = Q[:4].copy()
    elif case == "list q":
        args["q"] = list(Q)
    elif case == "int lambda":
        args["lambda_ratio"] = 1
    elif case == "float32 x_rcm":
        args["x_rcm"] = _x_rcm().astype(np.float32)
    else:
        args["tip_translation"] = np.zeros((1, 3))
    move = RcmController(NOMINAL).step_arrays(**args)  # type: ignore[arg-type]
    assert move.outcome is StepOutcome.HOLD_BAD_INPUT
    assert not move.motor_speeds_m_s.any()


def test_a_huge_integer_is_bad_input_not_an_overflow() -> None:
    """RcmController.step never raises: 10**400 does not fit a float and is a hold."""
    motion = NeedleMotion((0.0, 0.0, 0.0), (0.0, 1e-3, 0.0))
    for field in ("lambda_ratio", "loop_period_s", "speed_scale"):
        values = {"lambda_ratio": 0.8, "loop_period_s": LOOP_S, "speed_scale": 1.0}
        values[field] = 10**400
        result = RcmController(NOMINAL).step(Q, motion, _x_rcm(), **values)  # type: ignore[arg-type]
        assert result.outcome is StepOutcome.HOLD_BAD_INPUT


def test_commanded_speeds_that_are_not_numbers_leave_an_undefined_reach() -> None:
    """As before the kernels: speeds read as NaN (None) make the reach undefined, and the wrong
    number of speeds is a caller's error (ValueError)."""
    monitor = EncoderMonitor(NOMINAL)
    monitor.check([EncoderReading(0.0, 0.0)] * 5, 0.0, np.zeros(5))
    monitor.check([None] * 5, LOOP_S, [None] * 5)
    assert np.isnan(monitor._reach).all()
    with pytest.raises(ValueError, match="commanded_speeds_m_s"):
        monitor.check([EncoderReading(0.0, 0.0)] * 5, LOOP_S, np.zeros((5, 1)))
